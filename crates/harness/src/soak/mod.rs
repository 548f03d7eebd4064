//! `maglev soak`: a long run of the three services, watched live, judged at the end.
//!
//! The soak is a `maglev run` whose length is wall time, with a [`Supervisor`] on
//! the launcher's main thread that every 10 ms reads the services' loop statistics
//! (the stats stream) and their processes (`/proc/<pid>`: resident memory, open
//! files), draws the progress bar, closes one row of figures per `--row-every`
//! (default a tenth of the soak, 5-60 s), injects faults with `--chaos`, and ends
//! the run at the deadline. Then the verdicts, each with the ticks it covered and
//! the stretches it did not, by cause ([`Coverage`]):
//!
//! - **determinism**: lockstep with the built-in controller: the plant's digest
//!   equals an in-process reference computed on the fly (a thread following the
//!   plant's tick, no per-tick storage); lockstep with `--controller-cmd`: a second
//!   lockstep pass of the same number of ticks gives the same digest; realtime: the
//!   recording replays bit-exact through the built-in controller (segments per
//!   controller process; a stretch the recording lacks is excluded and counted);
//!   PASS needs 99.9 % of the run's ticks checked, less is PARTIAL;
//! - **resources**: the trend of each process's floor of resident memory and of
//!   its open files over the rows after the warm-up, against a budget (4 MiB/h or
//!   1 %/h of resident memory, 0 open files an hour); no major page faults after
//!   the warm-up;
//! - **timing**: the deadline misses the controller caused per million ticks,
//!   against `--controller-miss-budget`; beside it the host's and the transport's
//!   misses, the host's noise during the soak (the plant's own wake-up jitter on
//!   its core: measured every tick at no cost to the plant, where a cyclictest
//!   slice would take the plant's core and cause the misses it measures) and
//!   `cyclictest` on the plant's core after the soak (a tenth of its length, at
//!   least 60 s, where installed) as the kernel's yardstick.
//!
//! Results: `soak.json`, `soak.md`, `soak-timeline.png` beside the run's own files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use maglev_runtime::Mode;
use maglev_runtime::config::RestartPolicy;
use maglev_runtime::stats::{
    ControllerStats, FlightReport, LoggerStats, PlantStats, RecordingReduced, ServiceStats,
};
use maglev_types::{Event, LoopStats, Stream, event_kind, exit_status, service_id};
use rand::{Rng, SeedableRng};
use serde::Serialize;

use crate::launcher::{Live, Pids, RunRequest, Supervisor};
use crate::replay::ReplayOutcome;
use maglev_sim::run::ResolvedRun;

mod disk;
mod outputs;
mod report;
mod verdicts;
mod watch;

pub use disk::*;
use outputs::*;
pub use report::*;
use verdicts::*;
use watch::*;

/// `maglev soak …`
#[derive(Debug, Clone, clap::Args)]
pub struct SoakArgs {
    /// Wall-clock length of the soak: seconds, or a number with a unit (20s, 30min,
    /// 1h); at least 1 s.
    #[arg(long, value_name = "DURATION", default_value = "1h", value_parser = maglev_runtime::config::parse_duration_s)]
    pub duration: f64,
    /// realtime (10 kHz on absolute deadlines) or lockstep (bit-exact, as fast as
    /// possible). Default: the config's mode (realtime).
    #[arg(long, value_parser = ["realtime", "lockstep"])]
    pub mode: Option<String>,
    /// Run configuration, as for `maglev run` (default: deploy/default.toml if
    /// found).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Replace the built-in controller by this shell command (as for `maglev run`).
    #[arg(long, value_name = "CMD")]
    pub controller_cmd: Option<String>,
    /// Realtime only: SIGSTOP (5-50 ms) and SIGKILL the controller and SIGSTOP the
    /// logger (50-300 ms) at seeded random times; the controller is restarted after
    /// each kill. Faulted stretches are excluded from the determinism verdict.
    #[arg(long)]
    pub chaos: bool,
    /// Run the controller as on another host, bridged over Zenoh (as `maglev run
    /// --via-zenoh`): a soak of the link as well as of the controller.
    #[arg(long)]
    pub via_zenoh: bool,
    /// Mean time between chaos faults (uniform between half and 1.5 times it).
    #[arg(long, value_name = "DURATION", default_value = "10s", value_parser = maglev_runtime::config::parse_duration_s)]
    pub chaos_every: f64,
    /// Seed of the chaos schedule.
    #[arg(long, default_value_t = 1)]
    pub chaos_seed: u64,
    /// Disk budget of the recording (B, kB, MB, GB, TB or KiB, MiB, GiB, TiB): sensor
    /// frames and commands at full rate up to 70 % of it, then every 1000th tick
    /// (`[logger] decimate_every`), nothing of the 10 kHz streams beyond 85 %
    /// (statistics and events go on); 15 % for the flight recorder's files.
    /// Default: scaled to the duration, 3 MB per second of soak in realtime and
    /// 20 MB in lockstep (full rate for the whole soak), at least 5 GB, at most
    /// 80 % of the output folder's free space (said when it cuts).
    #[arg(long, value_name = "SIZE", value_parser = parse_size)]
    pub max_disk: Option<u64>,
    /// Flight recorder: the last this much of every stream at full rate, written to
    /// DIR/flight/ around each anomaly (five misses in a row, the safe state, a
    /// touchdown, a non-finite state, a rejected command, the controller lost);
    /// 0 turns it off.
    #[arg(long, value_name = "DURATION", default_value = "2s", value_parser = maglev_runtime::config::parse_duration_s)]
    pub flight_recorder: f64,
    /// One row of figures per this much wall time. Default: a tenth of the soak,
    /// at least 5 s and at most a minute (a 60 s soak has ten rows).
    #[arg(long, value_name = "DURATION", value_parser = maglev_runtime::config::parse_duration_s)]
    pub row_every: Option<f64>,
    /// Warm-up excluded from the resource verdict. Default: a tenth of the soak
    /// within 5-60 s, and at most half of it.
    #[arg(long, value_name = "DURATION", value_parser = maglev_runtime::config::parse_duration_s)]
    pub warm_up: Option<f64>,
    /// Timing verdict: the deadline misses the controller may cause (its answer
    /// leaving late although the frame reached it in time), per million ticks.
    /// The host's and the transport's misses are reported beside it, not judged.
    #[arg(long, value_name = "PER_MILLION", default_value_t = 100.0)]
    pub controller_miss_budget: f64,
    /// Length of the cyclictest run after a realtime soak, the host's yardstick
    /// beside the timing verdict; 0 skips it. Default: a tenth of the soak, at
    /// least 60 s.
    #[arg(long, value_name = "DURATION", value_parser = maglev_runtime::config::parse_duration_s)]
    pub cyclictest: Option<f64>,
    /// Output folder (default: runs/<unix-time>-soak-<mode>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed of every random source of the run.
    #[arg(long)]
    pub seed: Option<u64>,
    /// iceoryx2 namespace (default: unique per run).
    #[arg(long, value_name = "NS")]
    pub namespace: Option<String>,
    /// Grace period between SIGINT and SIGKILL when stopping the services, ms.
    #[arg(long, default_value_t = 3000)]
    pub grace_ms: u64,
    /// No progress bar and no live rows.
    #[arg(long)]
    pub quiet: bool,
    /// Print soak.json instead of the summary.
    #[arg(long)]
    pub json: bool,
}

/// The default warm-up of a soak (or pass) of `duration_s`: a tenth of it within
/// 5-60 s (the services' first seconds fill their histograms' pages and the
/// allocator's arenas), at most half of it.
fn default_warm_up_s(duration_s: f64) -> f64 {
    (duration_s / 10.0).clamp(5.0, 60.0).min(duration_s / 2.0)
}

impl SoakArgs {
    /// The row period, s: `--row-every`, or a tenth of the soak within 5-60 s.
    pub fn row_every_s(&self) -> f64 {
        self.row_every
            .unwrap_or((self.duration / 10.0).clamp(5.0, 60.0))
    }
}

/// A size with a unit: "500MB", "2GB", "1.5GiB", "4096" (bytes).
pub fn parse_size(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let v: f64 = num.parse().map_err(|_| {
        format!("`{text}` is not a size (a number and a unit such as 500MB or 2GB)")
    })?;
    let mul = match unit.trim() {
        "" | "B" => 1.0,
        "kB" | "KB" => 1e3,
        "MB" => 1e6,
        "GB" => 1e9,
        "TB" => 1e12,
        "KiB" => 1024.0,
        "MiB" => 1024.0 * 1024.0,
        "GiB" => 1024.0 * 1024.0 * 1024.0,
        "TiB" => 1024.0f64.powi(4),
        "PB" => 1e15,
        u => {
            return Err(format!(
                "`{text}`: unknown unit `{u}` (B, kB, MB, GB, TB, PB, KiB, MiB, GiB, TiB)"
            ));
        }
    };
    let bytes = v * mul;
    if !(1e6..=1e15).contains(&bytes) {
        return Err(format!(
            "`{text}`: a disk budget must be between 1 MB and 1 PB"
        ));
    }
    Ok(bytes as u64)
}

/// The shortest soak, s: shorter, the services may not have started before the
/// soak ends, and nothing would be checked.
pub const MIN_DURATION_S: f64 = 1.0;

/// The program of the run's active controller: `--controller-cmd`, else the
/// active one of `[[controllers]]` (`None`: the built-in), and its name.
pub(crate) fn active_program(a: &SoakArgs, cfg: &ResolvedRun) -> (Option<String>, String) {
    let c = &cfg.controllers;
    let active = c.0.get(c.active());
    let name = active.map_or(maglev_types::MAIN_CONTROLLER, |e| e.name.as_str());
    let program = a
        .controller_cmd
        .clone()
        .or_else(|| active.and_then(|e| e.command()).map(str::to_string));
    (program, name.to_string())
}

/// Whether a lockstep soak compares two passes: its law is not the built-in
/// controller's throughout (a program is active, or a switch is planned), so
/// the in-process reference (the built-in) is not the run's law.
pub(crate) fn two_passes(a: &SoakArgs, cfg: &ResolvedRun) -> bool {
    let switches = cfg.controllers.iter().any(|e| e.switch_at_tick.is_some());
    cfg.run.mode == Mode::Lockstep && (active_program(a, cfg).0.is_some() || switches)
}

/// Runs a soak and writes its report.
pub fn soak(a: &SoakArgs, out: &mut dyn std::io::Write) -> Result<u8> {
    for (name, v) in [
        ("--duration", a.duration),
        ("--row-every", a.row_every_s()),
        ("--chaos-every", a.chaos_every),
    ] {
        maglev_runtime::config::check_duration_s(name, v).map_err(anyhow::Error::msg)?;
    }
    if a.duration < MIN_DURATION_S {
        anyhow::bail!(
            "--duration {} s: a soak lasts at least {MIN_DURATION_S} s (it needs ticks to replay and time), `maglev run --duration` for a shorter run",
            a.duration
        );
    }
    if !(a.controller_miss_budget.is_finite() && a.controller_miss_budget >= 0.0) {
        anyhow::bail!(
            "--controller-miss-budget {}: a number of misses per million ticks, 0 or more",
            a.controller_miss_budget
        );
    }
    // Named by the option given, not by the config key it sets.
    if a.flight_recorder > 60.0 {
        anyhow::bail!(
            "--flight-recorder {} s: at most 60 s (0 turns it off)",
            a.flight_recorder
        );
    }
    let mode = match a.mode.as_deref() {
        Some("lockstep") => Some(Mode::Lockstep),
        Some(_) => Some(Mode::Realtime),
        None => None,
    };
    let mut req = RunRequest {
        config: maglev_sim::run::ConfigRequest {
            file: a.config.clone(),
            mode,
            seed: a.seed,
            namespace: a.namespace.clone(),
            ..maglev_sim::run::ConfigRequest::default()
        },
        controller_cmd: a.controller_cmd.clone(),
        grace_ms: a.grace_ms,
        quiet: a.quiet || a.json,
        via_zenoh: a.via_zenoh,
        ..RunRequest::default()
    };
    let mut cfg = soak_config(a, &req)?;
    let mode = cfg.run.mode;
    // Lockstep with a controller of the user's: two passes, half the time each.
    let two_passes = two_passes(a, &cfg);
    let first_s = if two_passes {
        a.duration / 2.0
    } else {
        a.duration
    };
    let dir = match &a.out {
        Some(d) => d.clone(),
        None => crate::launcher::default_out_dir(&format!("soak-{}", mode.as_str())),
    };
    req.out = Some(dir.clone());
    let disk_budget = DiskBudget::choose(a.max_disk, mode, a.duration, free_bytes(&dir));
    apply_disk_budget(&mut cfg, disk_budget.bytes, a.flight_recorder);
    if !(a.quiet || a.json) {
        writeln!(out, "{}", disk_budget.text())?;
    }
    let warm_up_s = a.warm_up.unwrap_or(default_warm_up_s(first_s));
    let reference = if mode == Mode::Lockstep && !two_passes {
        Some(Reference::start(&cfg)?)
    } else {
        None
    };
    let mut watch = Watch {
        active_slot: cfg.controllers.active(),
        peer_pids: Vec::with_capacity(maglev_types::MAX_CONTROLLERS),
        args: SoakArgs {
            duration: first_s,
            quiet: a.quiet || a.json,
            ..a.clone()
        },
        mode,
        node: maglev_runtime::ipc::node("maglev-soak").ok(),
        stats: None,
        events: None,
        publishers: maglev_runtime::origin::RunPublishers::of_this_process(),
        tracks: [Track::default(); 3],
        rows: Vec::new(),
        next_row_s: a.row_every_s(),
        row_faults: 0,
        last_row_t: 0.0,
        chaos: a.chaos.then(|| Chaos {
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(a.chaos_seed),
            every_s: a.chaos_every,
            // The first fault after a tenth of the soak (at least 1 s).
            next_at_s: (a.duration / 10.0).clamp(1.0, 60.0),
            stopped: None,
        }),
        faults: Vec::new(),
        fault_at_ns: Vec::new(),
        safe_state_at_ns: Vec::new(),
        relevitated_at_ns: Vec::new(),
        reference_target: reference.as_ref().map(|r| r.target.clone()),
        last_bar_ns: 0,
        last_rss_ns: 0,
    };
    let (dir, run_report) = crate::launcher::run_resolved(&req, &cfg, &mut watch)?;
    let mut sink = Vec::new();
    let run_exit_status = run_report.print_exit_status(&dir, false, &mut sink)?;
    let wall_s = run_report.wall_s.unwrap_or(0.0);

    judge_recovery(&mut watch);

    let (determinism, replay) = determinism_verdict(a, &cfg, &req, &dir, reference, wall_s, out)?;

    let resources = resource_verdict(&watch.rows, warm_up_s);
    let (timing, timing_figures) =
        timing_verdict(a, &cfg, &dir, (mode, run_report.interrupted, wall_s), out)?;
    let lost_samples = run_report.lost_samples;
    let logger: Option<LoggerStats> = ServiceStats::read(&dir.join("logger.json")).ok();
    let (flight_recorder, recording_reduced) = logger
        .map(|l| (l.extra.flight_recorder, l.extra.recording_reduced))
        .unwrap_or_default();
    let report = SoakReport {
        mode: mode.as_str().to_string(),
        duration_s: a.duration,
        wall_s,
        two_passes,
        interrupted: run_report.interrupted,
        controller: a.controller_cmd.clone().unwrap_or_else(|| "builtin".into()),
        dir: dir.display().to_string(),
        row_every_s: watch.args.row_every_s(),
        warm_up_s,
        rows: watch.rows,
        faults: watch.faults,
        determinism,
        replay,
        resources,
        timing,
        timing_figures,
        run_exit_status,
        disk_bytes: dir_bytes(&dir),
        disk_budget,
        lost_samples,
        flight_recorder,
        recording_reduced,
    };
    write_outputs(&dir, &report)?;
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        write!(out, "{}", summary(&report))?;
    }
    Ok(report.exit_code())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_take_decimal_and_binary_units() {
        assert_eq!(parse_size("5GB"), Ok(5_000_000_000));
        assert_eq!(parse_size("1.5 MiB"), Ok(1_572_864));
        assert_eq!(parse_size("2000000"), Ok(2_000_000));
        assert!(parse_size("5 parsecs").is_err_and(|e| e.contains("unknown unit")));
        assert!(parse_size("100kB").is_err_and(|e| e.contains("between 1 MB")));
        assert!(parse_size("GB").is_err());
    }

    fn verdict(pass: Option<bool>, applies: bool) -> Verdict {
        Verdict {
            pass,
            applies,
            ..Verdict::default()
        }
    }

    #[test]
    fn the_exit_status_counts_only_verdicts_that_apply() {
        let mut r = SoakReport {
            determinism: verdict(Some(true), true),
            resources: verdict(Some(true), true),
            timing: verdict(None, false),
            ..SoakReport::default()
        };
        assert_eq!(r.exit_code(), 0);
        r.interrupted = true;
        assert_eq!(
            r.exit_code(),
            3,
            "an interrupted soak did not check its whole duration"
        );
        r.interrupted = false;
        r.timing = verdict(Some(false), false);
        assert_eq!(r.exit_code(), 0, "a failed verdict that does not apply");
        r.timing = verdict(None, true);
        assert_eq!(r.exit_code(), 3, "one that applies was not checked");
        r.determinism = verdict(Some(false), true);
        assert_eq!(r.exit_code(), 1);
        r.run_exit_status = 2;
        assert_eq!(r.exit_code(), 2);
    }

    fn gap(from_tick: u64, to_tick: u64, cause: &str) -> Gap {
        Gap {
            from_tick,
            to_tick,
            cause: cause.into(),
            detail: String::new(),
        }
    }

    #[test]
    fn a_pass_over_too_little_of_the_run_is_partial() {
        let half = Coverage::of(1000, 2.0, vec![gap(500, 999, "recording_gap")]);
        assert_eq!((half.ticks, half.pct, half.wall_s), (500, 50.0, 1.0));
        let v = Verdict::new(Some(true), "m", "d", half, Some(PASS_COVERAGE_PCT), true);
        assert_eq!((v.word(), v.verdict), ("PARTIAL", "PARTIAL"));
        let r = SoakReport {
            determinism: v,
            resources: verdict(Some(true), true),
            timing: verdict(Some(true), true),
            ..SoakReport::default()
        };
        assert_eq!(r.exit_code(), 3, "PARTIAL is not a PASS");
        // 999 of 1000 ticks is 99.9 %: enough.
        let most = Coverage::of(1000, 2.0, vec![gap(0, 0, "startup")]);
        let v = Verdict::new(Some(true), "m", "d", most, Some(PASS_COVERAGE_PCT), true);
        assert_eq!(v.word(), "PASS");
        // A failure over part of the run is still a failure.
        let some = Coverage::of(1000, 2.0, vec![gap(10, 999, "after_divergence")]);
        let v = Verdict::new(Some(false), "m", "d", some, Some(PASS_COVERAGE_PCT), true);
        assert_eq!(v.word(), "FAIL");
    }

    #[test]
    fn replay_gaps_name_each_unchecked_stretch_by_cause() {
        use crate::replay::{Segment, SegmentEnd};
        let seg = |first_tick, last_tick, checked_to, end| Segment {
            first_tick,
            last_tick,
            commands: 0,
            reproduced: 0,
            checked_to,
            end,
        };
        let o = ReplayOutcome {
            segments: vec![
                seg(
                    2,
                    100,
                    Some(49),
                    SegmentEnd::MissingFrame { tick: 50, to: 59 },
                ),
                seg(120, 199, Some(199), SegmentEnd::Complete),
            ],
            ..ReplayOutcome::default()
        };
        let got: Vec<(u64, u64, String)> = replay_gaps(&o, 250)
            .into_iter()
            .map(|g| (g.from_tick, g.to_tick, g.cause))
            .collect();
        let want = [
            (0, 1, "startup"),
            (50, 59, "recording_gap"),
            (60, 100, "after_recording_gap"),
            (101, 119, "restart"),
            (200, 249, "end"),
        ];
        let want: Vec<(u64, u64, String)> = want
            .iter()
            .map(|(a, b, c)| (*a, *b, c.to_string()))
            .collect();
        assert_eq!(got, want);
        let c = Coverage::of(250, 0.025, replay_gaps(&o, 250));
        assert_eq!(c.ticks, 250 - 2 - 10 - 41 - 19 - 50);
        assert!(
            c.gaps_text().contains("recording_gap 10"),
            "{}",
            c.gaps_text()
        );
    }

    #[test]
    fn resources_that_grow_after_the_warm_up_fail() {
        let row = |t_s: f64, rss_kib: u64, open_files: u64| Row {
            t_s,
            services: [(
                "plant".to_string(),
                ServiceRow {
                    pid: 7,
                    rss_kib,
                    rss_floor_kib: rss_kib,
                    open_files,
                    ..ServiceRow::default()
                },
            )]
            .into_iter()
            .collect(),
            ..Row::default()
        };
        // Growth during the warm-up does not count.
        // (A row counts once it began after the warm-up: the row ending at 10 s
        // ends it.)
        let flat = [
            row(1.0, 1000, 5),
            row(10.0, 40_000, 9),
            row(20.0, 50_000, 9),
            row(40.0, 50_100, 9),
        ];
        assert_eq!(resource_verdict(&flat, 10.0).pass, Some(true));
        // 100 KiB in 20 s is 17.6 MiB/h, over the 4 MiB/h budget of a 49 MiB
        // process, but under the 0.5 MiB a short soak can resolve.
        assert!(
            resource_verdict(&flat, 10.0)
                .detail
                .contains("+17.58 MiB/h")
        );
        let hour = |h: f64, rss_kib, fds| row(3600.0 * h, rss_kib, fds);
        // A 1 h soak: 2.5 MiB in the first minute, then flat: a warm-up step,
        // not a trend (the last 59 minutes decide).
        let mut warm: Vec<Row> = vec![hour(0.0, 50_000, 9), hour(0.017, 52_560, 9)];
        warm.extend((1..=59).map(|m| hour(f64::from(m) / 60.0 + 0.017, 52_560, 9)));
        assert_eq!(resource_verdict(&warm, 60.0).pass, Some(true));
        // 10 MiB over an hour: over 4 MiB/h.
        let leak = [
            hour(0.05, 50_000, 9),
            hour(0.1, 50_000, 9),
            hour(0.55, 55_000, 9),
            hour(1.0, 60_240, 9),
        ];
        let v = resource_verdict(&leak, 10.0);
        assert_eq!(v.pass, Some(false));
        assert!(v.detail.contains("grows 11.11 MiB/h"), "{}", v.detail);
        // Floors that dip for two rows while memory is returned and taken back
        // (the logger between two parts of a split recording, measured: 60 s
        // lockstep, a part every 7 s): no trend, although a least-squares fit
        // through the dip said +102 MiB/h.
        let dip: Vec<Row> = [
            365_484, 365_532, 365_532, 362_940, 362_952, 365_576, 365_604, 365_796, 365_796,
            365_816,
        ]
        .iter()
        .enumerate()
        .map(|(i, &kib)| row(6.0 * (i + 1) as f64, kib, 55))
        .collect();
        let v = resource_verdict(&dip, 6.0);
        assert_eq!(v.pass, Some(true), "{}", v.detail);
        // One more open file that stays: a growth.
        let fds = [
            row(10.0, 50_000, 9),
            row(20.0, 50_000, 9),
            row(30.0, 50_000, 9),
            row(40.0, 50_000, 10),
            row(50.0, 50_000, 10),
        ];
        assert_eq!(resource_verdict(&fds, 10.0).pass, Some(false));
        // One that comes and goes: not a trend.
        let blip = [
            row(10.0, 50_000, 9),
            row(20.0, 50_000, 9),
            row(30.0, 50_000, 10),
            row(40.0, 50_000, 9),
        ];
        assert_eq!(resource_verdict(&blip, 10.0).pass, Some(true));
        assert_eq!(resource_verdict(&fds[..1], 10.0).pass, None);
    }
}
