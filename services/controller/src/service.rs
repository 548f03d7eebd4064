//! The controller runner: the complete controller service for any [`Controller`].
//!
//! [`serve`](crate::serve) is what a Rust controller crate calls from `main`; `maglev controller`
//! runs the built-in PID through the same [`run`]. In order:
//!
//! 1. read the run config (`--config` or `MAGLEV_CONFIG`) and build the controller
//!    (the build closure may allocate, design gains, read its own TOML tables);
//! 2. start the HdrHistogram writer thread, then apply `[rt.controller]` (core,
//!    SCHED_FIFO priority, mlockall, timer slack; lockstep keeps SCHED_OTHER), all
//!    before any port exists: the plant starts its clock soon after the controller
//!    announces itself, so set-up after that would cost ticks;
//! 3. open the plant's streams (the plant creates them; waits up to
//!    `connect_timeout_ms` for them), subscribe to sensor frames, create the one
//!    command publisher;
//! 4. announce itself on the handshake stream: contract version, the type names and
//!    sizes it speaks, the runner, the launcher's nonce (`MAGLEV_NONCE`) and the id of
//!    its command publisher, to which the plant binds it;
//! 5. answer every frame with one command until SIGINT/SIGTERM: between frames it
//!    sleeps until shortly before the next one is due (the plant's publish stamps
//!    are on the same CLOCK_MONOTONIC) and busy-polls the last microseconds, so it
//!    neither spins a whole core under SCHED_FIFO (RT throttling) nor pays an event
//!    wake-up; in lockstep it spins briefly, then sleeps on the namespace's
//!    doorbell until the plant rings ([`maglev_runtime::doorbell`]), and rings the
//!    plant after each command;
//! 6. at the end: final stats and stop event, `.hlog`/`.hgrm` files, the stats JSON.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use maglev_runtime::config::{Mode, RtSection, RunSection};
use maglev_runtime::doorbell::{Side, Waiter};
use maglev_runtime::histlog::HistLog;
use maglev_runtime::ipc::{Factory, IpcNode, Pub, Sub};
use maglev_runtime::service::{Cx, Service};
use maglev_runtime::stats::{ControllerFigures, ControllerStats};
use maglev_runtime::telemetry::Telemetry;
use maglev_runtime::{ipc, now_ns, watchdog};
use maglev_types::MachineKind;
use maglev_types::{
    CommandWire, Handshake, LoopStats, Machine, Stamped, Stream, event_kind, runner, service_id,
};
use serde::Deserialize;

use crate::{BuiltinController, Controller, ControllerConfig, ControllerSettings};

/// The part of a run config file the controller reads.
#[derive(Debug, Clone, Default, Deserialize, serde::Serialize)]
#[serde(default)]
pub struct ControllerFile<CC = ControllerConfig> {
    /// `machine`: the plant the controller speaks to.
    pub machine: MachineKind,
    /// `[run]`.
    pub run: RunSection,
    /// `[controller]`: the machine's built-in controller settings.
    pub controller: CC,
    /// `[rt]`.
    pub rt: RtSection,
}

impl<CC: maglev_runtime::validate::Validate> maglev_runtime::validate::Validate
    for ControllerFile<CC>
{
    fn validate(&self, c: &mut maglev_runtime::validate::Checker) {
        c.table("run", |t| self.run.validate(t));
        c.table("controller", |t| self.controller.validate(t));
        c.table("rt", |t| self.rt.validate(t));
    }
}

/// Options of one controller service run: the command line of `maglev controller`
/// and of every [`serve`](crate::serve)d controller. Each has an environment fallback, which is
/// how `maglev run --controller-cmd` passes them.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ControllerOptions {
    /// Run config file (TOML with [run], [controller], [rt.controller]); defaults
    /// apply without.
    #[arg(long, value_name = "FILE", env = "MAGLEV_CONFIG")]
    pub config: Option<PathBuf>,
    /// iceoryx2 namespace (overrides [run] namespace): services maglev/<NS>/….
    #[arg(long, value_name = "NS", env = "MAGLEV_NAMESPACE")]
    pub namespace: Option<String>,
    /// realtime or lockstep (changes only how the controller waits for frames);
    /// overrides [run] mode.
    #[arg(long, value_enum, env = "MAGLEV_MODE")]
    pub mode: Option<Mode>,
    /// Make any refused real-time request fatal.
    #[arg(long)]
    pub require_rt: bool,
    /// Write the service's stats as JSON to this file at exit.
    #[arg(long, value_name = "PATH", env = "MAGLEV_STATS")]
    pub stats: Option<PathBuf>,
    /// Fault injection for tests: abort the process (no clean-up, like a crash) after
    /// answering this many frames.
    #[arg(long, value_name = "N", hide = true)]
    pub die_after_frames: Option<u64>,
    /// Fault injection for tests: stop cleanly (as on SIGINT) after answering this
    /// many frames.
    #[arg(long, value_name = "N", hide = true)]
    pub exit_after_frames: Option<u64>,
    /// Fault injection for tests: before answering frame N (counting from 0),
    /// sleep `--stall-ms` (a controller that is alive but silent).
    #[arg(long, value_name = "N", hide = true)]
    pub stall_at_frame: Option<u64>,
    /// How long `--stall-at-frame` sleeps, ms.
    #[arg(long, value_name = "MS", default_value_t = 2000, hide = true)]
    pub stall_ms: u64,
    /// Write HdrHistogram interval logs (.hlog) and percentile distributions (.hgrm)
    /// of jitter and execution time into DIR.
    #[arg(long, value_name = "DIR", env = "MAGLEV_HIST_DIR")]
    pub hist_dir: Option<PathBuf>,
    /// The nonce of the launcher that started this controller, sent in the
    /// handshake so that the plant binds this controller and no other (0 or unset:
    /// run by hand, accepted by a plant started without a nonce).
    #[arg(long, value_name = "N", env = "MAGLEV_NONCE")]
    pub nonce: Option<u64>,
    /// This controller's name in the run's `[[controllers]]`: it publishes on the
    /// command stream of that name (`main`: maglev/<NS>/command; any other:
    /// maglev/<NS>/command/<NAME>). Default `main`.
    #[arg(long = "name", value_name = "NAME", env = "MAGLEV_CONTROLLER_NAME")]
    pub run_name: Option<String>,
    /// Realtime: the SCHED_FIFO priority to take instead of `[rt.controller]
    /// priority` (when that asks for SCHED_FIFO); 0: SCHED_OTHER. `maglev run`
    /// gives the fallback one less than the active controller's and a shadow 0,
    /// so that neither takes the core they share from the active one.
    #[arg(long, value_name = "PRIO", env = "MAGLEV_RT_PRIORITY", value_parser = clap::value_parser!(u8).range(0..=99))]
    pub rt_priority: Option<u8>,
}

/// What a controller's build closure gets.
#[derive(Debug)]
pub struct Setup<'a, CC = ControllerConfig> {
    /// `[run]`: mode, namespace, seed, timeouts.
    pub run: &'a RunSection,
    /// `[controller]`: the machine's built-in controller settings (the cone
    /// machine: the PID's, whose `rate_hz`, `nominal` model, `allocation` and
    /// `current_limit_a` any controller may use).
    pub controller: &'a CC,
    /// The whole config file as TOML, for a controller's own tables (empty without
    /// a file).
    pub table: &'a toml::Table,
    /// The config file, if any.
    pub config_path: Option<&'a Path>,
}

/// Loads the controller's tables from `path`, and the whole file as TOML.
pub fn load_file<CC: ControllerSettings>(
    path: Option<&PathBuf>,
) -> Result<(ControllerFile<CC>, toml::Table)> {
    match path {
        None => Ok((ControllerFile::default(), toml::Table::new())),
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            let table: toml::Table =
                toml::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
            // The same loader as every service: parse, then check every range.
            let file = maglev_runtime::validate::load::<ControllerFile<CC>>(Some(p))?;
            Ok((file, table))
        }
    }
}

/// The built-in controller service of the config's machine (`maglev controller`):
/// the cone machine's PID, the MB motor's velocity feedback.
pub fn run_builtin(opts: &ControllerOptions) -> Result<ControllerStats> {
    let kind = maglev_model::registry::machine_of(opts.config.as_deref())?;
    maglev_types::with_machine!(kind, M => {
        run::<M, <M as BuiltinController>::Settings, _, _>(opts, runner::BUILTIN, |s| {
            M::builtin(s.controller).context("building the controller")
        })
    })
}

/// What the controller announces: its runner, its name, the launcher's nonce.
struct Announce<'a> {
    runner_kind: u32,
    name: &'a str,
    nonce: u64,
    /// Its name in the run, which names its command stream.
    run_name: &'a str,
}

/// The controller's ports on the plant's streams.
struct Ports<M: Machine> {
    hello_pub: Pub<Handshake>,
    sensor_svc: Factory<M::Sensor>,
    sensor_sub: Sub<M::Sensor>,
    command_pub: Pub<M::Command>,
    /// The align stream (none behind a bridge, which does not forward it).
    align_sub: Option<Sub<M::Command>>,
    tel: Telemetry,
    hello: Handshake,
}

/// Opens the plant's streams (waiting for them until `deadline`) and creates the
/// command publisher; the announcement (`Ports::hello`) is sent once the
/// controller is placed. On streams of another contract it announces its own at
/// once, so that the plant names both sides.
fn open_ports<M: Machine>(
    node: &IpcNode,
    ns: &str,
    deadline: u64,
    stop: &dyn Fn() -> bool,
    a: &Announce<'_>,
) -> Result<Ports<M>> {
    let hello_svc = ipc::open_existing::<Handshake>(node, ns, Stream::Handshake, deadline, stop)?;
    let hello_pub = ipc::publisher(&hello_svc, ns, Stream::Handshake, "controller")?;
    let opened = ipc::open_existing::<M::Sensor>(node, ns, Stream::Sensor, deadline, stop)
        .and_then(|s| {
            ipc::open_command_stream::<M::Command>(node, ns, a.run_name, deadline, stop)
                .map(|c| (s, c))
        });
    let (sensor_svc, command_svc) = match opened {
        Ok(v) => v,
        Err(e) => {
            if matches!(e, ipc::IpcError::Mismatch { .. }) {
                // Say which contract this controller speaks, so that the plant (and
                // the launcher) report the mismatch naming both sides.
                let hello = Handshake::for_machine(&M::DESC, a.runner_kind, a.name, a.nonce, 0);
                let _ = ipc::send(&hello_pub, hello);
                let _ = ipc::update_connections(&hello_pub);
            }
            return Err(e.into());
        }
    };
    let sensor_sub = ipc::subscriber(&sensor_svc, ns, Stream::Sensor)?;
    let align_sub = match ipc::open_align_stream::<M::Command>(node, ns, a.run_name)? {
        Some(f) => Some(ipc::subscriber(&f, ns, Stream::Command)?),
        None => {
            tracing::info!(
                "controller: no align stream `{}` (a bridged plant): no bumpless transfer",
                maglev_types::align_service_name(ns, a.run_name)
            );
            None
        }
    };
    let tel = Telemetry::open(node, ns, service_id::CONTROLLER, deadline, stop)?;
    // A second controller fails here, with the stream's "already has a publisher".
    let command_pub = ipc::publisher(&command_svc, ns, Stream::Command, "controller")?;
    for r in [
        ipc::update_connections(&command_pub),
        ipc::update_connections(&sensor_sub),
        ipc::update_connections(&hello_pub),
        tel.update_connections(),
    ] {
        if let Err(e) = r {
            tracing::warn!("controller: {e}; the loop will retry on each send");
        }
    }
    let id = ipc::publisher_id(&command_pub);
    let hello = Handshake::for_machine(&M::DESC, a.runner_kind, a.name, a.nonce, id);
    Ok(Ports {
        hello_pub,
        sensor_svc,
        sensor_sub,
        command_pub,
        align_sub,
        tel,
        hello,
    })
}

/// The controller loop's counters.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    /// Frames answered.
    frames: u64,
    /// Tick of the last frame answered.
    last_tick: u64,
    /// Its simulated time, ns.
    last_sim_ns: u64,
    /// Frames skipped (a newer one was queued).
    skipped: u64,
    /// Commands that could not be sent.
    send_failures: u64,
    /// Answers later than a period after the frame's publication (realtime).
    misses: u64,
    /// Publish stamp of the last frame answered, ns.
    last_pub_ns: u64,
}

impl Counts {
    /// The loop statistics now, with the interval's percentiles of `j` and `e`.
    fn loop_stats(&self, j: &HistLog, e: &HistLog) -> LoopStats {
        let mut s = LoopStats {
            tick: self.last_tick,
            sim_time_ns: self.last_sim_ns,
            iterations: self.frames,
            deadline_misses: self.misses,
            overruns: self.skipped,
            published: self.frames,
            ..LoopStats::default()
        };
        j.fill_jitter(&mut s);
        e.fill_exec(&mut s);
        s
    }
}

/// The controller's configuration: its machine's `[controller]` (with the command
/// line's overrides), or, for another machine's config, the defaults with the
/// run's `[run]` and `[rt]`, so that it announces its contract and the plant
/// refuses it naming both sides.
fn load_config<M: Machine, CC: ControllerSettings>(
    opts: &ControllerOptions,
) -> Result<(ControllerFile<CC>, toml::Table)> {
    let machine = maglev_runtime::validate::machine_of(opts.config.as_deref())?;
    let (mut file, table) = if machine.desc().name == M::DESC.name {
        load_file::<CC>(opts.config.as_ref())?
    } else {
        // Another machine's tables: this controller cannot read its [controller];
        // it runs with its defaults up to opening the streams, whose types do not
        // match, and announces its contract there, so that the plant refuses it
        // naming both sides.
        tracing::warn!(
            "controller: this controller speaks to the {} machine, the run config's `machine` is {}",
            M::DESC.name,
            machine.name()
        );
        let mut file = ControllerFile::<CC>::default();
        if let Some(p) = &opts.config {
            let run: maglev_runtime::config::RunAndRt = maglev_runtime::validate::load(Some(p))?;
            file.run = run.run;
            file.rt = run.rt;
        }
        (file, toml::Table::new())
    };
    if let Some(ns) = &opts.namespace {
        file.run.namespace = ns.clone();
    }
    if let Some(m) = opts.mode {
        file.run.mode = m;
    }
    file.run.require_rt |= opts.require_rt;
    file.rt.settle(file.run.mode);
    Ok((file, table))
}

/// Runs the controller service for the controller `build` makes until SIGINT or
/// SIGTERM; `runner_kind` is announced in the handshake
/// ([`maglev_types::runner`]).
pub fn run<M, CC, C, F>(
    opts: &ControllerOptions,
    runner_kind: u32,
    build: F,
) -> Result<ControllerStats>
where
    M: Machine,
    CC: ControllerSettings,
    C: Controller<M>,
    F: FnOnce(&Setup<CC>) -> Result<C>,
{
    let (file, table) = load_config::<M, CC>(opts)?;
    let setup = Setup {
        run: &file.run,
        controller: &file.controller,
        table: &table,
        config_path: opts.config.as_deref(),
    };
    let controller = build(&setup)?;
    let period_ns = period_ns(file.controller.rate_hz())?;
    maglev_runtime::service::serve(&mut ControllerService::<M, CC, C> {
        opts,
        file: &file,
        runner_kind,
        controller,
        period_ns,
        _machine: std::marker::PhantomData,
    })
}

/// A controller service, for the runtime's skeleton.
struct ControllerService<'a, M, CC, C> {
    opts: &'a ControllerOptions,
    file: &'a ControllerFile<CC>,
    runner_kind: u32,
    controller: C,
    period_ns: u64,
    _machine: std::marker::PhantomData<M>,
}

/// What the controller's loop leaves for its final statistics.
struct Ended {
    c: Counts,
    plant_died: Option<u32>,
    /// The controller's own error that stopped the loop.
    failure: Option<String>,
    plant_death_seen_unix_s: Option<f64>,
    hello: Handshake,
}

impl<M, CC, C> Service<2> for ControllerService<'_, M, CC, C>
where
    M: Machine,
    CC: ControllerSettings,
    C: Controller<M>,
{
    type Ports = Ports<M>;
    type Done = Ended;
    type Figures = ControllerFigures;
    type Error = anyhow::Error;
    const NAME: &'static str = "controller";
    const HISTOGRAMS: [&'static str; 2] = ["jitter", "exec"];

    fn hist_dir(&self) -> Option<&Path> {
        self.opts.hist_dir.as_deref()
    }

    fn stats_path(&self) -> Option<&Path> {
        self.opts.stats.as_deref()
    }

    fn rt(&self) -> (maglev_runtime::RtSpec, bool) {
        let run = &self.file.run;
        let mut spec =
            maglev_runtime::config::effective_spec(&self.file.rt.controller.spec, run.mode);
        if let Some(p) = self.opts.rt_priority.filter(|_| spec.priority > 0) {
            spec.priority = p;
        }
        (spec, run.require_rt)
    }

    /// The plant owns every stream: waits for them. A predecessor that crashed
    /// (this may be a restart) still holds the command stream's one publisher
    /// slot until its node is cleaned up.
    fn open(&mut self, cx: &Cx) -> Result<Ports<M>> {
        ipc::cleanup_dead_nodes_logged("controller");
        let run = &self.file.run;
        let deadline = now_ns() + run.connect_timeout_ms.saturating_mul(1_000_000);
        let stop = || cx.term.requested();
        let run_name = self
            .opts
            .run_name
            .clone()
            .unwrap_or_else(|| maglev_types::MAIN_CONTROLLER.to_string());
        if let Some(p) = maglev_types::controller_name_problem(&run_name) {
            anyhow::bail!("--name / MAGLEV_CONTROLLER_NAME: {p}");
        }
        let announce = Announce {
            runner_kind: self.runner_kind,
            name: self.controller.name(),
            nonce: self.opts.nonce.unwrap_or(0),
            run_name: &run_name,
        };
        open_ports::<M>(&cx.node, run.namespace.as_str(), deadline, &stop, &announce)
    }

    fn run(
        &mut self,
        cx: &Cx,
        ports: Ports<M>,
        [mut jitter, mut exec]: [HistLog; 2],
        grant: &maglev_runtime::RtGrant,
    ) -> Result<(Ended, [HistLog; 2])> {
        let Ports {
            hello_pub,
            sensor_svc,
            sensor_sub,
            command_pub,
            align_sub,
            mut tel,
            hello,
        } = ports;
        ipc::send(&hello_pub, hello)
            .context("announcing the controller on the handshake stream")?;
        tel.started(grant);
        let (run, opts, period_ns, term) = (&self.file.run, self.opts, self.period_ns, &cx.term);
        let file = self.file;
        let controller = &mut self.controller;
        let mut c = Counts::default();
        let mut next_housekeeping = now_ns() + 1_000_000_000;
        let spin_ns = file.rt.controller.wait.spin_us.saturating_mul(1000);
        let mut plant_watch = watchdog::watch_publisher(&sensor_svc, "controller");
        let mut plant_died: Option<u32> = None;
        let mut failure: Option<String> = None;
        let mut waiter = Waiter::for_run(run, Side::Controller, "controller");
        let mut wait_since = now_ns();
        while !term.requested() {
            if let Some(w) = plant_watch.as_ref().filter(|w| w.dead()) {
                plant_died = Some(w.pid());
                break;
            }
            // Newest frame; older queued ones are stale (we fell behind) and skipped.
            let mut frame: Option<M::Sensor> = None;
            while let Some(f) = ipc::receive(&sensor_sub)? {
                if frame.is_some() {
                    c.skipped += 1;
                }
                frame = Some(f);
            }
            let now = now_ns();
            if now >= next_housekeeping {
                next_housekeeping = now + 1_000_000_000;
                tel.stats(c.loop_stats(&jitter, &exec));
                // Subscribers that came since (a watcher, a restarted logger): met
                // now, not at the next event's send, between a frame and its answer.
                let _ = tel.update_connections();
                jitter.rotate(now);
                exec.rotate(now);
                if plant_watch.is_none() {
                    plant_watch = watchdog::watch_publisher(&sensor_svc, "controller");
                }
            }
            let Some(f) = frame else {
                if c.frames == 0 {
                    // Until the first frame: keep the announcement reaching the plant (a
                    // subscriber that appeared after it was sent gets it from the
                    // history when the publisher updates its connections).
                    let _ = ipc::update_connections(&hello_pub);
                }
                match run.mode {
                    Mode::Lockstep => lockstep_idle(&mut waiter, wait_since, &sensor_sub),
                    Mode::Realtime => realtime_idle(c.last_pub_ns, period_ns, spin_ns),
                }
                continue;
            };
            let t_recv = now_ns();
            let f_pub = f.publish_time_ns();
            jitter.record(t_recv.saturating_sub(f_pub));
            if opts.stall_at_frame == Some(c.frames) {
                // Fault injection only: alive, answering nothing for a while (a stop
                // request still ends it).
                let until = now_ns() + opts.stall_ms.saturating_mul(1_000_000);
                while now_ns() < until && !term.requested() {
                    std::thread::sleep(std::time::Duration::from_millis(5));
                }
            }
            let aligned = match &align_sub {
                Some(sub) => take_align(&mut *controller, sub)?,
                None => None,
            };
            let mut cmd = crate::answer(controller, &f);
            if let Some(why) = controller.failure() {
                failure = Some(format!("{why} (answering the frame of tick {})", f.tick()));
                break;
            }
            cmd.set_receive_time_ns(t_recv);
            let cmd_pub = now_ns();
            cmd.set_publish_time_ns(cmd_pub);
            if !ipc::try_send(&command_pub, cmd) {
                c.send_failures += 1;
            }
            waiter.ring(Side::Plant);
            if let Some(a) = aligned {
                // After the answer: the event is not what the plant waits for.
                let tick = f.tick();
                let a = [u64::from(a), 0, 0, 0];
                let sim = tick.saturating_mul(period_ns);
                tel.event(event_kind::CONTROLLER_ALIGNED, tick, sim, 0.0, a);
            }
            wait_since = now_ns();
            exec.record(cmd_pub.saturating_sub(t_recv));
            // Realtime only: in lockstep the plant waits for the answer, nothing waits
            // on the clock, and a slow answer is no miss.
            if run.mode == Mode::Realtime && cmd_pub.saturating_sub(f_pub) > period_ns {
                c.misses += 1;
            }
            c.last_pub_ns = f_pub;
            c.last_tick = f.tick();
            c.last_sim_ns = f.tick().saturating_mul(period_ns);
            c.frames += 1;
            if opts.die_after_frames.is_some_and(|n| c.frames >= n) {
                // Simulated crash: no destructors, iceoryx2 resources left behind.
                std::process::abort();
            }
            if opts.exit_after_frames.is_some_and(|n| c.frames >= n) {
                break;
            }
        }
        if let Some(pid) = plant_died {
            tracing::warn!("controller: the plant (pid {pid}) ended (exited or died); stopping");
            tel.event(
                event_kind::PLANT_LOST,
                c.last_tick,
                c.last_sim_ns,
                f64::from(pid),
                [0; 4],
            );
        }
        tel.stats(LoopStats {
            is_final: 1,
            ..c.loop_stats(&jitter, &exec)
        });
        tel.event(
            event_kind::SERVICE_STOP,
            c.last_tick,
            c.last_sim_ns,
            0.0,
            [c.frames, 0, 0, 0],
        );
        if let Some(why) = &failure {
            tracing::error!("controller: {why}; stopping");
        }
        let ended = Ended {
            c,
            plant_died,
            failure,
            plant_death_seen_unix_s: plant_watch.as_ref().and_then(|w| w.died_at_unix_s()),
            hello,
        };
        Ok((ended, [jitter, exec]))
    }

    fn finish(
        &mut self,
        _cx: &Cx,
        Ended {
            c,
            plant_died,
            failure,
            plant_death_seen_unix_s,
            hello,
        }: Ended,
        grant: maglev_runtime::RtGrant,
        p: &[maglev_runtime::Percentiles],
    ) -> Result<ControllerStats> {
        let at = |i: usize| p.get(i).copied().unwrap_or_default();
        let run = &self.file.run;
        let runner_kind = self.runner_kind;
        let controller = &self.controller;
        let extra = ControllerFigures {
            frames_skipped: c.skipped,
            stopped_because: plant_died
                .map(|pid| format!("the plant (pid {pid}) ended (exited or died)")),
            failure,
            plant_death_seen_unix_s,
            send_failures: c.send_failures,
            mode: run.mode.as_str().into(),
            runner: runner::name(runner_kind).into(),
            controller_name: controller.name().into(),
            command_publisher_id: format!("{:032x}", hello.publisher_id()),
            ..ControllerFigures::default()
        };
        let stats = ControllerStats {
            service: "controller".into(),
            pid: std::process::id(),
            rt: grant,
            ticks: c.frames,
            deadline_misses: c.misses,
            overruns: c.skipped,
            period_jitter_ns: at(0),
            exec_ns: at(1),
            extra,
        };
        Ok(stats)
    }
}

/// Before answering a frame: the plant's command to align with, if it sent one
/// (it is about to apply this controller's answers), given to the controller's
/// [`Controller::align`]; whether it aligned (`None`: nothing was sent).
#[inline]
fn take_align<M: Machine, C: Controller<M> + ?Sized>(
    controller: &mut C,
    sub: &Sub<M::Command>,
) -> Result<Option<bool>> {
    let mut aligned = None;
    while let Some(applied) = ipc::receive(sub)? {
        aligned = Some(controller.align(&applied));
    }
    Ok(aligned)
}

/// The control period of `[controller] rate_hz`, ns.
fn period_ns(rate: f64) -> Result<u64> {
    if !(rate.is_finite() && rate > 0.0) {
        anyhow::bail!("[controller] rate_hz must be a positive number, got {rate}");
    }
    Ok((1e9 / rate).round() as u64)
}

/// Realtime: waits for the next frame without spinning a whole period (sleeps
/// to `spin_us` before the frame is due, then spins).
#[inline]
fn realtime_idle(last_pub_ns: u64, period_ns: u64, spin_ns: u64) {
    let now = now_ns();
    let expected = last_pub_ns + period_ns;
    if last_pub_ns == 0 || now > expected + 2 * period_ns {
        // No frame for a while (start-up, plant gone): poll gently.
        maglev_runtime::clock::sleep_until_ns(now + 50_000);
    } else if now + spin_ns < expected {
        maglev_runtime::clock::sleep_until_ns(expected - spin_ns);
    } else {
        std::hint::spin_loop();
    }
}

/// Lockstep: the wait for the next frame, which began at `since`: a spin, then a
/// sleep until the plant rings (the plant publishes a frame only once it has the
/// answer to the last one, so nothing here depends on the clock).
#[inline]
fn lockstep_idle<T: ipc::Payload>(waiter: &mut Waiter, since: u64, frames: &ipc::Sub<T>) {
    if waiter.spin(since) {
        return;
    }
    waiter.arm();
    if ipc::has_samples(frames) {
        waiter.disarm();
    } else {
        waiter.sleep();
    }
}
