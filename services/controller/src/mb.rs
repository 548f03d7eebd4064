//! The MB motor's built-in controller: velocity feedback from the two probe planes
//! to the active radial damper, adding damping to the passive machine (ζ 0.0655 →
//! 0.14 or more at the documented impulse, as the seed's magnetic damper does).
//!
//! The law is [`VelocityFeedback`] (which the model's impulse analysis can run
//! too, as its damper): the rotor axis at the actuator plane interpolated between
//! the probe planes, differentiated at the control rate, low-passed, times −gain.
//! The geometry is the controller's own nominal copy (`[controller]`), as with the
//! cone machine's PID.

use maglev_model::mb_motor::MbMotorConfig;
use maglev_runtime::validate::{Checker, Validate};
use maglev_types::mb::{MbDamperCommand, MbSensorFrame};
use maglev_types::{MbMotorMachine, status};
use serde::{Deserialize, Serialize};

use crate::{Controller, ControllerError, ControllerSettings};

/// Default cutoff of [`VelocityFeedback`]'s low-pass, Hz: 9× the 22 Hz mode (6°
/// of phase lag there, which costs cos 6° = 0.5 % of the damping), low enough to
/// keep the differentiated probe noise (0.5 µm at 10 kHz → 4 mm/s raw) to a few
/// mN of force.
pub const VELOCITY_CUTOFF_HZ: f64 = 200.0;

/// Velocity-feedback gain that reaches the magnetic damper's ζ = 0.1401 actively,
/// N·s/m: the analysis measures ζ = 0.1445 at the documented impulse with it
/// (`impulse_test`: probe plane, its seed; 0.1452 ± 0.0008 over seeds, see the
/// MB motor's module doc; 3.77
/// is the least gain for ζ ≥ 0.14), with at most 12 mN at the actuator (3 mN of it
/// from the probe noise before the impulse).
pub const VELOCITY_FEEDBACK_GAIN_N_S_M: f64 = 4.0;

/// A velocity-feedback damper working from the probe readings: the rotor axis at
/// the actuator plane is interpolated linearly between the two probe planes, its
/// velocity taken by finite difference at the control rate and low-passed (first
/// order, `cutoff_hz`), and the force is `−gain·v`. Allocation-free; the same law
/// can run in a controller process.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityFeedback {
    /// Gain c, N·s/m.
    pub gain_n_s_m: f64,
    /// Cutoff of the velocity low-pass, Hz.
    pub cutoff_hz: f64,
    /// Axial position of the actuator plane from the CM, m (positive up).
    pub plane_m: f64,
    /// Axial distance of the probe planes from the CM, m (probes at ±).
    pub probe_offset_m: f64,
    last: [f64; 2],
    velocity: [f64; 2],
    primed: bool,
}

impl VelocityFeedback {
    /// A damper of `gain_n_s_m` with the given low-pass cutoff and geometry.
    pub fn new(gain_n_s_m: f64, cutoff_hz: f64, plane_m: f64, probe_offset_m: f64) -> Self {
        VelocityFeedback {
            gain_n_s_m,
            cutoff_hz,
            plane_m,
            probe_offset_m,
            last: [0.0; 2],
            velocity: [0.0; 2],
            primed: false,
        }
    }

    /// A damper of `gain_n_s_m` for the machine of `cfg` (its actuator plane and
    /// probes), with the [`VELOCITY_CUTOFF_HZ`] low-pass.
    pub fn for_config(cfg: &MbMotorConfig, gain_n_s_m: f64) -> Self {
        Self::new(
            gain_n_s_m,
            VELOCITY_CUTOFF_HZ,
            cfg.actuator.offset_m,
            cfg.probes.offset_m,
        )
    }

    /// Forgets the history (the next step outputs zero).
    pub fn reset(&mut self) {
        self.last = [0.0; 2];
        self.velocity = [0.0; 2];
        self.primed = false;
    }

    /// The filtered velocity estimate at the actuator plane, m/s.
    pub fn velocity(&self) -> [f64; 2] {
        self.velocity
    }

    /// One control period: probes `[x_upper, y_upper, x_lower, y_lower]` (m), period
    /// `dt` (s) → the force `[Fx, Fy]` (N) to apply at the actuator plane. The first
    /// call only records the position and returns zero.
    pub fn step(&mut self, probes: [f64; 4], dt: f64) -> [f64; 2] {
        let ls = self.probe_offset_m;
        let wu = if ls > 0.0 {
            (self.plane_m + ls) / (2.0 * ls)
        } else {
            0.5
        };
        let wl = 1.0 - wu;
        let x = [
            wu * probes[0] + wl * probes[2],
            wu * probes[1] + wl * probes[3],
        ];
        if !self.primed || dt.is_nan() || dt <= 0.0 {
            self.last = x;
            self.primed = dt > 0.0;
            return [0.0; 2];
        }
        let alpha = 1.0 - (-std::f64::consts::TAU * self.cutoff_hz * dt).exp();
        for (i, xi) in x.iter().enumerate() {
            let raw = (xi - self.last[i]) / dt;
            self.velocity[i] += alpha * (raw - self.velocity[i]);
        }
        self.last = x;
        [
            -self.gain_n_s_m * self.velocity[0],
            -self.gain_n_s_m * self.velocity[1],
        ]
    }
}

/// `[controller]` of the MB motor: the velocity-feedback damper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbControllerConfig {
    /// Control rate, Hz; must equal `[plant] control_rate_hz`. Default 10 000.
    /// Range: above 0, at most 1e6.
    pub rate_hz: f64,
    /// Velocity-feedback gain c of F = −c·v at the actuator plane, N·s/m. Default 4.0:
    /// ζ = 0.1445 at the documented impulse (3.77 is the least that reaches 0.14;
    /// measured with `mb_motor::analysis::impulse_test`, probe plane and its seed;
    /// `maglev simulate` gives 0.1466 at seed 1, see the MB motor's module doc). 0 makes the controller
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
    use maglev_model::mb_motor::impulse_test;

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    /// An active damper from the noisy probes reaches the magnetic damper's ζ.
    #[test]
    fn velocity_feedback_reaches_the_damper() {
        let cfg = MbMotorConfig::default();
        let mut law = VelocityFeedback::for_config(&cfg, VELOCITY_FEEDBACK_GAIN_N_S_M);
        let r = impulse_test(&cfg, Some(&mut |p, dt| law.step(p, dt))).unwrap();
        eprintln!(
            "velocity feedback {} N·s/m at {} m, {} Hz low-pass: f = {:.3} Hz, ζ = {:.4}, first peak {:.2} µm",
            VELOCITY_FEEDBACK_GAIN_N_S_M,
            cfg.actuator.offset_m,
            VELOCITY_CUTOFF_HZ,
            r.natural_frequency_hz,
            r.damping_ratio,
            r.first_peak_m * 1e6
        );
        assert!(r.damping_ratio >= 0.14, "{}", r.damping_ratio);
        assert!(
            rel(r.natural_frequency_hz, 22.0) < 0.10,
            "{}",
            r.natural_frequency_hz
        );
        // Zero gain is the passive machine.
        let p = impulse_test(&cfg, None).unwrap();
        let mut zero = VelocityFeedback::for_config(&cfg, 0.0);
        let z = impulse_test(&cfg, Some(&mut |p, dt| zero.step(p, dt))).unwrap();
        assert_eq!(z.damping_ratio, p.damping_ratio);
    }

    #[test]
    fn velocity_feedback_differentiates_the_plane_between_the_probes() {
        let mut vf = VelocityFeedback::new(2.0, 1e9, -0.004, 0.015);
        assert_eq!(vf.step([0.0; 4], 1e-4), [0.0; 2]);
        // Upper probe moves 1.5e-7, lower 0.5e-7 in 1e-4 s: at −4 mm the axis moves
        // (11·1.5 + 19·0.5)/30 e-7 = 0.8667e-7 → 8.667e-4 m/s.
        let f = vf.step([1.5e-7, 0.0, 0.5e-7, 0.0], 1e-4);
        assert!((f[0] + 2.0 * 8.6667e-4).abs() < 1e-7, "{f:?}");
        assert_eq!(f[1], 0.0);
        vf.reset();
        assert_eq!(vf.velocity(), [0.0; 2]);
    }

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
