//! The controllers a run bound beside the active one (shadows and the
//! fallback), as the plant saw them (`plant.json`, `extra.peers`): how each
//! answered, how far its commands were from the applied ones, and how many
//! ticks the fallback's answers were applied. One rendering for the console
//! summary, one for `report.md`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;
use maglev_runtime::stats::{PeerFigures, SwitchFigures};
use maglev_sim::run::ResolvedRun;

use crate::plot::{Line, Panel, time_plot};
use crate::recording::{CommandTrace, PLOT_POINTS, read_commands};
use crate::run_report::RunReport;

/// `commands.png` of a run with more than one controller: every controller's
/// commands over time, one line each, in panels of the first two actuator
/// channels, the last one, and the norm over all of them (from `run.mcap`, one
/// pass per controller; `None` with one controller or no recording).
pub(crate) fn commands_figure(
    dir: &Path,
    cfg: &ResolvedRun,
    r: &RunReport,
    title_tail: &str,
) -> Result<Option<PathBuf>> {
    let mcap = dir.join("run.mcap");
    if cfg.controllers.0.len() < 2 || !mcap.exists() {
        return Ok(None);
    }
    let names: Vec<&str> = cfg.controllers.iter().map(|c| c.name.as_str()).collect();
    let stride = (r.ticks_requested / PLOT_POINTS as u64).max(1);
    let (traces, channels) = read_commands(&mcap, cfg.machine, &names, stride)?;
    let n = channels.len();
    let picked: Vec<usize> = if n <= 3 {
        (0..n).collect()
    } else {
        vec![0, 1, n - 1]
    };
    let lines = |f: &dyn Fn(&[f64]) -> f64| -> Vec<Line> {
        cfg.controllers
            .iter()
            .zip(&traces)
            .map(|(c, t): (_, &CommandTrace)| Line {
                label: format!("{} ({})", c.name, c.role.as_str()),
                points: t.iter().map(|(s, v)| (*s, f(&v[..n]))).collect(),
            })
            .collect()
    };
    let mut panels: Vec<Panel> = picked
        .iter()
        .map(|&k| Panel {
            y_label: format!("{} [{}]", channels[k].0, channels[k].1),
            lines: lines(&|v| v[k]),
            limit: None,
            show_limit_range: false,
        })
        .collect();
    panels.push(Panel {
        y_label: format!("norm of all {n} [{}]", channels.first().map_or("", |c| c.1)),
        lines: lines(&|v| v.iter().map(|x| x * x).sum::<f64>().sqrt()),
        limit: None,
        show_limit_range: false,
    });
    let period_s = cfg.period_s();
    let switched: Vec<String> = r
        .switches
        .iter()
        .map(|s| format!("{} → {} at {:.3} s", s.from, s.to, s.tick as f64 * period_s))
        .collect();
    let roles = if switched.is_empty() {
        String::new()
    } else {
        format!(" (roles as configured; {})", switched.join(", "))
    };
    let path = dir.join("commands.png");
    time_plot(
        &path,
        &format!("every controller's commands{roles} — {title_tail}"),
        &panels,
    )?;
    Ok(Some(path))
}

impl RunReport {
    /// Ticks the fallback's answers were applied (0 without a fallback).
    pub fn fallback_ticks(&self) -> u64 {
        self.peers
            .iter()
            .filter(|p| p.role == "fallback")
            .map(|p| p.applied_ticks)
            .sum()
    }

    /// What the plant did once the active controller was lost: applied the
    /// fallback's answers, or ran on in its safe state.
    pub fn after_loss(&self) -> String {
        match self.peers.iter().find(|p| p.role == "fallback") {
            Some(f) if f.applied_ticks > 0 => format!(
                "the plant applied the fallback `{}`'s answers ({} ticks in all)",
                f.name, f.applied_ticks
            ),
            _ => "the plant ran on in its safe state".to_string(),
        }
    }

    /// One console line per peer and per switch.
    pub(crate) fn print_peers(&self, out: &mut dyn std::io::Write) -> std::io::Result<()> {
        for p in &self.peers {
            writeln!(out, "{}", peer_line(p))?;
        }
        for s in &self.switches {
            writeln!(out, "{}", switch_line(s))?;
        }
        Ok(())
    }
}

/// `shadow `lqr` (pid 12, python-sdk): answered 4990, missed 10; identical 0 of
/// 4990 compared, |Δ| p50 0.1 p99 0.4 max 0.9 A; lost at tick 3`.
fn peer_line(p: &PeerFigures) -> String {
    let mut s = format!(
        "{} `{}` (pid {}, {}): answered {}, missed {}, late {}",
        p.role, p.name, p.pid, p.runner, p.answered, p.missed, p.late
    );
    if p.invalid > 0 || p.over_limit > 0 {
        let _ = write!(
            s,
            ", non-finite {}, beyond the limit {}",
            p.invalid, p.over_limit
        );
    }
    if p.applied_ticks > 0 {
        let _ = write!(s, "; applied {} ticks", p.applied_ticks);
    }
    match p.difference.last() {
        Some(n) => {
            let _ = write!(
                s,
                "; identical {} of {} compared, |Δ| p50 {:.3e} p99 {:.3e} max {:.3e} {}",
                p.identical_ticks, p.compared_ticks, n.p50, n.p99, n.max, n.unit
            );
        }
        None => s.push_str("; never compared with an applied command"),
    }
    if let Some(t) = p.lost_at_tick {
        let _ = write!(s, "; lost at tick {t}");
    }
    s
}

/// `switch at tick 20000: main → lqr (sent the applied command, did not align
/// (no hook, or off)); command jump 8.43 A; in the 100 ms after: max_radial_displacement_m
/// 6.6e-5, …`.
fn switch_line(s: &SwitchFigures) -> String {
    let jump = s.command_jump.map_or_else(
        || "none of its answers applied".to_string(),
        |j| match s.first_answer_tick.filter(|&t| t != s.tick) {
            Some(t) => format!(
                "command jump {j:.3e} {} (its first answer applied at tick {t})",
                s.unit
            ),
            None => format!("command jump {j:.3e} {}", s.unit),
        },
    );
    let after: Vec<String> = s
        .max_after
        .iter()
        .map(|(k, v)| format!("{k} {v:.3e}"))
        .collect();
    let align = match (s.align_sent, s.aligned) {
        (_, Some(true)) => "aligned with the applied command: bumpless",
        (_, Some(false)) => "sent the applied command, did not align (no hook, or off)",
        (true, None) => "sent the applied command to align with",
        (false, None) => "no command to align with",
    };
    format!(
        "switch at tick {}: {} → {} ({align}); {jump}; in the 100 ms after: {}",
        s.tick,
        s.from,
        s.to,
        after.join(", ")
    )
}

/// The `report.md` section.
pub(crate) fn md_peers(m: &mut String, r: &RunReport) {
    if r.peers.is_empty() && r.switches.is_empty() {
        return;
    }
    let _ = writeln!(m, "\n## Controllers side by side\n");
    let _ = writeln!(
        m,
        "Beside the active controller, each compared each tick with the command the plant applied (when that was a fresh answer of another controller; differences are absolute, p50 and p99 to about 0.1 %, max exact). A shadow's commands are never applied; the fallback's are applied in the tick the active one has no valid answer.\n"
    );
    let _ = writeln!(
        m,
        "| name | role | pid | runner | answered | missed | late | non-finite | beyond limit | applied | compared | identical | lost at |"
    );
    let _ = writeln!(m, "|{}", " --- |".repeat(13));
    for p in &r.peers {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            p.name,
            p.role,
            p.pid,
            p.runner,
            p.answered,
            p.missed,
            p.late,
            p.invalid,
            p.over_limit,
            p.applied_ticks,
            p.compared_ticks,
            p.identical_ticks,
            p.lost_at_tick.map_or("-".to_string(), |t| t.to_string())
        );
    }
    for s in &r.switches {
        let _ = writeln!(m, "\n- {}", switch_line(s));
    }
    for p in r.peers.iter().filter(|p| !p.difference.is_empty()) {
        let _ = writeln!(m, "\n`{}`: difference from the applied command\n", p.name);
        let _ = writeln!(m, "| channel | unit | p50 | p99 | max |");
        let _ = writeln!(m, "| --- | --- | --- | --- | --- |");
        for d in &p.difference {
            let _ = writeln!(
                m,
                "| {} | {} | {:.4e} | {:.4e} | {:.4e} |",
                d.channel, d.unit, d.p50, d.p99, d.max
            );
        }
    }
}
