//! The run report as one typed struct, built in one place from everything a run
//! folder holds.
//!
//! Sources, best first for each figure:
//! - the services' own final statistics files (`plant.json`, `controller.json`,
//!   `logger.json`): written by each service when its loop ends, they exist even
//!   when the logger died, so the verdict, the simulated time (the plant's ticks)
//!   and the published counts come from them;
//! - the logger's `run.mcap` (complete or truncated): events, what was recorded,
//!   CPU and memory, the trajectory, and the last loop statistics of a service that
//!   died before writing its file;
//! - the HdrHistogram interval logs (`*.hlog`): every percentile;
//! - the launcher's `launcher.json`: exit statuses, restarts, early failures.
//!
//! [`RunReport::source`] names what each part came from.

use std::collections::BTreeMap;
use std::path::Path;

use hdrhistogram::Histogram;
use maglev_runtime::Percentiles;
use maglev_runtime::config::Mode;
use maglev_runtime::histlog::percentiles;
use maglev_runtime::stats::{
    ControllerStats, LoggerStats, PlantFigures, PlantStats, ServiceStats, StreamLog,
};
use maglev_types::LoopStats;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::recording::McapSummary;
use maglev_sim::run::ResolvedRun;

/// The three services, in report order.
pub const SERVICES: [&str; 3] = ["plant", "controller", "logger"];

/// Where the parts of the report came from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Sources {
    /// Verdict, maxima and simulated time: `plant.json` (the plant's final
    /// statistics), `run.mcap` (its final or last loop statistics and the recorded
    /// truth), or `none`.
    pub verdict: String,
    /// Published counts (the producers' own) and recorded counts of the loss table.
    pub losses: String,
    /// Percentiles: `*.hlog`, the statistics files, or a mix.
    pub percentiles: String,
    /// Whether `run.mcap` was read, and how.
    pub recording: String,
}

/// One refused real-time request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefusedRequest {
    /// The request (`core affinity`, `SCHED_FIFO`, `mlockall`, `timer slack`,
    /// `cpu_dma_latency`, `SCHED_OTHER`).
    pub request: String,
    /// The service's message with the OS's reason (absent when only the recorded
    /// event is left).
    pub detail: Option<String>,
}

/// What one service was granted and did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ServiceReport {
    /// Process id.
    pub pid: Option<u64>,
    /// Core it was pinned to.
    pub core: Option<u64>,
    /// `fifo` or `other`.
    pub sched: Option<String>,
    /// SCHED_FIFO priority (0 for SCHED_OTHER).
    pub priority: Option<u64>,
    /// mlockall succeeded.
    pub mlocked: Option<bool>,
    /// Timer slack in effect, ns (from the statistics file).
    pub timer_slack_ns: Option<u64>,
    /// Every refused real-time request.
    pub rt_refused: Vec<RefusedRequest>,
    /// Loop iterations.
    pub ticks: Option<u64>,
    /// Deadline misses.
    pub deadline_misses: Option<u64>,
    /// Periods skipped by overrun.
    pub overruns: Option<u64>,
    /// Whether the figures are the service's final ones (false: it died, and they
    /// are its last published ones, up to a second old).
    pub final_stats: bool,
    /// Wake-up lateness, ns.
    pub period_jitter_ns: Option<Percentiles>,
    /// Execution time per iteration, ns.
    pub exec_ns: Option<Percentiles>,
    /// Events recorded, by kind.
    pub events: BTreeMap<String, u64>,
    /// CPU time, s (user + system, from the recording).
    pub cpu_s: Option<f64>,
    /// Peak resident set, KiB (from the recording).
    pub max_rss_kib: Option<u64>,
}

/// The controller the plant bound.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerReport {
    /// A controller was bound.
    pub bound: bool,
    /// Its process id (the last one bound).
    pub pid: Option<u64>,
    /// Runner kind (`builtin`, `rust-sdk`, `python-sdk`, `c`, `other`).
    pub runner: Option<String>,
    /// Contract version it announced.
    pub contract_version: Option<u64>,
    /// Tick at which the plant lost it (its publisher or process disappeared).
    pub lost_at_tick: Option<u64>,
    /// How the launcher placed a `--controller-cmd` program.
    pub placement: Value,
    /// Times the launcher restarted it (`[run] controller_restart`).
    pub restarts: u64,
    /// Times the plant bound a controller (1 + re-attachments after restarts).
    pub bindings: u64,
    /// Seconds from each loss to re-levitation, in order.
    pub relevitation_s: Vec<f64>,
    /// Set when the bound process was a bridge standing in for a controller of
    /// another host or iceoryx2 domain (its `controller_bridged` event).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bridged: Option<BridgedController>,
}

/// A controller bound through a bridge.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BridgedController {
    /// The plant-side bridge's process id (what the plant bound).
    pub bridge_pid: u64,
    /// The controller's process id on its own host.
    pub host_pid: Option<u64>,
    /// Where its statistics file and interval logs are: on its own host.
    pub files: String,
    /// The plant-side bridge's counts per route (`bridge-plant.json`).
    pub routes: Value,
}

/// Commands the plant did not apply as sent.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CommandCounts {
    /// From a publisher other than the bound controller.
    pub rejected: Option<u64>,
    /// Non-finite values.
    pub invalid: Option<u64>,
    /// Scaled down to the thermal limit.
    pub clamped: Option<u64>,
    /// For a tick not yet published.
    pub future_tick: Option<u64>,
}

/// Contact with the touchdown (backup) bearings.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TouchdownReport {
    /// Touchdowns (transitions from free to contact); from the recorded events a
    /// lower bound when the plant died.
    pub contacts: Option<u64>,
    /// Ticks that ended in contact.
    pub contact_ticks: Option<u64>,
    /// Time spent on the bearings, s.
    pub on_bearings_s: Option<f64>,
}

/// Closed-loop latencies, ns.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ClosedLoop {
    /// Frame publish to the plant applying the command.
    pub sensor_to_command_ns: Option<Percentiles>,
    /// Frame publish to the command's publish stamp.
    pub frame_to_command_publish_ns: Option<Percentiles>,
    /// Command publish to the plant seeing it (while polling).
    pub command_hop_ns: Option<Percentiles>,
    /// Controller compute time.
    pub controller_compute_ns: Option<Percentiles>,
}

/// Recorded-against-published counts per stream (`None`: unknown).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StreamCounts {
    /// Sensor frames.
    pub sensor: Option<u64>,
    /// Commands.
    pub command: Option<u64>,
    /// Truth samples (against every `truth_every`-th).
    pub truth: Option<u64>,
}

/// One of the machine's excursions over the run, against its limit.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ExcursionReport {
    /// Key (also a top-level key of `report.json` with the maximum), e.g.
    /// `max_radial_displacement_m`.
    pub name: String,
    /// Short label, e.g. `max r`.
    pub label: String,
    /// Unit.
    pub unit: String,
    /// The run's largest value (null: unknown or non-finite).
    pub max: Option<f64>,
    /// Its limit.
    pub limit: f64,
}

/// How a service process ended.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ExitRecord {
    /// Exit code, if it exited.
    pub code: Option<i32>,
    /// The signal that ended it, if one did.
    #[serde(default)]
    pub signal: Option<i32>,
    /// The launcher killed it after the grace period.
    pub killed: bool,
    /// Exit code 0.
    pub success: bool,
}

impl ExitRecord {
    /// `exit code 3`, `killed by signal 9 (SIGKILL)`, ...
    pub fn describe(&self) -> String {
        if self.killed {
            "killed after the grace period".to_string()
        } else if let Some(c) = self.code {
            format!("exit code {c}")
        } else if let Some(sig) = self.signal {
            format!("killed by signal {sig} ({})", signal_name(sig))
        } else {
            "not started".to_string()
        }
    }
}

/// The usual name of a signal number.
pub fn signal_name(sig: i32) -> &'static str {
    match sig {
        1 => "SIGHUP",
        2 => "SIGINT",
        6 => "SIGABRT",
        7 => "SIGBUS",
        9 => "SIGKILL",
        11 => "SIGSEGV",
        13 => "SIGPIPE",
        15 => "SIGTERM",
        _ => "a signal",
    }
}

/// What the launcher knows (`launcher.json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LauncherRecord {
    /// Exit of each service process (the last controller process).
    pub exit: BTreeMap<String, ExitRecord>,
    /// The run failed before it started (a message).
    pub early_failure: Option<String>,
    /// The plant bound a controller (seen on the events stream).
    pub controller_bound: bool,
    /// Placement of a `--controller-cmd` program.
    pub controller_placement: Value,
    /// Stopped by SIGINT/SIGTERM.
    pub interrupted: bool,
    /// Ended by its supervisor as planned (a soak's wall-time duration): the
    /// services were stopped with SIGINT, which is not an interruption.
    pub ended_by_supervisor: bool,
    /// Wall time of the launcher's run, s.
    pub wall_s: f64,
    /// Dead iceoryx2 nodes cleaned before and after.
    pub dead_nodes_cleaned: Value,
    /// Controller restarts: (exit of the process that ended, new pid).
    pub restarts: Vec<RestartRecord>,
    /// `--via-zenoh`: the remote side's domain, the endpoint, where its files are.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub via_zenoh: Option<ViaZenohRecord>,
}

/// One controller restart by the launcher.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RestartRecord {
    /// How the previous process ended.
    pub ended: ExitRecord,
    /// Seconds into the run when the new process started.
    pub at_s: f64,
    /// The new process id.
    pub pid: u32,
}

/// The run report (`report.json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// Where each part came from.
    pub source: Sources,
    /// Host description.
    pub machine: String,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// iceoryx2 namespace.
    pub namespace: String,
    /// Seed of every random source.
    pub seed: u64,
    /// Ticks requested.
    pub ticks_requested: u64,
    /// Stopped by SIGINT/SIGTERM.
    pub interrupted: bool,
    /// true: within every limit, finite and never on the bearings; false: not;
    /// null: no verdict (not simulated, or the plant died within the limits).
    pub stable: Option<bool>,
    /// Why there is no complete verdict (the plant died).
    pub incomplete: Option<String>,
    /// First tick with a NaN or infinity in the plant's state or sensors.
    pub non_finite_at_tick: Option<u64>,
    /// The plant model (`machine` in the run config), e.g. `cone`.
    pub model: String,
    /// The machine's excursions (its table's order) with their limits: what the
    /// verdict judges.
    pub excursions: Vec<ExcursionReport>,
    /// The same maxima as top-level keys, by name (null: unknown or non-finite).
    #[serde(flatten)]
    pub maxima: BTreeMap<String, Option<f64>>,
    /// The limits by excursion name.
    pub limits: BTreeMap<String, f64>,
    /// Touchdown-bearing contact.
    pub touchdown: TouchdownReport,
    /// Ticks without a fresh command.
    pub stale_ticks: Option<u64>,
    /// Ticks in the safe state.
    pub safe_state_ticks: Option<u64>,
    /// Stale ticks before the safe state.
    pub safe_state_after_ticks: u64,
    /// The bound controller.
    pub controller: ControllerReport,
    /// Commands not applied as sent.
    pub commands: CommandCounts,
    /// The run failed before it started.
    pub early_failure: Option<String>,
    /// `--via-zenoh`: the remote side's domain, the endpoint, where its files are.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub via_zenoh: Option<ViaZenohRecord>,
    /// Per service.
    pub services: BTreeMap<String, Option<ServiceReport>>,
    /// Closed-loop latencies.
    pub closed_loop: ClosedLoop,
    /// Total samples lost (null: unknown).
    pub lost_samples: Option<u64>,
    /// Lost per stream.
    pub lost_by_stream: StreamCounts,
    /// Recorded per stream (null: unknown).
    pub recorded_by_stream: StreamCounts,
    /// Received by the logger but left out of the recording on purpose (the truth
    /// decimation, the disk budget), per stream (null: unknown).
    pub not_recorded_by_stream: StreamCounts,
    /// Truth recorded every N ticks.
    pub truth_every: u64,
    /// Messages per MCAP topic.
    pub mcap_messages: BTreeMap<String, u64>,
    /// run.mcap ended before its footer.
    pub mcap_truncated: bool,
    /// Lockstep: the trajectory digest (reproducible).
    pub digest: Option<String>,
    /// The trajectory digest in any mode.
    pub trajectory_digest: Option<String>,
    /// Simulated time: the plant's ticks × the control period, s.
    pub simulated_s: Option<f64>,
    /// Wall time of the plant's loop (or the launcher's run), s.
    pub wall_s: Option<f64>,
    /// Simulated seconds per wall second.
    pub sim_s_per_wall_s: Option<f64>,
    /// Exit of each service.
    pub exit: BTreeMap<String, ExitRecord>,
    /// Events the launcher published (controller restarts), by kind.
    pub launcher_events: BTreeMap<String, u64>,
    /// Dead iceoryx2 nodes cleaned.
    pub dead_nodes_cleaned: Value,
    /// The report could not be saved (a full disk?): it exists only on the console.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub write_error: Option<String>,
}

/// Everything a run folder holds, read once.
#[derive(Debug)]
pub struct RunFolder {
    /// The resolved configuration.
    pub cfg: ResolvedRun,
    /// The recording, if it exists and yielded messages.
    pub mcap: Option<McapSummary>,
    /// Why the recording was not used, if it exists.
    pub mcap_problem: Option<String>,
    /// The services' final statistics files.
    pub stats: StatsFiles,
    /// Whole-run histograms `(service, name)`.
    pub hists: BTreeMap<(String, String), Histogram<u64>>,
    /// launcher.json.
    pub launcher: LauncherRecord,
    /// A plant-side bridge's counts (`bridge-plant.json`), if it ran.
    pub bridge: Option<Value>,
}

impl RunFolder {
    /// The histogram `svc-name.hlog`, as percentiles.
    fn pct(&self, svc: &str, name: &str) -> Option<Percentiles> {
        self.hists
            .get(&(svc.to_string(), name.to_string()))
            .map(percentiles)
    }
}

/// The services' final statistics files, each read as its own typed record.
#[derive(Debug, Clone, Default)]
pub struct StatsFiles {
    /// `plant.json`.
    pub plant: Option<PlantStats>,
    /// `controller.json`.
    pub controller: Option<ControllerStats>,
    /// `logger.json`.
    pub logger: Option<LoggerStats>,
}

impl StatsFiles {
    /// Reads the final statistics file of each service in `dir`. A missing one is
    /// missing; one that is not its service's record counts as missing too, and
    /// says so on the console, naming the file and the field.
    pub fn read(dir: &Path) -> StatsFiles {
        StatsFiles {
            plant: read_one(dir, "plant"),
            controller: read_one(dir, "controller"),
            logger: read_one(dir, "logger"),
        }
    }

    /// The common part of the file of service `svc`.
    pub fn common(&self, svc: &str) -> Option<ServiceStats<()>> {
        match svc {
            "plant" => self.plant.as_ref().map(ServiceStats::common),
            "controller" => self.controller.as_ref().map(ServiceStats::common),
            "logger" => self.logger.as_ref().map(ServiceStats::common),
            _ => None,
        }
    }
}

fn read_one<X: serde::de::DeserializeOwned>(dir: &Path, svc: &str) -> Option<ServiceStats<X>> {
    let path = dir.join(format!("{svc}.json"));
    match ServiceStats::read(&path) {
        Ok(s) => Some(s),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => {
            tracing::warn!(
                "{} is not the {svc}'s statistics record ({e}): ignored",
                path.display()
            );
            None
        }
    }
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// A recorded digest in hex; `None` when all zero (not a final sample).
fn digest_of(d: &[u8; 32]) -> Option<String> {
    d.iter()
        .any(|b| *b != 0)
        .then(|| maglev_sim::closed_loop::hex(d))
}

/// What `--via-zenoh` set up, for `launcher.json` and the report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ViaZenohRecord {
    /// The remote side's iceoryx2 domain (`MAGLEV_IOX_DOMAIN` of the controller and
    /// its bridge).
    pub domain: String,
    /// The Zenoh endpoint the plant side listens on and the remote side connects to.
    pub endpoint: String,
    /// The remote side's files (the controller's statistics and `.hlog`), relative
    /// to the run folder.
    pub remote_dir: String,
    /// The bridges' configs, relative to the run folder.
    pub configs: Vec<String>,
}

/// Host description for titles: hostname, CPU model, cores, kernel.
pub fn host_description() -> String {
    maglev_runtime::host::Host::probe().describe()
}

impl RunReport {
    /// The report of a run folder: the one place it is built.
    pub fn build(f: &RunFolder) -> RunReport {
        let empty = McapSummary::default();
        let m = f.mcap.as_ref().unwrap_or(&empty);
        let plant_file = f.stats.plant.as_ref();
        let pf = plant_file.map(|p| &p.extra);
        let plant_rec = m.stats.get("plant");
        let machine = f.cfg.machine.desc();
        let limits = f.cfg.limits();
        let mut r = RunReport {
            model: machine.name.to_string(),
            machine: host_description(),
            mode: f.cfg.run.mode.as_str().to_string(),
            namespace: f.cfg.run.namespace.clone(),
            seed: f.cfg.run.seed,
            ticks_requested: f.cfg.run.ticks,
            interrupted: f.launcher.interrupted
                || (!f.launcher.ended_by_supervisor && pf.is_some_and(|p| p.interrupted)),
            safe_state_after_ticks: f.cfg.run.safe_state_after_ticks,
            limits: machine
                .excursions
                .iter()
                .zip(limits)
                .map(|(e, l)| (e.name.to_string(), l))
                .collect(),
            early_failure: f.launcher.early_failure.clone(),
            via_zenoh: f.launcher.via_zenoh.clone(),
            truth_every: f.cfg.logger.truth_every.max(1),
            mcap_messages: m.counts.clone(),
            mcap_truncated: m.truncated,
            exit: f.launcher.exit.clone(),
            launcher_events: m.events.get("launcher").cloned().unwrap_or_default(),
            dead_nodes_cleaned: f.launcher.dead_nodes_cleaned.clone(),
            ..RunReport::default()
        };
        r.source.recording = match (&f.mcap, &f.mcap_problem) {
            (Some(m), _) if m.truncated => format!(
                "run.mcap, truncated (read up to its last complete chunk: {})",
                m.stop_reason.as_deref().unwrap_or("no footer")
            ),
            (Some(_), _) => "run.mcap".into(),
            (None, Some(p)) => format!("run.mcap not used: {p}"),
            (None, None) => "none (no run.mcap)".into(),
        };

        verdict(&mut r, f, m);
        controller_section(&mut r, f, m);
        services_section(&mut r, f, m);
        r.losses(f, m, plant_rec);
        r
    }
}

/// The verdict, the maxima, the simulated time, touchdowns, the plant's counters,
/// the digest and the wall time: the plant's file first, else the recording.
fn verdict(r: &mut RunReport, f: &RunFolder, m: &McapSummary) {
    let pf = f.stats.plant.as_ref().map(|p| &p.extra);
    let plant_file = f.stats.plant.as_ref();
    let plant_rec = m.stats.get("plant");
    let plant_rec_final = plant_rec.is_some_and(|s| s.is_final == 1);
    let period = f.cfg.period_s();
    let machine = f.cfg.machine.desc();
    let limits = f.cfg.limits();
    let n_ex = machine.excursions.len();
    // --- verdict, maxima, simulated time -------------------------------------
    let non_finite = pf
        .and_then(|p| p.non_finite_at_tick)
        .or_else(|| m.first_plant_events.get("non_finite_state").map(|e| e.tick));
    r.non_finite_at_tick = non_finite;
    let (maxima, plant_ticks, finished) = if let Some(p) = plant_file {
        r.source.verdict = "plant.json (the plant's final statistics)".into();
        let mut mx = [0.0; maglev_types::MAX_EXCURSIONS];
        for (v, e) in mx.iter_mut().zip(machine.excursions) {
            *v = p.extra.excursion(e.name);
        }
        (mx, Some(p.ticks), true)
    } else if let Some(s) = plant_rec {
        let mut mx = [0.0; maglev_types::MAX_EXCURSIONS];
        for (i, v) in mx.iter_mut().enumerate().take(n_ex) {
            *v = s.max_excursion[i];
        }
        let ticks = Some(s.iterations);
        if plant_rec_final {
            r.source.verdict = "run.mcap (the plant's final loop statistics)".into();
            (mx, ticks, true)
        } else {
            // Died: the recorded truth may go further than its last statistics.
            for (k, v) in mx.iter_mut().enumerate() {
                *v = maglev_model::worst(*v, m.truth_max[k]);
            }
            r.source.verdict =
                "run.mcap (the plant's last loop statistics and the recorded truth)".into();
            let last = m.last_truth_tick.map(|t| t + 1).max(ticks);
            (mx, last, false)
        }
    } else if m
        .counts
        .get(maglev_logger::topics::TRUTH)
        .copied()
        .unwrap_or(0)
        > 0
    {
        r.source.verdict = "run.mcap (the recorded truth only)".into();
        (m.truth_max, m.last_truth_tick.map(|t| t + 1), false)
    } else {
        r.source.verdict = "none: the plant left no statistics and no truth".into();
        ([f64::NAN; maglev_types::MAX_EXCURSIONS], None, false)
    };
    let simulated = plant_ticks.is_some();
    for (i, e) in machine.excursions.iter().enumerate() {
        r.maxima.insert(e.name.to_string(), finite(maxima[i]));
        r.excursions.push(ExcursionReport {
            name: e.name.to_string(),
            label: e.label.to_string(),
            unit: e.unit.to_string(),
            max: finite(maxima[i]),
            limit: limits[i],
        });
    }
    r.simulated_s = plant_ticks.map(|t| t as f64 * period);

    // --- touchdown ---------------------------------------------------------------
    let contacts = pf.map(|p| p.touchdowns).or_else(|| {
        m.last_plant_events
            .get("touchdown")
            .map(|e| e.a[0])
            .or(simulated.then_some(0).filter(|_| f.mcap.is_some()))
    });
    let contact_ticks = pf.map(|p| p.touchdown_ticks);
    r.touchdown = TouchdownReport {
        contacts,
        contact_ticks,
        on_bearings_s: contact_ticks.map(|t| t as f64 * period),
    };

    // Unused entries of the table are 0 against +∞.
    let mut judged = maxima;
    for v in judged.iter_mut().skip(n_ex) {
        *v = 0.0;
    }
    let within = maglev_model::stable(
        &limits,
        &maglev_model::Maxima { values: judged },
        non_finite.is_some(),
        contacts.unwrap_or(0),
    );
    r.stable = if simulated && (finished || !within) {
        Some(within)
    } else {
        None
    };
    if simulated && !finished {
        r.incomplete = Some(format!(
            "the plant stopped without its final statistics (it died or was killed); the recording ends at tick {}",
            plant_ticks.unwrap_or(0).saturating_sub(1)
        ));
    }
    // The plant's file, else its recorded loop statistics (the same counters).
    let pick = |file: fn(&PlantFigures) -> u64, rec: fn(&LoopStats) -> u64| {
        pf.map(file).or_else(|| plant_rec.map(rec))
    };
    r.stale_ticks = pick(|p| p.stale_ticks, |s| s.stale_ticks);
    r.safe_state_ticks = pick(|p| p.safe_state_ticks, |s| s.safe_state_ticks);
    r.commands = CommandCounts {
        rejected: pick(|p| p.rejected_commands, |s| s.rejected_commands),
        invalid: pick(|p| p.invalid_commands, |s| s.invalid_commands),
        clamped: pick(|p| p.clamped_commands, |s| s.clamped_commands),
        future_tick: pick(|p| p.future_tick_commands, |s| s.future_tick_commands),
    };
    let digest = pf
        .map(|p| p.digest.clone())
        .filter(|d| !d.is_empty())
        .or_else(|| plant_rec.and_then(|s| digest_of(&s.digest)));
    r.digest = digest.clone().filter(|_| f.cfg.run.mode == Mode::Lockstep);
    r.trajectory_digest = digest;
    r.wall_s = pf
        .map(|p| p.wall_s)
        .or_else(|| {
            let end = plant_rec?.publish_time_ns;
            let start = m.starts.get("plant")?.publish_time_ns;
            (end > start).then(|| (end - start) as f64 * 1e-9)
        })
        .or((f.launcher.wall_s > 0.0).then_some(f.launcher.wall_s));
    r.sim_s_per_wall_s = match (r.simulated_s, r.wall_s) {
        (Some(s), Some(w)) if w > 0.0 => Some(s / w),
        _ => None,
    };
}

/// The bound controller: the plant's file first, else its recorded events.
fn controller_section(r: &mut RunReport, f: &RunFolder, m: &McapSummary) {
    let pf = f.stats.plant.as_ref().map(|p| &p.extra);
    // --- controller ----------------------------------------------------------
    let ctl = pf.map(|p| &p.controller);
    let bound_ev = m.last_plant_events.get("controller_bound");
    r.controller = ControllerReport {
        bound: ctl.is_some() || bound_ev.is_some() || f.launcher.controller_bound,
        pid: ctl
            .map(|c| u64::from(c.pid))
            .or_else(|| bound_ev.map(|b| b.value as u64)),
        runner: ctl.map(|c| c.runner.clone()).or_else(|| {
            bound_ev
                .and_then(|b| u32::try_from(b.a[0]).ok())
                .map(|r| maglev_types::runner::name(r).to_string())
        }),
        contract_version: ctl
            .map(|c| u64::from(c.contract_version))
            .or_else(|| bound_ev.map(|b| b.a[1])),
        lost_at_tick: ctl
            .and_then(|c| c.lost_at_tick)
            .or_else(|| m.first_plant_events.get("controller_lost").map(|l| l.tick)),
        placement: f.launcher.controller_placement.clone(),
        restarts: f.launcher.restarts.len() as u64,
        bindings: ctl.map(|c| c.bindings).unwrap_or_else(|| {
            m.events
                .get("plant")
                .and_then(|e| e.get("controller_bound"))
                .copied()
                .unwrap_or(0)
        }),
        relevitation_s: pf.map(|p| p.relevitation_s.clone()).unwrap_or_default(),
        bridged: None,
    };
    // The bound process is a bridge if a bridge said so with this pid.
    if let Some(b) = m.last_bridged.as_ref()
        && let bridge_pid = b.value as u64
        && r.controller.pid.is_none_or(|p| p == bridge_pid)
    {
        let files = match &f.launcher.via_zenoh {
            Some(v) => format!(
                "on its side of the link: {}/ of the run folder (iceoryx2 domain {}, Zenoh {})",
                v.remote_dir, v.domain, v.endpoint
            ),
            None => "on the controller's host (its MAGLEV_STATS and MAGLEV_HIST_DIR there)".into(),
        };
        r.controller.bridged = Some(BridgedController {
            bridge_pid,
            host_pid: Some(b.a[0]),
            files,
            routes: f
                .bridge
                .as_ref()
                .map_or(Value::Null, |b| b["routes"].clone()),
        });
    }
}

/// Each service's row and the closed-loop latencies: the statistics files and the
/// interval logs first, else the recording.
fn services_section(r: &mut RunReport, f: &RunFolder, m: &McapSummary) {
    let pf = f.stats.plant.as_ref().map(|p| &p.extra);
    // --- services --------------------------------------------------------------
    let mut from_hlog = 0;
    let mut from_file = 0;
    for svc in SERVICES {
        let common = f.stats.common(svc);
        let file = common.as_ref();
        let rec = m.stats.get(svc);
        let start = m.starts.get(svc);
        if file.is_none() && rec.is_none() && start.is_none() {
            r.services.insert(svc.to_string(), None);
            continue;
        }
        let a = start.map(|s| s.a);
        let mut s = ServiceReport {
            pid: file
                .map(|f| u64::from(f.pid))
                .or_else(|| start.map(|s| s.value as u64)),
            core: file
                .map(|f| f.rt.core.map(|c| c as u64))
                .unwrap_or_else(|| a.map(|a| a[0]).filter(|c| *c != u64::MAX)),
            sched: file
                .map(|f| f.rt.sched.clone())
                .or_else(|| a.map(|a| if a[1] == 1 { "fifo" } else { "other" }.to_string())),
            priority: file
                .map(|f| u64::from(f.rt.priority))
                .or_else(|| a.map(|a| a[2])),
            mlocked: file.map(|f| f.rt.mlocked).or_else(|| a.map(|a| a[3] == 1)),
            timer_slack_ns: file.map(|f| f.rt.timer_slack_ns),
            rt_refused: match file {
                Some(f) => {
                    f.rt.refused
                        .iter()
                        .map(|x| RefusedRequest {
                            request: x.request_name().to_string(),
                            detail: Some(x.detail.clone()),
                        })
                        .collect()
                }
                None => m
                    .refused
                    .get(svc)
                    .map(|codes| {
                        codes
                            .iter()
                            .map(|c| RefusedRequest {
                                request: maglev_types::rt_request::name(*c).to_string(),
                                detail: None,
                            })
                            .collect()
                    })
                    .unwrap_or_default(),
            },
            ticks: file.map(|f| f.ticks).or_else(|| rec.map(|s| s.iterations)),
            deadline_misses: file
                .map(|f| f.deadline_misses)
                .or_else(|| rec.map(|s| s.deadline_misses)),
            overruns: file.map(|f| f.overruns).or_else(|| rec.map(|s| s.overruns)),
            final_stats: file.is_some() || rec.is_some_and(|s| s.is_final == 1),
            events: m.events.get(svc).cloned().unwrap_or_default(),
            cpu_s: rec.map(|s| (s.cpu_user_ns + s.cpu_sys_ns) as f64 * 1e-9),
            max_rss_kib: rec.map(|s| s.max_rss_kib),
            ..ServiceReport::default()
        };
        // Every percentile from the interval log; a missing or unreadable .hlog
        // falls back to the statistics file, else unknown (never zeros).
        for (name, slot) in [("jitter", 0), ("exec", 1)] {
            let v = match f.pct(svc, name) {
                Some(p) => {
                    from_hlog += 1;
                    Some(p)
                }
                None => file.map(|f| {
                    from_file += 1;
                    if slot == 0 {
                        f.period_jitter_ns
                    } else {
                        f.exec_ns
                    }
                }),
            };
            if slot == 0 {
                s.period_jitter_ns = v;
            } else {
                s.exec_ns = v;
            }
        }
        r.services.insert(svc.to_string(), Some(s));
    }
    r.source.percentiles = match (from_hlog, from_file) {
        (0, 0) => "none".into(),
        (_, 0) => "*.hlog".into(),
        (0, _) => "the statistics files (p50/p99/p99.9/max only; no .hlog)".into(),
        _ => "*.hlog, and the statistics files where a .hlog is missing".into(),
    };
    let pl = |n: &str, file: fn(&PlantFigures) -> Percentiles| {
        f.pct("plant", n).or_else(|| pf.map(file))
    };
    r.closed_loop = ClosedLoop {
        sensor_to_command_ns: pl("latency", |p| p.sensor_to_command_ns),
        frame_to_command_publish_ns: pl("response", |p| p.frame_to_command_publish_ns),
        command_hop_ns: pl("hop", |p| p.command_hop_ns),
        controller_compute_ns: f
            .pct("controller", "exec")
            .or_else(|| f.stats.controller.as_ref().map(|c| c.exec_ns)),
    };
}

impl RunReport {
    /// The one count of lost samples, per stream: published by the producer
    /// (plant.json, controller.json; else their last loop statistics) minus
    /// recorded in run.mcap minus what the logger left out on purpose (the truth
    /// decimation, the disk budget: its `not_recorded`, logger.json). Without
    /// logger.json, the truth decimation is taken from the config and a disk
    /// budget's cut counts as lost (the source says so). Without a recording, the
    /// logger's received counts stand in for it.
    fn losses(&mut self, f: &RunFolder, m: &McapSummary, plant_rec: Option<&LoopStats>) {
        let pf = f.stats.plant.as_ref().map(|p| &p.extra);
        let mut published_from = Vec::new();
        let frames = pf
            .map(|p| (p.frames_published, "plant.json"))
            .or_else(|| plant_rec.map(|s| (s.published, "the plant's last loop statistics")));
        let truths = pf
            .map(|p| p.truth_published)
            .or_else(|| plant_rec.map(|s| s.published_aux));
        let commands = f
            .stats
            .controller
            .as_ref()
            .map(|c| (c.ticks, "controller.json"))
            .or_else(|| {
                m.stats
                    .get("controller")
                    .map(|s| s.published)
                    .map(|v| (v, "the controller's loop statistics"))
            });
        for (_, src) in [frames, commands].into_iter().flatten() {
            published_from.push(src);
        }
        let logged = f.stats.logger.as_ref().map(|l| l.extra.streams);
        let pick = |g: fn(&StreamLog) -> u64| {
            logged.map(|s| StreamCounts {
                sensor: Some(g(&s.sensor)),
                command: Some(g(&s.command)),
                truth: Some(g(&s.truth)),
            })
        };
        let (recorded, recorded_from) = if f.mcap.is_some() {
            let cnt = |t: &str| Some(m.counts.get(t).copied().unwrap_or(0));
            let counts = StreamCounts {
                sensor: cnt(maglev_logger::topics::SENSOR),
                command: cnt(maglev_logger::topics::COMMAND),
                truth: cnt(maglev_logger::topics::TRUTH),
            };
            (counts, "messages in run.mcap")
        } else if let Some(received) = pick(|s| s.received.saturating_sub(s.not_recorded)) {
            (
                received,
                "the logger's received counts less those it left out (logger.json)",
            )
        } else {
            (StreamCounts::default(), "nothing recorded")
        };
        let every = self.truth_every;
        let left_out = pick(|s| s.not_recorded).unwrap_or(StreamCounts {
            sensor: Some(0),
            command: Some(0),
            truth: truths.map(|t| t - t / every),
        });
        let lost = |p: Option<u64>, rec: Option<u64>, out: Option<u64>| match (p, rec, out) {
            (Some(p), Some(rc), Some(o)) => Some(p.saturating_sub(rc).saturating_sub(o)),
            _ => None,
        };
        self.lost_by_stream = StreamCounts {
            sensor: lost(frames.map(|x| x.0), recorded.sensor, left_out.sensor),
            command: lost(commands.map(|x| x.0), recorded.command, left_out.command),
            truth: lost(truths, recorded.truth, left_out.truth),
        };
        let l = &self.lost_by_stream;
        self.lost_samples = match (l.sensor, l.command, l.truth) {
            (Some(a), Some(b), Some(t)) => Some(a + b + t),
            _ => None,
        };
        let nothing_recorded = recorded.sensor.is_none();
        self.recorded_by_stream = recorded;
        self.not_recorded_by_stream = left_out;
        let left_out_from = if logged.is_some() {
            "left out on purpose: the logger's count (logger.json)"
        } else {
            "left out on purpose: the truth decimation of the config (no logger.json: a disk budget's cut counts as lost)"
        };
        self.source.losses = if published_from.is_empty() {
            format!("unknown: no producer counts; recorded: {recorded_from}")
        } else if nothing_recorded {
            format!(
                "published: {}; recorded: {recorded_from}",
                published_from.join(", ")
            )
        } else {
            format!(
                "published: {}; recorded: {recorded_from}; {left_out_from}",
                published_from.join(", ")
            )
        };
    }
}

#[cfg(test)]
mod tests {
    use maglev_runtime::config::Mode;
    use maglev_runtime::stats::{
        BoundController, ControllerFigures, LoggerFigures, PlantFigures, StreamLog,
    };

    use super::*;

    fn pct(base: u64) -> Percentiles {
        Percentiles {
            count: 10,
            p50: base,
            p90: base + 1,
            p99: base + 2,
            p999: base + 3,
            p9999: base + 4,
            max: base + 5,
            min: base - 1,
        }
    }

    fn stats<X>(service: &str, pid: u32, ticks: u64, extra: X) -> ServiceStats<X> {
        ServiceStats {
            service: service.into(),
            pid,
            rt: Default::default(),
            ticks,
            deadline_misses: u64::from(pid) + 1,
            overruns: u64::from(pid) + 2,
            period_jitter_ns: pct(u64::from(pid) * 10),
            exec_ns: pct(u64::from(pid) * 100),
            extra,
        }
    }

    /// A lockstep run folder of the default config, no recording, with every
    /// figure of the three statistics files set to a distinct value.
    fn folder() -> RunFolder {
        let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/default.toml");
        let req = maglev_sim::run::ConfigRequest {
            file: Some(config),
            mode: Some(Mode::Lockstep),
            ticks: Some(1000),
            ..Default::default()
        };
        let cfg = maglev_sim::run::resolve(&req).unwrap();
        let names: Vec<&str> = cfg
            .machine
            .desc()
            .excursions
            .iter()
            .map(|e| e.name)
            .collect();
        let plant = PlantFigures {
            digest: "ab".repeat(32),
            wall_s: 0.25,
            stale_ticks: 17,
            safe_state_ticks: 3,
            controller: BoundController {
                pid: 42,
                runner: "rust-sdk".into(),
                contract_version: 3,
                lost_at_tick: Some(600),
                bindings: 2,
                ..Default::default()
            },
            frames_published: 1000,
            truth_published: 1000,
            rejected_commands: 4,
            invalid_commands: 5,
            clamped_commands: 6,
            future_tick_commands: 7,
            relevitation_s: vec![0.125],
            sensor_to_command_ns: pct(1000),
            frame_to_command_publish_ns: pct(2000),
            command_hop_ns: pct(3000),
            touchdowns: 0,
            touchdown_ticks: 0,
            excursions: names.iter().map(|n| (n.to_string(), Some(1e-6))).collect(),
            ..Default::default()
        };
        let log = |received, not_recorded| StreamLog {
            received,
            not_recorded,
            ..Default::default()
        };
        let logger = LoggerFigures {
            streams: maglev_runtime::stats::LoggedStreams {
                sensor: log(995, 0),
                command: log(990, 0),
                truth: log(1000, 900),
            },
            truth_every: 10,
            ..Default::default()
        };
        RunFolder {
            cfg,
            mcap: None,
            mcap_problem: None,
            stats: StatsFiles {
                plant: Some(stats("plant", 7, 1000, plant)),
                controller: Some(stats("controller", 8, 990, ControllerFigures::default())),
                logger: Some(stats("logger", 9, 321, logger)),
            },
            hists: BTreeMap::new(),
            launcher: LauncherRecord::default(),
            bridge: None,
        }
    }

    #[test]
    fn every_figure_comes_from_the_file_it_was_written_to() {
        let r = RunReport::build(&folder());
        assert_eq!(r.mode, "lockstep");
        assert_eq!(r.ticks_requested, 1000);
        assert_eq!(r.stable, Some(true));
        assert_eq!(r.simulated_s, Some(0.1));
        assert_eq!(r.wall_s, Some(0.25));
        assert_eq!(r.digest.as_deref(), Some("ab".repeat(32).as_str()));
        assert_eq!((r.stale_ticks, r.safe_state_ticks), (Some(17), Some(3)));
        let c = &r.commands;
        let counts = (c.rejected, c.invalid, c.clamped, c.future_tick);
        assert_eq!(counts, (Some(4), Some(5), Some(6), Some(7)));
        let ctl = &r.controller;
        assert!(ctl.bound);
        assert_eq!((ctl.pid, ctl.contract_version), (Some(42), Some(3)));
        assert_eq!(ctl.runner.as_deref(), Some("rust-sdk"));
        assert_eq!((ctl.lost_at_tick, ctl.bindings), (Some(600), 2));
        assert_eq!(ctl.relevitation_s, [0.125]);
        assert_eq!(r.touchdown.contacts, Some(0));
        for e in &r.excursions {
            assert_eq!(e.max, Some(1e-6), "{}", e.name);
        }
        for (svc, pid) in [("plant", 7), ("controller", 8), ("logger", 9)] {
            let s = r.services[svc].as_ref().unwrap();
            assert_eq!(s.pid, Some(pid), "{svc}");
            assert_eq!(s.deadline_misses, Some(pid + 1), "{svc}");
            assert_eq!(s.overruns, Some(pid + 2), "{svc}");
            assert_eq!(s.period_jitter_ns, Some(pct(pid * 10)), "{svc}");
            assert_eq!(s.exec_ns, Some(pct(pid * 100)), "{svc}");
            assert!(s.final_stats, "{svc}");
        }
        let l = &r.closed_loop;
        assert_eq!(l.sensor_to_command_ns, Some(pct(1000)));
        assert_eq!(l.frame_to_command_publish_ns, Some(pct(2000)));
        assert_eq!(l.command_hop_ns, Some(pct(3000)));
        assert_eq!(l.controller_compute_ns, Some(pct(800)));
    }

    #[test]
    fn lost_is_published_less_recorded_less_left_out_on_purpose() {
        let r = RunReport::build(&folder());
        // No recording: recorded = received less left out (995, 990, 100).
        let rec = &r.recorded_by_stream;
        assert_eq!(
            (rec.sensor, rec.command, rec.truth),
            (Some(995), Some(990), Some(100))
        );
        let out = &r.not_recorded_by_stream;
        assert_eq!(
            (out.sensor, out.command, out.truth),
            (Some(0), Some(0), Some(900))
        );
        let lost = &r.lost_by_stream;
        assert_eq!(
            (lost.sensor, lost.command, lost.truth),
            (Some(5), Some(0), Some(0))
        );
        assert_eq!(r.lost_samples, Some(5));
        // Without the logger's file nothing can be called lost or not.
        let mut f = folder();
        f.stats.logger = None;
        assert_eq!(RunReport::build(&f).lost_samples, None);
    }
}
