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
use maglev_runtime::ipc::{Pub, Sub};
use maglev_runtime::{LatencyHist, PeriodicTimer, ServiceStats, Termination, ipc, now_ns, rt};
use maglev_types::{ActuatorCommand, PlantTruth, SensorFrame, Stream};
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

/// Options of one plant service run (the CLI maps onto this).
#[derive(Debug, Clone, Default)]
pub struct PlantOptions {
    /// Run config file (TOML); `None` uses the defaults.
    pub config: Option<PathBuf>,
    /// Overrides `[run] namespace`.
    pub namespace: Option<String>,
    /// Overrides `[run] ticks`.
    pub ticks: Option<u64>,
    /// Overrides `[run] mode`.
    pub mode: Option<Mode>,
    /// Overrides `[run] seed`.
    pub seed: Option<u64>,
    /// Makes any refused RT request fatal.
    pub require_rt: bool,
    /// Where to write the stats JSON at exit.
    pub stats: Option<PathBuf>,
    /// Subscribers of the sensor stream to wait for before starting (controller,
    /// logger). Default 1 (a controller).
    pub wait_for_subscribers: usize,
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

struct Counters {
    jitter: LatencyHist,
    exec: LatencyHist,
    s2c: LatencyHist,
    misses: u64,
    stale_in_a_row: u64,
    safe_state_ticks: u64,
    frames: u64,
    truths: u64,
    commands: u64,
    foreign_commands: u64,
    max_r: f64,
    max_tilt: f64,
    max_z: f64,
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

    let mut plant = Plant::new(&file.plant, run.seed).context("building the plant model")?;
    let period_ns = (1e9 / file.plant.control_rate_hz).round() as u64;
    let mut c = Counters {
        jitter: LatencyHist::new()?,
        exec: LatencyHist::new()?,
        s2c: LatencyHist::new()?,
        misses: 0,
        stale_in_a_row: 0,
        safe_state_ticks: 0,
        frames: 0,
        truths: 0,
        commands: 0,
        foreign_commands: 0,
        max_r: plant.radial_displacement(),
        max_tilt: plant.tilt_magnitude(),
        max_z: plant.axial_displacement(),
    };
    let spec = maglev_runtime::config::effective_spec(&file.rt.plant.spec, run.mode);
    let grant = rt::apply("plant", &spec, run.require_rt)?;

    // Wait for the peers: a command publisher and the expected sensor subscribers.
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

    let mut hasher = Sha256::new();
    let started = now_ns();
    match run.mode {
        Mode::Realtime => realtime_loop(
            &run,
            period_ns,
            &file,
            &mut plant,
            &sensor_pub,
            &truth_pub,
            &command_sub,
            &term,
            &mut c,
            &mut hasher,
        )?,
        Mode::Lockstep => lockstep_loop(
            &run,
            &mut plant,
            &sensor_pub,
            &truth_pub,
            &command_sub,
            &command_svc,
            &term,
            &mut c,
            &mut hasher,
        )?,
    }
    let wall_s = (now_ns() - started) as f64 * 1e-9;
    let truth = plant.truth();
    let digest: String = hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    let sim_s = plant.time_s();
    let cfg = plant.config();
    let stable = c.max_r <= cfg.radial_limit_m
        && c.max_tilt <= cfg.tilt_limit_rad
        && c.max_z <= cfg.axial_limit_m;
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
        ("safe_state_ticks", json!(c.safe_state_ticks)),
        ("controller_connected_at_start", json!(connected)),
        ("frames_published", json!(c.frames)),
        ("truth_published", json!(c.truths)),
        ("commands_received", json!(c.commands)),
        ("commands_for_other_ticks", json!(c.foreign_commands)),
        ("sensor_to_command_ns", json!(c.s2c.summary())),
        ("max_radial_displacement_m", json!(c.max_r)),
        ("max_tilt_rad", json!(c.max_tilt)),
        ("max_axial_displacement_m", json!(c.max_z)),
        ("axial_limit_m", json!(cfg.axial_limit_m)),
        ("stable", json!(stable)),
        ("radial_limit_m", json!(cfg.radial_limit_m)),
        ("tilt_limit_rad", json!(cfg.tilt_limit_rad)),
        ("interrupted", json!(term.requested())),
    ] {
        extra.insert(k.into(), v);
    }
    let stats = ServiceStats {
        service: "plant".into(),
        pid: std::process::id(),
        rt: grant,
        ticks: plant.tick(),
        deadline_misses: c.misses,
        overruns: 0,
        period_jitter_ns: c.jitter.summary(),
        exec_ns: c.exec.summary(),
        extra,
    };
    if let Some(p) = &opts.stats {
        stats
            .write(p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(stats)
}

/// Publishes one sample (copied into loaned shared memory).
#[inline]
fn publish<T: ipc::Payload>(p: &Pub<T>, v: T) -> Result<()> {
    ipc::send(p, v)?;
    Ok(())
}

fn after_advance(plant: &Plant, c: &mut Counters, hasher: &mut Sha256) -> PlantTruth {
    let mut truth = plant.truth();
    hasher.update(truth.canonical_bytes());
    c.max_r = c.max_r.max(plant.radial_displacement());
    c.max_tilt = c.max_tilt.max(plant.tilt_magnitude());
    c.max_z = c.max_z.max(plant.axial_displacement());
    truth.publish_time_ns = now_ns();
    truth
}

#[allow(clippy::too_many_arguments)]
fn realtime_loop(
    run: &RunSection,
    period_ns: u64,
    file: &PlantFile,
    plant: &mut Plant,
    sensor_pub: &Pub<SensorFrame>,
    truth_pub: &Pub<PlantTruth>,
    command_sub: &Sub<ActuatorCommand>,
    term: &Termination,
    c: &mut Counters,
    hasher: &mut Sha256,
) -> Result<()> {
    let mut timer = PeriodicTimer::new(now_ns() + 1_000_000, period_ns, file.rt.plant.wait);
    // The newest command received and whether it answers the previous frame.
    let mut newest: Option<ActuatorCommand> = None;
    let mut answered_prev = true;
    let mut frame_pub_ns = 0u64;
    for k in 0..run.ticks {
        if term.requested() {
            break;
        }
        let wake = timer.wait();
        c.jitter.record(wake.jitter_ns());
        let t0 = wake.actual_ns;
        if k > 0 {
            // Late answers to frame k-1 that arrived after the poll window.
            answered_prev |= drain(command_sub, k - 1, frame_pub_ns, c, &mut newest)?;
            if answered_prev {
                c.stale_in_a_row = 0;
            } else {
                c.misses += 1;
                c.stale_in_a_row += 1;
            }
            match newest {
                Some(cmd) if c.stale_in_a_row <= run.safe_state_after_ticks => {
                    plant.apply(&cmd);
                    if !answered_prev {
                        plant.count_stale();
                    }
                }
                _ => {
                    plant.apply_safe_state();
                    c.safe_state_ticks += 1;
                }
            }
        } else {
            plant.apply_safe_state();
            c.safe_state_ticks += 1;
        }
        let mut frame = plant.sense();
        frame_pub_ns = now_ns();
        frame.publish_time_ns = frame_pub_ns;
        publish(sensor_pub, frame)?;
        c.frames += 1;
        plant.advance();
        let truth = after_advance(plant, c, hasher);
        publish(truth_pub, truth)?;
        c.truths += 1;
        c.exec.record(now_ns() - t0);
        // Busy-poll a short window for the answer, then sleep to the next deadline.
        let poll_end = (frame_pub_ns + run.command_poll_us * 1000)
            .min(timer.next_deadline().saturating_sub(5_000));
        answered_prev = false;
        loop {
            if drain(command_sub, k, frame_pub_ns, c, &mut newest)? {
                answered_prev = true;
                break;
            }
            if now_ns() >= poll_end {
                break;
            }
            std::hint::spin_loop();
        }
    }
    let _ = timer;
    Ok(())
}

/// Takes every queued command; keeps the newest (highest tick); returns whether one
/// answers `tick`, recording its sensor-to-command latency.
#[inline]
fn drain(
    sub: &Sub<ActuatorCommand>,
    tick: u64,
    frame_pub_ns: u64,
    c: &mut Counters,
    newest: &mut Option<ActuatorCommand>,
) -> Result<bool> {
    let mut answered = false;
    while let Some(cmd) = ipc::receive(sub)? {
        c.commands += 1;
        if cmd.tick == tick {
            answered = true;
            c.s2c.record(now_ns().saturating_sub(frame_pub_ns));
        } else if cmd.tick > tick {
            c.foreign_commands += 1;
            continue;
        }
        if newest.is_none_or(|n| cmd.tick >= n.tick) {
            *newest = Some(cmd);
        }
    }
    Ok(answered)
}

#[allow(clippy::too_many_arguments)]
fn lockstep_loop(
    run: &RunSection,
    plant: &mut Plant,
    sensor_pub: &Pub<SensorFrame>,
    truth_pub: &Pub<PlantTruth>,
    command_sub: &Sub<ActuatorCommand>,
    command_svc: &ipc::Factory<ActuatorCommand>,
    term: &Termination,
    c: &mut Counters,
    hasher: &mut Sha256,
) -> Result<()> {
    let timeout_ns = run.lockstep_timeout_ms * 1_000_000;
    // Set after a timeout when no command publisher is left (the controller died):
    // then the plant stops waiting and runs on in its safe state until one returns.
    let mut controller_gone = false;
    let mut newest: Option<ActuatorCommand> = None;
    for k in 0..run.ticks {
        if term.requested() {
            break;
        }
        let t0 = now_ns();
        let mut frame = plant.sense();
        frame.publish_time_ns = now_ns();
        publish(sensor_pub, frame)?;
        c.frames += 1;
        if controller_gone && ipc::publisher_count(command_svc) > 0 {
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
            if drain(command_sub, k, frame.publish_time_ns, c, &mut newest)? {
                answered = true;
                break;
            }
            if term.requested() || now_ns() >= give_up {
                break;
            }
            std::thread::yield_now();
        }
        if !answered && !controller_gone {
            // Off the hot path (only after a timeout): reap crashed peers, then see
            // whether anybody still publishes commands.
            ipc::cleanup_dead_nodes();
            if ipc::publisher_count(command_svc) == 0 {
                tracing::warn!("plant: tick {k}: no controller left; continuing in the safe state");
                controller_gone = true;
            }
        }
        let t1 = now_ns();
        match (answered, newest) {
            (true, Some(cmd)) => plant.apply(&cmd),
            _ => {
                c.misses += 1;
                plant.apply_safe_state();
                c.safe_state_ticks += 1;
            }
        }
        plant.advance();
        let truth = after_advance(plant, c, hasher);
        publish(truth_pub, truth)?;
        c.truths += 1;
        c.exec.record(exec_before_wait + (now_ns() - t1));
    }
    Ok(())
}

/// Fails unless `path` exists (for config files given on the command line).
pub fn require_file(path: &std::path::Path) -> Result<()> {
    if !path.is_file() {
        bail!("config file {} does not exist", path.display());
    }
    Ok(())
}
