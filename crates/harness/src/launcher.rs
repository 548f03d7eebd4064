//! `maglev run`: starts the logger, the controller and the plant as child processes
//! connected only by iceoryx2, supervises them, stops them cleanly (SIGINT, then
//! SIGKILL after a grace period) and writes the run's `report.json`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use maglev_runtime::Termination;
use maglev_runtime::config::{Mode, RestartPolicy};
use serde_json::json;

use crate::procs::{
    ControllerEnv, controller_command, exit_record, random_nonce, service_command, spawn,
    spawn_appending, stop,
};
use maglev_report::run_report::{ExitRecord, LauncherRecord, RestartRecord};
use maglev_sim::run::{ConfigRequest, ResolvedRun};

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

/// Resolves the request's configuration ([`maglev_sim::run::resolve`]).
pub fn resolve(req: &RunRequest) -> Result<ResolvedRun> {
    maglev_sim::run::resolve(&req.config)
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

/// The launcher on the events stream: watches the plant's events for the moment it
/// binds a controller (the stream keeps its recent history), and publishes its own
/// (a controller restart) for the logger to record.
struct BindWatch {
    namespace: String,
    node: Option<iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>>,
    sub: Option<maglev_runtime::ipc::Sub<maglev_types::Event>>,
    publisher: Option<maglev_runtime::ipc::Pub<maglev_types::Event>>,
    bound: bool,
}

impl BindWatch {
    fn new(namespace: &str) -> Self {
        BindWatch {
            namespace: namespace.to_string(),
            node: maglev_runtime::ipc::node("maglev-launcher").ok(),
            sub: None,
            publisher: None,
            bound: false,
        }
    }

    /// Looks for the events stream (once the plant created it) and the bind event.
    fn poll(&mut self) {
        use maglev_types::{Stream, event_kind, service_id};
        if self.bound {
            return;
        }
        if self.sub.is_none()
            && let Some(node) = &self.node
        {
            let now = maglev_runtime::now_ns();
            if let Ok(f) = maglev_runtime::ipc::open_existing::<maglev_types::Event>(
                node,
                &self.namespace,
                Stream::Events,
                now,
                &|| true,
            ) {
                self.sub =
                    maglev_runtime::ipc::subscriber(&f, &self.namespace, Stream::Events).ok();
                self.publisher =
                    maglev_runtime::ipc::publisher(&f, &self.namespace, Stream::Events, "launcher")
                        .ok();
            }
        }
        if let Some(sub) = &self.sub {
            while let Ok(Some(e)) = maglev_runtime::ipc::receive(sub) {
                if e.service == service_id::PLANT && e.kind == event_kind::CONTROLLER_BOUND {
                    self.bound = true;
                }
            }
        }
    }
}

impl BindWatch {
    /// Publishes `controller_restarted` (restart `n`, how the previous process
    /// ended, the new pid); the run goes on if it cannot.
    fn announce_restart(&self, n: usize, ended: &ExitRecord, pid: u32) {
        use maglev_types::{Event, event_kind, service_id};
        let Some(p) = &self.publisher else {
            return;
        };
        let code = ended
            .code
            .and_then(|c| u64::try_from(c).ok())
            .unwrap_or(u64::MAX);
        let signal = ended
            .signal
            .and_then(|s| u64::try_from(s).ok())
            .unwrap_or(0);
        let e = Event {
            service: service_id::LAUNCHER,
            kind: event_kind::CONTROLLER_RESTARTED,
            publish_time_ns: maglev_runtime::now_ns(),
            value: f64::from(pid),
            a: [n as u64, code, signal, 0],
            ..Event::default()
        };
        if let Err(err) = maglev_runtime::ipc::send(p, e) {
            tracing::warn!("could not publish the controller restart: {err}");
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
#[expect(
    clippy::too_many_lines,
    reason = "to be split (issue 19): over the 150-line limit"
)]
pub fn run_resolved(
    req: &RunRequest,
    resolved: &ResolvedRun,
    supervisor: &mut dyn Supervisor,
) -> Result<(PathBuf, maglev_report::run_report::RunReport)> {
    maglev_sim::run::validate(resolved, req.config.file.as_deref())?;
    if let Some(l) = &req.live {
        let v = maglev_runtime::validate::check(l, "--live");
        if !v.is_empty() {
            let msgs: Vec<String> = v.iter().map(|x| x.to_string()).collect();
            bail!("the live view: {}", msgs.join("; "));
        }
    }
    let dir = match &req.out {
        Some(d) => d.clone(),
        None => default_out_dir(resolved.run.mode.as_str()),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, toml::to_string_pretty(resolved)?)
        .with_context(|| format!("writing {}", config_path.display()))?;
    let term = Termination::install().context("installing signal handlers")?;
    maglev_runtime::ipc::quiet_iceoryx();
    // Leftovers of processes that crashed earlier would otherwise linger.
    let cleaned_before = bounded(
        Duration::from_secs(5),
        maglev_runtime::ipc::cleanup_dead_nodes,
    );
    let ns = resolved.run.namespace.clone();
    // A namespace belongs to one run: refuse a live one before starting anything.
    if let Ok(node) = maglev_runtime::ipc::node("maglev-launcher") {
        let users = maglev_runtime::ipc::namespace_users(&node, &ns);
        if !users.is_empty() {
            let list: Vec<String> = users
                .iter()
                .map(|(svc, who)| {
                    if who.is_empty() {
                        format!("{svc} (no live process attached)")
                    } else {
                        format!("{svc} used by {}", who.join(", "))
                    }
                })
                .collect();
            bail!(
                "namespace `{ns}` is in use, refusing to start a second run on it: {}; choose another --namespace or stop that run",
                list.join("; ")
            );
        }
    }
    let cfg = config_path.to_string_lossy().to_string();
    let stats = |n: &str| dir.join(format!("{n}.json"));
    for n in ["plant", "controller", "logger"] {
        let _ = std::fs::remove_file(stats(n));
    }

    maglev_sim::run::write_machine(&dir, resolved)?;
    // The plant first: it creates every stream of the namespace; the logger and the
    // controller open them (with retry) once they exist.
    let nonce = random_nonce();
    let mut procs = Vec::new();
    let mut plant = service_command("plant")?;
    plant
        .args(["--config", &cfg, "--stats"])
        .arg(stats("plant"))
        .arg("--hist-dir")
        .arg(&dir)
        .arg("--wait-for-subscribers")
        .arg(if req.no_logger { "1" } else { "2" })
        .arg("--nonce")
        .arg(nonce.to_string());
    procs.push(spawn("plant", plant, &dir, None)?);
    let plant_ix = 0;
    let logger_ix = if req.no_logger {
        None
    } else {
        let mut logger = service_command("logger")?;
        logger
            .args(["--config", &cfg, "--out"])
            .arg(&dir)
            .arg("--stats")
            .arg(stats("logger"));
        procs.push(spawn("logger", logger, &dir, None)?);
        Some(procs.len() - 1)
    };
    // Every controller, built-in or not, gets the same environment; a program of the
    // user's also gets the [rt.controller] core and scheduling of this mode before
    // it starts (memory locking is its runner's job).
    let ctl_spec =
        maglev_runtime::config::effective_spec(&resolved.rt.controller.spec, resolved.run.mode);
    // --via-zenoh: the controller's side of the link, with its own files.
    let via = if req.via_zenoh {
        Some(crate::via_zenoh::ViaZenoh::prepare(
            &dir,
            resolved,
            req.live.as_ref(),
        )?)
    } else {
        None
    };
    let ctl_dir = via.as_ref().map_or(dir.clone(), |v| v.remote_dir.clone());
    let make_controller = || -> Result<_> {
        let cmd = controller_command(
            req.controller_cmd.as_deref(),
            &ControllerEnv {
                config: &config_path,
                namespace: &ns,
                stats: ctl_dir.join("controller.json"),
                mode: resolved.run.mode,
                hist_dir: &ctl_dir,
                nonce,
                domain: via.as_ref().map(|v| v.record.domain.as_str()),
            },
        )?;
        let placement = req
            .controller_cmd
            .as_ref()
            .map(|_| maglev_runtime::rt::child_placer(&ctl_spec));
        Ok((cmd, placement))
    };
    let (controller, placement) = make_controller()?;
    // With --via-zenoh the bridges start before the controller: the remote one
    // creates the streams the controller opens, once it sees the plant across.
    let mut bridge_ix = Vec::new();
    if let Some(v) = &via {
        for (name, side) in [
            ("bridge-plant", maglev_bridge::Side::Plant),
            ("bridge-remote", maglev_bridge::Side::Remote),
        ] {
            procs.push(spawn(name, v.bridge(&dir, side)?, &dir, None)?);
            bridge_ix.push(procs.len() - 1);
        }
    } else if let Some(live) = &req.live {
        let cmd = crate::via_zenoh::live_bridge(&dir, resolved, live)?;
        procs.push(spawn("bridge-live", cmd, &dir, None)?);
        bridge_ix.push(procs.len() - 1);
    }
    procs.push(spawn("controller", controller, &dir, placement)?);
    let controller_ix = procs.len() - 1;
    let controller_placement =
        placement.map(|_| maglev_runtime::rt::placement_of(procs[controller_ix].child.id()));
    if let Some(p) = &controller_placement {
        let wanted = match (ctl_spec.core, ctl_spec.priority) {
            (Some(c), 0) => format!("core {c}, SCHED_OTHER"),
            (Some(c), prio) => format!("core {c}, SCHED_FIFO {prio}"),
            (None, 0) => "unpinned, SCHED_OTHER".to_string(),
            (None, prio) => format!("unpinned, SCHED_FIFO {prio}"),
        };
        let got_fifo = p.sched == "fifo" && i32::from(ctl_spec.priority) == p.priority;
        let got_core = ctl_spec.core.is_none_or(|c| p.cpus == [c]);
        let got_other = ctl_spec.priority == 0 && p.sched == "other";
        if !(got_core && (got_fifo || got_other)) {
            tracing::warn!(
                "the controller program asked for {wanted} but got CPUs {:?}, {} {}",
                p.cpus,
                p.sched,
                p.priority
            );
        }
    }

    let period_s = resolved.period_s();
    let expected_s = resolved.run.ticks as f64 * period_s;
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
    let started = Instant::now();
    let mut interrupted = false;
    let mut ended_by_supervisor = false;
    let mut logger_gone = false;
    let mut bridge_gone: Vec<usize> = Vec::new();
    let mut plant_done_at: Option<Instant> = None;
    let mut watch = BindWatch::new(&ns);
    let mut early_failure: Option<String> = None;
    let restart = &resolved.run;
    let mut restarts: Vec<RestartRecord> = Vec::new();
    let mut restart_at: Option<Instant> = None;
    loop {
        if term.requested() && !interrupted {
            interrupted = true;
            bar.println("maglev run: interrupted, stopping the services");
            break;
        }
        if procs[plant_ix].poll()? {
            break;
        }
        watch.poll();
        // Reap the controller as soon as it exits (the plant's liveness check sees
        // a zombie as alive). One that ends before the plant has bound it will never
        // drive this run: end it at once, with its status and the tail of its log.
        let controller_exited = procs[controller_ix].poll()?;
        if !watch.bound && controller_exited {
            let status = procs[controller_ix]
                .status
                .map_or("unknown".to_string(), |s| s.to_string());
            let msg = format!(
                "the controller exited before connecting ({status}); last lines of {}:\n{}",
                dir.join("controller.log").display(),
                maglev_report::files::log_tail(&dir.join("controller.log"), 12)
            );
            bar.println(format!("maglev run: {msg}"));
            early_failure = Some(msg);
            break;
        }
        // A bound controller that failed: restarted from this (the main) thread, so
        // that its parent-death signal lives as long as the launcher.
        if controller_exited
            && restart_at.is_none()
            && restart.controller_restart == RestartPolicy::OnFailure
            && procs[controller_ix].status.is_some_and(|s| !s.success())
            && restarts.len() < restart.controller_restart_max as usize
            && !stats("plant").is_file()
        {
            let backoff = Duration::from_millis(restart.controller_restart_backoff_ms);
            bar.println(format!(
                "maglev run: the controller failed ({}); restarting it ({} of at most {}) in {} ms",
                exit_record(&procs[controller_ix]).describe(),
                restarts.len() + 1,
                restart.controller_restart_max,
                backoff.as_millis()
            ));
            restart_at = Some(Instant::now() + backoff);
        }
        if restart_at.is_some_and(|t| Instant::now() >= t) {
            restart_at = None;
            let ended = exit_record(&procs[controller_ix]);
            let (cmd, placement) = make_controller()?;
            let next = spawn_appending("controller", cmd, &dir, placement, restarts.len() + 1)?;
            watch.announce_restart(restarts.len() + 1, &ended, next.child.id());
            restarts.push(RestartRecord {
                ended,
                at_s: started.elapsed().as_secs_f64(),
                pid: next.child.id(),
            });
            procs[controller_ix] = next;
        }
        // The plant writes its stats when its loop is done; if it then does not exit
        // within the grace period, it is stuck in shutdown: stop waiting for it.
        if plant_done_at.is_none() && stats("plant").is_file() {
            plant_done_at = Some(Instant::now());
        }
        if plant_done_at.is_some_and(|t| t.elapsed() > Duration::from_millis(req.grace_ms.max(100)))
        {
            bar.println("maglev run: the plant finished but did not exit; stopping it");
            break;
        }
        // A service that dies early is reported; the plant copes with a lost
        // controller on its own (stale ticks, safe state, controller_lost event).
        if let Some(l) = logger_ix
            && procs[l].poll()?
            && !logger_gone
        {
            logger_gone = true;
            bar.println("maglev run: the logger exited early");
        }
        for &b in &bridge_ix {
            if !bridge_gone.contains(&b) && procs[b].poll()? {
                bridge_gone.push(b);
                bar.println(format!(
                    "maglev run: the {} exited early ({}); last lines of its log:\n{}",
                    procs[b].name,
                    exit_record(&procs[b]).describe(),
                    maglev_report::files::log_tail(&dir.join(format!("{}.log", procs[b].name)), 6)
                ));
            }
        }
        let live = Live {
            dir: &dir,
            config: resolved,
            elapsed: started.elapsed(),
            pids: Pids {
                plant: procs[plant_ix].child.id(),
                controller: procs[controller_ix].child.id(),
                logger: logger_ix.map(|l| procs[l].child.id()),
            },
            bar: &bar,
        };
        if supervisor.poll(&live) {
            ended_by_supervisor = true;
            break;
        }
        if !supervised_bar {
            if resolved.run.mode == Mode::Realtime {
                bar.set_position((started.elapsed().as_secs_f64() * 1000.0) as u64);
            } else {
                bar.tick();
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    supervisor.end();
    bar.finish_and_clear();
    watch.poll();
    let watch_bound = watch.bound;
    // The launcher's ports go now, its iceoryx2 node only once the services are
    // stopped: dropping the node while they run stalled the stop for 5-30 s now
    // and then (1 in about 10 lockstep soaks via Zenoh, none in 12 after this).
    let BindWatch {
        node,
        sub,
        publisher,
        ..
    } = watch;
    drop(sub);
    drop(publisher);
    // Plant first (it owns the clock), then the controller, the logger last, so
    // that it records everyone's final statistics and stop events.
    let grace = Duration::from_millis(req.grace_ms.max(100));
    stop(&mut procs[plant_ix..=plant_ix], grace)?;
    stop(&mut procs[controller_ix..=controller_ix], grace)?;
    // The bridges after the controller (its final statistics cross them), the
    // remote one first.
    for &b in bridge_ix.iter().rev() {
        stop(&mut procs[b..=b], grace)?;
    }
    if let Some(l) = logger_ix {
        stop(&mut procs[l..=l], grace)?;
    }
    drop(node);
    let wall_s = started.elapsed().as_secs_f64();
    // A service that crashed (or was SIGKILLed) left its node behind: clean it, but
    // never let a stuck clean-up hang the launcher.
    let cleaned_after = bounded(
        Duration::from_secs(5),
        maglev_runtime::ipc::cleanup_dead_nodes,
    );

    let exits: BTreeMap<String, ExitRecord> = procs
        .iter()
        .map(|p| (p.name.to_string(), exit_record(p)))
        .collect();
    let launcher = LauncherRecord {
        exit: exits,
        early_failure,
        controller_bound: watch_bound,
        controller_placement: json!(controller_placement),
        interrupted,
        ended_by_supervisor,
        wall_s,
        dead_nodes_cleaned: json!({"before": cleaned_before, "after": cleaned_after}),
        restarts,
        via_zenoh: via.map(|v| v.record),
    };
    let launcher_path = dir.join("launcher.json");
    let saved = serde_json::to_string_pretty(&launcher)
        .map_err(anyhow::Error::from)
        .and_then(|t| std::fs::write(&launcher_path, t + "\n").map_err(anyhow::Error::from))
        .with_context(|| format!("writing {}", launcher_path.display()));
    // One builder for every case: the services' statistics files, the recording
    // if there is a usable one, the interval logs and the launcher's record.
    let mut report = maglev_report::files::build(&dir, true, Some(launcher))?;
    if let Err(e) = saved {
        report.write_error.get_or_insert(format!("{e:#}"));
    }
    Ok((dir, report))
}
