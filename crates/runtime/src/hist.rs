//! Allocation-free latency histograms (hdrhistogram, preallocated), and their
//! percentile summaries for reports.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Highest trackable value, ns (10 s): anything larger saturates to it.
pub const MAX_TRACKABLE_NS: u64 = 10_000_000_000;

/// A histogram of nanosecond values. All memory is allocated in [`LatencyHist::new`];
/// [`LatencyHist::record`] never allocates.
#[derive(Debug, Clone)]
pub struct LatencyHist {
    h: Histogram<u64>,
}

/// Percentiles of a histogram, ns.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Percentiles {
    /// Number of values recorded.
    pub count: u64,
    /// Median, ns.
    pub p50: u64,
    /// 90th percentile, ns.
    pub p90: u64,
    /// 99th percentile, ns.
    pub p99: u64,
    /// 99.9th percentile, ns.
    pub p999: u64,
    /// 99.99th percentile, ns.
    pub p9999: u64,
    /// Largest value, ns.
    pub max: u64,
    /// Smallest value, ns.
    pub min: u64,
}

impl LatencyHist {
    /// 1 ns … 10 s at 3 significant digits (about 0.1 % resolution).
    pub fn new() -> Result<Self, hdrhistogram::CreationError> {
        Ok(LatencyHist {
            h: Histogram::new_with_bounds(1, MAX_TRACKABLE_NS, 3)?,
        })
    }

    /// Records one value (saturating at the bounds). Allocation-free.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.h.saturating_record(ns.max(1));
    }

    /// Number of values.
    pub fn len(&self) -> u64 {
        self.h.len()
    }

    /// No values yet.
    pub fn is_empty(&self) -> bool {
        self.h.is_empty()
    }

    /// The underlying histogram (for interval logs and merging).
    pub fn inner(&self) -> &Histogram<u64> {
        &self.h
    }

    /// Percentile summary.
    pub fn summary(&self) -> Percentiles {
        if self.h.is_empty() {
            return Percentiles::default();
        }
        let q = |p: f64| self.h.value_at_quantile(p);
        Percentiles {
            count: self.h.len(),
            p50: q(0.5),
            p90: q(0.9),
            p99: q(0.99),
            p999: q(0.999),
            p9999: q(0.9999),
            max: self.h.max(),
            min: self.h.min(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_values() {
        let mut h = LatencyHist::new().unwrap();
        for v in 1..=1000u64 {
            h.record(v * 1000);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert!(
            (s.p50 as f64 - 500_000.0).abs() / 500_000.0 < 0.002,
            "{s:?}"
        );
        assert!(
            (s.p99 as f64 - 990_000.0).abs() / 990_000.0 < 0.002,
            "{s:?}"
        );
        assert!((s.max as f64 - 1_000_000.0).abs() / 1e6 < 0.002);
        h.record(u64::MAX);
        assert!(h.summary().max >= MAX_TRACKABLE_NS / 2);
    }
}
