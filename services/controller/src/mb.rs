//! The MB motor's built-in controller: velocity feedback from the two probe planes
//! to the active radial damper, adding damping to the passive machine (ζ 0.0655 →
//! 0.14 or more at the documented impulse, as the seed's magnetic damper does).
//!
//! The law is the plant crate's `mb_motor::VelocityFeedback` (the same code the
//! in-process analysis uses): the rotor axis at the actuator plane interpolated
//! between the probe planes, differentiated at the control rate, low-passed, times
//! −gain. The geometry is the controller's own nominal copy (`[controller]`), as
//! with the cone machine's PID.

use maglev_model::mb_motor::VelocityFeedback;
use maglev_model::mb_motor::analysis::{VELOCITY_CUTOFF_HZ, VELOCITY_FEEDBACK_GAIN_N_S_M};
use maglev_runtime::validate::{Checker, Validate};
use maglev_types::mb::{MbDamperCommand, MbSensorFrame};
use maglev_types::{MbMotorMachine, status};
use serde::{Deserialize, Serialize};

use crate::{Controller, ControllerError, ControllerSettings};

/// `[controller]` of the MB motor: the velocity-feedback damper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbControllerConfig {
    /// Control rate, Hz; must equal `[plant] control_rate_hz`. Default 10 000.
    /// Range: above 0, at most 1e6.
    pub rate_hz: f64,
    /// Velocity-feedback gain c of F = −c·v at the actuator plane, N·s/m. Default 4.0:
    /// ζ = 0.1445 at the documented impulse (3.77 is the least that reaches 0.14;
    /// measured with `mb_motor::analysis::impulse_test`). 0 makes the controller
    /// passive (it answers with zero force). Range: 0 to 1000.
    pub gain_n_s_m: f64,
    /// Cutoff of the first-order low-pass on the finite-difference velocity, Hz.
    /// Default 200 (9× the 22 Hz mode: 5.6° of phase lag there; the 0.5 µm probe
    /// noise differentiated at 10 kHz would otherwise dominate). Range: above 0, at
    /// most half the rate.
    pub cutoff_hz: f64,
    /// Nominal axial position of the actuator plane from the CM, m (the plant's
    /// `actuator.offset_m`). Default −0.004. Range: -1 to 1.
    pub actuator_offset_m: f64,
    /// Nominal axial distance of the probe planes from the CM, m (the plant's
    /// `probes.offset_m`). Default 0.015. Range: above 0, at most 1.
    pub probe_offset_m: f64,
    /// Force limit the controller applies itself, N (the plant's
    /// `actuator.force_limit_n`); beyond it the force is scaled down and the
    /// command says `SATURATED`. Default 0.5. Range: above 0, at most 1000.
    pub force_limit_n: f64,
}

impl Default for MbControllerConfig {
    fn default() -> Self {
        MbControllerConfig {
            rate_hz: 10_000.0,
            gain_n_s_m: VELOCITY_FEEDBACK_GAIN_N_S_M,
            cutoff_hz: VELOCITY_CUTOFF_HZ,
            actuator_offset_m: -0.004,
            probe_offset_m: 0.015,
            force_limit_n: 0.5,
        }
    }
}

impl Validate for MbControllerConfig {
    fn validate(&self, c: &mut Checker) {
        c.positive("rate_hz", self.rate_hz, 1e6, " Hz");
        c.float("gain_n_s_m", self.gain_n_s_m, 0.0, 1000.0, " N·s/m");
        c.positive("cutoff_hz", self.cutoff_hz, 0.5 * self.rate_hz, " Hz");
        c.float("actuator_offset_m", self.actuator_offset_m, -1.0, 1.0, " m");
        c.positive("probe_offset_m", self.probe_offset_m, 1.0, " m");
        c.positive("force_limit_n", self.force_limit_n, 1000.0, " N");
    }
}

impl ControllerSettings for MbControllerConfig {
    fn rate_hz(&self) -> f64 {
        self.rate_hz
    }
}

/// The velocity-feedback damper as a [`Controller`] of the MB motor.
#[derive(Debug, Clone)]
pub struct MbVelocityFeedback {
    cfg: MbControllerConfig,
    law: VelocityFeedback,
    dt: f64,
}

impl crate::BuiltinController for MbMotorMachine {
    type Settings = MbControllerConfig;
    type Builtin = MbVelocityFeedback;

    fn builtin(settings: &MbControllerConfig) -> Result<MbVelocityFeedback, ControllerError> {
        MbVelocityFeedback::new(settings)
    }
}

impl MbVelocityFeedback {
    /// The controller of `cfg`.
    pub fn new(cfg: &MbControllerConfig) -> Result<Self, ControllerError> {
        if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0) {
            return Err(ControllerError::InvalidConfig("rate_hz must be above 0"));
        }
        if !(cfg.probe_offset_m.is_finite() && cfg.probe_offset_m > 0.0) {
            return Err(ControllerError::InvalidConfig(
                "probe_offset_m must be above 0",
            ));
        }
        Ok(MbVelocityFeedback {
            cfg: *cfg,
            law: VelocityFeedback::new(
                cfg.gain_n_s_m,
                cfg.cutoff_hz,
                cfg.actuator_offset_m,
                cfg.probe_offset_m,
            ),
            dt: 1.0 / cfg.rate_hz,
        })
    }
}

impl Controller<MbMotorMachine> for MbVelocityFeedback {
    fn step(&mut self, frame: &MbSensorFrame) -> MbDamperCommand {
        // A fixed id (not the process id): a replay reproduces every field.
        let mut cmd = MbDamperCommand {
            controller_id: 1,
            ..MbDamperCommand::default()
        };
        if !frame.probes_m.iter().all(|v| v.is_finite()) {
            // Hold nothing: zero force, and say why.
            cmd.status = status::BAD_INPUT | status::SAFE_STATE;
            return cmd;
        }
        let [fx, fy] = self.law.step(frame.probes_m, self.dt);
        let mag = fx.hypot(fy);
        let k = if mag > self.cfg.force_limit_n {
            cmd.status |= status::SATURATED;
            self.cfg.force_limit_n / mag
        } else {
            1.0
        };
        cmd.damper_force_n = [fx * k, fy * k];
        cmd
    }

    fn reset(&mut self) {
        self.law.reset();
    }

    fn name(&self) -> &str {
        "mb velocity feedback"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_moving_axis_is_pushed_back_and_nan_gives_no_force() {
        let mut c = MbVelocityFeedback::new(&MbControllerConfig::default()).unwrap();
        let frame = |x: f64| MbSensorFrame {
            probes_m: [x, 0.0, x, 0.0],
            ..MbSensorFrame::default()
        };
        let _ = c.step(&frame(0.0));
        let mut last = MbDamperCommand::default();
        for k in 1..50 {
            last = c.step(&frame(1e-6 * f64::from(k)));
        }
        // The axis moves +X at 10 mm/s: the force opposes it.
        assert!(last.damper_force_n[0] < 0.0, "{last:?}");
        assert_eq!(last.damper_force_n[1], 0.0);
        let bad = c.step(&frame(f64::NAN));
        assert_eq!(bad.damper_force_n, [0.0, 0.0]);
        assert_ne!(bad.status & status::BAD_INPUT, 0);
    }
}
