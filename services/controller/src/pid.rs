//! A discrete PID controller for one axis: first-order filtered derivative, clamping
//! anti-windup and output saturation. Allocation-free; `update` is a handful of flops.

use serde::{Deserialize, Serialize};

/// Gains of one PID (continuous-time form `u = KP·e + KI·∫e + KD·ė`). Range of
/// each gain: 0 to 1e12.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// Proportional gain KP, output unit per input unit (N/m or N·m/rad).
    pub kp: f64,
    /// Integral gain KI, output unit per input unit per second.
    pub ki: f64,
    /// Derivative gain KD, output unit per input unit per second⁻¹.
    pub kd: f64,
}

impl maglev_runtime::validate::Validate for PidGains {
    fn validate(&self, c: &mut maglev_runtime::validate::Checker) {
        c.float("kp", self.kp, 0.0, 1e12, "");
        c.float("ki", self.ki, 0.0, 1e12, "");
        c.float("kd", self.kd, 0.0, 1e12, "");
    }
}

/// State of one PID axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    gains: PidGains,
    dt: f64,
    limit: f64,
    alpha: f64,
    integral: f64,
    prev_error: f64,
    derivative: f64,
    primed: bool,
}

impl Pid {
    /// A PID sampled every `dt` s, derivative low-pass filtered at `filter_hz` (Hz,
    /// `0` = unfiltered), output clamped to `±limit`.
    pub fn new(gains: PidGains, dt: f64, filter_hz: f64, limit: f64) -> Self {
        let alpha = if filter_hz > 0.0 {
            let tau = 1.0 / (std::f64::consts::TAU * filter_hz);
            dt / (tau + dt)
        } else {
            1.0
        };
        Pid {
            gains,
            dt,
            limit,
            alpha,
            integral: 0.0,
            prev_error: 0.0,
            derivative: 0.0,
            primed: false,
        }
    }

    /// Forgets all history.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.prev_error = 0.0;
        self.derivative = 0.0;
        self.primed = false;
    }

    /// The filtered derivative of the error, input unit per second.
    pub fn error_rate(&self) -> f64 {
        self.derivative
    }

    /// Sets the integral so that the output of the last sample would have been
    /// `output` (bumpless transfer: the PID takes over from another controller
    /// whose output that was), the integral clamped like the output. Before any
    /// sample the integral is `output` itself.
    pub fn align(&mut self, output: f64) {
        let g = &self.gains;
        let rest = g.kp * self.prev_error + g.kd * self.derivative;
        self.integral = (output - rest).clamp(-self.limit, self.limit);
    }

    /// One sample: returns the saturated output and whether it saturated.
    #[inline]
    pub fn update(&mut self, error: f64) -> (f64, bool) {
        if !self.primed {
            // No derivative kick on the first sample.
            self.prev_error = error;
            self.primed = true;
        }
        let raw = (error - self.prev_error) / self.dt;
        self.prev_error = error;
        self.derivative += self.alpha * (raw - self.derivative);
        let g = &self.gains;
        let unsat = g.kp * error + self.integral + g.kd * self.derivative;
        let out = unsat.clamp(-self.limit, self.limit);
        let saturated = out != unsat;
        // Clamping anti-windup: stop integrating while the output is saturated in the
        // direction the error would push it further.
        if !(saturated && unsat.signum() == error.signum()) {
            self.integral = (self.integral + g.ki * error * self.dt).clamp(-self.limit, self.limit);
        }
        (out, saturated)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: PidGains = PidGains {
        kp: 2.0,
        ki: 10.0,
        kd: 0.1,
    };

    #[test]
    fn proportional_and_integral_parts() {
        let mut pid = Pid::new(G, 0.001, 0.0, 1e9);
        let (u0, sat) = pid.update(1.0);
        assert!(!sat);
        // first sample: P only (integral updated after)
        assert!((u0 - 2.0).abs() < 1e-12);
        let (u1, _) = pid.update(1.0);
        assert!((u1 - (2.0 + 10.0 * 0.001)).abs() < 1e-12);
    }

    #[test]
    fn derivative_is_filtered() {
        let mut raw = Pid::new(G, 0.001, 0.0, 1e9);
        let mut filt = Pid::new(G, 0.001, 50.0, 1e9);
        raw.update(0.0);
        filt.update(0.0);
        let (a, _) = raw.update(0.001);
        let (b, _) = filt.update(0.001);
        assert!((raw.error_rate() - 1.0).abs() < 1e-12);
        assert!(filt.error_rate() > 0.0 && filt.error_rate() < 0.5);
        assert!(b < a);
    }

    #[test]
    fn aligned_output_continues_from_the_given_one() {
        let mut pid = Pid::new(G, 0.001, 0.0, 1e9);
        for _ in 0..10 {
            pid.update(0.5);
        }
        pid.align(7.0);
        // The same error again (no derivative): the output is 7, integrated after.
        let (u, _) = pid.update(0.5);
        assert!((u - 7.0).abs() < 1e-9, "{u}");
        let (u, _) = pid.update(0.5);
        assert!((u - (7.0 + 10.0 * 0.5 * 0.001)).abs() < 1e-9, "{u}");
        let mut fresh = Pid::new(G, 0.001, 0.0, 3.0);
        fresh.align(7.0);
        let (u, _) = fresh.update(0.0);
        assert!(
            (u - 3.0).abs() < 1e-12,
            "the integral is clamped to the limit: {u}"
        );
    }

    #[test]
    fn saturates_and_does_not_wind_up() {
        let mut pid = Pid::new(G, 0.001, 0.0, 1.0);
        for _ in 0..10_000 {
            let (u, sat) = pid.update(5.0);
            assert!(u <= 1.0 && sat);
        }
        // Without anti-windup the integral would be 500; after the error flips the
        // output must leave saturation immediately.
        let (u, _) = pid.update(-0.1);
        assert!(u < 0.0, "output {u} still wound up");
    }
}
