//! The soak's outputs: the console summary, `soak.md`, `soak.json` and
//! `soak-timeline.png`.

use super::*;

pub(crate) fn summary(r: &SoakReport) -> String {
    let mut s = format!(
        "maglev soak: {} mode, {:.0} s wall ({} rows), controller {}\n",
        r.mode,
        r.wall_s,
        r.rows.len(),
        r.controller
    );
    if r.two_passes {
        s += &format!("{}\n", two_passes_text(r));
    }
    if r.interrupted {
        s += &format!(
            "INTERRUPTED after {:.0} s of {:.0} s: the verdicts cover only what ran\n",
            r.wall_s, r.duration_s
        );
    }
    for (name, v) in [
        ("determinism", &r.determinism),
        ("resources", &r.resources),
        ("timing", &r.timing),
    ] {
        s += &format!("{name:<12} {:<11} {}{}\n", v.word(), v.detail, covered(v));
    }
    if !r.faults.is_empty() {
        let recovered = r
            .faults
            .iter()
            .filter(|f| f.recovered == Some(true))
            .count();
        let safe = r.faults.iter().filter(|f| f.safe_state).count();
        let failed = r
            .faults
            .iter()
            .filter(|f| f.recovered == Some(false))
            .count();
        s += &format!(
            "chaos        {} faults, {safe} sent the plant to its safe state, {recovered} of those re-levitated, {failed} did not\n",
            r.faults.len()
        );
    }
    if let Some(f) = &r.flight_recorder {
        s += &format!(
            "flight recorder {} file{} in flight/ ({} anomalies)\n",
            f.files.len(),
            if f.files.len() == 1 { "" } else { "s" },
            f.anomalies
        );
    }
    if let Some(first) = r.recording_reduced.first() {
        s += &format!(
            "disk budget: full rate until tick {}, then every {} ticks\n",
            first.last_full_rate_tick, first.every
        );
    }
    s += &format!(
        "lost samples {} (the run report's count); disk used {:.1} MB of a {}; run exit status {}\nfiles in {} (soak.md, soak.json, soak-timeline.png)\n",
        lost_text(r.lost_samples),
        r.disk_bytes as f64 / 1e6,
        r.disk_budget.text(),
        r.run_exit_status,
        r.dir
    );
    s
}

pub(crate) fn write_outputs(dir: &Path, r: &SoakReport) -> Result<()> {
    let json_path = dir.join("soak.json");
    maglev_runtime::files::write(&json_path, serde_json::to_string_pretty(r)? + "\n")?;
    let md_path = dir.join("soak.md");
    maglev_runtime::files::write(&md_path, markdown(r))?;
    plot(dir, r)?;
    Ok(())
}

pub(crate) fn markdown(r: &SoakReport) -> String {
    let mut m = format!(
        "# Soak: {} mode, {:.0} s\n\nController: `{}`. Machine: {}. Rows every {:.0} s; warm-up {:.0} s.\n\n",
        r.mode,
        r.wall_s,
        r.controller,
        maglev_report::run_report::host_description(),
        r.row_every_s,
        r.warm_up_s
    );
    if r.two_passes {
        m += &format!("{}\n\n", two_passes_text(r));
    }
    if r.interrupted {
        m += &format!(
            "**Interrupted** after {:.0} s of {:.0} s: the verdicts cover only what ran.\n\n",
            r.wall_s, r.duration_s
        );
    }
    m += "## Verdicts\n\n| verdict | result | how | found |\n| --- | --- | --- | --- |\n";
    for (name, v) in [
        ("determinism", &r.determinism),
        ("resources", &r.resources),
        ("timing", &r.timing),
    ] {
        m += &format!(
            "| {name} | **{}** | {} | {}{} |\n",
            v.word(),
            v.method,
            v.detail,
            covered(v)
        );
    }
    let t = &r.timing_figures;
    m += &format!(
        "\nPlant: {} ticks, {} deadline misses ({:.1} per million); controller misses {}.",
        t.ticks, t.plant_misses, t.plant_misses_per_million, t.controller_misses
    );
    if t.plant_misses > 0 {
        m += &format!(
            " Plant misses by cause: {}.",
            maglev_report::run_report::causes_text(&t.plant_misses_by_cause)
        );
    }
    if let Some(p) = &t.plant_jitter_ns {
        m += &format!(
            " Plant wake-up jitter p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs.",
            p.p99 as f64 / 1e3,
            p.p999 as f64 / 1e3,
            p.max as f64 / 1e3
        );
    }
    if let Some(c) = &t.cyclictest {
        m += &format!(
            " cyclictest (`{}`): {} wake-ups, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs, {:.1} per million at least a period late.",
            c.command,
            c.samples,
            c.latency_ns.p99 as f64 / 1e3,
            c.latency_ns.p999 as f64 / 1e3,
            c.latency_ns.max as f64 / 1e3,
            c.late_by_a_period_per_million
        );
    } else if let Some(why) = &t.cyclictest_skipped {
        m += &format!(" cyclictest: {why}.");
    }
    m += &format!(
        "\n\nLost samples: {} (the run report's count; the rows' gaps are the logger's live sign of them). Disk used: {:.1} MB of a {}. The run's own report: report.md (exit status {}).\n\n![timeline](soak-timeline.png)\n\n## Rows\n\n",
        lost_text(r.lost_samples),
        r.disk_bytes as f64 / 1e6,
        r.disk_budget.text(),
        r.run_exit_status
    );
    m += "| t s | ticks | safe | gaps | faults | service | misses | jitter p99 / p99.9 / max µs | RSS MiB | files | minor / major faults | CPU % |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
    for row in &r.rows {
        for (i, (name, s)) in row.services.iter().enumerate() {
            let lead = if i == 0 {
                format!(
                    "| {:.0} | {} | {} | {} | {} ",
                    row.t_s, row.ticks, row.safe_state_ticks, row.gaps, row.faults
                )
            } else {
                "| | | | | ".to_string()
            };
            m += &format!(
                "{lead}| {name} | {} | {:.1} / {:.1} / {:.0} | {:.1} | {} | {} / {} | {:.0} |\n",
                s.misses,
                s.jitter_p99_us,
                s.jitter_p999_us,
                s.jitter_max_us,
                s.rss_kib as f64 / 1024.0,
                s.open_files,
                s.minor_faults,
                s.major_faults,
                s.cpu_pct
            );
        }
    }
    if !r.faults.is_empty() {
        m += "\n## Chaos faults\n\n| t s | fault | pid | stopped ms | safe state | re-levitated |\n| --- | --- | --- | --- | --- | --- |\n";
        for f in &r.faults {
            m += &format!(
                "| {:.1} | {} | {} | {} | {} | {} |\n",
                f.at_s,
                f.kind,
                f.pid,
                f.stopped_ms,
                f.safe_state,
                f.recovered.map_or("-".into(), |b| b.to_string())
            );
        }
    }
    m
}

pub(crate) fn plot(dir: &Path, r: &SoakReport) -> Result<()> {
    use maglev_report::plot::{Line, Panel, time_plot};
    let series = |f: &dyn Fn(&ServiceRow) -> f64| -> Vec<Line> {
        SERVICES
            .iter()
            .map(|(name, _)| Line {
                label: (*name).to_string(),
                points: r
                    .rows
                    .iter()
                    .filter_map(|row| row.services.get(*name).map(|s| (row.t_s, f(s))))
                    .collect(),
            })
            .filter(|l| !l.points.is_empty())
            .collect()
    };
    let panel = |y: &str, lines: Vec<Line>| Panel {
        y_label: y.into(),
        lines,
        limit: None,
        show_limit_range: false,
    };
    let panels = [
        panel("jitter p99 per row [µs]", series(&|s| s.jitter_p99_us)),
        panel("jitter max per row [µs]", series(&|s| s.jitter_max_us)),
        panel("misses per row", series(&|s| s.misses as f64)),
        panel(
            "resident memory [MiB]",
            series(&|s| s.rss_kib as f64 / 1024.0),
        ),
    ];
    let path = dir.join("soak-timeline.png");
    time_plot(
        &path,
        &format!("soak, {} mode: per row (t = wall time, s)", r.mode),
        &panels,
    )
    .with_context(|| format!("drawing {}", path.display()))?;
    Ok(())
}

/// The two passes of a lockstep soak of the user's controller, in words.
fn two_passes_text(r: &SoakReport) -> String {
    format!(
        "two lockstep passes of {:.0} s each of the {:.0} s asked: the first is the run these rows and figures describe, the second repeats its ticks for the determinism verdict (second-pass/)",
        r.duration_s / 2.0,
        r.duration_s
    )
}

/// What a verdict covered, in words (empty when it does not apply).
fn covered(v: &Verdict) -> String {
    let c = &v.coverage;
    if !v.applies || c.run_ticks == 0 {
        return String::new();
    }
    let mut s = format!(
        " [covered {} of {} ticks ({:.3} %, {:.0} s)",
        c.ticks, c.run_ticks, c.pct, c.wall_s
    );
    if !c.gaps.is_empty() {
        s += &format!("; not covered: {}", c.gaps_text());
    }
    if let Some(m) = v.min_coverage_pct
        && v.partial()
    {
        s += &format!("; a PASS needs {m} %");
    }
    s + "]"
}

/// A lost-sample count for the console and soak.md ("unknown" when unknown).
pub(crate) fn lost_text(n: Option<u64>) -> String {
    n.map_or_else(|| "unknown".into(), |n| n.to_string())
}
