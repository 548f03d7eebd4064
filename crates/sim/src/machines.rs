//! The machines `maglev` runs, each a plant model with its built-in controller.
//!
//! The machines are listed once, in the contract (`maglev_types::MachineKind` and
//! `maglev_types::with_machine!`). Each layer then asks the machine's wire type
//! for its own part through a trait: its plant model
//! (`maglev_model::registry::MachineModel`), its built-in controller
//! (`maglev_controller::BuiltinController`) and, here, what a run needs besides
//! ([`MachineRun`]). Everything else in the harness (launcher, report, replay,
//! soak) handles a machine only through [`MachineRun`] and the wire types' field
//! tables; [`with_run!`] turns the run config's `machine` into the type, and a
//! machine that lacks one of the parts does not compile (see ARCHITECTURE.md,
//! "Adding a machine").

use anyhow::{Context, Result};
use maglev_controller::{BuiltinController, ControllerConfig};
use maglev_model::registry::MachineModel;
use maglev_model::{PlantConfig, PlantModel};
pub use maglev_types::with_machine;
use maglev_types::{Cone, MbMotorMachine};
use serde_json::Value;
use std::path::Path;
use toml::Table;

use crate::scenario::{Scenario, ScenarioError};

/// A machine as `maglev` runs it: its plant model and its built-in controller
/// (the supertraits), and what the launcher and the report need of it.
pub trait MachineRun: MachineModel + BuiltinController + 'static {
    /// What a controller of another language gets as `DIR/machine.json`
    /// (`MAGLEV_MACHINE`): the machine as the built-in controller's nominal model
    /// sees it.
    fn machine_view(cfg: &Self::Settings) -> Result<Value>;
    /// One line on the plant model's set-up, for the report.
    fn describe(cfg: &<Self::Model as PlantModel>::Config) -> String;
    /// The plant's control rate, Hz.
    fn control_rate_hz(cfg: &<Self::Model as PlantModel>::Config) -> f64;
    /// `[plant]` and `[controller]` of one run of a scenario file of this machine
    /// (`variant`: its name; default its first run), for `maglev run`.
    fn scenario_tables(path: &Path, variant: Option<&str>)
    -> Result<(Table, Table), ScenarioError>;
    /// The one-line description of a scenario file of this machine.
    fn scenario_description(path: &Path) -> Result<String, ScenarioError>;
}

/// The cone machine with the PID of the thesis.
impl MachineRun for Cone {
    fn machine_view(cfg: &ControllerConfig) -> Result<Value> {
        let v =
            maglev_controller::MachineView::new(&cfg.nominal, cfg.allocation, cfg.current_limit_a)
                .context("[controller] nominal model")?;
        Ok(v.to_json())
    }

    fn describe(p: &PlantConfig) -> String {
        format!(
            "control {} Hz, RK4 {} Hz, disturbance {} N / {} N·m",
            p.control_rate_hz,
            p.internal_rate_hz(),
            p.disturbance.force_amplitude_n,
            p.disturbance.torque_amplitude_nm
        )
    }

    fn control_rate_hz(p: &PlantConfig) -> f64 {
        p.control_rate_hz
    }

    fn scenario_tables(
        path: &Path,
        variant: Option<&str>,
    ) -> Result<(Table, Table), ScenarioError> {
        Scenario::variant_tables(path, variant)
    }

    fn scenario_description(path: &Path) -> Result<String, ScenarioError> {
        Ok(Scenario::load(path)?.description)
    }
}

/// The passive magnetic-bearing motor with its velocity-feedback damper.
impl MachineRun for MbMotorMachine {
    fn machine_view(cfg: &Self::Settings) -> Result<Value> {
        Ok(serde_json::json!({
            "machine": "mb-motor",
            "sensors": "probes_m = [x_upper, y_upper, x_lower, y_lower] at ±probe_offset_m",
            "actuator": "damper_force_n = [Fx, Fy] at actuator_offset_m, |F| ≤ force_limit_n",
            "probe_offset_m": cfg.probe_offset_m,
            "actuator_offset_m": cfg.actuator_offset_m,
            "force_limit_n": cfg.force_limit_n,
            "rate_hz": cfg.rate_hz,
        }))
    }

    fn describe(p: &maglev_model::mb_motor::MbMotorConfig) -> String {
        format!(
            "control {} Hz, RK4 {} Hz, drive {} → {} rpm, magnetic damper {}, impulse {}",
            p.control_rate_hz,
            p.control_rate_hz * f64::from(p.substeps),
            p.drive.start_rpm,
            p.drive.speed_rpm,
            if p.damper.enabled {
                "fitted"
            } else {
                "not fitted"
            },
            if p.impulse.enabled {
                format!("{} N·s at {} s", p.impulse.impulse_n_s, p.impulse.at_s)
            } else {
                "none".into()
            }
        )
    }

    fn control_rate_hz(p: &maglev_model::mb_motor::MbMotorConfig) -> f64 {
        p.control_rate_hz
    }

    fn scenario_tables(
        path: &Path,
        variant: Option<&str>,
    ) -> Result<(Table, Table), ScenarioError> {
        crate::scenario::mb::variant_tables(path, variant)
    }

    fn scenario_description(path: &Path) -> Result<String, ScenarioError> {
        Ok(crate::scenario::mb::MbScenario::load(path)?.description)
    }
}

/// The machine, `[plant]` and `[controller]` tables of one run of a scenario of
/// any machine (`variant`: its name; default the first run), for `maglev run`:
/// the launcher parses and checks them as the machine's types.
pub fn scenario_tables(
    name_or_path: &str,
    variant: Option<&str>,
) -> Result<(maglev_types::MachineKind, Table, Table), ScenarioError> {
    let path = crate::scenario::scenario_path(name_or_path)?;
    let machine = crate::scenario::scenario_machine(&path)?;
    let (plant, controller) =
        crate::with_run!(machine, R => <R as MachineRun>::scenario_tables(&path, variant)?);
    Ok((machine, plant, controller))
}

/// The one-line description of the scenario file at `path`, of any machine.
pub fn scenario_description(path: &Path) -> Result<String, ScenarioError> {
    let machine = crate::scenario::scenario_machine(path)?;
    crate::with_run!(machine, R => <R as MachineRun>::scenario_description(path))
}

/// Runs `$body` with `$R` the [`MachineRun`] type (the wire type) of the
/// `MachineKind` `$kind`.
#[macro_export]
macro_rules! with_run {
    ($kind:expr, $R:ident => $body:expr) => {
        $crate::machines::with_machine!($kind, $R => $body)
    };
}
