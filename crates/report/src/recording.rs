//! A run's recording read back: `run.mcap` summarised into decoded loop
//! statistics, events, message counts and the truth the figures plot
//! ([`McapSummary`]), and the services' HdrHistogram interval logs
//! ([`read_hlog`]).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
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
}

/// How many refused announcements a summary keeps (the count covers them all).
pub const MAX_REFUSALS_KEPT: usize = 32;

impl McapSummary {
    /// A service's loop statistics: the newest, unless its final one is in.
    fn note_stats(&mut self, v: LoopStats) {
        let svc = maglev_types::service_id::name(v.service).to_string();
        if self.stats.get(&svc).is_none_or(|o| o.is_final != 1) {
            self.stats.insert(svc, v);
        }
    }

    /// An event: counted by service and kind, and kept where the report looks.
    fn note_event(&mut self, e: Event) {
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
            self.first_plant_events.entry(kind.clone()).or_insert(e);
            self.last_plant_events.insert(kind, e);
        }
    }
}

/// Reads `run.mcap` (complete or truncated) of a run of the machine `kind`.
pub fn read_mcap(path: &Path, kind: maglev_types::MachineKind) -> Result<McapSummary> {
    maglev_sim::with_run!(kind, R => read_mcap_as::<<R as maglev_model::registry::MachineModel>::Model>(path))
}

fn read_mcap_as<M: maglev_model::PlantModel>(path: &Path) -> Result<McapSummary> {
    use maglev_types::desc::Described as _;
    use maglev_types::{Stamped as _, TruthWire as _};
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut s = McapSummary::default();
    let stream =
        mcap::MessageStream::new(&bytes).with_context(|| format!("opening {}", path.display()))?;
    let mut truth_every = 1usize;
    let mut truth_seen = 0usize;
    let mut pose_all: Vec<(f64, [f64; 5])> = Vec::new();
    for item in stream {
        let msg = match item {
            Ok(m) => m,
            Err(e) => {
                s.truncated = true;
                s.stop_reason = Some(e.to_string());
                break;
            }
        };
        let topic = msg.channel.topic.clone();
        *s.counts.entry(topic.clone()).or_insert(0) += 1;
        // A recording of another contract or machine: say so, naming both types.
        let machine = &<M::Machine as maglev_types::Machine>::DESC;
        if let (Some(recorded), Ok(stream)) = (
            msg.channel.metadata.get("maglev_type"),
            maglev_logger::topics::stream(&topic),
        ) && recorded != stream.payload_for(machine).type_name
        {
            anyhow::bail!(
                "not readable by this build: {topic} was recorded as `{recorded}`, this build reads `{}` (a recording of an earlier contract, or of another machine than the config's `{}`)",
                stream.payload_for(machine).type_name,
                machine.name
            );
        }
        match topic.as_str() {
            maglev_logger::topics::TRUTH => {
                let Some(truth) = maglev_model::model::Truth::<M>::read_cdr(&msg.data)
                    .filter(|_| msg.channel.message_encoding == "cdr")
                else {
                    s.undecodable += 1;
                    continue;
                };
                truth_seen += 1;
                // NaN (a non-finite state) wins over any maximum.
                let mut mx = maglev_model::Maxima {
                    values: s.truth_max,
                };
                mx.include(maglev_model::Maxima {
                    values: M::truth_excursions(&truth),
                });
                s.truth_max = mx.values;
                let t = truth.tick();
                s.last_truth_tick = Some(s.last_truth_tick.map_or(t, |l: u64| l.max(t)));
                if truth_seen.is_multiple_of(truth_every) {
                    pose_all.push((msg.log_time as f64 * 1e-9, truth.pose()));
                    if pose_all.len() >= 2 * PLOT_POINTS {
                        // Halve the resolution: keep every other point from now on.
                        pose_all = pose_all.into_iter().step_by(2).collect();
                        truth_every *= 2;
                    }
                }
            }
            maglev_logger::topics::STATS => {
                match LoopStats::read_cdr(&msg.data)
                    .filter(|_| msg.channel.message_encoding == "cdr")
                {
                    Some(v) => s.note_stats(v),
                    None => s.undecodable += 1,
                }
            }
            maglev_logger::topics::EVENTS => {
                match Event::read_cdr(&msg.data).filter(|_| msg.channel.message_encoding == "cdr") {
                    Some(e) => s.note_event(e),
                    None => s.undecodable += 1,
                }
            }
            _ => {}
        }
    }
    s.pose = pose_all;
    Ok(s)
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
