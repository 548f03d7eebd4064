//! What a soak found: its rows, faults, verdicts and timing, as `soak.json` holds them.

use super::*;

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
    /// The lowest resident memory in the row (sampled every 100 ms), KiB: what
    /// the resource verdict's trend is fitted to, so that memory held a moment
    /// (a flight-recorder capture being written) is not taken for growth.
    pub rss_floor_kib: u64,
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
    /// The plant's misses in the row by cause (`maglev_types::miss_cause` names;
    /// a miss still awaiting its answer at a row's end counts as never answered
    /// there, and moves to its cause in the row where the answer came).
    pub plant_misses_by_cause: BTreeMap<String, u64>,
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

/// A stretch of the run's ticks a verdict did not check, and why.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Gap {
    /// First tick not checked.
    pub from_tick: u64,
    /// Last tick not checked.
    pub to_tick: u64,
    /// Why (`startup`, `restart`, `recording_gap`, `after_recording_gap`,
    /// `decimated`, `recording_end`, `after_divergence`, `warm_up`, `end`).
    pub cause: String,
    /// The cause in words.
    pub detail: String,
}

impl Gap {
    /// Ticks in it.
    pub fn ticks(&self) -> u64 {
        self.to_tick + 1 - self.from_tick
    }
}

/// What a verdict covered of the run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Coverage {
    /// The run's ticks (the plant's count).
    pub run_ticks: u64,
    /// Ticks the verdict checked.
    pub ticks: u64,
    /// `ticks` of `run_ticks`, %.
    pub pct: f64,
    /// The wall time of the checked ticks, s: the run's wall time pro rata (in
    /// realtime, ticks × period).
    pub wall_s: f64,
    /// The ticks not checked, in order, each with its cause.
    pub gaps: Vec<Gap>,
}

impl Coverage {
    /// Coverage of `run_ticks` ticks lasting `run_wall_s`, with `gaps` not checked.
    pub(crate) fn of(run_ticks: u64, run_wall_s: f64, gaps: Vec<Gap>) -> Self {
        let missed: u64 = gaps.iter().map(Gap::ticks).sum();
        let ticks = run_ticks.saturating_sub(missed);
        let frac = if run_ticks > 0 {
            ticks as f64 / run_ticks as f64
        } else {
            0.0
        };
        Coverage {
            run_ticks,
            ticks,
            pct: frac * 100.0,
            wall_s: run_wall_s * frac,
            gaps,
        }
    }

    /// Nothing of the run checked.
    pub(crate) fn none(run_ticks: u64) -> Self {
        Coverage {
            run_ticks,
            ..Coverage::default()
        }
    }

    /// The unchecked ticks by cause, in words ("recording_gap 268, restart 1 210").
    pub fn gaps_text(&self) -> String {
        let mut by: BTreeMap<&str, u64> = BTreeMap::new();
        for g in &self.gaps {
            *by.entry(g.cause.as_str()).or_default() += g.ticks();
        }
        by.iter()
            .map(|(c, n)| format!("{c} {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// The share of the run's ticks a determinism PASS needs checked, %: below it the
/// verdict is PARTIAL even when every checked command matched.
pub const PASS_COVERAGE_PCT: f64 = 99.9;

/// A verdict: passed, failed, partial or not checked (with the reason in `detail`).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Verdict {
    /// `PASS`, `PARTIAL` (everything checked passed, but less of the run than
    /// `min_coverage_pct`), `FAIL`, `NOT CHECKED` or `N/A`.
    pub verdict: &'static str,
    /// true passed (the checked part), false failed, null not checked.
    pub pass: Option<bool>,
    /// How it was checked.
    pub method: String,
    /// What was found.
    pub detail: String,
    /// What of the run the verdict checked, and the gaps.
    pub coverage: Coverage,
    /// The coverage a PASS needs, % of the run's ticks (null: any).
    pub min_coverage_pct: Option<f64>,
    /// false: the verdict does not apply to this soak (timing in lockstep, which
    /// has no deadlines, or under chaos, whose faults cause misses by design); it
    /// does not count towards the exit status.
    pub applies: bool,
}

impl Verdict {
    /// A verdict, its word set from the rest.
    pub(crate) fn new(
        pass: Option<bool>,
        method: impl Into<String>,
        detail: impl Into<String>,
        coverage: Coverage,
        min_coverage_pct: Option<f64>,
        applies: bool,
    ) -> Self {
        let mut v = Verdict {
            verdict: "",
            pass,
            method: method.into(),
            detail: detail.into(),
            coverage,
            min_coverage_pct,
            applies,
        };
        v.verdict = v.word();
        v
    }

    /// Whether the checked part passed but covered too little of the run.
    pub fn partial(&self) -> bool {
        self.pass == Some(true) && self.min_coverage_pct.is_some_and(|m| self.coverage.pct < m)
    }

    pub(crate) fn word(&self) -> &'static str {
        if !self.applies {
            return "N/A";
        }
        match self.pass {
            Some(true) if self.partial() => "PARTIAL",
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
    /// Plant misses by cause (`maglev_types::miss_cause` names), adding up to
    /// `plant_misses`.
    pub plant_misses_by_cause: BTreeMap<String, u64>,
    /// Controller deadline misses (answered later than one period).
    pub controller_misses: u64,
    /// The plant's wake-up jitter over the run, ns: the host's noise on the
    /// plant's core as it was during the soak.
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
    /// Wall time the services ran, s (the first pass's, with two passes).
    pub wall_s: f64,
    /// Lockstep with a controller of the user's: the soak ran two passes of half
    /// the duration each, the second repeating the first's ticks for the
    /// determinism verdict; rows, resources and the run's figures are the first's.
    pub two_passes: bool,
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
    /// Timing verdict: the misses the controller caused (`controller_late`) per
    /// million ticks against `--controller-miss-budget`; the host's and the
    /// transport's beside it, with the plant's wake-up jitter during the soak and
    /// cyclictest after it.
    pub timing: Verdict,
    /// The timing figures.
    pub timing_figures: Timing,
    /// The run's verdict (`maglev run`'s exit status: 0 stable, 1 not stable, 2 a
    /// service failed, 3 faults recovered).
    pub run_exit_status: u8,
    /// Bytes in the run folder at the end.
    pub disk_bytes: u64,
    /// The disk budget the soak ran with and what chose it.
    pub disk_budget: DiskBudget,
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
    /// none failed but one could not be checked, or the soak was interrupted
    /// before its duration (the rest of it was not checked); 2 the run failed.
    pub fn exit_code(&self) -> u8 {
        let all = [&self.determinism, &self.resources, &self.timing];
        let v: Vec<&&Verdict> = all.iter().filter(|v| v.applies).collect();
        let status = if u32::from(self.run_exit_status) == exit_status::SERVICE_FAILED {
            exit_status::SERVICE_FAILED
        } else if v.iter().any(|v| v.pass == Some(false)) {
            exit_status::NOT_STABLE
        } else if self.interrupted || v.iter().any(|v| v.pass.is_none() || v.partial()) {
            exit_status::RECOVERED
        } else {
            exit_status::CLEAN
        };
        u8::try_from(status).unwrap_or(u8::MAX)
    }
}
