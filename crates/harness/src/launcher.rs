//! `maglev run`: starts the logger, the controller and the plant as child processes
//! connected only by iceoryx2, supervises them, stops them cleanly (SIGINT, then
//! SIGKILL after a grace period) and writes the run's `report.json`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use maglev_runtime::Termination;
use maglev_runtime::config::{Mode, RestartPolicy};

use std::process::Command;

use crate::procs::{
    ControllerEnv, Proc, controller_command, exit_record, random_nonce, service_command, spawn,
    spawn_appending, stop,
};
use maglev_report::run_report::{DeadNodesCleaned, ExitRecord, LauncherRecord, RestartRecord};
use maglev_sim::run::{ConfigRequest, ResolvedRun};

mod cores;
mod folder;
mod peers;
mod watch;

use folder::{claim_namespace, prepare_folder, refuse_a_live_namespace};
use watch::BindWatch;

/// What `maglev run` was asked.
#[derive(Debug, Clone, Default)]
pub struct RunRequest {
    /// The run file and the command line's overrides of it.
    pub config: ConfigRequest,
    /// Output folder; default `runs/<timestamp>-<mode>`.
    pub out: Option<PathBuf>,
    /// Shell command replacing the built-in controller.
    pub controller_cmd: Option<String>,
    /// Grace period between SIGINT and SIGKILL, ms.
    pub grace_ms: u64,
    /// Do not draw a progress bar.
    pub quiet: bool,
    /// Run without the logger (no MCAP; for measuring its effect on the plant).
    pub no_logger: bool,
    /// Run the controller in its own iceoryx2 domain, bridged over Zenoh TCP on
    /// localhost ([`crate::via_zenoh`]).
    pub via_zenoh: bool,
    /// Serve a Foxglove live view of the run ([`maglev_bridge::live`]).
    pub live: Option<maglev_bridge::live::LiveConfig>,
}

/// Resolves the request's configuration ([`maglev_sim::run::resolve`]), with
/// `controller_cmd` as the active controller's program.
pub fn resolve(req: &RunRequest) -> Result<ResolvedRun> {
    let mut config = req.config.clone();
    if config.controller_cmd.is_none() {
        config.controller_cmd.clone_from(&req.controller_cmd);
    }
    maglev_sim::run::resolve(&config)
}

/// Runs `f` on a helper thread and waits at most `limit` for it (`None`: timed out;
/// the thread is left to finish or die with the process).
fn bounded<T: Send + 'static>(limit: Duration, f: fn() -> T) -> Option<T> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    match rx.recv_timeout(limit) {
        Ok(v) => Some(v),
        Err(_) => {
            tracing::warn!("iceoryx2 dead-node clean-up did not finish within {limit:?}");
            None
        }
    }
}

/// `runs/<unix-time>-<label>` below the working directory: where results land
/// without `--out`.
pub fn default_out_dir(label: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from("runs").join(format!("{secs}-{label}"))
}

/// The pids of a run's services, as a supervisor sees them.
#[derive(Debug, Clone, Copy, Default)]
pub struct Pids {
    /// The plant.
    pub plant: u32,
    /// The controller now running (a restarted one has a new pid).
    pub controller: u32,
    /// The logger, if the run has one.
    pub logger: Option<u32>,
}

/// What a [`Supervisor`] sees of a run in progress.
pub struct Live<'a> {
    /// The run folder.
    pub dir: &'a Path,
    /// The resolved configuration.
    pub config: &'a ResolvedRun,
    /// Since the services started.
    pub elapsed: Duration,
    /// The services' processes.
    pub pids: Pids,
    /// The launcher's progress bar (print through it).
    pub bar: &'a indicatif::ProgressBar,
}

/// Something that watches a run from the launcher's main thread (`maglev soak`):
/// its own progress bar, a look at the run every 10 ms, the run ended when it says.
/// `maglev run` uses [`NoSupervisor`].
pub trait Supervisor {
    /// The progress bar of the run (`None`: the launcher's own).
    fn bar(&mut self, _config: &ResolvedRun) -> Option<indicatif::ProgressBar> {
        None
    }
    /// Called about every 10 ms while the services run, from the main thread; return
    /// `true` to end the run now (a planned end, not an interruption).
    fn poll(&mut self, _live: &Live<'_>) -> bool {
        false
    }
    /// Called once when the run's loop ends, before the services are stopped.
    fn end(&mut self) {}
}

/// The supervisor of a plain `maglev run`: nothing beyond the launcher's own.
pub struct NoSupervisor;

impl Supervisor for NoSupervisor {}

/// Runs the three services and returns the report.
pub fn run(req: &RunRequest) -> Result<(PathBuf, maglev_report::run_report::RunReport)> {
    let resolved = resolve(req)?;
    run_resolved(req, &resolved, &mut NoSupervisor)
}

/// [`run`] with a configuration already resolved (and perhaps adjusted: a soak sets
/// its own tick budget and restart policy; it is validated again here) and a
/// supervisor.
pub fn run_resolved(
    req: &RunRequest,
    resolved: &ResolvedRun,
    supervisor: &mut dyn Supervisor,
) -> Result<(PathBuf, maglev_report::run_report::RunReport)> {
    let _claim = claim_namespace(&resolved.run.namespace)?;
    let (_cores, placement) = cores::place(&resolved.rt, resolved.run.mode)?;
    let (dir, config_path) = prepare_folder(req, resolved)?;
    let term = Termination::install().context("installing signal handlers")?;
    maglev_runtime::ipc::quiet_iceoryx();
    // Leftovers of processes that crashed earlier would otherwise linger.
    let cleaned_before = bounded(
        Duration::from_secs(5),
        maglev_runtime::ipc::cleanup_dead_nodes,
    );
    let ns = resolved.run.namespace.clone();
    refuse_a_live_namespace(&ns)?;
    for n in ["plant", "controller", "logger"] {
        let _ = std::fs::remove_file(dir.join(format!("{n}.json")));
    }
    maglev_sim::run::write_machine(&dir, resolved)?;
    // --via-zenoh: the controller's side of the link, with its own files.
    let via = if req.via_zenoh {
        Some(crate::via_zenoh::ViaZenoh::prepare(
            &dir,
            resolved,
            req.live.as_ref(),
            true,
        )?)
    } else {
        None
    };
    let nonce = random_nonce();
    let active = &resolved.controllers.0[resolved.controllers.active()];
    let slot = ControllerSlot {
        req,
        resolved,
        config_path: &config_path,
        ctl_dir: via.as_ref().map_or(dir.clone(), |v| v.remote_dir.clone()),
        nonce,
        domain: via.as_ref().map(|v| v.record.domain.as_str()),
        name: &active.name,
        program: active.command().map(str::to_string),
        role: maglev_runtime::controllers::Role::Active,
        switches_in: false,
    };
    let peer_slots = peers::slots(&slot, &dir)?;
    if via.is_some() && !peer_slots.is_empty() {
        anyhow::bail!(
            "--via-zenoh bridges one controller: shadows and a fallback (`[[controllers]]`, --shadow-cmd, --fallback) run only on the plant's host"
        );
    }
    // `maglev ctl --run DIR` reads it; the plant gets it in its environment.
    let control_key = random_nonce();
    maglev_runtime::files::write_private(&dir.join("control.key"), format!("{control_key}\n"))?;
    let mut children = Children::start(req, &dir, &slot, control_key, via.as_ref())?;
    children.peers = peers::start(&peer_slots, &dir)?;
    let controller_placement = slot.check_placement(&children.controller);
    let mut s = Supervision::new(&ns);
    s.supervise(&dir, &slot, &term, &mut children, supervisor)?;
    let launcher = s.finish(req, &mut children, cleaned_before)?;
    if let Some(v) = &via {
        // The remote side's domain was this run's alone, and its processes ended.
        maglev_runtime::ipc::remove_domain_leftovers(&v.record.domain);
        maglev_runtime::doorbell::remove_domain(&v.record.domain);
    }
    let launcher = LauncherRecord {
        controller_placement,
        placement: Some(placement),
        via_zenoh: via.map(|v| v.record),
        ..launcher
    };
    let launcher_path = dir.join("launcher.json");
    let saved = serde_json::to_string_pretty(&launcher)
        .map_err(anyhow::Error::from)
        .and_then(|t| {
            maglev_runtime::files::write(&launcher_path, t + "\n").map_err(anyhow::Error::from)
        });
    // One builder for every case: the services' statistics files, the recording
    // if there is a usable one, the interval logs and the launcher's record.
    let mut report = maglev_report::files::build(&dir, true, Some(launcher))?;
    if let Err(e) = saved {
        report.write_error.get_or_insert(format!("{e:#}"));
    }
    Ok((dir, report))
}

/// How the run's controller is started, and restarted: every controller,
/// built-in or not, gets the same environment; a program of the user's also gets
/// the `[rt.controller]` core and scheduling of this mode before it starts
/// (memory locking is its runner's job).
struct ControllerSlot<'a> {
    req: &'a RunRequest,
    resolved: &'a ResolvedRun,
    config_path: &'a Path,
    /// Where its statistics and interval logs go (`remote/` with `--via-zenoh`).
    ctl_dir: PathBuf,
    nonce: u64,
    /// Its iceoryx2 domain, when not the launcher's (`--via-zenoh`).
    domain: Option<&'a str>,
    /// Its name in `[[controllers]]`.
    name: &'a str,
    /// Its program; `None` for the built-in.
    program: Option<String>,
    /// Its role. Realtime, on the `[rt.controller]` core: the active one at its
    /// SCHED_FIFO priority, the fallback one below (the active one preempts it),
    /// a shadow at SCHED_OTHER (it never takes the core from either, and adds
    /// nothing to the core's real-time budget) unless it is to become the
    /// active one (`switch_at_tick`: then as the fallback); told in
    /// `MAGLEV_RT_PRIORITY`.
    role: maglev_runtime::controllers::Role,
    /// It has a `switch_at_tick`.
    switches_in: bool,
}

impl ControllerSlot<'_> {
    fn spec(&self) -> maglev_runtime::rt::RtSpec {
        let mut spec = maglev_runtime::config::effective_spec(
            &self.resolved.rt.controller.spec,
            self.resolved.run.mode,
        );
        use maglev_runtime::controllers::Role;
        if spec.priority > 0 {
            spec.priority = match self.role {
                Role::Active => spec.priority,
                Role::Fallback => spec.priority.saturating_sub(1).max(1),
                Role::Shadow if self.switches_in => spec.priority.saturating_sub(1).max(1),
                Role::Shadow => 0,
            };
        }
        spec
    }

    /// The controller's command, and the placement a program of the user's gets.
    fn command(&self) -> Result<(Command, Option<maglev_runtime::rt::ChildPlacement>)> {
        let mut cmd = controller_command(
            self.program.as_deref(),
            &ControllerEnv {
                config: self.config_path,
                namespace: &self.resolved.run.namespace,
                stats: self.ctl_dir.join("controller.json"),
                mode: self.resolved.run.mode,
                hist_dir: &self.ctl_dir,
                nonce: self.nonce,
                domain: self.domain,
                name: self.name,
            },
        )?;
        let spec = self.spec();
        let realtime = self.resolved.run.mode == maglev_runtime::config::Mode::Realtime;
        if self.role != maglev_runtime::controllers::Role::Active && realtime {
            cmd.env("MAGLEV_RT_PRIORITY", spec.priority.to_string());
        }
        let placement = self
            .program
            .as_ref()
            .map(|_| maglev_runtime::rt::child_placer(&spec));
        Ok((cmd, placement))
    }

    /// Where a controller program of the user's landed (with a warning if not
    /// where it asked); `None` for the built-in, which places itself.
    fn check_placement(&self, controller: &Proc) -> Option<maglev_runtime::rt::Placement> {
        self.program.as_ref()?;
        let spec = self.spec();
        let p = maglev_runtime::rt::placement_of(controller.child.id());
        let wanted = match (spec.core, spec.priority) {
            (Some(c), 0) => format!("core {c}, SCHED_OTHER"),
            (Some(c), prio) => format!("core {c}, SCHED_FIFO {prio}"),
            (None, 0) => "unpinned, SCHED_OTHER".to_string(),
            (None, prio) => format!("unpinned, SCHED_FIFO {prio}"),
        };
        let got_fifo = p.sched == "fifo" && i32::from(spec.priority) == p.priority;
        let got_core = spec.core.is_none_or(|c| p.cpus == [c]);
        let got_other = spec.priority == 0 && p.sched == "other";
        if !(got_core && (got_fifo || got_other)) {
            tracing::warn!(
                "the controller program asked for {wanted} but got CPUs {:?}, {} {}",
                p.cpus,
                p.sched,
                p.priority
            );
        }
        Some(p)
    }
}

/// A line above the progress bar, or on stderr when there is no bar to draw (not
/// a terminal), so that a run or soak logged to a file keeps every line.
pub fn say(bar: &indicatif::ProgressBar, line: impl Into<String>) {
    let line = line.into();
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

/// The processes of one run, by their part in it.
struct Children {
    plant: Proc,
    /// None with `--no-logger`.
    logger: Option<Proc>,
    /// The two bridges of `--via-zenoh` (plant side, remote side), or the live
    /// view's of `--live` alone.
    bridges: Vec<Proc>,
    controller: Proc,
    /// The shadows and the fallback, in the order of `[[controllers]]`.
    peers: Vec<Proc>,
}

impl Children {
    /// Starts the plant first (it creates every stream of the namespace; the
    /// logger and the controller open them, with retry, once they exist), then
    /// the logger, the bridges (with `--via-zenoh` before the controller: the
    /// remote one creates the streams the controller opens, once it sees the plant
    /// across) and the controller.
    fn start(
        req: &RunRequest,
        dir: &Path,
        slot: &ControllerSlot<'_>,
        control_key: u64,
        via: Option<&crate::via_zenoh::ViaZenoh>,
    ) -> Result<Self> {
        let resolved = slot.resolved;
        let cfg = slot.config_path.to_string_lossy().to_string();
        let mut plant = service_command("plant")?;
        plant
            .args(["--config", &cfg, "--stats"])
            .arg(dir.join("plant.json"))
            .arg("--hist-dir")
            .arg(dir)
            .arg("--wait-for-subscribers")
            .arg(if req.no_logger { "1" } else { "2" })
            .arg("--launcher-pid")
            .arg(std::process::id().to_string())
            // The nonce in the environment, never on a command line (which every
            // user of the host can read).
            .env("MAGLEV_NONCE", slot.nonce.to_string())
            .env("MAGLEV_CONTROL_KEY", control_key.to_string());
        let plant = spawn("plant", plant, dir, None)?;
        let logger = if req.no_logger {
            None
        } else {
            let mut logger = service_command("logger")?;
            logger
                .args(["--config", &cfg, "--out"])
                .arg(dir)
                .arg("--stats")
                .arg(dir.join("logger.json"))
                .arg("--launcher-pid")
                .arg(std::process::id().to_string());
            Some(spawn("logger", logger, dir, None)?)
        };
        let (controller, placement) = slot.command()?;
        let mut bridges = Vec::new();
        if let Some(v) = via {
            for (name, side) in [
                ("bridge-plant", maglev_bridge::Side::Plant),
                ("bridge-remote", maglev_bridge::Side::Remote),
            ] {
                bridges.push(spawn(name, v.bridge(dir, side)?, dir, None)?);
            }
        } else if let Some(live) = &req.live {
            let cmd = crate::via_zenoh::live_bridge(dir, resolved, live)?;
            bridges.push(spawn("bridge-live", cmd, dir, None)?);
        }
        let controller = spawn("controller", controller, dir, placement)?;
        Ok(Children {
            plant,
            logger,
            bridges,
            controller,
            peers: Vec::new(),
        })
    }

    /// Stops them: the plant first (it owns the clock), then the controller, the
    /// bridges (its final statistics cross them; the remote one first), the
    /// logger last, so that it records everyone's final statistics and stop
    /// events.
    fn stop_in_order(&mut self, grace: Duration) -> Result<()> {
        stop(std::slice::from_mut(&mut self.plant), grace)?;
        stop(std::slice::from_mut(&mut self.controller), grace)?;
        stop(&mut self.peers, grace)?;
        for b in self.bridges.iter_mut().rev() {
            stop(std::slice::from_mut(b), grace)?;
        }
        if let Some(l) = &mut self.logger {
            stop(std::slice::from_mut(l), grace)?;
        }
        Ok(())
    }

    /// How each ended, by name.
    fn exits(&self) -> BTreeMap<String, ExitRecord> {
        std::iter::once(&self.plant)
            .chain(&self.logger)
            .chain(&self.bridges)
            .chain(std::iter::once(&self.controller))
            .chain(&self.peers)
            .map(|p| (p.name.to_string(), exit_record(p)))
            .collect()
    }

    fn pids(&self) -> Pids {
        Pids {
            plant: self.plant.child.id(),
            controller: self.controller.child.id(),
            logger: self.logger.as_ref().map(|l| l.child.id()),
        }
    }
}

/// The launcher's watch over a run, from start to stop.
struct Supervision {
    watch: BindWatch,
    interrupted: bool,
    ended_by_supervisor: bool,
    logger_gone: bool,
    /// Names of the bridges that exited early.
    bridges_gone: Vec<String>,
    /// When the plant wrote its statistics (its loop is done).
    plant_done_at: Option<Instant>,
    early_failure: Option<String>,
    restarts: Vec<RestartRecord>,
    restart_at: Option<Instant>,
    started: Instant,
    /// The live view's address, once its bridge listens (printed once).
    live_url: Option<String>,
}

impl Supervision {
    fn new(ns: &str) -> Self {
        Supervision {
            watch: BindWatch::new(ns),
            interrupted: false,
            ended_by_supervisor: false,
            logger_gone: false,
            bridges_gone: Vec::new(),
            plant_done_at: None,
            early_failure: None,
            restarts: Vec::new(),
            restart_at: None,
            started: Instant::now(),
            live_url: None,
        }
    }

    /// Watches the run until the plant is done, a signal, an early failure or the
    /// supervisor ends it.
    fn supervise(
        &mut self,
        dir: &Path,
        slot: &ControllerSlot<'_>,
        term: &Termination,
        children: &mut Children,
        supervisor: &mut dyn Supervisor,
    ) -> Result<()> {
        let (req, resolved) = (slot.req, slot.resolved);
        let (bar, supervised_bar) = progress_bar(req, resolved, supervisor);
        self.started = Instant::now();
        loop {
            if term.requested() && !self.interrupted {
                self.interrupted = true;
                say(&bar, "maglev run: interrupted, stopping the services");
                break;
            }
            if children.plant.poll()? {
                break;
            }
            self.watch.poll(children.pids().plant);
            for n in std::mem::take(&mut self.watch.notices) {
                say(&bar, format!("maglev run: {n}"));
            }
            if self.controller(resolved, dir, slot, children, &bar)? {
                break;
            }
            if let Some(msg) = peers::poll(&mut children.peers, &self.watch, dir)? {
                say(&bar, format!("maglev run: {msg}"));
                self.early_failure = Some(msg);
                break;
            }
            if self.plant_stuck(req, dir, &bar) {
                break;
            }
            self.early_exits(dir, children, &bar)?;
            if req.live.is_some() {
                self.announce_live(dir, &bar);
            }
            let live = Live {
                dir,
                config: resolved,
                elapsed: self.started.elapsed(),
                pids: children.pids(),
                bar: &bar,
            };
            if supervisor.poll(&live) {
                self.ended_by_supervisor = true;
                break;
            }
            if !supervised_bar {
                if resolved.run.mode == Mode::Realtime {
                    bar.set_position((self.started.elapsed().as_secs_f64() * 1000.0) as u64);
                } else {
                    bar.tick();
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        supervisor.end();
        bar.finish_and_clear();
        self.watch.poll(children.pids().plant);
        Ok(())
    }

    /// The controller slot: reaps the controller as soon as it exits (the plant's
    /// liveness check sees a zombie as alive); one that ends before the plant has
    /// bound it will never drive this run and ends it at once (`true`), with its
    /// status and the tail of its log; a bound one that failed is restarted, from
    /// this (the main) thread so that its parent-death signal lives as long as the
    /// launcher.
    fn controller(
        &mut self,
        resolved: &ResolvedRun,
        dir: &Path,
        slot: &ControllerSlot<'_>,
        children: &mut Children,
        bar: &indicatif::ProgressBar,
    ) -> Result<bool> {
        let exited = children.controller.poll()?;
        if !self.watch.bound && exited {
            let status = children
                .controller
                .status
                .map_or("unknown".to_string(), |s| s.to_string());
            let msg = format!(
                "the controller exited before connecting ({status}); last lines of {}:\n{}",
                dir.join("controller.log").display(),
                maglev_report::files::log_tail(&dir.join("controller.log"), 12)
            );
            say(bar, format!("maglev run: {msg}"));
            self.early_failure = Some(msg);
            return Ok(true);
        }
        let policy = &resolved.run;
        if exited
            && self.restart_at.is_none()
            && policy.controller_restart == RestartPolicy::OnFailure
            && children.controller.status.is_some_and(|s| !s.success())
            && self.restarts.len() < policy.controller_restart_max as usize
            && !dir.join("plant.json").is_file()
        {
            let backoff = Duration::from_millis(policy.controller_restart_backoff_ms);
            say(
                bar,
                format!(
                    "maglev run: the controller failed ({}); restarting it ({} of at most {}) in {} ms",
                    exit_record(&children.controller).describe(),
                    self.restarts.len() + 1,
                    policy.controller_restart_max,
                    backoff.as_millis()
                ),
            );
            self.restart_at = Some(Instant::now() + backoff);
        }
        if self.restart_at.is_some_and(|t| Instant::now() >= t) {
            self.restart_at = None;
            let ended = exit_record(&children.controller);
            let (cmd, placement) = slot.command()?;
            let n = self.restarts.len() + 1;
            let next = spawn_appending("controller", cmd, dir, placement, n)?;
            self.watch.announce_restart(n, &ended, next.child.id());
            self.restarts.push(RestartRecord {
                ended,
                at_s: self.started.elapsed().as_secs_f64(),
                pid: next.child.id(),
            });
            children.controller = next;
        }
        Ok(false)
    }

    /// The plant writes its stats when its loop is done; if it then does not exit
    /// within the grace period, it is stuck in shutdown: stop waiting for it.
    fn plant_stuck(&mut self, req: &RunRequest, dir: &Path, bar: &indicatif::ProgressBar) -> bool {
        if self.plant_done_at.is_none() && dir.join("plant.json").is_file() {
            self.plant_done_at = Some(Instant::now());
        }
        let grace = Duration::from_millis(req.grace_ms.max(100));
        if self.plant_done_at.is_some_and(|t| t.elapsed() > grace) {
            say(
                bar,
                "maglev run: the plant finished but did not exit; stopping it",
            );
            return true;
        }
        false
    }

    /// A service that dies early is reported; the plant copes with a lost
    /// controller on its own (stale ticks, safe state, controller_lost event).
    fn early_exits(
        &mut self,
        dir: &Path,
        children: &mut Children,
        bar: &indicatif::ProgressBar,
    ) -> Result<()> {
        if let Some(l) = &mut children.logger
            && l.poll()?
            && !self.logger_gone
        {
            self.logger_gone = true;
            say(bar, "maglev run: the logger exited early");
        }
        for b in &mut children.bridges {
            if !self.bridges_gone.iter().any(|g| *g == b.name) && b.poll()? {
                self.bridges_gone.push(b.name.to_string());
                let log = dir.join(format!("{}.log", b.name));
                say(
                    bar,
                    format!(
                        "maglev run: the {} exited early ({}); last lines of its log:\n{}",
                        b.name,
                        exit_record(b).describe(),
                        maglev_report::files::log_tail(&log, 6)
                    ),
                );
            }
        }
        Ok(())
    }

    /// Prints the live view's address once its bridge has written it.
    fn announce_live(&mut self, dir: &Path, bar: &indicatif::ProgressBar) {
        if self.live_url.is_some() {
            return;
        }
        let path = dir.join(crate::via_zenoh::LIVE_URL_FILE);
        let Ok(text) = std::fs::read_to_string(&path) else {
            return;
        };
        let url = text.trim();
        if !url.is_empty() {
            say(
                bar,
                format!(
                    "maglev run: live view on {url} (in Foxglove: Open connection, Foxglove WebSocket)"
                ),
            );
            self.live_url = Some(url.to_string());
        }
    }

    /// Stops the run's processes and cleans up after them; the launcher's record
    /// of the run (placement and via-Zenoh filled in by the caller).
    fn finish(
        self,
        req: &RunRequest,
        children: &mut Children,
        cleaned_before: Option<usize>,
    ) -> Result<LauncherRecord> {
        let watch_bound = self.watch.bound;
        // The launcher's ports go now, its iceoryx2 node only once the services
        // are stopped: dropping the node while they run stalled the stop for 5-30 s
        // now and then (docs/decisions.md).
        let node = self.watch.into_node();
        children.stop_in_order(Duration::from_millis(req.grace_ms.max(100)))?;
        drop(node);
        let wall_s = self.started.elapsed().as_secs_f64();
        // A service that crashed (or was SIGKILLed) left its node behind: clean it,
        // but never let a stuck clean-up hang the launcher.
        let cleaned_after = bounded(
            Duration::from_secs(5),
            maglev_runtime::ipc::cleanup_dead_nodes,
        );
        Ok(LauncherRecord {
            exit: children.exits(),
            early_failure: self.early_failure,
            controller_bound: watch_bound,
            controller_placement: None,
            placement: None,
            interrupted: self.interrupted,
            ended_by_supervisor: self.ended_by_supervisor,
            wall_s,
            dead_nodes_cleaned: DeadNodesCleaned {
                before: cleaned_before,
                after: cleaned_after,
            },
            restarts: self.restarts,
            via_zenoh: None,
        })
    }
}

/// The run's progress bar: the supervisor's, a hidden one (`quiet`), or the
/// launcher's own; and whether the supervisor draws it.
fn progress_bar(
    req: &RunRequest,
    resolved: &ResolvedRun,
    supervisor: &mut dyn Supervisor,
) -> (indicatif::ProgressBar, bool) {
    let expected_s = resolved.run.ticks as f64 * resolved.period_s();
    let own_bar = supervisor.bar(resolved);
    let supervised_bar = own_bar.is_some() && !req.quiet;
    let bar = if req.quiet {
        indicatif::ProgressBar::hidden()
    } else if let Some(b) = own_bar {
        b
    } else {
        let b = indicatif::ProgressBar::new((expected_s * 1000.0) as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} {msg} [{bar:40}] {elapsed_precise} / ~{duration_precise}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_message(format!(
            "{} run, {:.1} s simulated",
            resolved.run.mode.as_str(),
            expected_s
        ));
        b
    };
    (bar, supervised_bar)
}
