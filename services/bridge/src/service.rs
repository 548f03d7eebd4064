//! The bridge as a service of the runtime's skeleton ([`maglev_runtime::service`]):
//! placed first (`[bridge.rt]`, so that the Zenoh threads the session makes share
//! the placement), then [`Service::open`] makes the Zenoh session and the routes
//! (on the remote side, once the plant is seen across the link), [`Service::run`]
//! forwards until stopped and drains what is in flight, and [`Service::finish`]
//! gives its counts per route as [`BridgeStats`].

use std::path::Path;
use std::time::Duration;

use anyhow::{Result, anyhow, bail};
use maglev_runtime::histlog::HistLog;
use maglev_runtime::service::{Cx, Service};
use maglev_runtime::stats::{BridgeStats, RouteReport, ServiceStats};
use maglev_runtime::{Percentiles, RtGrant, RtSpec, now_ns};
use zenoh::Wait as _;

use crate::{
    BridgeFile, BridgeOptions, DRAIN_MS, Direction, Forward, Side, proxy, routes, zenoh_config,
};

/// A bridge's final statistics (`bridge-plant.json`, `bridge-remote.json`,
/// `bridge-live.json`): the common record, its counts per route in `extra`.
pub type BridgeServiceStats = ServiceStats<BridgeStats>;

/// Runs the bridge until SIGINT/SIGTERM (or `--seconds`, or a route that must
/// stop); returns its final statistics (also written to `--stats`).
pub fn run(opts: &BridgeOptions) -> Result<BridgeServiceStats> {
    let file = crate::load(opts)?;
    maglev_runtime::service::serve(&mut BridgeService {
        opts,
        file,
        started_ns: now_ns(),
        passes: 0,
    })
}

/// The bridge, for the skeleton.
struct BridgeService<'a> {
    opts: &'a BridgeOptions,
    file: BridgeFile,
    started_ns: u64,
    /// Polling passes of its loop.
    passes: u64,
}

/// What `open` makes: the Zenoh session and the routes over it.
struct Link {
    session: zenoh::Session,
    routes: Vec<Box<dyn Forward>>,
}

impl Service<0> for BridgeService<'_> {
    type Ports = Link;
    type Done = Vec<RouteReport>;
    type Figures = BridgeStats;
    type Error = anyhow::Error;
    const NAME: &'static str = "bridge";
    const HISTOGRAMS: [&'static str; 0] = [];
    const PLACE_BEFORE_OPEN: bool = true;

    fn stats_path(&self) -> Option<&Path> {
        self.opts.stats.as_deref()
    }

    /// `[bridge.rt]`; a refused request is reported, not fatal.
    fn rt(&self) -> (RtSpec, bool) {
        (self.file.bridge.rt, false)
    }

    fn open(&mut self, cx: &Cx) -> Result<Link> {
        let cfg = &self.file.bridge;
        let ns = self.file.run.namespace.clone();
        let base = crate::key_base(cfg, &ns);
        if crate::tls::plain_tcp(cfg) {
            tracing::warn!(
                "bridge: plain TCP on loopback, no TLS and no authentication: for development on one machine only ([bridge.tls] for anything else)"
            );
        }
        let session = zenoh::open(zenoh_config(cfg, &base)?)
            .wait()
            .map_err(|e| anyhow!("opening the zenoh session: {e}"))?;
        let stop = || cx.term.requested();
        let timeout_ms = self.file.run.connect_timeout_ms;
        let rcx = crate::Ctx {
            node: &cx.node,
            session: &session,
            ns: &ns,
            base,
            queue: cfg.queue,
            side: cfg.side,
            deadline_ns: now_ns() + timeout_ms.saturating_mul(1_000_000),
            stop: &stop,
            waker: std::thread::current(),
            bound: Default::default(),
        };
        let mut all: Vec<Box<dyn Forward>> = Vec::new();
        let sensor_in = cfg
            .streams
            .iter()
            .any(|r| r.stream == "sensor" && r.direction == Direction::FromZenoh);
        if cfg.side == Side::Remote && sensor_in {
            // The local streams appear only once the plant is seen across the link,
            // so that a controller here never starts against a bridge that reaches
            // nothing (and its first events are not sent before the other side
            // listens).
            let mut watch = proxy::PlantWatch::new(&rcx)?;
            if !watch.wait_seen(rcx.deadline_ns, &stop) {
                if cx.term.requested() {
                    return Ok(Link {
                        session,
                        routes: Vec::new(),
                    });
                }
                bail!(
                    "no plant seen across the bridge within {timeout_ms} ms ([run] connect_timeout_ms): \
                     is the plant side's bridge running, with the plant, and reachable at {:?}?",
                    cfg.connect
                );
            }
            tracing::info!(
                "bridge: the plant is seen across the link (key {}/alive/plant)",
                rcx.base
            );
            all.push(Box::new(watch));
        }
        all.extend(maglev_types::with_machine!(self.file.machine, M => routes::<M>(&rcx, cfg))?);
        Ok(Link {
            session,
            routes: all,
        })
    }

    fn run(
        &mut self,
        cx: &Cx,
        Link {
            session,
            mut routes,
        }: Link,
        hists: [HistLog; 0],
        grant: &RtGrant,
    ) -> Result<(Vec<RouteReport>, [HistLog; 0])> {
        log_placement(routes.len(), grant);
        let pause = Duration::from_micros(self.file.bridge.poll_us);
        let end = self
            .opts
            .seconds
            .map(|s| now_ns() + (s.max(0.0) * 1e9) as u64);
        if let Some(why) = self.forward(cx, &mut routes, end, pause)? {
            tracing::warn!("bridge: stopping: {why}");
        }
        drain(&mut routes, pause)?;
        let counts: Vec<RouteReport> = routes
            .iter()
            .flat_map(|r| r.report())
            .map(|(route, counts)| RouteReport { route, counts })
            .collect();
        for r in &counts {
            tracing::info!("bridge: {}: {:?}", r.route, r.counts);
        }
        drop(routes);
        let _ = session.close().wait();
        Ok((counts, hists))
    }

    fn finish(
        &mut self,
        _cx: &Cx,
        routes: Vec<RouteReport>,
        rt: RtGrant,
        _percentiles: &[Percentiles],
    ) -> Result<BridgeServiceStats> {
        let u = maglev_runtime::telemetry::rusage();
        Ok(ServiceStats {
            service: "bridge".into(),
            pid: std::process::id(),
            rt,
            ticks: self.passes,
            extra: BridgeStats {
                routes,
                cpu_s: (u.user_ns + u.sys_ns) as f64 * 1e-9,
                wall_s: now_ns().saturating_sub(self.started_ns) as f64 * 1e-9,
                max_rss_kib: u.max_rss_kib,
                refused_connections: crate::tls::REFUSED.load(std::sync::atomic::Ordering::Relaxed),
                denied_peers: crate::tls::DENIED.load(std::sync::atomic::Ordering::Relaxed),
            },
            ..ServiceStats::default()
        })
    }
}

impl BridgeService<'_> {
    /// Polls every route until a signal, the end of `--seconds`, or a route that
    /// must stop (its reason returned); parks `pause` when nothing came.
    fn forward(
        &mut self,
        cx: &Cx,
        routes: &mut [Box<dyn Forward>],
        end: Option<u64>,
        pause: Duration,
    ) -> Result<Option<String>> {
        while !cx.term.requested() {
            let now = now_ns();
            if end.is_some_and(|e| now >= e) {
                break;
            }
            self.passes += 1;
            let mut n = 0;
            for r in routes.iter_mut() {
                n += r.poll(now)?;
                if let Some(why) = r.finished() {
                    return Ok(Some(why));
                }
            }
            if n == 0 {
                // Woken early by a sample from Zenoh; the iceoryx2 side is polled.
                std::thread::park_timeout(pause);
            }
        }
        Ok(None)
    }
}

/// What is in flight when the stop comes (a controller's final statistics and
/// stop event, sent just before its bridge is stopped) still crosses: the routes
/// are polled for [`DRAIN_MS`] more.
fn drain(routes: &mut [Box<dyn Forward>], pause: Duration) -> Result<()> {
    let drain_end = now_ns() + DRAIN_MS * 1_000_000;
    while now_ns() < drain_end {
        let now = now_ns();
        for r in routes.iter_mut() {
            r.poll(now)?;
        }
        std::thread::sleep(pause);
    }
    Ok(())
}

fn log_placement(n: usize, grant: &RtGrant) {
    tracing::info!(
        "bridge: {n} route(s) up; placement: core {:?}, {} {}, mlocked {}{}",
        grant.core,
        grant.sched,
        grant.priority,
        grant.mlocked,
        if grant.refused.is_empty() {
            String::new()
        } else {
            format!("; refused: {}", maglev_runtime::rt::join(&grant.refused))
        }
    );
}
