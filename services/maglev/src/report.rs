//! The run report: `report.json`, `report.md` and PNG figures, built from what a run
//! leaves in its folder: the logger's `run.mcap` (events, loop statistics, truth,
//! message counts), the services' HdrHistogram interval logs (`*.hlog`: every
//! percentile), the resolved `config.toml`, and the launcher's `launcher.json` (exit
//! statuses). `maglev report DIR` rebuilds all of it from those files alone.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
use maglev_runtime::Percentiles;
use maglev_runtime::config::Mode;
use maglev_runtime::histlog::percentiles;
use serde_json::{Value, json};

use crate::launcher::ResolvedRun;
use crate::plot::{Line, Panel, percentile_plot, time_plot};

/// Most points of a time series in a figure.
const PLOT_POINTS: usize = 20_000;

/// What the MCAP says.
#[derive(Debug, Default)]
pub struct McapSummary {
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Last loop statistics per service (the final one if present).
    pub stats: BTreeMap<String, Value>,
    /// The start event per service.
    pub starts: BTreeMap<String, Value>,
    /// The plant's first `controller_bound` and `controller_lost` events.
    pub controller_events: BTreeMap<String, Value>,
    /// Events per service and kind.
    pub events: BTreeMap<String, BTreeMap<String, u64>>,
    /// Refused RT requests per service.
    pub refused: BTreeMap<String, Vec<String>>,
    /// Truth samples for the figures `(t_s, [x, y, z, θx, θy])`, decimated.
    pub pose: Vec<(f64, [f64; 5])>,
    /// Largest radial, tilt and axial values seen in the recorded truth.
    pub truth_max: [f64; 3],
    /// The last tick of the recorded truth.
    pub last_truth_tick: Option<u64>,
    /// The file ended before its footer (a killed logger): read up to its last
    /// complete chunk.
    pub truncated: bool,
    /// The reader's message at the point it stopped, if it stopped early.
    pub stop_reason: Option<String>,
}

/// A recorded stats or event message with its codes spelled out for the report:
/// `service` and `kind` by name, `is_final` as a boolean, the digest in hex ("" when
/// all zero).
fn named(mut v: Value) -> Value {
    let code = |v: &Value, k: &str| v[k].as_u64().and_then(|n| u32::try_from(n).ok());
    if let Some(s) = code(&v, "service") {
        v["service"] = json!(maglev_types::service_id::name(s));
    }
    if let Some(k) = code(&v, "kind") {
        v["kind"] = json!(maglev_types::event_kind::name(k));
    }
    if let Some(f) = v["is_final"].as_u64() {
        v["is_final"] = json!(f == 1);
    }
    if let Some(d) = v["digest"].as_array() {
        let bytes: Vec<u64> = d.iter().filter_map(Value::as_u64).collect();
        let hex: String = if bytes.iter().all(|b| *b == 0) {
            String::new()
        } else {
            bytes.iter().map(|b| format!("{b:02x}")).collect()
        };
        v["digest"] = json!(hex);
    }
    v
}

/// Reads `run.mcap` (complete or truncated).
pub fn read_mcap(path: &Path) -> Result<McapSummary> {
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
        match topic.as_str() {
            maglev_logger::topics::TRUTH => {
                truth_seen += 1;
                let v: Value = serde_json::from_slice(&msg.data)?;
                let p = &v["position_m"];
                let th = &v["tilt_rad"];
                let g = |x: &Value| x.as_f64().unwrap_or(f64::NAN);
                let pose = [g(&p[0]), g(&p[1]), g(&p[2]), g(&th[0]), g(&th[1])];
                // NaN (a non-finite state, written as null) wins over any maximum.
                let worst = maglev_plant::worst;
                s.truth_max[0] = worst(s.truth_max[0], pose[0].hypot(pose[1]));
                s.truth_max[1] = worst(s.truth_max[1], pose[3].hypot(pose[4]));
                s.truth_max[2] = worst(s.truth_max[2], pose[2].abs());
                if let Some(t) = v["tick"].as_u64() {
                    s.last_truth_tick = Some(s.last_truth_tick.map_or(t, |l: u64| l.max(t)));
                }
                if truth_seen.is_multiple_of(truth_every) {
                    pose_all.push((msg.log_time as f64 * 1e-9, pose));
                    if pose_all.len() >= 2 * PLOT_POINTS {
                        // Halve the resolution: keep every other point from now on.
                        pose_all = pose_all.into_iter().step_by(2).collect();
                        truth_every *= 2;
                    }
                }
            }
            maglev_logger::topics::STATS => {
                let v = named(serde_json::from_slice(&msg.data)?);
                let svc = v["service"].as_str().unwrap_or("unknown").to_string();
                let keep_old = s
                    .stats
                    .get(&svc)
                    .is_some_and(|o| o["is_final"] == Value::Bool(true));
                if !keep_old {
                    s.stats.insert(svc, v);
                }
            }
            maglev_logger::topics::EVENTS => {
                let v = named(serde_json::from_slice(&msg.data)?);
                let svc = v["service"].as_str().unwrap_or("unknown").to_string();
                let kind = v["kind"].as_str().unwrap_or("unknown").to_string();
                *s.events
                    .entry(svc.clone())
                    .or_default()
                    .entry(kind.clone())
                    .or_insert(0) += 1;
                if kind == "service_start" {
                    s.starts.insert(svc.clone(), v.clone());
                }
                if svc == "plant"
                    && matches!(
                        kind.as_str(),
                        "controller_bound" | "controller_lost" | "non_finite_state"
                    )
                {
                    s.controller_events
                        .entry(kind.clone())
                        .or_insert_with(|| v.clone());
                }
                if kind == "rt_refused" {
                    let what = match v["a"][0].as_u64() {
                        Some(1) => "core affinity",
                        Some(2) => "SCHED_FIFO",
                        Some(3) => "mlockall",
                        _ => "timer slack",
                    };
                    s.refused.entry(svc).or_default().push(what.to_string());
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

/// Host description for titles: hostname, CPU model, cores, kernel.
pub fn machine() -> String {
    maglev_runtime::host::Host::probe().describe()
}

/// Everything needed to write the report.
struct Inputs {
    cfg: ResolvedRun,
    mcap: McapSummary,
    hists: BTreeMap<(String, String), Histogram<u64>>,
    launcher: Value,
}

/// Reads a run folder; without `require_mcap` a missing `run.mcap` reads as an
/// empty recording.
fn load(dir: &Path, require_mcap: bool) -> Result<Inputs> {
    let cfg_path = dir.join("config.toml");
    let text = std::fs::read_to_string(&cfg_path).with_context(|| {
        format!(
            "reading {} (is {} a maglev run folder?)",
            cfg_path.display(),
            dir.display()
        )
    })?;
    let cfg: ResolvedRun =
        toml::from_str(&text).with_context(|| format!("parsing {}", cfg_path.display()))?;
    let mcap_path = dir.join("run.mcap");
    let mcap = if require_mcap || mcap_path.exists() {
        read_mcap(&mcap_path)?
    } else {
        McapSummary::default()
    };
    let mut hists = BTreeMap::new();
    for (svc, names) in [
        (
            "plant",
            &["jitter", "exec", "latency", "response", "hop"][..],
        ),
        ("controller", &["jitter", "exec"][..]),
        ("logger", &["jitter", "exec"][..]),
    ] {
        for n in names {
            if let Some(h) = read_hlog(&dir.join(format!("{svc}-{n}.hlog")))? {
                hists.insert((svc.to_string(), n.to_string()), h);
            }
        }
    }
    let launcher = std::fs::read_to_string(dir.join("launcher.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null);
    Ok(Inputs {
        cfg,
        mcap,
        hists,
        launcher,
    })
}

fn build_json(i: &Inputs) -> Value {
    let p = |svc: &str, n: &str| {
        i.hists
            .get(&(svc.to_string(), n.to_string()))
            .map(percentiles)
    };
    let mut services = serde_json::Map::new();
    for svc in ["plant", "controller", "logger"] {
        let st = i.mcap.stats.get(svc);
        let start = i.mcap.starts.get(svc);
        if st.is_none() && start.is_none() {
            services.insert(svc.into(), Value::Null);
            continue;
        }
        let a = start.map(|s| &s["a"]);
        // A missing or unreadable .hlog is null (unknown), never zeros.
        let jit = p(svc, "jitter").as_ref().map_or(Value::Null, pct_json);
        let exe = p(svc, "exec").as_ref().map_or(Value::Null, pct_json);
        services.insert(
            svc.into(),
            json!({
                "pid": start.and_then(|s| s["value"].as_f64()).map(|v| v as u64),
                "core": a.and_then(|a| a[0].as_u64()).filter(|c| *c != u64::MAX),
                "sched": a.map(|a| if a[1] == 1 { "fifo" } else { "other" }),
                "priority": a.and_then(|a| a[2].as_u64()),
                "mlocked": a.map(|a| a[3] == 1),
                "rt_refused": i.mcap.refused.get(svc).cloned().unwrap_or_default(),
                "ticks": st.map(|s| s["iterations"].clone()),
                "deadline_misses": st.map(|s| s["deadline_misses"].clone()),
                "overruns": st.map(|s| s["overruns"].clone()),
                "final_stats": st.map(|s| s["is_final"].clone()),
                "period_jitter_ns": jit,
                "exec_ns": exe,
                "events": i.mcap.events.get(svc),
                "cpu_s": st.and_then(|s| Some((s["cpu_user_ns"].as_u64()? + s["cpu_sys_ns"].as_u64()?) as f64 * 1e-9)),
                "max_rss_kib": st.map(|s| s["max_rss_kib"].clone()),
            }),
        );
    }
    let plant = i.mcap.stats.get("plant");
    let controller = i.mcap.stats.get("controller");
    let c = &i.cfg.plant;
    let (max_r, max_tilt, max_z) = match plant {
        Some(s) => (
            s["max_radial_m"].as_f64().unwrap_or(f64::NAN),
            s["max_tilt_rad"].as_f64().unwrap_or(f64::NAN),
            s["max_axial_m"].as_f64().unwrap_or(f64::NAN),
        ),
        None => (
            i.mcap.truth_max[0],
            i.mcap.truth_max[1],
            i.mcap.truth_max[2],
        ),
    };
    let count = |t: &str| i.mcap.counts.get(t).copied().unwrap_or(0);
    // Nothing simulated (the plant failed before its first tick): no verdict at all.
    let simulated = plant.is_some() || count(maglev_logger::topics::TRUTH) > 0;
    let non_finite = i.mcap.controller_events.contains_key("non_finite_state");
    // A plant that stopped without its final statistics died mid-run: a limit
    // exceeded is still NOT STABLE, but "within limits" cannot be claimed for a run
    // that did not finish.
    let plant_finished = plant.is_some_and(|s| s["is_final"] == Value::Bool(true));
    let incomplete = simulated && !plant_finished;
    // A plant that died: its last statistics are up to a second old; the recorded
    // truth may go further.
    let (max_r, max_tilt, max_z) = if incomplete {
        let w = maglev_plant::worst;
        (
            w(max_r, i.mcap.truth_max[0]),
            w(max_tilt, i.mcap.truth_max[1]),
            w(max_z, i.mcap.truth_max[2]),
        )
    } else {
        (max_r, max_tilt, max_z)
    };
    let within = max_r <= c.radial_limit_m
        && max_tilt <= c.tilt_limit_rad
        && max_z <= c.axial_limit_m
        && !non_finite;
    let stable = if simulated && (plant_finished || !within) {
        json!(within)
    } else {
        Value::Null
    };
    let published = |s: Option<&Value>, k: &str| s.and_then(|s| s[k].as_u64());
    let every = i.cfg.logger.truth_every.max(1);
    let lost_sensor = published(plant, "published")
        .map(|p| p.saturating_sub(count(maglev_logger::topics::SENSOR)));
    let lost_truth = published(plant, "published_aux")
        .map(|p| (p / every).saturating_sub(count(maglev_logger::topics::TRUTH)));
    let lost_command = published(controller, "published")
        .map(|p| p.saturating_sub(count(maglev_logger::topics::COMMAND)));
    let lost_total = lost_sensor.unwrap_or(0) + lost_truth.unwrap_or(0) + lost_command.unwrap_or(0);
    let digest = plant
        .and_then(|s| s["digest"].as_str())
        .filter(|d| !d.is_empty());
    let sim_s = plant
        .and_then(|s| s["sim_time_ns"].as_u64())
        .map(|n| n as f64 * 1e-9);
    let wall_s = match (
        plant.and_then(|s| s["publish_time_ns"].as_u64()),
        i.mcap
            .starts
            .get("plant")
            .and_then(|s| s["publish_time_ns"].as_u64()),
    ) {
        (Some(end), Some(start)) if end > start => Some((end - start) as f64 * 1e-9),
        _ => None,
    };
    let pj = |svc: &str, n: &str| p(svc, n).as_ref().map_or(Value::Null, pct_json);
    let latency = pj("plant", "latency");
    let response = pj("plant", "response");
    let hop = pj("plant", "hop");
    let compute = pj("controller", "exec");
    let bound = i.mcap.controller_events.get("controller_bound");
    let lost = i.mcap.controller_events.get("controller_lost");
    let controller_info = json!({
        "bound": bound.is_some(),
        "pid": bound.and_then(|b| b["value"].as_f64()).map(|v| v as u64),
        "runner": bound
            .and_then(|b| b["a"][0].as_u64())
            .and_then(|r| u32::try_from(r).ok())
            .map(maglev_types::runner::name),
        "contract_version": bound.and_then(|b| b["a"][1].as_u64()),
        "lost_at_tick": lost.and_then(|l| l["tick"].as_u64()),
        "placement": i.launcher["controller_placement"],
    });
    let field = |k: &str| plant.and_then(|s| s[k].as_u64());
    let commands = json!({
        "rejected": field("rejected_commands"),
        "invalid": field("invalid_commands"),
        "clamped": field("clamped_commands"),
        "future_tick": field("future_tick_commands"),
    });
    json!({
        "source": "run.mcap + *.hlog",
        "non_finite_at_tick": i.mcap.controller_events.get("non_finite_state").and_then(|e| e["tick"].as_u64()),
        "incomplete": if incomplete {
            json!(format!(
                "the plant stopped without its final statistics (it died or was killed); the recording ends at tick {}",
                i.mcap.last_truth_tick.or_else(|| plant.and_then(|s| s["tick"].as_u64())).unwrap_or(0)
            ))
        } else {
            Value::Null
        },
        "controller": controller_info,
        "commands": commands,
        "early_failure": i.launcher["early_failure"],
        "machine": machine(),
        "mode": i.cfg.run.mode.as_str(),
        "namespace": i.cfg.run.namespace,
        "seed": i.cfg.run.seed,
        "ticks_requested": i.cfg.run.ticks,
        "interrupted": i.launcher["interrupted"],
        "services": services,
        "closed_loop": {
            "sensor_to_command_ns": latency,
            "frame_to_command_publish_ns": response,
            "command_hop_ns": hop,
            "controller_compute_ns": compute,
        },
        "stable": stable,
        "max_radial_displacement_m": max_r,
        "max_tilt_rad": max_tilt,
        "max_axial_displacement_m": max_z,
        "limits": {"radial_m": c.radial_limit_m, "tilt_rad": c.tilt_limit_rad, "axial_m": c.axial_limit_m},
        "stale_ticks": plant.map(|s| s["stale_ticks"].clone()),
        "safe_state_ticks": plant.map(|s| s["safe_state_ticks"].clone()),
        "safe_state_after_ticks": i.cfg.run.safe_state_after_ticks,
        "lost_samples": lost_total,
        "lost_by_stream": {"sensor": lost_sensor, "command": lost_command, "truth": lost_truth},
        "truth_every": every,
        "mcap_messages": i.mcap.counts,
        "mcap_truncated": i.mcap.truncated,
        "digest": if i.cfg.run.mode == Mode::Lockstep { json!(digest) } else { Value::Null },
        "trajectory_digest": digest,
        "simulated_s": sim_s,
        "wall_s": wall_s,
        "sim_s_per_wall_s": match (sim_s, wall_s) { (Some(s), Some(w)) if w > 0.0 => json!(s / w), _ => Value::Null },
        "exit": i.launcher["exit"],
        "dead_nodes_cleaned": i.launcher["dead_nodes_cleaned"],
    })
}

fn us(v: &Value) -> String {
    v.as_u64()
        .map_or("–".to_string(), |n| format!("{:.1}", n as f64 / 1000.0))
}

fn build_md(i: &Inputs, r: &Value, figures: &[PathBuf]) -> String {
    let mut m = String::new();
    let _ = writeln!(m, "# maglev-rt run report\n");
    let _ = writeln!(m, "| | |\n| --- | --- |");
    let _ = writeln!(m, "| machine | {} |", r["machine"].as_str().unwrap_or("?"));
    let _ = writeln!(m, "| mode | {} |", r["mode"].as_str().unwrap_or("?"));
    let _ = writeln!(
        m,
        "| simulated | {:.3} s ({} ticks requested) |",
        r["simulated_s"].as_f64().unwrap_or(0.0),
        r["ticks_requested"]
    );
    let _ = writeln!(m, "| wall | {:.3} s |", r["wall_s"].as_f64().unwrap_or(0.0));
    let _ = writeln!(m, "| seed | {} |", r["seed"]);
    let _ = writeln!(
        m,
        "| namespace | `{}` |",
        r["namespace"].as_str().unwrap_or("?")
    );
    let _ = writeln!(
        m,
        "| control rate | {} Hz, plant internal {} Hz |",
        i.cfg.plant.control_rate_hz,
        i.cfg.plant.internal_rate_hz()
    );
    let _ = writeln!(
        m,
        "| disturbance | ±{} N, ±{} N·m |",
        i.cfg.plant.disturbance.force_amplitude_n, i.cfg.plant.disturbance.torque_amplitude_nm
    );
    let _ = writeln!(m, "| truth recorded | every {} tick(s) |", r["truth_every"]);
    if r["interrupted"] == Value::Bool(true) {
        let _ = writeln!(
            m,
            "| **interrupted** | stopped by SIGINT/SIGTERM before the end |"
        );
    }
    if r["mcap_truncated"] == Value::Bool(true) {
        let _ = writeln!(
            m,
            "| **MCAP truncated** | the logger did not finish its file; read up to its last complete chunk |"
        );
    }
    let _ = writeln!(m, "\n## Real-time grants\n");
    let _ = writeln!(
        m,
        "| service | pid | core | sched | priority | mlocked | refused |\n| --- | --- | --- | --- | --- | --- | --- |"
    );
    for svc in ["plant", "controller", "logger"] {
        let s = &r["services"][svc];
        if s.is_null() {
            let _ = writeln!(m, "| {svc} | – | – | – | – | – | no data |");
            continue;
        }
        let refused = s["rt_refused"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|x| x.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_default();
        let _ = writeln!(
            m,
            "| {svc} | {} | {} | {} | {} | {} | {} |",
            s["pid"],
            s["core"],
            s["sched"].as_str().unwrap_or("?"),
            s["priority"],
            s["mlocked"],
            if refused.is_empty() {
                "none".into()
            } else {
                refused
            }
        );
    }
    let _ = writeln!(m, "\n## Resources\n");
    let _ = writeln!(
        m,
        "| service | CPU time | CPU share of the run | peak RSS |\n| --- | --- | --- | --- |"
    );
    let wall = r["wall_s"].as_f64().unwrap_or(0.0);
    for svc in ["plant", "controller", "logger"] {
        let s = &r["services"][svc];
        if let Some(cpu) = s["cpu_s"].as_f64() {
            let share = if wall > 0.0 {
                format!("{:.1} %", 100.0 * cpu / wall)
            } else {
                "–".into()
            };
            let _ = writeln!(
                m,
                "| {svc} | {cpu:.2} s | {share} | {} MiB |",
                s["max_rss_kib"]
                    .as_u64()
                    .map_or("–".into(), |k| format!("{:.1}", k as f64 / 1024.0))
            );
        }
    }
    let _ = writeln!(m, "\n## Stability\n");
    let l = &r["limits"];
    let _ = writeln!(
        m,
        "**{}**: max radial displacement {:.3e} m (limit {}), max tilt {:.3e} rad (limit {}), max |z| {:.3e} m (limit {}); stale ticks {}, safe-state ticks {}.",
        match r["stable"].as_bool() {
            Some(true) => "Stable",
            Some(false) => "NOT stable",
            None if r["incomplete"].is_string() => "No verdict (the plant died before the end)",
            None => "Not simulated (the plant did not run)",
        },
        r["max_radial_displacement_m"].as_f64().unwrap_or(f64::NAN),
        l["radial_m"],
        r["max_tilt_rad"].as_f64().unwrap_or(f64::NAN),
        l["tilt_rad"],
        r["max_axial_displacement_m"].as_f64().unwrap_or(f64::NAN),
        l["axial_m"],
        r["stale_ticks"],
        r["safe_state_ticks"]
    );
    let _ = writeln!(m, "\n## Controller and commands\n");
    if let Some(f) = r["early_failure"].as_str() {
        let _ = writeln!(
            m,
            "**The run failed before it started**: {}\n",
            f.replace('\n', " / ")
        );
    }
    let c = &r["controller"];
    if c["bound"] == Value::Bool(true) {
        let _ = writeln!(
            m,
            "Bound controller: pid {}, runner {}, contract v{}.",
            c["pid"],
            c["runner"].as_str().unwrap_or("?"),
            c["contract_version"]
        );
    } else {
        let _ = writeln!(m, "No controller was bound.");
    }
    if let Some(t) = c["lost_at_tick"].as_u64() {
        let _ = writeln!(
            m,
            "\n**controller lost** at tick {t}: its command publisher disappeared (it exited or crashed); the plant ran on in its safe state."
        );
    }
    if let Some(p) = c["placement"].as_object() {
        let _ = writeln!(
            m,
            "\nThe launcher started the controller program on CPUs {}, {} priority {}.",
            p.get("cpus").map_or("?".to_string(), |v| v.to_string()),
            p.get("sched").and_then(Value::as_str).unwrap_or("?"),
            p.get("priority").map_or("?".to_string(), |v| v.to_string()),
        );
    }
    let k = &r["commands"];
    let _ = writeln!(
        m,
        "\n| commands | count |\n| --- | --- |\n| rejected: not from the bound controller | {} |\n| rejected: non-finite value (handled as missed) | {} |\n| clamped to the thermal limit | {} |\n| for a tick not yet published (ignored) | {} |",
        k["rejected"], k["invalid"], k["clamped"], k["future_tick"]
    );
    let _ = writeln!(m, "\n## Latency and jitter (µs)\n");
    let _ = writeln!(
        m,
        "| quantity | count | p50 | p90 | p99 | p99.9 | p99.99 | max |\n| --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let mut row = |name: &str, v: &Value| {
        let _ = writeln!(
            m,
            "| {name} | {} | {} | {} | {} | {} | {} | {} |",
            v["count"],
            us(&v["p50"]),
            us(&v["p90"]),
            us(&v["p99"]),
            us(&v["p999"]),
            us(&v["p9999"]),
            us(&v["max"])
        );
    };
    for svc in ["plant", "controller", "logger"] {
        let s = &r["services"][svc];
        if !s.is_null() {
            row(&format!("{svc} period jitter"), &s["period_jitter_ns"]);
            row(&format!("{svc} execution time"), &s["exec_ns"]);
        }
    }
    let cl = &r["closed_loop"];
    row(
        "round trip: frame publish → command publish (command's stamp)",
        &cl["frame_to_command_publish_ns"],
    );
    row("of which controller compute", &cl["controller_compute_ns"]);
    row(
        "hop back: command publish → plant sees it (plant polling)",
        &cl["command_hop_ns"],
    );
    row(
        "frame publish → plant applies (after its own integration)",
        &cl["sensor_to_command_ns"],
    );
    let _ = writeln!(
        m,
        "\nDeadline misses: plant {}, controller {}. (Plant: the command answering tick k had not arrived by tick k+1; controller: answered later than one period after the frame was published. Controller \"jitter\" is frame publish to frame received.)",
        r["services"]["plant"]["deadline_misses"], r["services"]["controller"]["deadline_misses"]
    );
    let _ = writeln!(m, "\n## Lost samples\n");
    let lb = &r["lost_by_stream"];
    if lb.is_null() {
        let _ = writeln!(m, "Nothing was recorded (no logger ran): losses unknown.");
    } else {
        lost_table(&mut m, r, lb);
    }
    let _ = writeln!(m, "\n## Events\n");

    for svc in ["plant", "controller", "logger"] {
        if let Some(ev) = r["services"][svc]["events"].as_object() {
            let list: Vec<String> = ev.iter().map(|(k, v)| format!("{k} × {v}")).collect();
            let _ = writeln!(m, "- {svc}: {}", list.join(", "));
        }
    }
    if let Some(d) = r["trajectory_digest"].as_str() {
        let _ = writeln!(
            m,
            "\nTrajectory digest (SHA-256 of every truth sample{}): `{d}`",
            if r["mode"] == "lockstep" {
                ", reproducible in lockstep"
            } else {
                "; realtime runs are not reproducible"
            }
        );
    }
    let _ = writeln!(m, "\n## Figures\n");
    for f in figures {
        if let Some(name) = f.file_name().and_then(|n| n.to_str()) {
            let _ = writeln!(m, "![{name}]({name})\n");
        }
    }
    let _ = writeln!(
        m,
        "Raw data: `run.mcap` (open in Foxglove), `*.hlog` (HdrHistogram interval logs, ns), `*.hgrm` (percentile distributions, µs), `config.toml`."
    );
    m
}

fn lost_table(m: &mut String, r: &Value, lb: &Value) {
    let _ = writeln!(m, "| stream | recorded | lost |\n| --- | --- | --- |");
    for (s, t) in [
        ("sensor", maglev_logger::topics::SENSOR),
        ("command", maglev_logger::topics::COMMAND),
        ("truth", maglev_logger::topics::TRUTH),
    ] {
        let _ = writeln!(m, "| {s} | {} | {} |", r["mcap_messages"][t], lb[s]);
    }
    let _ = writeln!(
        m,
        "\nTotal lost: **{}** (published by the producer minus recorded; truth counted against every {} tick(s)).",
        r["lost_samples"], r["truth_every"]
    );
}

fn figures(dir: &Path, i: &Inputs, r: &Value) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let title_tail = format!(
        "{} mode, {:.1} s — {}",
        r["mode"].as_str().unwrap_or("?"),
        r["simulated_s"].as_f64().unwrap_or(0.0),
        r["machine"].as_str().unwrap_or("?")
    );
    if !i.mcap.pose.is_empty() {
        let line = |label: &str, k: usize| Line {
            label: label.into(),
            points: i.mcap.pose.iter().map(|(t, p)| (*t, p[k])).collect(),
        };
        let c = &i.cfg.plant;
        let path = dir.join("pose.png");
        time_plot(
            &path,
            &format!("rotor pose — {title_tail}"),
            &[
                Panel {
                    y_label: "radial position [m]".into(),
                    lines: vec![line("x", 0), line("y", 1)],
                    limit: Some((c.radial_limit_m, "d_max".into())),
                    show_limit_range: true,
                },
                Panel {
                    y_label: "axial position z [m]".into(),
                    lines: vec![line("z", 2)],
                    limit: Some((c.axial_limit_m, "axial limit".into())),
                    show_limit_range: false,
                },
                Panel {
                    y_label: "tilt [rad]".into(),
                    lines: vec![line("θx", 3), line("θy", 4)],
                    limit: Some((c.tilt_limit_rad, "θ_max".into())),
                    show_limit_range: true,
                },
            ],
        )?;
        out.push(path);
    }
    for svc in ["plant", "controller", "logger"] {
        let mut series = Vec::new();
        for (n, label) in [
            ("jitter", "period jitter"),
            ("exec", "execution time"),
            ("latency", "sensor → command seen by the plant"),
            ("response", "frame → command publish"),
            ("hop", "command hop back"),
        ] {
            if let Some(h) = i.hists.get(&(svc.to_string(), n.to_string())) {
                let pts: Vec<(f64, f64)> = h
                    .iter_quantiles(5)
                    .filter(|v| v.quantile_iterated_to() < 1.0)
                    .map(|v| {
                        (
                            1.0 / (1.0 - v.quantile_iterated_to()),
                            (v.value_iterated_to().max(1)) as f64 / 1000.0,
                        )
                    })
                    .collect();
                if !pts.is_empty() {
                    series.push(Line {
                        label: format!("{label} (max {:.1} µs)", h.max() as f64 / 1000.0),
                        points: pts,
                    });
                }
            }
        }
        if !series.is_empty() {
            let path = dir.join(format!("{svc}-latency.png"));
            percentile_plot(
                &path,
                &format!("{svc}: latency percentiles — {title_tail}"),
                &series,
            )?;
            out.push(path);
        }
    }
    Ok(out)
}

/// Rebuilds `report.json`, `report.md` and the figures of the run in `dir`; returns
/// the report.
///
/// A `run.mcap` that yields no message at all is refused ("not a readable MCAP").
/// A truncated one is reported as partial; unless `force`, it never replaces a
/// `report.json` that was built from the complete recording.
pub fn write_all(dir: &Path, force: bool) -> Result<Value> {
    let inputs = load(dir, true)?;
    let mcap = dir.join("run.mcap");
    if inputs.mcap.counts.is_empty() {
        anyhow::bail!(
            "{} is not a readable MCAP recording ({}); report.json is left as it is",
            mcap.display(),
            inputs.mcap.stop_reason.as_deref().unwrap_or("no messages")
        );
    }
    let saved = dir.join("report.json");
    if inputs.mcap.truncated && !force {
        let built_from_complete = std::fs::read_to_string(&saved)
            .ok()
            .and_then(|t| serde_json::from_str::<Value>(&t).ok())
            .is_some_and(|r| r["mcap_truncated"] == Value::Bool(false));
        if built_from_complete {
            let n: u64 = inputs.mcap.counts.values().sum();
            anyhow::bail!(
                "{} is truncated (readable up to its last complete chunk: {n} messages; {}), but {} was built from the complete recording: pass --force to replace it with a report of the partial file",
                mcap.display(),
                inputs.mcap.stop_reason.as_deref().unwrap_or("no footer"),
                saved.display()
            );
        }
    }
    let report = build_json(&inputs);
    let figs = figures(dir, &inputs, &report)?;
    std::fs::write(
        dir.join("report.json"),
        serde_json::to_string_pretty(&report)? + "\n",
    )?;
    std::fs::write(dir.join("report.md"), build_md(&inputs, &report, &figs))?;
    Ok(report)
}

/// Writes `report.json`, `report.md` and the latency figures of a run that has no
/// recording (`maglev run --no-logger`, or a logger that failed), from `report`,
/// which the launcher built from the services' own stats files, completed with the
/// percentiles of the `.hlog` files; returns the completed report.
pub fn write_without_recording(dir: &Path, report: &Value) -> Result<Value> {
    let inputs = load(dir, false)?;
    // The stats files carry only p50/p99/p99.9/max: take every percentile and the
    // count from the interval logs where they exist.
    let mut r = report.clone();
    for svc in ["plant", "controller", "logger"] {
        for (n, key) in [("jitter", "period_jitter_ns"), ("exec", "exec_ns")] {
            if let (Some(h), Some(s)) = (
                inputs.hists.get(&(svc.to_string(), n.to_string())),
                r["services"][svc].as_object_mut(),
            ) {
                s.insert(key.into(), pct_json(&percentiles(h)));
            }
        }
    }
    let report = &r;
    let figs = figures(dir, &inputs, report)?;
    let md = build_md(&inputs, report, &figs);
    let note = format!(
        "> No recording: {}. Figures from the `.hlog` files only; no pose plot.\n\n",
        report["source"].as_str().unwrap_or("no run.mcap")
    );
    // The note goes right after the title line.
    let md = match md.split_once('\n') {
        Some((title, rest)) => format!("{title}\n\n{note}{}", rest.trim_start_matches('\n')),
        None => format!("{note}{md}"),
    };
    std::fs::write(dir.join("report.md"), md)?;
    std::fs::write(
        dir.join("report.json"),
        serde_json::to_string_pretty(&r)? + "\n",
    )?;
    Ok(r)
}
