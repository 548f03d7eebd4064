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
    /// controller on each command stream: a restarted one cleans up its dead
    /// predecessor's node first); for stats, events and announcements twelve: the
    /// plant, the logger, the launcher, up to [`MAX_CONTROLLERS`] controllers, a
    /// dead controller not cleaned up yet and its successor, a bridge and a tool.
    pub const fn max_publishers(self) -> usize {
        match self {
            Stream::Sensor | Stream::Command | Stream::Truth => 1,
            Stream::Stats | Stream::Events | Stream::Handshake => 12,
        }
    }
}

/// iceoryx2 service name of `stream` in `namespace`: `maglev/<namespace>/<stream>`.
///
/// Namespaces keep concurrent instances (tests, several benches) apart.
pub fn service_name(namespace: &str, stream: Stream) -> String {
    format!("maglev/{namespace}/{}", stream.suffix())
}

/// The name of the controller a run has when it names none, and the one whose
/// command stream is `maglev/<namespace>/command` itself.
pub const MAIN_CONTROLLER: &str = "main";

/// The most controllers one run binds (`[[controllers]]`: one active, the rest
/// shadows or the fallback).
pub const MAX_CONTROLLERS: usize = 4;

/// The longest controller name, bytes.
pub const MAX_CONTROLLER_NAME: usize = 24;

/// The command stream of the controller `name` in `namespace`:
/// `maglev/<namespace>/command` for [`MAIN_CONTROLLER`], else
/// `maglev/<namespace>/command/<name>`. Every controller publishes on its own.
pub fn command_service_name(namespace: &str, name: &str) -> String {
    if name == MAIN_CONTROLLER {
        service_name(namespace, Stream::Command)
    } else {
        format!("{}/{name}", service_name(namespace, Stream::Command))
    }
}

/// The align stream of the controller `name` in `namespace`:
/// `maglev/<namespace>/align/<name>` (for every name, [`MAIN_CONTROLLER`] too).
/// Plant → that controller, the machine's command type, the attributes of a
/// command stream (one publisher: the plant; no history). The plant sends one
/// sample on it when it is about to make that controller the active one: the
/// command it applied last, before it publishes the first frame whose answer
/// it will apply from that controller, its `tick` set to that frame's: the
/// controller aligns its state with it (bumpless transfer) before it answers
/// that frame. The logger records it; replay aligns before the same frame.
pub fn align_service_name(namespace: &str, name: &str) -> String {
    format!("maglev/{namespace}/align/{name}")
}

/// Why `name` cannot name a controller (1 to [`MAX_CONTROLLER_NAME`] bytes of
/// `a-z`, `0-9`, `-`, `_`, starting with a letter), if it cannot.
pub fn controller_name_problem(name: &str) -> Option<String> {
    let ok_char = |c: char| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_';
    if name.is_empty() || name.len() > MAX_CONTROLLER_NAME {
        Some(format!(
            "controller name `{name}` must have 1 to {MAX_CONTROLLER_NAME} characters"
        ))
    } else if !name.starts_with(|c: char| c.is_ascii_lowercase()) || !name.chars().all(ok_char) {
        Some(format!(
            "controller name `{name}` may hold only a-z, 0-9, `-` and `_`, and starts with a letter"
        ))
    } else {
        None
    }
}
