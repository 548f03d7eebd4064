//! `maglev-lqr`: the LQR example controller as its own process.
//!
//! Run it in place of the built-in PID:
//!
//! ```text
//! ./target/release/maglev run --controller-cmd ./target/release/maglev-lqr --duration 2
//! ```
//!
//! The command line and environment are those of every
//! [`maglev_controller::serve`]d controller (`--config`, `--namespace`, `--mode`, …,
//! or the `MAGLEV_*` variables `maglev run` sets). The design reads the
//! `[controller]` table (rate, nominal model, limits, allocation, reference) and an
//! optional `[custom.lqr]` table ([`maglev_example_lqr::LqrConfig`]) from the run
//! config (`maglev run` passes everything under `[custom]` through unchanged).

use std::process::ExitCode;

use anyhow::Context;
use maglev_controller::serve;
use maglev_example_lqr::{LqrConfig, LqrController};

fn main() -> ExitCode {
    serve(|setup| {
        let lqr = match setup.table.get("custom").and_then(toml::Value::as_table) {
            Some(custom) => LqrConfig::from_table(custom).context("reading [custom.lqr]")?,
            None => LqrConfig::default(),
        };
        let c =
            LqrController::new(setup.controller, &lqr).context("designing the LQR controller")?;
        let d = c.design();
        tracing::info!(
            "lqr: designed at {:.1} rad/s, position gain [{:.0} N/m, {:.0} N·s/m, {:.0} N/(m·s)], Riccati iterations {:?}",
            d.design_speed_rad_s,
            d.position_gain[0],
            d.position_gain[1],
            d.position_gain[2],
            d.iterations
        );
        Ok(c)
    })
}
