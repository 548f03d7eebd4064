//! Scenario metrics: limits, step-response figures, cross-axis ratios, allocation
//! losses. All computed from the full-rate (every tick) series of each run.

use std::collections::BTreeMap;

use maglev_controller::Axis;
use serde::Serialize;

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

/// One run of a scenario (`metrics.json` `runs[]`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunMetrics {
    /// The run (variant) name.
    pub name: String,
    /// Control ticks run.
    pub ticks: u64,
    /// Simulated time, s.
    pub simulated_s: f64,
    /// Largest radial displacement of the CM, m.
    pub max_radial_displacement_m: f64,
    /// Largest tilt, rad.
    pub max_tilt_rad: f64,
    /// Largest axial displacement, m.
    pub max_axial_displacement_m: f64,
    /// Whether the rotor stayed within every limit.
    pub within_limits: bool,
    /// SHA-256 of the run's truth, lower-case hex.
    pub digest: String,
    /// Wall time, s.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub sim_s_per_wall_s: f64,
}

impl RunMetrics {
    fn of(r: &RunOutcome) -> Self {
        RunMetrics {
            name: r.name.clone(),
            ticks: r.ticks,
            simulated_s: r.ticks as f64 * r.period_s,
            max_radial_displacement_m: r.max_radial_displacement_m,
            max_tilt_rad: r.max_tilt_rad,
            max_axial_displacement_m: r.max_axial_displacement_m,
            within_limits: r.within_limits,
            digest: r.digest.clone(),
            wall_s: r.wall_s,
            sim_s_per_wall_s: r.realtime_factor(),
        }
    }
}

/// The plant's limits (`metrics.json` `limits`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Limits {
    /// Radial, m.
    pub radial_m: f64,
    /// Tilt, rad.
    pub tilt_rad: f64,
    /// Axial, m.
    pub axial_m: f64,
}

/// Step-response figures of a step scenario's first run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepMetrics {
    /// Step size, m or rad.
    pub step_size: f64,
    /// Peak beyond the final reference, % of the step.
    pub overshoot_pct: f64,
    /// 10 %→90 % rise time, s (`null` if 90 % is never reached).
    pub rise_time_s: Option<f64>,
    /// 2 % settling time, s (`null` if it does not settle).
    pub settling_time_s: Option<f64>,
}

/// Losses of the pseudo-inverse against the basic allocation, tick by tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AllocationMetrics {
    /// Mean Σ ΔI² of the pseudo-inverse, W/Ω.
    pub loss_pinv_mean_w_per_ohm: f64,
    /// Mean Σ ΔI² of the basic solution, W/Ω.
    pub loss_basic_mean_w_per_ohm: f64,
    /// The pseudo-inverse's loss is lower at every compared tick (ties at zero
    /// demand aside).
    pub pinv_lower_every_sample: bool,
    /// Ticks where both losses are exactly zero.
    pub zero_demand_samples: usize,
    /// Ticks where the pseudo-inverse's loss is lower.
    pub pinv_lower_samples: usize,
    /// Ticks compared.
    pub compared_samples: usize,
    /// Largest ratio of the two losses.
    pub max_loss_ratio_pinv_over_basic: f64,
}

/// What the scenario's `[analysis]` adds to its metrics.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum AnalysisMetrics {
    /// `step`.
    Step(StepMetrics),
    /// `cross-axis`: per pair, `cross_axis_peak_off_<label>_rad`,
    /// `cross_axis_peak_on_<label>_rad` and `cross_axis_ratio_<label>`.
    CrossAxis(BTreeMap<String, f64>),
    /// `allocation`.
    Allocation(AllocationMetrics),
}

/// A scenario's metrics (`metrics.json`, `maglev simulate --json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioMetrics {
    /// The scenario's name.
    pub scenario: String,
    /// The seed of every random source.
    pub seed: u64,
    /// The scenario's duration, s.
    pub duration_s: f64,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
    /// RK4 rate, Hz.
    pub internal_rate_hz: f64,
    /// The plant's limits.
    pub limits: Limits,
    /// Largest radial displacement over every run, m.
    pub max_radial_displacement_m: f64,
    /// Largest tilt over every run, rad.
    pub max_tilt_rad: f64,
    /// Largest axial displacement over every run, m.
    pub max_axial_displacement_m: f64,
    /// Every run stayed within the limits.
    pub within_limits: bool,
    /// The analysis' figures (none for `limits`).
    #[serde(flatten)]
    pub analysis: Option<AnalysisMetrics>,
    /// Wall time of every run, s.
    pub wall_s: f64,
    /// Simulated seconds per wall second over every run.
    pub sim_s_per_wall_s: f64,
    /// Each run.
    pub runs: Vec<RunMetrics>,
}

/// Index of `name` in `runs`.
fn find<'a>(runs: &'a [RunOutcome], name: &str) -> Option<&'a RunOutcome> {
    runs.iter().find(|r| r.name == name)
}

/// The metrics of a scenario's runs.
pub fn scenario_metrics(s: &Scenario, seed: u64, runs: &[RunOutcome]) -> ScenarioMetrics {
    let first = &s.runs[0].plant;
    let max = |f: fn(&RunOutcome) -> f64| runs.iter().map(f).fold(0.0, f64::max);
    let wall: f64 = runs.iter().map(|r| r.wall_s).sum();
    let sim: f64 = runs.iter().map(|r| r.ticks as f64 * r.period_s).sum();
    ScenarioMetrics {
        scenario: s.name.clone(),
        seed,
        duration_s: s.duration_s,
        control_rate_hz: first.control_rate_hz,
        internal_rate_hz: first.internal_rate_hz(),
        limits: Limits {
            radial_m: first.radial_limit_m,
            tilt_rad: first.tilt_limit_rad,
            axial_m: first.axial_limit_m,
        },
        max_radial_displacement_m: max(|r| r.max_radial_displacement_m),
        max_tilt_rad: max(|r| r.max_tilt_rad),
        max_axial_displacement_m: max(|r| r.max_axial_displacement_m),
        within_limits: runs.iter().all(|r| r.within_limits),
        analysis: analysis(s, runs),
        wall_s: wall,
        sim_s_per_wall_s: sim / wall.max(1e-12),
        runs: runs.iter().map(RunMetrics::of).collect(),
    }
}

/// The `[analysis]` figures of `runs`.
fn analysis(s: &Scenario, runs: &[RunOutcome]) -> Option<AnalysisMetrics> {
    match &s.analysis {
        Analysis::Limits => None,
        Analysis::Step { axis } => step(s, runs, *axis).map(AnalysisMetrics::Step),
        Analysis::CrossAxis { axis, pairs } => {
            let idx = axis.index();
            let peak = |r: &RunOutcome| r.pose.iter().map(|p| p[idx].abs()).fold(0.0, f64::max);
            let mut m = BTreeMap::new();
            for p in pairs {
                if let (Some(off), Some(on)) = (find(runs, &p.off), find(runs, &p.on)) {
                    let (a, b) = (peak(off), peak(on));
                    m.insert(format!("cross_axis_peak_off_{}_rad", p.label), a);
                    m.insert(format!("cross_axis_peak_on_{}_rad", p.label), b);
                    let ratio = if b > 0.0 { a / b } else { f64::INFINITY };
                    m.insert(format!("cross_axis_ratio_{}", p.label), ratio);
                }
            }
            Some(AnalysisMetrics::CrossAxis(m))
        }
        Analysis::Allocation { pinv, basic } => match (find(runs, pinv), find(runs, basic)) {
            (Some(p), Some(b)) => Some(AnalysisMetrics::Allocation(allocation(p, b))),
            _ => None,
        },
    }
}

/// The step figures of the first run that steps `axis`.
fn step(s: &Scenario, runs: &[RunOutcome], axis: Axis) -> Option<StepMetrics> {
    let idx = axis.index();
    s.runs.iter().zip(runs).find_map(|(spec, r)| {
        let reference = &spec.controller.reference;
        let step = reference.steps.iter().find(|st| st.axis == axis)?;
        let from = reference.at(step.at_s - 1e-12)[idx];
        let to = reference.at(f64::INFINITY)[idx];
        let series: Vec<f64> = r.pose.iter().map(|p| p[idx]).collect();
        let f = step_figures(&series, r.period_s, step.at_s, from, to);
        Some(StepMetrics {
            step_size: f.step,
            overshoot_pct: f.overshoot_pct,
            rise_time_s: f.rise_time_s,
            settling_time_s: f.settling_time_s,
        })
    })
}

/// The pseudo-inverse's losses `p` against the basic solution's `b`.
fn allocation(p: &RunOutcome, b: &RunOutcome) -> AllocationMetrics {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let n = p.loss.len().min(b.loss.len());
    let pairs = || p.loss[..n].iter().zip(&b.loss[..n]);
    // Where the lateral demand is exactly zero (the first tick of a centred start)
    // both losses are 0: no method can be lower; count those apart.
    let both_zero = pairs().filter(|(x, y)| **x == 0.0 && **y == 0.0).count();
    let lower = pairs().filter(|(x, y)| x < y).count();
    let max_ratio = pairs()
        .filter(|(_, y)| **y > 0.0)
        .map(|(x, y)| x / y)
        .fold(0.0, f64::max);
    AllocationMetrics {
        loss_pinv_mean_w_per_ohm: mean(&p.loss),
        loss_basic_mean_w_per_ohm: mean(&b.loss),
        pinv_lower_every_sample: n > both_zero && lower + both_zero == n,
        zero_demand_samples: both_zero,
        pinv_lower_samples: lower,
        compared_samples: n,
        max_loss_ratio_pinv_over_basic: max_ratio,
    }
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
