//! `timer`: how close to the machine's limit is the project's periodic loop?
//!
//! Question: at 10 kHz, how late does the project's `PeriodicTimer` wake up with each
//! wait strategy (sleep, hybrid, spin), compared with a plain
//! `clock_nanosleep(TIMER_ABSTIME)` loop and with `cyclictest` (rt-tests) on the same
//! core for the same time? Jitter is wake-up time minus scheduled deadline.
//!
//! Every case runs pinned to `--core` at SCHED_FIFO `--priority` (where permitted),
//! one after the other. `spin` busy-waits 100 %: under SCHED_FIFO the kernel's RT
//! throttling (sched_rt_runtime_us) stalls it for 50 ms every second, which shows in
//! its maximum — that is the point of measuring it.
//!
//! ```text
//! cargo run --release -p maglev-bench --bin timer -- [--seconds 10] [--core 1] [--priority 80] [--json timer.json]
//! ```

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use maglev_bench::{header, hist, machine, pct, row, setup_thread, write_json};
use maglev_runtime::clock::sleep_until_ns;
use maglev_runtime::{Percentiles, PeriodicTimer, WaitKind, WaitStrategy, now_ns};
use serde_json::{Value, json};

/// Periodic-loop jitter benchmark.
#[derive(Debug, Parser)]
#[command(about)]
struct Args {
    /// Seconds per case.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Period, µs.
    #[arg(long, default_value_t = 100)]
    period_us: u64,
    /// Core to pin to.
    #[arg(long, default_value_t = 1)]
    core: usize,
    /// SCHED_FIFO priority (0: SCHED_OTHER).
    #[arg(long, default_value_t = 80)]
    priority: u8,
    /// Busy-wait window of the hybrid strategy, µs.
    #[arg(long, default_value_t = 30)]
    spin_us: u64,
    /// Skip cyclictest even if installed.
    #[arg(long)]
    no_cyclictest: bool,
    /// Write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn project(kind: WaitKind, spin_us: u64, period_ns: u64, ticks: u64) -> Result<Percentiles> {
    let mut h = hist()?;
    let mut t = PeriodicTimer::new(
        now_ns() + 1_000_000,
        period_ns,
        WaitStrategy { kind, spin_us },
    );
    for _ in 0..ticks {
        let w = t.wait();
        h.record(w.jitter_ns());
    }
    Ok(h.summary())
}

fn plain_nanosleep(period_ns: u64, ticks: u64) -> Result<Percentiles> {
    let mut h = hist()?;
    let mut next = now_ns() + 1_000_000;
    for _ in 0..ticks {
        sleep_until_ns(next);
        h.record(now_ns().saturating_sub(next));
        next += period_ns;
    }
    Ok(h.summary())
}

/// cyclictest on the same core, period and priority: its percentiles (ns) and
/// command line, or `None` (not installed, or it failed: said on stderr).
fn cyclictest(a: &Args) -> Option<(Percentiles, String)> {
    let secs = a.seconds.ceil().max(1.0) as u64;
    match maglev_runtime::cyclictest::run(a.core, a.priority, a.period_us, secs) {
        Ok(c) => Some((c.percentiles(), c.command.clone())),
        Err(e) => {
            eprintln!("timer: {e}");
            None
        }
    }
}

fn main() -> Result<()> {
    let a = Args::parse();
    let period_ns = a.period_us * 1000;
    let ticks = (a.seconds * 1e9 / period_ns as f64) as u64;
    let rt = setup_thread("timer", Some(a.core), a.priority);
    println!(
        "periodic loop at {} Hz, {:.1} s per case on core {} ({rt})",
        1_000_000 / a.period_us.max(1),
        a.seconds,
        a.core
    );
    println!("{}", header("wait strategy (jitter = wake-up − deadline)"));
    let mut results: Vec<Value> = Vec::new();
    let mut emit = |name: &str, p: &Percentiles, note: &str| {
        println!("{}", row(name, p));
        results.push(json!({"case": name, "jitter": pct(p), "note": note}));
    };
    let sleep = project(WaitKind::Sleep, 0, period_ns, ticks)?;
    emit(
        "maglev PeriodicTimer, sleep",
        &sleep,
        "clock_nanosleep(TIMER_ABSTIME) to the deadline",
    );
    let hybrid = project(WaitKind::Hybrid, a.spin_us, period_ns, ticks)?;
    emit(
        &format!("maglev PeriodicTimer, hybrid ({} µs spin)", a.spin_us),
        &hybrid,
        "sleep to the spin window, then busy-wait",
    );
    let spin = project(WaitKind::Spin, 0, period_ns, ticks)?;
    emit(
        "maglev PeriodicTimer, spin",
        &spin,
        "busy-wait; RT throttling applies under SCHED_FIFO",
    );
    let plain = plain_nanosleep(period_ns, ticks)?;
    emit(
        "plain clock_nanosleep loop",
        &plain,
        "the minimal absolute-deadline loop",
    );
    let cyc = if a.no_cyclictest {
        None
    } else {
        cyclictest(&a)
    };
    let mut ratios = json!(null);
    match &cyc {
        Some((p, cmd)) => {
            emit("cyclictest (same core, same period)", p, cmd);
            let r = |x: u64, y: u64| {
                if y > 0 {
                    json!(x as f64 / y as f64)
                } else {
                    json!(null)
                }
            };
            ratios = json!({
                "sleep": {"p99": r(sleep.p99, p.p99), "p999": r(sleep.p999, p.p999)},
                "hybrid": {"p99": r(hybrid.p99, p.p99), "p999": r(hybrid.p999, p.p999)},
                "plain": {"p99": r(plain.p99, p.p99), "p999": r(plain.p999, p.p999)},
            });
            println!("\nratio to cyclictest (project / machine limit): {ratios}");
        }
        None => println!("\ncyclictest not run (not installed, not permitted, or --no-cyclictest)"),
    }
    if let Some(path) = &a.json {
        write_json(
            path,
            &json!({"benchmark": "timer", "machine": machine(), "seconds": a.seconds, "period_us": a.period_us,
                    "core": a.core, "priority": a.priority, "rt": rt, "results": results,
                    "ratio_to_cyclictest": ratios}),
        )?;
    }
    Ok(())
}
