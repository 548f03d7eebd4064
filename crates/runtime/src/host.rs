//! The machine a run or benchmark ran on, for report headers and plot titles.

use serde::{Deserialize, Serialize};

/// What the host is, read from `/proc` (empty strings where unreadable).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Host {
    /// `/proc/sys/kernel/hostname`.
    pub hostname: String,
    /// CPU model name from `/proc/cpuinfo`.
    pub cpu: String,
    /// CPUs the kernel was configured with (not the caller's affinity mask).
    pub cores: usize,
    /// Kernel release.
    pub kernel: String,
    /// RT throttling budget, µs per second (`-1`: off), as the kernel prints it.
    pub sched_rt_runtime_us: String,
    /// Running as root (effective uid 0).
    pub root: bool,
}

impl Host {
    /// Reads the host's description.
    pub fn probe() -> Self {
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
        Host {
            hostname: read("/proc/sys/kernel/hostname"),
            cpu,
            cores: crate::rt::configured_cpus(),
            kernel: read("/proc/sys/kernel/osrelease"),
            sched_rt_runtime_us: read("/proc/sys/kernel/sched_rt_runtime_us"),
            root: crate::rt::is_root(),
        }
    }

    /// One line for titles: `hostname (CPU, N cores, Linux release)`.
    pub fn describe(&self) -> String {
        let cpu = if self.cpu.is_empty() {
            "unknown CPU"
        } else {
            &self.cpu
        };
        format!(
            "{} ({cpu}, {} cores, Linux {})",
            self.hostname, self.cores, self.kernel
        )
    }
}
