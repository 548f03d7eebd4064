//! What a service reports at exit (`--stats PATH`, JSON), merged by the launcher into
//! the run's `report.json`.

use serde::{Deserialize, Serialize};

use crate::hist::Percentiles;
use crate::rt::RtGrant;

/// The report of one service process.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ServiceStats {
    /// `plant`, `controller` or `logger`.
    pub service: String,
    /// Process id.
    pub pid: u32,
    /// Real-time grants.
    pub rt: RtGrant,
    /// Loop iterations (plant: control ticks; controller: frames answered; logger:
    /// polling passes).
    pub ticks: u64,
    /// Deadline misses (plant: command for tick k not there by tick k+1; controller:
    /// frames answered later than one period after publication).
    pub deadline_misses: u64,
    /// Periods skipped by overrun.
    pub overruns: u64,
    /// Wake-up lateness, actual minus scheduled, ns.
    pub period_jitter_ns: Percentiles,
    /// Execution time per iteration, ns.
    pub exec_ns: Percentiles,
    /// Service-specific figures.
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl ServiceStats {
    /// Writes the stats as pretty JSON to `path`.
    pub fn write(&self, path: &std::path::Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(path, text + "\n")
    }

    /// Reads stats written by [`ServiceStats::write`].
    pub fn read(path: &std::path::Path) -> std::io::Result<Self> {
        let text = std::fs::read_to_string(path)?;
        serde_json::from_str(&text).map_err(std::io::Error::other)
    }
}
