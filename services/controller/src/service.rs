//! The controller service: any [`Controller`] behind iceoryx2.
//!
//! It answers every sensor frame with one command. Between frames it sleeps until
//! shortly before the next frame is due (the plant's publish stamps are on the same
//! CLOCK_MONOTONIC as ours) and busy-polls the last microseconds, so it neither
//! spins a whole core under SCHED_FIFO (which RT throttling would punish) nor pays
//! an event wake-up. Only one controller may command the plant: a second one fails
//! at start with a clear error.

use std::path::PathBuf;

use anyhow::{Context, Result};
use maglev_runtime::config::{Mode, RtSection, RunSection};
use maglev_runtime::histlog::HistLogs;
use maglev_runtime::telemetry::Telemetry;
use maglev_runtime::{ServiceStats, Termination, ipc, now_ns, rt};
use maglev_types::{ActuatorCommand, LoopStats, SensorFrame, Stream, event_kind, service_id};
use serde::Deserialize;
use serde_json::json;

use crate::{Controller, ControllerConfig, PidController};

/// The part of a run config file the controller reads.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
pub struct ControllerFile {
    /// `[run]`.
    pub run: RunSection,
    /// `[controller]`.
    pub controller: ControllerConfig,
    /// `[rt]`.
    pub rt: RtSection,
}

/// Options of one controller service run: the command line of `maglev controller`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ControllerOptions {
    /// Run config file (TOML with [run], [controller], [rt.controller]); defaults
    /// apply without.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// iceoryx2 namespace (overrides [run] namespace): services maglev/<NS>/….
    #[arg(long, value_name = "NS")]
    pub namespace: Option<String>,
    /// realtime or lockstep (changes only how the controller waits for frames);
    /// overrides [run] mode.
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Make any refused real-time request fatal.
    #[arg(long)]
    pub require_rt: bool,
    /// Write the service's stats as JSON to this file at exit.
    #[arg(long, value_name = "PATH")]
    pub stats: Option<PathBuf>,
    /// Fault injection for tests: abort the process (no clean-up, like a crash) after
    /// answering this many frames.
    #[arg(long, value_name = "N", hide = true)]
    pub die_after_frames: Option<u64>,
    /// Write HdrHistogram interval logs (.hlog) and percentile distributions (.hgrm)
    /// of jitter and execution time into DIR.
    #[arg(long, value_name = "DIR")]
    pub hist_dir: Option<PathBuf>,
}

/// Loads the controller's tables from `path`.
pub fn load_file(path: Option<&PathBuf>) -> Result<ControllerFile> {
    match path {
        None => Ok(ControllerFile::default()),
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("parsing {}", p.display()))
        }
    }
}

/// Runs the controller service until SIGINT/SIGTERM.
pub fn run(opts: &ControllerOptions) -> Result<ServiceStats> {
    let mut file = load_file(opts.config.as_ref())?;
    if let Some(ns) = &opts.namespace {
        file.run.namespace = ns.clone();
    }
    if let Some(m) = opts.mode {
        file.run.mode = m;
    }
    file.run.require_rt |= opts.require_rt;
    let run = &file.run;
    let mut controller = PidController::new(&file.controller).context("building the controller")?;
    let period_ns = (1e9 / file.controller.rate_hz).round() as u64;
    let term = Termination::install().context("installing signal handlers")?;
    ipc::quiet_iceoryx();
    let node = ipc::node("maglev-controller")?;
    let ns = run.namespace.as_str();
    let sensor_svc = ipc::open_stream::<SensorFrame>(&node, ns, Stream::Sensor)?;
    let command_svc = ipc::open_stream::<ActuatorCommand>(&node, ns, Stream::Command)?;
    let sensor_sub = ipc::subscriber(&sensor_svc, ns, Stream::Sensor)?;
    let mut tel = Telemetry::new(&node, ns, service_id::CONTROLLER)?;
    let wait = file.rt.controller.wait;
    // The histogram writer thread must start before this thread turns SCHED_FIFO.
    let (hist_logs, hists) = HistLogs::start(
        "controller",
        &["jitter", "exec"],
        opts.hist_dir.as_deref(),
        now_ns(),
    )?;
    let [mut jitter, mut exec]: [maglev_runtime::histlog::HistLog; 2] = hists
        .try_into()
        .map_err(|_| anyhow::anyhow!("histogram set of the wrong size"))?;
    let spec = maglev_runtime::config::effective_spec(&file.rt.controller.spec, run.mode);
    let grant = rt::apply("controller", &spec, run.require_rt)?;
    // The command publisher comes last: the plant starts its clock once it sees it,
    // so every set-up cost (mlockall, histograms) is paid before the first frame.
    // A second controller fails here, with the stream's "already has a publisher".
    let command_pub = ipc::publisher(&command_svc, ns, Stream::Command, "controller")?;
    for r in [
        ipc::update_connections(&command_pub),
        ipc::update_connections(&sensor_sub),
        tel.update_connections(),
    ] {
        if let Err(e) = r {
            tracing::warn!("controller: {e}; the loop will retry on each send");
        }
    }
    tel.started(&grant);
    let mut frames = 0u64;
    let mut last_tick = 0u64;
    let mut last_sim_ns = 0u64;
    let mut next_housekeeping = now_ns() + 1_000_000_000;
    let mut skipped = 0u64;
    let mut send_failures = 0u64;
    let mut misses = 0u64;
    let mut last_pub_ns = 0u64;
    let spin_ns = wait.spin_us * 1000;
    while !term.requested() {
        // Newest frame; older queued ones are stale (we fell behind) and skipped.
        let mut frame: Option<SensorFrame> = None;
        while let Some(f) = ipc::receive(&sensor_sub)? {
            if frame.is_some() {
                skipped += 1;
            }
            frame = Some(f);
        }
        let stats = |frames,
                     misses,
                     skipped,
                     jitter: &maglev_runtime::histlog::HistLog,
                     exec: &maglev_runtime::histlog::HistLog,
                     is_final| LoopStats {
            is_final,
            tick: last_tick,
            sim_time_ns: last_sim_ns,
            iterations: frames,
            deadline_misses: misses,
            overruns: skipped,
            published: frames,
            interval_max_jitter_ns: jitter.interval_max(),
            interval_p99_jitter_ns: jitter.interval_quantile(0.99),
            interval_p999_jitter_ns: jitter.interval_quantile(0.999),
            interval_max_exec_ns: exec.interval_max(),
            interval_p99_exec_ns: exec.interval_quantile(0.99),
            ..LoopStats::default()
        };
        let now = now_ns();
        if now >= next_housekeeping {
            next_housekeeping = now + 1_000_000_000;
            tel.stats(stats(frames, misses, skipped, &jitter, &exec, 0));
            jitter.rotate(now);
            exec.rotate(now);
        }
        let Some(f) = frame else {
            idle_wait(run.mode, last_pub_ns, period_ns, spin_ns);
            continue;
        };
        let t_recv = now_ns();
        jitter.record(t_recv.saturating_sub(f.publish_time_ns));
        let mut cmd = controller.step(&f);
        cmd.receive_time_ns = t_recv;
        cmd.publish_time_ns = now_ns();
        if !ipc::try_send(&command_pub, cmd) {
            send_failures += 1;
        }
        exec.record(cmd.publish_time_ns - t_recv);
        if cmd.publish_time_ns.saturating_sub(f.publish_time_ns) > period_ns {
            misses += 1;
        }
        last_pub_ns = f.publish_time_ns;
        last_tick = f.tick;
        last_sim_ns = f.sim_time_ns;
        frames += 1;
        if opts.die_after_frames.is_some_and(|n| frames >= n) {
            // Simulated crash: no destructors, iceoryx2 resources left behind.
            std::process::abort();
        }
    }
    tel.stats(LoopStats {
        is_final: 1,
        tick: last_tick,
        sim_time_ns: last_sim_ns,
        iterations: frames,
        deadline_misses: misses,
        overruns: skipped,
        published: frames,
        ..LoopStats::default()
    });
    tel.event(
        event_kind::SERVICE_STOP,
        last_tick,
        last_sim_ns,
        0.0,
        [frames, 0, 0, 0],
    );
    let p = hist_logs.finish(vec![jitter, exec], now_ns())?;
    let mut extra = serde_json::Map::new();
    extra.insert("frames_skipped".into(), json!(skipped));
    extra.insert("send_failures".into(), json!(send_failures));
    extra.insert("mode".into(), json!(run.mode.as_str()));
    extra.insert("controller_id".into(), json!(file.controller.controller_id));
    let stats = ServiceStats {
        service: "controller".into(),
        pid: std::process::id(),
        rt: grant,
        ticks: frames,
        deadline_misses: misses,
        overruns: skipped,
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

/// Waits for the next frame without spinning a whole period.
#[inline]
fn idle_wait(mode: Mode, last_pub_ns: u64, period_ns: u64, spin_ns: u64) {
    let now = now_ns();
    match mode {
        Mode::Lockstep => std::thread::yield_now(),
        Mode::Realtime => {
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
    }
}
