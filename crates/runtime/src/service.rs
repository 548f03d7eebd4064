//! The lifecycle every service shares, in one place: a service is a [`Service`]
//! (its ports, its loop, its final figures) and [`serve`] runs it in the one
//! order they all follow:
//!
//! 1. the allocator's fixed mmap threshold ([`rt::fixed_mmap_threshold`]), the
//!    termination handler (SIGINT, SIGTERM) and a quiet iceoryx2;
//! 2. its iceoryx2 node, `maglev-<name>`;
//! 3. [`Service::open`]: its streams and ports (the plant creates the streams of
//!    its namespace, everybody else waits for them);
//! 4. its histograms ([`HistLogs::start_set`]): the writer thread starts before
//!    this thread turns SCHED_FIFO;
//! 5. the RT set-up ([`rt::apply`]) of [`Service::rt`] (first of all, before
//!    step 3, for a service that says [`Service::PLACE_BEFORE_OPEN`]);
//! 6. [`Service::run`]: announcing itself, the loop, its last statistics and stop
//!    event on the streams;
//! 7. the histograms finished (their whole-run percentiles), then
//!    [`Service::finish`]: the final statistics, written where `--stats` says
//!    ([`ServiceStats::save`]).

use std::path::Path;

use serde::Serialize;

use crate::histlog::{HistLog, HistLogError, HistLogs};
use crate::ipc::{self, IpcError, IpcNode};
use crate::rt::{self, RtGrant, RtRefused, RtSpec};
use crate::stats::{ServiceStats, StatsWriteError};
use crate::{Percentiles, Termination, now_ns};

/// What the skeleton made for a service before its hooks run.
pub struct Cx {
    /// Set by SIGINT or SIGTERM.
    pub term: Termination,
    /// The service's iceoryx2 node.
    pub node: IpcNode,
}

/// A service with `H` histograms: its hooks, called by [`serve`] in order.
pub trait Service<const H: usize> {
    /// Its ports (and anything else `open` makes that its loop takes).
    type Ports;
    /// What its loop leaves for [`Service::finish`].
    type Done;
    /// Its own figures in its final statistics.
    type Figures: Serialize;
    /// Its errors (every step's error converts into it).
    type Error: From<IpcError>
        + From<HistLogError>
        + From<RtRefused>
        + From<StatsWriteError>
        + From<std::io::Error>;

    /// `plant`, `controller`, `logger`, `bridge`: its node is `maglev-<NAME>`.
    const NAME: &'static str;
    /// Its histograms, by name (`jitter`, `exec`, …).
    const HISTOGRAMS: [&'static str; H];
    /// Whether its RT placement is applied before [`Service::open`], not after
    /// its histograms start: for a service whose `open` makes threads that must
    /// share its placement (the bridge: the Zenoh session's runtime). Its
    /// histograms' writer thread then shares it too. Default: after.
    const PLACE_BEFORE_OPEN: bool = false;

    /// Where its interval logs go (default: nowhere).
    fn hist_dir(&self) -> Option<&Path> {
        None
    }
    /// Where its final statistics go (default: nowhere).
    fn stats_path(&self) -> Option<&Path> {
        None
    }
    /// The RT placement it asks for, and whether a refused request is fatal.
    fn rt(&self) -> (RtSpec, bool);
    /// Opens its streams and ports.
    fn open(&mut self, cx: &Cx) -> Result<Self::Ports, Self::Error>;
    /// Announces itself, runs its loop until done or told to stop, publishes its
    /// last statistics; returns what `finish` needs and the histograms.
    fn run(
        &mut self,
        cx: &Cx,
        ports: Self::Ports,
        hists: [HistLog; H],
        grant: &RtGrant,
    ) -> Result<(Self::Done, [HistLog; H]), Self::Error>;
    /// Its final statistics, from what the loop left and the whole-run
    /// percentiles of its histograms (in the order of [`Service::HISTOGRAMS`]).
    fn finish(
        &mut self,
        cx: &Cx,
        done: Self::Done,
        grant: RtGrant,
        percentiles: &[Percentiles],
    ) -> Result<ServiceStats<Self::Figures>, Self::Error>;
}

/// Runs `service` through its whole life; returns its final statistics (also
/// written to its [`Service::stats_path`]).
pub fn serve<S: Service<H>, const H: usize>(
    service: &mut S,
) -> Result<ServiceStats<S::Figures>, S::Error> {
    rt::fixed_mmap_threshold(S::NAME);
    let term = Termination::install()?;
    ipc::quiet_iceoryx();
    let node = ipc::node(&format!("maglev-{}", S::NAME))?;
    let cx = Cx { term, node };
    let (spec, require) = service.rt();
    let early = if S::PLACE_BEFORE_OPEN {
        Some(rt::apply(S::NAME, &spec, require)?)
    } else {
        None
    };
    let ports = service.open(&cx)?;
    let (logs, hists) = HistLogs::start_set(S::NAME, S::HISTOGRAMS, service.hist_dir(), now_ns())?;
    let grant = match early {
        Some(g) => g,
        None => rt::apply(S::NAME, &spec, require)?,
    };
    let (done, hists) = service.run(&cx, ports, hists, &grant)?;
    let percentiles = logs.finish(hists.into(), now_ns())?;
    let stats = service.finish(&cx, done, grant, &percentiles)?;
    Ok(stats.save(service.stats_path())?)
}
