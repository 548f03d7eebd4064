//! The controller of the `rogue-controller` fixture, which misbehaves on purpose:
//! the built-in PID, except for a window of ticks chosen by `<kind>:<first
//! tick>:<ticks>` (the fixture's `ROGUE`). The fixture runs it through the
//! controller SDK; a test can run it in process too.
//!
//! - `nan`: every current NaN;
//! - `amps`: 1e6 A on every lateral current and on ΔI_P;
//! - `clock`: the wall clock read into the first current (the nanoseconds of the
//!   current millisecond × 1e-15 A, at most 1 nA): harmless to the rotor, but no
//!   replay can reproduce it;
//! - `exit`: the process exits (status 3) at the window's first tick;
//! - `hang`: the process stops answering at the window's first tick, alive.
//!
//! The end-to-end tests check that the plant rejects or scales these commands,
//! counts them and reports them, that the in-process kernel treats them the same
//! way, and that a replay catches the clock at the first tick of the window.

use anyhow::{Context, Result, bail};
use maglev_controller::{Controller, PidController};
use maglev_types::{ActuatorCommand, SensorFrame};

/// What the fixture does wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Every current NaN.
    Nan,
    /// 1e6 A on every current.
    Amps,
    /// The wall clock read into the first current.
    Clock,
    /// The process exits.
    Exit,
    /// The process sleeps for ever.
    Hang,
}

/// The PID with a misbehaving window.
pub struct Rogue {
    pid: PidController,
    kind: Kind,
    from: u64,
    to: u64,
}

impl Rogue {
    /// `pid` misbehaving as `spec` (`<nan|amps|clock|exit|hang>:<first tick>:<ticks>`) says.
    pub fn new(pid: PidController, spec: &str) -> Result<Self> {
        let (kind, from, to) = parse(spec)?;
        Ok(Rogue {
            pid,
            kind,
            from,
            to,
        })
    }
}

impl Controller for Rogue {
    fn step(&mut self, frame: &SensorFrame) -> ActuatorCommand {
        let mut cmd = self.pid.step(frame);
        if (self.from..self.to).contains(&frame.tick) {
            let v = match self.kind {
                Kind::Nan => f64::NAN,
                Kind::Amps => 1e6,
                Kind::Exit => std::process::exit(3),
                Kind::Hang => loop {
                    std::thread::sleep(std::time::Duration::from_secs(1));
                },
                Kind::Clock => {
                    let ns = std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .map_or(0, |d| d.as_nanos());
                    cmd.control_currents_a[0] += (ns % 1_000_000) as f64 * 1e-15;
                    return cmd;
                }
            };
            cmd.control_currents_a = [v; 6];
            cmd.axial_imbalance_a = v;
        }
        cmd
    }

    fn name(&self) -> &str {
        "rogue test controller"
    }
}

fn parse(spec: &str) -> Result<(Kind, u64, u64)> {
    let parts: Vec<&str> = spec.split(':').collect();
    let [kind, from, n] = parts[..] else {
        bail!("ROGUE must be <nan|amps|clock|exit|hang>:<first tick>:<ticks>, got `{spec}`");
    };
    let kind = match kind {
        "nan" => Kind::Nan,
        "amps" => Kind::Amps,
        "clock" => Kind::Clock,
        "exit" => Kind::Exit,
        "hang" => Kind::Hang,
        other => bail!("ROGUE kind must be nan, amps, clock, exit or hang, got `{other}`"),
    };
    let from: u64 = from.parse().context("ROGUE first tick")?;
    let n: u64 = n.parse().context("ROGUE ticks")?;
    Ok((kind, from, from.saturating_add(n)))
}
