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
use maglev_runtime::rt::Placement;
use maglev_runtime::stats::{BridgeStats, RouteReport};
use maglev_runtime::stats::{
    ControllerStats, LoggerStats, PlantFigures, PlantStats, ServiceStats, StreamLog,
};
use maglev_types::LoopStats;
use serde::{Deserialize, Serialize};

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
    /// The controller's own error that stopped it (its statistics' `failure`,
    /// such as a C step callback's error code and the tick).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// How the launcher placed a `--controller-cmd` program.
    pub placement: Option<Placement>,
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
    /// Announcements the plant refused (its `handshake_refused` events), in all.
    pub refused_total: u64,
    /// The first of them ([`crate::recording::MAX_REFUSALS_KEPT`]), in order.
    pub refused: Vec<RefusedAnnouncement>,
}

/// An announcement the plant refused.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RefusedAnnouncement {
    /// The pid it claimed.
    pub pid: u64,
    /// The `refusal` reason's name (`wrong_nonce`, `not_of_this_run`, …).
    pub reason: String,
    /// The plant's tick when it refused it (0: before the run started).
    pub tick: u64,
}

/// Dead iceoryx2 nodes the launcher cleaned before and after the run (`None`:
/// the clean-up did not finish within its time limit).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeadNodesCleaned {
    /// Before the services started.
    pub before: Option<usize>,
    /// After they stopped.
    pub after: Option<usize>,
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
    pub routes: Vec<RouteReport>,
    /// Connections the plant-side bridge refused at the TLS handshake (peers
    /// without a certificate of the run's CA, or speaking plain TCP).
    #[serde(default)]
    pub refused_connections: u64,
    /// Sessions of peers with a certificate of the CA but another common name,
    /// denied every message by access control.
    #[serde(default)]
    pub denied_peers: u64,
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
    pub controller_placement: Option<Placement>,
    /// Where the run's services were placed, and how (`launcher/cores.rs`).
    pub placement: Option<PlacementRecord>,
    /// Stopped by SIGINT/SIGTERM.
    pub interrupted: bool,
    /// Ended by its supervisor as planned (a soak's wall-time duration): the
    /// services were stopped with SIGINT, which is not an interruption.
    pub ended_by_supervisor: bool,
    /// Wall time of the launcher's run, s.
    pub wall_s: f64,
    /// Dead iceoryx2 nodes cleaned before and after.
    pub dead_nodes_cleaned: DeadNodesCleaned,
    /// Controller restarts: (exit of the process that ended, new pid).
    pub restarts: Vec<RestartRecord>,
    /// `--via-zenoh`: the remote side's domain, the endpoint, where its files are.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub via_zenoh: Option<ViaZenohRecord>,
}

/// How the launcher placed a run's services on cores.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PlacementRecord {
    /// `registry` (a lockstep run took free cores from the host's core
    /// registry), `config` (the cores the config names) or `unpinned`.
    pub how: String,
    /// The cores the run pinned to.
    pub cores: Vec<usize>,
    /// The placement in words: which service where, and the cores other runs held.
    pub note: String,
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
    /// The plant's deadline misses by cause (`maglev_types::miss_cause` names:
    /// the plant woke late, the frame or the answer was late in transit, the
    /// controller computed late, never answered); they add up to the plant's
    /// misses. Empty: not known.
    pub misses_by_cause: BTreeMap<String, u64>,
    /// Stale ticks before the safe state.
    pub safe_state_after_ticks: u64,
    /// The bound controller.
    pub controller: ControllerReport,
    /// The shadows and the fallback, as the plant saw them (empty: the run had
    /// only its active controller).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub peers: Vec<maglev_runtime::stats::PeerFigures>,
    /// The switches of the active controller, with their transients.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub switches: Vec<maglev_runtime::stats::SwitchFigures>,
    /// Commands not applied as sent.
    pub commands: CommandCounts,
    /// The run failed before it started.
    pub early_failure: Option<String>,
    /// `--via-zenoh`: the remote side's domain, the endpoint, where its files are.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub via_zenoh: Option<ViaZenohRecord>,
    /// Where the services ran (the launcher's placement; absent without one).
    pub placement: Option<PlacementRecord>,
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
    /// run.mcap is damaged (a chunk's checksum does not match): where, and why.
    /// What came before is used.
    pub mcap_damaged: Option<String>,
    /// Every damaged record of run.mcap (skipped, the rest read): its bytes
    /// `[start, end)` and the ticks of the messages read either side of it.
    #[serde(default)]
    pub mcap_damage: Vec<crate::records::Damage>,
    /// Whether the recording's publishers were checked against its roster (false:
    /// a recording made before the logger wrote one; everything was used).
    pub publishers_checked: bool,
    /// Recorded messages of publishers that are not the run's own, per stream:
    /// not used in any figure.
    pub foreign_samples: BTreeMap<String, u64>,
    /// The publishers those came from.
    pub foreign_publishers: Vec<crate::records::PublisherReport>,
    /// Lockstep: the trajectory digest (reproducible).
    pub digest: Option<String>,
    /// Lockstep: whether the trajectory is a function of the config, the seed and
    /// the controller alone (null: realtime, or no digest). false names why in
    /// `nondeterminism`, and the exit status is 3.
    pub deterministic: Option<bool>,
    /// Lockstep: what made the run depend on the host (a lost controller, a
    /// command that could not be sent), one sentence each.
    pub nondeterminism: Vec<String>,
    /// Lockstep: `[run] lockstep_wall_limit_ms` ended the run before its ticks were
    /// done (the ticks done are untouched; exit status 3).
    pub wall_limit_reached: bool,
    /// Lockstep: the plant's longest wait for one answer, s.
    pub longest_wait_s: Option<f64>,
    /// Lockstep: how often the plant slept on the doorbell for an answer (0 on an
    /// idle host: every answer came within the 50 µs spin).
    pub handoff_sleeps: Option<u64>,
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
    pub dead_nodes_cleaned: DeadNodesCleaned,
    /// The report could not be saved (a full disk?): it exists only on the console.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub write_error: Option<String>,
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

/// Misses by cause in words, in the `miss_cause` table's order ("the plant woke
/// late 3, frame late 0, …").
pub fn causes_text(causes: &std::collections::BTreeMap<String, u64>) -> String {
    maglev_types::miss_cause::ALL
        .iter()
        .map(|&c| {
            let name = maglev_types::miss_cause::name(c);
            format!(
                "{} {}",
                name.replace('_', " "),
                causes.get(name).copied().unwrap_or(0)
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Host description for titles: hostname, CPU model, cores, kernel.
pub fn host_description() -> String {
    maglev_runtime::host::Host::probe().describe()
}

mod build;
#[cfg(test)]
mod tests;

pub use build::{RunFolder, StatsFiles};
