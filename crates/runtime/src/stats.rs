//! What a service reports at exit (`--stats PATH`, JSON): one typed record per
//! service, written by the service and read back as the same struct by the run
//! report and the soak. `extra` holds the service's own figures: [`PlantFigures`],
//! [`ControllerFigures`], [`LoggerFigures`] or [`BridgeStats`].

use std::collections::BTreeMap;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::hist::Percentiles;
use crate::rt::RtGrant;

/// The report of one service process, with its own figures `X`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ServiceStats<X> {
    /// `plant`, `controller`, `logger` or `bridge`.
    pub service: String,
    /// Process id.
    pub pid: u32,
    /// Real-time grants.
    pub rt: RtGrant,
    /// Loop iterations (plant: control ticks; controller: frames answered; logger,
    /// bridge: polling passes).
    pub ticks: u64,
    /// Deadline misses (plant: command for tick k not there by tick k+1; controller:
    /// frames answered later than one period after publication).
    pub deadline_misses: u64,
    /// Periods skipped by overrun.
    pub overruns: u64,
    /// Wake-up lateness, actual minus scheduled, ns.
    pub period_jitter_ns: Percentiles,
    /// Execution time per iteration, ns.
    pub exec_ns: Percentiles,
    /// The service's own figures.
    pub extra: X,
}

/// The plant's final statistics (`plant.json`).
pub type PlantStats = ServiceStats<PlantFigures>;
/// The controller's final statistics (`controller.json`).
pub type ControllerStats = ServiceStats<ControllerFigures>;
/// The logger's final statistics (`logger.json`).
pub type LoggerStats = ServiceStats<LoggerFigures>;

impl<X: Serialize> ServiceStats<X> {
    /// Writes the stats as pretty JSON to `path`.
    pub fn write(&self, path: &std::path::Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        crate::files::write(path, text + "\n").map_err(std::io::Error::other)
    }

    /// Writes the stats to `path` if the service was given one (`--stats`,
    /// `MAGLEV_STATS`); returns them.
    pub fn save(self, path: Option<&std::path::Path>) -> Result<Self, StatsWriteError> {
        if let Some(p) = path {
            self.write(p).map_err(|source| StatsWriteError {
                path: p.to_path_buf(),
                source,
            })?;
        }
        Ok(self)
    }
}

/// Where the JSON Schema of a controller's statistics file lives, relative to
/// the repository root (`maglev contract write` writes it).
pub const CONTROLLER_STATS_SCHEMA: &str = "docs/controller-stats.schema.json";

/// The JSON Schema (draft 2020-12) of the file a controller writes to
/// `MAGLEV_STATS` (`controller.json`), generated from [`ControllerStats`] and
/// its doc comments: what a controller in another language writes so that the
/// report reads it.
pub fn controller_stats_schema() -> String {
    let schema = schemars::schema_for!(ControllerStats);
    serde_json::to_string_pretty(&schema).unwrap_or_default() + "\n"
}

/// A service's statistics could not be written.
#[derive(Debug, thiserror::Error)]
#[error("writing {}", path.display())]
pub struct StatsWriteError {
    /// The file.
    pub path: std::path::PathBuf,
    /// The cause.
    pub source: std::io::Error,
}

impl<X: DeserializeOwned> ServiceStats<X> {
    /// Reads stats written by [`ServiceStats::write`]; a file that is not this
    /// record is an error naming the first field that is not.
    pub fn read(path: &std::path::Path) -> std::io::Result<Self> {
        let text = std::fs::read_to_string(path)?;
        serde_json::from_str(&text).map_err(std::io::Error::other)
    }
}

impl<X> ServiceStats<X> {
    /// The common part, without the service's own figures.
    pub fn common(&self) -> ServiceStats<()> {
        ServiceStats {
            service: self.service.clone(),
            pid: self.pid,
            rt: self.rt.clone(),
            ticks: self.ticks,
            deadline_misses: self.deadline_misses,
            overruns: self.overruns,
            period_jitter_ns: self.period_jitter_ns,
            exec_ns: self.exec_ns,
            extra: (),
        }
    }
}

/// The controller the plant bound, as the plant saw it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BoundController {
    /// Its process id (a plant-side bridge's, when bridged).
    pub pid: u32,
    /// Its runner kind's name (`maglev_types::runner`).
    pub runner: String,
    /// The runner's free text (`Handshake::runner_name`).
    pub name: String,
    /// The contract version it announced.
    pub contract_version: u32,
    /// Its command publisher id, 32 hex digits.
    pub command_publisher_id: String,
    /// Tick at which the plant first lost it, if it did.
    pub lost_at_tick: Option<u64>,
    /// Losses over the run.
    pub losses: u64,
    /// Bindings over the run (1 + re-bindings after losses).
    pub bindings: u64,
    /// Its name in the run (`[[controllers]]`; `main` by default).
    #[serde(default = "main_name")]
    pub run_name: String,
}

fn main_name() -> String {
    maglev_types::MAIN_CONTROLLER.to_string()
}

/// The distribution over a run of how far one channel of a controller's
/// commands was from the applied command of the same tick (absolute values, in
/// the channel's unit), or of the vector norm over every channel.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ChannelDifference {
    /// The channel (`A_U`, …, `dI_P`; `Fx`, `Fy`) or `norm`.
    pub channel: String,
    /// Its unit (`A`, `N`).
    pub unit: String,
    /// Median (to about 0.1 %).
    pub p50: f64,
    /// 99th percentile (to about 0.1 %).
    pub p99: f64,
    /// Largest, exact.
    pub max: f64,
}

/// A switch of the active controller at a tick boundary, and what followed.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SwitchFigures {
    /// The tick from which the new active controller's answers are applied.
    pub tick: u64,
    /// The controller active before.
    pub from: String,
    /// The controller active from `tick` on.
    pub to: String,
    /// Whether the plant sent `to`, a tick before, the command it applied then
    /// on its align stream (false: it had applied none, or iceoryx2 refused);
    /// whether `to` aligned with it is its own `controller_aligned` event.
    #[serde(default)]
    pub align_sent: bool,
    /// Whether `to` aligned its state with it (its `controller_aligned` event
    /// before the switch); `None` where not known (the plant cannot tell: the
    /// report fills it from the recording).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aligned: Option<bool>,
    /// The norm of the applied command's change at the switch (the first fresh
    /// answer of `to` applied, from `tick` on, less the command applied before
    /// it), in the actuators' unit; `None` if none of its answers was applied.
    pub command_jump: Option<f64>,
    /// The tick that answer was applied at (`tick`, unless `to` had missed its
    /// first frames).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_answer_tick: Option<u64>,
    /// That unit (`A`, `N`).
    pub unit: String,
    /// The largest excursions in the 100 ms after the switch, by the machine's
    /// excursion names (`max_radial_displacement_m`, …).
    pub max_after: BTreeMap<String, f64>,
}

/// A controller the plant bound beside the active one (a shadow or the
/// fallback), as the plant saw it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PeerFigures {
    /// Its name in `[[controllers]]`.
    pub name: String,
    /// `shadow` or `fallback`.
    pub role: String,
    /// Its process id.
    pub pid: u32,
    /// Its runner kind's name.
    pub runner: String,
    /// Ticks it answered validly in time (realtime: by the next deadline;
    /// lockstep: every tick it was bound).
    pub answered: u64,
    /// Ticks it did not answer in time (realtime) while bound.
    pub missed: u64,
    /// Answers that came after their tick's deadline (realtime).
    pub late: u64,
    /// Answers with a non-finite value.
    pub invalid: u64,
    /// Answers beyond the actuators' limit: the plant would have scaled them
    /// down (compared as scaled).
    pub over_limit: u64,
    /// Ticks its answer was applied (the fallback, while the active had none).
    pub applied_ticks: u64,
    /// Ticks it was compared with a fresh applied command of another controller.
    pub compared_ticks: u64,
    /// Of those, ticks whose every channel was bit-identical.
    pub identical_ticks: u64,
    /// The difference from the applied command, per channel and the norm.
    pub difference: Vec<ChannelDifference>,
    /// Tick at which it was lost, if it was.
    pub lost_at_tick: Option<u64>,
}

/// The plant's own figures.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PlantFigures {
    /// The machine's name (`cone`, `mb-motor`).
    pub machine: String,
    /// The shadows and the fallback, in the order of `[[controllers]]` (after a
    /// switch: every controller that was not the active one for a while).
    #[serde(default)]
    pub peers: Vec<PeerFigures>,
    /// The switches of the active controller.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub switches: Vec<SwitchFigures>,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// The iceoryx2 namespace.
    pub namespace: String,
    /// The run's seed.
    pub seed: u64,
    /// Ticks the run asked for.
    pub ticks_requested: u64,
    /// Simulated time, s.
    pub simulated_s: f64,
    /// Wall time of the loop, s.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub sim_s_per_wall_s: f64,
    /// SHA-256 of the truth trajectory, hex.
    pub digest: String,
    /// Ticks without a fresh valid command (held or safe state).
    pub stale_ticks: u64,
    /// Ticks in the safe state.
    pub safe_state_ticks: u64,
    /// The controller bound.
    pub controller: BoundController,
    /// Sensor frames published.
    pub frames_published: u64,
    /// Truth samples published.
    pub truth_published: u64,
    /// Sensor and truth samples that could not be sent.
    pub send_failures: u64,
    /// Commands received from the bound controller.
    pub commands_received: u64,
    /// Commands from another publisher, rejected.
    pub rejected_commands: u64,
    /// Commands with a non-finite value, rejected.
    pub invalid_commands: u64,
    /// Commands beyond the actuators' limit, scaled down.
    pub clamped_commands: u64,
    /// Commands for a tick not published yet, ignored.
    pub future_tick_commands: u64,
    /// Announcements refused while bound.
    pub refused_announcements_while_running: u64,
    /// Seconds from each controller loss to re-levitation.
    pub relevitation_s: Vec<f64>,
    /// Frame publish → valid command received by the plant, ns.
    pub sensor_to_command_ns: Percentiles,
    /// Frame publish → command publish (the command's own stamp), ns.
    pub frame_to_command_publish_ns: Percentiles,
    /// Command publish → received by the polling plant, ns.
    pub command_hop_ns: Percentiles,
    /// Touchdowns (contacts with the backup bearings).
    pub touchdowns: u64,
    /// Ticks on the backup bearings.
    pub touchdown_ticks: u64,
    /// The plant's verdict.
    pub stable: bool,
    /// First tick whose state or sensors were not finite.
    pub non_finite_at_tick: Option<u64>,
    /// Stopped by SIGINT/SIGTERM before its ticks were done.
    pub interrupted: bool,
    /// Lockstep: `[run] lockstep_wall_limit_ms` ended the run before its ticks
    /// were done.
    #[serde(default)]
    pub wall_limit_reached: bool,
    /// Lockstep: the longest wait for one answer, s.
    #[serde(default)]
    pub longest_wait_s: f64,
    /// Lockstep: times the plant slept on the doorbell waiting for an answer
    /// (none on an idle host: every answer came within the spin).
    #[serde(default)]
    pub handoff_sleeps: u64,
    /// Deadline misses by cause (`maglev_types::miss_cause` names); they add up
    /// to the misses.
    #[serde(default)]
    pub misses_by_cause: BTreeMap<String, u64>,
    /// The largest excursions by the machine's names (`max_radial_displacement_m`
    /// …); null once the state was not finite.
    pub excursions: BTreeMap<String, Option<f64>>,
    /// The limit of each excursion, by name.
    pub limits: BTreeMap<String, f64>,
}

impl PlantFigures {
    /// The largest excursion `name`, NaN when not finite or not there.
    pub fn excursion(&self, name: &str) -> f64 {
        self.excursions
            .get(name)
            .copied()
            .flatten()
            .unwrap_or(f64::NAN)
    }
}

/// The controller runner's own figures. Other runners write this record too (the
/// Python SDK), so every field has a default and the SDK's own are optional.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default)]
pub struct ControllerFigures {
    /// Frames skipped (a newer one was waiting).
    pub frames_skipped: u64,
    /// Why it stopped before the plant's end, if it did.
    pub stopped_because: Option<String>,
    /// The controller's own error that stopped it (`Controller::failure` of
    /// maglev-controller, such as a C step callback's error code): the service
    /// exits with 2.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// When its watchdog saw the plant's process end, Unix time, s.
    pub plant_death_seen_unix_s: Option<f64>,
    /// Commands that could not be sent.
    pub send_failures: u64,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// The runner kind's name (`builtin`, `rust-sdk`, `python-sdk`).
    pub runner: String,
    /// The controller's name.
    pub controller_name: String,
    /// Its command publisher id, 32 hex digits.
    pub command_publisher_id: String,
    /// Python SDK: the interpreter's version.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub python: Option<String>,
    /// Python SDK: its version.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sdk_version: Option<String>,
    /// Python SDK: garbage collections inside the loop.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gc_collections_in_loop: Option<u64>,
    /// Python SDK: objects frozen out of the collector.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gc_frozen_objects: Option<u64>,
    /// Python SDK: statistics and events that could not be sent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub telemetry_send_failures: Option<u64>,
}

/// Per-stream bookkeeping of the logger: counts, and gaps in the tick sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StreamLog {
    /// Samples received.
    pub received: u64,
    /// Ticks missing between consecutive received samples.
    pub gaps: u64,
    /// Samples whose tick did not increase (duplicates, reordering).
    pub out_of_order: u64,
    /// Samples received but left out of the recording on purpose: the truth
    /// decimation (`truth_every`) and the disk budget's (`recording_reduced`).
    pub not_recorded: u64,
    /// Samples received but dropped because the queue to the recording thread was
    /// full (the disk stalled longer than `[logger] buffer_s`): lost.
    #[serde(default)]
    pub overflowed: u64,
    /// First tick seen.
    #[serde(rename = "first_tick")]
    pub first: Option<u64>,
    /// Last tick seen.
    #[serde(rename = "last_tick")]
    pub last: Option<u64>,
}

impl StreamLog {
    /// Accounts for a sample of tick `t`.
    #[inline]
    pub fn see(&mut self, t: u64) {
        self.received += 1;
        match self.last {
            Some(l) if t > l => self.gaps += t - l - 1,
            Some(_) => self.out_of_order += 1,
            None => self.first = Some(t),
        }
        if self.last.is_none_or(|l| t > l) {
            self.last = Some(t);
        }
    }
}

/// The logger's three 10 kHz-side streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LoggedStreams {
    /// Sensor frames.
    pub sensor: StreamLog,
    /// Commands.
    pub command: StreamLog,
    /// Truth samples (all received; every `truth_every`th recorded).
    pub truth: StreamLog,
}

/// One file the flight recorder wrote.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FlightFile {
    /// File name in `DIR/flight/`.
    pub file: String,
    /// Tick of the anomaly that opened it.
    pub tick: u64,
    /// What it was.
    pub anomaly: String,
    /// Last tick it covers (the capture was extended by later anomalies).
    pub until_tick: u64,
}

/// What the logger reports of its flight recorder.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FlightReport {
    /// Seconds kept before and recorded after each anomaly.
    pub window_s: f64,
    /// The files written.
    pub files: Vec<FlightFile>,
    /// Anomalies seen.
    pub anomalies: u64,
    /// Anomalies that opened no file because `flight_recorder_max` were written.
    pub not_captured: u64,
}

/// A step down of the recording at a disk budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RecordingReduced {
    /// Last tick recorded at full rate.
    pub last_full_rate_tick: u64,
    /// Every Nth tick from then on (0: the 10 kHz streams no longer recorded).
    pub every: u64,
    /// The recording's size then, bytes.
    pub bytes: u64,
}

/// The logger's own figures.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LoggerFigures {
    /// What it received of each stream.
    pub streams: LoggedStreams,
    /// Why it stopped before the plant's end, if it did.
    pub stopped_because: Option<String>,
    /// When its watchdog saw the plant's process end, Unix time, s.
    pub plant_death_seen_unix_s: Option<f64>,
    /// Truth samples recorded: every Nth.
    pub truth_every: u64,
    /// Messages written to `run.mcap`.
    pub messages_written: u64,
    /// Statistics and events that could not be sent.
    pub send_failures: u64,
    /// The flight recorder, if on.
    pub flight_recorder: Option<FlightReport>,
    /// Each step down of the recording at a disk budget.
    pub recording_reduced: Vec<RecordingReduced>,
    /// Most samples taken in one polling pass.
    pub max_samples_per_pass: u64,
    /// Path of the recording.
    pub mcap: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_checked_in_controller_stats_schema_is_current_and_names_every_field() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let have = std::fs::read_to_string(root.join(CONTROLLER_STATS_SCHEMA)).unwrap_or_default();
        assert!(
            have == controller_stats_schema(),
            "{CONTROLLER_STATS_SCHEMA} is out of date: run `cargo run --release --bin maglev -- contract write`"
        );
        let schema: serde_json::Value = serde_json::from_str(&have).unwrap();
        let stats = serde_json::to_value(ControllerStats::default()).unwrap();
        for key in stats.as_object().unwrap().keys() {
            assert!(schema["properties"].get(key).is_some(), "{key}: {schema:#}");
        }
        assert!(schema.to_string().contains("frames_skipped"), "{schema:#}");
    }

    #[test]
    fn a_record_reads_back_as_written_with_a_non_finite_excursion_as_null() {
        let mut p = PlantStats::default();
        p.extra.excursions.insert("max_tilt_rad".into(), None);
        p.extra.excursions.insert("max_z_m".into(), Some(1e-4));
        p.extra.non_finite_at_tick = Some(7);
        let dir = std::env::temp_dir().join(format!("maglev-stats-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("plant.json");
        p.write(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("\"max_tilt_rad\": null"), "{text}");
        let back = PlantStats::read(&path).unwrap();
        assert_eq!(back, p);
        assert!(back.extra.excursion("max_tilt_rad").is_nan());
        assert_eq!(back.extra.excursion("max_z_m"), 1e-4);
        // A logger's record is not a plant's: an error naming the field.
        LoggerStats::default().write(&path).unwrap();
        let e = PlantStats::read(&path).unwrap_err().to_string();
        assert!(e.contains("missing field"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_python_sdk_record_reads_as_controller_figures() {
        // The SDK's own keys, and none of the Rust runner's watchdog figures.
        let mut v = serde_json::to_value(ControllerStats::default()).unwrap();
        v["extra"] = serde_json::json!({"runner": "python-sdk", "frames_skipped": 2,
            "python": "3.11.2", "gc_collections_in_loop": 0});
        let s: Result<ControllerStats, _> = serde_json::from_value(v);
        let s = s.unwrap();
        assert_eq!(s.extra.runner, "python-sdk");
        assert_eq!(s.extra.frames_skipped, 2);
        assert_eq!(s.extra.python.as_deref(), Some("3.11.2"));
    }
}

/// What one bridge route did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct RouteCounts {
    /// Samples forwarded.
    pub forwarded: u64,
    /// Samples skipped by the decimation.
    pub decimated: u64,
    /// Samples dropped: another type, size or contract (or no attachment).
    pub wrong_type: u64,
    /// Samples dropped: the bytes did not decode as the type.
    pub undecodable: u64,
    /// Samples dropped: from a controller that is not the bound one.
    pub foreign: u64,
    /// Samples the sending side refused.
    pub send_failures: u64,
}

impl RouteCounts {
    /// Samples dropped for any reason (not the decimated ones).
    pub fn dropped(&self) -> u64 {
        self.wrong_type + self.undecodable + self.foreign + self.send_failures
    }
}

/// One route of a bridge and its counts.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RouteReport {
    /// The route, as the bridge names it (`sensor → zenoh`, …).
    pub route: String,
    /// Its counts.
    pub counts: RouteCounts,
}

/// A bridge's own figures (`extra` of `bridge-plant.json`, `bridge-remote.json`,
/// `bridge-live.json`; the bridge has no histograms, so their percentiles there
/// are empty, count 0).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BridgeStats {
    /// Every route, in the bridge's order.
    pub routes: Vec<RouteReport>,
    /// CPU time, user + system, s.
    pub cpu_s: f64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Peak resident memory, KiB.
    pub max_rss_kib: u64,
    /// Connections refused at the TLS handshake (a peer without a certificate of
    /// the run's CA, or speaking plain TCP to a TLS port), counted from Zenoh's
    /// failed-handshake events. 0 without `[bridge.tls]`.
    #[serde(default)]
    pub refused_connections: u64,
    /// Sessions of peers with a certificate of the CA but not the expected
    /// common name (`[bridge.tls] peer_name`): access control denied them every
    /// message. 0 without `[bridge.tls]`.
    #[serde(default)]
    pub denied_peers: u64,
}
