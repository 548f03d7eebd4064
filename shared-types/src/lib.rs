//! # maglev-types: the wire contract of maglev-rt
//!
//! Every payload that crosses a process boundary lives here, and nothing else does.
//! All types are `#[repr(C)]`, fixed-size, made of `u64`/`u32`/`f64` fields and fixed
//! arrays of them, with explicit padding, so that any language with a C-compatible
//! struct layout (Rust, C, C++, Python `ctypes`) can publish or subscribe to them over
//! iceoryx2.
//!
//! Each payload carries an explicit, versioned iceoryx2 type name (`maglev::…Vn`),
//! except [`Handshake`], whose name is fixed forever so that any controller can
//! always announce which contract it speaks. iceoryx2 checks type name, size and
//! alignment when a port opens a service, but not field order: **any layout change
//! must bump the version suffix** and [`CONTRACT_VERSION`]. The sizes are asserted at
//! compile time below, so an accidental layout change fails the build.
//!
//! **One description per payload.** Every payload is declared once with the
//! [`payload!`] macro, which writes the struct and its field table
//! ([`desc::Described::DESC`]: name, type, offset, unit, meaning). The logger's MCAP
//! schemas, the Python `ctypes` mirrors (`sdk/python/maglev_sdk/contract.py`), the C
//! header (`sdk/c/maglev_contract.h`) and `docs/contract.md` are generated from those
//! tables ([`generate`]; `maglev contract write` refreshes the files, and a test
//! fails when a checked-in file differs from what the tables give).
//!
//! Conventions used by every field:
//! - world frame: stator fixed, `z` up (against gravity), origin at the nominal centre
//!   of mass (CM) of the levitated rotor;
//! - SI units, stated in every field's doc comment (`_m`, `_n`, `_nm`, `_a`, `_rad`,
//!   `_ns` suffixes repeat them in the name);
//! - times: `sim_time_ns` is simulated time since the start of the run; `*_time_ns`
//!   stamps taken from the host are `CLOCK_MONOTONIC` in nanoseconds, 0 when unused
//!   (for example in the in-process simulator).

use iceoryx2::prelude::ZeroCopySend;

pub mod cdr;
pub mod desc;
pub mod generate;
pub mod machine;
pub mod mb;

pub use desc::{Described, FieldDesc, PayloadDesc, Scalar};
pub use machine::{
    CanonicalBuf, CommandWire, Cone, Excursion, MAX_EXCURSIONS, Machine, MachineDesc, MachineKind,
    SensorWire, Stamped, TruthWire,
};
pub use mb::MbMotorMachine;

/// Version of the whole contract; bumped together with any `…Vn` type-name suffix.
/// A controller announces the version it speaks in its [`Handshake`].
///
/// History: 1, the first contract; 2, `LoopStatsV2` (interval percentiles, page
/// faults, command rejections by kind, per-stream counts) and the handshake; 3,
/// `LoopStatsV3` (the machine's excursions as `max_excursion`, named by the
/// machine's table, instead of the cone machine's three maxima).
pub const CONTRACT_VERSION: u32 = 3;

/// Number of lateral control currents: phases A, B, C of the upper unit, then of the
/// lower unit.
pub const LATERAL_CURRENTS: usize = 6;

/// Index names of [`ActuatorCommand::control_currents_a`] and
/// [`PlantTruth::applied_currents_a`].
pub const CURRENT_NAMES: [&str; LATERAL_CURRENTS] = ["A_U", "B_U", "C_U", "A_L", "B_L", "C_L"];

payload! {
    /// One sample of the five position sensors and the speed sensor (thesis Eqs.
    /// 21-22), published by the plant once per control period (default 100 µs).
    #[type_name = "maglev::SensorFrameV1"]
    pub struct SensorFrame {
        /// Control tick `k` this sample belongs to (0, 1, 2, …).
        #[unit = "1"]
        pub tick: u64,
        /// Simulated time of the sample, ns since the start of the run (`k · period`).
        #[unit = "ns"]
        pub sim_time_ns: u64,
        /// Host `CLOCK_MONOTONIC` when the plant published the frame, ns (0 in-process).
        #[unit = "ns"]
        pub publish_time_ns: u64,
        /// Upper radial sensor, x reading: displacement of the shaft point `hp/2` above
        /// the CM, sensor noise included.
        #[unit = "m"]
        pub upper_x_m: f64,
        /// Upper radial sensor, y reading.
        #[unit = "m"]
        pub upper_y_m: f64,
        /// Lower radial sensor, x reading (shaft point `hp/2` below the CM).
        #[unit = "m"]
        pub lower_x_m: f64,
        /// Lower radial sensor, y reading.
        #[unit = "m"]
        pub lower_y_m: f64,
        /// Axial sensor reading: z of the shaft point `hz` below the CM, so that the CM
        /// height is `axial_z_m + hz` (Eq. 21).
        #[unit = "m"]
        pub axial_z_m: f64,
        /// Measured rotor speed about the rotor axis.
        #[unit = "rad/s"]
        pub rotor_speed_rad_s: f64,
    }
}

impl SensorFrame {
    /// Whether every reading (five positions and the speed) is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        [
            self.upper_x_m,
            self.upper_y_m,
            self.lower_x_m,
            self.lower_y_m,
            self.axial_z_m,
            self.rotor_speed_rad_s,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// Status bits of [`ActuatorCommand::status`].
pub mod status {
    /// At least one PID output hit its saturation limit this tick.
    pub const SATURATED: u32 = 1 << 0;
    /// The thermal current limit scaled the currents down this tick.
    pub const CURRENT_LIMITED: u32 = 1 << 1;
    /// The controller is in (or asks for) its safe state: currents are zero.
    pub const SAFE_STATE: u32 = 1 << 2;
    /// The sensor frame looked invalid (non-finite values); the command holds the last
    /// good output.
    pub const BAD_INPUT: u32 = 1 << 3;
}

payload! {
    /// The controller's answer to one [`SensorFrame`]: control currents for the stator.
    #[type_name = "maglev::ActuatorCommandV1"]
    pub struct ActuatorCommand {
        /// Tick of the sensor frame this command answers.
        #[unit = "1"]
        pub tick: u64,
        /// Copy of `SensorFrame.publish_time_ns` of the answered frame.
        #[unit = "ns"]
        pub frame_publish_time_ns: u64,
        /// Host `CLOCK_MONOTONIC` when the controller received the frame (0 in-process).
        #[unit = "ns"]
        pub receive_time_ns: u64,
        /// Host `CLOCK_MONOTONIC` when the controller published this command.
        #[unit = "ns"]
        pub publish_time_ns: u64,
        /// Lateral control currents ΔI in the order A_U, B_U, C_U, A_L, B_L, C_L
        /// (subtracted from subphase 1, added to subphase 2 of each phase, Eq. 24).
        #[unit = "A"]
        pub control_currents_a: [f64; LATERAL_CURRENTS],
        /// Axial imbalance ΔI_P between the upper and lower unit (Eqs. 46-48); positive
        /// lifts the rotor.
        #[unit = "A"]
        pub axial_imbalance_a: f64,
        /// Identifier of the controller instance (any value, e.g. its process id; the
        /// plant does not trust it: it binds to the publisher of the handshake).
        #[unit = "-"]
        pub controller_id: u64,
        /// Bit set of `status` flags: 1 saturated, 2 current limited, 4 safe state, 8 bad
        /// input.
        #[unit = "-"]
        pub status: u32,
        /// Explicit padding; always 0.
        #[unit = "-"]
        pub reserved: u32,
    }
}

payload! {
    /// Full ground truth of the plant after a control tick: what the sensors try to see.
    #[type_name = "maglev::PlantTruthV1"]
    pub struct PlantTruth {
        /// Control tick `k`: the state at `sim_time_ns = k · period`.
        #[unit = "1"]
        pub tick: u64,
        /// Simulated time since the start of the run.
        #[unit = "ns"]
        pub sim_time_ns: u64,
        /// Host `CLOCK_MONOTONIC` when published (0 in-process).
        #[unit = "ns"]
        pub publish_time_ns: u64,
        /// Tick of the command being applied during the next period (`u64::MAX`: none yet).
        #[unit = "1"]
        pub command_tick: u64,
        /// CM position in the world frame.
        #[unit = "m"]
        pub position_m: [f64; 3],
        /// CM velocity in the world frame.
        #[unit = "m/s"]
        pub velocity_m_s: [f64; 3],
        /// Orientation quaternion body→world, `[w, x, y, z]`.
        #[unit = "1"]
        pub orientation_wxyz: [f64; 4],
        /// Angular velocity in the world frame.
        #[unit = "rad/s"]
        pub angular_velocity_rad_s: [f64; 3],
        /// Linear momentum (world).
        #[unit = "kg·m/s"]
        pub linear_momentum: [f64; 3],
        /// Angular momentum about the CM (world).
        #[unit = "kg·m²/s"]
        pub angular_momentum: [f64; 3],
        /// Tilt angles `[θx, θy]` of the rotor axis (thesis Fig. 4 convention).
        #[unit = "rad"]
        pub tilt_rad: [f64; 2],
        /// Rotor angle about its own axis, wrapped to `[0, 2π)`.
        #[unit = "rad"]
        pub rotor_angle_rad: f64,
        /// Rotor speed about its own axis.
        #[unit = "rad/s"]
        pub rotor_speed_rad_s: f64,
        /// Force of the stator on the rotor (world).
        #[unit = "N"]
        pub stator_force_n: [f64; 3],
        /// Torque of the stator on the rotor about the CM (world), motoring included.
        #[unit = "N·m"]
        pub stator_torque_nm: [f64; 3],
        /// External disturbance force (world), at the tick's start.
        #[unit = "N"]
        pub disturbance_force_n: [f64; 3],
        /// External disturbance torque (world), at the tick's start.
        #[unit = "N·m"]
        pub disturbance_torque_nm: [f64; 3],
        /// Lateral control currents actually flowing (command plus current noise).
        #[unit = "A"]
        pub applied_currents_a: [f64; LATERAL_CURRENTS],
        /// Axial imbalance actually flowing.
        #[unit = "A"]
        pub axial_imbalance_a: f64,
        /// Motoring current amplitude of the speed drive.
        #[unit = "A"]
        pub motoring_current_a: f64,
        /// Control ticks so far for which no fresh valid command had arrived in time.
        #[unit = "1"]
        pub stale_ticks: u64,
        /// Bit set of plant flags: 1 safe state applied this tick, 2 out of limits.
        #[unit = "-"]
        pub flags: u32,
        /// Explicit padding; always 0.
        #[unit = "-"]
        pub reserved: u32,
    }
}

/// Length of the canonical bytes of [`PlantTruth`] ([`Described::canonical_bytes`]):
/// every field but `publish_time_ns`.
pub const TRUTH_CANONICAL_LEN: usize = desc::canonical_len(&PlantTruth::DESC);

/// Which service a [`LoopStats`] or [`Event`] comes from.
pub mod service_id {
    /// The plant integrator.
    pub const PLANT: u32 = 1;
    /// The controller.
    pub const CONTROLLER: u32 = 2;
    /// The logger.
    pub const LOGGER: u32 = 3;
    /// The launcher (`maglev run`): only events, such as a controller restart.
    pub const LAUNCHER: u32 = 4;
    /// A bridge (`maglev bridge`): only events, such as `controller_bridged`.
    pub const BRIDGE: u32 = 5;
    /// Name of a service id.
    pub const fn name(id: u32) -> &'static str {
        match id {
            PLANT => "plant",
            CONTROLLER => "controller",
            LOGGER => "logger",
            LAUNCHER => "launcher",
            BRIDGE => "bridge",
            _ => "unknown",
        }
    }
}

payload! {
    /// Loop statistics of one service: published about once a second from the loop (a
    /// handful of counters and the interval's percentiles; the full distributions go
    /// to the HdrHistogram logs), and once more with `is_final = 1` when the service
    /// stops. A field a service does not measure is 0.
    #[type_name = "maglev::LoopStatsV3"]
    pub struct LoopStats {
        /// `service_id` of the publisher: 1 plant, 2 controller, 3 logger.
        #[unit = "-"]
        pub service: u32,
        /// 1 on the last sample a service publishes, else 0.
        #[unit = "-"]
        pub is_final: u32,
        /// The service's current control tick (plant: ticks done; controller: tick of
        /// the last frame answered; logger: last truth tick seen).
        #[unit = "1"]
        pub tick: u64,
        /// Simulated time of that tick.
        #[unit = "ns"]
        pub sim_time_ns: u64,
        /// Host `CLOCK_MONOTONIC` when published.
        #[unit = "ns"]
        pub publish_time_ns: u64,
        /// Loop iterations so far.
        #[unit = "1"]
        pub iterations: u64,
        /// Deadline misses so far.
        #[unit = "1"]
        pub deadline_misses: u64,
        /// Periods skipped by overrun so far (controller: frames skipped).
        #[unit = "1"]
        pub overruns: u64,
        /// Plant: ticks without a fresh valid command so far.
        #[unit = "1"]
        pub stale_ticks: u64,
        /// Plant: ticks in the safe state so far.
        #[unit = "1"]
        pub safe_state_ticks: u64,
        /// Samples published so far (plant: sensor frames; controller: commands;
        /// logger: messages written).
        #[unit = "1"]
        pub published: u64,
        /// Second stream published so far (plant: truth samples).
        #[unit = "1"]
        pub published_aux: u64,
        /// Largest period jitter in the interval since the previous sample.
        #[unit = "ns"]
        pub interval_max_jitter_ns: u64,
        /// 99th percentile of the period jitter in the interval.
        #[unit = "ns"]
        pub interval_p99_jitter_ns: u64,
        /// 99.9th percentile of the period jitter in the interval.
        #[unit = "ns"]
        pub interval_p999_jitter_ns: u64,
        /// Largest execution time in the interval.
        #[unit = "ns"]
        pub interval_max_exec_ns: u64,
        /// 99th percentile of the execution time in the interval.
        #[unit = "ns"]
        pub interval_p99_exec_ns: u64,
        /// Plant: the machine's largest excursions so far, in the order, units and
        /// names of its excursion table (`MachineDesc::excursions`; the cone machine:
        /// radial CM displacement m, tilt rad, |z| m); unused entries 0, NaN once
        /// the state was not finite.
        #[unit = "-"]
        pub max_excursion: [f64; 4],
        /// CPU time of the process in user mode so far.
        #[unit = "ns"]
        pub cpu_user_ns: u64,
        /// CPU time of the process in kernel mode so far.
        #[unit = "ns"]
        pub cpu_sys_ns: u64,
        /// Peak resident set size of the process so far.
        #[unit = "KiB"]
        pub max_rss_kib: u64,
        /// Minor page faults of the process so far.
        #[unit = "1"]
        pub minor_faults: u64,
        /// Major page faults (with I/O) of the process so far.
        #[unit = "1"]
        pub major_faults: u64,
        /// Plant: commands rejected because they came from a publisher other than the
        /// controller bound by the handshake.
        #[unit = "1"]
        pub rejected_commands: u64,
        /// Plant: commands rejected because a value was not finite (handled like a
        /// missed command).
        #[unit = "1"]
        pub invalid_commands: u64,
        /// Plant: commands whose currents exceeded the thermal limit and were scaled
        /// down.
        #[unit = "1"]
        pub clamped_commands: u64,
        /// Plant: commands for a tick whose frame was not published yet (ignored).
        #[unit = "1"]
        pub future_tick_commands: u64,
        /// Logger: samples received per stream `[sensor, command, truth]`.
        #[unit = "1"]
        pub received: [u64; 3],
        /// Logger: samples missing per stream (gaps in the tick sequence).
        #[unit = "1"]
        pub gaps: [u64; 3],
        /// Plant, final sample: SHA-256 of the truth trajectory (else zeros).
        #[unit = "-"]
        pub digest: [u8; 32],
    }
}

/// Kinds of [`Event`].
pub mod event_kind {
    /// A service started; `a = [core or u64::MAX, sched (1 FIFO, 0 other), priority,
    /// mlocked]`, `value` = process id.
    pub const SERVICE_START: u32 = 1;
    /// A service stopped; `a[0]` = iterations.
    pub const SERVICE_STOP: u32 = 2;
    /// The command answering `tick` had not arrived by the next deadline; `a[0]` =
    /// misses in a row.
    pub const DEADLINE_MISS: u32 = 3;
    /// The plant entered its safe state at `tick`.
    pub const SAFE_STATE_ENTER: u32 = 4;
    /// The plant left its safe state at `tick` (a controller answers again).
    pub const SAFE_STATE_EXIT: u32 = 5;
    /// The bound controller's command publisher disappeared at `tick` (it exited or
    /// crashed); the plant runs on in its safe state.
    pub const CONTROLLER_LOST: u32 = 6;
    /// The loop overran; `a[0]` = periods skipped.
    pub const OVERRUN: u32 = 7;
    /// A real-time request was refused; `a[0]` = the request (see `rt_request`).
    pub const RT_REFUSED: u32 = 8;
    /// The plant bound the controller that announced itself; `value` = its process
    /// id, `a = [runner kind, contract version, publisher id low 64 bits, high 64]`.
    pub const CONTROLLER_BOUND: u32 = 9;
    /// A command from a publisher other than the bound controller was rejected;
    /// `a[0]` = rejections so far, `a[1..3]` = the publisher id (low, high 64 bits).
    /// Published for the first rejection, then at most once a second.
    pub const COMMAND_REJECTED: u32 = 10;
    /// A command with a non-finite value was rejected; `a[0]` = so far. First, then at
    /// most once a second.
    pub const COMMAND_INVALID: u32 = 11;
    /// A command beyond the thermal current limit was scaled down; `a[0]` = so far,
    /// `value` = its peak current, A. First, then at most once a second.
    pub const COMMAND_CLAMPED: u32 = 12;
    /// An announcement was refused; `a[0]`: 1 wrong nonce, 2 contract mismatch, 3
    /// already bound; `value` = the announcer's process id.
    pub const HANDSHAKE_REFUSED: u32 = 13;
    /// The plant's state or a sensor reading became non-finite (NaN or infinite) at
    /// `tick`: nothing after it is physics, and the run is NOT STABLE. Published once.
    pub const NON_FINITE_STATE: u32 = 14;
    /// The rotor touched a touchdown (backup) bearing at `tick`: a limit violation,
    /// the run is NOT STABLE. `a = [touchdowns so far]`. Published at each touchdown,
    /// at most once a second.
    pub const TOUCHDOWN: u32 = 15;
    /// The rotor left the touchdown bearings at `tick`; `a = [ticks spent on them
    /// this time]`. Published with each published touchdown's end.
    pub const LIFTOFF: u32 = 16;
    /// The launcher restarted the controller (`[run] controller_restart`); `a =
    /// [restart number, exit code or u64::MAX when killed by a signal, signal]`,
    /// `value` = the new process id.
    pub const CONTROLLER_RESTARTED: u32 = 17;
    /// After a controller was lost, the rotor is back within 0.1 mm of the reference
    /// for 50 ms at `tick`; `value` = seconds from the loss to re-levitation.
    pub const RELEVITATED: u32 = 18;
    /// The publishing service saw the plant's process end (its watchdog: an exit at
    /// the end of the run, or a death); `value` = the plant's process id. The
    /// service then stops.
    pub const PLANT_LOST: u32 = 19;
    /// The logger's recording reached a disk budget (`[logger] max_full_rate_mb`,
    /// `max_total_mb`): `a = [last tick recorded at full rate (sensor frames and
    /// commands), the decimation from then on (every Nth tick; 0: the 10 kHz
    /// streams are no longer recorded), the recording's size in bytes]`.
    pub const RECORDING_REDUCED: u32 = 20;
    /// A plant-side bridge announced a controller of another host (or iceoryx2
    /// domain) to the plant as itself: the plant binds the bridge's process and
    /// command publisher. `value` = the bridge's process id, `a = [the
    /// controller's process id on its host, its runner kind, its command publisher
    /// id low 64 bits, high 64 bits]`. Published by the bridge (service 5) at each
    /// binding.
    pub const CONTROLLER_BRIDGED: u32 = 21;
    /// Name of a kind.
    pub const fn name(kind: u32) -> &'static str {
        match kind {
            SERVICE_START => "service_start",
            SERVICE_STOP => "service_stop",
            DEADLINE_MISS => "deadline_miss",
            SAFE_STATE_ENTER => "safe_state_enter",
            SAFE_STATE_EXIT => "safe_state_exit",
            CONTROLLER_LOST => "controller_lost",
            OVERRUN => "overrun",
            RT_REFUSED => "rt_refused",
            CONTROLLER_BOUND => "controller_bound",
            COMMAND_REJECTED => "command_rejected",
            COMMAND_INVALID => "command_invalid",
            COMMAND_CLAMPED => "command_clamped",
            HANDSHAKE_REFUSED => "handshake_refused",
            NON_FINITE_STATE => "non_finite_state",
            TOUCHDOWN => "touchdown",
            LIFTOFF => "liftoff",
            CONTROLLER_RESTARTED => "controller_restarted",
            RELEVITATED => "relevitated",
            PLANT_LOST => "plant_lost",
            RECORDING_REDUCED => "recording_reduced",
            CONTROLLER_BRIDGED => "controller_bridged",
            _ => "unknown",
        }
    }
    /// Every kind, in number order.
    pub const ALL: [u32; 21] = [
        SERVICE_START,
        SERVICE_STOP,
        DEADLINE_MISS,
        SAFE_STATE_ENTER,
        SAFE_STATE_EXIT,
        CONTROLLER_LOST,
        OVERRUN,
        RT_REFUSED,
        CONTROLLER_BOUND,
        COMMAND_REJECTED,
        COMMAND_INVALID,
        COMMAND_CLAMPED,
        HANDSHAKE_REFUSED,
        NON_FINITE_STATE,
        TOUCHDOWN,
        LIFTOFF,
        CONTROLLER_RESTARTED,
        RELEVITATED,
        PLANT_LOST,
        RECORDING_REDUCED,
        CONTROLLER_BRIDGED,
    ];
}

/// Real-time requests a service makes at start, as named in `Event.a[0]` of an
/// `rt_refused` event.
pub mod rt_request {
    /// Pinning to the configured core.
    pub const CORE_AFFINITY: u32 = 1;
    /// SCHED_FIFO at the configured priority.
    pub const SCHED_FIFO: u32 = 2;
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub const MLOCKALL: u32 = 3;
    /// The timer slack (`PR_SET_TIMERSLACK`).
    pub const TIMER_SLACK: u32 = 4;
    /// A CPU wake-up latency bound through `/dev/cpu_dma_latency`.
    pub const CPU_DMA_LATENCY: u32 = 5;
    /// An explicit SCHED_OTHER (priority 0).
    pub const SCHED_OTHER: u32 = 6;
    /// Name of a request.
    pub const fn name(code: u32) -> &'static str {
        match code {
            CORE_AFFINITY => "core affinity",
            SCHED_FIFO => "SCHED_FIFO",
            MLOCKALL => "mlockall",
            TIMER_SLACK => "timer slack",
            CPU_DMA_LATENCY => "cpu_dma_latency",
            SCHED_OTHER => "SCHED_OTHER",
            _ => "unknown",
        }
    }
}

payload! {
    /// Something that happened in a service (rare compared with the 10 kHz streams).
    #[type_name = "maglev::EventV1"]
    pub struct Event {
        /// `service_id` of the publisher: 1 plant, 2 controller, 3 logger.
        #[unit = "-"]
        pub service: u32,
        /// `event_kind` (see the list of kinds).
        #[unit = "-"]
        pub kind: u32,
        /// Control tick concerned.
        #[unit = "1"]
        pub tick: u64,
        /// Simulated time of that tick.
        #[unit = "ns"]
        pub sim_time_ns: u64,
        /// Host `CLOCK_MONOTONIC` when published.
        #[unit = "ns"]
        pub publish_time_ns: u64,
        /// Kind-specific value.
        #[unit = "-"]
        pub value: f64,
        /// Kind-specific integers.
        #[unit = "-"]
        pub a: [u64; 4],
    }
}

/// Who runs a controller, as announced in [`Handshake::runner`].
pub mod runner {
    /// Unknown or hand-written.
    pub const OTHER: u32 = 0;
    /// The built-in PID (`maglev controller`).
    pub const BUILTIN: u32 = 1;
    /// A Rust controller through `maglev_controller::serve`.
    pub const RUST_SDK: u32 = 2;
    /// A Python controller through `maglev_sdk.run`.
    pub const PYTHON_SDK: u32 = 3;
    /// A C or C++ controller using `maglev_contract.h`.
    pub const C: u32 = 4;
    /// Name of a runner kind.
    pub const fn name(kind: u32) -> &'static str {
        match kind {
            BUILTIN => "builtin",
            RUST_SDK => "rust-sdk",
            PYTHON_SDK => "python-sdk",
            C => "c",
            _ => "other",
        }
    }
}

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
}

/// `[low 64 bits, high 64 bits]` of `v`.
pub const fn split_u128(v: u128) -> [u64; 2] {
    [v as u64, (v >> 64) as u64]
}

/// The u128 of `[low, high]`.
pub const fn join_u128(v: [u64; 2]) -> u128 {
    (v[0] as u128) | ((v[1] as u128) << 64)
}

/// `s` in a NUL-padded fixed array (cut at `N` bytes, at a character boundary).
pub fn fixed_str<const N: usize>(s: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let mut end = s.len().min(N);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&s.as_bytes()[..end]);
    out
}

/// The text of a NUL-padded fixed array (lossy for invalid UTF-8).
pub fn fixed_to_string(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

const _: () = assert!(core::mem::size_of::<LoopStats>() == 312);
const _: () = assert!(core::mem::size_of::<Event>() == 72);
const _: () = assert!(core::mem::size_of::<Handshake>() == 224);

/// Plant flag: no valid command, the plant applied its safe state (zero currents).
pub const PLANT_FLAG_SAFE_STATE: u32 = 1 << 0;
/// Plant flag: the rotor left the mechanical limits (touch-down on the backup bearing).
pub const PLANT_FLAG_OUT_OF_LIMITS: u32 = 1 << 1;

const _: () = assert!(core::mem::size_of::<SensorFrame>() == 72);
const _: () = assert!(core::mem::align_of::<SensorFrame>() == 8);
const _: () = assert!(core::mem::size_of::<ActuatorCommand>() == 104);
const _: () = assert!(core::mem::align_of::<ActuatorCommand>() == 8);
const _: () = assert!(core::mem::size_of::<PlantTruth>() == 392);
const _: () = assert!(core::mem::align_of::<PlantTruth>() == 8);

/// Every payload of the contract, in the order the documents list them: the cone
/// machine's three, the ones every machine shares, the MB motor's three.
pub const PAYLOADS: [&PayloadDesc; 9] = [
    &SensorFrame::DESC,
    &ActuatorCommand::DESC,
    &PlantTruth::DESC,
    &LoopStats::DESC,
    &Event::DESC,
    &Handshake::DESC,
    &mb::MbSensorFrame::DESC,
    &mb::MbDamperCommand::DESC,
    &mb::MbPlantTruth::DESC,
];

/// The streams of one maglev-rt instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Plant → controller(s), logger: [`SensorFrame`].
    Sensor,
    /// Controller → plant, logger: [`ActuatorCommand`].
    Command,
    /// Plant → logger: [`PlantTruth`].
    Truth,
    /// Every service → logger: [`LoopStats`].
    Stats,
    /// Every service → logger: [`Event`].
    Events,
    /// Controller → plant: [`Handshake`].
    Handshake,
}

impl Stream {
    /// Every stream, in the order the plant creates them.
    pub const ALL: [Stream; 6] = [
        Stream::Sensor,
        Stream::Command,
        Stream::Truth,
        Stream::Stats,
        Stream::Events,
        Stream::Handshake,
    ];

    /// Last path element of the iceoryx2 service name.
    pub const fn suffix(self) -> &'static str {
        match self {
            Stream::Sensor => "sensor",
            Stream::Command => "command",
            Stream::Truth => "truth",
            Stream::Stats => "stats",
            Stream::Events => "events",
            Stream::Handshake => "handshake",
        }
    }

    /// The payload the stream carries in a run of `machine` (the sensor, command
    /// and truth streams carry the machine's own types).
    pub const fn payload_for(self, machine: &MachineDesc) -> &'static PayloadDesc {
        match self {
            Stream::Sensor => machine.sensor,
            Stream::Command => machine.command,
            Stream::Truth => machine.truth,
            Stream::Stats => &LoopStats::DESC,
            Stream::Events => &Event::DESC,
            Stream::Handshake => &Handshake::DESC,
        }
    }

    /// Samples a late subscriber still gets: none for the 10 kHz streams, the recent
    /// ones for stats, events and announcements (so that a service's start event is
    /// not lost when it starts before the logger has subscribed).
    pub const fn history(self) -> usize {
        match self {
            Stream::Sensor | Stream::Command | Stream::Truth => 0,
            Stream::Stats | Stream::Events => 64,
            Stream::Handshake => 4,
        }
    }

    /// Publishers the stream admits: one for the 10 kHz streams (in particular one
    /// controller: a restarted one cleans up its dead predecessor's node first);
    /// for stats, events and announcements six: the three services, a dead
    /// controller not cleaned up yet and its successor, and a tool.
    pub const fn max_publishers(self) -> usize {
        match self {
            Stream::Sensor | Stream::Command | Stream::Truth => 1,
            Stream::Stats | Stream::Events | Stream::Handshake => 6,
        }
    }
}

/// iceoryx2 service name of `stream` in `namespace`: `maglev/<namespace>/<stream>`.
///
/// Namespaces keep concurrent instances (tests, several benches) apart.
pub fn service_name(namespace: &str, stream: Stream) -> String {
    format!("maglev/{namespace}/{}", stream.suffix())
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::ZeroCopySend;

    #[test]
    fn type_names_are_versioned() {
        // SAFETY: `type_name` is unsafe only because a wrong manual impl could lie; the
        // derive generates it from the attribute.
        #[allow(unsafe_code)]
        let names = unsafe {
            [
                SensorFrame::type_name(),
                ActuatorCommand::type_name(),
                PlantTruth::type_name(),
                LoopStats::type_name(),
                Handshake::type_name(),
            ]
        };
        assert_eq!(
            names,
            [
                "maglev::SensorFrameV1",
                "maglev::ActuatorCommandV1",
                "maglev::PlantTruthV1",
                "maglev::LoopStatsV3",
                "maglev::Handshake",
            ]
        );
    }

    #[test]
    fn canonical_bytes_cover_everything_but_the_host_stamp() {
        let a = PlantTruth {
            tick: 3,
            flags: 1,
            position_m: [1.0, 2.0, 3.0],
            motoring_current_a: 5.0,
            ..PlantTruth::default()
        };
        let b = PlantTruth {
            publish_time_ns: 99,
            ..a
        };
        let bytes = |t: &PlantTruth| CanonicalBuf::default().of(t).to_vec();
        assert_eq!(bytes(&a).len(), TRUTH_CANONICAL_LEN);
        assert_eq!(TRUTH_CANONICAL_LEN, core::mem::size_of::<PlantTruth>() - 8);
        assert_eq!(bytes(&a), bytes(&b));
        let c = PlantTruth {
            stale_ticks: 1,
            ..a
        };
        assert_ne!(bytes(&a), bytes(&c));
        let d = PlantTruth {
            motoring_current_a: 5.5,
            ..a
        };
        assert_ne!(bytes(&a), bytes(&d));
        // Every float field is checked.
        assert!(a.all_finite());
        let mut e = a;
        e.disturbance_torque_nm[2] = f64::NAN;
        assert!(!e.all_finite());
        // Field order, little-endian, the stamp left out.
        assert_eq!(bytes(&a)[..8], 3u64.to_le_bytes());
        assert_eq!(bytes(&a)[24..32], 1.0f64.to_le_bytes());
    }

    #[test]
    fn field_tables_match_the_structs() {
        for p in PAYLOADS {
            // Fields are contiguous apart from explicit padding: each starts where the
            // previous ended (rounded up to its alignment), the last ends at the size.
            let mut end = 0;
            for f in p.fields {
                assert_eq!(f.offset, end, "{}.{}: implicit padding", p.name, f.name);
                end = f.offset + f.size();
                assert!(!f.unit.is_empty(), "{}.{} has no unit", p.name, f.name);
                assert!(!f.doc_line().is_empty(), "{}.{} has no doc", p.name, f.name);
            }
            assert_eq!(end, p.size, "{}: fields do not fill the struct", p.name);
            assert!(!p.doc_line().is_empty());
        }
        assert_eq!(SensorFrame::DESC.type_name, "maglev::SensorFrameV1");
        let f = ActuatorCommand::DESC.field("control_currents_a");
        assert_eq!(
            f.map(|f| (f.kind, f.len, f.unit)),
            Some((Scalar::F64, 6, "A"))
        );
    }

    #[test]
    fn handshake_round_trips_the_publisher_id_and_names() {
        let id = 0x0123_4567_89ab_cdef_fedc_ba98_7654_3210_u128;
        let h = Handshake::new(runner::RUST_SDK, "rust test", 42, id);
        assert_eq!(h.publisher_id(), id);
        assert_eq!(
            fixed_to_string(&h.command_type_name),
            "maglev::ActuatorCommandV1"
        );
        assert_eq!(h.command_type_size, 104);
        assert_eq!(h.magic.to_le_bytes(), *b"MAGLEVHS");
        let cut: [u8; 4] = fixed_str("aé€b");
        assert_eq!(fixed_to_string(&cut), "aé");
    }

    #[test]
    fn every_event_kind_has_a_name() {
        for k in event_kind::ALL {
            assert_ne!(event_kind::name(k), "unknown", "{k}");
        }
    }

    #[test]
    fn service_names_are_namespaced() {
        assert_eq!(service_name("t1", Stream::Sensor), "maglev/t1/sensor");
        assert_eq!(service_name("t1", Stream::Command), "maglev/t1/command");
        assert_ne!(
            service_name("a", Stream::Truth),
            service_name("b", Stream::Truth)
        );
    }
}
