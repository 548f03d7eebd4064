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
use maglev_runtime::stats::ServiceStats;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::launcher::ResolvedRun;
use crate::report::McapSummary;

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

/// `pid N`, or for a bridged controller `pid N on its host, through the bridge
/// (pid M here)`.
pub fn controller_pid_text(c: &Value) -> String {
    let b = &c["bridged"];
    if b.is_object() {
        format!(
            "pid {} on its host, through the bridge (pid {} here)",
            b["host_pid"], b["bridge_pid"]
        )
    } else {
        format!("pid {}", c["pid"])
    }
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
    pub via_zenoh: Option<crate::via_zenoh::ViaZenohRecord>,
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
    pub via_zenoh: Option<crate::via_zenoh::ViaZenohRecord>,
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
    pub stats: BTreeMap<String, ServiceStats>,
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

    /// Reads the final statistics file of each service in `dir`; an unreadable one
    /// counts as missing.
    pub fn read_stats(dir: &Path) -> BTreeMap<String, ServiceStats> {
        SERVICES
            .iter()
            .filter_map(|s| {
                ServiceStats::read(&dir.join(format!("{s}.json")))
                    .ok()
                    .map(|st| (s.to_string(), st))
            })
            .collect()
    }
}

fn u(v: &Value) -> Option<u64> {
    v.as_u64()
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn digest_of(v: &Value) -> Option<String> {
    v.as_str().filter(|d| !d.is_empty()).map(str::to_string)
}

impl RunReport {
    /// The report of a run folder: the one place it is built.
    pub fn build(f: &RunFolder) -> RunReport {
        let empty = McapSummary::default();
        let m = f.mcap.as_ref().unwrap_or(&empty);
        let plant_file = f.stats.get("plant");
        let pe = |k: &str| plant_file.and_then(|p| p.extra.get(k)).cloned();
        // The plant's loop statistics in the recording: its final ones, or its last
        // ones (up to a second old) if it died.
        let plant_rec = m.stats.get("plant");
        let plant_rec_final = plant_rec.is_some_and(|s| s["is_final"] == Value::Bool(true));
        let period = f.cfg.period_s();
        let machine = f.cfg.machine.desc();
        let limits = f.cfg.limits();
        let n_ex = machine.excursions.len();
        let mut r = RunReport {
            model: machine.name.to_string(),
            machine: crate::report::machine(),
            mode: f.cfg.run.mode.as_str().to_string(),
            namespace: f.cfg.run.namespace.clone(),
            seed: f.cfg.run.seed,
            ticks_requested: f.cfg.run.ticks,
            interrupted: f.launcher.interrupted
                || (!f.launcher.ended_by_supervisor
                    && pe("interrupted").and_then(|v| v.as_bool()) == Some(true)),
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

        // --- verdict, maxima, simulated time -------------------------------------
        let non_finite = pe("non_finite_at_tick")
            .and_then(|v| v.as_u64())
            .or_else(|| {
                m.first_plant_events
                    .get("non_finite_state")
                    .and_then(|e| u(&e["tick"]))
            });
        r.non_finite_at_tick = non_finite;
        let (maxima, plant_ticks, finished) = if let Some(p) = plant_file {
            r.source.verdict = "plant.json (the plant's final statistics)".into();
            let mut mx = [0.0; maglev_types::MAX_EXCURSIONS];
            for (v, e) in mx.iter_mut().zip(machine.excursions) {
                *v = pe(e.name).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
            }
            (mx, Some(p.ticks), true)
        } else if let Some(s) = plant_rec {
            let mut mx = [0.0; maglev_types::MAX_EXCURSIONS];
            for (i, v) in mx.iter_mut().enumerate().take(n_ex) {
                *v = s["max_excursion"][i].as_f64().unwrap_or(f64::NAN);
            }
            let ticks = u(&s["iterations"]);
            if plant_rec_final {
                r.source.verdict = "run.mcap (the plant's final loop statistics)".into();
                (mx, ticks, true)
            } else {
                // Died: the recorded truth may go further than its last statistics.
                for (k, v) in mx.iter_mut().enumerate() {
                    *v = maglev_plant::worst(*v, m.truth_max[k]);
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
        let contacts = pe("touchdowns").and_then(|v| v.as_u64()).or_else(|| {
            m.last_plant_events
                .get("touchdown")
                .and_then(|e| u(&e["a"][0]))
                .or(simulated.then_some(0).filter(|_| f.mcap.is_some()))
        });
        let contact_ticks = pe("touchdown_ticks").and_then(|v| v.as_u64());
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
        let within = maglev_plant::stable(
            &limits,
            &maglev_plant::Maxima { values: judged },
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
        let rec_u = |k: &str| plant_rec.and_then(|s| u(&s[k]));
        let pick = |file_key: &str, rec_key: &str| {
            pe(file_key)
                .and_then(|v| v.as_u64())
                .or_else(|| rec_u(rec_key))
        };
        r.stale_ticks = pick("stale_ticks", "stale_ticks");
        r.safe_state_ticks = pick("safe_state_ticks", "safe_state_ticks");
        r.commands = CommandCounts {
            rejected: pick("rejected_commands", "rejected_commands"),
            invalid: pick("invalid_commands", "invalid_commands"),
            clamped: pick("clamped_commands", "clamped_commands"),
            future_tick: pick("future_tick_commands", "future_tick_commands"),
        };
        let digest = pe("digest")
            .as_ref()
            .and_then(digest_of)
            .or_else(|| plant_rec.and_then(|s| digest_of(&s["digest"])));
        r.digest = digest.clone().filter(|_| f.cfg.run.mode == Mode::Lockstep);
        r.trajectory_digest = digest;
        r.wall_s = pe("wall_s")
            .and_then(|v| v.as_f64())
            .or_else(|| {
                let end = plant_rec.and_then(|s| u(&s["publish_time_ns"]))?;
                let start = m
                    .starts
                    .get("plant")
                    .and_then(|s| u(&s["publish_time_ns"]))?;
                (end > start).then(|| (end - start) as f64 * 1e-9)
            })
            .or((f.launcher.wall_s > 0.0).then_some(f.launcher.wall_s));
        r.sim_s_per_wall_s = match (r.simulated_s, r.wall_s) {
            (Some(s), Some(w)) if w > 0.0 => Some(s / w),
            _ => None,
        };

        // --- controller ----------------------------------------------------------
        let ctl = pe("controller").unwrap_or(Value::Null);
        let bound_ev = m.last_plant_events.get("controller_bound");
        r.controller = ControllerReport {
            bound: !ctl.is_null() || bound_ev.is_some() || f.launcher.controller_bound,
            pid: u(&ctl["pid"])
                .or_else(|| bound_ev.and_then(|b| b["value"].as_f64()).map(|v| v as u64)),
            runner: ctl["runner"]
                .as_u64()
                .or_else(|| bound_ev.and_then(|b| u(&b["a"][0])))
                .and_then(|r| u32::try_from(r).ok())
                .map(|r| maglev_types::runner::name(r).to_string())
                .or_else(|| ctl["runner"].as_str().map(str::to_string)),
            contract_version: u(&ctl["contract_version"])
                .or_else(|| bound_ev.and_then(|b| u(&b["a"][1]))),
            lost_at_tick: u(&ctl["lost_at_tick"]).or_else(|| {
                m.first_plant_events
                    .get("controller_lost")
                    .and_then(|l| u(&l["tick"]))
            }),
            placement: f.launcher.controller_placement.clone(),
            restarts: f.launcher.restarts.len() as u64,
            bindings: pe("bindings").and_then(|v| v.as_u64()).unwrap_or_else(|| {
                m.events
                    .get("plant")
                    .and_then(|e| e.get("controller_bound"))
                    .copied()
                    .unwrap_or(0)
            }),
            relevitation_s: pe("relevitation_s")
                .and_then(|v| serde_json::from_value(v).ok())
                .unwrap_or_default(),
            bridged: None,
        };
        // The bound process is a bridge if a bridge said so with this pid.
        if let Some(b) = m.last_bridged.as_ref()
            && let Some(bridge_pid) = b["value"].as_f64().map(|v| v as u64)
            && r.controller.pid.is_none_or(|p| p == bridge_pid)
        {
            let files = match &f.launcher.via_zenoh {
                Some(v) => format!(
                    "on its side of the link: {}/ of the run folder (iceoryx2 domain {}, Zenoh {})",
                    v.remote_dir, v.domain, v.endpoint
                ),
                None => {
                    "on the controller's host (its MAGLEV_STATS and MAGLEV_HIST_DIR there)".into()
                }
            };
            r.controller.bridged = Some(BridgedController {
                bridge_pid,
                host_pid: u(&b["a"][0]),
                files,
                routes: f
                    .bridge
                    .as_ref()
                    .map_or(Value::Null, |b| b["routes"].clone()),
            });
        }

        // --- services --------------------------------------------------------------
        let mut from_hlog = 0;
        let mut from_file = 0;
        for svc in SERVICES {
            let file = f.stats.get(svc);
            let rec = m.stats.get(svc);
            let start = m.starts.get(svc);
            if file.is_none() && rec.is_none() && start.is_none() {
                r.services.insert(svc.to_string(), None);
                continue;
            }
            let a = start.map(|s| &s["a"]);
            let mut s = ServiceReport {
                pid: file
                    .map(|f| u64::from(f.pid))
                    .or_else(|| start.and_then(|s| s["value"].as_f64()).map(|v| v as u64)),
                core: file
                    .map(|f| f.rt.core.map(|c| c as u64))
                    .unwrap_or_else(|| a.and_then(|a| u(&a[0])).filter(|c| *c != u64::MAX)),
                sched: file
                    .map(|f| f.rt.sched.clone())
                    .or_else(|| a.map(|a| if a[1] == 1 { "fifo" } else { "other" }.to_string())),
                priority: file
                    .map(|f| u64::from(f.rt.priority))
                    .or_else(|| a.and_then(|a| u(&a[2]))),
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
                ticks: file
                    .map(|f| f.ticks)
                    .or_else(|| rec.and_then(|s| u(&s["iterations"]))),
                deadline_misses: file
                    .map(|f| f.deadline_misses)
                    .or_else(|| rec.and_then(|s| u(&s["deadline_misses"]))),
                overruns: file
                    .map(|f| f.overruns)
                    .or_else(|| rec.and_then(|s| u(&s["overruns"]))),
                final_stats: file.is_some()
                    || rec.is_some_and(|s| s["is_final"] == Value::Bool(true)),
                events: m.events.get(svc).cloned().unwrap_or_default(),
                cpu_s: rec.and_then(|s| {
                    Some((s["cpu_user_ns"].as_u64()? + s["cpu_sys_ns"].as_u64()?) as f64 * 1e-9)
                }),
                max_rss_kib: rec.and_then(|s| u(&s["max_rss_kib"])),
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
        let pl = |n: &str, file_key: &str| {
            f.pct("plant", n).or_else(|| {
                pe(file_key).and_then(|v| serde_json::from_value::<Percentiles>(v).ok())
            })
        };
        r.closed_loop = ClosedLoop {
            sensor_to_command_ns: pl("latency", "sensor_to_command_ns"),
            frame_to_command_publish_ns: pl("response", "frame_to_command_publish_ns"),
            command_hop_ns: pl("hop", "command_hop_ns"),
            controller_compute_ns: f
                .pct("controller", "exec")
                .or_else(|| f.stats.get("controller").map(|c| c.exec_ns)),
        };

        // --- losses: the producers' own counts against what was recorded --------
        let mut published_from = Vec::new();
        let frames = pe("frames_published")
            .and_then(|v| v.as_u64())
            .map(|v| (v, "plant.json"))
            .or_else(|| rec_u("published").map(|v| (v, "the plant's last loop statistics")));
        let truths = pe("truth_published")
            .and_then(|v| v.as_u64())
            .or_else(|| rec_u("published_aux"));
        let ctl_file = f.stats.get("controller");
        let commands = ctl_file.map(|c| (c.ticks, "controller.json")).or_else(|| {
            m.stats
                .get("controller")
                .and_then(|s| u(&s["published"]))
                .map(|v| (v, "the controller's loop statistics"))
        });
        if let Some((_, src)) = frames {
            published_from.push(src);
        }
        if let Some((_, src)) = commands {
            published_from.push(src);
        }
        let logger_streams = f
            .stats
            .get("logger")
            .and_then(|l| l.extra.get("streams"))
            .cloned()
            .unwrap_or(Value::Null);
        let (recorded, recorded_from) = if f.mcap.is_some() {
            let cnt = |t: &str| Some(m.counts.get(t).copied().unwrap_or(0));
            (
                StreamCounts {
                    sensor: cnt(maglev_logger::topics::SENSOR),
                    command: cnt(maglev_logger::topics::COMMAND),
                    truth: cnt(maglev_logger::topics::TRUTH),
                },
                "messages in run.mcap",
            )
        } else if !logger_streams.is_null() {
            let g = |s: &str| u(&logger_streams[s]["received"]);
            (
                StreamCounts {
                    sensor: g("sensor"),
                    command: g("command"),
                    truth: g("truth"),
                },
                "the logger's received counts (logger.json)",
            )
        } else {
            (StreamCounts::default(), "nothing recorded")
        };
        let every = r.truth_every;
        let lost = |p: Option<u64>, rec: Option<u64>| match (p, rec) {
            (Some(p), Some(rc)) => Some(p.saturating_sub(rc)),
            _ => None,
        };
        r.lost_by_stream = StreamCounts {
            sensor: lost(frames.map(|x| x.0), recorded.sensor),
            command: lost(commands.map(|x| x.0), recorded.command),
            truth: lost(truths.map(|t| t / every), recorded.truth),
        };
        let l = &r.lost_by_stream;
        r.lost_samples = match (l.sensor, l.command, l.truth) {
            (Some(a), Some(b), Some(t)) => Some(a + b + t),
            _ => None,
        };
        r.recorded_by_stream = recorded;
        r.source.losses = if published_from.is_empty() {
            format!("unknown: no producer counts; recorded: {recorded_from}")
        } else {
            format!(
                "published: {}; recorded: {recorded_from}",
                published_from.join(", ")
            )
        };
        r
    }
}
