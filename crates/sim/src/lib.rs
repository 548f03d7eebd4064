//! # maglev-sim: what a run is, and the closed loop in one process
//!
//! The layer between the models and the harness:
//! - [`run`]: the run configuration, resolved from a run file and the command
//!   line into the [`run::ResolvedRun`] every process of a run reads;
//! - [`machines`]: the machines a run can name, each a plant model with its
//!   built-in controller ([`machines::MachineRun`], [`with_run!`]);
//! - [`scenario`]: scenario files, the cone machine's and ([`scenario::mb`]) the
//!   MB motor's;
//! - [`closed_loop`]: plant and controller in one process, through the same tick
//!   kernel as every loop, and the run digest;
//! - [`metrics`]: a scenario's figures (`metrics.json`).
//!
//! Nothing here starts a process or renders a report.

pub mod closed_loop;
pub mod machines;
pub mod metrics;
pub mod run;
pub mod scenario;
