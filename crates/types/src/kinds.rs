//! The machines of this build, listed once ([`machines!`]): [`MachineKind`] and
//! `with_machine!`, which every layer's registry goes through.

use crate::machine::{Machine, MachineDesc};

/// Declares the machines of this build from one list: [`MachineKind`],
/// [`MachineKind::ALL`], [`MachineKind::desc`] and `with_machine!`, one line per
/// machine (its variant and its [`Machine`] type, a `crate::` path).
/// `$d` is a `$` handed in, so that the macro this one defines has
/// metavariables of its own.
macro_rules! machines {
    ($d:tt $( $(#[$attr:meta])* $variant:ident => crate $(:: $seg:ident)+ ),+ $(,)?) => {
        /// Which machine a run simulates: the run config's top-level `machine` key
        /// (`"cone"`, the default).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
        #[serde(rename_all = "kebab-case")]
        pub enum MachineKind {
            $( $(#[$attr])* $variant, )+
        }

        impl MachineKind {
            /// Every machine this build knows.
            pub const ALL: [MachineKind; [$(stringify!($variant)),+].len()] =
                [$(MachineKind::$variant),+];

            /// The machine's description.
            pub const fn desc(self) -> &'static MachineDesc {
                match self {
                    $( MachineKind::$variant => &<crate $(:: $seg)+ as Machine>::DESC, )+
                }
            }
        }

        /// Runs `$body` with `$M` the [`Machine`] type (the wire types) of `$kind`.
        #[macro_export]
        macro_rules! with_machine {
            ($d kind:expr, $d M:ident => $d body:expr) => {
                match $d kind {
                    $( $d crate::kinds::MachineKind::$variant => {
                        type $d M = $d crate $(:: $seg)+;
                        $d body
                    } )+
                }
            };
        }
    };
}

// The machines: adding one is its wire types (a module like `mb.rs`) and one line
// here; each layer above asks the wire type for its part through a trait
// (ARCHITECTURE.md, "Adding a machine").
machines! {$
    /// The self-bearing cone-shaped Lorentz-type machine.
    #[default]
    Cone => crate::machine::Cone,
    /// The passive magnetic-bearing miniature motor.
    MbMotor => crate::mb::MbMotorMachine,
}

impl MachineKind {
    /// Its name in configs.
    pub const fn name(self) -> &'static str {
        self.desc().name
    }

    /// The machine called `name`.
    pub fn from_name(name: &str) -> Option<MachineKind> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The known names, comma-separated (for messages).
    pub fn known() -> String {
        Self::ALL.map(MachineKind::name).join(", ")
    }
}
