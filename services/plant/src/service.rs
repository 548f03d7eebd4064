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
//! Nothing in the loop allocates, locks, formats or does I/O: histograms are
//! preallocated, samples are copied into loaned shared memory, the digest hashes a
//! stack array.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use maglev_runtime::config::{Mode, RtSection, RunSection};
use maglev_runtime::histlog::{HistLog, HistLogs};
use maglev_runtime::ipc::{Factory, Pub, Sub};
use maglev_runtime::telemetry::Telemetry;
use maglev_runtime::{PeriodicTimer, ServiceStats, Termination, ipc, now_ns, rt};
use maglev_types::{
    ActuatorCommand, LoopStats, PlantTruth, SensorFrame, Stream, event_kind, service_id,
};
use serde::Deserialize;
use serde_json::json;
use sha2::{Digest, Sha256};

use crate::{Plant, PlantConfig};

/// The part of a run config file the plant reads.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
pub struct PlantFile {
    /// `[run]`.
    pub run: RunSection,
    /// `[plant]`.
    pub plant: PlantConfig,
    /// `[rt]`.
    pub rt: RtSection,
}

/// Options of one plant service run: the command line of `maglev plant`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PlantOptions {
    /// Run config file (TOML with [run], [plant], [rt.plant]); defaults apply without.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// iceoryx2 namespace (overrides [run] namespace): services maglev/<NS>/….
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
    /// of jitter, execution time and sensor→command latency into DIR.
    #[arg(long, value_name = "DIR")]
    pub hist_dir: Option<PathBuf>,
}

/// Loads `[run]`, `[plant]`, `[rt]` from `path` (missing tables take defaults).
pub fn load_file(path: Option<&PathBuf>) -> Result<PlantFile> {
    match path {
        None => Ok(PlantFile::default()),
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("parsing {}", p.display()))
        }
    }
}

/// Wall-clock interval of the histogram logs and loop statistics, ns.
const HOUSEKEEPING_NS: u64 = 1_000_000_000;

/// Everything the loop touches, allocated before it starts.
struct Loop<'a> {
    run: &'a RunSection,
    plant: Plant,
    sensor_pub: Pub<SensorFrame>,
    truth_pub: Pub<PlantTruth>,
    command_sub: Sub<ActuatorCommand>,
    /// Sensor frames and truth samples iceoryx2 refused to send.
    send_failures: u64,
    command_svc: &'a Factory<ActuatorCommand>,
    term: &'a Termination,
    tel: Telemetry,
    jitter: HistLog,
    exec: HistLog,
    latency: HistLog,
    hasher: Sha256,
    misses: u64,
    stale_in_a_row: u64,
    safe_state_ticks: u64,
    in_safe_state: bool,
    frames: u64,
    truths: u64,
    commands: u64,
    foreign_commands: u64,
    overruns: u64,
    max_r: f64,
    max_tilt: f64,
    max_z: f64,
    next_housekeeping_ns: u64,
}

/// Runs the plant service until its ticks are done or SIGINT/SIGTERM; returns its
/// stats (also written to `opts.stats`).
pub fn run(opts: &PlantOptions) -> Result<ServiceStats> {
    let mut file = load_file(opts.config.as_ref())?;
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
    if let Some(s) = opts.seed {
        r.seed = s;
    }
    r.require_rt |= opts.require_rt;
    let run = file.run.clone();
    let term = Termination::install().context("installing signal handlers")?;
    ipc::quiet_iceoryx();
    let node = ipc::node("maglev-plant")?;
    let ns = run.namespace.as_str();
    let sensor_svc = ipc::open_stream::<SensorFrame>(&node, ns, Stream::Sensor)?;
    let command_svc = ipc::open_stream::<ActuatorCommand>(&node, ns, Stream::Command)?;
    let truth_svc = ipc::open_stream::<PlantTruth>(&node, ns, Stream::Truth)?;
    let sensor_pub = ipc::publisher(&sensor_svc, ns, Stream::Sensor, "plant")?;
    let truth_pub = ipc::publisher(&truth_svc, ns, Stream::Truth, "plant")?;
    let command_sub = ipc::subscriber(&command_svc, ns, Stream::Command)?;
    let tel = Telemetry::new(&node, ns, service_id::PLANT)?;
    let plant = Plant::new(&file.plant, run.seed).context("building the plant model")?;
    let period_ns = (1e9 / file.plant.control_rate_hz).round() as u64;
    // The histogram writer thread must start before this thread turns SCHED_FIFO.
    let (hist_logs, hists) = HistLogs::start(
        "plant",
        &["jitter", "exec", "latency"],
        opts.hist_dir.as_deref(),
        now_ns(),
    )?;
    let [jitter, exec, latency]: [HistLog; 3] = hists
        .try_into()
        .map_err(|_| anyhow::anyhow!("histogram set of the wrong size"))?;
    let spec = maglev_runtime::config::effective_spec(&file.rt.plant.spec, run.mode);
    let grant = rt::apply("plant", &spec, run.require_rt)?;

    // Wait for the peers: a command publisher and the expected subscribers.
    let want_subs = opts.wait_for_subscribers.max(1);
    let connect_deadline = now_ns() + run.connect_timeout_ms * 1_000_000;
    let mut connected = false;
    while now_ns() < connect_deadline && !term.requested() {
        if ipc::publisher_count(&command_svc) >= 1
            && ipc::subscriber_count(&sensor_svc) >= want_subs
            && ipc::subscriber_count(&truth_svc) + 1 >= want_subs
        {
            connected = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    if !connected {
        tracing::warn!(
            "plant: no controller connected within {} ms; running with its safe state until one does",
            run.connect_timeout_ms
        );
    }
    for r in [
        ipc::update_connections(&sensor_pub),
        ipc::update_connections(&truth_pub),
        ipc::update_connections(&command_sub),
        tel.update_connections(),
    ] {
        if let Err(e) = r {
            tracing::warn!("plant: {e}; the loop will retry on each send");
        }
    }
    let mut lp = Loop {
        run: &run,
        max_r: plant.radial_displacement(),
        max_tilt: plant.tilt_magnitude(),
        max_z: plant.axial_displacement(),
        plant,
        sensor_pub,
        truth_pub,
        command_sub,
        send_failures: 0,
        command_svc: &command_svc,
        term: &term,
        tel,
        jitter,
        exec,
        latency,
        hasher: Sha256::new(),
        misses: 0,
        stale_in_a_row: 0,
        safe_state_ticks: 0,
        in_safe_state: false,
        frames: 0,
        truths: 0,
        commands: 0,
        foreign_commands: 0,
        overruns: 0,
        next_housekeeping_ns: now_ns() + HOUSEKEEPING_NS,
    };
    lp.tel.started(&grant);
    let started = now_ns();
    match run.mode {
        Mode::Realtime => lp.realtime(period_ns, file.rt.plant.wait)?,
        Mode::Lockstep => lp.lockstep()?,
    }
    let ended = now_ns();
    let wall_s = (ended - started) as f64 * 1e-9;
    let digest_bytes: [u8; 32] = lp.hasher.clone().finalize().into();
    let digest: String = digest_bytes.iter().map(|b| format!("{b:02x}")).collect();
    let final_stats = LoopStats {
        is_final: 1,
        digest: digest_bytes,
        ..lp.loop_stats()
    };
    lp.tel.stats(final_stats);
    let tick = lp.plant.tick();
    let sim_ns = (lp.plant.time_s() * 1e9) as u64;
    lp.tel
        .event(event_kind::SERVICE_STOP, tick, sim_ns, 0.0, [tick, 0, 0, 0]);
    let truth = lp.plant.truth();
    let sim_s = lp.plant.time_s();
    let cfg = *lp.plant.config();
    let stable = lp.max_r <= cfg.radial_limit_m
        && lp.max_tilt <= cfg.tilt_limit_rad
        && lp.max_z <= cfg.axial_limit_m;
    let Loop {
        jitter,
        exec,
        latency,
        misses,
        overruns,
        safe_state_ticks,
        frames,
        truths,
        commands,
        foreign_commands,
        send_failures,
        max_r,
        max_tilt,
        max_z,
        ..
    } = lp;
    if send_failures > 0 {
        tracing::warn!("plant: {send_failures} sensor/truth samples could not be sent");
    }
    let p = hist_logs.finish(vec![jitter, exec, latency], ended)?;
    let mut extra = serde_json::Map::new();
    for (k, v) in [
        ("mode", json!(run.mode.as_str())),
        ("namespace", json!(run.namespace)),
        ("seed", json!(run.seed)),
        ("ticks_requested", json!(run.ticks)),
        ("simulated_s", json!(sim_s)),
        ("wall_s", json!(wall_s)),
        ("sim_s_per_wall_s", json!(sim_s / wall_s.max(1e-12))),
        ("digest", json!(digest)),
        ("stale_ticks", json!(truth.stale_ticks)),
        ("safe_state_ticks", json!(safe_state_ticks)),
        ("controller_connected_at_start", json!(connected)),
        ("frames_published", json!(frames)),
        ("truth_published", json!(truths)),
        ("send_failures", json!(send_failures)),
        ("commands_received", json!(commands)),
        ("commands_for_other_ticks", json!(foreign_commands)),
        ("sensor_to_command_ns", json!(p[2])),
        ("max_radial_displacement_m", json!(max_r)),
        ("max_tilt_rad", json!(max_tilt)),
        ("max_axial_displacement_m", json!(max_z)),
        ("radial_limit_m", json!(cfg.radial_limit_m)),
        ("tilt_limit_rad", json!(cfg.tilt_limit_rad)),
        ("axial_limit_m", json!(cfg.axial_limit_m)),
        ("stable", json!(stable)),
        ("interrupted", json!(term.requested())),
    ] {
        extra.insert(k.into(), v);
    }
    let stats = ServiceStats {
        service: "plant".into(),
        pid: std::process::id(),
        rt: grant,
        ticks: tick,
        deadline_misses: misses,
        overruns,
        period_jitter_ns: p[0],
        exec_ns: p[1],
        extra,
    };
    if let Some(p) = &opts.stats {
        stats
            .write(p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(stats)
}

impl Loop<'_> {
    fn loop_stats(&self) -> LoopStats {
        let t = self.plant.truth();
        let mut s = LoopStats {
            service: service_id::PLANT,
            is_final: 0,
            tick: t.tick,
            sim_time_ns: t.sim_time_ns,
            publish_time_ns: 0,
            iterations: t.tick,
            deadline_misses: self.misses,
            overruns: self.overruns,
            stale_ticks: t.stale_ticks,
            safe_state_ticks: self.safe_state_ticks,
            published: self.frames,
            published_aux: self.truths,
            max_radial_m: self.max_r,
            max_tilt_rad: self.max_tilt,
            max_axial_m: self.max_z,
            ..LoopStats::default()
        };
        self.jitter.fill_jitter(&mut s);
        self.exec.fill_exec(&mut s);
        s
    }

    /// About once a second: loop statistics out, histogram intervals rotated.
    #[inline]
    fn housekeeping(&mut self, now: u64) {
        if now < self.next_housekeeping_ns {
            return;
        }
        self.next_housekeeping_ns = now + HOUSEKEEPING_NS;
        let s = self.loop_stats();
        self.tel.stats(s);
        self.jitter.rotate(now);
        self.exec.rotate(now);
        self.latency.rotate(now);
    }

    #[inline]
    fn set_safe_state(&mut self, on: bool, tick: u64) {
        if on != self.in_safe_state {
            self.in_safe_state = on;
            let kind = if on {
                event_kind::SAFE_STATE_ENTER
            } else {
                event_kind::SAFE_STATE_EXIT
            };
            let sim = (self.plant.time_s() * 1e9) as u64;
            self.tel.event(kind, tick, sim, 0.0, [0; 4]);
        }
        if on {
            self.plant.apply_safe_state();
            self.safe_state_ticks += 1;
        }
    }

    /// After each integrated period: digest, maxima, truth out.
    #[inline]
    fn after_advance(&mut self) -> Result<()> {
        let mut truth = self.plant.truth();
        self.hasher.update(truth.canonical_bytes());
        self.max_r = self.max_r.max(self.plant.radial_displacement());
        self.max_tilt = self.max_tilt.max(self.plant.tilt_magnitude());
        self.max_z = self.max_z.max(self.plant.axial_displacement());
        truth.publish_time_ns = now_ns();
        if ipc::try_send(&self.truth_pub, truth) {
            self.truths += 1;
        } else {
            self.send_failures += 1;
        }
        Ok(())
    }

    #[inline]
    fn publish_frame(&mut self) -> Result<SensorFrame> {
        let mut frame = self.plant.sense();
        frame.publish_time_ns = now_ns();
        if ipc::try_send(&self.sensor_pub, frame) {
            self.frames += 1;
        } else {
            self.send_failures += 1;
        }
        Ok(frame)
    }

    /// Takes every queued command; keeps the newest (highest tick); returns whether
    /// one answers `tick`, recording its sensor-to-command latency.
    #[inline]
    fn drain(
        &mut self,
        tick: u64,
        frame_pub_ns: u64,
        newest: &mut Option<ActuatorCommand>,
    ) -> Result<bool> {
        let mut answered = false;
        while let Some(cmd) = ipc::receive(&self.command_sub)? {
            self.commands += 1;
            if cmd.tick == tick {
                answered = true;
                self.latency.record(now_ns().saturating_sub(frame_pub_ns));
            } else if cmd.tick > tick {
                self.foreign_commands += 1;
                continue;
            }
            if newest.is_none_or(|n| cmd.tick >= n.tick) {
                *newest = Some(cmd);
            }
        }
        Ok(answered)
    }

    fn realtime(&mut self, period_ns: u64, wait: maglev_runtime::WaitStrategy) -> Result<()> {
        let mut timer = PeriodicTimer::new(now_ns() + 1_000_000, period_ns, wait);
        let mut newest: Option<ActuatorCommand> = None;
        let mut answered_prev = true;
        let mut frame_pub_ns = 0u64;
        for k in 0..self.run.ticks {
            if self.term.requested() {
                break;
            }
            let wake = timer.wait();
            self.jitter.record(wake.jitter_ns());
            if wake.skipped > 0 {
                self.overruns += wake.skipped;
                let sim = (self.plant.time_s() * 1e9) as u64;
                self.tel
                    .event(event_kind::OVERRUN, k, sim, 0.0, [wake.skipped, 0, 0, 0]);
            }
            let t0 = wake.actual_ns;
            if k > 0 {
                // Late answers to frame k-1 that arrived after the poll window.
                answered_prev |= self.drain(k - 1, frame_pub_ns, &mut newest)?;
                if answered_prev {
                    self.stale_in_a_row = 0;
                } else {
                    self.misses += 1;
                    self.stale_in_a_row += 1;
                    let sim = (self.plant.time_s() * 1e9) as u64;
                    self.tel.event(
                        event_kind::DEADLINE_MISS,
                        k - 1,
                        sim,
                        0.0,
                        [self.stale_in_a_row, 0, 0, 0],
                    );
                }
                match newest {
                    Some(cmd) if self.stale_in_a_row <= self.run.safe_state_after_ticks => {
                        self.set_safe_state(false, k);
                        self.plant.apply(&cmd);
                        if !answered_prev {
                            self.plant.count_stale();
                        }
                    }
                    _ => self.set_safe_state(true, k),
                }
            } else {
                self.set_safe_state(true, k);
            }
            let frame = self.publish_frame()?;
            frame_pub_ns = frame.publish_time_ns;
            self.plant.advance();
            self.after_advance()?;
            let done = now_ns();
            self.exec.record(done - t0);
            self.housekeeping(done);
            // Busy-poll a short window for the answer, then sleep to the next deadline.
            let poll_end = (frame_pub_ns + self.run.command_poll_us * 1000)
                .min(timer.next_deadline().saturating_sub(5_000));
            answered_prev = false;
            loop {
                if self.drain(k, frame_pub_ns, &mut newest)? {
                    answered_prev = true;
                    break;
                }
                if now_ns() >= poll_end {
                    break;
                }
                std::hint::spin_loop();
            }
        }
        Ok(())
    }

    fn lockstep(&mut self) -> Result<()> {
        let timeout_ns = self.run.lockstep_timeout_ms * 1_000_000;
        // Set after a timeout when no command publisher is left (the controller died):
        // then the plant stops waiting and runs on in its safe state until one returns.
        let mut controller_gone = false;
        let mut newest: Option<ActuatorCommand> = None;
        for k in 0..self.run.ticks {
            if self.term.requested() {
                break;
            }
            let t0 = now_ns();
            let frame = self.publish_frame()?;
            if controller_gone && ipc::publisher_count(self.command_svc) > 0 {
                controller_gone = false;
            }
            let give_up = if controller_gone {
                frame.publish_time_ns
            } else {
                frame.publish_time_ns + timeout_ns
            };
            let mut answered = false;
            let exec_before_wait = now_ns() - t0;
            loop {
                if self.drain(k, frame.publish_time_ns, &mut newest)? {
                    answered = true;
                    break;
                }
                if self.term.requested() || now_ns() >= give_up {
                    break;
                }
                std::thread::yield_now();
            }
            let t1 = now_ns();
            match (answered, newest) {
                (true, Some(cmd)) => {
                    self.set_safe_state(false, k);
                    self.plant.apply(&cmd);
                }
                _ => {
                    self.misses += 1;
                    self.set_safe_state(true, k);
                }
            }
            if !answered && !controller_gone {
                // Off the hot path (only after a timeout): reap crashed peers, then see
                // whether anybody still publishes commands.
                ipc::cleanup_dead_nodes();
                if ipc::publisher_count(self.command_svc) == 0 {
                    tracing::warn!(
                        "plant: tick {k}: no controller left; continuing in the safe state"
                    );
                    let sim = (self.plant.time_s() * 1e9) as u64;
                    self.tel
                        .event(event_kind::CONTROLLER_LOST, k, sim, 0.0, [0; 4]);
                    controller_gone = true;
                }
            }
            self.plant.advance();
            self.after_advance()?;
            let done = now_ns();
            self.exec.record(exec_before_wait + (done - t1));
            self.housekeeping(done);
        }
        Ok(())
    }
}

/// Fails unless `path` exists (for config files given on the command line).
pub fn require_file(path: &std::path::Path) -> Result<()> {
    if !path.is_file() {
        bail!("config file {} does not exist", path.display());
    }
    Ok(())
}
