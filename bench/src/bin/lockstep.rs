//! `lockstep`: how fast does a lockstep run go, and can the host change it?
//!
//! Question: simulated seconds per wall second of `maglev run --mode lockstep`
//! (without and with the logger) against `maglev simulate` of the same scenario
//! and length (whole process), measured in one invocation; the same run with
//! `--busy` SCHED_OTHER busy loops on the host; and the digest of a run whose
//! controller is SIGSTOPped for `--stop-s` in the middle. Every lockstep digest
//! must equal the unloaded one. Prints a table and writes JSON.
//!
//! ```text
//! ./target/release/lockstep [--seconds 20] [--busy 3] [--stop-s 3] [--json lockstep.json]
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use serde_json::{Value, json};

/// Lockstep speed and determinism benchmark.
#[derive(Debug, Parser)]
#[command(about)]
struct Args {
    /// Simulated seconds of every run (`--duration`).
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// SCHED_OTHER busy loops for the loaded case.
    #[arg(long, default_value_t = 3)]
    busy: usize,
    /// How long the controller is SIGSTOPped in the stopped case, s (0 skips it).
    #[arg(long, default_value_t = 3.0)]
    stop_s: f64,
    /// Write the results as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// One lockstep run's figures.
#[derive(Debug, Clone)]
struct Run {
    /// The plant loop's simulated seconds per wall second (the report's).
    sim_per_wall: f64,
    /// Simulated seconds per wall second of the whole `maglev run`.
    whole: f64,
    digest: String,
    sleeps: u64,
    longest_wait_s: f64,
}

fn bin(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    Ok(exe.parent().context("exe folder")?.join(name))
}

/// `maglev run --mode lockstep --duration S` (and `extra`), its report's figures.
/// While it runs, `during` gets its child process.
fn lockstep(
    seconds: f64,
    extra: &[&str],
    during: &mut dyn FnMut(&mut std::process::Child, &Path) -> Result<()>,
) -> Result<Run> {
    let out = bin("maglev")?.parent().context("bin folder")?.join(format!(
        "bench-ls-{}-{}",
        std::process::id(),
        maglev_runtime::now_ns()
    ));
    let start = Instant::now();
    let mut child = std::process::Command::new(bin("maglev")?)
        .args(["run", "--json", "--mode", "lockstep", "--duration"])
        .arg(seconds.to_string())
        .arg("--out")
        .arg(&out)
        .args(extra)
        .stdout(std::process::Stdio::null())
        .spawn()
        .context("starting maglev run")?;
    during(&mut child, &out)?;
    let status = child.wait()?;
    let whole_s = start.elapsed().as_secs_f64();
    if !status.success() {
        bail!("maglev run --mode lockstep {extra:?} failed: {status}");
    }
    let r: Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json"))?)?;
    std::fs::remove_dir_all(&out).with_context(|| format!("removing {}", out.display()))?;
    Ok(Run {
        sim_per_wall: r["sim_s_per_wall_s"].as_f64().unwrap_or(f64::NAN),
        whole: seconds / whole_s,
        digest: r["digest"].as_str().unwrap_or("").to_string(),
        sleeps: r["handoff_sleeps"].as_u64().unwrap_or(0),
        longest_wait_s: r["longest_wait_s"].as_f64().unwrap_or(f64::NAN),
    })
}

fn nothing(_: &mut std::process::Child, _: &Path) -> Result<()> {
    Ok(())
}

/// Simulated seconds per wall second of the whole `maglev simulate` process.
fn simulate(seconds: f64) -> Result<f64> {
    let start = Instant::now();
    let status = std::process::Command::new(bin("maglev")?)
        .args([
            "simulate",
            "--json",
            "--scenario",
            "dynamic-environment",
            "--duration",
        ])
        .arg(seconds.to_string())
        .stdout(std::process::Stdio::null())
        .status()
        .context("running maglev simulate")?;
    if !status.success() {
        bail!("maglev simulate failed: {status}");
    }
    Ok(seconds / start.elapsed().as_secs_f64())
}

/// Runs `f` with `n` threads spinning at SCHED_OTHER, unpinned.
fn loaded<T>(n: usize, f: impl FnOnce() -> T) -> T {
    let stop = Arc::new(AtomicBool::new(false));
    let spinners: Vec<_> = (0..n)
        .map(|_| {
            let stop = Arc::clone(&stop);
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    std::hint::spin_loop();
                }
            })
        })
        .collect();
    let v = f();
    stop.store(true, Ordering::Relaxed);
    for s in spinners {
        let _ = s.join();
    }
    v
}

/// Stops the controller (whose pid it wrote into `pidfile`) for `stop_s` once it
/// has run a little.
fn stop_controller(pidfile: &Path, stop_s: f64) -> Result<()> {
    let deadline = Instant::now() + Duration::from_secs(30);
    let pid = loop {
        if let Ok(t) = std::fs::read_to_string(pidfile)
            && let Ok(p) = t.trim().parse::<i32>()
        {
            break p;
        }
        if Instant::now() > deadline {
            bail!("the controller never wrote {}", pidfile.display());
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    std::thread::sleep(Duration::from_millis(400));
    // SAFETY: signals to the benchmark's own grandchild, by pid.
    #[allow(unsafe_code)]
    unsafe {
        libc::kill(pid, libc::SIGSTOP);
    }
    std::thread::sleep(Duration::from_secs_f64(stop_s));
    // SAFETY: as above.
    #[allow(unsafe_code)]
    unsafe {
        libc::kill(pid, libc::SIGCONT);
    }
    Ok(())
}

fn main() -> Result<()> {
    let args = Args::parse();
    let s = args.seconds;
    println!("lockstep: {s} s simulated per run, dynamic-environment, seed 1");
    let sim = simulate(s)?;
    let bare = lockstep(s, &["--no-logger"], &mut nothing)?;
    let logged = lockstep(s, &[], &mut nothing)?;
    let busy = loaded(args.busy, || lockstep(s, &["--no-logger"], &mut nothing))?;
    let stopped = if args.stop_s > 0.0 {
        let pidfile = std::env::temp_dir().join(format!("bench-ls-ctl-{}", std::process::id()));
        let _ = std::fs::remove_file(&pidfile);
        let ctl = format!(
            "sh -c 'echo $$ > {}; exec {} controller'",
            pidfile.display(),
            bin("maglev")?.display()
        );
        let r = lockstep(
            s,
            &["--no-logger", "--controller-cmd", &ctl],
            &mut |_, _| stop_controller(&pidfile, args.stop_s),
        )?;
        let _ = std::fs::remove_file(&pidfile);
        Some(r)
    } else {
        None
    };
    println!(
        "{:<44}{:>12}{:>12}{:>10}{:>10}{:>12}",
        "case", "sim s/wall", "× simulate", "digest", "sleeps", "longest s"
    );
    println!(
        "{:<44}{sim:>12.2}{:>12}",
        "maglev simulate (whole process)", "1.00"
    );
    let busy_label = format!("lockstep --no-logger, {} busy loops", args.busy);
    let mut cases = vec![
        ("lockstep --no-logger", &bare),
        ("lockstep, logging all", &logged),
        (busy_label.as_str(), &busy),
    ];
    if let Some(r) = &stopped {
        cases.push(("lockstep --no-logger, controller SIGSTOPped", r));
    }
    let mut rows = Vec::new();
    for (label, r) in &cases {
        let same = r.digest == bare.digest && !r.digest.is_empty();
        println!(
            "{label:<44}{:>12.2}{:>12.2}{:>10}{:>10}{:>12.3}",
            r.sim_per_wall,
            r.sim_per_wall / sim,
            if same { "equal" } else { "DIFFERS" },
            r.sleeps,
            r.longest_wait_s
        );
        rows.push(json!({
            "case": label,
            "sim_s_per_wall_s": r.sim_per_wall,
            "whole_process_sim_s_per_wall_s": r.whole,
            "ratio_to_simulate": r.sim_per_wall / sim,
            "digest": r.digest,
            "digest_equal": same,
            "handoff_sleeps": r.sleeps,
            "longest_wait_s": r.longest_wait_s,
        }));
    }
    println!(
        "loaded ÷ unloaded: {:.2}; whole process, no logger ÷ simulate: {:.2}",
        busy.sim_per_wall / bare.sim_per_wall,
        bare.whole / sim
    );
    if let Some(path) = &args.json {
        maglev_bench::write_json(
            path,
            &json!({
                "machine": maglev_bench::machine(),
                "seconds": s,
                "busy_loops": args.busy,
                "stop_s": args.stop_s,
                "simulate_sim_s_per_wall_s": sim,
                "cases": rows,
            }),
        )?;
    }
    Ok(())
}
