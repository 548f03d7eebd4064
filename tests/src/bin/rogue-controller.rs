//! `rogue-controller`: a test fixture that misbehaves on purpose. It is the built-in
//! PID run through the controller SDK (`maglev_controller::serve`), except for a
//! window of ticks chosen by `ROGUE=<kind>:<first tick>:<ticks>`:
//!
//! - `nan`: every current NaN;
//! - `amps`: 1e6 A on every lateral current and on ΔI_P;
//! - `clock`: the wall clock read into the first current (the nanoseconds of the
//!   current millisecond × 1e-15 A, at most 1 nA): harmless to the rotor, but no
//!   replay can reproduce it.
//!
//! The end-to-end tests check that the plant rejects or scales these commands,
//! counts them and reports them, and that a replay catches the clock at the first
//! tick of the window.

use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use maglev_controller::{Controller, PidController, serve};
use maglev_types::{ActuatorCommand, SensorFrame};

/// What the fixture does wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Nan,
    Amps,
    Clock,
}

/// The PID with a misbehaving window.
struct Rogue {
    pid: PidController,
    kind: Kind,
    from: u64,
    to: u64,
}

impl Controller for Rogue {
    fn step(&mut self, frame: &SensorFrame) -> ActuatorCommand {
        let mut cmd = self.pid.step(frame);
        if (self.from..self.to).contains(&frame.tick) {
            let v = match self.kind {
                Kind::Nan => f64::NAN,
                Kind::Amps => 1e6,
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
        bail!("ROGUE must be <nan|amps|clock>:<first tick>:<ticks>, got `{spec}`");
    };
    let kind = match kind {
        "nan" => Kind::Nan,
        "amps" => Kind::Amps,
        "clock" => Kind::Clock,
        other => bail!("ROGUE kind must be nan, amps or clock, got `{other}`"),
    };
    let from: u64 = from.parse().context("ROGUE first tick")?;
    let n: u64 = n.parse().context("ROGUE ticks")?;
    Ok((kind, from, from.saturating_add(n)))
}

fn main() -> ExitCode {
    serve(|setup| {
        let spec = std::env::var("ROGUE").context("ROGUE is not set")?;
        let (kind, from, to) = parse(&spec)?;
        Ok(Rogue {
            pid: PidController::new(setup.controller)?,
            kind,
            from,
            to,
        })
    })
}
