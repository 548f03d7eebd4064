//! Requests to a running plant from outside the loop (`maglev ctl`), over the
//! namespace's request-response service `maglev/<namespace>/control`, which the
//! plant serves: a request names what to do, the plant answers whether it will.
//!
//! A request is taken only with the run's control key (`DIR/control.key`, which
//! the launcher writes with mode 0600 and gives the plant in its environment)
//! and from the process it says it is (the client port's node names its pid).

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

use crate::*;

/// [`ControlRequest::magic`]: the bytes `MAGLEVCT` as a little-endian `u64`.
pub const CONTROL_MAGIC: u64 = u64::from_le_bytes(*b"MAGLEVCT");

/// The last path element of the control service: `maglev/<ns>/control`.
pub const CONTROL_SERVICE: &str = "control";

/// The iceoryx2 service name of the control service of `namespace`.
pub fn control_service_name(namespace: &str) -> String {
    format!("maglev/{namespace}/{CONTROL_SERVICE}")
}

payload! {
    /// A request to the running plant (`maglev ctl`).
    #[type_name = "maglev::ControlRequestV1"]
    pub struct ControlRequest {
        /// `CONTROL_MAGIC` (`MAGLEVCT` as a little-endian u64).
        #[unit = "-"]
        pub magic: u64,
        /// What to do (`control_kind`).
        #[unit = "-"]
        pub kind: u32,
        /// Process id of the requester.
        #[unit = "-"]
        pub pid: u32,
        /// The run's control key (`DIR/control.key`, decimal u64).
        #[unit = "-"]
        pub key: u64,
        /// The controller the request is about (`[[controllers]]` name), UTF-8,
        /// NUL-padded.
        #[unit = "-"]
        pub name: [u8; 32],
    }
}

payload! {
    /// The plant's answer to a [`ControlRequest`].
    #[type_name = "maglev::ControlResponseV1"]
    pub struct ControlResponse {
        /// 1: done (or planned for `tick`), 0: refused.
        #[unit = "-"]
        pub accepted: u32,
        /// Why it was refused (`control_refusal`; 0 when accepted).
        #[unit = "-"]
        pub reason: u32,
        /// Accepted: the tick at which it takes effect; refused: the plant's tick.
        #[unit = "1"]
        pub tick: u64,
    }
}

codes! {
    /// What a [`ControlRequest`] asks.
    pub mod control_kind {
        title = "control request kinds (ControlRequest.kind)", prefix = "CONTROL", unknown = "unknown";
        /// Make the named shadow or fallback the active controller at the next
        /// tick boundary (the active one takes its role).
        SWITCH = 1 => "switch";
    }
}

codes! {
    /// Why the plant refused a [`ControlRequest`] (`ControlResponse.reason`,
    /// and `a[1]` of the event `switch_refused`).
    pub mod control_refusal {
        title = "control refusals (ControlResponse.reason)", prefix = "CONTROL_REFUSED", unknown = "unknown";
        /// Accepted.
        NONE = 0 => "none";
        /// Not a maglev control request (its magic).
        NOT_MAGLEV = 1 => "not_maglev";
        /// The control key is not the run's.
        WRONG_KEY = 2 => "wrong_key";
        /// The pid it claims is not that of the process that sent it.
        WRONG_PID = 3 => "wrong_pid";
        /// No controller of the run has that name.
        UNKNOWN_CONTROLLER = 4 => "unknown_controller";
        /// That controller is the active one already.
        ALREADY_ACTIVE = 5 => "already_active";
        /// That controller is gone (lost, unbound).
        CONTROLLER_LOST = 6 => "controller_lost";
        /// An unknown request kind.
        UNKNOWN_KIND = 7 => "unknown_kind";
        /// A switch is planned for the next tick already.
        BUSY = 8 => "busy";
    }
}
