//! `maglev model …`: the machine model as a controller sees it (the allocation)
//! and the stator's force and torque coefficients (thesis Tables 5-8).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;
use maglev_plant::config::MachineGeometry;
use maglev_plant::{Coefficients, MachineCoefficients};
use serde_json::{Value, json};

/// `maglev model …`
#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// The machine as a controller sees it: the pose formulas of the sensors, the
    /// allocation matrix (wrench [Fx, Fy, τx, τy] to the six currents), the axial
    /// gain (N per A of ΔI_P), the thermal current limit and the rotor's mass
    /// properties, from the [controller] nominal model of a run config (what a
    /// controller in another language needs; `maglev run` writes the same JSON to
    /// DIR/machine.json and passes its path in MAGLEV_MACHINE).
    Allocation {
        /// Print JSON (the default is a short table).
        #[arg(long)]
        json: bool,
        /// Run config whose [controller] table to use (default: deploy/default.toml
        /// if found, else the built-in defaults).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
    },
    /// Print the strand and phase force/torque coefficients derived from the geometry
    /// (thesis Tables 5-8), in N·A⁻¹·T⁻¹ and N·m·A⁻¹·T⁻¹.
    Coefficients {
        /// Print JSON: {"strand":{"upper":[6],"lower":[6]},"phase":{"upper":{"A":[6],…},…}}
        /// with each array ordered K_Fx, K_Fy, K_Fz, K_τx, K_τy, K_τz.
        #[arg(long)]
        json: bool,
    },
}

/// Runs `maglev model`.
pub fn run(c: ModelCommand, out: &mut dyn Write) -> Result<u8> {
    match c {
        ModelCommand::Coefficients { json } => coefficients(json, out),
        ModelCommand::Allocation { json, config } => allocation(json, config, out),
    }
}

fn allocation(as_json: bool, config: Option<PathBuf>, out: &mut dyn Write) -> Result<u8> {
    let resolved = maglev_sim::run::resolve(&maglev_sim::run::ConfigRequest {
        file: config,
        ..maglev_sim::run::ConfigRequest::default()
    })?;
    let c: maglev_controller::ControllerConfig = match resolved.machine {
        maglev_types::MachineKind::Cone => resolved.controller_config()?,
        #[allow(unreachable_patterns)]
        other => anyhow::bail!(
            "`maglev model allocation` is the cone machine's current allocation; the config's machine is {}",
            other.name()
        ),
    };
    let view = maglev_controller::MachineView::new(&c.nominal, c.allocation, c.current_limit_a)
        .context("building the nominal model")?;
    let j = view.to_json();
    if as_json {
        writeln!(out, "{}", serde_json::to_string_pretty(&j)?)?;
        return Ok(0);
    }
    writeln!(
        out,
        "allocation ({}): lateral currents [A] = M · [Fx N, Fy N, τx N·m, τy N·m]",
        j["allocation"]["method"].as_str().unwrap_or("?")
    )?;
    let names = maglev_types::CURRENT_NAMES;
    if let Some(rows) = j["allocation"]["matrix_a_per_demand"].as_array() {
        for (name, row) in names.iter().zip(rows) {
            let cells: Vec<String> = row
                .as_array()
                .map(|r| {
                    r.iter()
                        .map(|v| format!("{:>12.5e}", v.as_f64().unwrap_or(f64::NAN)))
                        .collect()
                })
                .unwrap_or_default();
            writeln!(out, "  {name:<4} {}", cells.join(" "))?;
        }
    }
    writeln!(
        out,
        "axial: ΔI_P [A] = Fz [N] / {:.5} N/A",
        view.axial_n_per_a()
    )?;
    writeln!(
        out,
        "thermal limit: {:.3} A per current ({})",
        view.current_limit_a(),
        j["limit_rule"].as_str().unwrap_or("")
    )?;
    writeln!(out, "rotor weight m·g: {:.4} N", view.weight_n())?;
    if let Some(p) = j["sensors"]["pose"].as_array() {
        writeln!(out, "pose from the sensors:")?;
        for l in p {
            writeln!(out, "  {}", l.as_str().unwrap_or(""))?;
        }
    }
    Ok(0)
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
