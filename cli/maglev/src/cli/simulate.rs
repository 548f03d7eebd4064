//! `maglev simulate` and `maglev scenarios`: a scenario's closed loop in one
//! process, its metrics and outputs; the list of built-in scenarios.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use maglev_report::output::write_outputs;
use maglev_sim::closed_loop::run_closed_loop;
use maglev_sim::metrics::{AnalysisMetrics, ScenarioMetrics, scenario_metrics};
use maglev_sim::scenario::mb::{MbAnalysisMetrics, MbMetrics};
use maglev_sim::scenario::{Scenario, builtin_names, scenario_dir};

/// `maglev simulate …`
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Built-in scenario name (see `maglev scenarios`) or path to a scenario TOML file.
    #[arg(long, short)]
    pub scenario: String,
    /// Seed of every random source (noise, disturbances, mismatch); default: the
    /// scenario's own.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print the metrics as JSON on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write metrics.json, a CSV time series per run and PNG figures into DIR.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Record every Nth tick in the CSV/plots (default: every tick up to 50 000
    /// samples per run, decimated beyond). Metrics always use every tick.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub trace_every: u64,
    /// Override the simulated duration of every run: seconds, or a number with a
    /// unit (250ms, 20s, 5min, 1h); at most 10 days.
    #[arg(long, value_name = "DURATION", value_parser = maglev_runtime::config::parse_duration_s)]
    pub duration: Option<f64>,
}

/// Runs `maglev simulate`.
pub fn run(args: &SimulateArgs, out: &mut dyn Write) -> Result<u8> {
    let path = maglev_sim::scenario::scenario_path(&args.scenario)?;
    if maglev_sim::scenario::scenario_machine(&path)? == maglev_types::MachineKind::MbMotor {
        return simulate_mb(args, &path, out);
    }
    let mut scenario = Scenario::resolve(&args.scenario)?;
    if let Some(d) = args.duration {
        maglev_runtime::config::check_duration_s("--duration", d).map_err(anyhow::Error::msg)?;
        scenario.duration_s = d;
        for r in &mut scenario.runs {
            r.duration_s = d;
        }
    }
    let seed = args.seed.unwrap_or(scenario.seed);
    let mut runs = Vec::with_capacity(scenario.runs.len());
    for spec in &scenario.runs {
        let ticks = (spec.duration_s * spec.plant.control_rate_hz).round() as u64;
        let r = run_closed_loop(
            &spec.name,
            &spec.plant,
            &spec.controller,
            seed,
            ticks,
            args.trace_every,
        )
        .with_context(|| format!("run `{}` of scenario {}", spec.name, scenario.name))?;
        runs.push(r);
    }
    let metrics = scenario_metrics(&scenario, seed, &runs);
    if let Some(dir) = &args.out {
        let files = write_outputs(dir, &scenario, seed, &runs, &metrics)?;
        if !args.json {
            writeln!(out, "wrote {} files to {}", files.len(), dir.display())?;
        }
    }
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&metrics)?)?;
    } else {
        print_summary(&metrics, out)?;
    }
    Ok(0)
}

/// `maglev simulate` of an MB motor scenario: its figures, the trace, and for a
/// passive impulse scenario the damping ratio against the impulse.
fn simulate_mb(args: &SimulateArgs, path: &std::path::Path, out: &mut dyn Write) -> Result<u8> {
    use maglev_report::plot::{Line, Panel};
    use maglev_sim::scenario::mb::{MbAnalysis, MbScenario};

    let s = MbScenario::load(path)?;
    if args.trace_every != 0 {
        bail!(
            "--trace-every applies to the cone machine's scenarios; an mb-motor scenario's trace is its response (at most 10 000 points)"
        );
    }
    if let Some(d) = args.duration {
        maglev_runtime::config::check_duration_s("--duration", d).map_err(anyhow::Error::msg)?;
    }
    let seed = args.seed.unwrap_or(s.seed);
    let o = maglev_sim::scenario::mb::run(&s, seed, args.duration)
        .with_context(|| format!("scenario {}", s.name))?;
    let mut metrics = o.metrics.clone();
    let passive_impulse =
        matches!(s.analysis, MbAnalysis::Impulse { controller: false }) && !s.plant.damper.enabled;
    if let Some(dir) = &args.out {
        maglev_runtime::files::dir(dir)?;
        let mut files = Vec::new();
        let (x_label, y_label, csv_head) = match s.analysis {
            MbAnalysis::Impulse { .. } => {
                ("time [s]", "axis X at the upper bearing [m]", "t_s,x_m")
            }
            MbAnalysis::Runup => ("speed [rpm]", "run-out [m]", "speed_rpm,runout_m"),
        };
        let csv = dir.join(format!("{}.csv", s.name));
        let mut text = format!("{csv_head}\n");
        for (a, b) in &o.trace {
            text.push_str(&format!("{a:e},{b:e}\n"));
        }
        maglev_runtime::files::write(&csv, text)?;
        files.push(csv);
        let png = dir.join(format!("{}.png", s.name));
        let limit = match s.analysis {
            MbAnalysis::Runup => Some((s.plant.runout_limit_m, "run-out target".to_string())),
            MbAnalysis::Impulse { .. } => None,
        };
        maglev_report::plot::xy_plot(
            &png,
            &format!("{} — {}", s.name, s.description),
            x_label,
            &[Panel {
                y_label: y_label.into(),
                lines: vec![Line {
                    label: s.name.clone(),
                    points: o.trace.clone(),
                }],
                limit,
                show_limit_range: false,
            }],
        )?;
        files.push(png);
        if passive_impulse {
            // The pivot's Coulomb friction makes the measured damping depend on the
            // amplitude: ζ against the first peak over two decades of impulse.
            let impulses = [3e-5, 1e-4, 3e-4, 1e-3, 2e-3];
            let pts = maglev_plant::mb_motor::analysis::damping_vs_impulse(&s.plant, &impulses)?;
            metrics.damping_vs_impulse = Some(pts.clone());
            let png = dir.join("damping-vs-amplitude.png");
            maglev_report::plot::xy_plot(
                &png,
                "MB motor, passive: damping ratio against the impulse's first peak (seed: 0.0655)",
                "first peak at the upper probe plane [m]",
                &[Panel {
                    y_label: "damping ratio ζ [1]".into(),
                    lines: vec![Line {
                        label: "log decrement, first 4 cycles".into(),
                        points: pts
                            .iter()
                            .map(|p| (p.first_peak_m, p.damping_ratio))
                            .collect(),
                    }],
                    limit: None,
                    show_limit_range: false,
                }],
            )?;
            files.push(png);
        }
        let mj = dir.join("metrics.json");
        maglev_runtime::files::write(&mj, serde_json::to_string_pretty(&metrics)? + "\n")?;
        files.push(mj);
        if !args.json {
            writeln!(out, "wrote {} files to {}", files.len(), dir.display())?;
        }
    }
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&metrics)?)?;
    } else {
        writeln!(out, "scenario {} (mb-motor): {}", s.name, s.description)?;
        print_mb_summary(&metrics, out)?;
    }
    Ok(0)
}

/// The console form of an MB scenario's metrics, one figure a line.
fn print_mb_summary(m: &MbMetrics, out: &mut dyn Write) -> Result<()> {
    let f = |v: f64| format!("{v:?}");
    let mut lines: Vec<(&str, String)> = vec![
        ("seed", m.seed.to_string()),
        ("simulated_s", f(m.simulated_s)),
        ("max_radial_displacement_m", f(m.max_radial_displacement_m)),
        ("within_limits", m.within_limits.to_string()),
    ];
    match &m.analysis {
        MbAnalysisMetrics::Impulse {
            max_runout_m,
            natural_frequency_hz,
            damping_ratio,
            controller,
            magnetic_damper,
            impulse_n_s,
            seed_natural_frequency_hz,
            seed_damping_ratio,
        } => lines.extend([
            ("max_runout_m", f(*max_runout_m)),
            ("natural_frequency_hz", f(*natural_frequency_hz)),
            ("damping_ratio", f(*damping_ratio)),
            ("controller", (*controller).to_string()),
            ("magnetic_damper", magnetic_damper.to_string()),
            ("impulse_n_s", f(*impulse_n_s)),
            ("seed_natural_frequency_hz", f(*seed_natural_frequency_hz)),
            ("seed_damping_ratio", f(*seed_damping_ratio)),
        ]),
        MbAnalysisMetrics::Runup {
            critical_speed_rpm,
            peak_runout_m,
            max_runout_m,
            max_runout_run_m,
            ramp_rpm_per_s,
            rated_rpm,
            seed_critical_speed_rpm,
            seed_max_runout_m,
        } => lines.extend([
            ("critical_speed_rpm", f(*critical_speed_rpm)),
            ("peak_runout_m", f(*peak_runout_m)),
            ("max_runout_m", f(*max_runout_m)),
            ("max_runout_run_m", f(*max_runout_run_m)),
            ("ramp_rpm_per_s", f(*ramp_rpm_per_s)),
            ("rated_rpm", f(*rated_rpm)),
            ("seed_critical_speed_rpm", f(*seed_critical_speed_rpm)),
            ("seed_max_runout_m", f(*seed_max_runout_m)),
        ]),
    }
    lines.push(("digest", m.digest.clone()));
    for (k, v) in &lines {
        writeln!(out, "{k:<34} {v}")?;
    }
    Ok(())
}

/// `maglev scenarios`: each built-in scenario with its machine and description.
pub fn scenarios(out: &mut dyn Write) -> Result<u8> {
    let names = builtin_names();
    if names.is_empty() {
        bail!("no scenarios found in {}", scenario_dir().display());
    }
    for n in names {
        let path = maglev_sim::scenario::scenario_path(&n)?;
        let machine = maglev_sim::scenario::scenario_machine(&path)?;
        let description = maglev_sim::machines::scenario_description(&path)?;
        writeln!(out, "{n:<22} {:<9} {description}", machine.name())?;
    }
    Ok(0)
}

/// The console form of a scenario's metrics: one figure a line, then the runs.
fn print_summary(m: &ScenarioMetrics, out: &mut dyn Write) -> Result<()> {
    let num = |v: f64| format!("{v:.6e}");
    let opt = |v: Option<f64>| v.map_or("none".to_string(), num);
    let mut lines: Vec<(String, String)> = vec![
        ("scenario".into(), m.scenario.clone()),
        ("seed".into(), m.seed.to_string()),
        ("duration_s".into(), num(m.duration_s)),
        ("control_rate_hz".into(), num(m.control_rate_hz)),
        ("internal_rate_hz".into(), num(m.internal_rate_hz)),
        (
            "limits".into(),
            format!(
                "radial {} m, tilt {} rad, axial {} m",
                m.limits.radial_m, m.limits.tilt_rad, m.limits.axial_m
            ),
        ),
        (
            "max_radial_displacement_m".into(),
            num(m.max_radial_displacement_m),
        ),
        ("max_tilt_rad".into(), num(m.max_tilt_rad)),
        (
            "max_axial_displacement_m".into(),
            num(m.max_axial_displacement_m),
        ),
        ("within_limits".into(), m.within_limits.to_string()),
    ];
    match &m.analysis {
        None => {}
        Some(AnalysisMetrics::Step(s)) => lines.extend([
            ("step_size".into(), num(s.step_size)),
            ("overshoot_pct".into(), num(s.overshoot_pct)),
            ("rise_time_s".into(), opt(s.rise_time_s)),
            ("settling_time_s".into(), opt(s.settling_time_s)),
        ]),
        Some(AnalysisMetrics::CrossAxis(c)) => {
            lines.extend(c.iter().map(|(k, v)| (k.clone(), num(*v))));
        }
        Some(AnalysisMetrics::Allocation(a)) => lines.extend([
            (
                "loss_pinv_mean_w_per_ohm".into(),
                num(a.loss_pinv_mean_w_per_ohm),
            ),
            (
                "loss_basic_mean_w_per_ohm".into(),
                num(a.loss_basic_mean_w_per_ohm),
            ),
            (
                "pinv_lower_every_sample".into(),
                a.pinv_lower_every_sample.to_string(),
            ),
            (
                "zero_demand_samples".into(),
                a.zero_demand_samples.to_string(),
            ),
            (
                "pinv_lower_samples".into(),
                a.pinv_lower_samples.to_string(),
            ),
            ("compared_samples".into(), a.compared_samples.to_string()),
            (
                "max_loss_ratio_pinv_over_basic".into(),
                num(a.max_loss_ratio_pinv_over_basic),
            ),
        ]),
    }
    lines.push(("wall_s".into(), num(m.wall_s)));
    lines.push(("sim_s_per_wall_s".into(), num(m.sim_s_per_wall_s)));
    for (k, v) in &lines {
        writeln!(out, "{k:<34} {v}")?;
    }
    writeln!(out, "runs:")?;
    writeln!(
        out,
        "  {:<14}{:>12}{:>14}{:>14}{:>8}{:>12}  digest",
        "name", "sim [s]", "max r [m]", "max tilt", "ok", "× realtime"
    )?;
    for r in &m.runs {
        writeln!(
            out,
            "  {:<14}{:>12.3}{:>14.4e}{:>14.4e}{:>8}{:>12.1}  {}",
            r.name,
            r.simulated_s,
            r.max_radial_displacement_m,
            r.max_tilt_rad,
            r.within_limits,
            r.sim_s_per_wall_s,
            r.digest.get(..16).unwrap_or(&r.digest),
        )?;
    }
    Ok(())
}
