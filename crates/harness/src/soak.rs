//! `maglev soak`: a long run of the three services, watched live, judged at the end.
//!
//! The soak is a `maglev run` whose length is wall time, with a [`Supervisor`] on
//! the launcher's main thread that every 10 ms reads the services' loop statistics
//! (the stats stream) and their processes (`/proc/<pid>`: resident memory, open
//! files), draws the progress bar, closes one row of figures per `--row-every`
//! (default a minute), injects faults with `--chaos`, and ends the run at the
//! deadline. Then the verdicts:
//!
//! - **determinism**: lockstep with the built-in controller: the plant's digest
//!   equals an in-process reference computed on the fly (a thread following the
//!   plant's tick, no per-tick storage); lockstep with `--controller-cmd`: a second
//!   lockstep pass of the same number of ticks gives the same digest; realtime: the
//!   recording replays bit-exact through the built-in controller (segments per
//!   controller process; a stretch the recording lacks is excluded and counted);
//! - **resources**: resident memory and open files of each process flat after the
//!   warm-up, no major page faults after it;
//! - **timing**: deadline misses per million ticks, next to `cyclictest` on the
//!   plant's core with its period and priority (run after the soak for a tenth of
//!   its length, at least 60 s, where installed).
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

use crate::launcher::{Live, RunRequest, Supervisor};
use crate::replay::ReplayOutcome;
use maglev_sim::run::ResolvedRun;

/// `maglev soak …`
#[derive(Debug, Clone, clap::Args)]
pub struct SoakArgs {
    /// Wall-clock length of the soak: seconds, or a number with a unit (20s, 30min,
    /// 1h).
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
    #[arg(long, value_name = "SIZE", default_value = "5GB", value_parser = parse_size)]
    pub max_disk: u64,
    /// Flight recorder: the last this much of every stream at full rate, written to
    /// DIR/flight/ around each anomaly (five misses in a row, the safe state, a
    /// touchdown, a non-finite state, a rejected command, the controller lost);
    /// 0 turns it off.
    #[arg(long, value_name = "DURATION", default_value = "2s", value_parser = maglev_runtime::config::parse_duration_s)]
    pub flight_recorder: f64,
    /// One row of figures per this much wall time.
    #[arg(long, value_name = "DURATION", default_value = "1min", value_parser = maglev_runtime::config::parse_duration_s)]
    pub row_every: f64,
    /// Warm-up excluded from the resource verdict. Default: a tenth of the soak, at
    /// most 60 s.
    #[arg(long, value_name = "DURATION", value_parser = maglev_runtime::config::parse_duration_s)]
    pub warm_up: Option<f64>,
    /// Length of the cyclictest run after a realtime soak; 0 skips it. Default: a
    /// tenth of the soak, at least 60 s.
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

/// One service's figures over one row.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ServiceRow {
    /// Process id at the end of the row.
    pub pid: u32,
    /// Deadline misses in the row.
    pub misses: u64,
    /// Largest 1-s interval p99 of the period jitter in the row, µs.
    pub jitter_p99_us: f64,
    /// Largest 1-s interval p99.9 of the jitter in the row, µs.
    pub jitter_p999_us: f64,
    /// Largest jitter in the row, µs.
    pub jitter_max_us: f64,
    /// Resident memory at the end of the row (`/proc/<pid>/statm`), KiB.
    pub rss_kib: u64,
    /// Open file descriptors at the end of the row (`/proc/<pid>/fd`).
    pub open_files: u64,
    /// Minor page faults in the row.
    pub minor_faults: u64,
    /// Major page faults (with I/O) in the row.
    pub major_faults: u64,
    /// CPU time in the row over its wall time, % of one core.
    pub cpu_pct: f64,
}

/// One row of the soak report.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Row {
    /// Wall time at the end of the row, s since the services started.
    pub t_s: f64,
    /// Plant ticks done by the end of the row.
    pub plant_ticks: u64,
    /// Plant ticks in the row.
    pub ticks: u64,
    /// Plant safe-state ticks in the row.
    pub safe_state_ticks: u64,
    /// Sensor frames and truth samples missing in the logger's received tick
    /// sequences in the row, seen live (command gaps are not counted: a realtime
    /// controller skips frames when it falls behind). A live sign, not the run's
    /// lost count: that is [`SoakReport::lost_samples`], from the run report.
    pub gaps: u64,
    /// Chaos faults injected in the row.
    pub faults: u32,
    /// Per service: `plant`, `controller`, `logger`.
    pub services: BTreeMap<String, ServiceRow>,
}

/// A fault injected by `--chaos`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fault {
    /// `controller_stop`, `controller_kill` or `logger_stop`.
    pub kind: &'static str,
    /// Wall time, s since the services started.
    pub at_s: f64,
    /// How long the process was stopped (0 for a kill), ms.
    pub stopped_ms: u64,
    /// The process.
    pub pid: u32,
    /// Whether the plant went to its safe state after it.
    pub safe_state: bool,
    /// After a safe state: whether the rotor re-levitated before the next fault or
    /// the end (null when there was no safe state to recover from).
    pub recovered: Option<bool>,
}

/// A verdict: passed, failed, or not checked (with the reason in `detail`).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Verdict {
    /// true passed, false failed, null not checked.
    pub pass: Option<bool>,
    /// How it was checked.
    pub method: String,
    /// What was found.
    pub detail: String,
    /// Ticks the verdict covers.
    pub ticks_covered: u64,
    /// false: the verdict does not apply to this soak (timing in lockstep, which
    /// has no deadlines, or under chaos, whose faults cause misses by design); it
    /// does not count towards the exit status.
    pub applies: bool,
}

impl Verdict {
    fn word(&self) -> &'static str {
        if !self.applies {
            return "N/A";
        }
        match self.pass {
            Some(true) => "PASS",
            Some(false) => "FAIL",
            None => "NOT CHECKED",
        }
    }
}

/// cyclictest beside the soak.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CyclictestFigures {
    /// The command line.
    pub command: String,
    /// Wake-ups measured.
    pub samples: u64,
    /// Wake-ups at least one control period late, per million.
    pub late_by_a_period_per_million: f64,
    /// Percentiles, ns.
    pub latency_ns: maglev_runtime::Percentiles,
}

/// The timing figures.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Timing {
    /// Plant ticks.
    pub ticks: u64,
    /// Plant deadline misses (command not there by the next deadline).
    pub plant_misses: u64,
    /// Plant misses per million ticks.
    pub plant_misses_per_million: f64,
    /// Controller deadline misses (answered later than one period).
    pub controller_misses: u64,
    /// The plant's wake-up jitter over the run, ns.
    pub plant_jitter_ns: Option<maglev_runtime::Percentiles>,
    /// cyclictest on the plant's core, or why not.
    pub cyclictest: Option<CyclictestFigures>,
    /// Why cyclictest did not run, if it did not.
    pub cyclictest_skipped: Option<String>,
}

/// `soak.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SoakReport {
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// Wall time asked, s.
    pub duration_s: f64,
    /// Wall time the services ran, s.
    pub wall_s: f64,
    /// Stopped by SIGINT/SIGTERM before the duration: the verdicts cover what ran.
    pub interrupted: bool,
    /// The controller: `builtin` or the command.
    pub controller: String,
    /// The run folder.
    pub dir: String,
    /// Rows, one per `row_every_s`.
    pub row_every_s: f64,
    /// Warm-up excluded from the resource verdict, s.
    pub warm_up_s: f64,
    /// The rows.
    pub rows: Vec<Row>,
    /// Chaos faults (empty without `--chaos`).
    pub faults: Vec<Fault>,
    /// Determinism verdict.
    pub determinism: Verdict,
    /// The replay behind a realtime determinism verdict.
    pub replay: Option<ReplayOutcome>,
    /// Resource verdict.
    pub resources: Verdict,
    /// Timing verdict (misses per million next to cyclictest; passes when the plant
    /// missed no more than one deadline per million ticks beyond cyclictest's
    /// period-late wake-ups).
    pub timing: Verdict,
    /// The timing figures.
    pub timing_figures: Timing,
    /// The run's verdict (`maglev run`'s exit status: 0 stable, 1 not stable, 2 a
    /// service failed, 3 faults recovered).
    pub run_exit_status: u8,
    /// Bytes in the run folder at the end.
    pub disk_bytes: u64,
    /// Samples lost over the run: the run report's one count (`report.json`
    /// `lost_samples`: published, less recorded, less what the logger left out on
    /// purpose); null when unknown (no logger, or no producer counts).
    pub lost_samples: Option<u64>,
    /// The logger's flight recorder: the files it wrote around anomalies.
    pub flight_recorder: Option<FlightReport>,
    /// Each step down of the recording at the disk budget.
    pub recording_reduced: Vec<RecordingReduced>,
}

impl SoakReport {
    /// Exit status of `maglev soak`: 0 every verdict passed; 1 a verdict failed; 3
    /// none failed but one could not be checked; 2 the run failed.
    pub fn exit_code(&self) -> u8 {
        let all = [&self.determinism, &self.resources, &self.timing];
        let v: Vec<&&Verdict> = all.iter().filter(|v| v.applies).collect();
        let status = if u32::from(self.run_exit_status) == exit_status::SERVICE_FAILED {
            exit_status::SERVICE_FAILED
        } else if v.iter().any(|v| v.pass == Some(false)) {
            exit_status::NOT_STABLE
        } else if v.iter().any(|v| v.pass.is_none()) {
            exit_status::RECOVERED
        } else {
            exit_status::CLEAN
        };
        u8::try_from(status).unwrap_or(u8::MAX)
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
        u => {
            return Err(format!(
                "`{text}`: unknown unit `{u}` (B, kB, MB, GB, TB, KiB, MiB, GiB, TiB)"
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

/// What `/proc/<pid>` says of a process.
#[derive(Debug, Clone, Copy, Default)]
struct ProcSample {
    rss_kib: u64,
    open_files: u64,
}

fn proc_sample(pid: u32) -> ProcSample {
    let statm = std::fs::read_to_string(format!("/proc/{pid}/statm")).unwrap_or_default();
    let pages: u64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    // SAFETY: sysconf(3) has no preconditions.
    #[allow(unsafe_code)]
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    let page_kib = u64::try_from(page).unwrap_or(4096) / 1024;
    let open_files = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| d.count() as u64)
        .unwrap_or(0);
    ProcSample {
        rss_kib: pages * page_kib,
        open_files,
    }
}

const SERVICES: [(&str, u32); 3] = [
    ("plant", service_id::PLANT),
    ("controller", service_id::CONTROLLER),
    ("logger", service_id::LOGGER),
];

/// Per service: the newest stats, the stats at the start of the row and the row's
/// largest interval figures.
#[derive(Debug, Clone, Copy, Default)]
struct Track {
    latest: Option<LoopStats>,
    row_start: Option<LoopStats>,
    p99: u64,
    p999: u64,
    max: u64,
}

fn delta(now: u64, then: u64) -> u64 {
    // A restarted process starts its counters again.
    if now >= then { now - then } else { now }
}

/// The pending end of a SIGSTOP.
#[derive(Debug, Clone, Copy)]
struct Stopped {
    pid: u32,
    until_ns: u64,
}

struct Chaos {
    rng: rand_chacha::ChaCha8Rng,
    every_s: f64,
    next_at_s: f64,
    stopped: Option<Stopped>,
}

fn signal(pid: u32, sig: i32) {
    if let Ok(p) = i32::try_from(pid)
        && p > 0
    {
        // SAFETY: kill(2) on a pid of a child of the launcher, which has not reaped it
        // while its pid is the current one in `Live::pids`.
        #[allow(unsafe_code)]
        unsafe {
            libc::kill(p, sig);
        }
    }
}

/// The soak's eyes on the run.
struct Watch {
    args: SoakArgs,
    mode: Mode,
    node: Option<iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>>,
    stats: Option<maglev_runtime::ipc::Sub<LoopStats>>,
    events: Option<maglev_runtime::ipc::Sub<Event>>,
    tracks: [Track; 3],
    rows: Vec<Row>,
    next_row_s: f64,
    row_faults: u32,
    last_row_t: f64,
    chaos: Option<Chaos>,
    faults: Vec<Fault>,
    fault_at_ns: Vec<u64>,
    safe_state_at_ns: Vec<u64>,
    relevitated_at_ns: Vec<u64>,
    reference_target: Option<Arc<AtomicU64>>,
    last_bar_ns: u64,
}

impl Watch {
    fn connect(&mut self, ns: &str) {
        let Some(node) = &self.node else { return };
        let now = maglev_runtime::now_ns();
        if self.stats.is_none()
            && let Ok(f) = maglev_runtime::ipc::open_existing::<LoopStats>(
                node,
                ns,
                Stream::Stats,
                now,
                &|| true,
            )
        {
            self.stats = maglev_runtime::ipc::subscriber(&f, ns, Stream::Stats).ok();
        }
        if self.events.is_none()
            && let Ok(f) =
                maglev_runtime::ipc::open_existing::<Event>(node, ns, Stream::Events, now, &|| true)
        {
            self.events = maglev_runtime::ipc::subscriber(&f, ns, Stream::Events).ok();
        }
    }

    fn receive(&mut self) {
        if let Some(sub) = &self.stats {
            while let Ok(Some(s)) = maglev_runtime::ipc::receive(sub) {
                if let Some(i) = SERVICES.iter().position(|x| x.1 == s.service) {
                    let t = &mut self.tracks[i];
                    t.p99 = t.p99.max(s.interval_p99_jitter_ns);
                    t.p999 = t.p999.max(s.interval_p999_jitter_ns);
                    t.max = t.max.max(s.interval_max_jitter_ns);
                    if t.row_start.is_none() {
                        t.row_start = Some(LoopStats::default());
                    }
                    t.latest = Some(s);
                }
            }
        }
        if let Some(sub) = &self.events {
            while let Ok(Some(e)) = maglev_runtime::ipc::receive(sub) {
                if e.service != service_id::PLANT {
                    continue;
                }
                match e.kind {
                    event_kind::SAFE_STATE_ENTER => self.safe_state_at_ns.push(e.publish_time_ns),
                    event_kind::RELEVITATED => self.relevitated_at_ns.push(e.publish_time_ns),
                    _ => {}
                }
            }
        }
        if let (Some(target), Some(p)) = (&self.reference_target, self.tracks[0].latest) {
            target.fetch_max(p.tick, Ordering::Relaxed);
        }
    }

    fn close_row(&mut self, live: &Live<'_>) {
        let t_s = live.elapsed.as_secs_f64();
        let wall = (t_s - self.last_row_t).max(1e-9);
        self.last_row_t = t_s;
        let pids = [
            Some(live.pids.plant),
            Some(live.pids.controller),
            live.pids.logger,
        ];
        let mut row = Row {
            t_s,
            faults: std::mem::take(&mut self.row_faults),
            ..Row::default()
        };
        for (i, (name, _)) in SERVICES.iter().enumerate() {
            let t = &mut self.tracks[i];
            let (Some(now), Some(pid)) = (t.latest, pids[i]) else {
                continue;
            };
            let then = t.row_start.unwrap_or_default();
            let p = proc_sample(pid);
            let cpu = delta(
                now.cpu_user_ns + now.cpu_sys_ns,
                then.cpu_user_ns + then.cpu_sys_ns,
            );
            row.services.insert(
                (*name).to_string(),
                ServiceRow {
                    pid,
                    misses: delta(now.deadline_misses, then.deadline_misses),
                    jitter_p99_us: t.p99 as f64 / 1e3,
                    jitter_p999_us: t.p999 as f64 / 1e3,
                    jitter_max_us: t.max as f64 / 1e3,
                    rss_kib: p.rss_kib,
                    open_files: p.open_files,
                    minor_faults: delta(now.minor_faults, then.minor_faults),
                    major_faults: delta(now.major_faults, then.major_faults),
                    cpu_pct: cpu as f64 / 1e9 / wall * 100.0,
                },
            );
            if i == 0 {
                row.plant_ticks = now.tick;
                row.ticks = delta(now.tick, then.tick);
                row.safe_state_ticks = delta(now.safe_state_ticks, then.safe_state_ticks);
            }
            if i == 2 {
                // Sensor and truth gaps are samples lost; command gaps are mostly
                // frames a realtime controller skipped, not losses.
                row.gaps = delta(now.gaps[0] + now.gaps[2], then.gaps[0] + then.gaps[2]);
            }
            t.row_start = Some(now);
            t.p99 = 0;
            t.p999 = 0;
            t.max = 0;
        }
        if !self.args.quiet {
            say(live.bar, row_line(&row));
        }
        self.rows.push(row);
    }

    fn chaos_step(&mut self, live: &Live<'_>) {
        let Some(c) = &mut self.chaos else { return };
        let now = maglev_runtime::now_ns();
        if let Some(s) = c.stopped
            && now >= s.until_ns
        {
            signal(s.pid, libc::SIGCONT);
            c.stopped = None;
        }
        let t = live.elapsed.as_secs_f64();
        if c.stopped.is_some() || t < c.next_at_s {
            return;
        }
        c.next_at_s = t + c.every_s * c.rng.random_range(0.5..1.5);
        let pick: f64 = c.rng.random();
        let (kind, pid, stopped_ms) = if pick < 0.4 {
            (
                "controller_stop",
                live.pids.controller,
                c.rng.random_range(5..=50),
            )
        } else if pick < 0.7 {
            ("controller_kill", live.pids.controller, 0)
        } else if let Some(l) = live.pids.logger {
            ("logger_stop", l, c.rng.random_range(50..=300))
        } else {
            return;
        };
        if stopped_ms > 0 {
            signal(pid, libc::SIGSTOP);
            c.stopped = Some(Stopped {
                pid,
                until_ns: now + stopped_ms * 1_000_000,
            });
        } else {
            signal(pid, libc::SIGKILL);
        }
        self.row_faults += 1;
        self.fault_at_ns.push(now);
        self.faults.push(Fault {
            kind,
            at_s: t,
            stopped_ms,
            pid,
            safe_state: false,
            recovered: None,
        });
        if !self.args.quiet {
            say(
                live.bar,
                format!(
                    "chaos: {kind} (pid {pid}{}) at {t:.1} s",
                    if stopped_ms > 0 {
                        format!(", {stopped_ms} ms")
                    } else {
                        String::new()
                    }
                ),
            );
        }
    }

    /// Ends every pending SIGSTOP (before the services are stopped).
    fn resume_all(&mut self) {
        if let Some(c) = &mut self.chaos
            && let Some(s) = c.stopped.take()
        {
            signal(s.pid, libc::SIGCONT);
        }
    }

    fn bar_message(&self) -> String {
        let l = |i: usize| self.tracks[i].latest;
        let mib = |kib: u64| kib as f64 / 1024.0;
        let misses = l(0).map_or(0, |s| s.deadline_misses);
        let ticks = l(0).map_or(0, |s| s.tick);
        let p99 = l(0).map_or(0.0, |s| s.interval_p99_jitter_ns as f64 / 1e3);
        let gaps: u64 = l(2).map_or(0, |s| s.gaps[0] + s.gaps[2]);
        let rss: Vec<String> = (0..3)
            .map(|i| l(i).map_or("-".into(), |s| format!("{:.0}", mib(s.max_rss_kib))))
            .collect();
        let mut m = format!(
            "ticks {} · misses {misses} · plant p99 {p99:.1} µs · peak RSS {} MiB · gaps {gaps}",
            si(ticks),
            rss.join("/")
        );
        if self.chaos.is_some() {
            m += &format!(" · faults {}", self.faults.len());
        }
        m
    }
}

/// A line above the progress bar, or on stderr when there is no bar to draw (not a
/// terminal), so that a soak logged to a file keeps its rows.
fn say(bar: &indicatif::ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

/// 1234567 → "1.23M".
fn si(v: u64) -> String {
    match v {
        0..1_000 => v.to_string(),
        1_000..1_000_000 => format!("{:.1}k", v as f64 / 1e3),
        1_000_000..1_000_000_000 => format!("{:.2}M", v as f64 / 1e6),
        _ => format!("{:.2}G", v as f64 / 1e9),
    }
}

fn row_line(r: &Row) -> String {
    let s = |n: &str| r.services.get(n).cloned().unwrap_or_default();
    let (p, c, l) = (s("plant"), s("controller"), s("logger"));
    format!(
        "{:>7.0} s  ticks {:>9}  misses {:>4}/{:<4}  p99/p99.9/max µs plant {:.1}/{:.1}/{:.0} controller {:.1}/{:.1}/{:.0}  RSS MiB {:.1}/{:.1}/{:.1}  gaps {}{}",
        r.t_s,
        r.ticks,
        p.misses,
        c.misses,
        p.jitter_p99_us,
        p.jitter_p999_us,
        p.jitter_max_us,
        c.jitter_p99_us,
        c.jitter_p999_us,
        c.jitter_max_us,
        p.rss_kib as f64 / 1024.0,
        c.rss_kib as f64 / 1024.0,
        l.rss_kib as f64 / 1024.0,
        r.gaps,
        if r.faults > 0 {
            format!("  faults {}", r.faults)
        } else {
            String::new()
        }
    )
}

impl Supervisor for Watch {
    fn bar(&mut self, _config: &ResolvedRun) -> Option<indicatif::ProgressBar> {
        if self.args.quiet {
            return Some(indicatif::ProgressBar::hidden());
        }
        let b = indicatif::ProgressBar::new((self.args.duration * 1000.0) as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} soak [{bar:25}] {elapsed_precise} / {duration_precise}  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_message(format!("{} soak starting", self.mode.as_str()));
        Some(b)
    }

    fn poll(&mut self, live: &Live<'_>) -> bool {
        self.connect(&live.config.run.namespace);
        self.receive();
        self.chaos_step(live);
        let t = live.elapsed.as_secs_f64();
        if t >= self.next_row_s {
            self.close_row(live);
            self.next_row_s += self.args.row_every;
        }
        let now = maglev_runtime::now_ns();
        if now >= self.last_bar_ns + 250_000_000 {
            self.last_bar_ns = now;
            live.bar.set_position((t * 1000.0) as u64);
            live.bar.set_message(self.bar_message());
        }
        if t >= self.args.duration {
            self.receive();
            if t - self.last_row_t > 0.5 * self.args.row_every.min(1.0) {
                self.close_row(live);
            }
            self.resume_all();
            return true;
        }
        false
    }

    fn end(&mut self) {
        self.resume_all();
    }
}

/// The reference digest thread of a lockstep soak with the built-in controller.
struct Reference {
    target: Arc<AtomicU64>,
    done: Arc<AtomicBool>,
    handle: std::thread::JoinHandle<Result<(u64, String)>>,
}

impl Reference {
    fn start(cfg: &ResolvedRun) -> Result<Self> {
        let mut r = cfg
            .digest_reference()
            .context("building the in-process reference")?;
        let target = Arc::new(AtomicU64::new(0));
        let done = Arc::new(AtomicBool::new(false));
        let (t, d) = (target.clone(), done.clone());
        let handle = std::thread::Builder::new()
            .name("soak-reference".into())
            .spawn(move || {
                loop {
                    // Read `done` before the target: after it is set the target is
                    // final.
                    let finished = d.load(Ordering::Acquire);
                    let goal = t.load(Ordering::Acquire);
                    // In slices, so that a final target is seen soon.
                    while r.ticks() < goal {
                        r.advance_to(goal.min(r.ticks() + 10_000));
                    }
                    if finished {
                        return Ok((r.ticks(), r.digest()));
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
            })
            .context("starting the reference thread")?;
        Ok(Reference {
            target,
            done,
            handle,
        })
    }

    /// The digest after exactly `ticks` (the plant's final count).
    fn finish(self, ticks: u64) -> Result<(u64, String)> {
        self.target.store(ticks, Ordering::Release);
        self.done.store(true, Ordering::Release);
        match self.handle.join() {
            Ok(r) => r,
            Err(_) => bail!("the reference thread panicked"),
        }
    }
}

/// The plant's final tick count and digest from `DIR/plant.json`.
fn plant_digest(dir: &Path) -> Result<(u64, String)> {
    let path = dir.join("plant.json");
    let s: PlantStats =
        ServiceStats::read(&path).with_context(|| format!("reading {}", path.display()))?;
    if s.extra.digest.is_empty() {
        bail!("{} has no digest", path.display());
    }
    Ok((s.ticks, s.extra.digest))
}

fn dir_bytes(dir: &Path) -> u64 {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return 0;
    };
    rd.flatten()
        .map(|e| match e.metadata() {
            Ok(m) if m.is_dir() => dir_bytes(&e.path()),
            Ok(m) => m.len(),
            Err(_) => 0,
        })
        .sum()
}

/// The resolved configuration of a soak: the run's, with the wall clock ending it
/// (the tick budget the 10-day maximum), the disk budget split 70 / 15 / 15 and,
/// under `--chaos`, controller restarts on.
fn soak_config(a: &SoakArgs, req: &RunRequest) -> Result<ResolvedRun> {
    let mut cfg = crate::launcher::resolve(req)?;
    let mode = cfg.run.mode;
    if a.chaos && mode != Mode::Realtime {
        bail!("--chaos needs --mode realtime: faults make a lockstep run wait, not recover");
    }
    // The wall clock ends the run: the tick budget only has to be large enough.
    cfg.run.ticks = (maglev_runtime::config::MAX_DURATION_S * cfg.control_rate_hz()) as u64;
    // The disk budget: 70 % for the full-rate recording, 15 % for the decimated
    // rest, 15 % for the flight recorder (at most four windows per file, about 480
    // bytes per tick).
    cfg.logger.max_full_rate_mb = (a.max_disk as f64 * 0.70 / 1e6).max(1.0) as u64;
    cfg.logger.max_total_mb = (a.max_disk as f64 * 0.85 / 1e6).max(1.0) as u64;
    cfg.logger.flight_recorder_ms = (a.flight_recorder * 1e3).round() as u64;
    let flight_file_bytes = 4.0 * a.flight_recorder * cfg.control_rate_hz() * 480.0;
    cfg.logger.flight_recorder_max =
        ((a.max_disk as f64 * 0.15 / flight_file_bytes.max(1.0)) as u64).clamp(1, 100_000);
    if a.chaos {
        cfg.run.controller_restart = RestartPolicy::OnFailure;
        cfg.run.controller_restart_max = maglev_runtime::config::MAX_CONTROLLER_RESTARTS;
    }
    Ok(cfg)
}

/// Chaos recovery: after each fault, a safe state (if any) must be followed by a
/// re-levitation before the next fault or the end.
fn judge_recovery(watch: &mut Watch) {
    let end_ns = u64::MAX;
    for i in 0..watch.faults.len() {
        let from = watch.fault_at_ns[i];
        let to = watch.fault_at_ns.get(i + 1).copied().unwrap_or(end_ns);
        let safe = watch.safe_state_at_ns.iter().any(|&t| t >= from && t < to);
        watch.faults[i].safe_state = safe;
        if safe {
            let last_safe = watch
                .safe_state_at_ns
                .iter()
                .filter(|&&t| t >= from && t < to)
                .max()
                .copied()
                .unwrap_or(from);
            watch.faults[i].recovered = Some(
                watch
                    .relevitated_at_ns
                    .iter()
                    .any(|&t| t >= last_safe && t < to),
            );
        }
    }
}

/// The determinism verdict, and the replay behind it in realtime.
fn determinism_verdict(
    a: &SoakArgs,
    cfg: &ResolvedRun,
    req: &RunRequest,
    dir: &Path,
    reference: Option<Reference>,
    out: &mut dyn std::io::Write,
) -> Result<(Verdict, Option<ReplayOutcome>)> {
    let two_passes = cfg.run.mode == Mode::Lockstep && a.controller_cmd.is_some();
    let mut replay = None;
    let determinism = if let Some(r) = reference {
        let (ticks, digest) = plant_digest(dir)?;
        let (rt, rd) = r.finish(ticks)?;
        Verdict {
            pass: Some(rt == ticks && rd == digest),
            method: "lockstep: the plant's trajectory digest against an in-process reference computed on the fly (built-in controller, same seed)".into(),
            detail: if rd == digest {
                format!("digest {digest} equal over {ticks} ticks")
            } else {
                format!("the plant's digest {digest} over {ticks} ticks differs from the reference's {rd} over {rt}")
            },
            ticks_covered: if rd == digest { ticks } else { 0 },
            applies: true,
        }
    } else if two_passes {
        let (ticks, digest) = plant_digest(dir)?;
        let second = dir.join("second-pass");
        let mut cfg2 = cfg.clone();
        cfg2.run.ticks = ticks;
        cfg2.run.namespace = format!("{}-2", cfg.run.namespace);
        let req2 = RunRequest {
            out: Some(second.clone()),
            ..req.clone()
        };
        if !a.quiet && !a.json {
            writeln!(
                out,
                "maglev soak: second lockstep pass, {ticks} ticks, into {}",
                second.display()
            )?;
        }
        crate::launcher::run_resolved(&req2, &cfg2, &mut crate::launcher::NoSupervisor)?;
        let (t2, d2) = plant_digest(&second)?;
        Verdict {
            pass: Some(t2 == ticks && d2 == digest),
            method: "lockstep, controller of the user's: two passes of the same number of ticks, digests compared".into(),
            detail: if t2 == ticks && d2 == digest {
                format!("digest {digest} equal in both passes over {ticks} ticks")
            } else {
                format!("pass 1: {digest} over {ticks} ticks; pass 2: {d2} over {t2} ticks")
            },
            ticks_covered: if d2 == digest { ticks } else { 0 },
            applies: true,
        }
    } else {
        if !a.quiet && !a.json {
            writeln!(out, "maglev soak: replaying the recording")?;
        }
        let replayed = match &a.controller_cmd {
            Some(c) => crate::replay_process::replay_process(dir, Some(c)),
            None => crate::replay::replay_builtin(dir),
        };
        match replayed {
            Ok(o) => {
                let v = Verdict {
                    pass: Some(o.first_divergence.is_none() && o.reproduced > 0),
                    method: format!(
                        "realtime: the recording's sensor frames replayed through {}, every command compared bit for bit (one segment per controller process)",
                        o.controller
                    ),
                    detail: o.describe().replace('\n', "; "),
                    ticks_covered: o.ticks_covered,
                    applies: true,
                };
                replay = Some(o);
                v
            }
            Err(e) => Verdict {
                pass: Some(false),
                method: "realtime: replay of the recording".into(),
                detail: format!("the recording could not be replayed: {e:#}"),
                ticks_covered: 0,
                applies: true,
            },
        }
    };

    Ok((determinism, replay))
}

/// Runs a soak and writes its report.
pub fn soak(a: &SoakArgs, out: &mut dyn std::io::Write) -> Result<u8> {
    for (name, v) in [
        ("--duration", a.duration),
        ("--row-every", a.row_every),
        ("--chaos-every", a.chaos_every),
    ] {
        maglev_runtime::config::check_duration_s(name, v).map_err(anyhow::Error::msg)?;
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
    let cfg = soak_config(a, &req)?;
    let mode = cfg.run.mode;
    let external = a.controller_cmd.is_some();
    // Lockstep with a controller of the user's: two passes, half the time each.
    let two_passes = mode == Mode::Lockstep && external;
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
    let warm_up_s = a.warm_up.unwrap_or((a.duration / 10.0).min(60.0));
    let reference = if mode == Mode::Lockstep && !external {
        Some(Reference::start(&cfg)?)
    } else {
        None
    };
    let mut watch = Watch {
        args: SoakArgs {
            duration: first_s,
            quiet: a.quiet || a.json,
            ..a.clone()
        },
        mode,
        node: maglev_runtime::ipc::node("maglev-soak").ok(),
        stats: None,
        events: None,
        tracks: [Track::default(); 3],
        rows: Vec::new(),
        next_row_s: a.row_every,
        row_faults: 0,
        last_row_t: 0.0,
        chaos: a.chaos.then(|| Chaos {
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(a.chaos_seed),
            every_s: a.chaos_every,
            next_at_s: warm_up_s.max(1.0),
            stopped: None,
        }),
        faults: Vec::new(),
        fault_at_ns: Vec::new(),
        safe_state_at_ns: Vec::new(),
        relevitated_at_ns: Vec::new(),
        reference_target: reference.as_ref().map(|r| r.target.clone()),
        last_bar_ns: 0,
    };
    let (dir, run_report) = crate::launcher::run_resolved(&req, &cfg, &mut watch)?;
    let mut sink = Vec::new();
    let run_exit_status = run_report.print_exit_status(&dir, false, &mut sink)?;
    let wall_s = run_report.wall_s.unwrap_or(0.0);

    judge_recovery(&mut watch);

    let (determinism, replay) = determinism_verdict(a, &cfg, &req, &dir, reference, out)?;

    let resources = resource_verdict(&watch.rows, warm_up_s);
    let (timing, timing_figures) =
        timing_verdict(a, &cfg, &dir, mode, run_report.interrupted, out)?;
    let lost_samples = run_report.lost_samples;
    let logger: Option<LoggerStats> = ServiceStats::read(&dir.join("logger.json")).ok();
    let (flight_recorder, recording_reduced) = logger
        .map(|l| (l.extra.flight_recorder, l.extra.recording_reduced))
        .unwrap_or_default();
    let report = SoakReport {
        mode: mode.as_str().to_string(),
        duration_s: a.duration,
        wall_s,
        interrupted: run_report.interrupted,
        controller: a.controller_cmd.clone().unwrap_or_else(|| "builtin".into()),
        dir: dir.display().to_string(),
        row_every_s: a.row_every,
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

/// Flat resources after the warm-up: per service (the last process of it), resident
/// memory grew by at most 1 % + 512 KiB, open files did not grow, no major faults.
fn resource_verdict(rows: &[Row], warm_up_s: f64) -> Verdict {
    let after: Vec<&Row> = rows.iter().filter(|r| r.t_s > warm_up_s).collect();
    let mut problems = Vec::new();
    let mut figures = Vec::new();
    let mut checked = 0;
    for (name, _) in SERVICES {
        let last_pid = after
            .last()
            .and_then(|r| r.services.get(name))
            .map(|s| s.pid);
        let Some(pid) = last_pid else { continue };
        let of_pid: Vec<&ServiceRow> = after
            .iter()
            .filter_map(|r| r.services.get(name))
            .filter(|s| s.pid == pid)
            .collect();
        let (Some(first), Some(last)) = (of_pid.first(), of_pid.last()) else {
            continue;
        };
        checked += 1;
        let grew = last.rss_kib.saturating_sub(first.rss_kib);
        let allowed = first.rss_kib / 100 + 512;
        let major: u64 = of_pid.iter().skip(1).map(|s| s.major_faults).sum();
        figures.push(format!(
            "{name} RSS {:.1} → {:.1} MiB, open files {} → {}, major faults {major}",
            first.rss_kib as f64 / 1024.0,
            last.rss_kib as f64 / 1024.0,
            first.open_files,
            last.open_files
        ));
        if grew > allowed {
            problems.push(format!("{name}'s resident memory grew by {grew} KiB"));
        }
        if last.open_files > first.open_files {
            problems.push(format!(
                "{name}'s open files grew from {} to {}",
                first.open_files, last.open_files
            ));
        }
        if major > 0 {
            problems.push(format!(
                "{name} had {major} major page faults after the warm-up"
            ));
        }
    }
    let method = format!(
        "per process, from the first row after the {warm_up_s:.0} s warm-up to the last: resident memory (/proc/<pid>/statm) grows by at most 1 % + 512 KiB, open files (/proc/<pid>/fd) do not grow, no major page faults (process-wide, from getrusage)"
    );
    if checked == 0 || after.len() < 2 {
        return Verdict {
            pass: None,
            method,
            detail: format!(
                "not checked: fewer than two rows after the warm-up ({} rows)",
                after.len()
            ),
            ticks_covered: 0,
            applies: true,
        };
    }
    Verdict {
        pass: Some(problems.is_empty()),
        method,
        detail: if problems.is_empty() {
            figures.join("; ")
        } else {
            format!("{}; {}", problems.join("; "), figures.join("; "))
        },
        ticks_covered: 0,
        applies: true,
    }
}

fn timing_verdict(
    a: &SoakArgs,
    cfg: &ResolvedRun,
    dir: &Path,
    mode: Mode,
    interrupted: bool,
    out: &mut dyn std::io::Write,
) -> Result<(Verdict, Timing)> {
    let plant: Option<PlantStats> = ServiceStats::read(&dir.join("plant.json")).ok();
    let ctl: Option<ControllerStats> = ServiceStats::read(&dir.join("controller.json")).ok();
    let ticks = plant.as_ref().map_or(0, |p| p.ticks);
    let misses = plant.as_ref().map_or(0, |p| p.deadline_misses);
    let per_million = |n: u64, of: u64| {
        if of > 0 {
            n as f64 * 1e6 / of as f64
        } else {
            0.0
        }
    };
    let mut t = Timing {
        ticks,
        plant_misses: misses,
        plant_misses_per_million: per_million(misses, ticks),
        controller_misses: ctl.as_ref().map_or(0, |c| c.deadline_misses),
        plant_jitter_ns: plant.as_ref().map(|p| p.period_jitter_ns),
        ..Timing::default()
    };
    if mode == Mode::Lockstep {
        t.cyclictest_skipped = Some("lockstep: no deadlines".into());
        return Ok((
            Verdict {
                pass: None,
                method: "misses per million ticks".into(),
                detail: "a lockstep run has no deadlines".into(),
                ticks_covered: 0,
                applies: false,
            },
            t,
        ));
    }
    let period_us = (1e6 / cfg.control_rate_hz()).round() as u64;
    let secs = a.cyclictest.unwrap_or((a.duration / 10.0).max(60.0));
    let spec = &cfg.rt.plant.spec;
    if secs <= 0.0 {
        t.cyclictest_skipped = Some("skipped (--cyclictest 0)".into());
    } else if interrupted {
        t.cyclictest_skipped = Some("skipped: the soak was interrupted".into());
    } else if !maglev_runtime::cyclictest::installed() {
        t.cyclictest_skipped = Some("cyclictest is not installed (Debian: rt-tests)".into());
    } else {
        if !a.quiet && !a.json {
            writeln!(
                out,
                "maglev soak: cyclictest on core {} for {secs:.0} s",
                spec.core.unwrap_or(0)
            )?;
        }
        match maglev_runtime::cyclictest::run(
            spec.core.unwrap_or(0),
            spec.priority.max(1),
            period_us,
            secs.ceil() as u64,
        ) {
            Ok(c) => {
                let late = c.at_least(period_us);
                t.cyclictest = Some(CyclictestFigures {
                    command: c.command.clone(),
                    samples: c.samples(),
                    late_by_a_period_per_million: per_million(late, c.samples()),
                    latency_ns: c.percentiles(),
                });
            }
            Err(e) => t.cyclictest_skipped = Some(e.to_string()),
        }
    }
    let method = "plant deadline misses per million ticks, next to cyclictest's wake-ups at least one period late per million on the same core; passes when the plant's rate is at most cyclictest's plus 1 per million".to_string();
    let verdict = match &t.cyclictest {
        _ if a.chaos => Verdict {
            pass: None,
            method,
            detail: format!(
                "the chaos faults cause misses by design; plant {:.1} misses per million ticks ({misses} of {ticks}){}",
                t.plant_misses_per_million,
                t.cyclictest.as_ref().map_or(String::new(), |c| format!(
                    "; cyclictest {:.1} period-late wake-ups per million",
                    c.late_by_a_period_per_million
                ))
            ),
            ticks_covered: ticks,
            applies: false,
        },
        Some(c) => Verdict {
            pass: Some(t.plant_misses_per_million <= c.late_by_a_period_per_million + 1.0),
            method,
            detail: format!(
                "plant {:.1} misses per million ticks ({misses} of {ticks}); cyclictest {:.1} period-late wake-ups per million ({} samples, max {:.0} µs)",
                t.plant_misses_per_million,
                c.late_by_a_period_per_million,
                c.samples,
                c.latency_ns.max as f64 / 1e3
            ),
            ticks_covered: ticks,
            applies: true,
        },
        None => Verdict {
            pass: None,
            method,
            detail: format!(
                "plant {:.1} misses per million ticks ({misses} of {ticks}); no yardstick: {}",
                t.plant_misses_per_million,
                t.cyclictest_skipped.clone().unwrap_or_default()
            ),
            ticks_covered: ticks,
            applies: true,
        },
    };
    Ok((verdict, t))
}

fn summary(r: &SoakReport) -> String {
    let mut s = format!(
        "maglev soak: {} mode, {:.0} s wall ({} rows), controller {}\n",
        r.mode,
        r.wall_s,
        r.rows.len(),
        r.controller
    );
    if r.interrupted {
        s += &format!(
            "INTERRUPTED after {:.0} s of {:.0} s: the verdicts cover only what ran\n",
            r.wall_s, r.duration_s
        );
    }
    for (name, v) in [
        ("determinism", &r.determinism),
        ("resources", &r.resources),
        ("timing", &r.timing),
    ] {
        s += &format!("{name:<12} {:<11} {}\n", v.word(), v.detail);
    }
    if !r.faults.is_empty() {
        let recovered = r
            .faults
            .iter()
            .filter(|f| f.recovered == Some(true))
            .count();
        let safe = r.faults.iter().filter(|f| f.safe_state).count();
        let failed = r
            .faults
            .iter()
            .filter(|f| f.recovered == Some(false))
            .count();
        s += &format!(
            "chaos        {} faults, {safe} sent the plant to its safe state, {recovered} of those re-levitated, {failed} did not\n",
            r.faults.len()
        );
    }
    if let Some(f) = &r.flight_recorder {
        s += &format!(
            "flight recorder {} file{} in flight/ ({} anomalies)\n",
            f.files.len(),
            if f.files.len() == 1 { "" } else { "s" },
            f.anomalies
        );
    }
    if let Some(first) = r.recording_reduced.first() {
        s += &format!(
            "disk budget: full rate until tick {}, then every {} ticks\n",
            first.last_full_rate_tick, first.every
        );
    }
    s += &format!(
        "lost samples {} (the run report's count); disk used {:.1} MB; run exit status {}\nfiles in {} (soak.md, soak.json, soak-timeline.png)\n",
        lost_text(r.lost_samples),
        r.disk_bytes as f64 / 1e6,
        r.run_exit_status,
        r.dir
    );
    s
}

fn write_outputs(dir: &Path, r: &SoakReport) -> Result<()> {
    let json_path = dir.join("soak.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(r)? + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    let md_path = dir.join("soak.md");
    std::fs::write(&md_path, markdown(r))
        .with_context(|| format!("writing {}", md_path.display()))?;
    plot(dir, r)?;
    Ok(())
}

fn markdown(r: &SoakReport) -> String {
    let mut m = format!(
        "# Soak: {} mode, {:.0} s\n\nController: `{}`. Machine: {}. Rows every {:.0} s; warm-up {:.0} s.\n\n",
        r.mode,
        r.wall_s,
        r.controller,
        maglev_report::run_report::host_description(),
        r.row_every_s,
        r.warm_up_s
    );
    if r.interrupted {
        m += &format!(
            "**Interrupted** after {:.0} s of {:.0} s: the verdicts cover only what ran.\n\n",
            r.wall_s, r.duration_s
        );
    }
    m += "## Verdicts\n\n| verdict | result | how | found |\n| --- | --- | --- | --- |\n";
    for (name, v) in [
        ("determinism", &r.determinism),
        ("resources", &r.resources),
        ("timing", &r.timing),
    ] {
        m += &format!(
            "| {name} | **{}** | {} | {} |\n",
            v.word(),
            v.method,
            v.detail
        );
    }
    let t = &r.timing_figures;
    m += &format!(
        "\nPlant: {} ticks, {} deadline misses ({:.1} per million); controller misses {}.",
        t.ticks, t.plant_misses, t.plant_misses_per_million, t.controller_misses
    );
    if let Some(p) = &t.plant_jitter_ns {
        m += &format!(
            " Plant wake-up jitter p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs.",
            p.p99 as f64 / 1e3,
            p.p999 as f64 / 1e3,
            p.max as f64 / 1e3
        );
    }
    if let Some(c) = &t.cyclictest {
        m += &format!(
            " cyclictest (`{}`): {} wake-ups, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs, {:.1} per million at least a period late.",
            c.command,
            c.samples,
            c.latency_ns.p99 as f64 / 1e3,
            c.latency_ns.p999 as f64 / 1e3,
            c.latency_ns.max as f64 / 1e3,
            c.late_by_a_period_per_million
        );
    } else if let Some(why) = &t.cyclictest_skipped {
        m += &format!(" cyclictest: {why}.");
    }
    m += &format!(
        "\n\nLost samples: {} (the run report's count; the rows' gaps are the logger's live sign of them). Disk used: {:.1} MB. The run's own report: report.md (exit status {}).\n\n![timeline](soak-timeline.png)\n\n## Rows\n\n",
        lost_text(r.lost_samples),
        r.disk_bytes as f64 / 1e6,
        r.run_exit_status
    );
    m += "| t s | ticks | safe | gaps | faults | service | misses | jitter p99 / p99.9 / max µs | RSS MiB | files | minor / major faults | CPU % |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
    for row in &r.rows {
        for (i, (name, s)) in row.services.iter().enumerate() {
            let lead = if i == 0 {
                format!(
                    "| {:.0} | {} | {} | {} | {} ",
                    row.t_s, row.ticks, row.safe_state_ticks, row.gaps, row.faults
                )
            } else {
                "| | | | | ".to_string()
            };
            m += &format!(
                "{lead}| {name} | {} | {:.1} / {:.1} / {:.0} | {:.1} | {} | {} / {} | {:.0} |\n",
                s.misses,
                s.jitter_p99_us,
                s.jitter_p999_us,
                s.jitter_max_us,
                s.rss_kib as f64 / 1024.0,
                s.open_files,
                s.minor_faults,
                s.major_faults,
                s.cpu_pct
            );
        }
    }
    if !r.faults.is_empty() {
        m += "\n## Chaos faults\n\n| t s | fault | pid | stopped ms | safe state | re-levitated |\n| --- | --- | --- | --- | --- | --- |\n";
        for f in &r.faults {
            m += &format!(
                "| {:.1} | {} | {} | {} | {} | {} |\n",
                f.at_s,
                f.kind,
                f.pid,
                f.stopped_ms,
                f.safe_state,
                f.recovered.map_or("-".into(), |b| b.to_string())
            );
        }
    }
    m
}

fn plot(dir: &Path, r: &SoakReport) -> Result<()> {
    use maglev_report::plot::{Line, Panel, time_plot};
    let series = |f: &dyn Fn(&ServiceRow) -> f64| -> Vec<Line> {
        SERVICES
            .iter()
            .map(|(name, _)| Line {
                label: (*name).to_string(),
                points: r
                    .rows
                    .iter()
                    .filter_map(|row| row.services.get(*name).map(|s| (row.t_s, f(s))))
                    .collect(),
            })
            .filter(|l| !l.points.is_empty())
            .collect()
    };
    let panel = |y: &str, lines: Vec<Line>| Panel {
        y_label: y.into(),
        lines,
        limit: None,
        show_limit_range: false,
    };
    let panels = [
        panel("jitter p99 per row [µs]", series(&|s| s.jitter_p99_us)),
        panel("jitter max per row [µs]", series(&|s| s.jitter_max_us)),
        panel("misses per row", series(&|s| s.misses as f64)),
        panel(
            "resident memory [MiB]",
            series(&|s| s.rss_kib as f64 / 1024.0),
        ),
    ];
    let path = dir.join("soak-timeline.png");
    time_plot(
        &path,
        &format!("soak, {} mode: per row (t = wall time, s)", r.mode),
        &panels,
    )
    .with_context(|| format!("drawing {}", path.display()))?;
    Ok(())
}

/// A lost-sample count for the console and soak.md ("unknown" when unknown).
fn lost_text(n: Option<u64>) -> String {
    n.map_or_else(|| "unknown".into(), |n| n.to_string())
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
        r.timing = verdict(Some(false), false);
        assert_eq!(r.exit_code(), 0, "a failed verdict that does not apply");
        r.timing = verdict(None, true);
        assert_eq!(r.exit_code(), 3, "one that applies was not checked");
        r.determinism = verdict(Some(false), true);
        assert_eq!(r.exit_code(), 1);
        r.run_exit_status = 2;
        assert_eq!(r.exit_code(), 2);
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
                    open_files,
                    ..ServiceRow::default()
                },
            )]
            .into_iter()
            .collect(),
            ..Row::default()
        };
        // Growth during the warm-up does not count.
        let flat = [
            row(1.0, 1000, 5),
            row(20.0, 50_000, 9),
            row(40.0, 50_100, 9),
        ];
        assert_eq!(resource_verdict(&flat, 10.0).pass, Some(true));
        let leak = [row(20.0, 50_000, 9), row(40.0, 60_000, 9)];
        let v = resource_verdict(&leak, 10.0);
        assert_eq!(v.pass, Some(false));
        assert!(v.detail.contains("grew by 10000 KiB"), "{}", v.detail);
        let fds = [row(20.0, 50_000, 9), row(40.0, 50_000, 10)];
        assert_eq!(resource_verdict(&fds, 10.0).pass, Some(false));
        assert_eq!(resource_verdict(&fds[..1], 10.0).pass, None);
    }
}
