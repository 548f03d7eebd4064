//! `rogue-controller`: a test fixture that misbehaves on purpose: the built-in PID
//! run through the controller SDK (`maglev_controller::serve`), except for a window
//! of ticks chosen by `ROGUE=<kind>:<first tick>:<ticks>` ([`maglev_e2e::rogue`]
//! says what each kind does).

use std::process::ExitCode;

use anyhow::Context;
use maglev_controller::{PidController, serve};
use maglev_e2e::rogue::Rogue;

fn main() -> ExitCode {
    serve(|setup| {
        let spec = std::env::var("ROGUE").context("ROGUE is not set")?;
        Rogue::new(PidController::new(setup.controller)?, &spec)
    })
}
