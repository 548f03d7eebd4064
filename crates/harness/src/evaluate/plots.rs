//! The scorecard's figures: per case outside sweeps, the controllers' responses
//! overlaid (the stepped axis and the cross axis on a step, the radial
//! displacement and the tilt otherwise); per sweep, each figure against the first
//! swept key.

use std::path::{Path, PathBuf};

use anyhow::Result;
use maglev_report::plot::{Line, Panel, time_plot, xy_plot};
use maglev_sim::scenario::Analysis;

use super::case::{POSE_LABELS, Trace};
use super::figures::FIGURES;
use super::scorecard::Scorecard;
use super::suite::{Case, CaseKind};

/// A file name from a case id or a sweep name.
fn file_stem(id: &str) -> String {
    id.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect()
}

/// Writes the plots into `dir/plots/`; returns their paths.
pub fn write_plots(dir: &Path, card: &Scorecard, cases: &[Case]) -> Result<Vec<PathBuf>> {
    let out = dir.join("plots");
    maglev_runtime::files::dir(&out)?;
    let mut written = Vec::new();
    for case in cases.iter().filter(|c| c.sweep.is_none()) {
        let traces: Vec<(&str, &Trace)> = card
            .traces
            .iter()
            .filter(|(c, _, _)| *c == case.id)
            .map(|(_, who, t)| (who.as_str(), t))
            .collect();
        let Some((_, first)) = traces.first() else {
            continue;
        };
        let panels = case_panels(case, &traces);
        let path = out.join(format!("case-{}.png", file_stem(&case.id)));
        let title = format!("{}: the controllers overlaid", case.id);
        if first.x_label == "time [s]" {
            time_plot(&path, &title, &panels)?;
        } else {
            xy_plot(&path, &title, &first.x_label, &panels)?;
        }
        written.push(path);
    }
    for (name, keys) in sweep_keys(card) {
        let Some(key) = keys.first() else { continue };
        let panels = sweep_panels(card, &name, key);
        if panels.is_empty() {
            continue;
        }
        let path = out.join(format!("sweep-{}.png", file_stem(&name)));
        xy_plot(
            &path,
            &format!("sweep {name}: figures against {key}"),
            key,
            &panels,
        )?;
        written.push(path);
    }
    Ok(written)
}

fn sweep_keys(card: &Scorecard) -> Vec<(String, Vec<String>)> {
    card.sweeps
        .iter()
        .map(|s| (s.name.clone(), s.keys.clone()))
        .collect()
}

/// A series of a trace by label (empty if it has none).
fn series<'a>(t: &'a Trace, label: &str) -> &'a [f64] {
    t.series
        .iter()
        .find(|(l, _)| l == label)
        .map_or(&[], |(_, v)| v.as_slice())
}

/// The panels of a case's plot, a line per controller: on the cone, the stepped
/// axis (and the cross axis of a cross-axis scenario), else the radial
/// displacement and the tilt; on the MB motor, its trace's series.
fn case_panels(case: &Case, traces: &[(&str, &Trace)]) -> Vec<Panel> {
    let panel = |label: &str, f: &dyn Fn(&Trace, usize) -> f64| Panel {
        y_label: label.to_string(),
        lines: traces
            .iter()
            .map(|(who, t)| Line {
                label: (*who).to_string(),
                points: (0..t.x.len()).map(|k| (t.x[k], f(t, k))).collect(),
            })
            .collect(),
        limit: None,
        show_limit_range: false,
    };
    let at = |label: &'static str| {
        move |t: &Trace, k: usize| series(t, label).get(k).copied().unwrap_or(f64::NAN)
    };
    let mut panels = Vec::new();
    match &case.kind {
        CaseKind::Mb { .. } => {
            if let Some((_, t)) = traces.first() {
                for (label, _) in &t.series {
                    let l = label.clone();
                    panels.push(panel(label, &move |t: &Trace, k: usize| {
                        series(t, &l).get(k).copied().unwrap_or(f64::NAN)
                    }));
                }
            }
        }
        CaseKind::Cone { scenario, run } => {
            if let Some(step) = run.controller.reference.steps.first() {
                let l = POSE_LABELS[step.axis.index()];
                panels.push(panel(l, &at(l)));
            }
            if let Analysis::CrossAxis { axis, .. } = &scenario.analysis {
                let l = POSE_LABELS[axis.index()];
                panels.push(panel(&format!("{l} (cross axis)"), &at(l)));
            }
            if panels.is_empty() {
                let (x, y, tx, ty) = (
                    at(POSE_LABELS[0]),
                    at(POSE_LABELS[1]),
                    at(POSE_LABELS[3]),
                    at(POSE_LABELS[4]),
                );
                panels.push(panel("radial displacement [m]", &|t: &Trace, k: usize| {
                    x(t, k).hypot(y(t, k))
                }));
                panels.push(panel("tilt [rad]", &|t: &Trace, k: usize| {
                    tx(t, k).hypot(ty(t, k))
                }));
            }
        }
    }
    panels
}

/// Per figure the sweep's cases have (at most four, in the scorecard's order): a
/// line per controller through its cases, ordered by the swept key.
fn sweep_panels(card: &Scorecard, sweep: &str, key: &str) -> Vec<Panel> {
    let of_sweep: Vec<_> = card
        .records
        .iter()
        .filter(|r| r.sweep.as_deref() == Some(sweep))
        .collect();
    FIGURES
        .iter()
        .filter(|f| of_sweep.iter().any(|r| r.figures.contains_key(f.key)))
        .take(4)
        .map(|f| Panel {
            y_label: format!("{} [{}]", f.label, f.unit),
            lines: card
                .controllers
                .iter()
                .map(|c| {
                    let mut points: Vec<(f64, f64)> = of_sweep
                        .iter()
                        .filter(|r| &r.controller == c)
                        .filter_map(|r| {
                            let x = *r.params.get(key)?;
                            let y = (*r.figures.get(f.key)?)?;
                            Some((x, y * f.scale))
                        })
                        .collect();
                    points.sort_by(|a, b| a.0.total_cmp(&b.0));
                    Line {
                        label: c.clone(),
                        points,
                    }
                })
                .collect(),
            limit: None,
            show_limit_range: false,
        })
        .collect()
}
