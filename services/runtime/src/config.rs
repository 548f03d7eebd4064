//! The run-level configuration every service reads from the run's config file:
//! mode, namespace, length, seed, and the real-time settings of each service.
//!
//! A run config file is TOML with (all optional) top-level tables `[run]`, `[plant]`,
//! `[controller]` and `[rt.plant]`, `[rt.controller]`, `[rt.logger]`; each service
//! reads the tables it needs and ignores the others.

use serde::{Deserialize, Serialize};

use crate::rt::RtSpec;
use crate::timer::{WaitKind, WaitStrategy};

/// How the plant paces the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The plant is the clock master: a sensor frame every period on absolute
    /// deadlines; commands applied at the next step boundary (zero-order hold).
    #[default]
    Realtime,
    /// The plant waits for the command answering tick k before integrating to k+1:
    /// bit-exact for a seed, as fast as the loop allows.
    Lockstep,
}

impl Mode {
    /// Name used in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

/// `[run]`: what every service must agree on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunSection {
    /// iceoryx2 service namespace: services are `maglev/<namespace>/…`. Default
    /// `default`.
    pub namespace: String,
    /// Pacing. Default `realtime`.
    pub mode: Mode,
    /// Control ticks the plant runs (period 1/control_rate). Default 50 000 (5 s).
    pub ticks: u64,
    /// Seed of every random source. Default 1.
    pub seed: u64,
    /// Any refused RT request is fatal. Default false (warn loudly).
    pub require_rt: bool,
    /// Realtime mode: consecutive ticks without a fresh command after which the plant
    /// switches to its safe state (zero currents), ticks. Default 100 (10 ms).
    pub safe_state_after_ticks: u64,
    /// Lockstep mode: how long the plant waits for a command before counting a stale
    /// tick and applying its safe state, ms. Default 1000.
    pub lockstep_timeout_ms: u64,
    /// Realtime mode: how long after publishing a frame the plant busy-polls for the
    /// answer before sleeping to the next deadline, µs. Default 40.
    pub command_poll_us: u64,
    /// How long the plant waits at start for a controller to connect before it starts
    /// the clock anyway, ms. Default 5000.
    pub connect_timeout_ms: u64,
}

impl Default for RunSection {
    fn default() -> Self {
        RunSection {
            namespace: "default".into(),
            mode: Mode::Realtime,
            ticks: 50_000,
            seed: 1,
            require_rt: false,
            safe_state_after_ticks: 100,
            lockstep_timeout_ms: 1000,
            command_poll_us: 40,
            connect_timeout_ms: 5000,
        }
    }
}

/// Real-time settings and wait strategy of one service.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceRt {
    /// Thread setup.
    #[serde(flatten)]
    pub spec: RtSpec,
    /// How the loop waits.
    pub wait: WaitStrategy,
}

/// The RT request a service actually makes in `mode`: lockstep is not timed and its
/// peers poll by yielding, which under SCHED_FIFO would starve the normal-priority
/// logger sharing the core, so lockstep keeps SCHED_OTHER (pinning and mlockall
/// stay).
pub fn effective_spec(spec: &RtSpec, mode: Mode) -> RtSpec {
    match mode {
        Mode::Realtime => *spec,
        Mode::Lockstep => RtSpec {
            priority: 0,
            ..*spec
        },
    }
}

/// `[rt]`: the three services. The two-core default: plant and logger on core 0
/// (logger at normal priority), controller on core 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RtSection {
    /// Plant: core 0, SCHED_FIFO 80, hybrid wait spinning the last 30 µs.
    pub plant: ServiceRt,
    /// Controller: core 1, SCHED_FIFO 80, hybrid wait spinning from 50 µs before the
    /// next frame is due.
    pub controller: ServiceRt,
    /// Logger: core 0, SCHED_OTHER, sleeps between polls.
    pub logger: ServiceRt,
}

impl Default for RtSection {
    fn default() -> Self {
        let rt = |core, priority| RtSpec {
            core: Some(core),
            priority,
            ..RtSpec::default()
        };
        RtSection {
            plant: ServiceRt {
                spec: rt(0, 80),
                wait: WaitStrategy::default(),
            },
            controller: ServiceRt {
                spec: rt(1, 80),
                wait: WaitStrategy {
                    kind: WaitKind::Hybrid,
                    spin_us: 50,
                },
            },
            logger: ServiceRt {
                spec: rt(0, 0),
                wait: WaitStrategy {
                    kind: WaitKind::Sleep,
                    spin_us: 0,
                },
            },
        }
    }
}
