//! The figures of one case, from its every-tick trajectory: the same for every
//! controller, whatever runs it, and computed by the code `maglev simulate` uses
//! (`maglev_sim::metrics::step_figures`; the MB motor's
//! `maglev_sim::scenario::mb::run_with`).

use std::collections::BTreeMap;

use maglev_sim::closed_loop::RunOutcome;
use maglev_sim::metrics::step_figures;
use maglev_sim::scenario::Analysis;
use maglev_sim::scenario::mb::{MbAnalysisMetrics, MbMetrics};

use super::suite::{Case, CaseKind};

/// Which way a figure is better.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Better {
    /// Smaller is better (an overshoot, a displacement, a loss).
    Lower,
    /// Larger is better (a damping ratio).
    Higher,
    /// Neither: a property, not a score (a natural frequency).
    Neither,
}

/// What a figure is, for the scorecard: its key in `figures`, a label, the unit it
/// is shown in and the factor from its SI value to that unit.
#[derive(Debug, Clone, Copy)]
pub struct FigureKind {
    /// Key in a case record's `figures` (SI units, named in the key).
    pub key: &'static str,
    /// Shown in the scorecard.
    pub label: &'static str,
    /// The unit shown.
    pub unit: &'static str,
    /// Shown value = SI value × scale.
    pub scale: f64,
    /// Which way it is better.
    pub better: Better,
}

/// Every figure a case can have, in the scorecard's order.
pub const FIGURES: [FigureKind; 13] = [
    FigureKind {
        key: "overshoot_pct",
        label: "overshoot (first reference step)",
        unit: "%",
        scale: 1.0,
        better: Better::Lower,
    },
    FigureKind {
        key: "rise_time_s",
        label: "rise time 10-90 %",
        unit: "ms",
        scale: 1e3,
        better: Better::Lower,
    },
    FigureKind {
        key: "settling_time_s",
        label: "settling time ±2 %",
        unit: "ms",
        scale: 1e3,
        better: Better::Lower,
    },
    FigureKind {
        key: "cross_axis_peak_rad",
        label: "cross-axis tilt peak",
        unit: "µrad",
        scale: 1e6,
        better: Better::Lower,
    },
    FigureKind {
        key: "max_radial_displacement_m",
        label: "max radial displacement",
        unit: "µm",
        scale: 1e6,
        better: Better::Lower,
    },
    FigureKind {
        key: "max_axial_displacement_m",
        label: "max axial displacement",
        unit: "µm",
        scale: 1e6,
        better: Better::Lower,
    },
    FigureKind {
        key: "max_tilt_rad",
        label: "max tilt",
        unit: "mrad",
        scale: 1e3,
        better: Better::Lower,
    },
    FigureKind {
        key: "mean_loss_a2",
        label: "mean loss Σ ΔI²",
        unit: "A²",
        scale: 1.0,
        better: Better::Lower,
    },
    FigureKind {
        key: "damping_ratio",
        label: "damping ratio ζ (log decrement of x at the upper bearing plane, 4 cycles after the pulse)",
        unit: "1",
        scale: 1.0,
        better: Better::Higher,
    },
    FigureKind {
        key: "natural_frequency_hz",
        label: "natural frequency (the same decay)",
        unit: "Hz",
        scale: 1.0,
        better: Better::Neither,
    },
    FigureKind {
        key: "max_runout_m",
        label: "max run-out",
        unit: "µm",
        scale: 1e6,
        better: Better::Lower,
    },
    FigureKind {
        key: "peak_runout_m",
        label: "peak run-out through the critical speed",
        unit: "µm",
        scale: 1e6,
        better: Better::Lower,
    },
    FigureKind {
        key: "critical_speed_rpm",
        label: "critical speed",
        unit: "rpm",
        scale: 1.0,
        better: Better::Neither,
    },
];

/// The figures of `case` run as `r`: the maxima and the mean loss always; the step
/// figures of the first reference step (its axis, from the reference before it
/// to the final reference) when the reference steps; the cross-axis peak when the
/// scenario's analysis is `cross-axis`. `None`: not reached (a rise or a settling
/// that did not happen before the end).
pub fn figures(case: &Case, r: &RunOutcome) -> BTreeMap<String, Option<f64>> {
    let CaseKind::Cone { scenario, run } = &case.kind else {
        return BTreeMap::new();
    };
    let mut f = BTreeMap::new();
    let mut put = |k: &str, v: Option<f64>| {
        f.insert(k.to_string(), v);
    };
    put(
        "max_radial_displacement_m",
        Some(r.max_radial_displacement_m),
    );
    put("max_axial_displacement_m", Some(r.max_axial_displacement_m));
    put("max_tilt_rad", Some(r.max_tilt_rad));
    let mean = r.loss.iter().sum::<f64>() / r.loss.len().max(1) as f64;
    put("mean_loss_a2", Some(mean));
    let reference = &run.controller.reference;
    if let Some(step) = reference.steps.first() {
        let idx = step.axis.index();
        let from = reference.at(step.at_s - 1e-12)[idx];
        let to = reference.at(f64::INFINITY)[idx];
        let series: Vec<f64> = r.pose.iter().map(|p| p[idx]).collect();
        let s = step_figures(&series, r.period_s, step.at_s, from, to);
        put("overshoot_pct", Some(s.overshoot_pct));
        put("rise_time_s", s.rise_time_s);
        put("settling_time_s", s.settling_time_s);
    }
    if let Analysis::CrossAxis { axis, .. } = &scenario.analysis {
        let idx = axis.index();
        let peak = r.pose.iter().map(|p| p[idx].abs()).fold(0.0, f64::max);
        put("cross_axis_peak_rad", Some(peak));
    }
    f
}

/// The figures of an MB motor case: the largest radial displacement, and the
/// impulse's damping ratio, natural frequency and run-out, or the run-up's
/// critical speed and run-outs (`None`: the log decrement found too few cycles).
pub fn mb_figures(m: &MbMetrics) -> BTreeMap<String, Option<f64>> {
    let finite = |v: f64| v.is_finite().then_some(v);
    let mut f = BTreeMap::new();
    f.insert(
        "max_radial_displacement_m".to_string(),
        Some(m.max_radial_displacement_m),
    );
    match &m.analysis {
        MbAnalysisMetrics::Impulse {
            max_runout_m,
            natural_frequency_hz,
            damping_ratio,
            ..
        } => {
            f.insert("max_runout_m".into(), Some(*max_runout_m));
            f.insert("natural_frequency_hz".into(), finite(*natural_frequency_hz));
            f.insert("damping_ratio".into(), finite(*damping_ratio));
        }
        MbAnalysisMetrics::Runup {
            critical_speed_rpm,
            peak_runout_m,
            max_runout_m,
            ..
        } => {
            f.insert("critical_speed_rpm".into(), finite(*critical_speed_rpm));
            f.insert("peak_runout_m".into(), Some(*peak_runout_m));
            f.insert("max_runout_m".into(), Some(*max_runout_m));
        }
    }
    f
}
