//! Wire types of the passive magnetic-bearing miniature motor (seed 000): two
//! radial probe planes and the spin speed in, an active radial damper force out.
//!
//! Same conventions as the cone machine's payloads: world frame `z` up, origin at
//! the rotor's rest-centred CM, SI units, host stamps `CLOCK_MONOTONIC` ns.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

use crate::desc::Described;
use crate::machine::{Excursion, Machine, MachineDesc};
use crate::payload;

payload! {
    /// One sample of the two radial displacement probe planes and the spin speed,
    /// published by the MB motor plant once per control period (default 100 µs).
    #[type_name = "maglev::MbSensorFrameV1"]
    pub struct MbSensorFrame {
        /// Control tick `k` this sample belongs to (0, 1, 2, …).
        #[unit = "1"]
        pub tick: u64,
        /// Simulated time of the sample, ns since the start of the run (`k · period`).
        #[unit = "ns"]
        pub sim_time_ns: u64,
        /// Host `CLOCK_MONOTONIC` when the plant published the frame, ns (0 in-process).
        #[unit = "ns"]
        pub publish_time_ns: u64,
        /// Radial probes `[x_upper, y_upper, x_lower, y_lower]`: world X and Y of the
        /// rotor axis at the probe planes ±`probes.offset_m` from the CM, noise
        /// included.
        #[unit = "m"]
        pub probes_m: [f64; 4],
        /// Rotor speed about its axis (from the motor's commutation, noise-free).
        #[unit = "rad/s"]
        pub rotor_speed_rad_s: f64,
    }
}

payload! {
    /// A controller's answer to one [`MbSensorFrame`]: the active radial damper force.
    #[type_name = "maglev::MbDamperCommandV1"]
    pub struct MbDamperCommand {
        /// Tick of the sensor frame this command answers.
        #[unit = "1"]
        pub tick: u64,
        /// Copy of `MbSensorFrame.publish_time_ns` of the answered frame.
        #[unit = "ns"]
        pub frame_publish_time_ns: u64,
        /// Host `CLOCK_MONOTONIC` when the controller received the frame (0 in-process).
        #[unit = "ns"]
        pub receive_time_ns: u64,
        /// Host `CLOCK_MONOTONIC` when the controller published this command.
        #[unit = "ns"]
        pub publish_time_ns: u64,
        /// Radial force `[Fx, Fy]` (world) of the active damper at the actuator plane
        /// (`actuator.offset_m`), held over the next period; scaled down along its
        /// direction beyond `actuator.force_limit_n`.
        #[unit = "N"]
        pub damper_force_n: [f64; 2],
        /// Identifier of the controller instance (any value; the plant binds to the
        /// publisher of the handshake, not to this).
        #[unit = "-"]
        pub controller_id: u64,
        /// Bit set of `status` flags: 1 saturated, 2 limited, 4 safe state, 8 bad input.
        #[unit = "-"]
        pub status: u32,
        /// Explicit padding; always 0.
        #[unit = "-"]
        pub reserved: u32,
    }
}

payload! {
    /// Ground truth of the MB motor after a control tick.
    #[type_name = "maglev::MbPlantTruthV1"]
    pub struct MbPlantTruth {
        /// Control tick `k`: the state at `sim_time_ns = k · period`.
        #[unit = "1"]
        pub tick: u64,
        /// Simulated time since the start of the run.
        #[unit = "ns"]
        pub sim_time_ns: u64,
        /// Host `CLOCK_MONOTONIC` when published (0 in-process).
        #[unit = "ns"]
        pub publish_time_ns: u64,
        /// Tick of the command applied during the next period (`u64::MAX`: none yet).
        #[unit = "1"]
        pub command_tick: u64,
        /// CM position (world; 0 = rest-centred on the pivot).
        #[unit = "m"]
        pub position_m: [f64; 3],
        /// CM velocity (world).
        #[unit = "m/s"]
        pub velocity_m_s: [f64; 3],
        /// Orientation quaternion body→world, `[w, x, y, z]`.
        #[unit = "1"]
        pub orientation_wxyz: [f64; 4],
        /// Angular velocity (world).
        #[unit = "rad/s"]
        pub angular_velocity_rad_s: [f64; 3],
        /// Tilt angles `[θx, θy]` of the rotor axis.
        #[unit = "rad"]
        pub tilt_rad: [f64; 2],
        /// Rotor angle about its own axis, wrapped to `[0, 2π)`.
        #[unit = "rad"]
        pub rotor_angle_rad: f64,
        /// Rotor speed about its own axis.
        #[unit = "rad/s"]
        pub rotor_speed_rad_s: f64,
        /// Speed reference of the drive this period.
        #[unit = "rad/s"]
        pub speed_reference_rad_s: f64,
        /// Drive torque about the rotor axis held over this period.
        #[unit = "N·m"]
        pub drive_torque_nm: f64,
        /// Rotor axis `[X, Y]` at the upper and lower bearing planes,
        /// `[X_upper, Y_upper, X_lower, Y_lower]`.
        #[unit = "m"]
        pub bearing_axis_m: [f64; 4],
        /// Run-out: the larger distance of the rotor axis from the stator axis at the
        /// two bearing planes.
        #[unit = "m"]
        pub runout_m: f64,
        /// Pivot normal force (0 when lifted off).
        #[unit = "N"]
        pub pivot_normal_n: f64,
        /// Pivot friction force `[X, Y]`.
        #[unit = "N"]
        pub pivot_friction_n: [f64; 2],
        /// Radial stiffness force of both magnetic bearings `[X, Y]`.
        #[unit = "N"]
        pub bearing_force_n: [f64; 2],
        /// Equivalent viscous (system) damping force at both bearing planes `[X, Y]`.
        #[unit = "N"]
        pub bearing_damping_force_n: [f64; 2],
        /// Magnetic damper force `[X, Y]` (0 when not fitted).
        #[unit = "N"]
        pub magnetic_damper_force_n: [f64; 2],
        /// Active damper force applied (after the limit) `[X, Y]`.
        #[unit = "N"]
        pub actuator_force_n: [f64; 2],
        /// Unbalance force `[X, Y]`.
        #[unit = "N"]
        pub unbalance_force_n: [f64; 2],
        /// Lateral impulse force along X now.
        #[unit = "N"]
        pub impulse_force_n: f64,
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

const _: () = assert!(core::mem::size_of::<MbSensorFrame>() == 64);
const _: () = assert!(core::mem::size_of::<MbDamperCommand>() == 64);
const _: () = assert!(core::mem::align_of::<MbPlantTruth>() == 8);
const _: () = assert!(MbPlantTruth::DESC.size <= crate::machine::CANONICAL_MAX);

crate::stamps!(sensor MbSensorFrame);
crate::stamps!(command MbDamperCommand);

impl crate::machine::Actuated for MbDamperCommand {
    const ACTUATORS: &'static [(&'static str, &'static str)] = &[("Fx", "N"), ("Fy", "N")];
    fn actuators(&self) -> [f64; crate::machine::MAX_ACTUATORS] {
        let mut v = [0.0; crate::machine::MAX_ACTUATORS];
        v[..2].copy_from_slice(&self.damper_force_n);
        v
    }
}
crate::stamps!(truth MbPlantTruth);

/// The MB motor's excursions.
pub const MB_EXCURSIONS: [Excursion; 2] = [
    Excursion {
        name: "max_runout_m",
        label: "max run-out",
        unit: "m",
        doc: "largest run-out of the rotor axis at the bearing planes (the seed's design target: 75 µm peak)",
    },
    Excursion {
        name: "max_radial_displacement_m",
        label: "max r",
        unit: "m",
        doc: "largest radial CM displacement",
    },
];

/// The passive magnetic-bearing miniature motor (seed 000).
#[derive(Debug, Clone, Copy, Default)]
pub struct MbMotorMachine;

impl Machine for MbMotorMachine {
    type Sensor = MbSensorFrame;
    type Command = MbDamperCommand;
    type Truth = MbPlantTruth;
    const DESC: MachineDesc = MachineDesc {
        name: "mb-motor",
        title: "passive magnetic-bearing miniature motor (seed 000, Table 2-1)",
        sensor: &MbSensorFrame::DESC,
        command: &MbDamperCommand::DESC,
        truth: &MbPlantTruth::DESC,
        excursions: &MB_EXCURSIONS,
    };
}
