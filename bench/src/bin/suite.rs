//! `suite`: every benchmark, briefly, into one folder.
//!
//! Runs the `transport`, `timer`, `loop`, `plant`, `bridge` and `lockstep` binaries (siblings of this one)
//! one after the other, each writing its JSON, then writes `results.md` (the tables),
//! `results.json` (everything) and PNG percentile plots into `--out`. `--brief` makes
//! every benchmark last about a second (what CI runs to prove they work); the default
//! lengths give stable figures.
//!
//! ```text
//! cargo run --release -p maglev-bench --bin suite -- --out bench-results [--brief]
//! ```

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use clap::Parser;
use maglev_bench::{machine, write_json};
use maglev_report::plot::{Line, percentile_plot};
use serde_json::{Value, json};

/// Runs all benchmarks.
#[derive(Debug, Parser)]
#[command(about)]
struct Args {
    /// Output folder.
    #[arg(long, default_value = "bench-results")]
    out: PathBuf,
    /// About one second per benchmark (CI).
    #[arg(long)]
    brief: bool,
}

fn run(exe_dir: &Path, name: &str, args: &[String], out: &Path) -> Result<Value> {
    let json_path = out.join(format!("{name}.json"));
    let log = maglev_runtime::files::create(&out.join(format!("{name}.txt")))?;
    let status = Command::new(exe_dir.join(name))
        .args(args)
        .arg("--json")
        .arg(&json_path)
        .stdout(log.try_clone()?)
        .stderr(log)
        .status()
        .with_context(|| format!("running {name}"))?;
    if !status.success() {
        bail!(
            "{name} failed ({status}); see {}",
            out.join(format!("{name}.txt")).display()
        );
    }
    Ok(serde_json::from_str(&std::fs::read_to_string(&json_path)?)?)
}

fn us(v: &Value) -> String {
    v.as_u64()
        .map_or("–".into(), |n| format!("{:.2}", n as f64 / 1000.0))
}

fn pct_row(m: &mut String, name: &str, p: &Value, extra: &str) {
    let _ = writeln!(
        m,
        "| {name} | {} | {} | {} | {} | {} | {} | {}{extra} |",
        us(&p["p50"]),
        us(&p["p90"]),
        us(&p["p99"]),
        us(&p["p999"]),
        us(&p["p9999"]),
        us(&p["max"]),
        p["count"]
    );
}

const PCT_HEAD: &str = "| case | p50 µs | p90 | p99 | p99.9 | p99.99 | max | n |\n| --- | --- | --- | --- | --- | --- | --- | --- |";

fn curve(label: &str, p: &Value) -> Line {
    let qs = [
        (0.5, "p50"),
        (0.9, "p90"),
        (0.99, "p99"),
        (0.999, "p999"),
        (0.9999, "p9999"),
    ];
    Line {
        label: label.to_string(),
        points: qs
            .iter()
            .filter_map(|(q, k)| {
                p[*k]
                    .as_u64()
                    .map(|v| (1.0 / (1.0 - q), (v.max(1)) as f64 / 1000.0))
            })
            .collect(),
    }
}

fn main() -> Result<()> {
    let a = Args::parse();
    maglev_runtime::files::dir(&a.out)?;
    let exe = std::env::current_exe()?;
    let dir = exe.parent().context("exe folder")?.to_path_buf();
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let bridge_args = if a.brief {
        s(&["--seconds", "0.5"])
    } else {
        s(&["--seconds", "5"])
    };
    let (transport_args, timer_args, loop_args, plant_args) = if a.brief {
        (
            s(&["--messages", "1000", "--interval-us", "50"]),
            s(&["--seconds", "1"]),
            s(&["--seconds", "1"]),
            s(&[
                "--seconds",
                "0.5",
                "--scenario",
                "step-position",
                "--lockstep-seconds",
                "1",
            ]),
        )
    } else {
        (
            s(&["--messages", "20000"]),
            s(&["--seconds", "10"]),
            s(&["--seconds", "10"]),
            s(&["--seconds", "5", "--lockstep-seconds", "20"]),
        )
    };
    let transport = run(&dir, "transport", &transport_args, &a.out)?;
    let timer = run(&dir, "timer", &timer_args, &a.out)?;
    let lp = run(&dir, "loop", &loop_args, &a.out)?;
    let plant = run(&dir, "plant", &plant_args, &a.out)?;
    let bridge = run(&dir, "bridge", &bridge_args, &a.out)?;
    let lockstep_args = if a.brief {
        s(&["--seconds", "0.5", "--busy", "1", "--stop-s", "0.2"])
    } else {
        s(&["--seconds", "20"])
    };
    let lockstep = run(&dir, "lockstep", &lockstep_args, &a.out)?;
    let m_json = machine();

    let mut m = String::new();
    let _ = writeln!(m, "# maglev-rt benchmark results\n");
    let _ = writeln!(
        m,
        "Machine: {} ({} cores), Linux {}, sched_rt_runtime_us {}, root: {}. Mode: {}.\n",
        m_json["cpu"].as_str().unwrap_or("?"),
        m_json["cores"],
        m_json["kernel"].as_str().unwrap_or("?"),
        m_json["sched_rt_runtime_us"].as_str().unwrap_or("?"),
        m_json["root"],
        if a.brief {
            "brief (about 1 s per benchmark: shape only, not stable figures)"
        } else {
            "full"
        }
    );
    let by_payload = transport_section(&mut m, &transport);
    let timer_lines = timer_section(&mut m, &timer);
    loop_section(&mut m, &lp);
    plant_section(&mut m, &plant);
    lockstep_section(&mut m, &lockstep);
    let bridge_lines = bridge_section(&mut m, &bridge);
    let mut figs = Vec::new();
    let path = a.out.join("bridge.png");
    percentile_plot(
        &path,
        "round trip through the bridge vs iceoryx2",
        &bridge_lines,
    )?;
    figs.push(path);
    for (payload, lines) in &by_payload {
        let path = a
            .out
            .join(format!("transport-{}.png", payload.replace(' ', "")));
        percentile_plot(&path, &format!("one-way latency, {payload} payload"), lines)?;
        figs.push(path);
    }
    let path = a.out.join("timer.png");
    percentile_plot(&path, "periodic loop jitter at 10 kHz", &timer_lines)?;
    figs.push(path);
    let path = a.out.join("loop.png");
    percentile_plot(
        &path,
        "closed loop of maglev run",
        &[
            curve("sensor → command", &lp["sensor_to_command"]),
            curve("controller compute + publish", &lp["controller_exec"]),
            curve("plant period jitter", &lp["plant_jitter"]),
        ],
    )?;
    figs.push(path);
    let _ = writeln!(m, "\n## Figures\n");
    for f in &figs {
        if let Some(n) = f.file_name().and_then(|n| n.to_str()) {
            let _ = writeln!(m, "![{n}]({n})\n");
        }
    }
    maglev_runtime::files::write(&a.out.join("results.md"), &m)?;
    write_json(
        &a.out.join("results.json"),
        &json!({"machine": m_json, "brief": a.brief, "transport": transport, "timer": timer, "loop": lp, "plant": plant, "bridge": bridge, "lockstep": lockstep}),
    )?;
    print!("{m}");
    Ok(())
}

/// The transport benchmark's table and ratios; its curves by payload.
fn transport_section(m: &mut String, transport: &Value) -> Vec<(String, Vec<Line>)> {
    let _ = writeln!(m, "## transport: one-way latency between two processes\n");
    let _ = writeln!(
        m,
        "Sender: {}. Receivers: busy-polling ones SCHED_OTHER (a 100 % spinning SCHED_FIFO thread is throttled), blocking ones at the sender's priority, on core 1.\n",
        transport["sender_rt"].as_str().unwrap_or("?")
    );
    let _ = writeln!(
        m,
        "| case | p50 µs | p90 | p99 | p99.9 | p99.99 | max | n | send call p50 µs | lost |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let results = transport["results"].as_array().cloned().unwrap_or_default();
    let mut by_payload: Vec<(String, Vec<Line>)> = Vec::new();
    for r in &results {
        let label = format!(
            "{} / {} B",
            r["transport"].as_str().unwrap_or("?"),
            r["bytes"]
        );
        let extra = format!(
            " | {} | {}",
            us(&r["send_cost"]["p50"]),
            r["lost"].as_u64().map_or("–".into(), |l| l.to_string())
        );
        pct_row(m, &label, &r["latency"], &extra);
        let key = format!("{} B", r["bytes"]);
        match by_payload.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(curve(r["transport"].as_str().unwrap_or("?"), &r["latency"])),
            None => by_payload.push((
                key,
                vec![curve(r["transport"].as_str().unwrap_or("?"), &r["latency"])],
            )),
        }
    }
    let _ = writeln!(
        m,
        "\nRatios, baseline ÷ iceoryx2 busy-poll, same payload (>1: iceoryx2 faster):\n"
    );
    let _ = writeln!(
        m,
        "| payload | baseline | p50 ratio | p99 ratio |\n| --- | --- | --- | --- |"
    );
    for r in &results {
        if r["transport"] == "iceoryx2-poll" {
            continue;
        }
        if let Some(base) = results
            .iter()
            .find(|x| x["transport"] == "iceoryx2-poll" && x["bytes"] == r["bytes"])
        {
            let ratio = |k: &str| match (r["latency"][k].as_f64(), base["latency"][k].as_f64()) {
                (Some(x), Some(y)) if y > 0.0 => format!("{:.1}", x / y),
                _ => "–".into(),
            };
            let _ = writeln!(
                m,
                "| {} B | {} | {} | {} |",
                r["bytes"],
                r["transport"].as_str().unwrap_or("?"),
                ratio("p50"),
                ratio("p99")
            );
        }
    }
    by_payload
}

/// The timer benchmark's table and its ratio to cyclictest; its curves.
fn timer_section(m: &mut String, timer: &Value) -> Vec<Line> {
    let _ = writeln!(
        m,
        "\n## timer: the periodic loop at 10 kHz against the machine's limit\n"
    );
    let _ = writeln!(
        m,
        "Core {}, priority {} ({}).\n",
        timer["core"],
        timer["priority"],
        timer["rt"].as_str().unwrap_or("?")
    );
    let _ = writeln!(m, "{PCT_HEAD}");
    let mut timer_lines = Vec::new();
    for r in timer["results"].as_array().cloned().unwrap_or_default() {
        pct_row(m, r["case"].as_str().unwrap_or("?"), &r["jitter"], "");
        timer_lines.push(curve(r["case"].as_str().unwrap_or("?"), &r["jitter"]));
    }
    match timer["ratio_to_cyclictest"].as_object() {
        Some(ratios) => {
            let _ = writeln!(
                m,
                "\nProject ÷ cyclictest (<1: the project's loop wakes closer to its deadline than cyclictest's sleep):\n"
            );
            let _ = writeln!(m, "| case | p99 ratio | p99.9 ratio |\n| --- | --- | --- |");
            for (case, r) in ratios {
                let f = |k: &str| r[k].as_f64().map_or("–".into(), |v| format!("{v:.3}"));
                let _ = writeln!(m, "| {case} | {} | {} |", f("p99"), f("p999"));
            }
            let _ = writeln!(m);
        }
        None => {
            let _ = writeln!(m, "\ncyclictest not installed: no ratio.\n");
        }
    }
    timer_lines
}

/// The closed-loop benchmark's table.
fn loop_section(m: &mut String, lp: &Value) {
    let _ = writeln!(m, "## loop: the closed loop of `maglev run`\n");
    let _ = writeln!(m, "{PCT_HEAD}");
    pct_row(
        m,
        "sensor → command (plant to plant)",
        &lp["sensor_to_command"],
        "",
    );
    pct_row(
        m,
        "controller compute + publish",
        &lp["controller_exec"],
        "",
    );
    pct_row(
        m,
        "controller frame receive latency",
        &lp["controller_receive"],
        "",
    );
    pct_row(m, "plant period jitter", &lp["plant_jitter"], "");
    let _ = writeln!(
        m,
        "\nPlant deadline misses {} of {} ticks; lost samples {}.\n",
        lp["deadline_misses"], lp["ticks"], lp["lost_samples"]
    );
}

/// The lockstep benchmark's table.
fn lockstep_section(m: &mut String, ls: &Value) {
    let _ = writeln!(
        m,
        "## lockstep: speed, load and a stopped controller ({} s simulated per run)\n",
        ls["seconds"]
    );
    let _ = writeln!(
        m,
        "| case | sim s / wall s | × simulate | digest | plant sleeps | longest wait s |\n| --- | --- | --- | --- | --- | --- |"
    );
    let _ = writeln!(
        m,
        "| maglev simulate (whole process) | {:.2} | 1 | | | |",
        ls["simulate_sim_s_per_wall_s"].as_f64().unwrap_or(0.0)
    );
    for c in ls["cases"].as_array().cloned().unwrap_or_default() {
        let _ = writeln!(
            m,
            "| {} | {:.2} | {:.2} | {} | {} | {:.3} |",
            c["case"].as_str().unwrap_or("?"),
            c["sim_s_per_wall_s"].as_f64().unwrap_or(0.0),
            c["ratio_to_simulate"].as_f64().unwrap_or(0.0),
            if c["digest_equal"] == true {
                "equal"
            } else {
                "DIFFERS"
            },
            c["handoff_sleeps"],
            c["longest_wait_s"].as_f64().unwrap_or(0.0)
        );
    }
    let _ = writeln!(m);
}

/// The plant throughput benchmark's table.
fn plant_section(m: &mut String, plant: &Value) {
    let _ = writeln!(m, "## plant: model throughput\n");
    let _ = writeln!(m, "| case | figure |\n| --- | --- |");
    let _ = writeln!(
        m,
        "| RK4 steps/s, plant only | {:.3e} |",
        plant["plant_only_steps_per_s"].as_f64().unwrap_or(0.0)
    );
    let _ = writeln!(
        m,
        "| RK4 steps/s, with disturbances | {:.3e} |",
        plant["plant_only_disturbed_steps_per_s"]
            .as_f64()
            .unwrap_or(0.0)
    );
    for c in plant["closed_loop"].as_array().cloned().unwrap_or_default() {
        let _ = writeln!(
            m,
            "| in-process closed loop, {} ({} s), sim s / wall s | {:.1} |",
            c["scenario"].as_str().unwrap_or("?"),
            c["simulated_s"],
            c["sim_s_per_wall_s"].as_f64().unwrap_or(0.0)
        );
    }
    for (key, what) in [
        (
            "lockstep_processes_sim_s_per_wall_s",
            "logger recording every sample",
        ),
        ("lockstep_processes_no_logger_sim_s_per_wall_s", "no logger"),
    ] {
        if let Some(f) = plant[key].as_f64() {
            let _ = writeln!(
                m,
                "| lockstep across processes, {what} ({} s), sim s / wall s | {f:.1} |",
                plant["lockstep_seconds"]
            );
        }
    }
}

/// The bridge benchmark's table; its round-trip curves.
fn bridge_section(m: &mut String, bridge: &Value) -> Vec<Line> {
    let _ = writeln!(
        m,
        "\n## bridge: frame → controller → command over Zenoh (two bridges, TCP localhost) next to iceoryx2\n"
    );
    let _ = writeln!(
        m,
        "A frame every {} µs; the built-in controller answers.\n",
        bridge["rate_hz"]
            .as_f64()
            .map_or("?".into(), |r| format!("{:.0}", 1e6 / r))
    );
    let _ = writeln!(m, "{PCT_HEAD}");
    let mut bridge_lines = Vec::new();
    for c in bridge["cases"].as_array().cloned().unwrap_or_default() {
        let path = c["path"].as_str().unwrap_or("?");
        for (k, what) in [
            ("there_ns", "there"),
            ("back_ns", "back"),
            ("round_trip_ns", "round trip"),
        ] {
            pct_row(m, &format!("{path}: {what}"), &c[k], "");
        }
        bridge_lines.push(curve(&format!("{path}: round trip"), &c["round_trip_ns"]));
        let _ = writeln!(
            m,
            "| {path}: frames answered | {} of {} | | | | | | |",
            c["answered"], c["sent"]
        );
    }
    bridge_lines
}
