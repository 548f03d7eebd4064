//! A run's recording read back: `run.mcap` summarised into decoded loop
//! statistics, events, message counts and the truth the figures plot
//! ([`McapSummary`]), and the services' HdrHistogram interval logs
//! ([`read_hlog`]).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};

use crate::records::{Item, OnDamage};
use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
use maglev_runtime::Percentiles;
use maglev_types::{Event, LoopStats, event_kind};
use serde_json::{Value, json};

/// Most points of a time series in a figure.
pub const PLOT_POINTS: usize = 20_000;

/// What the MCAP says.
#[derive(Debug, Default)]
pub struct McapSummary {
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// The active controller's index in `[[controllers]]` (read from the
    /// recording's config by the caller).
    pub active_slot: usize,
    /// The pids the plant bound as a shadow or the fallback (`controller_bound`
    /// of another index): their statistics and events are not the controller's.
    pub peer_pids: Vec<u32>,
    /// Every controller's `controller_aligned` event (the active one's and the
    /// peers'), with the pid of its publisher, in the recording's order.
    pub aligned: Vec<(Event, Option<u32>)>,
    /// Last loop statistics per service name (the final one if present), decoded.
    pub stats: BTreeMap<String, LoopStats>,
    /// The start event per service name.
    pub starts: BTreeMap<String, Event>,
    /// The plant's first event of each kind (by the kind's name).
    pub first_plant_events: BTreeMap<String, Event>,
    /// The plant's last event of each kind (by the kind's name).
    pub last_plant_events: BTreeMap<String, Event>,
    /// A plant-side bridge's last `controller_bridged` event.
    pub last_bridged: Option<Event>,
    /// The plant's first [`MAX_REFUSALS_KEPT`] `handshake_refused` events.
    pub refused_announcements: Vec<Event>,
    /// Truth, statistics and event messages that did not decode as this build's
    /// types (another encoding, or too short): counted, not used. Each message is
    /// decoded once, typed.
    pub undecodable: u64,
    /// Events per service and kind.
    pub events: BTreeMap<String, BTreeMap<String, u64>>,
    /// Refused RT requests per service (`maglev_types::rt_request` codes).
    pub refused: BTreeMap<String, Vec<u32>>,
    /// Truth samples for the figures `(t_s, [x, y, z, θx, θy])`, decimated.
    pub pose: Vec<(f64, [f64; 5])>,
    /// The machine's largest excursions in the recorded truth (its table's order).
    pub truth_max: [f64; maglev_types::MAX_EXCURSIONS],
    /// The last tick of the recorded truth.
    pub last_truth_tick: Option<u64>,
    /// The file ended before its footer (a killed logger): read up to its last
    /// complete chunk.
    pub truncated: bool,
    /// The reader's message at the point it stopped, if it stopped early.
    pub stop_reason: Option<String>,
    /// A chunk's checksum did not match: the recording is damaged from there
    /// (what came before is used).
    pub damaged: Option<String>,
    /// Every damaged record: its bytes and the ticks around it.
    pub damage: Vec<crate::records::Damage>,
    /// Whether the recording has a roster, so that its publishers were checked.
    pub publishers_checked: bool,
    /// Messages of publishers that are not the run's own, per stream: not used.
    pub foreign: BTreeMap<String, u64>,
    /// Every publisher of the recording, with its verdict.
    pub publishers: Vec<crate::records::PublisherReport>,
}

/// How many refused announcements a summary keeps (the count covers them all).
pub const MAX_REFUSALS_KEPT: usize = 32;

impl McapSummary {
    /// A service's loop statistics: the newest, unless its final one is in. A
    /// controller's are kept only from the one the plant bound first in the
    /// active controller's place (its shadows and fallback have their own
    /// files, `controllers/<name>/controller.json`).
    fn note_stats(&mut self, v: LoopStats, pid: Option<u32>) {
        if v.service == maglev_types::service_id::CONTROLLER
            && pid.is_some_and(|p| self.peer_pids.contains(&p))
        {
            return;
        }
        let svc = maglev_types::service_id::name(v.service).to_string();
        if self.stats.get(&svc).is_none_or(|o| o.is_final != 1) {
            self.stats.insert(svc, v);
        }
    }

    /// An event: counted by service and kind, and kept where the report looks
    /// (a shadow's or the fallback's own events are not the controller's).
    fn note_event(&mut self, e: Event, pid: Option<u32>) {
        let peer_bound = e.service == maglev_types::service_id::PLANT
            && e.kind == event_kind::CONTROLLER_BOUND
            && (e.a[1] >> 32) as usize != self.active_slot;
        if peer_bound {
            self.peer_pids.push(e.value as u32);
        }
        if e.kind == event_kind::CONTROLLER_ALIGNED
            && e.service == maglev_types::service_id::CONTROLLER
        {
            self.aligned.push((e, pid));
        }
        if e.service == maglev_types::service_id::CONTROLLER
            && pid.is_some_and(|p| self.peer_pids.contains(&p))
        {
            return;
        }
        let svc = maglev_types::service_id::name(e.service).to_string();
        let kind = event_kind::name(e.kind).to_string();
        *self
            .events
            .entry(svc.clone())
            .or_default()
            .entry(kind.clone())
            .or_insert(0) += 1;
        match e.kind {
            event_kind::SERVICE_START => {
                self.starts.insert(svc.clone(), e);
            }
            event_kind::CONTROLLER_BRIDGED => self.last_bridged = Some(e),
            event_kind::RT_REFUSED => {
                let code = u32::try_from(e.a[0]).unwrap_or(0);
                self.refused.entry(svc.clone()).or_default().push(code);
            }
            _ => {}
        }
        if e.service == maglev_types::service_id::PLANT {
            if e.kind == event_kind::HANDSHAKE_REFUSED
                && self.refused_announcements.len() < MAX_REFUSALS_KEPT
            {
                self.refused_announcements.push(e);
            }
            if !peer_bound {
                self.first_plant_events.entry(kind.clone()).or_insert(e);
                self.last_plant_events.insert(kind, e);
            }
        }
    }
}

/// Reads `run.mcap` (complete or truncated) of a run of the machine `kind`.
/// `active_slot`: the active controller's index in `[[controllers]]`.
pub fn read_mcap(
    path: &Path,
    kind: maglev_types::MachineKind,
    active_slot: usize,
) -> Result<McapSummary> {
    maglev_sim::with_run!(kind, R => read_mcap_as::<<R as maglev_model::registry::MachineModel>::Model>(path, active_slot))
}

/// A controller's commands over time, for a figure: `(t_s, channel values)`.
pub type CommandTrace = Vec<(f64, [f64; maglev_types::MAX_ACTUATORS])>;

/// A machine's actuator channels: (name, unit).
pub type Channels = &'static [(&'static str, &'static str)];

/// The commands of each of the controllers `names` in the recording `path` of
/// a run of `kind`, every `stride`-th tick's (one pass per controller: each is
/// recorded on its own topic), with the machine's actuator channels (name,
/// unit).
pub fn read_commands(
    path: &Path,
    kind: maglev_types::MachineKind,
    names: &[&str],
    stride: u64,
) -> Result<(Vec<CommandTrace>, Channels)> {
    maglev_sim::with_run!(kind, R => read_commands_as::<<R as maglev_model::registry::MachineModel>::Model>(path, names, stride))
}

fn read_commands_as<M: maglev_model::PlantModel>(
    path: &Path,
    names: &[&str],
    stride: u64,
) -> Result<(Vec<CommandTrace>, Channels)> {
    use maglev_types::{Actuated, Stamped, Stream};
    let mut out = Vec::with_capacity(names.len());
    for name in names {
        let mut trace = CommandTrace::new();
        crate::records::read_controller::<M::Machine>(
            path,
            &[Stream::Command],
            OnDamage::Skip,
            name,
            |log_time, _, item| {
                if let Item::Command(c) = item
                    && c.tick().is_multiple_of(stride.max(1))
                {
                    trace.push((log_time as f64 * 1e-9, c.actuators()));
                }
                Ok(())
            },
        )?;
        out.push(trace);
    }
    Ok((
        out,
        <maglev_model::model::Command<M> as Actuated>::ACTUATORS,
    ))
}

fn read_mcap_as<M: maglev_model::PlantModel>(
    path: &Path,
    active_slot: usize,
) -> Result<McapSummary> {
    use maglev_types::Stream;
    let mut s = McapSummary {
        active_slot,
        ..McapSummary::default()
    };
    let mut pose = PoseTrace::default();
    let all = [
        Stream::Sensor,
        Stream::Command,
        Stream::Truth,
        Stream::Stats,
        Stream::Events,
    ];
    let out =
        crate::records::read::<M::Machine>(path, &all, OnDamage::Skip, |log_time, pid, item| {
            match item {
                Item::Truth(t) => s.note_truth::<M>(&t, log_time, &mut pose),
                Item::Stats(v) => s.note_stats(v, pid),
                Item::Event(e) => s.note_event(e, pid),
                Item::Sensor(_) | Item::Command(_) => {}
            }
            Ok(())
        })?;
    s.pose = pose.points;
    s.counts = out.used.clone();
    s.undecodable = out.undecodable;
    s.truncated = out.truncated.is_some() || out.damaged.is_some();
    s.stop_reason = out.damaged.clone().or_else(|| out.truncated.clone());
    s.damaged = out.damaged.clone();
    s.damage = out.damage.clone();
    s.publishers_checked = out.roster.is_some();
    s.foreign = out.foreign.clone();
    s.publishers = out.publishers;
    Ok(s)
}

/// The truth samples kept for the figures, halving their resolution as they come.
#[derive(Default)]
struct PoseTrace {
    points: Vec<(f64, [f64; 5])>,
    every: usize,
    seen: usize,
}

impl McapSummary {
    /// A truth sample: the maxima (NaN, a non-finite state, wins over any), the
    /// last tick, the trace for the figures.
    fn note_truth<M: maglev_model::PlantModel>(
        &mut self,
        truth: &maglev_model::model::Truth<M>,
        log_time: u64,
        pose: &mut PoseTrace,
    ) {
        use maglev_types::{Stamped as _, TruthWire as _};
        let mut mx = maglev_model::Maxima {
            values: self.truth_max,
        };
        mx.include(maglev_model::Maxima {
            values: M::truth_excursions(truth),
        });
        self.truth_max = mx.values;
        let t = truth.tick();
        self.last_truth_tick = Some(self.last_truth_tick.map_or(t, |l: u64| l.max(t)));
        pose.seen += 1;
        if pose.seen.is_multiple_of(pose.every.max(1)) {
            pose.points.push((log_time as f64 * 1e-9, truth.pose()));
            if pose.points.len() >= 2 * PLOT_POINTS {
                // Halve the resolution: keep every other point from now on.
                pose.points = std::mem::take(&mut pose.points)
                    .into_iter()
                    .step_by(2)
                    .collect();
                pose.every = pose.every.max(1) * 2;
            }
        }
    }
}

/// The whole-run histogram of an interval log (the sum of its intervals).
pub fn read_hlog(path: &Path) -> Result<Option<Histogram<u64>>> {
    use base64::Engine as _;
    let Ok(text) = std::fs::read(path) else {
        return Ok(None);
    };
    let mut total: Option<Histogram<u64>> = None;
    let mut d = Deserializer::new();
    for entry in IntervalLogIterator::new(&text) {
        let Ok(LogEntry::Interval(iv)) = entry else {
            continue;
        };
        let raw = base64::engine::general_purpose::STANDARD
            .decode(iv.encoded_histogram())
            .with_context(|| format!("base64 in {}", path.display()))?;
        let h: Histogram<u64> = d
            .deserialize(&mut raw.as_slice())
            .map_err(|e| anyhow::anyhow!("histogram in {}: {e:?}", path.display()))?;
        match &mut total {
            None => total = Some(h),
            Some(t) => t.add(&h).map_err(|e| anyhow::anyhow!("{e:?}"))?,
        }
    }
    Ok(total)
}

/// Percentiles as JSON (count, p50 … p9999, max, min; ns).
pub fn pct_json(p: &Percentiles) -> Value {
    json!({"count": p.count, "p50": p.p50, "p90": p.p90, "p99": p.p99, "p999": p.p999,
           "p9999": p.p9999, "max": p.max, "min": p.min})
}
