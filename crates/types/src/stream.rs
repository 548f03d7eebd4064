//! The streams of a namespace and their iceoryx2 service names.

use crate::desc::{Described, PayloadDesc};
use crate::machine::MachineDesc;
use crate::{Event, Handshake, LoopStats};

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
