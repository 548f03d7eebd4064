//! # maglev-bench: shared helpers of the benchmark binaries
//!
//! Each binary in `src/bin/` answers one question, prints a table and writes JSON;
//! `suite` runs them all briefly and collects a markdown table, JSON and PNG
//! percentile plots. Benchmarks measure; they never pass or fail on timing.

use std::path::Path;

use anyhow::{Context, Result};
use maglev_runtime::{LatencyHist, Percentiles, RtSpec, rt};
use serde_json::{Value, json};

/// Percentiles as JSON (ns), the shape every benchmark writes.
pub fn pct(p: &Percentiles) -> Value {
    json!({"count": p.count, "p50": p.p50, "p90": p.p90, "p99": p.p99, "p999": p.p999,
           "p9999": p.p9999, "max": p.max, "min": p.min})
}

/// One table row: label then p50 p90 p99 p99.9 p99.99 max in µs.
pub fn row(label: &str, p: &Percentiles) -> String {
    let us = |v: u64| format!("{:>9.2}", v as f64 / 1000.0);
    format!(
        "{label:<44}{}{}{}{}{}{}{:>10}",
        us(p.p50),
        us(p.p90),
        us(p.p99),
        us(p.p999),
        us(p.p9999),
        us(p.max),
        p.count
    )
}

/// Header matching [`row`].
pub fn header(first: &str) -> String {
    format!(
        "{first:<44}{:>9}{:>9}{:>9}{:>9}{:>9}{:>9}{:>10}",
        "p50 µs", "p90", "p99", "p99.9", "p99.99", "max", "n"
    )
}

/// Pins the calling thread to `core` with SCHED_FIFO `priority` (0: normal) and
/// locked memory; returns a one-line description of what was granted.
pub fn setup_thread(who: &str, core: Option<usize>, priority: u8) -> String {
    let spec = RtSpec {
        core,
        priority,
        ..RtSpec::default()
    };
    match rt::apply(who, &spec, false) {
        Ok(g) => format!(
            "core {:?}, {} {}, mlocked {}{}",
            g.core,
            g.sched,
            g.priority,
            g.mlocked,
            if g.refused.is_empty() {
                String::new()
            } else {
                format!(", REFUSED: {}", g.refused.join("; "))
            }
        ),
        Err(e) => format!("RT setup failed: {e}"),
    }
}

/// A fresh histogram.
pub fn hist() -> Result<LatencyHist> {
    LatencyHist::new().context("creating a histogram")
}

/// Writes `v` as pretty JSON to `path`.
pub fn write_json(path: &Path, v: &Value) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(v)? + "\n")
        .with_context(|| format!("writing {}", path.display()))
}

/// The host, for result headers: CPU model, cores, kernel, RT throttling setting.
pub fn machine() -> Value {
    let read = |p: &str| {
        std::fs::read_to_string(p)
            .unwrap_or_default()
            .trim()
            .to_string()
    };
    let cpu = read("/proc/cpuinfo")
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    json!({
        "cpu": cpu,
        "cores": std::thread::available_parallelism().map_or(0, |n| n.get()),
        "kernel": read("/proc/sys/kernel/osrelease"),
        "sched_rt_runtime_us": read("/proc/sys/kernel/sched_rt_runtime_us"),
        "root": maglev_runtime::rt::is_root(),
    })
}
