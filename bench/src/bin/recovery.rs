//! `recovery`: how fast faults are seen and recovered from in `maglev run`.
//!
//! Questions: with `[run] controller_restart = "on-failure"`, how long from a
//! SIGKILL of the controller (realtime mode) to the plant seeing it lost, to the
//! restarted controller being bound, and to the rotor re-levitated (within 0.1 mm of
//! the centred pose for 50 ms)? And how long from a SIGKILL of the plant to the
//! controller's and the logger's watchdogs seeing it dead? Each trial is a real
//! `maglev run` (the binary next to this one); times are CLOCK_MONOTONIC (event
//! stamps in the recording) or Unix time (the watchdogs' stats) against the instant
//! of the kill.
//!
//! ```text
//! cargo run --release -p maglev-bench --bin recovery -- [--trials 5] [--json recovery.json]
//! ```

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use clap::Parser;
use maglev_bench::{machine, write_json};
use maglev_runtime::now_ns;
use serde_json::{Value, json};

/// Fault-recovery benchmark.
#[derive(Debug, Parser)]
#[command(about)]
struct Args {
    /// Trials of each fault.
    #[arg(long, default_value_t = 5)]
    trials: usize,
    /// Seconds into the run at which the fault is injected.
    #[arg(long, default_value_t = 1.0)]
    kill_after_s: f64,
    /// Folder for the runs (default: under target/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn unix_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

fn wait_bound(dir: &Path) -> Result<u32> {
    let start = Instant::now();
    loop {
        let log = std::fs::read_to_string(dir.join("plant.log")).unwrap_or_default();
        if let Some(tail) = log.rsplit("bound the controller pid ").next()
            && log.contains("bound the controller pid ")
        {
            let pid = tail
                .split(|c: char| !c.is_ascii_digit())
                .next()
                .and_then(|p| p.parse().ok())
                .context("controller pid in plant.log")?;
            return Ok(pid);
        }
        if start.elapsed() > Duration::from_secs(30) {
            bail!("the run in {} never bound a controller", dir.display());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn launch(maglev: &Path, dir: &Path, args: &[&str]) -> Result<Child> {
    Command::new(maglev)
        .args(["run", "--json", "--out"])
        .arg(dir)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .with_context(|| format!("running {}", maglev.display()))
}

fn kill(pid: u32) -> Result<()> {
    let ok = Command::new("kill")
        .args(["-KILL", &pid.to_string()])
        .status()?
        .success();
    if !ok {
        bail!("kill -KILL {pid} failed");
    }
    Ok(())
}

fn plant_pid(dir: &Path) -> Result<u32> {
    let pattern = format!("plant --config {}", dir.join("config.toml").display());
    let out = Command::new("pgrep").args(["-f", &pattern]).output()?;
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .next()
        .and_then(|p| p.parse().ok())
        .context("no plant process")
}

/// ms from `t0_ns` to the publish stamp of event `e`.
fn after_ms(e: Option<&maglev_types::Event>, t0_ns: u64) -> Option<f64> {
    let t = e?.publish_time_ns;
    Some((t as f64 - t0_ns as f64) * 1e-6)
}

fn stats(v: &[f64]) -> Value {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let pick = |q: f64| {
        s.get(((s.len() as f64 - 1.0) * q).round() as usize)
            .copied()
    };
    json!({"n": s.len(), "min": pick(0.0), "median": pick(0.5), "max": pick(1.0), "all": s})
}

fn main() -> Result<()> {
    let a = Args::parse();
    let exe = std::env::current_exe()?;
    let bin = exe.parent().context("exe folder")?;
    let maglev = bin.join("maglev");
    let root = a
        .out
        .clone()
        .unwrap_or_else(|| bin.join(format!("bench-recovery-{}", std::process::id())));
    maglev_runtime::files::dir(&root)?;
    let cfg = root.join("restart.toml");
    maglev_runtime::files::write(
        &cfg,
        "[run]\ncontroller_restart = \"on-failure\"\ncontroller_restart_max = 1\n",
    )?;
    let cfg = cfg.display().to_string();
    let wait = Duration::from_secs_f64(a.kill_after_s);

    let (mut lost, mut bound, mut relev_wall, mut relev_sim) = (vec![], vec![], vec![], vec![]);
    for t in 0..a.trials {
        let dir = root.join(format!("controller-{t}"));
        let mut child = launch(
            &maglev,
            &dir,
            &[
                "--duration",
                &format!("{}", a.kill_after_s + 2.0),
                "--config",
                &cfg,
            ],
        )?;
        let pid = wait_bound(&dir)?;
        std::thread::sleep(wait);
        let t_kill = now_ns();
        kill(pid)?;
        child.wait()?;
        let m = maglev_report::recording::read_mcap(
            &dir.join("run.mcap"),
            maglev_types::MachineKind::Cone,
            0,
        )?;
        let r: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("report.json"))?)?;
        if let Some(v) = after_ms(m.first_plant_events.get("controller_lost"), t_kill) {
            lost.push(v);
        }
        if let Some(v) = after_ms(m.last_plant_events.get("controller_bound"), t_kill) {
            bound.push(v);
        }
        if let Some(v) = after_ms(m.last_plant_events.get("relevitated"), t_kill) {
            relev_wall.push(v);
        }
        if let Some(v) = r["controller"]["relevitation_s"]
            .as_array()
            .and_then(|a| a.last())
            .and_then(Value::as_f64)
        {
            relev_sim.push(v * 1e3);
        }
        println!(
            "controller trial {t}: lost +{:?} ms, re-bound +{:?} ms, re-levitated +{:?} ms (wall), {:?} (sim s from the last command)",
            lost.last(),
            bound.last(),
            relev_wall.last(),
            r["controller"]["relevitation_s"]
        );
    }

    let (mut seen_ctl, mut seen_log) = (vec![], vec![]);
    for t in 0..a.trials {
        let dir = root.join(format!("plant-{t}"));
        let mut child = launch(&maglev, &dir, &["--duration", "600", "--mode", "lockstep"])?;
        wait_bound(&dir)?;
        std::thread::sleep(wait);
        let pid = plant_pid(&dir)?;
        let t_kill = unix_s();
        kill(pid)?;
        child.wait()?;
        for (svc, v) in [("controller", &mut seen_ctl), ("logger", &mut seen_log)] {
            let s: Value =
                serde_json::from_str(&std::fs::read_to_string(dir.join(format!("{svc}.json")))?)?;
            if let Some(at) = s["extra"]["plant_death_seen_unix_s"].as_f64() {
                v.push((at - t_kill) * 1e3);
            }
        }
        println!(
            "plant trial {t}: controller saw it +{:?} ms, logger +{:?} ms",
            seen_ctl.last(),
            seen_log.last()
        );
    }
    let out = json!({
        "machine": machine(),
        "trials": a.trials,
        "controller_sigkill_ms": {
            "plant_sees_it_lost": stats(&lost),
            "successor_bound": stats(&bound),
            "relevitated_wall": stats(&relev_wall),
            "relevitated_sim_from_last_command": stats(&relev_sim),
        },
        "plant_sigkill_ms": {
            "controller_watchdog": stats(&seen_ctl),
            "logger_watchdog": stats(&seen_log),
        },
    });
    println!("\n| after a SIGKILL of | what | n | min ms | median ms | max ms |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for (who, what, key) in [
        ("controller", "the plant sees it lost", "plant_sees_it_lost"),
        (
            "controller",
            "the restarted one is bound",
            "successor_bound",
        ),
        ("controller", "re-levitated (wall)", "relevitated_wall"),
        (
            "controller",
            "re-levitated (sim, from the last command)",
            "relevitated_sim_from_last_command",
        ),
    ] {
        let s = &out["controller_sigkill_ms"][key];
        println!(
            "| {who} | {what} | {} | {:.1} | {:.1} | {:.1} |",
            s["n"],
            s["min"].as_f64().unwrap_or(f64::NAN),
            s["median"].as_f64().unwrap_or(f64::NAN),
            s["max"].as_f64().unwrap_or(f64::NAN)
        );
    }
    for (what, key) in [
        ("the controller's watchdog sees it", "controller_watchdog"),
        ("the logger's watchdog sees it", "logger_watchdog"),
    ] {
        let s = &out["plant_sigkill_ms"][key];
        println!(
            "| plant | {what} | {} | {:.1} | {:.1} | {:.1} |",
            s["n"],
            s["min"].as_f64().unwrap_or(f64::NAN),
            s["median"].as_f64().unwrap_or(f64::NAN),
            s["max"].as_f64().unwrap_or(f64::NAN)
        );
    }
    if let Some(p) = &a.json {
        write_json(p, &out)?;
    }
    Ok(())
}
