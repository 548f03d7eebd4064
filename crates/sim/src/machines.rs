//! The machines `maglev` runs, each a plant model with its built-in controller.
//!
//! Everything else in this crate (launcher, report, replay, soak) handles a
//! machine only through [`MachineRun`] and the wire types' field tables; the
//! `with_run!` macro turns the run config's `machine` into the type. Adding a
//! machine: a [`MachineRun`] impl here and an arm in `with_run!` (see
//! ARCHITECTURE.md, "Adding a machine").

use anyhow::{Context, Result};
use maglev_controller::{Controller, ControllerConfig, ControllerSettings, PidController};
use maglev_model::{Plant, PlantConfig, PlantModel};
use serde_json::Value;

/// A machine as `maglev` runs it: its plant model and its built-in controller.
pub trait MachineRun: 'static {
    /// The plant model.
    type Model: PlantModel;
    /// The `[controller]` table: the built-in controller's settings.
    type ControllerConfig: ControllerSettings;
    /// The built-in controller.
    type Builtin: Controller<<Self::Model as PlantModel>::Machine> + Send + 'static;

    /// The built-in controller of `cfg`.
    fn builtin(cfg: &Self::ControllerConfig) -> Result<Self::Builtin>;
    /// What a controller of another language gets as `DIR/machine.json`
    /// (`MAGLEV_MACHINE`): the machine as the built-in controller's nominal model
    /// sees it.
    fn machine_view(cfg: &Self::ControllerConfig) -> Result<Value>;
    /// One line on the plant model's set-up, for the report.
    fn describe(cfg: &<Self::Model as PlantModel>::Config) -> String;
    /// The plant's control rate, Hz.
    fn control_rate_hz(cfg: &<Self::Model as PlantModel>::Config) -> f64;
}

/// The cone machine with the PID of the thesis.
#[derive(Debug, Clone, Copy, Default)]
pub struct ConeRun;

impl MachineRun for ConeRun {
    type Model = Plant;
    type ControllerConfig = ControllerConfig;
    type Builtin = PidController;

    fn builtin(cfg: &ControllerConfig) -> Result<PidController> {
        PidController::new(cfg).context("building the controller")
    }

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
}

/// The passive magnetic-bearing motor with its velocity-feedback damper.
#[derive(Debug, Clone, Copy, Default)]
pub struct MbMotorRun;

impl MachineRun for MbMotorRun {
    type Model = maglev_model::mb_motor::MbPlant;
    type ControllerConfig = maglev_controller::mb::MbControllerConfig;
    type Builtin = maglev_controller::mb::MbVelocityFeedback;

    fn builtin(cfg: &Self::ControllerConfig) -> Result<Self::Builtin> {
        maglev_controller::mb::MbVelocityFeedback::new(cfg).context("building the controller")
    }

    fn machine_view(cfg: &Self::ControllerConfig) -> Result<Value> {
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
}

/// Runs `$body` with `$R` the [`MachineRun`] type of the `MachineKind` `$kind`.
#[macro_export]
macro_rules! with_run {
    ($kind:expr, $R:ident => $body:expr) => {
        match $kind {
            maglev_types::MachineKind::Cone => {
                type $R = $crate::machines::ConeRun;
                $body
            }
            maglev_types::MachineKind::MbMotor => {
                type $R = $crate::machines::MbMotorRun;
                $body
            }
        }
    };
}
