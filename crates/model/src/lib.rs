//! # maglev-model: the plant models of maglev-rt, with no IPC
//!
//! The plant model of maglev-rt, after J. Ögren, *Simulation of a Self-bearing
//! Cone-shaped Lorentz-type Electrical Machine* (Uppsala, 2013):
//!
//! - [`coefficients`]: strand and phase force/torque coefficients, derived from the
//!   geometry by numerical integration (Tables 5-8);
//! - [`stator`]: control, axial and motoring currents → forces and torques, with an
//!   optional plant-side coefficient mismatch;
//! - [`rigid_body`]: the 6-DOF rotor with full gyroscopic coupling, fixed-step RK4;
//! - [`plant`]: sensors (Eqs. 21-22), disturbances and noise (section 4.5), the speed
//!   drive, stepped one control period at a time without allocating;
//! - [`touchdown`]: the backup bearings that catch the rotor at the mechanical limits
//!   (penalty contact with regularised Coulomb friction);
//! - [`mb_motor`]: the passive magnetic-bearing miniature motor (the second plant);
//! - [`config`]: every parameter with its unit and default;
//! - [`model`]: the [`PlantModel`] interface every machine implements, and the one
//!   stability verdict ([`stable`]).
//!
//! The plant exchanges the wire types of `maglev-types` (built without its iceoryx2
//! feature here: `cargo tree -p maglev-model` has no IPC crate), so the same code
//! runs in one process (`maglev simulate`) and behind iceoryx2 (the plant service,
//! `maglev-plant`, which re-exports this crate).

pub mod coefficients;
pub mod config;
pub mod mb_motor;
pub mod model;
pub mod noise;
pub mod plant;
pub mod registry;
pub mod rigid_body;
pub mod stator;
pub mod touchdown;

pub use coefficients::{Coefficients, MachineCoefficients};
pub use config::PlantConfig;
pub use model::{
    Answer, CommandCheck, Decision, Hold, Kernel, Maxima, ModelConfig, PlantModel, stable, worst,
};
pub use plant::{Plant, check_command, rpm_to_rad_s, truth_is_finite};
pub use registry::MachineKind;
pub use stator::Stator;
pub use touchdown::{ContactStats, TouchdownConfig};

/// Errors of the plant model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// The machine geometry cannot be integrated.
    #[error("invalid machine geometry: {0}")]
    InvalidGeometry(&'static str),
    /// A configuration value is out of range.
    #[error("invalid plant configuration: {0}")]
    InvalidConfig(&'static str),
}
