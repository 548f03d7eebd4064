//! The figures of one case, from its every-tick trajectory: the same for every
//! controller, whatever runs it. Lower is better for each.

use std::collections::BTreeMap;

use maglev_sim::closed_loop::RunOutcome;
use maglev_sim::metrics::step_figures;
use maglev_sim::scenario::Analysis;

use super::suite::Case;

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
}

/// Every figure a case can have, in the scorecard's order.
pub const FIGURES: [FigureKind; 8] = [
    FigureKind {
        key: "overshoot_pct",
        label: "overshoot (first reference step)",
        unit: "%",
        scale: 1.0,
    },
    FigureKind {
        key: "rise_time_s",
        label: "rise time 10-90 %",
        unit: "ms",
        scale: 1e3,
    },
    FigureKind {
        key: "settling_time_s",
        label: "settling time ±2 %",
        unit: "ms",
        scale: 1e3,
    },
    FigureKind {
        key: "cross_axis_peak_rad",
        label: "cross-axis tilt peak",
        unit: "µrad",
        scale: 1e6,
    },
    FigureKind {
        key: "max_radial_displacement_m",
        label: "max radial displacement",
        unit: "µm",
        scale: 1e6,
    },
    FigureKind {
        key: "max_axial_displacement_m",
        label: "max axial displacement",
        unit: "µm",
        scale: 1e6,
    },
    FigureKind {
        key: "max_tilt_rad",
        label: "max tilt",
        unit: "mrad",
        scale: 1e3,
    },
    FigureKind {
        key: "mean_loss_a2",
        label: "mean loss Σ ΔI²",
        unit: "A²",
        scale: 1.0,
    },
];

/// The figures of `case` run as `r`: the maxima and the mean loss always; the step
/// figures of the first reference step (its axis, from the reference before it
/// to the final reference) when the reference steps; the cross-axis peak when the
/// scenario's analysis is `cross-axis`. `None`: not reached (a rise or a settling
/// that did not happen before the end).
pub fn figures(case: &Case, r: &RunOutcome) -> BTreeMap<String, Option<f64>> {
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
    let reference = &case.run.controller.reference;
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
    if let Analysis::CrossAxis { axis, .. } = &case.scenario.analysis {
        let idx = axis.index();
        let peak = r.pose.iter().map(|p| p[idx].abs()).fold(0.0, f64::max);
        put("cross_axis_peak_rad", Some(peak));
    }
    f
}
