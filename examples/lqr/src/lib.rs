//! # maglev-example-lqr: an LQR controller for maglev-rt, as its own process
//!
//! A different control law than the thesis's five PIDs, written against the
//! controller SDK of `maglev-controller` ([`maglev_controller::serve`] runs it as the
//! `maglev-lqr` binary; [`maglev_sim::closed_loop::run_closed_loop_with`] runs it in process, see
//! the `compare` binary). At start-up [`LqrController::new`] designs, with nalgebra:
//!
//! - **Translation x, y, z** (one design, the three axes are the same model): the
//!   double integrator `m ẍ = F` (z: `Fz = m g + F`, gravity fed forward), augmented
//!   with the integral of the position error, discretised with a zero-order hold at
//!   the control period `1/rate_hz`; discrete-time LQR gain from iterating the
//!   discrete algebraic Riccati equation to convergence ([`dare`]).
//! - **Tilt θx, θy**: the coupled gyroscopic model of thesis Eq. 14,
//!   `τx = Ix θ̈x + ωz Iz θ̇y`, `τy = Iy θ̈y − ωz Iz θ̇x`, four states plus two error
//!   integrals, at the design speed [`LqrConfig::rotor_speed_rpm`] (the `[plant]`
//!   table is not visible to a controller). At run time the difference between the
//!   measured rotor speed (from the sensor frame) and the design speed is cancelled by
//!   the Eq. 14 coupling terms ([`LqrConfig::speed_compensation`]), so that the rotor
//!   behaves like the design model at any speed.
//! - **Velocities** come from a small observer per axis group (not a filtered
//!   difference): a steady-state Kalman filter (current estimator) of the same
//!   discretised model plus a constant-disturbance state per axis (force or torque),
//!   driven by the wrench actually applied (after saturation and the thermal limit).
//!   Its gain comes from the same Riccati iteration on the dual problem.
//!
//! Per step: observer correction with the measured pose, `u = −K [x̂ − r, v̂, ∫(x̂ − r)]`,
//! saturation at the `[controller]` limits (2 m g N, m g N·m by default) with
//! conditional integration (anti-windup), [`MachineView::currents`] for the allocation
//! and the thermal limit, then the observer prediction. `step` allocates nothing,
//! locks nothing and prints nothing: every matrix is a fixed-size nalgebra matrix
//! built by [`LqrController::new`].
//!
//! The weights are Bryson scales: each weight is `1 / scale²`, the scale being the
//! largest acceptable value of that state or input (units in [`TranslationWeights`],
//! [`TiltWeights`], [`EstimatorConfig`]).

use maglev_controller::{
    Controller, ControllerConfig, ControllerError, ControllerInternals, MachineView, Reference,
};
use maglev_types::{ActuatorCommand, SensorFrame, status};
use nalgebra::{
    DMatrix, Matrix2x6, Matrix3, Matrix6, Matrix6x2, RowVector3, SMatrix, Vector2, Vector3,
    Vector4, Vector6,
};
use serde::{Deserialize, Serialize};

mod config;
mod design;
#[cfg(test)]
mod tests;

pub use config::*;
pub use design::*;

/// Largest number of Riccati iterations before the design is declared divergent.
pub const MAX_RICCATI_ITERATIONS: usize = 2_000_000;
/// Convergence test of the Riccati iteration: every gain element changes by less than
/// this fraction of the largest gain element of its column in one iteration.
pub const RICCATI_TOLERANCE: f64 = 1e-13;

/// Errors while designing the controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LqrError {
    /// The machine view (allocation, current limit) could not be built.
    #[error(transparent)]
    Machine(#[from] ControllerError),
    /// A configuration value is out of range.
    #[error("invalid [lqr] configuration: {0}")]
    InvalidConfig(String),
    /// The Riccati iteration did not converge (weights far out of range, or a model
    /// that is not stabilisable).
    #[error("the Riccati iteration of the {0} design did not converge")]
    NoConvergence(&'static str),
    /// A matrix that must be invertible was singular.
    #[error("singular matrix in the {0} design")]
    Singular(&'static str),
    /// The designed loop is not stable on its own model.
    #[error("the {0} design is not stable on its model (spectral radius {1})")]
    Unstable(&'static str, f64),
}

/// The observer and integrator of one translational axis.
#[derive(Debug, Clone, Copy, Default)]
struct AxisState {
    /// Estimate `[x (m), v (m/s), d (N)]` (after the prediction: for the next frame).
    hat: Vector3<f64>,
    /// Integral of the position error, m·s.
    integral: f64,
}

/// LQR state feedback with integral action and observers (see the crate docs).
#[derive(Debug, Clone)]
pub struct LqrController {
    machine: MachineView,
    reference: Reference,
    cfg: LqrConfig,
    design: LqrDesign,
    dt: f64,
    weight_n: f64,
    iz: f64,
    design_h: f64,
    force_limit: f64,
    torque_limit: f64,
    controller_id: u64,
    // Translation (x, y, z share one design).
    k_pos: RowVector3<f64>,
    obs_pos_a: Matrix3<f64>,
    obs_pos_b: Vector3<f64>,
    obs_pos_m: Vector3<f64>,
    axes: [AxisState; 3],
    // Tilt.
    k_tilt: Matrix2x6<f64>,
    obs_tilt_a: Matrix6<f64>,
    obs_tilt_b: Matrix6x2<f64>,
    obs_tilt_m: Matrix6x2<f64>,
    tilt_hat: Vector6<f64>,
    tilt_integral: Vector2<f64>,
    // Bookkeeping.
    initialised: bool,
    last_tick: u64,
    last_pos_input: [f64; 3],
    last_tilt_input: Vector2<f64>,
    last: ActuatorCommand,
    internals: ControllerInternals,
}

impl LqrController {
    /// Designs the controller for the `[controller]` settings `ctl` (rate, nominal
    /// model, output limits, allocation, current limit, reference) and the `[lqr]`
    /// settings `lqr`. Allocates; `step` does not.
    pub fn new(ctl: &ControllerConfig, lqr: &LqrConfig) -> Result<Self, LqrError> {
        if !(ctl.rate_hz.is_finite() && ctl.rate_hz > 0.0) {
            return Err(LqrError::InvalidConfig(format!(
                "[controller] rate_hz must be a positive number, got {}",
                ctl.rate_hz
            )));
        }
        if !(ctl.force_limit_n > 0.0 && ctl.torque_limit_nm > 0.0) {
            return Err(LqrError::InvalidConfig(
                "[controller] force_limit_n and torque_limit_nm must be > 0".into(),
            ));
        }
        if !lqr.rotor_speed_rpm.is_finite() {
            return Err(LqrError::InvalidConfig(
                "rotor_speed_rpm must be a finite number".into(),
            ));
        }
        let machine = MachineView::new(&ctl.nominal, ctl.allocation, ctl.current_limit_a)?;
        let rotor = ctl.nominal.rotor;
        let mass = rotor.mass_kg;
        let [ix, iy, iz] = rotor.inertia_kg_m2;
        if !(mass > 0.0 && ix > 0.0 && iy > 0.0 && iz > 0.0) {
            return Err(LqrError::InvalidConfig(
                "the nominal mass and inertia must be > 0".into(),
            ));
        }
        let dt = 1.0 / ctl.rate_hz;
        let design_speed = lqr.rotor_speed_rpm * std::f64::consts::PI / 30.0;
        let h = design_speed * iz;

        // Translation: discretise [x, v, d]; the controller uses [x, v] plus ∫e.
        let (ac, bc) = translation_model(mass);
        let (ad_obs, bd_obs) = discretise(&ac, &bc, dt);
        let ad = ad_obs.view((0, 0), (2, 2)).into_owned();
        let bd = bd_obs.view((0, 0), (2, 1)).into_owned();
        let (a_aug, b_aug) = with_integrators(&ad, &bd, 1, dt);
        let w = &lqr.position;
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
            bryson(w.error_m, "position.error_m")?,
            bryson(w.velocity_m_s, "position.velocity_m_s")?,
            bryson(w.integral_m_s, "position.integral_m_s")?,
        ]));
        let r = DMatrix::from_element(1, 1, bryson(w.force_n, "position.force_n")?);
        if r[(0, 0)] == 0.0 {
            return Err(LqrError::InvalidConfig(
                "position.force_n must be finite".into(),
            ));
        }
        let pos = dare(&a_aug, &b_aug, &q, &r, "position")?;
        let cl_pos = &a_aug - &b_aug * &pos.k;
        stable(&cl_pos, "position")?;

        // Translational observer.
        let e = &lqr.estimator;
        let c_pos = DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0]);
        let mut w_pos = DMatrix::<f64>::zeros(3, 3);
        w_pos[(2, 2)] = variance(e.force_noise_n, "estimator.force_noise_n")?;
        let v_pos = DMatrix::from_element(
            1,
            1,
            variance(e.position_noise_m, "estimator.position_noise_m")?,
        );
        let (m_pos, err_pos, it_pos_obs) =
            kalman(&ad_obs, &c_pos, &w_pos, &v_pos, "position observer")?;
        stable(&err_pos, "position observer")?;

        // Tilt: discretise [θx, θy, θ̇x, θ̇y, dx, dy]; the controller uses the first
        // four plus ∫eθx, ∫eθy.
        let (ac, bc) = tilt_model(ix, iy, h);
        let (ad_obs_t, bd_obs_t) = discretise(&ac, &bc, dt);
        let ad = ad_obs_t.view((0, 0), (4, 4)).into_owned();
        let bd = bd_obs_t.view((0, 0), (4, 2)).into_owned();
        let (a_aug_t, b_aug_t) = with_integrators(&ad, &bd, 2, dt);
        let w = &lqr.tilt;
        let qe = bryson(w.error_rad, "tilt.error_rad")?;
        let qv = bryson(w.rate_rad_s, "tilt.rate_rad_s")?;
        let qi = bryson(w.integral_rad_s, "tilt.integral_rad_s")?;
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![qe, qe, qv, qv, qi, qi]));
        let rt = bryson(w.torque_nm, "tilt.torque_nm")?;
        if rt == 0.0 {
            return Err(LqrError::InvalidConfig(
                "tilt.torque_nm must be finite".into(),
            ));
        }
        let r = DMatrix::<f64>::identity(2, 2) * rt;
        let tilt = dare(&a_aug_t, &b_aug_t, &q, &r, "tilt")?;
        let cl_tilt = &a_aug_t - &b_aug_t * &tilt.k;
        stable(&cl_tilt, "tilt")?;

        // Tilt observer.
        let mut c_tilt = DMatrix::<f64>::zeros(2, 6);
        c_tilt[(0, 0)] = 1.0;
        c_tilt[(1, 1)] = 1.0;
        let mut w_tilt = DMatrix::<f64>::zeros(6, 6);
        let qd = variance(e.torque_noise_nm, "estimator.torque_noise_nm")?;
        w_tilt[(4, 4)] = qd;
        w_tilt[(5, 5)] = qd;
        let v_tilt = DMatrix::<f64>::identity(2, 2)
            * variance(e.tilt_noise_rad, "estimator.tilt_noise_rad")?;
        let (m_tilt, err_tilt, it_tilt_obs) =
            kalman(&ad_obs_t, &c_tilt, &w_tilt, &v_tilt, "tilt observer")?;
        stable(&err_tilt, "tilt observer")?;

        let k_tilt: Matrix2x6<f64> = to_static(&tilt.k);
        let design = LqrDesign {
            period_s: dt,
            design_speed_rad_s: design_speed,
            position_gain: [pos.k[(0, 0)], pos.k[(0, 1)], pos.k[(0, 2)]],
            tilt_gain: [
                std::array::from_fn(|j| k_tilt[(0, j)]),
                std::array::from_fn(|j| k_tilt[(1, j)]),
            ],
            position_observer_gain: [m_pos[(0, 0)], m_pos[(1, 0)], m_pos[(2, 0)]],
            iterations: [pos.iterations, tilt.iterations, it_pos_obs, it_tilt_obs],
            position_poles: poles(&cl_pos, dt),
            tilt_poles: poles(&cl_tilt, dt),
            position_observer_poles: poles(&err_pos, dt),
            tilt_observer_poles: poles(&err_tilt, dt),
        };
        Ok(LqrController {
            weight_n: machine.weight_n(),
            machine,
            reference: ctl.reference.clone(),
            cfg: *lqr,
            design,
            dt,
            iz,
            design_h: h,
            force_limit: ctl.force_limit_n,
            torque_limit: ctl.torque_limit_nm,
            controller_id: ctl.controller_id,
            k_pos: to_static(&pos.k),
            obs_pos_a: to_static(&ad_obs),
            obs_pos_b: to_static(&bd_obs),
            obs_pos_m: to_static(&m_pos),
            axes: [AxisState::default(); 3],
            k_tilt,
            obs_tilt_a: to_static(&ad_obs_t),
            obs_tilt_b: to_static(&bd_obs_t),
            obs_tilt_m: to_static(&m_tilt),
            tilt_hat: Vector6::zeros(),
            tilt_integral: Vector2::zeros(),
            initialised: false,
            last_tick: 0,
            last_pos_input: [0.0; 3],
            last_tilt_input: Vector2::zeros(),
            last: ActuatorCommand::default(),
            internals: ControllerInternals::default(),
        })
    }

    /// What the start-up design produced.
    pub fn design(&self) -> &LqrDesign {
        &self.design
    }

    /// The `[lqr]` settings in use.
    pub fn config(&self) -> &LqrConfig {
        &self.cfg
    }

    /// The machine as the controller sees it.
    pub fn machine(&self) -> &MachineView {
        &self.machine
    }

    /// Estimated velocities `[ẋ, ẏ, ż, θ̇x, θ̇y]` (m/s, rad/s) after the last step.
    pub fn estimated_rates(&self) -> [f64; 5] {
        [
            self.axes[0].hat[1],
            self.axes[1].hat[1],
            self.axes[2].hat[1],
            self.tilt_hat[2],
            self.tilt_hat[3],
        ]
    }

    /// Estimated disturbances `[Fx, Fy, Fz, τx, τy]` (N, N·m) after the last step.
    pub fn estimated_disturbance(&self) -> [f64; 5] {
        [
            self.axes[0].hat[2],
            self.axes[1].hat[2],
            self.axes[2].hat[2],
            self.tilt_hat[4],
            self.tilt_hat[5],
        ]
    }

    /// Observer prediction over one period with the inputs the plant applies.
    #[inline]
    fn predict(&mut self, pos_input: &[f64; 3], tilt_input: &Vector2<f64>) {
        for (ax, u) in self.axes.iter_mut().zip(pos_input) {
            ax.hat = self.obs_pos_a * ax.hat + self.obs_pos_b * *u;
        }
        self.tilt_hat = self.obs_tilt_a * self.tilt_hat + self.obs_tilt_b * tilt_input;
    }

    #[inline]
    fn start_from(&mut self, pose: &[f64; 5]) {
        for (ax, y) in self.axes.iter_mut().zip(pose) {
            *ax = AxisState {
                hat: Vector3::new(*y, 0.0, 0.0),
                integral: 0.0,
            };
        }
        self.tilt_hat = Vector6::new(pose[3], pose[4], 0.0, 0.0, 0.0, 0.0);
        self.tilt_integral = Vector2::zeros();
        self.last_pos_input = [0.0; 3];
        self.last_tilt_input = Vector2::zeros();
        self.initialised = true;
    }
}

/// Clamps `u` to `±limit`; true if it had to.
#[inline]
fn saturate(u: f64, limit: f64) -> (f64, bool) {
    if u > limit {
        (limit, true)
    } else if u < -limit {
        (-limit, true)
    } else {
        (u, false)
    }
}

/// Frames more than this many ticks apart restart the observers from the measurement.
const MAX_CATCH_UP_TICKS: u64 = 1000;

impl Controller for LqrController {
    fn step(&mut self, frame: &SensorFrame) -> ActuatorCommand {
        if !frame.is_finite() {
            let mut cmd = self.last;
            cmd.tick = frame.tick;
            cmd.frame_publish_time_ns = frame.publish_time_ns;
            cmd.status |= status::BAD_INPUT;
            return cmd;
        }
        let t = frame.sim_time_ns as f64 * 1e-9;
        let y = self.machine.pose(frame);
        let reference = self.reference.at(t);
        // Frames skipped (the plant held the last command meanwhile): predict over
        // them; a long gap or a restart begins afresh from the measurement.
        let gap = frame.tick.wrapping_sub(self.last_tick);
        if !self.initialised || gap > MAX_CATCH_UP_TICKS {
            self.start_from(&y);
        } else {
            let (p, q) = (self.last_pos_input, self.last_tilt_input);
            for _ in 1..gap {
                self.predict(&p, &q);
            }
        }
        self.last_tick = frame.tick;
        let mut flags = 0u32;
        let mut wrench = [0.0; 5];

        // Translation: correct, feed back, integrate (conditionally).
        for (i, ax) in self.axes.iter_mut().enumerate() {
            ax.hat += self.obs_pos_m * (y[i] - ax.hat[0]);
            let e = ax.hat[0] - reference[i];
            let s = Vector3::new(e, ax.hat[1], ax.integral);
            let u = -(self.k_pos * s)[0];
            let (us, sat) = saturate(u, self.force_limit);
            // Anti-windup: hold the integral while it would drive further into the limit.
            if !(sat && -self.k_pos[2] * e * u > 0.0) {
                ax.integral += self.dt * e;
            }
            if sat {
                flags |= status::SATURATED;
            }
            wrench[i] = us;
        }
        wrench[2] += self.weight_n;

        // Tilt.
        let innov = Vector2::new(y[3] - self.tilt_hat[0], y[4] - self.tilt_hat[1]);
        self.tilt_hat += self.obs_tilt_m * innov;
        let e = Vector2::new(
            self.tilt_hat[0] - reference[3],
            self.tilt_hat[1] - reference[4],
        );
        let s = Vector6::new(
            e[0],
            e[1],
            self.tilt_hat[2],
            self.tilt_hat[3],
            self.tilt_integral[0],
            self.tilt_integral[1],
        );
        let u = -(self.k_tilt * s);
        let mut tau = Vector2::zeros();
        for j in 0..2 {
            let (us, sat) = saturate(u[j], self.torque_limit);
            if !(sat && -self.k_tilt[(j, 4 + j)] * e[j] * u[j] > 0.0) {
                self.tilt_integral[j] += self.dt * e[j];
            }
            if sat {
                flags |= status::SATURATED;
            }
            tau[j] = us;
        }
        // Speed compensation: the plant couples with ωz·Iz, the design with h.
        let comp = if self.cfg.speed_compensation {
            let dh = frame.rotor_speed_rad_s * self.iz - self.design_h;
            Vector2::new(dh * self.tilt_hat[3], -dh * self.tilt_hat[2])
        } else {
            Vector2::zeros()
        };
        wrench[3] = tau[0] + comp[0];
        wrench[4] = tau[1] + comp[1];

        let currents = self.machine.currents(&wrench);
        // What the plant will apply (the thermal limit scales the lateral wrench as a
        // whole and clips ΔI_P): the observers must be told.
        let mut applied = wrench;
        if currents.limited {
            flags |= status::CURRENT_LIMITED;
            let demand = Vector4::new(wrench[0], wrench[1], wrench[3], wrench[4]);
            let peak = self.machine.allocator().currents(&demand).amax();
            let limit = self.machine.current_limit_a();
            if peak > limit {
                let k = limit / peak;
                for i in [0, 1, 3, 4] {
                    applied[i] *= k;
                }
            }
            applied[2] = currents.axial_imbalance_a * self.machine.axial_n_per_a();
        }
        let pos_input = [applied[0], applied[1], applied[2] - self.weight_n];
        let tilt_input = Vector2::new(applied[3] - comp[0], applied[4] - comp[1]);
        self.predict(&pos_input, &tilt_input);
        self.last_pos_input = pos_input;
        self.last_tilt_input = tilt_input;

        self.internals = ControllerInternals {
            measured: y,
            reference,
            wrench_ref: wrench,
        };
        let cmd = ActuatorCommand {
            tick: frame.tick,
            frame_publish_time_ns: frame.publish_time_ns,
            ..currents.command(self.controller_id, flags)
        };
        self.last = cmd;
        cmd
    }

    fn reset(&mut self) {
        self.axes = [AxisState::default(); 3];
        self.tilt_hat = Vector6::zeros();
        self.tilt_integral = Vector2::zeros();
        self.initialised = false;
        self.last_tick = 0;
        self.last_pos_input = [0.0; 3];
        self.last_tilt_input = Vector2::zeros();
        self.last = ActuatorCommand::default();
        self.internals = ControllerInternals::default();
    }

    fn name(&self) -> &str {
        "lqr example"
    }

    fn internals(&self) -> Option<&ControllerInternals> {
        Some(&self.internals)
    }
}
