//! # maglev-bridge: iceoryx2 ↔ Zenoh for chosen streams of a namespace
//!
//! `maglev bridge` forwards streams of one iceoryx2 namespace to Zenoh key
//! expressions (`<key_prefix>/<stream>`, by default `maglev/<namespace>/<stream>`)
//! and back, so that processes on
//! another host (or in another iceoryx2 domain of this one, `MAGLEV_IOX_DOMAIN`)
//! see them. What crosses is the contract's bytes: each sample as its CDR message
//! (every bit kept, `Described::write_cdr`), with a Zenoh attachment
//! `type name;size;contract version` checked at the receiving end, where a sample
//! of another type, size or contract is dropped and counted, never published.
//!
//! The iceoryx2 side is one thread that polls (`[bridge] poll_us`), not a task
//! paced by an async timer; Zenoh's own runtime threads do the network I/O. Zenoh
//! is built with the TCP transport only. Each forwarded sample costs one allocation
//! (Zenoh takes its payload as owned bytes); the iceoryx2 side never blocks.
//!
//! Status (issue 12, first step): forwarding of any stream in either direction,
//! with decimation, the type checks and the counts. Not yet: the handshake and the
//! controller's liveness across the bridge (a remote controller cannot yet be
//! bound by a plant), `maglev run --via-zenoh`, the RT placement of the thread.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use maglev_runtime::config::RunSection;
use maglev_runtime::ipc;
use maglev_runtime::validate::{Checker, Validate};
use maglev_types::{CONTRACT_VERSION, Described, Event, Handshake, LoopStats, Machine, Stream};
use serde::{Deserialize, Serialize};
use zenoh::Wait as _;

/// Which way a stream crosses the bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Direction {
    /// Local iceoryx2 samples out to Zenoh.
    ToZenoh,
    /// Zenoh samples in to the local iceoryx2 stream.
    FromZenoh,
}

/// One bridged stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Route {
    /// The stream: `sensor`, `command`, `truth`, `stats`, `events` or `handshake`.
    pub stream: String,
    /// `to-zenoh` or `from-zenoh`.
    pub direction: Direction,
    /// Forward every N-th sample (1: all). Range: 1 to 1 000 000. Default 1.
    #[serde(default = "one")]
    pub every: u64,
}

fn one() -> u64 {
    1
}

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ZenohMode {
    /// A peer: listens and connects directly (the default).
    #[default]
    Peer,
    /// A client: connects to a router or a peer that listens.
    Client,
}

/// `[bridge]`: the Zenoh side and the routes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeConfig {
    /// `peer` or `client`. Default `peer`.
    pub mode: ZenohMode,
    /// Zenoh endpoints to listen on, e.g. `["tcp/127.0.0.1:7447"]`. Default none.
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to, e.g. `["tcp/192.168.1.10:7447"]`. Default none.
    pub connect: Vec<String>,
    /// The key expressions are `<key_prefix>/<stream>`; both ends of a bridged
    /// stream must use the same. Default empty: `maglev/<namespace>`.
    pub key_prefix: String,
    /// The streams and their directions. Default none.
    pub streams: Vec<Route>,
    /// Wait between two polls of the iceoryx2 side, µs. Range: 1 to 100 000.
    /// Default 50 (a 10 kHz stream is seen within half a period).
    pub poll_us: u64,
    /// Samples a Zenoh subscriber keeps before dropping the oldest (a ring).
    /// Range: 1 to 1 000 000. Default 1024.
    pub queue: usize,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            mode: ZenohMode::Peer,
            listen: Vec::new(),
            connect: Vec::new(),
            key_prefix: String::new(),
            streams: Vec::new(),
            poll_us: 50,
            queue: 1024,
        }
    }
}

/// The stream called `name`.
pub fn stream_named(name: &str) -> Option<Stream> {
    Stream::ALL.into_iter().find(|s| s.suffix() == name)
}

impl Validate for BridgeConfig {
    fn validate(&self, c: &mut Checker) {
        c.int("poll_us", self.poll_us, 1, 100_000, " µs");
        c.int("queue", self.queue as u64, 1, 1_000_000, " samples");
        let key_ok = self.key_prefix.is_empty()
            || self
                .key_prefix
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-' || ch == '/')
                && !self.key_prefix.starts_with('/')
                && !self.key_prefix.ends_with('/');
        c.require(
            key_ok,
            "key_prefix",
            format!("{:?}", self.key_prefix),
            "must be empty (maglev/<namespace>) or letters, digits, _, - and inner /",
        );
        for (i, e) in self.listen.iter().chain(&self.connect).enumerate() {
            c.require(
                e.starts_with("tcp/"),
                &format!("endpoint[{i}]"),
                format!("{e:?}"),
                "must be tcp/<host>:<port> (this build has the TCP transport only)",
            );
        }
        for (i, r) in self.streams.iter().enumerate() {
            c.require(
                stream_named(&r.stream).is_some(),
                &format!("streams[{i}].stream"),
                format!("{:?}", r.stream),
                "must be sensor, command, truth, stats, events or handshake",
            );
            c.int(&format!("streams[{i}].every"), r.every, 1, 1_000_000, "");
        }
    }
}

/// The part of a run config file the bridge reads.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(default)]
pub struct BridgeFile {
    /// `machine`: whose sensor, command and truth types cross.
    pub machine: maglev_types::MachineKind,
    /// `[run]` (the namespace).
    pub run: RunSection,
    /// `[bridge]`.
    pub bridge: BridgeConfig,
}

impl Validate for BridgeFile {
    fn validate(&self, c: &mut Checker) {
        c.table("run", |t| self.run.validate(t));
        c.table("bridge", |t| self.bridge.validate(t));
    }
}

/// The attachment of a sample of `T`: `type name;size;contract version`.
pub fn tag<T: Described>() -> String {
    format!(
        "{};{};{}",
        T::DESC.type_name,
        T::DESC.size,
        CONTRACT_VERSION
    )
}

/// What one route did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// Samples forwarded.
    pub forwarded: u64,
    /// Samples skipped by the decimation.
    pub decimated: u64,
    /// Samples dropped: another type, size or contract (or no attachment).
    pub wrong_type: u64,
    /// Samples dropped: the bytes did not decode as the type.
    pub undecodable: u64,
    /// Samples the sending side refused.
    pub send_failures: u64,
}

/// One direction of one stream.
pub trait Forward {
    /// Forwards what is waiting; returns how many samples were forwarded.
    fn poll(&mut self) -> Result<u64>;
    /// The counts so far.
    fn counts(&self) -> Counts;
    /// The stream and direction, for messages.
    fn what(&self) -> String;
}

type Factory<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    iceoryx2::prelude::ipc::Service,
    T,
    (),
>;

struct ToZenoh<T: Described + iceoryx2::prelude::ZeroCopySend + Copy + core::fmt::Debug + 'static> {
    stream: Stream,
    _svc: Factory<T>,
    sub: ipc::Sub<T>,
    publisher: zenoh::pubsub::Publisher<'static>,
    tag: String,
    every: u64,
    seen: u64,
    buf: Vec<u8>,
    counts: Counts,
}

impl<T> Forward for ToZenoh<T>
where
    T: Described + iceoryx2::prelude::ZeroCopySend + Copy + core::fmt::Debug + Send + 'static,
{
    fn poll(&mut self) -> Result<u64> {
        let mut n = 0;
        while let Some(v) = ipc::receive(&self.sub)? {
            self.seen += 1;
            if !(self.seen - 1).is_multiple_of(self.every) {
                self.counts.decimated += 1;
                continue;
            }
            self.buf.clear();
            v.write_cdr(&mut self.buf);
            match self
                .publisher
                .put(self.buf.clone())
                .attachment(self.tag.clone())
                .wait()
            {
                Ok(()) => {
                    self.counts.forwarded += 1;
                    n += 1;
                }
                Err(_) => self.counts.send_failures += 1,
            }
        }
        Ok(n)
    }
    fn counts(&self) -> Counts {
        self.counts
    }
    fn what(&self) -> String {
        format!("{} → zenoh", self.stream.suffix())
    }
}

struct FromZenoh<T: Described + iceoryx2::prelude::ZeroCopySend + Copy + core::fmt::Debug + 'static>
{
    stream: Stream,
    _svc: Factory<T>,
    publisher: ipc::Pub<T>,
    sub: zenoh::pubsub::Subscriber<zenoh::handlers::RingChannelHandler<zenoh::sample::Sample>>,
    tag: String,
    every: u64,
    seen: u64,
    counts: Counts,
}

impl<T> Forward for FromZenoh<T>
where
    T: Described + iceoryx2::prelude::ZeroCopySend + Copy + core::fmt::Debug + Send + 'static,
{
    fn poll(&mut self) -> Result<u64> {
        let mut n = 0;
        while let Ok(Some(sample)) = self.sub.try_recv() {
            let ok_tag = sample
                .attachment()
                .is_some_and(|a| a.to_bytes().as_ref() == self.tag.as_bytes());
            if !ok_tag {
                self.counts.wrong_type += 1;
                continue;
            }
            let bytes = sample.payload().to_bytes();
            let Some(v) = T::read_cdr(&bytes) else {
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
        Ok(n)
    }
    fn counts(&self) -> Counts {
        self.counts
    }
    fn what(&self) -> String {
        format!("zenoh → {}", self.stream.suffix())
    }
}

/// The Zenoh configuration of `[bridge]`: mode, endpoints, no multicast scouting
/// (peers find each other through the endpoints, nothing else on the network).
pub fn zenoh_config(b: &BridgeConfig) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("zenoh config {k} = {v}: {e}"))
    };
    let mode = match b.mode {
        ZenohMode::Peer => "peer",
        ZenohMode::Client => "client",
    };
    set(&mut c, "mode", format!("\"{mode}\""))?;
    let list = |v: &[String]| {
        format!(
            "[{}]",
            v.iter()
                .map(|e| format!("\"{e}\""))
                .collect::<Vec<_>>()
                .join(",")
        )
    };
    set(&mut c, "listen/endpoints", list(&b.listen))?;
    set(&mut c, "connect/endpoints", list(&b.connect))?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    Ok(c)
}

/// Opens or creates the local iceoryx2 stream (the side that receives from Zenoh
/// may be on a host without the plant that would create it).
fn local_stream<T>(
    node: &iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    ns: &str,
    s: Stream,
    create: bool,
) -> Result<Factory<T>>
where
    T: Described + iceoryx2::prelude::ZeroCopySend + core::fmt::Debug + 'static,
{
    match ipc::open_existing::<T>(node, ns, s, maglev_runtime::now_ns(), &|| false) {
        Ok(f) => Ok(f),
        Err(ipc::IpcError::NotCreated { .. }) if create => {
            Ok(ipc::create_stream::<T>(node, ns, s)?)
        }
        Err(e) => Err(e.into()),
    }
}

fn route_for<T>(
    node: &iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    session: &zenoh::Session,
    ns: &str,
    key_prefix: &str,
    stream: Stream,
    r: &Route,
    queue: usize,
) -> Result<Box<dyn Forward>>
where
    T: Described + iceoryx2::prelude::ZeroCopySend + Copy + core::fmt::Debug + Send + 'static,
{
    let key = if key_prefix.is_empty() {
        format!("maglev/{ns}/{}", stream.suffix())
    } else {
        format!("{key_prefix}/{}", stream.suffix())
    };
    let zerr = |e: zenoh::Error| anyhow::anyhow!("zenoh key {key}: {e}");
    Ok(match r.direction {
        Direction::ToZenoh => {
            let svc = local_stream::<T>(node, ns, stream, false)
                .with_context(|| format!("opening {} to forward it", stream.suffix()))?;
            let sub = ipc::subscriber(&svc, ns, stream)?;
            let publisher = session
                .declare_publisher(key.clone())
                .wait()
                .map_err(zerr)?;
            Box::new(ToZenoh::<T> {
                stream,
                _svc: svc,
                sub,
                publisher,
                tag: tag::<T>(),
                every: r.every.max(1),
                seen: 0,
                buf: Vec::with_capacity(1024),
                counts: Counts::default(),
            })
        }
        Direction::FromZenoh => {
            let svc = local_stream::<T>(node, ns, stream, true)?;
            let publisher = ipc::publisher(&svc, ns, stream, "bridge")?;
            let sub = session
                .declare_subscriber(key.clone())
                .with(zenoh::handlers::RingChannel::new(queue))
                .wait()
                .map_err(zerr)?;
            Box::new(FromZenoh::<T> {
                stream,
                _svc: svc,
                publisher,
                sub,
                tag: tag::<T>(),
                every: r.every.max(1),
                seen: 0,
                counts: Counts::default(),
            })
        }
    })
}

/// The routes of `cfg` for the machine `M`, on `node` and `session`.
pub fn routes<M: Machine>(
    node: &iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    session: &zenoh::Session,
    ns: &str,
    cfg: &BridgeConfig,
) -> Result<Vec<Box<dyn Forward>>> {
    let mut out = Vec::with_capacity(cfg.streams.len());
    for r in &cfg.streams {
        let Some(s) = stream_named(&r.stream) else {
            bail!("[bridge] unknown stream {:?}", r.stream);
        };
        let k = cfg.key_prefix.as_str();
        out.push(match s {
            Stream::Sensor => route_for::<M::Sensor>(node, session, ns, k, s, r, cfg.queue)?,
            Stream::Command => route_for::<M::Command>(node, session, ns, k, s, r, cfg.queue)?,
            Stream::Truth => route_for::<M::Truth>(node, session, ns, k, s, r, cfg.queue)?,
            Stream::Stats => route_for::<LoopStats>(node, session, ns, k, s, r, cfg.queue)?,
            Stream::Events => route_for::<Event>(node, session, ns, k, s, r, cfg.queue)?,
            Stream::Handshake => route_for::<Handshake>(node, session, ns, k, s, r, cfg.queue)?,
        });
    }
    Ok(out)
}

/// Options of one bridge run: the command line of `maglev bridge`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct BridgeOptions {
    /// Run config file with `[run]` (the namespace), `machine` and `[bridge]`.
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// iceoryx2 namespace (overrides `[run] namespace`).
    #[arg(long, value_name = "NS")]
    pub namespace: Option<String>,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long, value_name = "S")]
    pub seconds: Option<f64>,
    /// Write the counts per route as JSON to this file at exit.
    #[arg(long, value_name = "PATH")]
    pub stats: Option<PathBuf>,
}

/// Runs the bridge until SIGINT/SIGTERM (or `--seconds`); returns the counts per
/// route.
pub fn run(opts: &BridgeOptions) -> Result<Vec<(String, Counts)>> {
    let mut file = maglev_runtime::validate::load::<BridgeFile>(Some(&opts.config))?;
    if let Some(ns) = &opts.namespace {
        file.run.namespace = ns.clone();
    }
    if file.bridge.streams.is_empty() {
        bail!(
            "{}: [bridge] streams is empty: nothing to forward",
            opts.config.display()
        );
    }
    let term = maglev_runtime::Termination::install().context("installing signal handlers")?;
    ipc::quiet_iceoryx();
    let node = ipc::node("maglev-bridge")?;
    let session = zenoh::open(zenoh_config(&file.bridge)?)
        .wait()
        .map_err(|e| anyhow::anyhow!("opening the zenoh session: {e}"))?;
    let ns = file.run.namespace.clone();
    let mut routes = maglev_types::with_machine!(file.machine, M => routes::<M>(&node, &session, &ns, &file.bridge))?;
    let end = opts
        .seconds
        .map(|s| maglev_runtime::now_ns() + (s.max(0.0) * 1e9) as u64);
    let pause = Duration::from_micros(file.bridge.poll_us);
    while !term.requested() && end.is_none_or(|e| maglev_runtime::now_ns() < e) {
        let mut n = 0;
        for r in &mut routes {
            n += r.poll()?;
        }
        if n == 0 {
            std::thread::sleep(pause);
        }
    }
    let counts: Vec<(String, Counts)> = routes.iter().map(|r| (r.what(), r.counts())).collect();
    for (what, c) in &counts {
        tracing::info!("bridge: {what}: {c:?}");
    }
    if let Some(p) = &opts.stats {
        let j = serde_json::json!(
            counts
                .iter()
                .map(|(w, c)| serde_json::json!({"route": w, "counts": c}))
                .collect::<Vec<_>>()
        );
        std::fs::write(p, serde_json::to_string_pretty(&j)? + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
    }
    drop(routes);
    let _ = session.close().wait();
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(listen: &[String], connect: &[String], dir: Direction) -> BridgeConfig {
        // The sender decimates the stats; the receiver takes what comes.
        let stats_every = if dir == Direction::ToZenoh { 2 } else { 1 };
        BridgeConfig {
            listen: listen.to_vec(),
            connect: connect.to_vec(),
            key_prefix: format!("maglev-test-{}", std::process::id()),
            streams: vec![
                Route {
                    stream: "events".into(),
                    direction: dir,
                    every: 1,
                },
                Route {
                    stream: "stats".into(),
                    direction: dir,
                    every: stats_every,
                },
            ],
            ..BridgeConfig::default()
        }
    }

    /// Events and stats of namespace A cross two Zenoh sessions over TCP on
    /// localhost into namespace B, bit-exact (the stats decimated by 2); a sample
    /// with another type's attachment is dropped and counted.
    #[test]
    fn streams_cross_zenoh_bit_exact_and_a_foreign_type_is_dropped() {
        ipc::quiet_iceoryx();
        let pid = std::process::id();
        let (ns_a, ns_b) = (format!("bridge-a-{pid}"), format!("bridge-b-{pid}"));
        let ep = format!("tcp/127.0.0.1:{}", 20_000 + pid % 20_000);
        let node = ipc::node("bridge-test").unwrap();
        // Namespace A's streams, as a plant would create them.
        let ev_a = ipc::create_stream::<Event>(&node, &ns_a, Stream::Events).unwrap();
        let st_a = ipc::create_stream::<LoopStats>(&node, &ns_a, Stream::Stats).unwrap();
        let ev_pub = ipc::publisher(&ev_a, &ns_a, Stream::Events, "test").unwrap();
        let st_pub = ipc::publisher(&st_a, &ns_a, Stream::Stats, "test").unwrap();
        let za = zenoh::open(
            zenoh_config(&cfg(std::slice::from_ref(&ep), &[], Direction::ToZenoh)).unwrap(),
        )
        .wait()
        .unwrap();
        let zb = zenoh::open(zenoh_config(&cfg(&[], &[ep], Direction::FromZenoh)).unwrap())
            .wait()
            .unwrap();
        let a_cfg = cfg(&[], &[], Direction::ToZenoh);
        let b_cfg = cfg(&[], &[], Direction::FromZenoh);
        let mut a = routes::<maglev_types::Cone>(&node, &za, &ns_a, &a_cfg).unwrap();
        let mut b = routes::<maglev_types::Cone>(&node, &zb, &ns_b, &b_cfg).unwrap();
        // B created namespace B's streams; a reader there.
        let ev_b = ipc::open_existing::<Event>(&node, &ns_b, Stream::Events, 0, &|| false).unwrap();
        let st_b =
            ipc::open_existing::<LoopStats>(&node, &ns_b, Stream::Stats, 0, &|| false).unwrap();
        let ev_sub = ipc::subscriber(&ev_b, &ns_b, Stream::Events).unwrap();
        let st_sub = ipc::subscriber(&st_b, &ns_b, Stream::Stats).unwrap();
        // Until the sessions have met: a probe event every 10 ms.
        let probe = Event {
            kind: 999,
            value: f64::NAN,
            ..Event::default()
        };
        let t0 = std::time::Instant::now();
        let mut got_probe = false;
        while !got_probe {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "the sessions never met"
            );
            ipc::send(&ev_pub, probe).unwrap();
            for r in a.iter_mut().chain(b.iter_mut()) {
                r.poll().unwrap();
            }
            while let Some(e) = ipc::receive(&ev_sub).unwrap() {
                got_probe |= e.kind == 999;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        // Now: 5 events and 6 stats samples, and a foreign sample on B's key.
        for i in 0..5u64 {
            let e = Event {
                kind: 7,
                tick: i,
                value: f64::from_bits(0x7ff8_0000_0000_1234),
                ..Event::default()
            };
            ipc::send(&ev_pub, e).unwrap();
        }
        for i in 0..6u64 {
            ipc::send(
                &st_pub,
                LoopStats {
                    tick: i,
                    ..LoopStats::default()
                },
            )
            .unwrap();
        }
        za.put(format!("{}/events", b_cfg.key_prefix), vec![0u8; 72])
            .attachment("maglev::EventV0;72;1")
            .wait()
            .unwrap();
        let (mut events, mut stats) = (Vec::new(), Vec::new());
        let t1 = std::time::Instant::now();
        while (events.len() < 5 || stats.len() < 3) && t1.elapsed() < Duration::from_secs(10) {
            for r in a.iter_mut().chain(b.iter_mut()) {
                r.poll().unwrap();
            }
            while let Some(e) = ipc::receive(&ev_sub).unwrap() {
                if e.kind == 7 {
                    events.push(e);
                }
            }
            while let Some(s) = ipc::receive(&st_sub).unwrap() {
                stats.push(s);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_millis(50));
        for r in a.iter_mut().chain(b.iter_mut()) {
            r.poll().unwrap();
        }
        assert_eq!(events.len(), 5, "{events:?}");
        assert_eq!(events[3].tick, 3);
        assert_eq!(
            events[3].value.to_bits(),
            0x7ff8_0000_0000_1234,
            "bit-exact"
        );
        // The stats every 2nd: ticks 0, 2, 4.
        assert_eq!(stats.iter().map(|s| s.tick).collect::<Vec<_>>(), [0, 2, 4]);
        let b_events = b[0].counts();
        assert_eq!(b_events.wrong_type, 1, "{b_events:?}");
        assert!(a[1].counts().decimated >= 3, "{:?}", a[1].counts());
    }

    #[test]
    fn the_config_names_bad_values() {
        let c = BridgeConfig {
            listen: vec!["udp/1.2.3.4:5".into()],
            key_prefix: "/bad".into(),
            poll_us: 0,
            streams: vec![Route {
                stream: "sensors".into(),
                direction: Direction::ToZenoh,
                every: 0,
            }],
            ..BridgeConfig::default()
        };
        let v = maglev_runtime::validate::check(&c, "bridge");
        let keys: Vec<&str> = v.iter().map(|v| v.key.as_str()).collect();
        for k in [
            "bridge.poll_us",
            "bridge.key_prefix",
            "bridge.endpoint[0]",
            "bridge.streams[0].stream",
            "bridge.streams[0].every",
        ] {
            assert!(keys.contains(&k), "{k} not in {keys:?}");
        }
    }
}
