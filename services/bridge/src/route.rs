//! One stream, one direction: the plain routes, and what every route shares (the
//! local side's streams, the Zenoh keys and their QoS, the type tag, the counts).

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicUsize, Ordering};

use anyhow::{Context, Result};
use crossbeam::queue::ArrayQueue;
use maglev_runtime::doorbell::{Doorbell, Side as BellSide};
use maglev_runtime::ipc;
use maglev_runtime::origin::KnownPublishers;
use maglev_types::{CONTRACT_VERSION, Described, Stream};
use zenoh::Wait as _;
use zenoh::qos::{CongestionControl, Priority};

use crate::Side;

/// A local stream's factory.
pub type Factory<T> = ipc::Factory<T>;
/// A Zenoh publisher.
pub type ZPub = zenoh::pubsub::Publisher<'static>;
/// A Zenoh subscriber whose callback (on a Zenoh thread) queues each sample,
/// dropping the oldest when full, and wakes the polling thread: a sample from
/// Zenoh is handled at once, not at the next poll.
pub struct ZSub {
    _sub: zenoh::pubsub::Subscriber<()>,
    queue: Arc<ArrayQueue<zenoh::sample::Sample>>,
}

/// The callback a [`ZSub`] hands to Zenoh.
type OnSample = Box<dyn Fn(zenoh::sample::Sample) + Send + Sync + 'static>;

impl ZSub {
    fn new(
        declare: impl FnOnce(OnSample) -> zenoh::Result<zenoh::pubsub::Subscriber<()>>,
        n: usize,
        waker: &std::thread::Thread,
    ) -> zenoh::Result<ZSub> {
        let queue = Arc::new(ArrayQueue::new(n.max(1)));
        let (q, w) = (queue.clone(), waker.clone());
        let sub = declare(Box::new(move |s| {
            let _ = q.force_push(s);
            w.unpark();
        }))?;
        Ok(ZSub { _sub: sub, queue })
    }

    /// The oldest queued sample.
    pub fn try_recv(&self) -> Option<zenoh::sample::Sample> {
        self.queue.pop()
    }
}

/// The wire types a route carries.
pub trait Wire: Described + ipc::Payload + Send {}
impl<T: Described + ipc::Payload + Send> Wire for T {}

/// The attachment of a sample of `T`: `type name;size;contract version`.
pub fn tag<T: Described>() -> String {
    format!(
        "{};{};{}",
        T::DESC.type_name,
        T::DESC.size,
        CONTRACT_VERSION
    )
}

/// What follows `tag` in an attachment (empty, or `;…` for a command's origin),
/// or `None` if the attachment is not `tag`'s.
pub fn tag_rest<'a>(attachment: &'a [u8], tag: &str) -> Option<&'a [u8]> {
    let rest = attachment.strip_prefix(tag.as_bytes())?;
    (rest.is_empty() || rest.starts_with(b";")).then_some(rest)
}

/// Puts `bytes` with `attachment` on `zpub`, counted in `counts` as forwarded
/// or as a send failure; whether it went. Zenoh takes the payload and the
/// attachment as owned bytes: one copy of each per sample.
pub fn put_counted(zpub: &ZPub, bytes: &[u8], attachment: &str, counts: &mut Counts) -> bool {
    match zpub
        .put(bytes.to_vec())
        .attachment(attachment.to_string())
        .wait()
    {
        Ok(()) => {
            counts.forwarded += 1;
            true
        }
        Err(_) => {
            counts.send_failures += 1;
            false
        }
    }
}

/// What one route did (the record `bridge-*.json` holds).
pub use maglev_runtime::stats::RouteCounts as Counts;

/// What the bridge's loop drives: one or more routes.
pub trait Forward {
    /// Forwards what is waiting; returns how many samples were forwarded. `now`
    /// is CLOCK_MONOTONIC, ns.
    fn poll(&mut self, now: u64) -> Result<u64>;
    /// The counts so far, per route.
    fn report(&self) -> Vec<(String, Counts)>;
    /// Why the bridge must stop, once it must.
    fn finished(&self) -> Option<String> {
        None
    }
}

/// What the routes of one bridge share.
pub struct Ctx<'a> {
    /// The local iceoryx2 node.
    pub node: &'a iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    /// The Zenoh session.
    pub session: &'a zenoh::Session,
    /// The iceoryx2 namespace.
    pub ns: &'a str,
    /// The Zenoh key base: `<base>/<stream>`.
    pub base: String,
    /// Ring size of the Zenoh subscribers.
    pub queue: usize,
    /// Which side of the link this bridge is on.
    pub side: Side,
    /// Until when the plant side waits for the plant's streams, CLOCK_MONOTONIC ns.
    pub deadline_ns: u64,
    /// Stop waiting when this says so (a signal).
    pub stop: &'a dyn Fn() -> bool,
    /// The polling thread, woken by the Zenoh callbacks when a sample arrives.
    pub waker: std::thread::Thread,
    /// Remote side: the local controllers this bridge forwarded for.
    pub bound: Arc<BoundPids>,
}

/// The local controllers a remote-side bridge forwarded for (the last four, so
/// that a predecessor's final statistics still cross after a successor is bound):
/// their statistics and events cross, and nobody else's but the bridge's own.
/// Lock-free: the controller route writes, the plain routes read.
#[derive(Debug, Default)]
pub struct BoundPids {
    pids: [AtomicU32; 4],
    next: AtomicUsize,
}

impl BoundPids {
    /// Notes `pid` as a controller forwarded for.
    pub fn add(&self, pid: u32) {
        if pid == 0 || self.contains(pid) {
            return;
        }
        let i = self.next.fetch_add(1, Ordering::Relaxed) % self.pids.len();
        self.pids[i].store(pid, Ordering::Relaxed);
    }

    /// Whether `pid` is one of them.
    pub fn contains(&self, pid: u32) -> bool {
        pid != 0 && self.pids.iter().any(|p| p.load(Ordering::Relaxed) == pid)
    }
}

impl Ctx<'_> {
    /// The Zenoh key `<base>/<leaf>`.
    pub fn key(&self, leaf: &str) -> String {
        format!("{}/{leaf}", self.base)
    }

    /// The local stream. On the plant side it is the plant's: opened, waiting for
    /// the plant to create it (never created here: the plant refuses a namespace
    /// whose streams exist). On the remote side the bridge stands in for the
    /// plant: it opens the stream or creates it with the plant's settings.
    pub fn local<T: Wire>(&self, s: Stream) -> Result<Factory<T>> {
        match self.side {
            Side::Plant => {
                ipc::open_existing::<T>(self.node, self.ns, s, self.deadline_ns, self.stop)
                    .with_context(|| {
                        format!(
                            "opening the plant's {} stream (the plant side: start the plant first)",
                            s.suffix()
                        )
                    })
            }
            Side::Remote => match ipc::open_existing::<T>(self.node, self.ns, s, 0, &|| true) {
                Ok(f) => Ok(f),
                Err(ipc::IpcError::NotCreated { .. }) => {
                    Ok(ipc::create_stream::<T>(self.node, self.ns, s)?)
                }
                Err(e) => Err(e.into()),
            },
        }
    }

    /// A Zenoh publisher on `<base>/<stream>`, with the stream's QoS: the 10 kHz
    /// streams at real-time priority and dropped under congestion (a late sample is
    /// worth nothing), the rest blocking (nothing lost); none batched.
    pub fn zpub(&self, s: Stream) -> Result<ZPub> {
        let key = self.key(s.suffix());
        let (prio, cc) = match s {
            Stream::Sensor | Stream::Command => (Priority::RealTime, CongestionControl::Drop),
            Stream::Truth => (Priority::DataHigh, CongestionControl::Drop),
            Stream::Stats | Stream::Events | Stream::Handshake => {
                (Priority::Data, CongestionControl::Block)
            }
        };
        self.session
            .declare_publisher(key.clone())
            .priority(prio)
            .congestion_control(cc)
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("zenoh key {key}: {e}"))
    }

    /// A Zenoh subscriber on `<base>/<leaf>` keeping the newest `n` samples.
    pub fn zsub(&self, leaf: &str, n: usize) -> Result<ZSub> {
        let key = self.key(leaf);
        let k = key.clone();
        ZSub::new(
            |cb| self.session.declare_subscriber(k).callback(cb).wait(),
            n,
            &self.waker,
        )
        .map_err(|e| anyhow::anyhow!("zenoh key {key}: {e}"))
    }

    /// A subscriber to the liveliness tokens on `<base>/<leaf>`, with those alive
    /// now.
    pub fn alive_sub(&self, leaf: &str) -> Result<ZSub> {
        let key = self.key(leaf);
        let k = key.clone();
        ZSub::new(
            |cb| {
                self.session
                    .liveliness()
                    .declare_subscriber(k)
                    .history(true)
                    .callback(cb)
                    .wait()
            },
            64,
            &self.waker,
        )
        .map_err(|e| anyhow::anyhow!("zenoh liveliness {key}: {e}"))
    }
}

/// The plant's pid on the plant side: the owner of the sensor stream's publisher,
/// looked up when a route first needs it.
pub type PlantPid = std::rc::Rc<dyn Fn() -> Option<u32>>;

/// Whose local samples a route to Zenoh lets cross; the others are counted as
/// foreign.
#[derive(Clone)]
pub enum Trust {
    /// Everyone's (a route whose samples carry no claim: the remote side's
    /// handshake and commands go through the controller proxy instead).
    Any,
    /// Remote side, statistics and events: the bound controllers' and the
    /// bridge's own; a sample of a publisher not bound yet waits for its binding.
    Controllers(Arc<BoundPids>),
    /// Plant side: the plant's only (the bridge's own `controller_bridged` is
    /// for the plant's host), decided once per publisher.
    Plant(PlantPid),
}

/// Local iceoryx2 samples out to Zenoh.
pub struct ToZenoh<T: Wire> {
    stream: Stream,
    trust: Trust,
    /// Plant side: the verdict per publisher id, decided when it first speaks.
    verdicts: Vec<(u128, bool)>,
    known: KnownPublishers,
    /// Samples waiting for their publisher's binding: (sample, pid, since ns).
    held: std::collections::VecDeque<(T, u32, u64)>,
    _svc: Factory<T>,
    sub: ipc::Sub<T>,
    publisher: ZPub,
    tag: String,
    every: u64,
    seen: u64,
    buf: Vec<u8>,
    counts: Counts,
}

impl<T: Wire> ToZenoh<T> {
    /// Subscribes to the local stream `s`, publishing every `every`-th sample
    /// of a publisher `trust` lets cross.
    pub fn new(cx: &Ctx<'_>, s: Stream, every: u64, trust: Trust) -> Result<Self> {
        let svc = cx.local::<T>(s)?;
        let sub = ipc::subscriber(&svc, cx.ns, s)?;
        Ok(ToZenoh {
            stream: s,
            trust,
            verdicts: Vec::with_capacity(4),
            known: KnownPublishers::with_capacity(8),
            held: std::collections::VecDeque::with_capacity(HOLD_MAX),
            _svc: svc,
            sub,
            publisher: cx.zpub(s)?,
            tag: tag::<T>(),
            every: every.max(1),
            seen: 0,
            buf: Vec::with_capacity(1024),
            counts: Counts::default(),
        })
    }
}

impl<T: Wire> ToZenoh<T> {
    /// Whose sample this is: `Cross`, `Foreign` or (bound controllers only)
    /// `Wait` for the binding of its publisher's pid.
    fn verdict(&mut self, origin: u128) -> Verdict {
        let me = std::process::id();
        match &self.trust {
            Trust::Any => Verdict::Cross,
            Trust::Controllers(bound) => {
                self.known.learn(&self._svc);
                let pid = self.known.pid(&self._svc, origin).unwrap_or(0);
                if bound.contains(pid) || pid == me {
                    Verdict::Cross
                } else {
                    Verdict::Wait(pid)
                }
            }
            Trust::Plant(plant) => {
                if let Some(v) = self.verdicts.iter().find(|v| v.0 == origin) {
                    return if v.1 {
                        Verdict::Cross
                    } else {
                        Verdict::Foreign
                    };
                }
                self.known.learn(&self._svc);
                let (Some(pid), Some(plant)) = (self.known.pid(&self._svc, origin), plant()) else {
                    return Verdict::Foreign;
                };
                let own = pid == plant;
                if self.verdicts.len() < KnownPublishers::MAX {
                    self.verdicts.push((origin, own));
                }
                if own {
                    Verdict::Cross
                } else {
                    Verdict::Foreign
                }
            }
        }
    }

    /// Sends `v` (every `every`-th sample).
    fn send(&mut self, v: &T) -> u64 {
        self.seen += 1;
        if !(self.seen - 1).is_multiple_of(self.every) {
            self.counts.decimated += 1;
            return 0;
        }
        self.buf.clear();
        v.write_cdr(&mut self.buf);
        u64::from(put_counted(
            &self.publisher,
            &self.buf,
            &self.tag,
            &mut self.counts,
        ))
    }

    /// Samples held for a binding: sent once their publisher is bound, counted
    /// as foreign once older than [`HOLD_NS`] (or pushed out by newer ones).
    fn release(&mut self, now: u64) -> u64 {
        let Trust::Controllers(bound) = self.trust.clone() else {
            return 0;
        };
        let mut n = 0;
        let mut i = 0;
        while i < self.held.len() {
            let (v, pid, at) = self.held[i];
            if bound.contains(pid) {
                self.held.remove(i);
                n += self.send(&v);
            } else if now.saturating_sub(at) > HOLD_NS {
                self.held.remove(i);
                self.counts.foreign += 1;
            } else {
                i += 1;
            }
        }
        n
    }
}

/// How long a statistics sample or an event waits on the remote side for its
/// publisher to announce itself as the controller (a controller publishes its
/// start-up events before its announcement), ns.
pub const HOLD_NS: u64 = 2_000_000_000;

/// Samples held at most (the oldest is dropped, as foreign, beyond).
const HOLD_MAX: usize = 64;

/// What becomes of one local sample on its way to Zenoh.
enum Verdict {
    Cross,
    Foreign,
    /// Its publisher (this pid) is not bound yet.
    Wait(u32),
}

impl<T: Wire> Forward for ToZenoh<T> {
    fn poll(&mut self, now: u64) -> Result<u64> {
        let mut n = self.release(now);
        while let Some((v, origin)) = ipc::receive_with_origin(&self.sub)? {
            match self.verdict(origin) {
                Verdict::Cross => n += self.send(&v),
                Verdict::Foreign => self.counts.foreign += 1,
                Verdict::Wait(pid) => {
                    if self.held.len() >= HOLD_MAX {
                        self.held.pop_front();
                        self.counts.foreign += 1;
                    }
                    self.held.push_back((v, pid, now));
                }
            }
        }
        Ok(n)
    }

    fn report(&self) -> Vec<(String, Counts)> {
        // What still waits at the end was never the run's.
        let mut c = self.counts;
        c.foreign += self.held.len() as u64;
        vec![(format!("{} → zenoh", self.stream.suffix()), c)]
    }
}

/// Zenoh samples in to the local iceoryx2 stream.
pub struct FromZenoh<T: Wire> {
    stream: Stream,
    _svc: Factory<T>,
    publisher: ipc::Pub<T>,
    sub: ZSub,
    tag: String,
    every: u64,
    seen: u64,
    counts: Counts,
    /// Who waits for this stream in lockstep (the controller for frames, the plant
    /// for commands), rung after each batch published.
    waker: Option<(Doorbell, BellSide)>,
}

/// The doorbell side that waits for stream `s` (`maglev_runtime::doorbell`), with
/// the namespace's bell, if it opens.
fn waker_of(ns: &str, s: Stream) -> Option<(Doorbell, BellSide)> {
    let side = match s {
        Stream::Sensor => BellSide::Controller,
        Stream::Command => BellSide::Plant,
        _ => return None,
    };
    Doorbell::open(ns)
        .inspect_err(|e| tracing::warn!("bridge: {e}; a lockstep peer will not be woken"))
        .ok()
        .map(|b| (b, side))
}

impl<T: Wire> FromZenoh<T> {
    /// Publishes on the local stream `s` every `every`-th sample from Zenoh.
    pub fn new(cx: &Ctx<'_>, s: Stream, every: u64) -> Result<Self> {
        let svc = cx.local::<T>(s)?;
        let publisher = ipc::publisher(&svc, cx.ns, s, "bridge")?;
        Ok(FromZenoh {
            stream: s,
            _svc: svc,
            publisher,
            sub: cx.zsub(s.suffix(), cx.queue)?,
            tag: tag::<T>(),
            every: every.max(1),
            seen: 0,
            counts: Counts::default(),
            waker: waker_of(cx.ns, s),
        })
    }
}

impl<T: Wire> Forward for FromZenoh<T> {
    fn poll(&mut self, _now: u64) -> Result<u64> {
        let mut n = 0;
        while let Some(sample) = self.sub.try_recv() {
            let ok_tag = sample
                .attachment()
                .is_some_and(|a| tag_rest(&a.to_bytes(), &self.tag).is_some());
            if !ok_tag {
                self.counts.wrong_type += 1;
                continue;
            }
            let Some(v) = T::read_cdr(&sample.payload().to_bytes()) else {
                self.counts.undecodable += 1;
                continue;
            };
            self.seen += 1;
            if !(self.seen - 1).is_multiple_of(self.every) {
                self.counts.decimated += 1;
                continue;
            }
            if ipc::try_send(&self.publisher, v) {
                self.counts.forwarded += 1;
                n += 1;
            } else {
                self.counts.send_failures += 1;
            }
        }
        if n > 0
            && let Some((bell, side)) = &self.waker
        {
            bell.ring(*side);
        }
        Ok(n)
    }
    fn report(&self) -> Vec<(String, Counts)> {
        vec![(format!("zenoh → {}", self.stream.suffix()), self.counts)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tag_matches_alone_or_followed_by_a_field() {
        let t = "maglev::X;8;3";
        assert_eq!(tag_rest(b"maglev::X;8;3", t), Some(&b""[..]));
        assert_eq!(tag_rest(b"maglev::X;8;3;ff", t), Some(&b";ff"[..]));
        assert_eq!(tag_rest(b"maglev::X;8;31", t), None, "contract 31 is not 3");
        assert_eq!(tag_rest(b"maglev::Y;8;3", t), None);
    }
}
