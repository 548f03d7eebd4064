//! The plant integrator service: the [`Plant`] behind iceoryx2, paced by the
//! run's mode (see ARCHITECTURE.md, "Timing model").
//!
//! - `realtime`: the plant is the clock master. At each absolute deadline k·T it
//!   applies the newest command (zero-order hold), publishes sensor frame k, integrates
//!   to (k+1)·T, publishes the truth, then busy-polls briefly for the command answering
//!   frame k. A command for tick k that has not arrived by deadline k+1 is a deadline
//!   miss: the previous command is held, and after `safe_state_after_ticks` misses in
//!   a row the plant applies its safe state (zero currents).
//! - `lockstep`: the plant publishes frame k and waits for the command answering it
//!   before integrating to k+1, so the run is bit-exact for a seed.
//!
//! The plant owns the namespace: it creates every stream with `create()` and
//! refuses to start if one exists already (naming the attributes that differ). It
//! starts its clock only once a controller has announced itself on the handshake
//! stream with the launcher's nonce and a matching contract; from then on it applies
//! commands only from that controller's command publisher (the publisher id in each
//! sample's header): any other publisher's command is rejected and counted. Every
//! applied command is checked first: a non-finite value rejects it (handled like a
//! missed command), currents beyond the thermal limit are scaled down as a vector.
//!
//! Nothing in the loop allocates, locks, formats or does I/O: histograms are
//! preallocated, samples are copied into loaned shared memory, the digest hashes a
//! stack array.

//!
//! The service in four files: this one (options, the run file, the sequence),
//! [`connect`] (the streams and the controller's binding), `tick` (the loop's
//! state and the realtime loop), `lockstep` (the lockstep loop) and `finish` (the
//! final statistics).

mod connect;
mod control;
mod fallback;
mod finish;
mod lockstep;
mod misses;
mod peers;
mod switch;
mod tick;

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use maglev_runtime::config::{Mode, RtSection, RunSection};
use maglev_runtime::histlog::HistLog;
use maglev_runtime::service::{Cx, Service, serve};
use maglev_runtime::stats::PlantStats;
use maglev_runtime::telemetry::Telemetry;
use maglev_runtime::{ipc, now_ns};
use maglev_types::{MachineKind, service_id};
use serde::Deserialize;

use crate::PlantModel;

/// The part of a run config file the plant reads.
#[derive(Debug, Clone, Default, Deserialize, serde::Serialize)]
#[serde(default)]
pub struct PlantFile<C> {
    /// `machine`: which plant model `[plant]` configures.
    pub machine: MachineKind,
    /// `[run]`.
    pub run: RunSection,
    /// `[plant]`: the model's configuration.
    pub plant: C,
    /// `[rt]`.
    pub rt: RtSection,
    /// `[[controllers]]`: the controllers the plant binds, by name and role.
    pub controllers: maglev_runtime::controllers::Controllers,
}

/// Options of one plant service run: the command line of `maglev plant`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PlantOptions {
    /// Run config file (TOML with `[run]`, `[plant]`, `[rt.plant]`); defaults apply without.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// iceoryx2 namespace (overrides `[run] namespace`): services `maglev/NS/…`.
    #[arg(long, value_name = "NS")]
    pub namespace: Option<String>,
    /// Control ticks to run, 100 µs each at 10 kHz (overrides [run] ticks).
    #[arg(long)]
    pub ticks: Option<u64>,
    /// realtime (the plant is the clock master) or lockstep (waits for each
    /// command); overrides [run] mode.
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Seed of every random source (overrides [run] seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Make any refused real-time request (affinity, SCHED_FIFO, mlockall) fatal.
    #[arg(long)]
    pub require_rt: bool,
    /// Write the service's stats as JSON to this file at exit.
    #[arg(long, value_name = "PATH")]
    pub stats: Option<PathBuf>,
    /// Sensor subscribers (controller, logger) to wait for before starting the clock.
    #[arg(long, default_value_t = 1)]
    pub wait_for_subscribers: usize,
    /// Write HdrHistogram interval logs (.hlog) and percentile distributions (.hgrm)
    /// of jitter, execution time and the closed-loop latencies into DIR
    /// (`plant-latency`: frame publish to the plant seeing the command; `plant-response`:
    /// frame publish to the controller's command publish, from the command's stamp;
    /// `plant-hop`: command publish to the plant seeing it, measured while the plant
    /// was polling).
    #[arg(long, value_name = "DIR")]
    pub hist_dir: Option<PathBuf>,
    /// Bind only a controller whose handshake carries this nonce. The launcher
    /// gives the plant and the controller the same number in the environment
    /// (MAGLEV_NONCE), never on a command line, which every user can read. Unset:
    /// any nonce.
    #[arg(long, value_name = "N", env = "MAGLEV_NONCE", hide_env_values = true)]
    pub nonce: Option<u64>,
    /// The run's launcher: bind only a controller that is this process or one of
    /// its descendants (`maglev run` gives its own pid): a process started
    /// elsewhere is refused
    /// (`not_of_this_run`) whatever it announces. Unset: any process, still
    /// checked for its own pid and command publisher.
    #[arg(long, value_name = "PID")]
    pub launcher_pid: Option<u32>,
    /// Take a control request (`maglev ctl`) only with this key. The launcher
    /// writes it to `DIR/control.key` (mode 0600) and gives it to the plant in
    /// the environment (MAGLEV_CONTROL_KEY), never on a command line. Unset: any
    /// key, the requester still checked for its own pid.
    #[arg(
        long,
        value_name = "N",
        env = "MAGLEV_CONTROL_KEY",
        hide_env_values = true
    )]
    pub control_key: Option<u64>,
    /// Fault injection for the tests of the verdict path: publish a NaN position in
    /// the truth of tick N (the state itself stays finite). Hidden.
    #[arg(long, value_name = "N", hide = true, env = "MAGLEV_INJECT_NAN_AT_TICK")]
    pub inject_nan_at_tick: Option<u64>,
}

impl<C: maglev_runtime::validate::Validate> maglev_runtime::validate::Validate for PlantFile<C> {
    fn validate(&self, c: &mut maglev_runtime::validate::Checker) {
        c.table("run", |t| self.run.validate(t));
        c.table("plant", |t| self.plant.validate(t));
        c.table("rt", |t| self.rt.validate(t));
        self.controllers.validate(c);
    }
}

/// Loads `machine`, `[run]`, `[plant]`, `[rt]` from `path` (missing tables take
/// defaults) and checks every range, with the loader every service shares.
pub fn load_file<C: crate::ModelConfig>(path: Option<&PathBuf>) -> Result<PlantFile<C>> {
    Ok(maglev_runtime::validate::load::<PlantFile<C>>(
        path.map(PathBuf::as_path),
    )?)
}

/// Wall-clock interval of the histogram logs and loop statistics, ns.
pub(crate) const HOUSEKEEPING_NS: u64 = 1_000_000_000;
/// While in the safe state: how often the plant checks whether the controller is
/// gone and whether a successor announced itself, ns.
pub(crate) const CONTROLLER_CHECK_NS: u64 = 10_000_000;
/// "Levitated" after a fault: the CM within this distance of the centred pose
/// radially and axially, and the shaft within it at the touchdown planes, m.
pub const RELEVITATED_WITHIN_M: f64 = 1e-4;
/// ... for this long without a break, s.
pub const RELEVITATED_FOR_S: f64 = 0.05;
/// Re-levitation times kept for the report.
pub(crate) const MAX_RELEVITATIONS: usize = 64;

/// Least time between two events of one rejection kind, ns (the first is always
/// published; a flood of bad commands must not flood the events stream).
pub(crate) const REJECTION_EVENT_GAP_NS: u64 = 1_000_000_000;

/// Runs the plant service until its ticks are done or SIGINT/SIGTERM; returns its
/// stats (also written to `opts.stats`). The config's `machine` picks the model.
pub fn run(opts: &PlantOptions) -> Result<PlantStats> {
    let kind = crate::registry::machine_of(opts.config.as_deref())?;
    crate::with_model!(kind, M => run_model::<M>(opts))
}

/// [`run`] for the plant model `M`.
pub fn run_model<M: PlantModel>(opts: &PlantOptions) -> Result<PlantStats> {
    let file = load_run::<M::Config>(opts)?;
    let plant = M::new(&file.plant, file.run.seed).context("building the plant model")?;
    serve(&mut PlantService {
        opts,
        file,
        plant: Some(plant),
    })
}

/// The plant service of the model `M`, for the runtime's skeleton.
struct PlantService<'a, M: PlantModel> {
    opts: &'a PlantOptions,
    file: PlantFile<M::Config>,
    /// Taken by the loop.
    plant: Option<M>,
}

impl<M: PlantModel> Service<5> for PlantService<'_, M> {
    type Ports = (connect::Streams<M>, connect::Ports<M>, Telemetry);
    type Done = PlantStats;
    type Figures = maglev_runtime::stats::PlantFigures;
    type Error = anyhow::Error;
    const NAME: &'static str = "plant";
    const HISTOGRAMS: [&'static str; 5] = ["jitter", "exec", "latency", "response", "hop"];

    fn hist_dir(&self) -> Option<&std::path::Path> {
        self.opts.hist_dir.as_deref()
    }

    fn stats_path(&self) -> Option<&std::path::Path> {
        self.opts.stats.as_deref()
    }

    fn rt(&self) -> (maglev_runtime::RtSpec, bool) {
        let run = &self.file.run;
        let spec = maglev_runtime::config::effective_spec(&self.file.rt.plant.spec, run.mode);
        (spec, run.require_rt)
    }

    fn open(&mut self, cx: &Cx) -> Result<Self::Ports> {
        let ns = self.file.run.namespace.as_str();
        let (streams, ports) = connect::create_streams::<M>(&cx.node, ns, &self.file.controllers)?;
        let tel = Telemetry::with(&streams.stats, &streams.events, ns, service_id::PLANT)?;
        Ok((streams, ports, tel))
    }

    fn run(
        &mut self,
        cx: &Cx,
        (streams, ports, mut tel): Self::Ports,
        hists: [HistLog; 5],
        grant: &maglev_runtime::RtGrant,
    ) -> Result<(PlantStats, [HistLog; 5])> {
        let run = &self.file.run;
        let plant = self
            .plant
            .take()
            .context("the plant service runs its loop once")?;
        tel.started(grant);
        let bound =
            connect::wait_for_controllers(&streams, &ports, &mut tel, &cx.term, self.opts, run)?;
        let mut lp = tick::Loop::start(
            run, plant, ports, &streams, &cx.term, tel, hists, bound, self.opts,
        )?;
        let started = now_ns();
        match run.mode {
            Mode::Realtime => lp.realtime(lp.period_ns, self.file.rt.plant.wait)?,
            Mode::Lockstep => lp.lockstep()?,
        }
        Ok(finish::stats(lp, started, now_ns()))
    }

    fn finish(
        &mut self,
        _cx: &Cx,
        done: PlantStats,
        grant: maglev_runtime::RtGrant,
        percentiles: &[maglev_runtime::Percentiles],
    ) -> Result<PlantStats> {
        // A participant that died (a SIGKILLed launcher, a crashed controller)
        // still holds its ports: the streams' owner removes them, so that nothing
        // of the namespace outlives the run.
        ipc::cleanup_dead_nodes_logged("plant");
        Ok(finish::with_percentiles(done, grant, percentiles))
    }
}

/// The run file of `opts` with the command line's overrides applied.
fn load_run<C: crate::ModelConfig>(opts: &PlantOptions) -> Result<PlantFile<C>> {
    let mut file = load_file::<C>(opts.config.as_ref())?;
    let r = &mut file.run;
    if let Some(ns) = &opts.namespace {
        r.namespace = ns.clone();
    }
    if let Some(t) = opts.ticks {
        r.ticks = t;
    }
    if let Some(m) = opts.mode {
        r.mode = m;
    }
    let mode = r.mode;
    if let Some(s) = opts.seed {
        r.seed = s;
    }
    r.require_rt |= opts.require_rt;
    r.check_given(&[
        ("--namespace", "run.namespace", opts.namespace.is_some()),
        ("--ticks", "run.ticks", opts.ticks.is_some()),
        ("--seed", "run.seed", opts.seed.is_some()),
    ])
    .map_err(anyhow::Error::msg)?;
    file.rt.settle(mode);
    Ok(file)
}

/// Fails unless `path` exists (for config files given on the command line).
pub fn require_file(path: &std::path::Path) -> Result<()> {
    if !path.is_file() {
        bail!("config file {} does not exist", path.display());
    }
    Ok(())
}
