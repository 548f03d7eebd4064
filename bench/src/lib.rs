//! # maglev-bench: shared helpers of the benchmark binaries
//!
//! Each binary in `src/bin/` answers one question, prints a table and writes JSON;
//! `suite` runs them all briefly and collects a markdown table, JSON and PNG
//! percentile plots. Benchmarks measure; they never pass or fail on timing.

use std::path::Path;

use anyhow::{Context, Result};
use maglev_runtime::{LatencyHist, Percentiles, RtSpec, rt};
use serde_json::Value;

/// Percentiles as JSON (ns), the shape every benchmark writes (the run report's).
pub use maglev_report::recording::pct_json as pct;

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
                format!(", REFUSED: {}", maglev_runtime::rt::join(&g.refused))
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
    maglev_runtime::files::write(path, serde_json::to_string_pretty(v)? + "\n")
        .with_context(|| format!("writing {}", path.display()))
}

/// The host, for result headers: CPU model, cores, kernel, RT throttling setting.
pub fn machine() -> Value {
    serde_json::to_value(maglev_runtime::host::Host::probe()).unwrap_or_default()
}
