//! The plant models this build knows, picked by the run config's `machine` key
//! ([`MachineKind`], declared with the wire types in `maglev_types::machine`).
//!
//! Adding a machine: a [`MachineKind`] variant and its wire types in
//! `maglev_types::machine`, and its [`crate::PlantModel`] type in [`with_model!`].

pub use maglev_types::MachineKind;
pub use maglev_validate::machine_of;

/// Runs `$body` with `$M` the [`crate::PlantModel`] type of `$kind`.
#[macro_export]
macro_rules! with_model {
    ($kind:expr, $M:ident => $body:expr) => {
        match $kind {
            $crate::registry::MachineKind::Cone => {
                type $M = $crate::Plant;
                $body
            }
            $crate::registry::MachineKind::MbMotor => {
                type $M = $crate::mb_motor::MbPlant;
                $body
            }
        }
    };
}
