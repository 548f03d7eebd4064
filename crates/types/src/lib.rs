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

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

pub mod cdr;
pub mod codes;
pub mod control;
pub mod desc;
pub mod generate;
pub mod handshake;
pub mod kinds;
pub mod machine;
pub mod mb;
pub mod stream;

pub use control::{
    CONTROL_MAGIC, ControlRequest, ControlResponse, control_kind, control_refusal,
    control_service_name,
};
pub use desc::{Described, FieldDesc, PayloadDesc, Scalar};
pub use handshake::{HANDSHAKE_MAGIC, Handshake, Refusal, TYPE_NAME_LEN};
pub use kinds::MachineKind;
pub use machine::{
    Actuated, CanonicalBuf, CommandWire, Cone, Excursion, MAX_ACTUATORS, MAX_EXCURSIONS, Machine,
    MachineDesc, SensorWire, Stamped, TruthWire,
};
pub use mb::MbMotorMachine;
pub use stream::{
    MAIN_CONTROLLER, MAX_CONTROLLER_NAME, MAX_CONTROLLERS, Stream, align_service_name,
    command_service_name, controller_name_problem, service_name,
};

/// Version of the whole contract; bumped together with any `…Vn` type-name suffix.
/// A controller announces the version it speaks in its [`Handshake`].
///
/// History: 1, the first contract; 2, `LoopStatsV2` (interval percentiles, page
/// faults, command rejections by kind, per-stream counts) and the handshake; 3,
/// `LoopStatsV3` (the machine's excursions as `max_excursion`, named by the
/// machine's table, instead of the cone machine's three maxima); 4, `LoopStatsV4`
/// (the plant's deadline misses by cause, `misses_by_cause`); 5, several
/// controllers in one run: each publishes on the command stream of its name
/// (`MAGLEV_CONTROLLER_NAME`, [`command_service_name`]), and the stats, events
/// and handshake streams admit twelve publishers; 6, the align stream of each
/// controller ([`align_service_name`]: the plant's last applied command before
/// it makes that controller the active one) and the `controller_aligned` event.
pub const CONTRACT_VERSION: u32 = 6;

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

codes! {
    /// Status bits of [`ActuatorCommand::status`].
    pub mod status {
        title = "ActuatorCommand.status bits", prefix = "STATUS", unknown = "unknown";
        /// At least one PID output hit its saturation limit this tick.
        SATURATED = 1 << 0 => "saturated";
        /// The thermal current limit scaled the currents down this tick.
        CURRENT_LIMITED = 1 << 1 => "current_limited";
        /// The controller is in (or asks for) its safe state: currents are zero.
        SAFE_STATE = 1 << 2 => "safe_state";
        /// The sensor frame looked invalid (non-finite values); the command holds the
        /// last good output.
        BAD_INPUT = 1 << 3 => "bad_input";
    }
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

codes! {
    /// Which service a [`LoopStats`] or [`Event`] comes from.
    pub mod service_id {
        title = "service ids (LoopStats.service, Event.service)", prefix = "SERVICE", unknown = "unknown";
        /// The plant integrator.
        PLANT = 1 => "plant";
        /// The controller.
        CONTROLLER = 2 => "controller";
        /// The logger.
        LOGGER = 3 => "logger";
        /// The launcher (`maglev run`): only events, such as a controller restart.
        LAUNCHER = 4 => "launcher";
        /// A bridge (`maglev bridge`): only events, such as `controller_bridged`.
        BRIDGE = 5 => "bridge";
    }
}

payload! {
    /// Loop statistics of one service: published about once a second from the loop (a
    /// handful of counters and the interval's percentiles; the full distributions go
    /// to the HdrHistogram logs), and once more with `is_final = 1` when the service
    /// stops. A field a service does not measure is 0.
    #[type_name = "maglev::LoopStatsV4"]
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
        /// Plant: deadline misses by cause, indexed by `miss_cause` (the plant woke
        /// late, the frame reached the controller late, the controller computed
        /// late, the answer reached the plant late, never answered); they add up to
        /// `deadline_misses`.
        #[unit = "1"]
        pub misses_by_cause: [u64; 5],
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

codes! {
    /// Kinds of [`Event`].
    pub mod event_kind {
        title = "event kinds (Event.kind)", prefix = "EVENT", unknown = "unknown";
        /// A service started; `a = [core or u64::MAX, sched (1 FIFO, 0 other), priority,
        /// mlocked]`, `value` = process id.
        SERVICE_START = 1 => "service_start";
        /// A service stopped; `a[0]` = iterations.
        SERVICE_STOP = 2 => "service_stop";
        /// The command answering `tick` had not arrived by the next deadline; `a[0]` =
        /// misses in a row.
        DEADLINE_MISS = 3 => "deadline_miss";
        /// The plant entered its safe state at `tick`.
        SAFE_STATE_ENTER = 4 => "safe_state_enter";
        /// The plant left its safe state at `tick` (a controller answers again).
        SAFE_STATE_EXIT = 5 => "safe_state_exit";
        /// The bound controller's command publisher disappeared at `tick` (it exited or
        /// crashed); the plant runs on in its safe state.
        CONTROLLER_LOST = 6 => "controller_lost";
        /// The loop overran; `a[0]` = periods skipped.
        OVERRUN = 7 => "overrun";
        /// A real-time request was refused; `a[0]` = the request (see `rt_request`).
        RT_REFUSED = 8 => "rt_refused";
        /// The plant bound the controller that announced itself; `value` = its process
        /// id, `a = [runner kind, contract version + (its index in [[controllers]] <<
        /// 32), publisher id low 64 bits, high 64]`.
        CONTROLLER_BOUND = 9 => "controller_bound";
        /// A command from a publisher other than the bound controller was rejected;
        /// `a[0]` = rejections so far, `a[1..3]` = the publisher id (low, high 64 bits).
        /// Published for the first rejection, then at most once a second.
        COMMAND_REJECTED = 10 => "command_rejected";
        /// A command with a non-finite value was rejected; `a[0]` = so far. First, then at
        /// most once a second.
        COMMAND_INVALID = 11 => "command_invalid";
        /// A command beyond the thermal current limit was scaled down; `a[0]` = so far,
        /// `value` = its peak current, A. First, then at most once a second.
        COMMAND_CLAMPED = 12 => "command_clamped";
        /// An announcement was refused; `a[0]` = the reason (a `refusal` code: wrong
        /// nonce, contract mismatch, already bound, not a maglev handshake, wrong
        /// pid, ghost publisher, not of this run), `value` = the pid it claims.
        HANDSHAKE_REFUSED = 13 => "handshake_refused";
        /// The plant's state or a sensor reading became non-finite (NaN or infinite) at
        /// `tick`: nothing after it is physics, and the run is NOT STABLE. Published once.
        NON_FINITE_STATE = 14 => "non_finite_state";
        /// The rotor touched a touchdown (backup) bearing at `tick`: a limit violation,
        /// the run is NOT STABLE. `a = [touchdowns so far]`. Published at each touchdown,
        /// at most once a second.
        TOUCHDOWN = 15 => "touchdown";
        /// The rotor left the touchdown bearings at `tick`; `a = [ticks spent on them
        /// this time]`. Published with each published touchdown's end.
        LIFTOFF = 16 => "liftoff";
        /// The launcher restarted the controller (`[run] controller_restart`); `a =
        /// [restart number, exit code or u64::MAX when killed by a signal, signal]`,
        /// `value` = the new process id.
        CONTROLLER_RESTARTED = 17 => "controller_restarted";
        /// After a controller was lost, the rotor is back within 0.1 mm of the reference
        /// for 50 ms at `tick`; `value` = seconds from the loss to re-levitation.
        RELEVITATED = 18 => "relevitated";
        /// The publishing service saw the plant's process end (its watchdog: an exit at
        /// the end of the run, or a death); `value` = the plant's process id. The
        /// service then stops.
        PLANT_LOST = 19 => "plant_lost";
        /// The logger's recording reached a disk budget (`[logger] max_full_rate_mb`,
        /// `max_total_mb`): `a = [last tick recorded at full rate (sensor frames and
        /// commands), the decimation from then on (every Nth tick; 0: the 10 kHz
        /// streams are no longer recorded), the recording's size in bytes]`.
        RECORDING_REDUCED = 20 => "recording_reduced";
        /// A plant-side bridge announced a controller of another host (or iceoryx2
        /// domain) to the plant as itself: the plant binds the bridge's process and
        /// command publisher. `value` = the bridge's process id, `a = [the
        /// controller's process id on its host, its runner kind, its command publisher
        /// id low 64 bits, high 64 bits]`. Published by the bridge (service 5) at each
        /// binding.
        CONTROLLER_BRIDGED = 21 => "controller_bridged";
        /// Lockstep: the plant has waited `value` seconds for the answer to frame
        /// `tick` from a controller that is alive, `a = [its process id, 0, 0, 0]`.
        /// Published every 5 s of one wait; the plant goes on waiting (no tick of a
        /// lockstep run depends on the wall clock).
        CONTROLLER_WAITING = 22 => "controller_waiting";
        /// Lockstep: the run reached `[run] lockstep_wall_limit_ms` and ended at
        /// `tick` (the ticks before it done, none of them changed), `value` = the
        /// loop's wall time, s.
        WALL_LIMIT = 23 => "wall_limit";
        /// The logger's queue to its recording thread was full (the disk stalled
        /// longer than `[logger] buffer_s`): samples were dropped. Published at the
        /// start of the loss and at its end, `a = [queue (0 sensor, 1 command, 2
        /// truth, 3 statistics and events), samples dropped in this loss (0 at its
        /// start), 1 at its start / 0 at its end, samples of that queue dropped in
        /// the run so far]`.
        RECORDING_OVERFLOW = 24 => "recording_overflow";
        /// The active controller had no valid answer to frame `tick` (missed,
        /// invalid, or gone) and the plant applied the fallback's answer to the same
        /// frame instead, in the same tick: `a = [the fallback's index in
        /// [[controllers]], why (0 missed, 1 invalid, 2 the active is gone), ticks
        /// on the fallback so far, 0]`. Published when the fallback takes over.
        FALLBACK_ENGAGED = 25 => "fallback_engaged";
        /// The active controller's answers are applied again (`[run]
        /// fallback_policy = "return"`): `a = [ticks the fallback's answers were
        /// applied in this stretch, 0, 0, 0]`.
        FALLBACK_RELEASED = 26 => "fallback_released";
        /// A shadow or fallback controller is gone (its command publisher or its
        /// process): it is unbound and the run goes on; `a = [its index in
        /// [[controllers]], 0, 0, 0]`, `value` = its process id.
        PEER_LOST = 27 => "peer_lost";
        /// The active controller changed at the tick boundary `tick` (`[[controllers]]`
        /// `switch_at_tick`, or `maglev ctl switch`): `a = [the index in
        /// [[controllers]] of the one active before, of the one active from `tick`
        /// on, 1 if the plant sent it the command to align with a tick before (0:
        /// it had none to send), 0]`.
        CONTROLLER_SWITCHED = 28 => "controller_switched";
        /// A switch to a controller that is gone was not made; `a = [its index in
        /// [[controllers]], 0, 0, 0]`, `value` = its process id.
        SWITCH_REFUSED = 29 => "switch_refused";
        /// A controller took the sample on its align stream (the command the
        /// plant applied last) before answering frame `tick`, the first frame
        /// whose answer the plant applies from it (bumpless transfer). `a = [1
        /// if it has an align hook and aligned its state (0: it has none), 0,
        /// 0, 0]`. Published by the controller.
        CONTROLLER_ALIGNED = 30 => "controller_aligned";
    }
}

codes! {
    /// Why the plant missed a deadline (the index into
    /// `LoopStats.misses_by_cause`): of the late answer's four delays — the plant's
    /// wake-up before it published the frame, the frame's way to the controller,
    /// the controller's computation, the answer's way back — the largest, from
    /// the stamps the answer carries; or no answer at all.
    pub mod miss_cause {
        title = "deadline-miss causes (index of LoopStats.misses_by_cause)", prefix = "MISS", unknown = "unknown";
        /// The plant woke late for the frame's tick (the host).
        PLANT_WOKE_LATE = 0 => "plant_woke_late";
        /// The frame reached the controller late (the host or the transport).
        FRAME_LATE = 1 => "frame_late";
        /// The controller took long to compute its answer (the controller).
        CONTROLLER_LATE = 2 => "controller_late";
        /// The answer reached the plant late (the transport).
        ANSWER_LATE = 3 => "answer_late";
        /// No answer to the frame ever came (the controller skipped the frame,
        /// stopped or was lost).
        NEVER_ANSWERED = 4 => "never_answered";
    }
}

codes! {
    /// Real-time requests a service makes at start, as named in `Event.a[0]` of an
    /// `rt_refused` event.
    pub mod rt_request {
        title = "real-time requests (Event.a[0] of rt_refused)", prefix = "RT_REQUEST", unknown = "unknown";
        /// Pinning to the configured core.
        CORE_AFFINITY = 1 => "core affinity";
        /// SCHED_FIFO at the configured priority.
        SCHED_FIFO = 2 => "SCHED_FIFO";
        /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
        MLOCKALL = 3 => "mlockall";
        /// The timer slack (`PR_SET_TIMERSLACK`).
        TIMER_SLACK = 4 => "timer slack";
        /// A CPU wake-up latency bound through `/dev/cpu_dma_latency`.
        CPU_DMA_LATENCY = 5 => "cpu_dma_latency";
        /// An explicit SCHED_OTHER (priority 0).
        SCHED_OTHER = 6 => "SCHED_OTHER";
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

codes! {
    /// Who runs a controller, as announced in [`Handshake::runner`].
    pub mod runner {
        title = "runner kinds (Handshake.runner)", prefix = "RUNNER", unknown = "unknown";
        /// Unknown or hand-written.
        OTHER = 0 => "other";
        /// The built-in controller (`maglev controller`).
        BUILTIN = 1 => "builtin";
        /// A Rust controller through `maglev_controller::serve`.
        RUST_SDK = 2 => "rust-sdk";
        /// A Python controller through `maglev_sdk.run`.
        PYTHON_SDK = 3 => "python-sdk";
        /// A C or C++ controller through the C ABI runner (`maglev_serve` of
        /// libmaglev_c), or one on `maglev_contract.h` by hand.
        C = 4 => "c";
    }
}

codes! {
    /// Why an announcement ([`Handshake`]) was refused: `Event.a[0]` of
    /// `handshake_refused`, and [`Refusal::reason`].
    pub mod refusal {
        title = "handshake refusal reasons (Event.a[0] of handshake_refused)", prefix = "REFUSAL", unknown = "unknown";
        /// The nonce is not the one the launcher gave the controller it started.
        WRONG_NONCE = 1 => "wrong_nonce";
        /// The contract version, or a type name or size, differs from the plant's.
        CONTRACT_MISMATCH = 2 => "contract_mismatch";
        /// The plant has bound a controller already.
        ALREADY_BOUND = 3 => "already_bound";
        /// The magic is not `MAGLEVHS`: not a maglev handshake.
        NOT_MAGLEV = 4 => "not_maglev";
        /// The pid it claims is not that of the process that published it.
        WRONG_PID = 5 => "wrong_pid";
        /// Its command publisher is not on the command stream, or is another
        /// process's (a ghost).
        GHOST_PUBLISHER = 6 => "ghost_publisher";
        /// The announcer was not started by the run's launcher (not one of its
        /// descendants): a process of the same user that read the nonce.
        NOT_OF_THIS_RUN = 7 => "not_of_this_run";
    }
}

codes! {
    /// Exit status of `maglev run`, `maglev soak`, `maglev replay` and `maglev
    /// report`: one table for the whole project.
    pub mod exit_status {
        title = "exit statuses of maglev run, soak, replay and report", prefix = "EXIT", unknown = "unknown";
        /// Every service exited cleanly and every verdict passed (STABLE).
        CLEAN = 0 => "clean";
        /// The run completed, but the rotor went beyond a limit (NOT STABLE) or a
        /// verdict failed.
        NOT_STABLE = 1 => "not_stable";
        /// A service failed (did not start, could not connect, crashed, exited with
        /// an error) or the results could not be saved, whatever the rotor did.
        SERVICE_FAILED = 2 => "service_failed";
        /// Faults occurred and were recovered, or a verdict could not be fully
        /// checked.
        RECOVERED = 3 => "recovered";
        /// A recording is damaged (truncated, failed checksums, undecodable).
        DAMAGED_RECORDING = 4 => "damaged_recording";
    }
}

/// Every code table, in the order of the mirrors and the contract document.
pub const CODE_TABLES: [&codes::CodeTable; 11] = [
    &status::TABLE,
    &service_id::TABLE,
    &runner::TABLE,
    &event_kind::TABLE,
    &rt_request::TABLE,
    &refusal::TABLE,
    &exit_status::TABLE,
    &plant_flag::TABLE,
    &miss_cause::TABLE,
    &control_kind::TABLE,
    &control_refusal::TABLE,
];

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

const _: () = assert!(core::mem::size_of::<LoopStats>() == 352);
const _: () = assert!(core::mem::size_of::<Event>() == 72);
const _: () = assert!(core::mem::size_of::<Handshake>() == 224);

codes! {
    /// Bits of [`PlantTruth::flags`] (and the MB motor's truth flags).
    pub mod plant_flag {
        title = "PlantTruth.flags bits", prefix = "PLANT_FLAG", unknown = "unknown";
        /// No valid command: the plant applied its safe state (zero currents) this
        /// tick.
        SAFE_STATE = 1 << 0 => "safe_state";
        /// The rotor left the mechanical limits (touch-down on the backup bearing).
        OUT_OF_LIMITS = 1 << 1 => "out_of_limits";
    }
}

/// [`plant_flag::SAFE_STATE`].
pub const PLANT_FLAG_SAFE_STATE: u32 = plant_flag::SAFE_STATE;
/// [`plant_flag::OUT_OF_LIMITS`].
pub const PLANT_FLAG_OUT_OF_LIMITS: u32 = plant_flag::OUT_OF_LIMITS;

const _: () = assert!(core::mem::size_of::<SensorFrame>() == 72);
const _: () = assert!(core::mem::align_of::<SensorFrame>() == 8);
const _: () = assert!(core::mem::size_of::<ActuatorCommand>() == 104);
const _: () = assert!(core::mem::align_of::<ActuatorCommand>() == 8);
const _: () = assert!(core::mem::size_of::<PlantTruth>() == 392);
const _: () = assert!(core::mem::align_of::<PlantTruth>() == 8);

/// Every payload of the contract, in the order the documents list them: the cone
/// machine's three, the ones every machine shares, the MB motor's three.
pub const PAYLOADS: [&PayloadDesc; 11] = [
    &SensorFrame::DESC,
    &ActuatorCommand::DESC,
    &PlantTruth::DESC,
    &LoopStats::DESC,
    &Event::DESC,
    &Handshake::DESC,
    &mb::MbSensorFrame::DESC,
    &mb::MbDamperCommand::DESC,
    &mb::MbPlantTruth::DESC,
    &ControlRequest::DESC,
    &ControlResponse::DESC,
];

#[cfg(test)]
mod tests;
