//! Files a `simulate --out DIR` leaves behind: `metrics.json`, one CSV time series per
//! run and PNG figures in the spirit of the thesis's section 5.

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::plot::{Line, Panel, time_plot};
use maglev_sim::closed_loop::{CSV_HEADER, RunOutcome, Sample};
use maglev_sim::scenario::{Analysis, RunSpec, Scenario};

const POSE_NAMES: [&str; 5] = ["x", "y", "z", "θx", "θy"];
const POSE_UNITS: [&str; 5] = ["m", "m", "m", "rad", "rad"];
const WRENCH_NAMES: [&str; 5] = ["Fx", "Fy", "Fz", "τx", "τy"];
const WRENCH_UNITS: [&str; 5] = ["N", "N", "N", "N·m", "N·m"];

fn line(label: impl Into<String>, trace: &[Sample], f: impl Fn(&Sample) -> f64) -> Line {
    Line {
        label: label.into(),
        points: trace.iter().map(|s| (s.t, f(s))).collect(),
    }
}

fn limit_panel(y_label: &str, lines: Vec<Line>, limit: f64, name: &str) -> Panel {
    Panel {
        y_label: y_label.to_string(),
        lines,
        limit: Some((limit, name.to_string())),
        show_limit_range: true,
    }
}

fn plain_panel(y_label: &str, lines: Vec<Line>) -> Panel {
    Panel {
        y_label: y_label.to_string(),
        lines,
        limit: None,
        show_limit_range: false,
    }
}

/// Writes everything for a finished scenario into `dir` and returns the files written.
pub fn write_outputs(
    dir: &Path,
    s: &Scenario,
    seed: u64,
    runs: &[RunOutcome],
    metrics: &maglev_sim::metrics::ScenarioMetrics,
) -> Result<Vec<PathBuf>> {
    maglev_runtime::files::dir(dir)?;
    let mut files = Vec::new();
    let metrics_path = dir.join("metrics.json");
    maglev_runtime::files::write(&metrics_path, serde_json::to_string_pretty(metrics)? + "\n")?;
    files.push(metrics_path);
    for (spec, r) in s.runs.iter().zip(runs) {
        let csv = dir.join(format!("{}.csv", r.name));
        let mut text = String::with_capacity(64 + r.trace.len() * 400);
        text.push_str(CSV_HEADER);
        text.push('\n');
        for sample in &r.trace {
            sample.write_csv(&mut text);
        }
        maglev_runtime::files::write(&csv, text)?;
        files.push(csv);
        files.extend(run_figures(dir, s, seed, spec, r)?);
    }
    files.extend(analysis_figures(dir, s, seed, runs)?);
    Ok(files)
}

fn title(s: &Scenario, seed: u64, what: &str) -> String {
    format!("{} — {what} (seed {seed})", s.name)
}

fn run_figures(
    dir: &Path,
    s: &Scenario,
    seed: u64,
    spec: &RunSpec,
    r: &RunOutcome,
) -> Result<Vec<PathBuf>> {
    let dmax = spec.plant.radial_limit_m;
    let tmax = spec.plant.tilt_limit_rad;
    let tr = &r.trace;
    let mut files = Vec::new();
    let pose = dir.join(format!("{}-pose.png", r.name));
    time_plot(
        &pose,
        &title(s, seed, &format!("rotor pose, run {}", r.name)),
        &[
            limit_panel(
                "radial position [m]",
                vec![line("x", tr, |v| v.pose[0]), line("y", tr, |v| v.pose[1])],
                dmax,
                "d_max",
            ),
            plain_panel("axial position z [m]", vec![line("z", tr, |v| v.pose[2])]),
            limit_panel(
                "tilt [rad]",
                vec![line("θx", tr, |v| v.pose[3]), line("θy", tr, |v| v.pose[4])],
                tmax,
                "θ_max",
            ),
        ],
    )?;
    files.push(pose);
    let p = &spec.plant;
    if p.disturbance.force_amplitude_n > 0.0 || p.disturbance.torque_amplitude_nm > 0.0 {
        let path = dir.join(format!("{}-disturbance.png", r.name));
        time_plot(
            &path,
            &title(s, seed, "dynamic environment (cf. thesis Figs. 29-30)"),
            &[
                limit_panel(
                    "x position [m]",
                    vec![line("x", tr, |v| v.pose[0])],
                    dmax,
                    "d_max",
                ),
                plain_panel(
                    "external force [N]",
                    vec![line("Fx ext", tr, |v| v.disturbance[0])],
                ),
                limit_panel(
                    "tilt θx [rad]",
                    vec![line("θx", tr, |v| v.pose[3])],
                    tmax,
                    "θ_max",
                ),
                plain_panel(
                    "external torque [N·m]",
                    vec![line("τx ext", tr, |v| v.disturbance[3])],
                ),
            ],
        )?;
        files.push(path);
    }
    if p.sensor_noise.low_amplitude_m > 0.0 || p.sensor_noise.high_amplitude_m > 0.0 {
        let path = dir.join(format!("{}-sensor-noise.png", r.name));
        time_plot(
            &path,
            &title(s, seed, "position signal noise (cf. thesis Figs. 31-32)"),
            &[
                plain_panel(
                    "x sensor signal [m]",
                    vec![line("measured x", tr, |v| v.measured[0])],
                ),
                plain_panel("actual x [m]", vec![line("actual x", tr, |v| v.pose[0])]),
                plain_panel(
                    "θx signal [rad]",
                    vec![line("measured θx", tr, |v| v.measured[3])],
                ),
                plain_panel(
                    "actual θx [rad]",
                    vec![line("actual θx", tr, |v| v.pose[3])],
                ),
            ],
        )?;
        files.push(path);
    }
    if p.current_noise.amplitude_a > 0.0 {
        let path = dir.join(format!("{}-current-noise.png", r.name));
        time_plot(
            &path,
            &title(s, seed, "current noise (cf. thesis Figs. 33-34)"),
            &[
                plain_panel(
                    "force x [N]",
                    vec![
                        line("Fx actual", tr, |v| v.wrench[0]),
                        line("Fx reference", tr, |v| v.wrench_ref[0]),
                    ],
                ),
                limit_panel(
                    "x position [m]",
                    vec![line("x", tr, |v| v.pose[0])],
                    dmax,
                    "d_max",
                ),
            ],
        )?;
        files.push(path);
    }
    Ok(files)
}

fn analysis_figures(
    dir: &Path,
    s: &Scenario,
    seed: u64,
    runs: &[RunOutcome],
) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    match &s.analysis {
        Analysis::Limits => {}
        Analysis::Step { axis } => {
            let i = axis.index();
            let mut panels = Vec::new();
            for r in runs {
                panels.push(plain_panel(
                    &format!("{} [{}]", POSE_NAMES[i], POSE_UNITS[i]),
                    vec![
                        line(format!("{} ({})", POSE_NAMES[i], r.name), &r.trace, |v| {
                            v.pose[i]
                        }),
                        line("reference", &r.trace, |v| v.reference[i]),
                    ],
                ));
                panels.push(plain_panel(
                    &format!("{} reference [{}]", WRENCH_NAMES[i], WRENCH_UNITS[i]),
                    vec![line(WRENCH_NAMES[i], &r.trace, |v| v.wrench_ref[i])],
                ));
            }
            let path = dir.join("step-response.png");
            time_plot(
                &path,
                &title(s, seed, "step response (cf. thesis Figs. 27-28)"),
                &panels,
            )?;
            files.push(path);
        }
        Analysis::CrossAxis { axis, pairs } => {
            let c = axis.index();
            for p in pairs {
                let find = |n: &str| runs.iter().find(|r| r.name == n);
                let (Some(off), Some(on)) = (find(&p.off), find(&p.on)) else {
                    continue;
                };
                let mut panels = Vec::new();
                for (r, what) in [(off, "compensator off"), (on, "compensator on")] {
                    panels.push(plain_panel(
                        &format!("{} [{}], {what}", POSE_NAMES[c], POSE_UNITS[c]),
                        vec![line(
                            format!("{} ({})", POSE_NAMES[c], r.name),
                            &r.trace,
                            |v| v.pose[c],
                        )],
                    ));
                    panels.push(plain_panel(
                        &format!("θx, θy [rad], {what}"),
                        vec![
                            line("θx", &r.trace, |v| v.pose[3]),
                            line("θy", &r.trace, |v| v.pose[4]),
                            line("θy reference", &r.trace, |v| v.reference[4]),
                        ],
                    ));
                }
                let path = dir.join(format!("cross-axis-{}.png", p.label));
                time_plot(
                    &path,
                    &title(
                        s,
                        seed,
                        &format!("gyroscopic compensation, {} (cf. Figs. 36-41)", p.label),
                    ),
                    &panels,
                )?;
                files.push(path);
            }
        }
        Analysis::Allocation { pinv, basic } => {
            let lines: Vec<Line> = [(pinv, "pseudo-inverse"), (basic, "basic solution")]
                .iter()
                .filter_map(|(n, label)| {
                    runs.iter()
                        .find(|r| &r.name == *n)
                        .map(|r| line(*label, &r.trace, |v| v.loss))
                })
                .collect();
            let path = dir.join("allocation-loss.png");
            time_plot(
                &path,
                &title(
                    s,
                    seed,
                    "resistive loss of the control currents (cf. thesis Fig. 35)",
                ),
                &[plain_panel("Σ ΔI² [W/Ω]", lines)],
            )?;
            files.push(path);
        }
    }
    Ok(files)
}
