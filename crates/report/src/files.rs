//! The run report: `report.json`, `report.md` and PNG figures, built from what a run
//! leaves in its folder: the logger's `run.mcap` (events, loop statistics, truth,
//! message counts), the services' HdrHistogram interval logs (`*.hlog`: every
//! percentile), the resolved `config.toml`, and the launcher's `launcher.json` (exit
//! statuses). `maglev report DIR` rebuilds all of it from those files alone.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::plot::{Line, Panel, percentile_plot, time_plot};
use crate::recording::{read_hlog, read_mcap};
use crate::run_report::{RunFolder, RunReport};
use maglev_runtime::Percentiles;
use maglev_runtime::stats::{BridgeStats, ServiceStats};
use maglev_sim::run::read_config;

/// Reads a run folder. A `run.mcap` that yields no message is not used
/// (`mcap_problem` says why); a missing one is no recording.
fn load(dir: &Path) -> Result<RunFolder> {
    let cfg = read_config(dir)?;
    let mcap_path = dir.join("run.mcap");
    let mut mcap_problem_damage = Vec::new();
    let (mcap, mcap_problem) = if mcap_path.exists() {
        match read_mcap(&mcap_path, cfg.machine, cfg.controllers.active()) {
            Ok(m) if !m.counts.is_empty() => (Some(m), None),
            Ok(m) => {
                mcap_problem_damage = m.damage;
                (
                    None,
                    Some(format!(
                        "not a readable MCAP recording ({})",
                        m.stop_reason.as_deref().unwrap_or("no messages")
                    )),
                )
            }
            Err(e) if e.downcast_ref::<crate::records::NotMcap>().is_some() => (
                None,
                Some(
                    "not a readable MCAP recording (it does not start with the MCAP magic bytes)"
                        .to_string(),
                ),
            ),
            Err(e) => (None, Some(format!("{e:#}"))),
        }
    } else {
        (None, None)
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
            // An unreadable interval log counts as missing (unknown), never zeros.
            if let Ok(Some(h)) = read_hlog(&dir.join(format!("{svc}-{n}.hlog"))) {
                hists.insert((svc.to_string(), n.to_string()), h);
            }
        }
    }
    let launcher = std::fs::read_to_string(dir.join("launcher.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let bridge = read_bridge(&dir.join("bridge-plant.json"));
    Ok(RunFolder {
        cfg,
        mcap,
        mcap_problem,
        mcap_problem_damage,
        stats: crate::run_report::StatsFiles::read(dir),
        hists,
        launcher,
        bridge_pid: bridge.as_ref().map(|b| b.pid),
        bridge: bridge.map(|b| b.extra),
    })
}

/// A plant-side bridge's counts, if it ran; a file that is there but not a
/// bridge's statistics is said, then treated as absent.
fn read_bridge(path: &Path) -> Option<ServiceStats<BridgeStats>> {
    match ServiceStats::<BridgeStats>::read(path) {
        Ok(s) => Some(s),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => {
            tracing::warn!(
                "{}: not a bridge's statistics ({e}); its counts are left out",
                path.display()
            );
            None
        }
    }
}

/// ns as µs with one decimal, "–" when unknown.
fn us(ns: Option<u64>) -> String {
    ns.map_or("–".to_string(), |n| format!("{:.1}", n as f64 / 1000.0))
}

/// A figure, or "unknown".
fn known<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or("unknown".to_string(), |v| v.to_string())
}

/// `report.md`, from the typed report.
fn build_md(i: &RunFolder, r: &RunReport, figures: &[PathBuf]) -> String {
    let mut m = String::new();
    md_header(&mut m, i, r);
    md_grants(&mut m, r);
    md_stability(&mut m, r);
    md_controller(&mut m, r);
    crate::peers::md_peers(&mut m, r);
    md_latency(&mut m, r);
    let _ = writeln!(m, "\n## Lost samples\n");
    if r.lost_samples.is_none() {
        let _ = writeln!(m, "Losses unknown ({}).", r.source.losses);
    } else {
        lost_table(&mut m, r);
    }
    md_events(&mut m, r);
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

fn md_header(m: &mut String, i: &RunFolder, r: &RunReport) {
    let _ = writeln!(m, "# maglev-rt run report\n");
    let _ = writeln!(m, "| | |\n| --- | --- |");
    let _ = writeln!(m, "| machine | {} |", r.machine);
    let _ = writeln!(m, "| mode | {} |", r.mode);
    let _ = writeln!(
        m,
        "| simulated | {:.3} s ({} ticks requested) |",
        r.simulated_s.unwrap_or(0.0),
        r.ticks_requested
    );
    let _ = writeln!(m, "| wall | {:.3} s |", r.wall_s.unwrap_or(0.0));
    let _ = writeln!(m, "| seed | {} |", r.seed);
    let _ = writeln!(m, "| namespace | `{}` |", r.namespace);
    let _ = writeln!(
        m,
        "| plant | {} ({}): {} |",
        i.cfg.machine.name(),
        i.cfg.machine.desc().title,
        i.cfg.describe_plant()
    );
    let _ = writeln!(m, "| truth recorded | every {} tick(s) |", r.truth_every);
    if r.interrupted {
        let _ = writeln!(
            m,
            "| **interrupted** | stopped by SIGINT/SIGTERM before the end |"
        );
    }
    if let Some(d) = &r.mcap_damaged {
        let _ = writeln!(
            m,
            "| **MCAP damaged** | {d}; damaged chunks skipped, the rest read |"
        );
    } else if r.mcap_truncated {
        let _ = writeln!(
            m,
            "| **MCAP truncated** | the logger did not finish its file; read up to its last complete chunk |"
        );
    }
    if !r.foreign_samples.is_empty() {
        let _ = writeln!(m, "| **foreign samples** | {} |", r.foreign_text());
    }
    if r.mcap_messages.values().sum::<u64>() > 0 && !r.publishers_checked {
        let _ = writeln!(
            m,
            "| publishers not checked | the recording has no roster (made before the logger recorded its publishers) |"
        );
    }
}

fn md_grants(m: &mut String, r: &RunReport) {
    let _ = writeln!(m, "\n## Real-time grants\n");
    let _ = writeln!(
        m,
        "| service | pid | core | sched | priority | mlocked | refused |\n| --- | --- | --- | --- | --- | --- | --- |"
    );
    for svc in ["plant", "controller", "logger"] {
        let Some(Some(s)) = r.services.get(svc) else {
            let _ = writeln!(m, "| {svc} | – | – | – | – | – | no data |");
            continue;
        };
        let refused: Vec<&str> = s.rt_refused.iter().map(|x| x.request.as_str()).collect();
        let _ = writeln!(
            m,
            "| {svc} | {} | {} | {} | {} | {} | {} |",
            known(s.pid),
            s.core.map_or("none".to_string(), |c| c.to_string()),
            s.sched.as_deref().unwrap_or("?"),
            known(s.priority),
            known(s.mlocked),
            if refused.is_empty() {
                "none".into()
            } else {
                refused.join(", ")
            }
        );
    }
    let _ = writeln!(m, "\n## Resources\n");
    let _ = writeln!(
        m,
        "| service | CPU time | CPU share of the run | peak RSS |\n| --- | --- | --- | --- |"
    );
    let wall = r.wall_s.unwrap_or(0.0);
    for svc in ["plant", "controller", "logger"] {
        let Some(Some(s)) = r.services.get(svc) else {
            continue;
        };
        if let Some(cpu) = s.cpu_s {
            let share = if wall > 0.0 {
                format!("{:.1} %", 100.0 * cpu / wall)
            } else {
                "–".into()
            };
            let _ = writeln!(
                m,
                "| {svc} | {cpu:.2} s | {share} | {} MiB |",
                s.max_rss_kib
                    .map_or("–".into(), |k| format!("{:.1}", k as f64 / 1024.0))
            );
        }
    }
}

fn md_stability(m: &mut String, r: &RunReport) {
    let _ = writeln!(m, "\n## Stability\n");
    let _ = writeln!(
        m,
        "**{}**: {}; stale ticks {}, safe-state ticks {}.",
        match (r.stable, &r.incomplete) {
            (Some(true), _) => "Stable",
            (Some(false), _) => "NOT stable",
            (None, Some(_)) => "No verdict (the plant died before the end)",
            (None, None) => "Not simulated (the plant did not run)",
        },
        r.excursions_text(true),
        known(r.stale_ticks),
        known(r.safe_state_ticks)
    );
    let _ = writeln!(
        m,
        "\nMechanical contact (the machine's touchdown or backup bearings; any contact is a limit violation): {} touchdown(s), {} s in contact.",
        known(r.touchdown.contacts),
        known(r.touchdown.on_bearings_s)
    );
}

fn md_controller(m: &mut String, r: &RunReport) {
    let _ = writeln!(m, "\n## Controller and commands\n");
    if let Some(f) = &r.early_failure {
        let _ = writeln!(
            m,
            "**The run failed before it started**: {}\n",
            f.replace('\n', " / ")
        );
    }
    let c = &r.controller;
    if c.bound {
        let _ = writeln!(
            m,
            "Bound controller: {}, runner {}, contract v{}.",
            c.pid_text(),
            c.runner.as_deref().unwrap_or("?"),
            known(c.contract_version)
        );
        if let Some(b) = &c.bridged {
            let _ = writeln!(m, "\nIts statistics and `.hlog` files: {}.", b.files);
        }
    } else {
        let _ = writeln!(m, "No controller was bound.");
    }
    if let Some(t) = c.lost_at_tick {
        let _ = writeln!(
            m,
            "\n**controller lost** at tick {t}: its command publisher disappeared (it exited or crashed); {}.",
            r.after_loss()
        );
    }
    if let Some(why) = &c.failure {
        let _ = writeln!(m, "\n**controller STOPPED on its own error**: {why}.");
    }
    // The launcher's own record of where it placed the program (launcher.json).
    if let Some(p) = &c.placement {
        let _ = writeln!(
            m,
            "\nThe launcher started the controller program on CPUs {:?}, {} priority {}.",
            p.cpus, p.sched, p.priority,
        );
    }
    if r.controller.refused_total > 0 {
        let _ = writeln!(
            m,
            "\nAnnouncements the plant refused: {}.",
            r.controller.refused_text()
        );
    }
    let k = &r.commands;
    let _ = writeln!(
        m,
        "\n| commands | count |\n| --- | --- |\n| rejected: not from the bound controller | {} |\n| rejected: non-finite value (handled as missed) | {} |\n| clamped to the actuator limit | {} |\n| for a tick not yet published (ignored) | {} |",
        known(k.rejected),
        known(k.invalid),
        known(k.clamped),
        known(k.future_tick)
    );
}

fn md_latency(m: &mut String, r: &RunReport) {
    let _ = writeln!(m, "\n## Latency and jitter (µs)\n");
    let _ = writeln!(
        m,
        "| quantity | count | p50 | p90 | p99 | p99.9 | p99.99 | max |\n| --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let mut row = |name: &str, v: Option<Percentiles>| {
        let f = |g: fn(&Percentiles) -> u64| us(v.as_ref().map(g));
        let _ = writeln!(
            m,
            "| {name} | {} | {} | {} | {} | {} | {} | {} |",
            known(v.map(|p| p.count)),
            f(|p| p.p50),
            f(|p| p.p90),
            f(|p| p.p99),
            f(|p| p.p999),
            f(|p| p.p9999),
            f(|p| p.max)
        );
    };
    let service = |n: &str| r.services.get(n).cloned().flatten();
    for svc in ["plant", "controller", "logger"] {
        if let Some(s) = service(svc) {
            row(&format!("{svc} period jitter"), s.period_jitter_ns);
            row(&format!("{svc} execution time"), s.exec_ns);
        }
    }
    let cl = &r.closed_loop;
    row(
        "round trip: frame publish → command publish (command's stamp)",
        cl.frame_to_command_publish_ns,
    );
    row("of which controller compute", cl.controller_compute_ns);
    row(
        "hop back: command publish → plant sees it (plant polling)",
        cl.command_hop_ns,
    );
    row(
        "frame publish → plant applies (after its own integration)",
        cl.sensor_to_command_ns,
    );
    let misses = |n: &str| known(service(n).and_then(|s| s.deadline_misses));
    let _ = writeln!(
        m,
        "\nDeadline misses: plant {}, controller {}. (Plant: the command answering tick k had not arrived by tick k+1; controller: answered later than one period after the frame was published. Controller \"jitter\" is frame publish to frame received.)",
        misses("plant"),
        misses("controller")
    );
}

fn md_events(m: &mut String, r: &RunReport) {
    let _ = writeln!(m, "\n## Events\n");
    let service_events = |n: &str| {
        r.services
            .get(n)
            .cloned()
            .flatten()
            .map(|s| s.events)
            .unwrap_or_default()
    };
    for (svc, events) in [
        ("plant", service_events("plant")),
        ("controller", service_events("controller")),
        ("logger", service_events("logger")),
        ("launcher", r.launcher_events.clone()),
    ] {
        if !events.is_empty() {
            let list: Vec<String> = events.iter().map(|(k, v)| format!("{k} × {v}")).collect();
            let _ = writeln!(m, "- {svc}: {}", list.join(", "));
        }
    }
    if let Some(d) = &r.trajectory_digest {
        let _ = writeln!(
            m,
            "\nTrajectory digest (SHA-256 of every truth sample{}): `{d}`",
            if r.mode == "lockstep" {
                ", reproducible in lockstep"
            } else {
                "; realtime runs are not reproducible"
            }
        );
    }
    if r.misses_by_cause.values().any(|n| *n > 0) {
        let _ = writeln!(
            m,
            "\nPlant deadline misses by cause (the largest of the late answer's four delays): {}.",
            crate::run_report::causes_text(&r.misses_by_cause)
        );
    }
    match r.deterministic {
        Some(true) => {
            let _ = writeln!(
                m,
                "\nDeterministic: yes (nothing of the host's timing entered the trajectory; the plant slept {} times waiting for an answer, {} s at most).",
                r.handoff_sleeps.map_or("?".into(), |n| n.to_string()),
                r.longest_wait_s.map_or("?".into(), |w| format!("{w:.3}"))
            );
        }
        Some(false) => {
            let _ = writeln!(m, "\nDeterministic: **no**:");
            for why in &r.nondeterminism {
                let _ = writeln!(m, "- {why}");
            }
        }
        None => {}
    }
    if r.wall_limit_reached {
        let _ = writeln!(
            m,
            "\nEnded by the wall-clock limit (`run.lockstep_wall_limit_ms`) before its {} ticks: the ticks done are untouched.",
            r.ticks_requested
        );
    }
}

fn lost_table(m: &mut String, r: &RunReport) {
    let _ = writeln!(
        m,
        "| stream | recorded | left out on purpose | lost |\n| --- | --- | --- | --- |"
    );
    for (s, rec, out, lost) in [
        (
            "sensor",
            r.recorded_by_stream.sensor,
            r.not_recorded_by_stream.sensor,
            r.lost_by_stream.sensor,
        ),
        (
            "command",
            r.recorded_by_stream.command,
            r.not_recorded_by_stream.command,
            r.lost_by_stream.command,
        ),
        (
            "truth",
            r.recorded_by_stream.truth,
            r.not_recorded_by_stream.truth,
            r.lost_by_stream.truth,
        ),
    ] {
        let _ = writeln!(
            m,
            "| {s} | {} | {} | {} |",
            known(rec),
            known(out),
            known(lost)
        );
    }
    let _ = writeln!(
        m,
        "\nTotal lost: **{}** (published by the producer, less recorded, less left out on purpose: the truth decimation, every {} tick(s), and a disk budget's cut). Counts: {}.",
        known(r.lost_samples),
        r.truth_every,
        r.source.losses
    );
}

fn figures(dir: &Path, i: &RunFolder, r: &RunReport) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let title_tail = format!(
        "{} mode, {:.1} s — {}",
        r.mode,
        r.simulated_s.unwrap_or(0.0),
        r.machine
    );
    if let Some(mcap) = i.mcap.as_ref().filter(|m| !m.pose.is_empty()) {
        let line = |label: &str, k: usize| Line {
            label: label.into(),
            points: mcap.pose.iter().map(|(t, p)| (*t, p[k])).collect(),
        };
        let limit = |name: &str, label: &str| r.limits.get(name).map(|&l| (l, label.to_string()));
        let path = dir.join("pose.png");
        time_plot(
            &path,
            &format!("rotor pose — {title_tail}"),
            &[
                Panel {
                    y_label: "radial position [m]".into(),
                    lines: vec![line("x", 0), line("y", 1)],
                    limit: limit("max_radial_displacement_m", "d_max"),
                    show_limit_range: true,
                },
                Panel {
                    y_label: "axial position z [m]".into(),
                    lines: vec![line("z", 2)],
                    limit: limit("max_axial_displacement_m", "axial limit"),
                    show_limit_range: false,
                },
                Panel {
                    y_label: "tilt [rad]".into(),
                    lines: vec![line("θx", 3), line("θy", 4)],
                    limit: limit("max_tilt_rad", "θ_max"),
                    show_limit_range: true,
                },
            ],
        )?;
        out.push(path);
    }
    if let Some(path) = crate::peers::commands_figure(dir, &i.cfg, r, &title_tail)? {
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

/// Builds `report.json`, `report.md` and the figures of the run in `dir` with
/// [`RunReport::build`]; returns the report.
///
/// A `run.mcap` that yields no message at all is refused ("not a readable MCAP")
/// unless `force` (then the report is built from the services' statistics files
/// and says so). A truncated one is reported as partial; unless `force`, it never
/// replaces a `report.json` that was built from the complete recording.
pub fn write_all(dir: &Path, force: bool) -> Result<RunReport> {
    let mut report = build(dir, force, None)?;
    if let Some(e) = report.write_error.take() {
        anyhow::bail!(e);
    }
    Ok(report)
}

/// [`write_all`] for the launcher, with its record in memory (`launcher.json` may
/// not have been written): a report that could not be saved (a full disk) is still
/// returned, with [`RunReport::write_error`] saying why.
pub fn build(
    dir: &Path,
    force: bool,
    launcher: Option<crate::run_report::LauncherRecord>,
) -> Result<RunReport> {
    let mut inputs = load(dir)?;
    if let Some(l) = launcher {
        inputs.launcher = l;
    }
    let mcap = dir.join("run.mcap");
    if let Some(problem) = &inputs.mcap_problem
        && !force
    {
        anyhow::bail!(
            "{} is {problem}; report.json is left as it is (--force builds a report from the services' statistics files)",
            mcap.display()
        );
    }
    let saved = dir.join("report.json");
    if let Some(m) = inputs.mcap.as_ref().filter(|m| m.truncated)
        && !force
    {
        /// What of a saved report this check reads.
        #[derive(serde::Deserialize)]
        struct Saved {
            mcap_truncated: Option<bool>,
        }
        let built_from_complete = std::fs::read_to_string(&saved)
            .ok()
            .and_then(|t| serde_json::from_str::<Saved>(&t).ok())
            .is_some_and(|r| r.mcap_truncated == Some(false));
        if built_from_complete {
            let n: u64 = m.counts.values().sum();
            anyhow::bail!(
                "{} is {} (readable up to its last complete chunk: {n} messages; {}), but {} was built from the complete recording: pass --force to replace it with a report of the partial file",
                mcap.display(),
                if m.damaged.is_some() {
                    "damaged"
                } else {
                    "truncated"
                },
                m.stop_reason.as_deref().unwrap_or("no footer"),
                saved.display()
            );
        }
    }
    let mut report = RunReport::build(&inputs);
    if let Err(e) = write_files(dir, &inputs, &report) {
        report.write_error = Some(format!("{e:#}"));
    }
    Ok(report)
}

/// Writes `report.json`, `report.md` and the figures; every error names its file.
fn write_files(dir: &Path, inputs: &RunFolder, report: &RunReport) -> Result<()> {
    let saved = dir.join("report.json");
    let figs = figures(dir, inputs, report).context("writing the figures")?;
    let mut md = build_md(inputs, report, &figs);
    if inputs.mcap.is_none() {
        let note = format!(
            "> No recording: {}. Figures from the `.hlog` files only; no pose plot.\n\n",
            report.source.recording
        );
        // The note goes right after the title line.
        md = match md.split_once('\n') {
            Some((title, rest)) => format!("{title}\n\n{note}{}", rest.trim_start_matches('\n')),
            None => format!("{note}{md}"),
        };
    }
    maglev_runtime::files::write(&saved, serde_json::to_string_pretty(report)? + "\n")?;
    let md_path = dir.join("report.md");
    maglev_runtime::files::write(&md_path, md)?;
    Ok(())
}

/// The last `n` lines of a log file (or a note that it cannot be read).
pub fn log_tail(path: &Path, n: usize) -> String {
    match std::fs::read_to_string(path) {
        Ok(text) => {
            let lines: Vec<&str> = text.lines().collect();
            let from = lines.len().saturating_sub(n);
            let tail = lines[from..].join("\n");
            if tail.is_empty() {
                "(empty)".to_string()
            } else {
                tail
            }
        }
        Err(e) => format!("({} cannot be read: {e})", path.display()),
    }
}
