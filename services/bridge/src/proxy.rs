//! The controller's handshake and liveness across the bridge.
//!
//! The plant binds one controller: the command publisher id and the process id
//! its `Handshake` names, both local to the plant's iceoryx2 domain. A controller
//! behind a bridge has neither there, so the two bridges stand in for each other:
//!
//! - On the **remote side** (where the controller runs), [`LocalController`] takes
//!   the controller's `Handshake` from the local stream, sends it over Zenoh (again
//!   every [`RESEND_NS`], so that a plant side that joins later still gets it),
//!   holds the Zenoh liveliness token `<base>/alive/controller` while the
//!   controller's command publisher and process live, and forwards only that
//!   publisher's commands, each tagged with its id.
//! - On the **plant side**, [`RemoteController`] binds the first announcement it
//!   gets: it creates its own command publisher on the plant's command stream and
//!   republishes the handshake with that publisher's id and its own pid, so that
//!   the plant's checks (the announced publisher only; the process alive) apply to
//!   the bridge. It forwards only the bound controller's commands (by the tag),
//!   and when the controller's liveliness token ends (the controller died or
//!   stopped, its bridge died, or the Zenoh session was lost) it drops its command
//!   publisher: the plant sees `controller_lost`, exactly as for a local
//!   controller. A successor's announcement binds it again.
//! - The plant side holds `<base>/alive/plant` while the plant's sensor publisher
//!   lives ([`PlantPresence`]); the remote side ends when that token ends after
//!   it was seen ([`PlantWatch`]): to the controller, the remote bridge *is* the
//!   plant (it publishes the sensor frames), so the controller's own watch of its
//!   plant then sees it go.
//!
//! Zenoh has no authentication in this build: anyone on the Zenoh network can
//! announce or put commands under the key. The plant side accepts one controller
//! at a time and only commands tagged with its publisher id, which stops a
//! mistake, not an attacker.

use std::sync::Arc;

use anyhow::Result;
use maglev_runtime::{ipc, now_ns, rt};
use maglev_types::{
    Described, Event, Handshake, Machine, Stream, event_kind, refusal, service_id, split_u128,
};
use zenoh::Wait as _;
use zenoh::sample::{Sample, SampleKind};

use crate::route::{Counts, Ctx, Factory, Forward, ZPub, ZSub, put_counted, tag, tag_rest};

/// How often the remote side re-sends the bound controller's handshake and checks
/// that the controller lives, ns (100 ms).
pub const RESEND_NS: u64 = 100_000_000;

/// How long the plant side keeps a binding without ever seeing the controller's
/// liveliness token, ns (3 s): a remote side that cannot declare one is treated
/// as gone, not trusted forever.
pub const NO_TOKEN_NS: u64 = 3_000_000_000;

/// How often the plant side checks that the plant lives, ns (100 ms).
pub const PLANT_CHECK_NS: u64 = 100_000_000;

fn runner_of(h: &Handshake) -> String {
    let n = h
        .runner_name
        .iter()
        .position(|&b| b == 0)
        .unwrap_or(h.runner_name.len());
    String::from_utf8_lossy(&h.runner_name[..n]).into_owned()
}

/// Who the plant side has bound: the remote controller's pid and command
/// publisher id (as it announced them) and the nonce.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Remote {
    pid: u32,
    publisher_id: u128,
    nonce: u64,
}

/// How often the events publisher meets new subscribers, ns.
const REFRESH_NS: u64 = 100_000_000;

/// Plant side: the remote controller, standing in for it on the plant's streams.
pub struct RemoteController<M: Machine> {
    ns: String,
    _hello_svc: Factory<Handshake>,
    hello_pub: ipc::Pub<Handshake>,
    _events_svc: Factory<Event>,
    events_pub: ipc::Pub<Event>,
    /// Next refresh of the events publisher's connections, ns: a subscriber
    /// that came after `controller_bridged` was sent (the logger) gets it from
    /// the history then.
    next_refresh_ns: u64,
    command_svc: Factory<M::Command>,
    command_pub: Option<ipc::Pub<M::Command>>,
    hello_sub: ZSub,
    command_sub: ZSub,
    alive_sub: ZSub,
    bound: Option<Remote>,
    bound_at_ns: u64,
    token_seen: bool,
    hello_tag: String,
    command_tag: String,
    hello: Counts,
    command: Counts,
    /// Bindings made, and how many of them ended.
    pub bindings: u64,
    /// Bindings that ended (liveliness gone).
    pub losses: u64,
}

impl<M: Machine> RemoteController<M> {
    /// Opens the plant's handshake and command streams and subscribes to the
    /// remote side's announcements, commands and liveliness.
    pub fn new(cx: &Ctx<'_>) -> Result<Self> {
        let hello_svc = cx.local::<Handshake>(Stream::Handshake)?;
        let hello_pub = ipc::publisher(&hello_svc, cx.ns, Stream::Handshake, "bridge")?;
        let command_svc = cx.local::<M::Command>(Stream::Command)?;
        let events_svc = cx.local::<Event>(Stream::Events)?;
        let events_pub = ipc::publisher(&events_svc, cx.ns, Stream::Events, "bridge")?;
        Ok(RemoteController {
            ns: cx.ns.to_string(),
            _hello_svc: hello_svc,
            hello_pub,
            _events_svc: events_svc,
            events_pub,
            next_refresh_ns: 0,
            command_svc,
            command_pub: None,
            hello_sub: cx.zsub("handshake", 64)?,
            command_sub: cx.zsub("command", cx.queue)?,
            alive_sub: cx.alive_sub("alive/controller")?,
            bound: None,
            bound_at_ns: 0,
            token_seen: false,
            hello_tag: tag::<Handshake>(),
            command_tag: tag::<M::Command>(),
            hello: Counts::default(),
            command: Counts::default(),
            bindings: 0,
            losses: 0,
        })
    }

    fn unbind(&mut self, why: &str) {
        if let Some(r) = self.bound.take() {
            // Dropping the publisher removes it from the plant's command stream:
            // the plant's next check sees its controller lost.
            self.command_pub = None;
            self.losses += 1;
            tracing::warn!(
                "bridge: the remote controller (pid {} there) is gone: {why}; the plant will see it lost",
                r.pid
            );
        }
    }

    fn bind(&mut self, h: &Handshake) -> Result<()> {
        let remote = Remote {
            pid: h.pid,
            publisher_id: h.publisher_id(),
            nonce: h.nonce,
        };
        let p = match ipc::publisher(&self.command_svc, &self.ns, Stream::Command, "bridge") {
            Ok(p) => p,
            Err(e) => {
                // A local controller (or a predecessor not cleaned up yet) holds
                // the one command publisher slot.
                self.hello.send_failures += 1;
                tracing::warn!(
                    "bridge: cannot stand in for the remote controller (pid {} there): {e}",
                    h.pid
                );
                return Ok(());
            }
        };
        let mut local = *h;
        local.pid = std::process::id();
        local.command_publisher_id = split_u128(ipc::publisher_id(&p));
        let _ = ipc::update_connections(&p);
        ipc::send(&self.hello_pub, local)?;
        let _ = ipc::update_connections(&self.hello_pub);
        self.command_pub = Some(p);
        self.bound = Some(remote);
        self.bound_at_ns = now_ns();
        self.bindings += 1;
        self.hello.forwarded += 1;
        let [lo, hi] = split_u128(remote.publisher_id);
        let e = Event {
            service: service_id::BRIDGE,
            kind: event_kind::CONTROLLER_BRIDGED,
            publish_time_ns: now_ns(),
            value: f64::from(local.pid),
            a: [u64::from(h.pid), u64::from(h.runner), lo, hi],
            ..Event::default()
        };
        if let Err(err) = ipc::send(&self.events_pub, e) {
            tracing::warn!("bridge: could not publish controller_bridged: {err}");
        }
        tracing::info!(
            "bridge: the remote controller `{}` (pid {} there, command publisher {:032x}) is announced to the plant as this bridge (pid {})",
            runner_of(h),
            h.pid,
            remote.publisher_id,
            local.pid
        );
        Ok(())
    }
}

impl<M: Machine> Forward for RemoteController<M> {
    fn poll(&mut self, now: u64) -> Result<u64> {
        let mut n = 0;
        if now >= self.next_refresh_ns {
            self.next_refresh_ns = now + REFRESH_NS;
            let _ = ipc::update_connections(&self.events_pub);
        }
        while let Some(s) = self.alive_sub.try_recv() {
            match s.kind() {
                SampleKind::Put => self.token_seen = true,
                SampleKind::Delete => {
                    self.token_seen = false;
                    self.unbind("its liveliness token ended");
                }
            }
        }
        if self.bound.is_some() && !self.token_seen && now > self.bound_at_ns + NO_TOKEN_NS {
            self.unbind("no liveliness token from its side within 3 s of its announcement");
        }
        while let Some(s) = self.hello_sub.try_recv() {
            let Some(h) = decode::<Handshake>(&s, &self.hello_tag, &mut self.hello) else {
                continue;
            };
            if is_not_maglev::<M>(&h) {
                self.hello.undecodable += 1;
                continue;
            }
            let remote = Remote {
                pid: h.pid,
                publisher_id: h.publisher_id(),
                nonce: h.nonce,
            };
            match self.bound {
                // The remote side re-sends its announcement.
                Some(b) if b == remote => {}
                Some(b) => {
                    self.hello.foreign += 1;
                    tracing::warn!(
                        "bridge: ignored an announcement of pid {} there: pid {} is bound",
                        h.pid,
                        b.pid
                    );
                }
                None => {
                    self.bind(&h)?;
                    n += 1;
                }
            }
        }
        while let Some(s) = self.command_sub.try_recv() {
            let att = s.attachment().map(|a| a.to_bytes().into_owned());
            let Some(rest) = att.as_deref().and_then(|a| tag_rest(a, &self.command_tag)) else {
                self.command.wrong_type += 1;
                continue;
            };
            let origin = parse_origin(rest);
            let (Some(b), Some(p)) = (self.bound, self.command_pub.as_ref()) else {
                self.command.foreign += 1;
                continue;
            };
            if origin != Some(b.publisher_id) {
                self.command.foreign += 1;
                continue;
            }
            let Some(c) = M::Command::read_cdr(&s.payload().to_bytes()) else {
                self.command.undecodable += 1;
                continue;
            };
            if ipc::try_send(p, c) {
                self.command.forwarded += 1;
                n += 1;
            } else {
                self.command.send_failures += 1;
            }
        }
        Ok(n)
    }

    fn report(&self) -> Vec<(String, Counts)> {
        vec![
            ("zenoh → handshake (as the bridge)".into(), self.hello),
            ("zenoh → command (bound controller)".into(), self.command),
        ]
    }
}

/// The origin publisher id in the rest of a command's attachment (`;<32 hex>`).
fn parse_origin(rest: &[u8]) -> Option<u128> {
    let hex = rest.strip_prefix(b";")?;
    u128::from_str_radix(std::str::from_utf8(hex).ok()?, 16).ok()
}

/// The sample as a `T`, if its attachment is `T`'s tag; counts what it is not.
fn decode<T: Described>(s: &Sample, tag: &str, counts: &mut Counts) -> Option<T> {
    let ok = s
        .attachment()
        .is_some_and(|a| tag_rest(&a.to_bytes(), tag).is_some_and(<[u8]>::is_empty));
    if !ok {
        counts.wrong_type += 1;
        return None;
    }
    let v = T::read_cdr(&s.payload().to_bytes());
    if v.is_none() {
        counts.undecodable += 1;
    }
    v
}

/// Remote side: the local controller, announced over Zenoh while it lives.
pub struct LocalController<M: Machine> {
    session: zenoh::Session,
    alive_key: String,
    _hello_svc: Factory<Handshake>,
    hello_sub: ipc::Sub<Handshake>,
    command_svc: Factory<M::Command>,
    command_sub: ipc::Sub<M::Command>,
    hello_zpub: ZPub,
    command_zpub: ZPub,
    token: Option<zenoh::liveliness::LivelinessToken>,
    bound: Option<Handshake>,
    /// The controllers forwarded for, shared with the statistics and events routes.
    bound_pids: Arc<crate::route::BoundPids>,
    next_check_ns: u64,
    hello_tag: String,
    /// The bound controller's commands' attachment: tag and its publisher id.
    command_att: String,
    command_tag: String,
    buf: Vec<u8>,
    hello: Counts,
    command: Counts,
}

impl<M: Machine> LocalController<M> {
    /// Creates (or opens) the local handshake and command streams and declares
    /// the Zenoh publishers.
    pub fn new(cx: &Ctx<'_>) -> Result<Self> {
        let hello_svc = cx.local::<Handshake>(Stream::Handshake)?;
        let hello_sub = ipc::subscriber(&hello_svc, cx.ns, Stream::Handshake)?;
        let command_svc = cx.local::<M::Command>(Stream::Command)?;
        let command_sub = ipc::subscriber(&command_svc, cx.ns, Stream::Command)?;
        Ok(LocalController {
            bound_pids: cx.bound.clone(),
            session: cx.session.clone(),
            alive_key: cx.key("alive/controller"),
            _hello_svc: hello_svc,
            hello_sub,
            command_svc,
            command_sub,
            hello_zpub: cx.zpub(Stream::Handshake)?,
            command_zpub: cx.zpub(Stream::Command)?,
            token: None,
            bound: None,
            next_check_ns: 0,
            hello_tag: tag::<Handshake>(),
            command_att: String::new(),
            command_tag: tag::<M::Command>(),
            buf: Vec::with_capacity(256),
            hello: Counts::default(),
            command: Counts::default(),
        })
    }

    fn alive(&self, h: &Handshake) -> bool {
        ipc::has_publisher(&self.command_svc, h.publisher_id()) && rt::process_alive(h.pid)
    }

    fn put_hello(&mut self, h: &Handshake) {
        self.buf.clear();
        h.write_cdr(&mut self.buf);
        put_counted(
            &self.hello_zpub,
            &self.buf,
            &self.hello_tag,
            &mut self.hello,
        );
    }
}

/// Whether `h` is no maglev handshake at all ([`Handshake::validate`]'s first
/// rule). A bridge drops only those: the nonce and the contract are the plant's to
/// judge, and it refuses them loudly, naming what differs.
fn is_not_maglev<M: Machine>(h: &Handshake) -> bool {
    h.refusal(&M::DESC, None) == Some(refusal::NOT_MAGLEV)
}

impl<M: Machine> Forward for LocalController<M> {
    fn poll(&mut self, now: u64) -> Result<u64> {
        let mut n = 0;
        while let Some((h, sender)) = ipc::receive_with_origin(&self.hello_sub)? {
            if is_not_maglev::<M>(&h) {
                self.hello.undecodable += 1;
                continue;
            }
            // As the plant does: the pid claimed is the sender's, and the command
            // publisher announced is on the stream and the announcer's own.
            let origin = maglev_runtime::origin::Origin::of(
                &self._hello_svc,
                &self.command_svc,
                sender,
                &h,
                None,
            );
            if let Err(r) = origin.check(&h) {
                self.hello.foreign += 1;
                tracing::warn!("bridge: refused an announcement: {}", r.detail);
                continue;
            }
            if let Some(b) = self.bound
                && b.publisher_id() != h.publisher_id()
                && self.alive(&b)
            {
                self.hello.foreign += 1;
                tracing::warn!(
                    "bridge: ignored the announcement of pid {}: pid {} is the controller here",
                    h.pid,
                    b.pid
                );
                continue;
            }
            // A successor (its predecessor is dead): end the predecessor's token
            // before declaring one for it, so that the plant side unbinds the
            // predecessor even if this comes before the 100 ms check saw it die.
            if self
                .bound
                .is_some_and(|b| b.publisher_id() != h.publisher_id())
            {
                self.token = None;
            }
            if self.token.is_none() {
                match self
                    .session
                    .liveliness()
                    .declare_token(self.alive_key.clone())
                    .wait()
                {
                    Ok(t) => self.token = Some(t),
                    Err(e) => tracing::warn!("bridge: declaring {}: {e}", self.alive_key),
                }
            }
            self.command_att = format!("{};{:032x}", self.command_tag, h.publisher_id());
            self.bound = Some(h);
            self.bound_pids.add(h.pid);
            tracing::info!(
                "bridge: the controller `{}` (pid {}) announced itself; forwarding its announcement and commands",
                runner_of(&h),
                h.pid
            );
            self.put_hello(&h);
            self.next_check_ns = now + RESEND_NS;
            n += 1;
        }
        if now >= self.next_check_ns {
            self.next_check_ns = now + RESEND_NS;
            if let Some(b) = self.bound {
                if self.alive(&b) {
                    self.put_hello(&b);
                } else {
                    // Ends the liveliness token: the plant side drops its stand-in.
                    self.token = None;
                    self.bound = None;
                    ipc::cleanup_dead_nodes();
                    tracing::warn!(
                        "bridge: the controller (pid {}) is gone; its liveliness token is withdrawn",
                        b.pid
                    );
                }
            }
        }
        while let Some((c, origin)) = ipc::receive_with_origin(&self.command_sub)? {
            if self.bound.map(|b| b.publisher_id()) != Some(origin) {
                self.command.foreign += 1;
                continue;
            }
            self.buf.clear();
            c.write_cdr(&mut self.buf);
            let att = &self.command_att;
            n += u64::from(put_counted(
                &self.command_zpub,
                &self.buf,
                att,
                &mut self.command,
            ));
        }
        Ok(n)
    }

    fn report(&self) -> Vec<(String, Counts)> {
        vec![
            ("handshake → zenoh (the controller here)".into(), self.hello),
            ("command → zenoh (the controller here)".into(), self.command),
        ]
    }
}

/// Plant side: holds `<base>/alive/plant` while the plant publishes sensor frames.
pub struct PlantPresence<M: Machine> {
    session: zenoh::Session,
    key: String,
    sensor_svc: Factory<M::Sensor>,
    token: Option<zenoh::liveliness::LivelinessToken>,
    next_check_ns: u64,
}

impl<M: Machine> PlantPresence<M> {
    /// Watches the plant's sensor stream.
    pub fn new(cx: &Ctx<'_>) -> Result<Self> {
        Ok(PlantPresence {
            session: cx.session.clone(),
            key: cx.key("alive/plant"),
            sensor_svc: cx.local::<M::Sensor>(Stream::Sensor)?,
            token: None,
            next_check_ns: 0,
        })
    }
}

impl<M: Machine> Forward for PlantPresence<M> {
    fn poll(&mut self, now: u64) -> Result<u64> {
        if now < self.next_check_ns {
            return Ok(0);
        }
        self.next_check_ns = now + PLANT_CHECK_NS;
        let alive = ipc::publisher_pid(&self.sensor_svc).is_some_and(rt::process_alive);
        if alive && self.token.is_none() {
            match self
                .session
                .liveliness()
                .declare_token(self.key.clone())
                .wait()
            {
                Ok(t) => self.token = Some(t),
                Err(e) => tracing::warn!("bridge: declaring {}: {e}", self.key),
            }
        } else if !alive && self.token.is_some() {
            tracing::warn!("bridge: the plant is gone; its liveliness token is withdrawn");
            self.token = None;
        }
        Ok(0)
    }

    fn report(&self) -> Vec<(String, Counts)> {
        Vec::new()
    }
}

/// Remote side: whether the plant (behind the other bridge) lives.
pub struct PlantWatch {
    sub: ZSub,
    seen: bool,
    gone: bool,
}

impl PlantWatch {
    /// Subscribes to `<base>/alive/plant`, with the tokens alive now.
    pub fn new(cx: &Ctx<'_>) -> Result<Self> {
        Ok(PlantWatch {
            sub: cx.alive_sub("alive/plant")?,
            seen: false,
            gone: false,
        })
    }

    /// Waits until the plant's token is seen or `deadline_ns` passes (or `stop`).
    pub fn wait_seen(&mut self, deadline_ns: u64, stop: &dyn Fn() -> bool) -> bool {
        while !self.seen && now_ns() < deadline_ns && !stop() {
            let _ = self.poll(now_ns());
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        self.seen
    }
}

impl Forward for PlantWatch {
    fn poll(&mut self, _now: u64) -> Result<u64> {
        while let Some(s) = self.sub.try_recv() {
            match s.kind() {
                SampleKind::Put => self.seen = true,
                SampleKind::Delete => self.gone |= self.seen,
            }
        }
        Ok(0)
    }

    fn report(&self) -> Vec<(String, Counts)> {
        Vec::new()
    }

    fn finished(&self) -> Option<String> {
        self.gone.then(|| {
            "the plant behind the other bridge is gone (its liveliness token ended)".to_string()
        })
    }
}

#[cfg(test)]
mod tests;
