//! Replay through a controller *process*: `maglev replay DIR --controller-cmd CMD`
//! (or `--process` for the built-in `maglev controller`).
//!
//! The replay plays the plant's part of the contract in lockstep, in a namespace of
//! its own: it creates the streams, starts the controller with the usual
//! environment (a copy of the run's config with `mode = "lockstep"`, a fresh
//! nonce), binds it by its handshake (magic, nonce, contract), then publishes each
//! recorded frame and waits for the command answering that tick from the bound
//! publisher, for as long as the process lives (spinning, then sleeping on the
//! namespace's doorbell; a line every 5 s says it still waits). Each replay segment gets a fresh process; the previous one is stopped
//! with SIGINT (SIGKILL after 2 s). Logs and statistics of the replayed processes go
//! to `DIR/replay/`.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Duration;

use anyhow::{Result, bail};
use maglev_runtime::doorbell::{Doorbell, Side, Waiter};
use maglev_runtime::{Mode, ipc, now_ns};
use maglev_types::{Cone, Event, Handshake, LoopStats, Machine, Stamped, Stream, refusal};

use crate::procs::{ControllerEnv, Proc};
use crate::replay::ReplayTarget;

type Factory<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    iceoryx2::prelude::ipc::Service,
    T,
    (),
>;

/// The streams of the replay's namespace, shared by the processes it starts.
pub struct Harness<M: Machine = Cone> {
    program: Option<String>,
    out: PathBuf,
    config: PathBuf,
    namespace: String,
    connect_timeout: Duration,
    answer_timeout_ns: Option<u64>,
    hello_sub: ipc::Sub<Handshake>,
    sensor_pub: ipc::Pub<M::Sensor>,
    command_svc: Factory<M::Command>,
    command_sub: ipc::Sub<M::Command>,
    /// The replayed controller's align stream (`main`'s).
    align_pub: ipc::Pub<M::Command>,
    sensor_svc: Factory<M::Sensor>,
    // Kept open for the controller (it opens them), never used here.
    _truth: Factory<M::Truth>,
    _stats: Factory<LoopStats>,
    _events: Factory<Event>,
    hello_svc: Factory<Handshake>,
    _node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    started: RefCell<usize>,
}

impl<M: Machine> Harness<M> {
    /// Sets up the namespace for replaying the run in `run_dir` through `program`
    /// (`None`: the built-in `maglev controller` process); its files go to
    /// `run_dir/replay/`, and it waits for each answer as long as the process lives.
    pub fn new(run_dir: &Path, program: Option<&str>) -> Result<Rc<Harness<M>>> {
        let cfg = maglev_sim::run::read_config(run_dir)?;
        Self::with_config(cfg, run_dir.join("replay"), program, None)
    }

    /// Sets up a namespace of its own for driving `program` with the run
    /// configuration `cfg` (made lockstep), its files in `out`; `answer_timeout`:
    /// how long one answer may take before the process counts as hung (`None`:
    /// as long as it lives).
    pub fn with_config(
        mut cfg: maglev_sim::run::ResolvedRun,
        out: PathBuf,
        program: Option<&str>,
        answer_timeout: Option<Duration>,
    ) -> Result<Rc<Harness<M>>> {
        let namespace = format!("replay-{}-{}", std::process::id(), now_ns());
        cfg.run.mode = Mode::Lockstep;
        cfg.run.namespace = namespace.clone();
        maglev_runtime::files::dir(&out)?;
        let config = out.join("config.toml");
        maglev_runtime::files::write(&config, toml::to_string_pretty(&cfg)?)?;
        maglev_sim::run::write_machine(&out, &cfg)?;
        ipc::quiet_iceoryx();
        let node = ipc::node("maglev-replay")?;
        let ns = namespace.as_str();
        let hello_svc = ipc::create_stream::<Handshake>(&node, ns, Stream::Handshake)?;
        let hello_sub = ipc::subscriber(&hello_svc, ns, Stream::Handshake)?;
        // Before the sensor stream, as the plant makes it.
        let main = maglev_types::MAIN_CONTROLLER;
        let align_svc = ipc::create_align_stream::<M::Command>(&node, ns, main)?;
        let align_pub = ipc::publisher(&align_svc, ns, Stream::Command, "replay")?;
        let sensor_svc = ipc::create_stream::<M::Sensor>(&node, ns, Stream::Sensor)?;
        let command_svc = ipc::create_stream::<M::Command>(&node, ns, Stream::Command)?;
        let truth = ipc::create_stream::<M::Truth>(&node, ns, Stream::Truth)?;
        let stats = ipc::create_stream::<LoopStats>(&node, ns, Stream::Stats)?;
        let events = ipc::create_stream::<Event>(&node, ns, Stream::Events)?;
        let sensor_pub = ipc::publisher(&sensor_svc, ns, Stream::Sensor, "replay")?;
        let command_sub = ipc::subscriber(&command_svc, ns, Stream::Command)?;
        Ok(Rc::new(Harness {
            program: program.map(str::to_string),
            out,
            config,
            namespace,
            connect_timeout: Duration::from_millis(cfg.run.connect_timeout_ms.max(5_000)),
            answer_timeout_ns: answer_timeout
                .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)),
            hello_sub,
            sensor_pub,
            command_svc,
            command_sub,
            align_pub,
            sensor_svc,
            _truth: truth,
            _stats: stats,
            _events: events,
            hello_svc,
            _node: node,
            started: RefCell::new(0),
        }))
    }

    /// Who replays, for the outcome.
    pub fn describe(&self) -> String {
        match &self.program {
            Some(p) => format!("`{p}`, a process in lockstep"),
            None => format!(
                "the built-in controller of the {} machine, a `maglev controller` process in lockstep",
                M::DESC.name
            ),
        }
    }
}

impl<M: Machine> Drop for Harness<M> {
    fn drop(&mut self) {
        // The replay owns its namespace, and so its doorbell.
        let domain = ipc::domain().ok().flatten();
        let _ = std::fs::remove_file(maglev_runtime::doorbell::path(
            domain.as_deref(),
            &self.namespace,
        ));
    }
}

/// One controller process of a replay.
pub struct ProcessTarget<M: Machine = Cone> {
    h: Rc<Harness<M>>,
    proc: Proc,
    log: PathBuf,
    bound: u128,
    /// The plant's side of the doorbell.
    waiter: Waiter,
}

impl<M: Machine> ProcessTarget<M> {
    /// Starts the next controller process and binds it.
    pub fn start(h: Rc<Harness<M>>) -> Result<ProcessTarget<M>> {
        let n = {
            let mut s = h.started.borrow_mut();
            *s += 1;
            *s
        };
        let nonce = crate::procs::random_nonce();
        let cmd = crate::procs::controller_command(
            h.program.as_deref(),
            &ControllerEnv {
                config: &h.config,
                namespace: &h.namespace,
                stats: h.out.join(format!("controller-{n}.json")),
                mode: Mode::Lockstep,
                hist_dir: &h.out,
                nonce,
                domain: None,
                name: maglev_types::MAIN_CONTROLLER,
            },
        )?;
        let log = h.out.join(format!("controller-{n}.log"));
        let file = maglev_runtime::files::create(&log)?;
        let mut proc = crate::procs::spawn_logging("controller", cmd, file, None)?;
        let deadline = std::time::Instant::now() + h.connect_timeout;
        let mut bound = None;
        loop {
            while let Some((hello, sender)) = ipc::receive_with_origin(&h.hello_sub)? {
                // Only the process this replay started (or its descendant) is bound.
                let origin = maglev_runtime::origin::Origin::of(
                    &h.hello_svc,
                    &h.command_svc,
                    sender,
                    &hello,
                    Some(std::process::id()),
                );
                let checked = hello
                    .validate(&M::DESC, Some(nonce))
                    .and_then(|()| origin.check(&hello));
                match checked {
                    Err(r) if r.reason == refusal::CONTRACT_MISMATCH => {
                        bail!(
                            "the controller process's contract does not match: {}",
                            r.detail
                        );
                    }
                    Err(_) => continue,
                    Ok(()) => {}
                }
                bound = Some(hello.publisher_id());
            }
            if let Some(id) = bound
                && ipc::has_publisher(&h.command_svc, id)
                && ipc::subscriber_count(&h.sensor_svc) >= 1
            {
                break;
            }
            if proc.poll()? {
                bail!(
                    "the controller process exited before connecting ({}); last lines of {}:\n{}",
                    proc.status.map_or("unknown".into(), |s| s.to_string()),
                    log.display(),
                    maglev_report::files::log_tail(&log, 12)
                );
            }
            if std::time::Instant::now() > deadline {
                bail!(
                    "the controller process did not announce itself within {:?}; last lines of {}:\n{}",
                    h.connect_timeout,
                    log.display(),
                    maglev_report::files::log_tail(&log, 12)
                );
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        for r in [
            ipc::update_connections(&h.sensor_pub),
            ipc::update_connections(&h.command_sub),
        ] {
            if let Err(e) = r {
                tracing::warn!("replay: {e}");
            }
        }
        let bell = Doorbell::open(&h.namespace)
            .inspect_err(|e| tracing::warn!("replay: {e}; napping between polls instead"))
            .ok();
        Ok(ProcessTarget {
            waiter: Waiter::new(bell, Side::Plant),
            bound: bound.unwrap_or_default(),
            h,
            proc,
            log,
        })
    }
}

impl<M: Machine> ProcessTarget<M> {
    /// The bound controller's answer to `tick`, if it came.
    fn take_answer(&self, tick: u64) -> Result<Option<M::Command>> {
        while let Some((cmd, from)) = ipc::receive_with_origin(&self.h.command_sub)? {
            if from == self.bound && cmd.tick() == tick {
                return Ok(Some(cmd));
            }
        }
        Ok(None)
    }

    /// Fails if the controller process has exited.
    fn check_alive(&mut self, tick: u64) -> Result<()> {
        if self.proc.poll()? {
            bail!(
                "the controller process exited ({}) before answering tick {}; last lines of {}:\n{}",
                self.proc.status.map_or("unknown".into(), |s| s.to_string()),
                tick,
                self.log.display(),
                maglev_report::files::log_tail(&self.log, 12)
            );
        }
        Ok(())
    }
}

impl<M: Machine> ReplayTarget<M> for ProcessTarget<M> {
    /// Sends `applied` on the process's align stream, as the plant did: it takes
    /// it before it answers the next frame (whether it aligned, its own event
    /// says; the answers show it).
    fn align(&mut self, applied: &M::Command) -> Result<bool> {
        ipc::send(&self.h.align_pub, *applied)?;
        Ok(true)
    }

    fn answer(&mut self, frame: &M::Sensor) -> Result<M::Command> {
        let mut f = *frame;
        let tick = f.tick();
        let since = now_ns();
        f.set_publish_time_ns(since);
        ipc::send(&self.h.sensor_pub, f)?;
        self.waiter.ring(Side::Controller);
        let mut next_check = since + CHECK_NS;
        let mut next_say = since + SAY_NS;
        loop {
            if let Some(cmd) = self.take_answer(tick)? {
                return Ok(cmd);
            }
            if self.waiter.spin(since) {
                continue;
            }
            self.waiter.arm();
            if ipc::has_samples(&self.h.command_sub) {
                self.waiter.disarm();
                continue;
            }
            self.waiter.sleep();
            let now = now_ns();
            if now >= next_check {
                next_check = now + CHECK_NS;
                self.check_alive(tick)?;
                if let Some(limit) = self.h.answer_timeout_ns
                    && now - since > limit
                {
                    bail!(
                        "the controller (pid {}) did not answer tick {tick} within {:.1} s: hung; last lines of {}:\n{}",
                        self.proc.child.id(),
                        limit as f64 * 1e-9,
                        self.log.display(),
                        maglev_report::files::log_tail(&self.log, 12)
                    );
                }
            }
            if now >= next_say {
                next_say += SAY_NS;
                tracing::warn!(
                    "replay: tick {tick}: waiting for the controller, pid {}, alive, {:.0} s",
                    self.proc.child.id(),
                    (now - since) as f64 * 1e-9
                );
            }
        }
    }
}

/// A controller process as a [`maglev_controller::Controller`] of an in-process
/// plant: each frame is published to it and its answer awaited (lockstep), so the
/// in-process closed loop drives a controller of any language. The first failure
/// (the process exited, or hung past the harness's answer timeout) is kept in
/// [`ProcessController::failed`]; every later step answers at once with the
/// default (zero) command, and the caller marks the run failed.
pub struct ProcessController<M: Machine = Cone> {
    target: Option<ProcessTarget<M>>,
    pid: u32,
    /// The tick it failed at and why.
    pub failed: Option<(u64, String)>,
}

impl<M: Machine> ProcessController<M> {
    /// Starts and binds the harness's next controller process.
    pub fn start(h: Rc<Harness<M>>) -> Result<Self> {
        let target = ProcessTarget::start(h)?;
        Ok(ProcessController {
            pid: target.proc.child.id(),
            target: Some(target),
            failed: None,
        })
    }

    /// CPU time the process (and its children) used so far, s.
    pub fn cpu_s(&self) -> f64 {
        crate::procs::tree_cpu_s(self.pid)
    }

    /// Stops the process (SIGINT, SIGKILL after 2 s).
    pub fn stop(&mut self) {
        self.target = None;
    }
}

impl<M: Machine> maglev_controller::Controller<M> for ProcessController<M> {
    fn step(&mut self, frame: &M::Sensor) -> M::Command {
        if let Some(t) = self.target.as_mut() {
            match t.answer(frame) {
                Ok(c) => return c,
                Err(e) => {
                    self.failed = Some((frame.tick(), format!("{e:#}")));
                    self.target = None;
                }
            }
        }
        M::Command::default()
    }

    fn name(&self) -> &str {
        "controller process"
    }
}

/// While waiting for an answer: how often the replay checks that the controller
/// process lives, ns.
const CHECK_NS: u64 = 10_000_000;
/// ... and says that it still waits, ns.
const SAY_NS: u64 = 5_000_000_000;

impl<M: Machine> Drop for ProcessTarget<M> {
    fn drop(&mut self) {
        if let Err(e) =
            crate::procs::stop(std::slice::from_mut(&mut self.proc), Duration::from_secs(2))
        {
            tracing::warn!("replay: stopping the controller: {e}");
        }
        // A killed process leaves its ports: the next one needs the command stream's
        // one publisher slot.
        ipc::cleanup_dead_nodes();
    }
}

/// Replays the recording in `dir` through a controller process.
pub fn replay_process(dir: &Path, program: Option<&str>) -> Result<crate::replay::ReplayOutcome> {
    replay_process_of(dir, program, maglev_types::MAIN_CONTROLLER)
}

/// [`replay_process`] of the commands of the controller `name` of the run's
/// `[[controllers]]` (the program replayed is told it is `main`: the replay
/// has a namespace of its own).
pub fn replay_process_of(
    dir: &Path,
    program: Option<&str>,
    name: &str,
) -> Result<crate::replay::ReplayOutcome> {
    let cfg = maglev_sim::run::read_config(dir)?;
    maglev_types::with_machine!(cfg.machine, M => replay_process_as::<M>(dir, program, name))
}

fn replay_process_as<M: Machine>(
    dir: &Path,
    program: Option<&str>,
    name: &str,
) -> Result<crate::replay::ReplayOutcome> {
    let mut rec = crate::replay::RunFile::of(dir, name);
    let h = Harness::<M>::new(dir, program)?;
    let who = h.describe();
    crate::replay::replay(&mut rec, &who, &mut || {
        Ok(Box::new(ProcessTarget::start(h.clone())?) as Box<dyn ReplayTarget<M>>)
    })
}
