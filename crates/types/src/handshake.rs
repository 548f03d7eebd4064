//! The handshake: a controller's announcement, and the one check of it
//! ([`Handshake::validate`], with its named [`Refusal`]).

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

use crate::*;

/// [`Handshake::magic`]: the bytes `MAGLEVHS` read as a little-endian `u64`.
pub const HANDSHAKE_MAGIC: u64 = u64::from_le_bytes(*b"MAGLEVHS");

/// Length of the fixed, NUL-padded type-name fields of [`Handshake`].
pub const TYPE_NAME_LEN: usize = 64;

payload! {
    /// A controller's announcement, published on `maglev/<ns>/handshake` after it has
    /// created its command publisher and before it answers the first frame. The
    /// plant checks it against its own contract and binds the controller to
    /// `command_publisher_id`: commands from any other publisher are rejected. This
    /// type's name is fixed forever (never versioned), so that a controller of any
    /// contract version can always say which one it speaks.
    #[type_name = "maglev::Handshake"]
    pub struct Handshake {
        /// `HANDSHAKE_MAGIC` (`MAGLEVHS` as a little-endian u64).
        #[unit = "-"]
        pub magic: u64,
        /// `CONTRACT_VERSION` the controller was built against.
        #[unit = "-"]
        pub contract_version: u32,
        /// Who runs the controller: 0 other, 1 built-in, 2 Rust SDK, 3 Python SDK, 4 C.
        #[unit = "-"]
        pub runner: u32,
        /// Process id of the controller.
        #[unit = "-"]
        pub pid: u32,
        /// Explicit padding; always 0.
        #[unit = "-"]
        pub reserved: u32,
        /// The nonce the launcher passed in `MAGLEV_NONCE` (decimal u64), proving the
        /// announcer is the controller the launcher started (0 when run by hand).
        #[unit = "-"]
        pub nonce: u64,
        /// iceoryx2 `UniquePublisherId` of the controller's command publisher as a
        /// u128: `[low 64 bits, high 64 bits]`.
        #[unit = "-"]
        pub command_publisher_id: [u64; 2],
        /// `size_of` the sensor frame type the controller subscribes with, bytes.
        #[unit = "B"]
        pub sensor_type_size: u64,
        /// `size_of` the command type the controller publishes, bytes.
        #[unit = "B"]
        pub command_type_size: u64,
        /// iceoryx2 type name of the sensor frame type it subscribes with, UTF-8,
        /// NUL-padded.
        #[unit = "-"]
        pub sensor_type_name: [u8; TYPE_NAME_LEN],
        /// iceoryx2 type name of the command type it publishes, UTF-8, NUL-padded.
        #[unit = "-"]
        pub command_type_name: [u8; TYPE_NAME_LEN],
        /// Free text naming the runner and its version (e.g. `python 3.11 maglev_sdk
        /// 0.1.0`), UTF-8, NUL-padded.
        #[unit = "-"]
        pub runner_name: [u8; 32],
    }
}

impl Handshake {
    /// The announcement of a controller of the cone machine.
    pub fn new(runner: u32, runner_name: &str, nonce: u64, command_publisher_id: u128) -> Self {
        Self::for_machine(
            &<Cone as Machine>::DESC,
            runner,
            runner_name,
            nonce,
            command_publisher_id,
        )
    }

    /// The announcement of a controller of `machine` (its sensor and command types
    /// name the plant it speaks to).
    pub fn for_machine(
        machine: &MachineDesc,
        runner: u32,
        runner_name: &str,
        nonce: u64,
        command_publisher_id: u128,
    ) -> Self {
        Handshake {
            magic: HANDSHAKE_MAGIC,
            contract_version: CONTRACT_VERSION,
            runner,
            pid: std::process::id(),
            reserved: 0,
            nonce,
            command_publisher_id: split_u128(command_publisher_id),
            sensor_type_size: machine.sensor.size as u64,
            command_type_size: machine.command.size as u64,
            sensor_type_name: fixed_str(machine.sensor.type_name),
            command_type_name: fixed_str(machine.command.type_name),
            runner_name: fixed_str(runner_name),
        }
    }

    /// The command publisher id as a u128.
    pub fn publisher_id(&self) -> u128 {
        join_u128(self.command_publisher_id)
    }

    /// The one check of an announcement, for the plant, process replay and the
    /// bridge: the maglev magic, the launcher's nonce (when the run has one) and the
    /// contract of a plant of `machine` (version, sensor and command type names and
    /// sizes), in that order. Whether a controller is bound already is the caller's
    /// state ([`refusal::ALREADY_BOUND`]).
    pub fn validate(&self, machine: &MachineDesc, nonce: Option<u64>) -> Result<(), Refusal> {
        let Some(reason) = self.refusal(machine, nonce) else {
            return Ok(());
        };
        let detail = match reason {
            refusal::NOT_MAGLEV => format!("magic {:#018x} is not MAGLEVHS", self.magic),
            refusal::WRONG_NONCE => format!(
                "nonce {} is not this run's: not the controller the launcher started",
                self.nonce
            ),
            _ => self.contract_mismatch(machine).unwrap_or_default(),
        };
        Err(Refusal::new(reason, detail))
    }

    /// [`Handshake::validate`]'s verdict alone, the `refusal` code of the first
    /// rule broken: no allocation, for the plant's loop (a stream of foreign
    /// announcements must not make it allocate).
    pub fn refusal(&self, machine: &MachineDesc, nonce: Option<u64>) -> Option<u32> {
        if self.magic != HANDSHAKE_MAGIC {
            Some(refusal::NOT_MAGLEV)
        } else if nonce.is_some_and(|n| n != self.nonce) {
            Some(refusal::WRONG_NONCE)
        } else if !self.speaks(machine) {
            Some(refusal::CONTRACT_MISMATCH)
        } else {
            None
        }
    }

    /// Whether the contract version and the sensor and command types (names and
    /// sizes) are those of a plant of `machine`.
    fn speaks(&self, machine: &MachineDesc) -> bool {
        let same = |theirs: &[u8; TYPE_NAME_LEN], size: u64, ours: &PayloadDesc| {
            *theirs == fixed_str::<TYPE_NAME_LEN>(ours.type_name) && size == ours.size as u64
        };
        self.contract_version == CONTRACT_VERSION
            && same(
                &self.sensor_type_name,
                self.sensor_type_size,
                machine.sensor,
            )
            && same(
                &self.command_type_name,
                self.command_type_size,
                machine.command,
            )
    }

    /// What differs between this announcement and the contract of a plant of
    /// `machine`, if anything.
    fn contract_mismatch(&self, machine: &MachineDesc) -> Option<String> {
        let mut d = Vec::new();
        if self.contract_version != CONTRACT_VERSION {
            d.push(format!(
                "contract version: controller {}, plant {CONTRACT_VERSION}",
                self.contract_version
            ));
        }
        let sides = [
            (
                "sensor type",
                &self.sensor_type_name,
                self.sensor_type_size,
                &machine.sensor,
            ),
            (
                "command type",
                &self.command_type_name,
                self.command_type_size,
                &machine.command,
            ),
        ];
        for (what, theirs, their_size, ours) in sides {
            let our_name: [u8; TYPE_NAME_LEN] = fixed_str(ours.type_name);
            if *theirs != our_name || their_size != ours.size as u64 {
                d.push(format!(
                    "{what}: controller expects `{}` ({their_size} B), plant speaks `{}` ({} B)",
                    fixed_to_string(theirs),
                    ours.type_name,
                    ours.size
                ));
            }
        }
        (!d.is_empty()).then(|| d.join("; "))
    }
}

/// Why an announcement was refused: a [`refusal`] code and what was wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{} ({detail})", refusal::name(*reason))]
pub struct Refusal {
    /// The [`refusal`] code (recorded in `handshake_refused` as `a[0]`).
    pub reason: u32,
    /// What was wrong, in words.
    pub detail: String,
}

impl Refusal {
    /// A refusal for `reason` ([`refusal`]) with `detail`.
    pub fn new(reason: u32, detail: String) -> Self {
        Refusal { reason, detail }
    }
}
