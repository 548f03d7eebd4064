//! What every machine's wire types share, so that the services, the logger and
//! the report can handle any machine.
//!
//! A machine (a plant model and the controllers that speak to it) has three
//! payloads of its own: the sensor frame the plant publishes each tick, the
//! command a controller answers it with, and the plant's ground truth. They differ
//! in content; they share their stamps (the tick, the host publish time), which the
//! traits below expose, and a field table ([`Described`]), through which the
//! logger records them and the report reads them without knowing the machine.
//! [`Machine`] names the three types and the machine's excursions (the figures
//! its limits are judged on, carried generically in `LoopStats::max_excursion`).
//!
//! To add a machine: declare its three payloads with `payload!`, implement the
//! stamp traits for them ([`stamps!`](crate::stamps)), a [`Machine`] type, and
//! one line in the list of [`crate::kinds`] (ARCHITECTURE.md, "Adding a
//! machine").

use core::fmt::Debug;

use crate::desc::{Described, PayloadDesc};

/// What a payload needs to cross iceoryx2: `ZeroCopySend` with the `iceoryx2`
/// feature, nothing without it (the plant models).
#[cfg(feature = "iceoryx2")]
pub trait WireSend: iceoryx2::prelude::ZeroCopySend {}
#[cfg(feature = "iceoryx2")]
impl<T: iceoryx2::prelude::ZeroCopySend> WireSend for T {}
/// What a payload needs to cross iceoryx2: `ZeroCopySend` with the `iceoryx2`
/// feature, nothing without it (the plant models).
#[cfg(not(feature = "iceoryx2"))]
pub trait WireSend {}
#[cfg(not(feature = "iceoryx2"))]
impl<T> WireSend for T {}

/// The stamps every machine payload carries.
pub trait Stamped:
    Described + WireSend + Copy + Default + Debug + PartialEq + Send + Sync + 'static
{
    /// Control tick the sample belongs to (a command: the tick it answers).
    fn tick(&self) -> u64;
    /// Sets the tick.
    fn set_tick(&mut self, tick: u64);
    /// Host `CLOCK_MONOTONIC` when published, ns (0 in-process).
    fn publish_time_ns(&self) -> u64;
    /// Sets the publish stamp.
    fn set_publish_time_ns(&mut self, ns: u64);
}

/// A machine's sensor frame.
pub trait SensorWire: Stamped {}

/// A machine's command.
pub trait CommandWire: Stamped + Actuated {
    /// Copy of the answered frame's publish stamp, ns.
    fn frame_publish_time_ns(&self) -> u64;
    /// Sets the copy of the answered frame's publish stamp.
    fn set_frame_publish_time_ns(&mut self, ns: u64);
    /// The controller's receive stamp of the answered frame, ns.
    fn receive_time_ns(&self) -> u64;
    /// Sets the controller's receive stamp, ns.
    fn set_receive_time_ns(&mut self, ns: u64);
    /// The `status` bits (`crate::status`).
    fn status(&self) -> u32;
    /// Sets the `status` bits.
    fn set_status(&mut self, status: u32);
    /// Sets the controller id.
    fn set_controller_id(&mut self, id: u64);
}

/// Most actuator channels of any machine's command ([`Actuated`]).
pub const MAX_ACTUATORS: usize = 8;

/// What a command asks of the actuators, channel by channel: for comparing two
/// controllers' answers to one frame.
pub trait Actuated {
    /// The channels' names and units, in order.
    const ACTUATORS: &'static [(&'static str, &'static str)];
    /// The channels' values (the first `ACTUATORS.len()`; the rest 0).
    fn actuators(&self) -> [f64; MAX_ACTUATORS];
}

impl Actuated for crate::ActuatorCommand {
    const ACTUATORS: &'static [(&'static str, &'static str)] = &[
        ("A_U", "A"),
        ("B_U", "A"),
        ("C_U", "A"),
        ("A_L", "A"),
        ("B_L", "A"),
        ("C_L", "A"),
        ("dI_P", "A"),
    ];
    fn actuators(&self) -> [f64; MAX_ACTUATORS] {
        let mut v = [0.0; MAX_ACTUATORS];
        v[..6].copy_from_slice(&self.control_currents_a);
        v[6] = self.axial_imbalance_a;
        v
    }
}

/// A machine's ground truth.
pub trait TruthWire: Stamped {
    /// Tick of the command applied during the next period (`u64::MAX`: none yet).
    fn command_tick(&self) -> u64;
    /// `PLANT_FLAG_*` bits.
    fn flags(&self) -> u32;
    /// Makes the sample non-finite (the plant's NaN fault injection, for the tests
    /// of the verdict path).
    fn poison(&mut self);
    /// The rotor's pose: CM position x, y, z (m) and tilt about x, y (rad).
    fn pose(&self) -> [f64; 5];
}

/// One figure a machine's limits are judged on: the largest value over a run of
/// something the plant measures each tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Excursion {
    /// Key in the plant's statistics and the report, e.g. `max_radial_displacement_m`.
    pub name: &'static str,
    /// Short label for summaries, e.g. `max r`.
    pub label: &'static str,
    /// Unit.
    pub unit: &'static str,
    /// Meaning, one line.
    pub doc: &'static str,
}

/// Length of `LoopStats::max_excursion`: the most excursions a machine may have.
pub const MAX_EXCURSIONS: usize = 4;

/// A machine's description, for code that handles any machine at run time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MachineDesc {
    /// Name in configs (`machine = "…"`), messages and the report.
    pub name: &'static str,
    /// One line saying what it is.
    pub title: &'static str,
    /// The sensor frame.
    pub sensor: &'static PayloadDesc,
    /// The command.
    pub command: &'static PayloadDesc,
    /// The ground truth.
    pub truth: &'static PayloadDesc,
    /// The excursions, in the order of `LoopStats::max_excursion`.
    pub excursions: &'static [Excursion],
}

/// A machine: its three payloads and its excursions.
pub trait Machine: Send + Sync + 'static {
    /// The sensor frame.
    type Sensor: SensorWire;
    /// The command.
    type Command: CommandWire;
    /// The ground truth.
    type Truth: TruthWire;
    /// The description.
    const DESC: MachineDesc;
}

/// Implements [`Stamped`] (and the marker or command/truth traits) for payloads
/// with the conventional fields `tick` and `publish_time_ns` (commands also
/// `frame_publish_time_ns`, `receive_time_ns`, `status`, `controller_id`; truth
/// also `command_tick`, `flags` and the position array `position_m`).
#[macro_export]
macro_rules! stamps {
    (@stamped $t:ty) => {
        impl $crate::machine::Stamped for $t {
            #[inline]
            fn tick(&self) -> u64 {
                self.tick
            }
            #[inline]
            fn set_tick(&mut self, tick: u64) {
                self.tick = tick;
            }
            #[inline]
            fn publish_time_ns(&self) -> u64 {
                self.publish_time_ns
            }
            #[inline]
            fn set_publish_time_ns(&mut self, ns: u64) {
                self.publish_time_ns = ns;
            }
        }
    };
    (sensor $t:ty) => {
        $crate::stamps!(@stamped $t);
        impl $crate::machine::SensorWire for $t {}
    };
    (command $t:ty) => {
        $crate::stamps!(@stamped $t);
        impl $crate::machine::CommandWire for $t {
            #[inline]
            fn frame_publish_time_ns(&self) -> u64 {
                self.frame_publish_time_ns
            }
            #[inline]
            fn set_frame_publish_time_ns(&mut self, ns: u64) {
                self.frame_publish_time_ns = ns;
            }
            #[inline]
            fn receive_time_ns(&self) -> u64 {
                self.receive_time_ns
            }
            #[inline]
            fn set_receive_time_ns(&mut self, ns: u64) {
                self.receive_time_ns = ns;
            }
            #[inline]
            fn status(&self) -> u32 {
                self.status
            }
            #[inline]
            fn set_status(&mut self, status: u32) {
                self.status = status;
            }
            #[inline]
            fn set_controller_id(&mut self, id: u64) {
                self.controller_id = id;
            }
        }
    };
    (truth $t:ty) => {
        $crate::stamps!(@stamped $t);
        impl $crate::machine::TruthWire for $t {
            #[inline]
            fn command_tick(&self) -> u64 {
                self.command_tick
            }
            #[inline]
            fn flags(&self) -> u32 {
                self.flags
            }
            #[inline]
            fn poison(&mut self) {
                self.position_m[0] = f64::NAN;
            }
            #[inline]
            fn pose(&self) -> [f64; 5] {
                let (p, t) = (self.position_m, self.tilt_rad);
                [p[0], p[1], p[2], t[0], t[1]]
            }
        }
    };
}

/// A stack buffer for [`Described::canonical_bytes`] of any machine payload.
pub struct CanonicalBuf([u8; CANONICAL_MAX]);

/// Largest payload whose canonical bytes fit a [`CanonicalBuf`], bytes.
pub const CANONICAL_MAX: usize = 1024;

impl Default for CanonicalBuf {
    fn default() -> Self {
        CanonicalBuf([0; CANONICAL_MAX])
    }
}

impl CanonicalBuf {
    /// The canonical bytes of `v`.
    #[inline]
    pub fn of<T: Described>(&mut self, v: &T) -> &[u8] {
        let n = v.canonical_bytes(&mut self.0).min(CANONICAL_MAX);
        &self.0[..n]
    }
}

/// The self-bearing cone-shaped Lorentz-type machine (seed 001, Ögren 2013).
#[derive(Debug, Clone, Copy, Default)]
pub struct Cone;

/// The cone machine's excursions.
pub const CONE_EXCURSIONS: [Excursion; 3] = [
    Excursion {
        name: "max_radial_displacement_m",
        label: "max r",
        unit: "m",
        doc: "largest radial CM displacement",
    },
    Excursion {
        name: "max_tilt_rad",
        label: "max tilt",
        unit: "rad",
        doc: "largest tilt of the rotor axis",
    },
    Excursion {
        name: "max_axial_displacement_m",
        label: "max |z|",
        unit: "m",
        doc: "largest |z| of the CM",
    },
];

impl Machine for Cone {
    type Sensor = crate::SensorFrame;
    type Command = crate::ActuatorCommand;
    type Truth = crate::PlantTruth;
    const DESC: MachineDesc = MachineDesc {
        name: "cone",
        title: "self-bearing cone-shaped Lorentz-type machine (Ögren 2013)",
        sensor: &crate::SensorFrame::DESC,
        command: &crate::ActuatorCommand::DESC,
        truth: &crate::PlantTruth::DESC,
        excursions: &CONE_EXCURSIONS,
    };
}

crate::stamps!(sensor crate::SensorFrame);
crate::stamps!(command crate::ActuatorCommand);
crate::stamps!(truth crate::PlantTruth);

const _: () = assert!(crate::PlantTruth::DESC.size <= CANONICAL_MAX);
const _: () = assert!(CONE_EXCURSIONS.len() <= MAX_EXCURSIONS);
