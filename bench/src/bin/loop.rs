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
//!
//! With `--against OTHER/maglev --rounds N` it runs this build and another one
//! in turn, N rounds (so host noise that drifts over time falls on both), and
//! prints their percentiles side by side: the cost of a change on the hot path,
//! measured in one invocation.
//!
//! With `--shadows 0,1,2` it runs the built-in with that many built-in shadows
//! (`--shadow-cmd builtin`, each on the controller's core and priority), in
//! turn for `--rounds` rounds: the cost of a shadow to the plant and to the
//! active controller's round trip.
//!
//! With `--runners` it runs the thesis PID under each runner (built in, the C
//! ABI's `examples/c/pid.c`, the Python SDK's `examples/python/pid.py`), in
//! turn for `--rounds` rounds: what each runner costs the round trip.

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
    /// Another build's `maglev` to compare with, run in turn with this one.
    #[arg(long, value_name = "PATH")]
    against: Option<PathBuf>,
    /// Rounds of the comparison (each runs both builds once).
    #[arg(long, default_value_t = 3)]
    rounds: u32,
    /// Shadow counts to compare (each a run with that many built-in shadows).
    #[arg(
        long,
        value_name = "N,N,...",
        value_delimiter = ',',
        conflicts_with = "against"
    )]
    shadows: Vec<u32>,
    /// Compare the runners: the thesis PID built in, through the C ABI
    /// (libmaglev_c.so) and through the Python SDK, in turn for `--rounds`.
    #[arg(long, conflicts_with_all = ["against", "shadows"])]
    runners: bool,
}

/// Runs `maglev run` of `maglev` for `seconds` into `out`; its report.
fn run_once(maglev: &std::path::Path, seconds: f64, out: &std::path::Path) -> Result<Value> {
    run_with(maglev, seconds, out, &[])
}

/// [`run_once`] with extra arguments of `maglev run`.
fn run_with(
    maglev: &std::path::Path,
    seconds: f64,
    out: &std::path::Path,
    extra: &[&str],
) -> Result<Value> {
    let status = Command::new(maglev)
        .args(["run", "--json", "--duration", &seconds.to_string(), "--out"])
        .arg(out)
        .args(extra)
        .stdout(std::process::Stdio::null())
        .status()
        .with_context(|| format!("running {}", maglev.display()))?;
    if !status.success() {
        bail!("{} run failed: {status}", maglev.display());
    }
    Ok(serde_json::from_str(&std::fs::read_to_string(
        out.join("report.json"),
    )?)?)
}

/// `--shadows`: the built-in with each count of built-in shadows, in turn; the
/// medians of their rounds side by side.
fn shadows(a: &Args, maglev: &std::path::Path, dir: &std::path::Path) -> Result<()> {
    let mut runs: Vec<Vec<Value>> = vec![Vec::new(); a.shadows.len()];
    for round in 0..a.rounds {
        for (i, &n) in a.shadows.iter().enumerate() {
            let out = dir.join(format!("bench-shadows-{}-{round}-{n}", std::process::id()));
            let extra: Vec<&str> = (0..n).flat_map(|_| ["--shadow-cmd", "builtin"]).collect();
            let r = run_with(maglev, a.seconds, &out, &extra)?;
            let mut f = figures(&r);
            f["shadow_late"] = r["peers"]
                .as_array()
                .map_or(0, |p| {
                    p.iter().filter_map(|p| p["late"].as_u64()).sum::<u64>()
                })
                .into();
            f["shadow_missed"] = r["peers"]
                .as_array()
                .map_or(0, |p| {
                    p.iter().filter_map(|p| p["missed"].as_u64()).sum::<u64>()
                })
                .into();
            runs[i].push(f);
        }
    }
    let title = format!(
        "`maglev run`, {} s realtime, the built-in with N built-in shadows, {} rounds, in turn; medians over rounds (µs, counts)",
        a.seconds, a.rounds
    );
    let columns: Vec<String> = a.shadows.iter().map(|n| format!("{n} shadows")).collect();
    let quantities: Vec<Quantity> = COMPARED
        .iter()
        .map(|&(name, k, p)| (name, k, Some(p)))
        .chain([
            ("sensor → command p99.9", "round_trip", Some("p999")),
            ("plant deadline misses", "misses", None),
            ("shadow answers late", "shadow_late", None),
            ("shadow ticks missed", "shadow_missed", None),
        ])
        .collect();
    let rows = medians_table(&title, &columns, &runs, &quantities);
    if let Some(path) = &a.json {
        write_json(
            path,
            &json!({"benchmark": "loop --shadows", "machine": machine(), "seconds": a.seconds,
                    "rounds": a.rounds, "shadows": a.shadows, "medians": rows, "runs": runs}),
        )?;
    }
    Ok(())
}

/// One row of a medians table: (name, figure key, percentile key or none for a count).
type Quantity = (&'static str, &'static str, Option<&'static str>);

/// Prints `title` and one row per quantity, one column per set of runs (the
/// median over its rounds: µs for a percentile, the count otherwise); the rows
/// as JSON.
fn medians_table(
    title: &str,
    columns: &[String],
    runs: &[Vec<Value>],
    quantities: &[Quantity],
) -> Vec<Value> {
    let median = |v: &[Value], k: &str, p: Option<&str>| {
        let mut x: Vec<u64> = v
            .iter()
            .filter_map(|r| p.map_or(&r[k], |p| &r[k][p]).as_u64())
            .collect();
        x.sort_unstable();
        x.get(x.len() / 2).copied()
    };
    println!("{title}");
    print!("{:<32}", "quantity");
    for c in columns {
        print!("{c:>14}");
    }
    println!();
    let mut rows = Vec::new();
    for &(name, k, p) in quantities {
        print!("{name:<32}");
        let mut row = Vec::new();
        for r in runs {
            let m = median(r, k, p);
            let text = match (m, p) {
                (None, _) => "-".into(),
                (Some(v), Some(_)) => format!("{:.2}", v as f64 / 1e3),
                (Some(v), None) => v.to_string(),
            };
            print!("{text:>14}");
            row.push(m);
        }
        println!();
        rows.push(json!({"quantity": name, "medians": row}));
    }
    rows
}

/// `--runners`: the thesis PID under each runner, the built-in, the C ABI
/// (examples/c/pid.c, compiled here against libmaglev_c.so) and the Python
/// SDK (examples/python/pid.py with `$MAGLEV_PYTHON`, else `python3`), in turn
/// for `--rounds` rounds.
fn runners(a: &Args, maglev: &std::path::Path, dir: &std::path::Path) -> Result<()> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let c_pid = dir.join(format!("bench-c-pid-{}", std::process::id()));
    let status = Command::new("cc")
        .args(["-std=c99", "-O2", "-ffp-contract=off", "-I"])
        .arg(root.join("sdk/c"))
        .arg(root.join("examples/c/pid.c"))
        .arg(format!("-L{}", dir.display()))
        .args([
            "-lmaglev_c",
            &format!("-Wl,-rpath,{}", dir.display()),
            "-lm",
            "-o",
        ])
        .arg(&c_pid)
        .status()
        .context("running cc (the C ABI PID)")?;
    if !status.success() {
        bail!(
            "cc failed on examples/c/pid.c ({status}): is libmaglev_c.so built (cargo build --release -p maglev-c)?"
        );
    }
    let py = std::env::var("MAGLEV_PYTHON").unwrap_or_else(|_| "python3".into());
    let py_pid = format!("'{py}' '{}'", root.join("examples/python/pid.py").display());
    let c_cmd = c_pid.display().to_string();
    let cases: [(&str, Option<&str>); 3] = [
        ("built-in", None),
        ("C ABI", Some(&c_cmd)),
        ("Python SDK", Some(&py_pid)),
    ];
    let mut runs: Vec<Vec<Value>> = vec![Vec::new(); cases.len()];
    for round in 0..a.rounds {
        for (i, (_, cmd)) in cases.iter().enumerate() {
            let out = dir.join(format!("bench-runners-{}-{round}-{i}", std::process::id()));
            let extra: Vec<&str> = cmd.iter().flat_map(|c| ["--controller-cmd", c]).collect();
            let r = run_with(maglev, a.seconds, &out, &extra)?;
            let mut f = figures(&r);
            f["exec"] = r["services"]["controller"]["exec_ns"].clone();
            f["runner"] = r["controller"]["runner"].clone();
            runs[i].push(f);
        }
    }
    let title = format!(
        "`maglev run`, {} s realtime, the thesis PID under each runner, {} rounds, in turn; medians over rounds (µs, counts)",
        a.seconds, a.rounds
    );
    let columns: Vec<String> = cases.iter().map(|(l, _)| (*l).to_string()).collect();
    let quantities: [Quantity; 7] = [
        ("sensor → command p50", "round_trip", Some("p50")),
        ("sensor → command p99", "round_trip", Some("p99")),
        ("sensor → command p99.9", "round_trip", Some("p999")),
        ("controller exec p50", "exec", Some("p50")),
        ("controller exec p99", "exec", Some("p99")),
        ("plant period jitter p99", "plant_jitter", Some("p99")),
        ("plant deadline misses", "misses", None),
    ];
    let rows = medians_table(&title, &columns, &runs, &quantities);
    if let Some(path) = &a.json {
        write_json(
            path,
            &json!({"benchmark": "loop --runners", "machine": machine(), "seconds": a.seconds,
                    "rounds": a.rounds, "runners": columns, "medians": rows, "runs": runs}),
        )?;
    }
    Ok(())
}

/// The figures compared, per run: (name, report path, percentile key).
const COMPARED: [(&str, &str, &str); 4] = [
    ("plant period jitter p99", "plant_jitter", "p99"),
    ("plant period jitter p99.9", "plant_jitter", "p999"),
    ("sensor → command p50", "round_trip", "p50"),
    ("sensor → command p99", "round_trip", "p99"),
];

fn figures(r: &Value) -> Value {
    json!({"plant_jitter": r["services"]["plant"]["period_jitter_ns"],
           "round_trip": r["closed_loop"]["sensor_to_command_ns"],
           "misses": r["services"]["plant"]["deadline_misses"]})
}

/// `--against`: both builds in turn, the medians of their rounds side by side.
fn compare(
    a: &Args,
    this: &std::path::Path,
    other: &std::path::Path,
    dir: &std::path::Path,
) -> Result<()> {
    let mut runs: [Vec<Value>; 2] = [Vec::new(), Vec::new()];
    for round in 0..a.rounds {
        for (i, bin) in [this, other].into_iter().enumerate() {
            let out = dir.join(format!("bench-loop-{}-{round}-{i}", std::process::id()));
            runs[i].push(figures(&run_once(bin, a.seconds, &out)?));
        }
    }
    let median = |v: &[Value], k: &str, p: &str| {
        let mut x: Vec<u64> = v.iter().filter_map(|r| r[k][p].as_u64()).collect();
        x.sort_unstable();
        x.get(x.len() / 2).copied()
    };
    println!(
        "`maglev run`, {} s realtime, {} rounds each, in turn; medians over rounds, µs",
        a.seconds, a.rounds
    );
    println!(
        "{:<30}{:>12}{:>12}{:>10}",
        "quantity", "this build", "other", "ratio"
    );
    let mut rows = Vec::new();
    for (name, k, p) in COMPARED {
        let (x, y) = (median(&runs[0], k, p), median(&runs[1], k, p));
        let us = |n: Option<u64>| n.map_or("-".into(), |n| format!("{:.2}", n as f64 / 1e3));
        let ratio = match (x, y) {
            (Some(x), Some(y)) if y > 0 => format!("{:.3}", x as f64 / y as f64),
            _ => "-".into(),
        };
        println!("{name:<30}{:>12}{:>12}{ratio:>10}", us(x), us(y));
        rows.push(json!({"quantity": name, "this_ns": x, "other_ns": y}));
    }
    if let Some(path) = &a.json {
        write_json(
            path,
            &json!({"benchmark": "loop --against", "machine": machine(), "seconds": a.seconds,
                    "rounds": a.rounds, "other": other, "medians": rows,
                    "this_runs": runs[0], "other_runs": runs[1]}),
        )?;
    }
    Ok(())
}

fn main() -> Result<()> {
    let a = Args::parse();
    let exe = std::env::current_exe()?;
    let dir = exe.parent().context("exe folder")?;
    let maglev = dir.join("maglev");
    if let Some(other) = &a.against {
        return compare(&a, &maglev, other, dir);
    }
    if !a.shadows.is_empty() {
        return shadows(&a, &maglev, dir);
    }
    if a.runners {
        return runners(&a, &maglev, dir);
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| dir.join(format!("bench-loop-{}", std::process::id())));
    let r = run_once(&maglev, a.seconds, &out)?;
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
