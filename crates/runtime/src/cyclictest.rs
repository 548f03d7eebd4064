//! `cyclictest` (rt-tests) as a yardstick: the kernel's own periodic wake-up
//! latency on a core, with the same period and priority as a service, run as a
//! child process and read from its µs histogram (`-h`).

use std::process::Command;

use crate::Percentiles;

/// One cyclictest run.
#[derive(Debug, Clone, PartialEq)]
pub struct Cyclictest {
    /// The command line run.
    pub command: String,
    /// The latency histogram: (µs, count) for every non-empty bucket.
    pub buckets: Vec<(u64, u64)>,
    /// Largest latency, µs.
    pub max_us: u64,
}

/// Why cyclictest gave no figures.
#[derive(Debug, thiserror::Error)]
pub enum CyclictestError {
    /// Not installed, or it could not start.
    #[error("cyclictest could not be started (install rt-tests): {0}")]
    Start(std::io::Error),
    /// It ran and failed.
    #[error("`{command}` failed ({status}): {stderr}")]
    Failed {
        /// The command line.
        command: String,
        /// Its exit status.
        status: String,
        /// What it said.
        stderr: String,
    },
    /// It printed no histogram.
    #[error("`{0}` printed no latency histogram")]
    NoHistogram(String),
}

/// Whether `cyclictest` is on the `PATH`.
pub fn installed() -> bool {
    Command::new("cyclictest")
        .arg("--help")
        .output()
        .is_ok_and(|o| !o.stdout.is_empty() || !o.stderr.is_empty())
}

/// Runs cyclictest on `core` at SCHED_FIFO `priority` with period `period_us` for
/// `seconds` (whole seconds, at least 1), memory locked, and reads its histogram.
pub fn run(
    core: usize,
    priority: u8,
    period_us: u64,
    seconds: u64,
) -> Result<Cyclictest, CyclictestError> {
    let args = [
        "-m".to_string(),
        "-p".into(),
        priority.to_string(),
        "-i".into(),
        period_us.to_string(),
        "-a".into(),
        core.to_string(),
        "-D".into(),
        seconds.max(1).to_string(),
        "-q".into(),
        "-h".into(),
        "100000".into(),
    ];
    let command = format!("cyclictest {}", args.join(" "));
    let out = Command::new("cyclictest")
        .args(&args)
        .output()
        .map_err(CyclictestError::Start)?;
    if !out.status.success() {
        return Err(CyclictestError::Failed {
            command,
            status: out.status.to_string(),
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let mut buckets = Vec::new();
    let mut max_us = 0u64;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max_us = rest.trim().parse().unwrap_or(0);
        }
        let mut f = line.split_whitespace();
        if let (Some(v), Some(c)) = (f.next(), f.next())
            && let (Ok(v), Ok(c)) = (v.parse::<u64>(), c.parse::<u64>())
            && c > 0
        {
            buckets.push((v, c));
        }
    }
    if buckets.is_empty() {
        return Err(CyclictestError::NoHistogram(command));
    }
    Ok(Cyclictest {
        command,
        buckets,
        max_us,
    })
}

impl Cyclictest {
    /// Wake-ups measured.
    pub fn samples(&self) -> u64 {
        self.buckets.iter().map(|b| b.1).sum()
    }

    /// Wake-ups at least `us` late.
    pub fn at_least(&self, us: u64) -> u64 {
        self.buckets.iter().filter(|b| b.0 >= us).map(|b| b.1).sum()
    }

    /// Percentiles of the latency, ns (µs resolution).
    pub fn percentiles(&self) -> Percentiles {
        let total = self.samples();
        let at = |q: f64| {
            let target = ((q * total as f64).ceil() as u64).max(1);
            let mut seen = 0;
            for (v, c) in &self.buckets {
                seen += c;
                if seen >= target {
                    return v * 1000;
                }
            }
            self.max_us * 1000
        };
        Percentiles {
            count: total,
            p50: at(0.5),
            p90: at(0.9),
            p99: at(0.99),
            p999: at(0.999),
            p9999: at(0.9999),
            max: self.max_us * 1000,
            min: self.buckets.first().map_or(0, |b| b.0 * 1000),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_counts_come_from_the_histogram() {
        let c = Cyclictest {
            command: String::new(),
            buckets: vec![(2, 90), (3, 9), (150, 1)],
            max_us: 150,
        };
        assert_eq!(c.samples(), 100);
        assert_eq!(c.at_least(100), 1);
        assert_eq!(c.at_least(3), 10);
        let p = c.percentiles();
        assert_eq!(p.p50, 2000);
        assert_eq!(p.p99, 3000);
        assert_eq!(p.max, 150_000);
    }
}
