//! # maglev-bridge: iceoryx2 ↔ Zenoh for chosen streams of a namespace
//!
//! `maglev bridge` forwards streams of one iceoryx2 namespace to Zenoh key
//! expressions (`<key_prefix>/<stream>`, by default `maglev/<namespace>/<stream>`)
//! and back, so that processes on another host (or in another iceoryx2 domain of
//! this one, `MAGLEV_IOX_DOMAIN`) see them. What crosses is the contract's bytes:
//! each sample as its CDR message (every bit kept, `Described::write_cdr`), with a
//! Zenoh attachment `type name;size;contract version` checked at the receiving
//! end, where a sample of another type, size or contract is dropped and counted,
//! never published.
//!
//! A bridge is on one of two sides (`[bridge] side`): the **plant** side, where
//! the plant runs (it opens the plant's streams), or the **remote** side, where a
//! controller or a viewer runs (it stands in for the plant there, creating the
//! streams). When the controller's `handshake` and `command` cross, the two sides
//! carry the binding and the controller's liveness end to end ([`proxy`]): the
//! plant binds the plant-side bridge as the announced controller, and sees it lost
//! when the remote controller goes.
//!
//! The iceoryx2 side is one thread that polls (`[bridge] poll_us`), not a task
//! paced by an async timer; a sample from Zenoh wakes it at once (the subscribers'
//! callbacks queue it and unpark the thread). Zenoh's runtime threads do the
//! network I/O; `[bridge.rt]` is applied before the session opens, so they share
//! the polling thread's placement. Zenoh is built with the TCP and TLS
//! transports; between hosts the bridges use mutual TLS and access control
//! ([`tls`]), plain TCP only on loopback.
//! Each forwarded sample costs one allocation (Zenoh takes its payload as owned
//! bytes); the iceoryx2 side never blocks. `[bridge.live]` adds a Foxglove live
//! view ([`live`]).

use std::path::PathBuf;

use anyhow::{Result, bail};
use maglev_runtime::config::RunSection;
use maglev_runtime::rt::RtSpec;
use maglev_runtime::validate::{Checker, Validate};
use maglev_types::{Event, Handshake, LoopStats, Machine, Stream};
use serde::{Deserialize, Serialize};

pub mod live;
pub mod proxy;
pub mod route;
mod service;
pub mod tls;

pub use route::{BoundPids, Counts, Ctx, Forward, FromZenoh, PlantPid, ToZenoh, Trust, Wire, tag};

/// How long a stopping bridge keeps forwarding what is still in flight, ms.
pub const DRAIN_MS: u64 = 200;

/// Which side of the link a bridge is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Side {
    /// Where the plant runs: the bridge opens the plant's streams (waiting up to
    /// `[run] connect_timeout_ms` for the plant to create them) and stands in for a
    /// remote controller. The default.
    #[default]
    Plant,
    /// Where a controller or a viewer runs, without a plant: the bridge creates the
    /// namespace's streams (with the plant's settings) and stands in for the plant.
    Remote,
}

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
    /// `plant` (the plant runs on this host) or `remote` (a controller or a viewer
    /// does). Default `plant`.
    pub side: Side,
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
    /// Zenoh link lease, ms: a peer not heard from for this long is gone (its
    /// liveliness tokens end; a crashed process's TCP close ends them at once).
    /// Range: 100 to 60 000. Default 2000 (Zenoh's own default is 10 000).
    pub lease_ms: u64,
    /// `[bridge.rt]`: placement of the bridge (core, SCHED_FIFO priority,
    /// mlockall, timer slack, as in `[rt.*]`), applied before the Zenoh session
    /// opens, so that Zenoh's threads (which do the network I/O) share it with the
    /// polling thread. Default: unpinned, SCHED_OTHER, memory locked, slack 1 ns.
    pub rt: RtSpec,
    /// `[bridge.live]`: a Foxglove WebSocket live view of the local streams
    /// ([`live::LiveConfig`]). Default off.
    pub live: live::LiveConfig,
    /// `[bridge.tls]`: mutual TLS with the other bridge and access control
    /// ([`tls::TlsConfig`]). Required for any non-loopback endpoint. Default none
    /// (plain TCP, loopback only).
    pub tls: Option<tls::TlsConfig>,
}

impl BridgeConfig {
    /// Whether the controller's handshake and commands cross, proxied: on the plant
    /// side both `from-zenoh`, on the remote side both `to-zenoh`.
    pub fn proxies_controller(&self) -> bool {
        let dir = match self.side {
            Side::Plant => Direction::FromZenoh,
            Side::Remote => Direction::ToZenoh,
        };
        let has = |name: &str| {
            self.streams
                .iter()
                .any(|r| r.stream == name && r.direction == dir)
        };
        has("handshake") && has("command")
    }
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
            lease_ms: 2000,
            rt: RtSpec::default(),
            side: Side::Plant,
            live: live::LiveConfig::default(),
            tls: None,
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
        c.int("lease_ms", self.lease_ms, 100, 60_000, " ms");
        c.table("rt", |t| self.rt.validate(t));
        c.table("live", |t| self.live.validate(t));
        let key_ok = self.key_prefix.is_empty()
            || self
                .key_prefix
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-' || ch == '/')
                && self.key_prefix.split('/').all(|seg| !seg.is_empty());
        c.require(
            key_ok,
            "key_prefix",
            format!("{:?}", self.key_prefix),
            "must be empty (maglev/<namespace>) or letters, digits, _ and - in segments joined by single /",
        );
        tls::validate(self, c);
        for (i, r) in self.streams.iter().enumerate() {
            c.require(
                stream_named(&r.stream).is_some(),
                &format!("streams[{i}].stream"),
                format!("{:?}", r.stream),
                "must be sensor, command, truth, stats, events or handshake",
            );
            c.int(&format!("streams[{i}].every"), r.every, 1, 1_000_000, "");
            c.require(
                !self.streams[..i].iter().any(|o| o.stream == r.stream),
                &format!("streams[{i}].stream"),
                format!("{:?}", r.stream),
                "is listed twice: a stream crosses a bridge once, in one direction (both ways would loop)",
            );
        }
        // The controller's binding crosses only as a pair: an announcement without
        // its commands (or commands without the announcement the plant binds) would
        // leave the plant waiting, or refusing every command.
        let (proxy_dir, side) = match self.side {
            Side::Plant => (Direction::FromZenoh, "plant"),
            Side::Remote => (Direction::ToZenoh, "remote"),
        };
        let dir_of = |name: &str| {
            self.streams
                .iter()
                .find(|r| r.stream == name)
                .map(|r| r.direction)
        };
        let (h, cmd) = (dir_of("handshake"), dir_of("command"));
        let dir_name = |d: Direction| match d {
            Direction::ToZenoh => "to-zenoh",
            Direction::FromZenoh => "from-zenoh",
        };
        if (h == Some(proxy_dir)) != (cmd == Some(proxy_dir)) {
            c.require(
                false,
                "streams",
                format!(
                    "handshake {:?}, command {:?}",
                    h.map(dir_name),
                    cmd.map(dir_name)
                ),
                &format!(
                    "on the {side} side, handshake and command cross together, both {}",
                    dir_name(proxy_dir)
                ),
            );
        }
        // The plant's own streams leave the plant side and arrive on the remote
        // side; the other way round nothing would ever cross.
        let plant_dir = match self.side {
            Side::Plant => Direction::ToZenoh,
            Side::Remote => Direction::FromZenoh,
        };
        for r in &self.streams {
            if matches!(r.stream.as_str(), "sensor" | "truth") {
                c.require(
                    r.direction == plant_dir,
                    &format!("streams.{}.direction", r.stream),
                    dir_name(r.direction),
                    &format!(
                        "the plant's {} crosses {} on the {side} side (the plant is {})",
                        r.stream,
                        dir_name(plant_dir),
                        if self.side == Side::Plant {
                            "here"
                        } else {
                            "on the other side"
                        }
                    ),
                );
            }
        }
        for r in &self.streams {
            let every_one = r.every == 1;
            c.require(
                every_one || !matches!(r.stream.as_str(), "handshake" | "command"),
                &format!("streams.{}.every", r.stream),
                r.every,
                "must be 1: a controller's announcement and commands are never decimated",
            );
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

/// The Zenoh configuration of `[bridge]`: mode, endpoints, no multicast scouting
/// (peers find each other through the endpoints, nothing else on the network),
/// and with `[bridge.tls]` mutual TLS and access control on the keys under `base`
/// ([`tls`]).
pub fn zenoh_config(b: &BridgeConfig, base: &str) -> Result<zenoh::Config> {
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
    set(&mut c, "transport/link/tx/lease", b.lease_ms.to_string())?;
    // A peer that is not listening yet (the other bridge starts later) is retried
    // every 100 ms at first, not every second.
    set(&mut c, "connect/retry", "{ period_init_ms: 100 }".into())?;
    if let Some(t) = &b.tls {
        for (k, v) in tls::zenoh_settings(t, b, base)? {
            set(&mut c, &k, v)?;
        }
    }
    Ok(c)
}

/// The Zenoh key base of a namespace: `key_prefix`, or `maglev/<namespace>`.
pub fn key_base(cfg: &BridgeConfig, ns: &str) -> String {
    if cfg.key_prefix.is_empty() {
        format!("maglev/{ns}")
    } else {
        cfg.key_prefix.clone()
    }
}

fn plain<T: Wire>(
    cx: &Ctx<'_>,
    s: Stream,
    r: &Route,
    plant: &Option<PlantPid>,
) -> Result<Box<dyn Forward>> {
    Ok(match r.direction {
        Direction::ToZenoh => {
            let trust = match (cx.side, plant) {
                (Side::Plant, Some(p)) => Trust::Plant(p.clone()),
                (Side::Remote, _) if matches!(s, Stream::Stats | Stream::Events) => {
                    Trust::Controllers(cx.bound.clone())
                }
                _ => Trust::Any,
            };
            Box::new(ToZenoh::<T>::new(cx, s, r.every, trust)?)
        }
        Direction::FromZenoh => Box::new(FromZenoh::<T>::new(cx, s, r.every)?),
    })
}

/// Plant side, with a route to Zenoh: the plant's pid, as the owner of the sensor
/// stream's publisher (what the logger takes for the plant too), for the routes
/// to let only the plant's samples leave the host.
fn plant_pid<M: Machine>(cx: &Ctx<'_>, cfg: &BridgeConfig) -> Result<Option<PlantPid>> {
    let outgoing = cfg
        .streams
        .iter()
        .any(|r| r.direction == Direction::ToZenoh);
    if cx.side != Side::Plant || !outgoing {
        return Ok(None);
    }
    let sensor = cx.local::<M::Sensor>(Stream::Sensor)?;
    Ok(Some(std::rc::Rc::new(move || {
        maglev_runtime::ipc::publisher_pid(&sensor)
    })))
}

/// The routes of `cfg` for the machine `M`. On the plant side, `handshake` and
/// `command` from Zenoh are one [`proxy::RemoteController`] (plus
/// [`proxy::PlantPresence`]); on the remote side, `handshake` and `command` to
/// Zenoh are one [`proxy::LocalController`], and a `sensor` from Zenoh comes
/// with a [`proxy::PlantWatch`]. Every other stream is a plain route.
pub fn routes<M: Machine>(cx: &Ctx<'_>, cfg: &BridgeConfig) -> Result<Vec<Box<dyn Forward>>> {
    let mut out: Vec<Box<dyn Forward>> = Vec::with_capacity(cfg.streams.len() + 2);
    let proxied = cfg.proxies_controller();
    if proxied {
        match cx.side {
            Side::Plant => {
                out.push(Box::new(proxy::RemoteController::<M>::new(cx)?));
                out.push(Box::new(proxy::PlantPresence::<M>::new(cx)?));
            }
            Side::Remote => out.push(Box::new(proxy::LocalController::<M>::new(cx)?)),
        }
    }
    let plant = plant_pid::<M>(cx, cfg)?;
    for r in &cfg.streams {
        let Some(s) = stream_named(&r.stream) else {
            bail!("[bridge] unknown stream {:?}", r.stream);
        };
        if proxied && matches!(s, Stream::Handshake | Stream::Command) {
            continue;
        }
        out.push(match s {
            Stream::Sensor => plain::<M::Sensor>(cx, s, r, &plant)?,
            Stream::Command => plain::<M::Command>(cx, s, r, &plant)?,
            Stream::Truth => plain::<M::Truth>(cx, s, r, &plant)?,
            Stream::Stats => plain::<LoopStats>(cx, s, r, &plant)?,
            Stream::Events => plain::<Event>(cx, s, r, &plant)?,
            Stream::Handshake => plain::<Handshake>(cx, s, r, &plant)?,
        });
    }
    if cfg.live.enabled {
        out.push(Box::new(live::LiveView::<M>::start(cx, &cfg.live)?));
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
    /// Check the config and print what would cross, then exit (nothing is opened).
    #[arg(long)]
    pub check: bool,
}

/// `maglev bridge --check`: loads and validates the config and says what would
/// cross, without opening anything.
pub fn check(opts: &BridgeOptions) -> Result<String> {
    let file = load(opts)?;
    let b = &file.bridge;
    let dir = |d: Direction| match d {
        Direction::ToZenoh => "→ zenoh",
        Direction::FromZenoh => "← zenoh",
    };
    let routes: Vec<String> = b
        .streams
        .iter()
        .map(|r| format!("{} {} (every {})", r.stream, dir(r.direction), r.every))
        .collect();
    Ok(format!(
        "{}: valid. side {}, machine {}, namespace {}, keys {}/<stream>, listen {:?}, connect {:?}; {}{}{}",
        opts.config.display(),
        match b.side {
            Side::Plant => "plant",
            Side::Remote => "remote",
        },
        file.machine.name(),
        file.run.namespace,
        key_base(b, &file.run.namespace),
        b.listen,
        b.connect,
        routes.join(", "),
        if b.proxies_controller() {
            "; the controller's handshake and liveness cross"
        } else {
            ""
        },
        if b.live.enabled {
            format!(
                "; live view on ws://{} at {} Hz",
                b.live.listen, b.live.rate_hz
            )
        } else {
            String::new()
        }
    ))
}

pub(crate) fn load(opts: &BridgeOptions) -> Result<BridgeFile> {
    let mut file = maglev_runtime::validate::load::<BridgeFile>(Some(&opts.config))?;
    if let Some(ns) = &opts.namespace {
        file.run.namespace = ns.clone();
    }
    let base = opts.config.parent().unwrap_or(std::path::Path::new("."));
    if let Some(f) = &mut file.bridge.live.url_file {
        *f = base.join(&*f);
    }
    if let Some(t) = &file.bridge.tls {
        let t = t.resolved(base);
        t.check_files()?;
        file.bridge.tls = Some(t);
    }
    if file.bridge.streams.is_empty() && !file.bridge.live.enabled {
        bail!(
            "{}: [bridge] streams is empty and [bridge.live] is off: nothing to do",
            opts.config.display()
        );
    }
    Ok(file)
}

pub use service::{BridgeServiceStats, run};

#[cfg(test)]
mod tests {
    use super::*;
    use maglev_runtime::ipc;
    use std::time::Duration;
    use zenoh::Wait as _;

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
        // This process publishes the sensor stream: it is the plant, whose
        // samples leave the plant side.
        let se_a =
            ipc::create_stream::<maglev_types::SensorFrame>(&node, &ns_a, Stream::Sensor).unwrap();
        let _se_pub = ipc::publisher(&se_a, &ns_a, Stream::Sensor, "test").unwrap();
        let za = zenoh::open(
            zenoh_config(
                &cfg(std::slice::from_ref(&ep), &[], Direction::ToZenoh),
                "t",
            )
            .unwrap(),
        )
        .wait()
        .unwrap();
        let zb = zenoh::open(zenoh_config(&cfg(&[], &[ep], Direction::FromZenoh), "t").unwrap())
            .wait()
            .unwrap();
        let a_cfg = cfg(&[], &[], Direction::ToZenoh);
        let b_cfg = cfg(&[], &[], Direction::FromZenoh);
        let never = || false;
        let cx = |session, ns, side| Ctx {
            node: &node,
            session,
            ns,
            base: a_cfg.key_prefix.clone(),
            queue: 1024,
            side,
            deadline_ns: maglev_runtime::now_ns() + 2_000_000_000,
            stop: &never,
            waker: std::thread::current(),
            bound: Default::default(),
        };
        let mut a = routes::<maglev_types::Cone>(&cx(&za, &ns_a, Side::Plant), &a_cfg).unwrap();
        let mut b = routes::<maglev_types::Cone>(&cx(&zb, &ns_b, Side::Remote), &b_cfg).unwrap();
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
                r.poll(maglev_runtime::now_ns()).unwrap();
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
                r.poll(maglev_runtime::now_ns()).unwrap();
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
            r.poll(maglev_runtime::now_ns()).unwrap();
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
        let b_events = b[0].report()[0].1;
        assert_eq!(b_events.wrong_type, 1, "{b_events:?}");
        let a_stats = a[1].report()[0].1;
        assert!(a_stats.decimated >= 3, "{a_stats:?}");
    }

    /// On the plant side a sample of a publisher that is not the plant's process
    /// stays home and is counted as foreign; the plant's crosses.
    #[test]
    fn only_the_plant_speaks_from_the_plant_side() {
        ipc::quiet_iceoryx();
        let node = ipc::node("bridge-test").unwrap();
        let c = cfg(&[], &[], Direction::ToZenoh);
        let z = zenoh::open(zenoh_config(&c, "t").unwrap()).wait().unwrap();
        let never = || false;
        let me = std::process::id();
        for (plant, forwarded, foreign) in [(me + 1, 0, 3), (me, 3, 0)] {
            let ns = format!("bridge-trust-{me}-{plant}");
            let ev = ipc::create_stream::<Event>(&node, &ns, Stream::Events).unwrap();
            let ev_pub = ipc::publisher(&ev, &ns, Stream::Events, "test").unwrap();
            let cx = Ctx {
                node: &node,
                session: &z,
                ns: &ns,
                base: c.key_prefix.clone(),
                queue: 16,
                side: Side::Plant,
                deadline_ns: 0,
                stop: &never,
                waker: std::thread::current(),
                bound: Default::default(),
            };
            let trust = Trust::Plant(std::rc::Rc::new(move || Some(plant)));
            let mut r = ToZenoh::<Event>::new(&cx, Stream::Events, 1, trust).unwrap();
            for _ in 0..3 {
                ipc::send(&ev_pub, Event::default()).unwrap();
            }
            r.poll(maglev_runtime::now_ns()).unwrap();
            let counts = r.report()[0].1;
            assert_eq!(counts.forwarded, forwarded, "plant {plant}: {counts:?}");
            assert_eq!(counts.foreign, foreign, "plant {plant}: {counts:?}");
        }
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
            "bridge.listen[0]",
            "bridge.streams[0].stream",
            "bridge.streams[0].every",
        ] {
            assert!(keys.contains(&k), "{k} not in {keys:?}");
        }
    }
}
