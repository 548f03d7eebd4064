//! `plant`: how fast is the plant model?
//!
//! Question: how many RK4 steps per second does the plant integrate on one core, how
//! many simulated seconds per wall-clock second does the in-process closed loop reach
//! on a scenario, and how many does the lockstep run across processes
//! (`maglev run --mode lockstep`, plant, controller and logger over iceoryx2)? Prints
//! a table and writes JSON.
//!
//! ```text
//! cargo run --release -p maglev-bench --bin plant -- [--seconds 5] [--scenario dynamic-environment] [--lockstep-seconds 20] [--json out.json]
//! ```

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use maglev_plant::{Plant, PlantConfig};
use maglev_sim::closed_loop::run_closed_loop;
use maglev_sim::scenario::Scenario;
use maglev_types::ActuatorCommand;
use serde_json::json;

/// Plant throughput benchmark.
#[derive(Debug, Parser)]
#[command(about)]
struct Args {
    /// Simulated seconds of plant-only integration per case.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Scenario for the closed-loop figure.
    #[arg(long, default_value = "dynamic-environment")]
    scenario: String,
    /// Simulated seconds of the lockstep run across processes (0 skips it).
    #[arg(long, default_value_t = 20.0)]
    lockstep_seconds: f64,
    /// Write the results as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Simulated seconds per wall second of `maglev run --mode lockstep`, with the
/// logger recording every sample or without a logger. The run folder is removed
/// afterwards (a full-rate MCAP is about 6 MB per simulated second).
fn lockstep(seconds: f64, logger: bool) -> Result<Option<f64>> {
    if seconds <= 0.0 {
        return Ok(None);
    }
    let exe = std::env::current_exe()?;
    let dir = exe.parent().context("exe folder")?;
    let out = dir.join(format!("bench-lockstep-{}-{logger}", std::process::id()));
    let mut cmd = std::process::Command::new(dir.join("maglev"));
    if !logger {
        cmd.arg("run").arg("--no-logger");
    } else {
        cmd.arg("run");
    }
    let status = cmd
        .args([
            "--json",
            "--mode",
            "lockstep",
            "--duration",
            &seconds.to_string(),
            "--out",
        ])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .context("running maglev run --mode lockstep")?;
    if !status.success() {
        anyhow::bail!("maglev run --mode lockstep failed: {status}");
    }
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json"))?)?;
    std::fs::remove_dir_all(&out).with_context(|| format!("removing {}", out.display()))?;
    Ok(r["sim_s_per_wall_s"].as_f64())
}

/// RK4 steps per wall second of the plant alone, holding a levitating command.
fn plant_only(cfg: &PlantConfig, seconds: f64) -> Result<(f64, u64)> {
    let mut plant = Plant::new(cfg, 1).context("building the plant")?;
    let cmd = ActuatorCommand {
        axial_imbalance_a: cfg.rotor.mass_kg * cfg.gravity_m_s2 / plant.stator().axial_n_per_a,
        ..ActuatorCommand::default()
    };
    let ticks = (seconds * cfg.control_rate_hz) as u64;
    let start = Instant::now();
    for _ in 0..ticks {
        plant.apply(black_box(&cmd));
        plant.advance();
    }
    let wall = start.elapsed().as_secs_f64();
    black_box(plant.truth());
    let steps = ticks * u64::from(cfg.substeps);
    Ok((steps as f64 / wall, steps))
}

fn main() -> Result<()> {
    let args = Args::parse();
    let quiet = PlantConfig::default();
    let mut disturbed = PlantConfig::default();
    disturbed.disturbance.force_amplitude_n = 83.0;
    disturbed.disturbance.torque_amplitude_nm = 41.0;
    let (quiet_rate, quiet_steps) = plant_only(&quiet, args.seconds)?;
    let (dist_rate, dist_steps) = plant_only(&disturbed, args.seconds)?;
    // Held open loop, the disturbed rotor lands on its backup bearings and the
    // contact model runs; without them it flies through the stator, as the model
    // did before the bearings existed (the figure to compare with older builds).
    let mut free = disturbed;
    free.touchdown.enabled = false;
    let (free_rate, _) = plant_only(&free, args.seconds)?;
    // Levitated, the bearings never touch: what their check costs.
    let mut quiet_free = quiet;
    quiet_free.touchdown.enabled = false;
    let (quiet_free_rate, _) = plant_only(&quiet_free, args.seconds)?;
    let s = Scenario::resolve(&args.scenario)?;
    let mut loops = Vec::new();
    for spec in &s.runs {
        let ticks = (spec.duration_s * spec.plant.control_rate_hz).round() as u64;
        let r = run_closed_loop(&spec.name, &spec.plant, &spec.controller, s.seed, ticks, 0)?;
        loops.push((
            spec.name.clone(),
            r.ticks as f64 * r.period_s,
            r.wall_s,
            r.realtime_factor(),
        ));
    }
    let ls = lockstep(args.lockstep_seconds, true)?;
    let ls_bare = lockstep(args.lockstep_seconds, false)?;
    println!("plant model throughput (one core)");
    println!("{:<44}{:>16}{:>14}", "case", "RK4 steps/s", "steps");
    println!(
        "{:<44}{:>16.3e}{:>14}",
        "plant only, no disturbance", quiet_rate, quiet_steps
    );
    println!(
        "{:<44}{:>16.3e}{:>14}",
        "  the same without backup bearings", quiet_free_rate, quiet_steps
    );
    println!(
        "{:<44}{:>16.3e}{:>14}",
        "plant only, ±83 N / ±41 N·m disturbance", dist_rate, dist_steps
    );
    println!(
        "{:<44}{:>16.3e}{:>14}",
        "  the same without backup bearings", free_rate, dist_steps
    );
    println!();
    println!(
        "{:<44}{:>16}{:>14}",
        "closed loop in one process", "sim s / wall s", "sim s"
    );
    for (name, sim, _, f) in &loops {
        println!(
            "{:<44}{:>16.1}{:>14.1}",
            format!("{} / {name}", s.name),
            f,
            sim
        );
    }
    for (label, v) in [
        ("lockstep across processes, logging all", ls),
        ("lockstep across processes, no logger", ls_bare),
    ] {
        if let Some(f) = v {
            println!("{label:<44}{f:>16.1}{:>14.1}", args.lockstep_seconds);
        }
    }
    if let Some(path) = args.json {
        let doc = json!({
            "plant_only_steps_per_s": quiet_rate,
            "plant_only_disturbed_steps_per_s": dist_rate,
            "plant_only_disturbed_no_bearings_steps_per_s": free_rate,
            "plant_only_no_bearings_steps_per_s": quiet_free_rate,
            "lockstep_processes_sim_s_per_wall_s": ls,
            "lockstep_processes_no_logger_sim_s_per_wall_s": ls_bare,
            "lockstep_seconds": args.lockstep_seconds,
            "closed_loop": loops.iter().map(|(n, sim, wall, f)| json!({
                "scenario": s.name, "run": n, "simulated_s": sim, "wall_s": wall, "sim_s_per_wall_s": f
            })).collect::<Vec<_>>(),
        });
        maglev_runtime::files::write(&path, serde_json::to_string_pretty(&doc)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
