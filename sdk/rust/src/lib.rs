//! # maglev-sdk: write a maglev-rt controller in Rust
//!
//! One dependency for a controller crate outside the maglev-rt workspace: the
//! [`Controller`] trait (a sensor frame in, a command out; everything else has
//! a default), the runner ([`serve`]: RT set-up, handshake, realtime and
//! lockstep loops, stats, events, histograms, the clean stop), the machine as a
//! controller sees it ([`MachineView`]: the pose from the sensors, a wrench to
//! currents), the built-in laws to start from, and the wire types.
//!
//! ```toml
//! [dependencies]
//! # A checkout of maglev-rt beside your crate (or `git = "<its URL>"`):
//! maglev-sdk = { path = "../maglev-rt/sdk/rust" }
//! ```
//!
//! A controller that holds the rotor up with a PD law per axis, written in
//! forces and torques:
//!
//! ```no_run
//! use maglev_sdk::prelude::*;
//!
//! struct Hover {
//!     machine: MachineView,
//!     dt: f64,
//!     last: Option<[f64; 5]>,
//! }
//!
//! impl Controller for Hover {
//!     fn step(&mut self, frame: &SensorFrame) -> ActuatorCommand {
//!         const KP: [f64; 5] = [160e3, 160e3, 160e3, 25e3, 25e3];
//!         const KD: [f64; 5] = [3e3, 3e3, 3e3, 400.0, 400.0];
//!         let pose = self.machine.pose(frame);
//!         let last = self.last.replace(pose).unwrap_or(pose);
//!         let mut wrench = [0.0; 5];
//!         for i in 0..5 {
//!             wrench[i] = -KP[i] * pose[i] - KD[i] * (pose[i] - last[i]) / self.dt;
//!         }
//!         wrench[2] += self.machine.weight_n();
//!         self.machine.currents(&wrench).command(1, 0)
//!     }
//!
//!     fn name(&self) -> &str {
//!         "rust hover"
//!     }
//! }
//!
//! fn main() -> std::process::ExitCode {
//!     serve(|setup| {
//!         let c = setup.controller; // the run's [controller] table, defaults filled in
//!         Ok(Hover {
//!             machine: MachineView::new(&c.nominal, c.allocation, c.current_limit_a)?,
//!             dt: 1.0 / c.rate_hz,
//!             last: None,
//!         })
//!     })
//! }
//! ```
//!
//! Build it and run it in place of the built-in controller:
//! `maglev run --mode lockstep --controller-cmd target/release/<your binary>`.
//! `maglev new controller NAME --lang rust` writes such a crate, ready to run.
//!
//! A controller is testable alone, against frames of your own (or recorded
//! ones, `maglev replay --controller`):
//!
//! ```
//! use maglev_sdk::prelude::*;
//!
//! let mut pid = PidController::new(&ControllerConfig::default()).unwrap();
//! // The rotor 0.1 mm to +x: the command pushes it back, and holds it up.
//! let frame = SensorFrame { upper_x_m: 1e-4, lower_x_m: 1e-4, axial_z_m: -0.35, ..SensorFrame::default() };
//! let cmd = answer(&mut pid, &frame);
//! let wrench = pid.machine().wrench(&cmd);
//! assert!(wrench[0] < 0.0, "Fx {}", wrench[0]);
//! assert!((wrench[2] - pid.machine().weight_n()).abs() < 1e-6);
//! ```
//!
//! The other machine, the passive magnetic-bearing motor, is
//! `impl Controller<MbMotorMachine>` served by
//! `serve_machine::<MbMotorMachine, MbControllerConfig, _, _>`.

pub use anyhow;
pub use maglev_controller::mb::{MbControllerConfig, MbVelocityFeedback};
pub use maglev_controller::{
    AllocationMethod, Controller, ControllerConfig, ControllerInternals, Currents, MachineView,
    Pid, PidController, PidGains, Reference, Setup, answer, serve, serve_machine,
};
pub use maglev_types::mb::{MbDamperCommand, MbSensorFrame};
pub use maglev_types::{
    ActuatorCommand, CONTRACT_VERSION, Cone, Machine, MbMotorMachine, SensorFrame, status,
};

/// Everything a controller crate usually needs: `use maglev_sdk::prelude::*;`.
pub mod prelude {
    pub use super::{
        ActuatorCommand, Controller, ControllerConfig, MachineView, MbControllerConfig,
        MbDamperCommand, MbMotorMachine, MbSensorFrame, PidController, SensorFrame, Setup, answer,
        serve, serve_machine, status,
    };
}
