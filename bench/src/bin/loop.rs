//! `loop`: latency of the real closed loop and the controller's compute time.
//!
//! Question: in `maglev run` (plant, controller and logger as three processes over
//! iceoryx2, pinned, SCHED_FIFO where permitted), how long from the plant publishing
//! a sensor frame to the plant holding the answering command, and how long does the
//! controller take from frame receipt to command published? Runs the real launcher
//! (the `maglev` binary next to this one) and reads its report.
//!
//! ```text
//! cargo run --release -p maglev-bench --bin loop -- [--seconds 10] [--json loop.json]
//! ```

use std::path::PathBuf;
use std::process::Command;

use anyhow::{Context, Result, bail};
use clap::Parser;
use maglev_bench::{header, machine, write_json};
use serde_json::{Value, json};

/// Closed-loop latency benchmark.
#[derive(Debug, Parser)]
#[command(about)]
struct Args {
    /// Simulated (= wall, realtime mode) seconds.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Run folder (default: a temporary one under target/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn main() -> Result<()> {
    let a = Args::parse();
    let exe = std::env::current_exe()?;
    let dir = exe.parent().context("exe folder")?;
    let maglev = dir.join("maglev");
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| dir.join(format!("bench-loop-{}", std::process::id())));
    let status = Command::new(&maglev)
        .args([
            "run",
            "--json",
            "--duration",
            &a.seconds.to_string(),
            "--out",
        ])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .with_context(|| format!("running {}", maglev.display()))?;
    if !status.success() {
        bail!("maglev run failed: {status}");
    }
    let r: Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json"))?)?;
    let us = |v: &Value| {
        v.as_u64()
            .map_or("-".into(), |n| format!("{:>9.2}", n as f64 / 1000.0))
    };
    println!(
        "closed loop of `maglev run`, {} s realtime, report in {}",
        a.seconds,
        out.display()
    );
    println!("{}", header("quantity"));
    let rows = [
        (
            "sensor → command (plant to plant)",
            &r["closed_loop"]["sensor_to_command_ns"],
        ),
        (
            "controller compute + publish",
            &r["services"]["controller"]["exec_ns"],
        ),
        (
            "controller frame receive latency",
            &r["services"]["controller"]["period_jitter_ns"],
        ),
        (
            "plant period jitter",
            &r["services"]["plant"]["period_jitter_ns"],
        ),
        ("plant execution time", &r["services"]["plant"]["exec_ns"]),
    ];
    for (name, p) in rows {
        println!(
            "{name:<44}{}{}{}{}{}{}{:>10}",
            us(&p["p50"]),
            us(&p["p90"]),
            us(&p["p99"]),
            us(&p["p999"]),
            us(&p["p9999"]),
            us(&p["max"]),
            p["count"]
        );
    }
    println!(
        "deadline misses: plant {} of {}; lost samples {}",
        r["services"]["plant"]["deadline_misses"],
        r["services"]["plant"]["ticks"],
        r["lost_samples"]
    );
    if let Some(path) = &a.json {
        write_json(
            path,
            &json!({"benchmark": "loop", "machine": machine(), "seconds": a.seconds,
                    "sensor_to_command": r["closed_loop"]["sensor_to_command_ns"],
                    "controller_exec": r["services"]["controller"]["exec_ns"],
                    "controller_receive": r["services"]["controller"]["period_jitter_ns"],
                    "plant_jitter": r["services"]["plant"]["period_jitter_ns"],
                    "plant_exec": r["services"]["plant"]["exec_ns"],
                    "deadline_misses": r["services"]["plant"]["deadline_misses"],
                    "ticks": r["services"]["plant"]["ticks"],
                    "lost_samples": r["lost_samples"], "report": out.join("report.json")}),
        )?;
    }
    Ok(())
}
