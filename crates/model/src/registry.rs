//! The plant models this build knows. The machines themselves are listed once,
//! in the contract ([`MachineKind`] and `maglev_types::with_machine!`); each
//! machine's wire type names its model here by implementing [`MachineModel`]
//! next to the model, and [`with_model!`] turns a run config's `machine` into
//! that model type.

pub use maglev_types::MachineKind;
pub use maglev_types::with_machine;
pub use maglev_validate::machine_of;

/// A machine's plant model, implemented by the machine's wire type
/// (`maglev_types::Machine`) beside the model.
pub trait MachineModel: maglev_types::Machine {
    /// The model simulating this machine.
    type Model: crate::PlantModel<Machine = Self>;
}

/// Runs `$body` with `$M` the [`crate::PlantModel`] type of `$kind` (through
/// the contract's one list of machines).
#[macro_export]
macro_rules! with_model {
    ($kind:expr, $M:ident => $body:expr) => {
        $crate::registry::with_machine!($kind, MaglevWire => {
            type $M = <MaglevWire as $crate::registry::MachineModel>::Model;
            $body
        })
    };
}
