//! The `maglev` command line: argument types (clap) and the `run` entry point that
//! `main` calls, so tests can drive the CLI without a subprocess.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use maglev_plant::config::MachineGeometry;
use maglev_plant::{Coefficients, MachineCoefficients};
use serde_json::{Value, json};

use crate::metrics::scenario_metrics;
use crate::output::write_outputs;
use crate::scenario::{Scenario, builtin_names, scenario_dir};
use crate::sim::run_closed_loop;

/// maglev-rt: a real-time control testbed for the self-bearing cone-shaped
/// Lorentz-type flywheel machine.
#[derive(Debug, Parser)]
#[command(name = "maglev", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Inspect the machine model.
    #[command(subcommand)]
    Model(ModelCommand),
    /// Run a scenario's closed loop in one process, faster than real time and
    /// bit-exact for a seed.
    Simulate(SimulateArgs),
    /// List the built-in scenarios.
    Scenarios,
}

/// `maglev model …`
#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Print the strand and phase force/torque coefficients derived from the geometry
    /// (thesis Tables 5-8), in N·A⁻¹·T⁻¹ and N·m·A⁻¹·T⁻¹.
    Coefficients {
        /// Print JSON: {"strand":{"upper":[6],"lower":[6]},"phase":{"upper":{"A":[6],…},…}}
        /// with each array ordered K_Fx, K_Fy, K_Fz, K_τx, K_τy, K_τz.
        #[arg(long)]
        json: bool,
    },
}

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
    /// Override the simulated duration of every run, s.
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
}

/// Runs the CLI; returns the process exit code.
pub fn run(cli: Cli, out: &mut dyn Write) -> Result<u8> {
    match cli.command {
        Command::Model(ModelCommand::Coefficients { json }) => coefficients(json, out),
        Command::Simulate(args) => simulate(&args, out),
        Command::Scenarios => {
            let names = builtin_names();
            if names.is_empty() {
                bail!("no scenarios found in {}", scenario_dir().display());
            }
            for n in names {
                let s = Scenario::resolve(&n)?;
                writeln!(out, "{n:<22} {}", s.description)?;
            }
            Ok(0)
        }
    }
}

fn coefficients_json(c: &MachineCoefficients) -> Value {
    let unit = |u: &maglev_plant::coefficients::UnitCoefficients| json!({"A": u.phase[0].0, "B": u.phase[1].0, "C": u.phase[2].0});
    json!({
        "strand": {"upper": c.upper.strand.0, "lower": c.lower.strand.0},
        "phase": {"upper": unit(&c.upper), "lower": unit(&c.lower)},
    })
}

fn coefficients(as_json: bool, out: &mut dyn Write) -> Result<u8> {
    let c = MachineCoefficients::from_geometry(&MachineGeometry::default())
        .context("deriving the coefficients")?;
    if as_json {
        writeln!(
            out,
            "{}",
            serde_json::to_string_pretty(&coefficients_json(&c))?
        )?;
        return Ok(0);
    }
    let header = format!(
        "{:<10}{:>11}{:>11}{:>11}{:>11}{:>11}{:>11}",
        "", "K_Fx", "K_Fy", "K_Fz", "K_τx", "K_τy", "K_τz"
    );
    let row = |name: &str, k: &Coefficients| {
        let mut s = format!("{name:<10}");
        for v in k.0 {
            s.push_str(&format!("{:>11}", significant(v, 5)));
        }
        s
    };
    writeln!(
        out,
        "Force coefficients in N/(A·T), torque coefficients in N·m/(A·T)\n"
    )?;
    writeln!(
        out,
        "Table 5: one strand, upper unit (β = +40°, hc = 0.6 m)\n{header}"
    )?;
    writeln!(out, "{}", row("strand", &c.upper.strand))?;
    writeln!(out, "\nTable 6: phase totals, upper unit\n{header}")?;
    for (n, k) in ["A", "B", "C"].iter().zip(&c.upper.phase) {
        writeln!(out, "{}", row(n, k))?;
    }
    writeln!(
        out,
        "\nTable 7: one strand, lower unit (β = −40°, hc = 0.7 m)\n{header}"
    )?;
    writeln!(out, "{}", row("strand", &c.lower.strand))?;
    writeln!(out, "\nTable 8: phase totals, lower unit\n{header}")?;
    for (n, k) in ["A", "B", "C"].iter().zip(&c.lower.phase) {
        writeln!(out, "{}", row(n, k))?;
    }
    Ok(0)
}

/// `v` with `digits` significant digits, in plain decimal notation like the thesis.
fn significant(v: f64, digits: i32) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (digits - 1 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.decimals$}")
}

fn simulate(args: &SimulateArgs, out: &mut dyn Write) -> Result<u8> {
    let mut scenario = Scenario::resolve(&args.scenario)?;
    if let Some(d) = args.duration {
        if !(d > 0.0 && d.is_finite()) {
            bail!("--duration must be a positive number of seconds, got {d}");
        }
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

fn print_summary(m: &Value, out: &mut dyn Write) -> Result<()> {
    let Some(obj) = m.as_object() else {
        return Ok(());
    };
    for (k, v) in obj {
        match v {
            Value::Array(runs) => {
                writeln!(out, "runs:")?;
                writeln!(
                    out,
                    "  {:<14}{:>12}{:>14}{:>14}{:>8}{:>12}  digest",
                    "name", "sim [s]", "max r [m]", "max tilt", "ok", "× realtime"
                )?;
                for r in runs {
                    writeln!(
                        out,
                        "  {:<14}{:>12.3}{:>14.4e}{:>14.4e}{:>8}{:>12.1}  {}",
                        r["name"].as_str().unwrap_or("?"),
                        r["simulated_s"].as_f64().unwrap_or(f64::NAN),
                        r["max_radial_displacement_m"].as_f64().unwrap_or(f64::NAN),
                        r["max_tilt_rad"].as_f64().unwrap_or(f64::NAN),
                        r["within_limits"].as_bool().unwrap_or(false),
                        r["sim_s_per_wall_s"].as_f64().unwrap_or(f64::NAN),
                        &r["digest"].as_str().unwrap_or("")
                            [..16.min(r["digest"].as_str().unwrap_or("").len())],
                    )?;
                }
            }
            Value::Number(n) => {
                let f = n.as_f64().unwrap_or(f64::NAN);
                if n.is_u64() {
                    writeln!(out, "{k:<34} {n}")?;
                } else {
                    writeln!(out, "{k:<34} {f:.6e}")?;
                }
            }
            other => writeln!(out, "{k:<34} {other}")?,
        }
    }
    Ok(())
}
