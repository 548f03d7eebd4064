//! # maglev-harness: the processes of a run, and what drives them
//!
//! - [`launcher`]: `maglev run`, which starts the logger, the controller and the
//!   plant as child processes connected only by iceoryx2, supervises and stops
//!   them and builds the run's report;
//! - [`procs`]: the commands of the services and controllers, spawned and
//!   stopped;
//! - [`via_zenoh`]: the controller in its own iceoryx2 domain, bridged over Zenoh;
//! - [`replay`] and [`replay_process`]: a recording's controller inputs replayed
//!   into a controller, in process or as a process, and compared bit for bit;
//! - [`soak`]: long supervised runs and their verdicts;
//! - [`evaluate`]: any controller through a suite of scenarios, side by side, in
//!   a scorecard.

pub mod evaluate;
pub mod launcher;
pub mod procs;
pub mod replay;
pub mod replay_process;
pub mod soak;
pub mod via_zenoh;
