//! Scenario metrics: limits, step-response figures, cross-axis ratios, allocation
//! losses. All computed from the full-rate (every tick) series of each run.

use serde_json::{Map, Value, json};

use crate::closed_loop::RunOutcome;
use crate::scenario::{Analysis, Scenario};

/// Step-response figures on one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepFigures {
    /// Peak beyond the final reference, % of the step (0 if none).
    pub overshoot_pct: f64,
    /// 10 %→90 % rise time, s (`None` if 90 % is never reached).
    pub rise_time_s: Option<f64>,
    /// Time from the step until the response stays within ±2 % of the step around
    /// the final reference, s (`None` if it does not settle before the end).
    pub settling_time_s: Option<f64>,
    /// Step size, m or rad.
    pub step: f64,
}

/// Step figures of `series` (value at `(k+1)·period` for index `k`) for a step from
/// `from` to `to` at time `at_s`.
pub fn step_figures(series: &[f64], period: f64, at_s: f64, from: f64, to: f64) -> StepFigures {
    let a = to - from;
    let start = ((at_s / period).round() as usize).saturating_sub(1);
    let norm = |v: f64| (v - from) / a;
    let time = |k: usize| (k + 1) as f64 * period - at_s;
    let mut peak = f64::NEG_INFINITY;
    let mut t10 = None;
    let mut t90 = None;
    let mut last_outside = None;
    for (k, v) in series.iter().enumerate().skip(start) {
        let y = norm(*v);
        peak = peak.max(y);
        if t10.is_none() && y >= 0.1 {
            t10 = Some(time(k));
        }
        if t90.is_none() && y >= 0.9 {
            t90 = Some(time(k));
        }
        if (y - 1.0).abs() > 0.02 {
            last_outside = Some(k);
        }
    }
    let settling = match last_outside {
        None => Some(0.0),
        Some(k) if k + 1 < series.len() => Some(time(k + 1)),
        Some(_) => None,
    };
    StepFigures {
        overshoot_pct: ((peak - 1.0) * 100.0).max(0.0),
        rise_time_s: match (t10, t90) {
            (Some(a), Some(b)) => Some(b - a),
            _ => None,
        },
        settling_time_s: settling,
        step: a,
    }
}

fn run_json(r: &RunOutcome) -> Value {
    json!({
        "name": r.name,
        "ticks": r.ticks,
        "simulated_s": r.ticks as f64 * r.period_s,
        "max_radial_displacement_m": r.max_radial_displacement_m,
        "max_tilt_rad": r.max_tilt_rad,
        "max_axial_displacement_m": r.max_axial_displacement_m,
        "within_limits": r.within_limits,
        "digest": r.digest,
        "wall_s": r.wall_s,
        "sim_s_per_wall_s": r.realtime_factor(),
    })
}

/// Index of `name` in `runs`.
fn find<'a>(runs: &'a [RunOutcome], name: &str) -> Option<&'a RunOutcome> {
    runs.iter().find(|r| r.name == name)
}

/// The metrics document of a scenario's runs (the `--json` output).
pub fn scenario_metrics(s: &Scenario, seed: u64, runs: &[RunOutcome]) -> Value {
    let mut m = Map::new();
    m.insert("scenario".into(), json!(s.name));
    m.insert("seed".into(), json!(seed));
    m.insert("duration_s".into(), json!(s.duration_s));
    let first = &s.runs[0].plant;
    m.insert("control_rate_hz".into(), json!(first.control_rate_hz));
    m.insert("internal_rate_hz".into(), json!(first.internal_rate_hz()));
    m.insert(
        "limits".into(),
        json!({"radial_m": first.radial_limit_m, "tilt_rad": first.tilt_limit_rad,
               "axial_m": first.axial_limit_m}),
    );
    let max_r = runs
        .iter()
        .map(|r| r.max_radial_displacement_m)
        .fold(0.0, f64::max);
    let max_t = runs.iter().map(|r| r.max_tilt_rad).fold(0.0, f64::max);
    m.insert("max_radial_displacement_m".into(), json!(max_r));
    m.insert("max_tilt_rad".into(), json!(max_t));
    let max_z = runs
        .iter()
        .map(|r| r.max_axial_displacement_m)
        .fold(0.0, f64::max);
    m.insert("max_axial_displacement_m".into(), json!(max_z));
    m.insert(
        "within_limits".into(),
        json!(runs.iter().all(|r| r.within_limits)),
    );
    match &s.analysis {
        Analysis::Limits => {}
        Analysis::Step { axis } => {
            let idx = axis.index();
            let mut per_run = Vec::new();
            for (spec, r) in s.runs.iter().zip(runs) {
                let reference = &spec.controller.reference;
                let Some(step) = reference.steps.iter().find(|st| st.axis == *axis) else {
                    continue;
                };
                let from = reference.at(step.at_s - 1e-12)[idx];
                let to = reference.at(f64::INFINITY)[idx];
                let series: Vec<f64> = r.pose.iter().map(|p| p[idx]).collect();
                let f = step_figures(&series, r.period_s, step.at_s, from, to);
                per_run.push((r.name.clone(), f));
            }
            if let Some((_, f)) = per_run.first() {
                m.insert("step_size".into(), json!(f.step));
                m.insert("overshoot_pct".into(), json!(f.overshoot_pct));
                m.insert("rise_time_s".into(), json!(f.rise_time_s));
                m.insert("settling_time_s".into(), json!(f.settling_time_s));
            }
        }
        Analysis::CrossAxis { axis, pairs } => {
            let idx = axis.index();
            let peak = |r: &RunOutcome| r.pose.iter().map(|p| p[idx].abs()).fold(0.0, f64::max);
            for p in pairs {
                if let (Some(off), Some(on)) = (find(runs, &p.off), find(runs, &p.on)) {
                    let (a, b) = (peak(off), peak(on));
                    m.insert(format!("cross_axis_peak_off_{}_rad", p.label), json!(a));
                    m.insert(format!("cross_axis_peak_on_{}_rad", p.label), json!(b));
                    m.insert(
                        format!("cross_axis_ratio_{}", p.label),
                        json!(if b > 0.0 { a / b } else { f64::INFINITY }),
                    );
                }
            }
        }
        Analysis::Allocation { pinv, basic } => {
            if let (Some(p), Some(b)) = (find(runs, pinv), find(runs, basic)) {
                let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
                let n = p.loss.len().min(b.loss.len());
                // Where the lateral demand is exactly zero (the first tick of a centred
                // start) both losses are 0: no method can be lower; count those apart.
                let both_zero = p.loss[..n]
                    .iter()
                    .zip(&b.loss[..n])
                    .filter(|(x, y)| **x == 0.0 && **y == 0.0)
                    .count();
                let lower = p.loss[..n]
                    .iter()
                    .zip(&b.loss[..n])
                    .filter(|(x, y)| x < y)
                    .count();
                let max_ratio = p.loss[..n]
                    .iter()
                    .zip(&b.loss[..n])
                    .filter(|(_, y)| **y > 0.0)
                    .map(|(x, y)| x / y)
                    .fold(0.0, f64::max);
                m.insert("loss_pinv_mean_w_per_ohm".into(), json!(mean(&p.loss)));
                m.insert("loss_basic_mean_w_per_ohm".into(), json!(mean(&b.loss)));
                m.insert(
                    "pinv_lower_every_sample".into(),
                    json!(n > both_zero && lower + both_zero == n),
                );
                m.insert("zero_demand_samples".into(), json!(both_zero));
                m.insert("pinv_lower_samples".into(), json!(lower));
                m.insert("compared_samples".into(), json!(n));
                m.insert("max_loss_ratio_pinv_over_basic".into(), json!(max_ratio));
            }
        }
    }
    let wall: f64 = runs.iter().map(|r| r.wall_s).sum();
    let sim: f64 = runs.iter().map(|r| r.ticks as f64 * r.period_s).sum();
    m.insert("wall_s".into(), json!(wall));
    m.insert("sim_s_per_wall_s".into(), json!(sim / wall.max(1e-12)));
    m.insert(
        "runs".into(),
        Value::Array(runs.iter().map(run_json).collect()),
    );
    Value::Object(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_figures_of_a_known_response() {
        // Second-order-like: linear rise over 10 samples to 1.2, then back to 1.0.
        let mut s = vec![0.0; 10];
        s.extend((1..=10).map(|k| 0.12 * f64::from(k)));
        s.extend([1.1, 1.05, 1.0]);
        s.extend(vec![1.0; 20]);
        let f = step_figures(&s, 0.1, 1.0, 0.0, 1.0);
        assert!((f.overshoot_pct - 20.0).abs() < 1e-9);
        // y ≥ 0.1 first at k=10 (0.12), y ≥ 0.9 first at k=17 (0.96): 0.7 s
        assert!(
            (f.rise_time_s.unwrap_or(f64::NAN) - 0.7).abs() < 1e-9,
            "{f:?}"
        );
        // last outside ±2 % at k=21 (1.05): settled from k=22, t = 2.3 − 1.0
        assert!(
            (f.settling_time_s.unwrap_or(f64::NAN) - 1.3).abs() < 1e-9,
            "{f:?}"
        );
    }

    #[test]
    fn unsettled_response_reports_none() {
        let s: Vec<f64> = (0..50).map(|k| (f64::from(k) * 0.7).sin()).collect();
        let f = step_figures(&s, 0.01, 0.0, 0.0, 1.0);
        assert_eq!(f.settling_time_s, None);
    }
}
