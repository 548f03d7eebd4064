//! # maglev-runtime: what every maglev-rt service shares
//!
//! - [`rt`]: core pinning, SCHED_FIFO, mlockall, stack prefault, timer slack, with
//!   loud reporting of what was granted and refused;
//! - [`clock`], [`timer`]: CLOCK_MONOTONIC, absolute deadlines, sleep/spin/hybrid
//!   waits, overrun counting with skip-ahead;
//! - [`hist`]: preallocated, allocation-free hdrhistogram recording;
//! - [`ipc`]: the iceoryx2 node and the namespace's three streams;
//! - [`config`]: the run-level config shared by the services;
//! - [`doorbell`]: the lockstep hand-off's wake-up (spin, then sleep until rung);
//! - [`files`]: every file written through here, a symbolic link refused;
//! - [`cyclictest`]: rt-tests' cyclictest as a yardstick for wake-up latency;
//! - [`signal`]: SIGINT/SIGTERM as a flag polled by the loops;
//! - [`stats`]: the per-service report written at exit;
//! - [`validate`]: the documented range of every config field, checked before
//!   anything starts, and the one loader of the services;
//! - [`watchdog`]: a thread that sees another process die (pidfd), for controller
//!   and logger to notice a dead plant.

pub mod clock;
pub mod config;
pub mod control;
pub mod controllers;
pub mod cyclictest;
pub mod doorbell;
pub mod files;
pub mod hist;
pub mod histlog;
pub mod host;
pub mod ipc;
pub mod json;
pub mod origin;
pub mod rt;
pub mod service;
pub mod signal;
pub mod stats;
pub mod telemetry;
pub mod timer;
pub mod units;
pub use maglev_validate as validate;
pub mod watchdog;

pub use clock::now_ns;
pub use config::{Mode, RtSection, RunSection, ServiceRt};
pub use hist::{LatencyHist, Percentiles};
pub use rt::{RtGrant, RtSpec};
pub use signal::Termination;
pub use stats::ServiceStats;
pub use timer::{PeriodicTimer, WaitKind, WaitStrategy};
