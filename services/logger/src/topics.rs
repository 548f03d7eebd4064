//! Topics of the MCAP channels.

/// Sensor frames.
pub const SENSOR: &str = "/maglev/sensor";
/// Actuator commands.
pub const COMMAND: &str = "/maglev/command";
/// Plant truth.
pub const TRUTH: &str = "/maglev/truth";
/// Loop statistics.
pub const STATS: &str = "/maglev/stats";
/// Events.
pub const EVENTS: &str = "/maglev/events";

/// The topic of a stream's channels.
pub fn of(s: maglev_types::Stream) -> &'static str {
    use maglev_types::Stream;
    match s {
        Stream::Sensor => SENSOR,
        Stream::Command => COMMAND,
        Stream::Truth => TRUTH,
        Stream::Stats => STATS,
        Stream::Events => EVENTS,
        Stream::Handshake => "/maglev/handshake",
    }
}

/// The stream a topic records (`Err(topic)` for a topic the logger does not
/// write).
pub fn stream(topic: &str) -> Result<maglev_types::Stream, &str> {
    use maglev_types::Stream;
    match topic {
        SENSOR => Ok(Stream::Sensor),
        COMMAND => Ok(Stream::Command),
        TRUTH => Ok(Stream::Truth),
        STATS => Ok(Stream::Stats),
        EVENTS => Ok(Stream::Events),
        other => Err(other),
    }
}

/// The topic of the commands of the controller `name`: [`COMMAND`] for
/// `main`, `/maglev/command/<name>` for any other (as its iceoryx2 stream).
pub fn command_of(name: &str) -> String {
    if name == maglev_types::MAIN_CONTROLLER {
        COMMAND.to_string()
    } else {
        format!("{COMMAND}/{name}")
    }
}

/// The topic of the samples the plant sent on the align stream of the
/// controller `name`: `/maglev/align/<name>` (as its iceoryx2 stream).
pub fn align_of(name: &str) -> String {
    format!("/maglev/align/{name}")
}
