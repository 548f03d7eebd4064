//! # maglev-types: the wire contract of maglev-rt
//!
//! Every payload that crosses a process boundary lives here, and nothing else does.
//! All types are `#[repr(C)]`, fixed-size, made of `u64`/`u32`/`f64` fields and fixed
//! arrays of them, with explicit padding, so that any language with a C-compatible
//! struct layout (Rust, C, C++, Python `ctypes`) can publish or subscribe to them over
//! iceoryx2.
//!
//! Each payload carries an explicit, versioned iceoryx2 type name (`maglev::…V1`).
//! iceoryx2 checks type name, size and alignment when a port opens a service, but not
//! field order: **any layout change must bump the version suffix**. The sizes are
//! asserted at compile time below, so an accidental layout change fails the build.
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

/// Version of the whole contract; bumped together with any `…Vn` type-name suffix.
pub const CONTRACT_VERSION: u32 = 1;

/// Number of lateral control currents: phases A, B, C of the upper unit, then of the
/// lower unit.
pub const LATERAL_CURRENTS: usize = 6;

/// Index names of [`ActuatorCommand::control_currents_a`] and
/// [`PlantTruth::applied_currents_a`].
pub const CURRENT_NAMES: [&str; LATERAL_CURRENTS] = ["A_U", "B_U", "C_U", "A_L", "B_L", "C_L"];

/// One sample of the five position sensors and the speed sensor (thesis Eqs. 21-22).
///
/// Published by the plant once per control period (default 100 µs).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("maglev::SensorFrameV1")]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct SensorFrame {
    /// Control tick `k` this sample belongs to (0, 1, 2, …).
    pub tick: u64,
    /// Simulated time of the sample, ns since the start of the run (`k · period`).
    pub sim_time_ns: u64,
    /// Host `CLOCK_MONOTONIC` when the plant published the frame, ns (0 in-process).
    pub publish_time_ns: u64,
    /// Upper radial sensor, x reading, m (displacement of the shaft point `hp/2` above
    /// the CM, sensor noise included).
    pub upper_x_m: f64,
    /// Upper radial sensor, y reading, m.
    pub upper_y_m: f64,
    /// Lower radial sensor, x reading, m (shaft point `hp/2` below the CM).
    pub lower_x_m: f64,
    /// Lower radial sensor, y reading, m.
    pub lower_y_m: f64,
    /// Axial sensor reading, m: z of the shaft point `hz` below the CM, so that the CM
    /// height is `axial_z_m + hz` (Eq. 21).
    pub axial_z_m: f64,
    /// Measured rotor speed about the rotor axis, rad/s.
    pub rotor_speed_rad_s: f64,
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

/// The controller's answer to one [`SensorFrame`]: control currents for the stator.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("maglev::ActuatorCommandV1")]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct ActuatorCommand {
    /// Tick of the sensor frame this command answers.
    pub tick: u64,
    /// Copy of [`SensorFrame::publish_time_ns`] of the answered frame, ns.
    pub frame_publish_time_ns: u64,
    /// Host `CLOCK_MONOTONIC` when the controller received the frame, ns (0 in-process).
    pub receive_time_ns: u64,
    /// Host `CLOCK_MONOTONIC` when the controller published this command, ns.
    pub publish_time_ns: u64,
    /// Lateral control currents ΔI, A, in the order A_U, B_U, C_U, A_L, B_L, C_L
    /// (subtracted from subphase 1, added to subphase 2 of each phase, Eq. 24).
    pub control_currents_a: [f64; LATERAL_CURRENTS],
    /// Axial imbalance ΔI_P between the upper and lower unit, A (Eqs. 46-48); positive
    /// lifts the rotor.
    pub axial_imbalance_a: f64,
    /// Identifier of the controller instance (any value, e.g. its process id).
    pub controller_id: u64,
    /// Bit set of [`status`] flags.
    pub status: u32,
    /// Explicit padding; always 0.
    pub reserved: u32,
}

/// Full ground truth of the plant after a control tick: what the sensors try to see.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("maglev::PlantTruthV1")]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct PlantTruth {
    /// Control tick `k`: the state at `sim_time_ns = k · period`.
    pub tick: u64,
    /// Simulated time, ns since the start of the run.
    pub sim_time_ns: u64,
    /// Host `CLOCK_MONOTONIC` when published, ns (0 in-process).
    pub publish_time_ns: u64,
    /// Tick of the command being applied during the next period (`u64::MAX`: none yet).
    pub command_tick: u64,
    /// CM position in the world frame, m.
    pub position_m: [f64; 3],
    /// CM velocity in the world frame, m/s.
    pub velocity_m_s: [f64; 3],
    /// Orientation quaternion body→world, `[w, x, y, z]`.
    pub orientation_wxyz: [f64; 4],
    /// Angular velocity in the world frame, rad/s.
    pub angular_velocity_rad_s: [f64; 3],
    /// Linear momentum, kg·m/s (world).
    pub linear_momentum: [f64; 3],
    /// Angular momentum about the CM, kg·m²/s (world).
    pub angular_momentum: [f64; 3],
    /// Tilt angles `[θx, θy]` of the rotor axis (thesis Fig. 4 convention), rad.
    pub tilt_rad: [f64; 2],
    /// Rotor angle about its own axis, rad, wrapped to `[0, 2π)`.
    pub rotor_angle_rad: f64,
    /// Rotor speed about its own axis, rad/s.
    pub rotor_speed_rad_s: f64,
    /// Force of the stator on the rotor, N (world).
    pub stator_force_n: [f64; 3],
    /// Torque of the stator on the rotor about the CM, N·m (world), motoring included.
    pub stator_torque_nm: [f64; 3],
    /// External disturbance force, N (world), at the tick's start.
    pub disturbance_force_n: [f64; 3],
    /// External disturbance torque, N·m (world), at the tick's start.
    pub disturbance_torque_nm: [f64; 3],
    /// Lateral control currents actually flowing (command plus current noise), A.
    pub applied_currents_a: [f64; LATERAL_CURRENTS],
    /// Axial imbalance actually flowing, A.
    pub axial_imbalance_a: f64,
    /// Motoring current amplitude of the speed drive, A.
    pub motoring_current_a: f64,
    /// Control ticks so far for which no fresh command had arrived in time.
    pub stale_ticks: u64,
    /// Bit set of plant flags (bit 0: safe state applied this tick).
    pub flags: u32,
    /// Explicit padding; always 0.
    pub reserved: u32,
}

/// Length of [`PlantTruth::canonical_bytes`]: every field but `publish_time_ns`.
pub const TRUTH_CANONICAL_LEN: usize = core::mem::size_of::<PlantTruth>() - 8;

impl PlantTruth {
    /// The simulated content of this sample as little-endian bytes, in field order,
    /// leaving out the host timestamp `publish_time_ns`. Two runs that simulate the
    /// same thing give the same bytes whatever process or machine ran them; hashing
    /// these bytes sample after sample gives the run's trajectory digest.
    pub fn canonical_bytes(&self) -> [u8; TRUTH_CANONICAL_LEN] {
        let mut out = [0u8; TRUTH_CANONICAL_LEN];
        let mut at = 0;
        let mut put = |bytes: [u8; 8]| {
            out[at..at + 8].copy_from_slice(&bytes);
            at += 8;
        };
        put(self.tick.to_le_bytes());
        put(self.sim_time_ns.to_le_bytes());
        put(self.command_tick.to_le_bytes());
        let arrays: [&[f64]; 14] = [
            &self.position_m,
            &self.velocity_m_s,
            &self.orientation_wxyz,
            &self.angular_velocity_rad_s,
            &self.linear_momentum,
            &self.angular_momentum,
            &self.tilt_rad,
            &[self.rotor_angle_rad, self.rotor_speed_rad_s],
            &self.stator_force_n,
            &self.stator_torque_nm,
            &self.disturbance_force_n,
            &self.disturbance_torque_nm,
            &self.applied_currents_a,
            &[self.axial_imbalance_a, self.motoring_current_a],
        ];
        for v in arrays.iter().flat_map(|a| a.iter()) {
            put(v.to_le_bytes());
        }
        put(self.stale_ticks.to_le_bytes());
        let mut last = [0u8; 8];
        last[..4].copy_from_slice(&self.flags.to_le_bytes());
        last[4..].copy_from_slice(&self.reserved.to_le_bytes());
        put(last);
        debug_assert_eq!(at, TRUTH_CANONICAL_LEN);
        out
    }
}

/// Which service a [`LoopStats`] or [`Event`] comes from.
pub mod service_id {
    /// The plant integrator.
    pub const PLANT: u32 = 1;
    /// The controller.
    pub const CONTROLLER: u32 = 2;
    /// The logger.
    pub const LOGGER: u32 = 3;
    /// Name of a service id.
    pub const fn name(id: u32) -> &'static str {
        match id {
            PLANT => "plant",
            CONTROLLER => "controller",
            LOGGER => "logger",
            _ => "unknown",
        }
    }
}

/// Loop statistics of one service: published about once a second from the loop (a
/// handful of counters, no percentiles: those go to the HdrHistogram logs), and once
/// more with `is_final = 1` when the service stops.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("maglev::LoopStatsV1")]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct LoopStats {
    /// [`service_id`] of the publisher.
    pub service: u32,
    /// 1 on the last sample a service publishes, else 0.
    pub is_final: u32,
    /// The service's current control tick (plant: ticks done; controller: tick of the
    /// last frame answered; logger: last truth tick seen).
    pub tick: u64,
    /// Simulated time of that tick, ns.
    pub sim_time_ns: u64,
    /// Host CLOCK_MONOTONIC when published, ns.
    pub publish_time_ns: u64,
    /// Loop iterations so far.
    pub iterations: u64,
    /// Deadline misses so far.
    pub deadline_misses: u64,
    /// Periods skipped by overrun so far (controller: frames skipped).
    pub overruns: u64,
    /// Plant: ticks without a fresh command so far.
    pub stale_ticks: u64,
    /// Plant: ticks in the safe state so far.
    pub safe_state_ticks: u64,
    /// Samples published so far (plant: sensor frames; controller: commands).
    pub published: u64,
    /// Second stream published so far (plant: truth samples).
    pub published_aux: u64,
    /// Largest period jitter in the interval since the previous sample, ns.
    pub interval_max_jitter_ns: u64,
    /// Largest execution time in the interval, ns.
    pub interval_max_exec_ns: u64,
    /// Plant: largest radial CM displacement so far, m.
    pub max_radial_m: f64,
    /// Plant: largest tilt so far, rad.
    pub max_tilt_rad: f64,
    /// Plant: largest |z| so far, m.
    pub max_axial_m: f64,
    /// CPU time of the process in user mode so far, ns.
    pub cpu_user_ns: u64,
    /// CPU time of the process in kernel mode so far, ns.
    pub cpu_sys_ns: u64,
    /// Peak resident set size of the process so far, KiB.
    pub max_rss_kib: u64,
    /// Plant, final sample: SHA-256 of the truth trajectory (else zeros).
    pub digest: [u8; 32],
}

/// Kinds of [`Event`].
pub mod event_kind {
    /// A service started; `a = [core or u64::MAX, sched (1 FIFO, 0 other), priority,
    /// mlocked]`, `value` = process id.
    pub const SERVICE_START: u32 = 1;
    /// A service stopped; `a[0]` = iterations.
    pub const SERVICE_STOP: u32 = 2;
    /// The command answering `tick` had not arrived by the next deadline.
    pub const DEADLINE_MISS: u32 = 3;
    /// The plant entered its safe state at `tick`.
    pub const SAFE_STATE_ENTER: u32 = 4;
    /// The plant left its safe state at `tick` (a controller answers again).
    pub const SAFE_STATE_EXIT: u32 = 5;
    /// The plant found no controller left (lockstep) at `tick`.
    pub const CONTROLLER_LOST: u32 = 6;
    /// The loop overran; `a[0]` = periods skipped.
    pub const OVERRUN: u32 = 7;
    /// A real-time request was refused; `a[0]`: 1 affinity, 2 FIFO, 3 mlockall, 4 slack.
    pub const RT_REFUSED: u32 = 8;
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
            _ => "unknown",
        }
    }
}

/// Something that happened in a service (rare compared with the 10 kHz streams).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("maglev::EventV1")]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Event {
    /// [`service_id`] of the publisher.
    pub service: u32,
    /// [`event_kind`].
    pub kind: u32,
    /// Control tick concerned.
    pub tick: u64,
    /// Simulated time of that tick, ns.
    pub sim_time_ns: u64,
    /// Host CLOCK_MONOTONIC when published, ns.
    pub publish_time_ns: u64,
    /// Kind-specific value.
    pub value: f64,
    /// Kind-specific integers.
    pub a: [u64; 4],
}

const _: () = assert!(core::mem::size_of::<LoopStats>() == 184);
const _: () = assert!(core::mem::size_of::<Event>() == 72);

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
}

impl Stream {
    /// Last path element of the iceoryx2 service name.
    pub const fn suffix(self) -> &'static str {
        match self {
            Stream::Sensor => "sensor",
            Stream::Command => "command",
            Stream::Truth => "truth",
            Stream::Stats => "stats",
            Stream::Events => "events",
        }
    }

    /// Samples a late subscriber still gets: none for the 10 kHz streams, the recent
    /// ones for stats and events (so a service's start event is not lost when it
    /// starts before the logger has subscribed).
    pub const fn history(self) -> usize {
        match self {
            Stream::Sensor | Stream::Command | Stream::Truth => 0,
            Stream::Stats | Stream::Events => 64,
        }
    }

    /// Publishers the stream admits: one for the 10 kHz streams (in particular one
    /// controller), one per service for stats and events.
    pub const fn max_publishers(self) -> usize {
        match self {
            Stream::Sensor | Stream::Command | Stream::Truth => 1,
            Stream::Stats | Stream::Events => 4,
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
            ]
        };
        assert_eq!(
            names,
            [
                "maglev::SensorFrameV1",
                "maglev::ActuatorCommandV1",
                "maglev::PlantTruthV1"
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
        assert_eq!(a.canonical_bytes(), b.canonical_bytes());
        let c = PlantTruth {
            stale_ticks: 1,
            ..a
        };
        assert_ne!(a.canonical_bytes(), c.canonical_bytes());
        let d = PlantTruth {
            motoring_current_a: 5.5,
            ..a
        };
        assert_ne!(a.canonical_bytes(), d.canonical_bytes());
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
