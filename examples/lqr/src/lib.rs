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

/// Weights of the translational design (x, y, z), as Bryson scales: each weight is
/// `1 / scale²`. A scale of `inf` (TOML `inf`) puts no weight on that state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TranslationWeights {
    /// Acceptable position error, m. Default 0.0005 (0.5 mm).
    pub error_m: f64,
    /// Acceptable velocity, m/s. Default 0.04.
    pub velocity_m_s: f64,
    /// Acceptable integral of the position error, m·s. Default 0.00002.
    pub integral_m_s: f64,
    /// Acceptable control force, N. Default 80 (a quarter of the 2 m g limit).
    pub force_n: f64,
}

impl Default for TranslationWeights {
    fn default() -> Self {
        TranslationWeights {
            error_m: 5e-4,
            velocity_m_s: 0.04,
            integral_m_s: 2e-5,
            force_n: 80.0,
        }
    }
}

/// Weights of the tilt design (θx, θy together), as Bryson scales: each weight is
/// `1 / scale²`. A scale of `inf` puts no weight on that state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TiltWeights {
    /// Acceptable tilt error, rad. Default 0.002.
    pub error_rad: f64,
    /// Acceptable tilt rate, rad/s. Default 0.2.
    pub rate_rad_s: f64,
    /// Acceptable integral of the tilt error, rad·s. Default 0.00004.
    pub integral_rad_s: f64,
    /// Acceptable control torque, N·m. Default 40 (a quarter of the m g limit).
    pub torque_nm: f64,
}

impl Default for TiltWeights {
    fn default() -> Self {
        TiltWeights {
            error_rad: 2e-3,
            rate_rad_s: 0.2,
            integral_rad_s: 4e-5,
            torque_nm: 40.0,
        }
    }
}

/// Noise model of the observers (steady-state Kalman filters). Only the ratios
/// matter: they set how fast the observers follow the sensors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Standard deviation of the position measurement (x, y, z), m. Default 1e-6.
    pub position_noise_m: f64,
    /// Standard deviation of the change of the disturbance force in one control
    /// period (random walk), N. Default 2.
    pub force_noise_n: f64,
    /// Standard deviation of the tilt measurement (θx, θy), rad. Default 3e-6.
    pub tilt_noise_rad: f64,
    /// Standard deviation of the change of the disturbance torque in one control
    /// period (random walk), N·m. Default 1.
    pub torque_noise_nm: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            position_noise_m: 1e-6,
            force_noise_n: 2.0,
            tilt_noise_rad: 3e-6,
            torque_noise_nm: 1.0,
        }
    }
}

/// The optional `[custom.lqr]` table of a run config (`maglev run` passes `[custom]`
/// through to the controller unchanged). Every key has a default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LqrConfig {
    /// Rotor speed the tilt model is designed at, rpm. Default 1000 (the speed of
    /// every thesis scenario except the 100 rpm gyroscopic demonstration).
    pub rotor_speed_rpm: f64,
    /// Cancel the gyroscopic coupling of the difference between the measured rotor
    /// speed and the design speed (Eq. 14 terms with the estimated tilt rates).
    /// Default true.
    pub speed_compensation: bool,
    /// Translational weights (x, y, z).
    pub position: TranslationWeights,
    /// Tilt weights (θx, θy).
    pub tilt: TiltWeights,
    /// Observer noise model.
    pub estimator: EstimatorConfig,
}

impl Default for LqrConfig {
    fn default() -> Self {
        LqrConfig {
            rotor_speed_rpm: 1000.0,
            speed_compensation: true,
            position: TranslationWeights::default(),
            tilt: TiltWeights::default(),
            estimator: EstimatorConfig::default(),
        }
    }
}

impl LqrConfig {
    /// Reads the `lqr` table inside `table` (a run config's `[custom]`, or a file with
    /// an `[lqr]` table; defaults without one).
    pub fn from_table(table: &toml::Table) -> Result<Self, LqrError> {
        match table.get("lqr") {
            None => Ok(LqrConfig::default()),
            Some(v) => v
                .clone()
                .try_into()
                .map_err(|e: toml::de::Error| LqrError::InvalidConfig(e.message().to_string())),
        }
    }
}

/// A closed-loop pole as its continuous-time equivalent `ln(λ)/T`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pole {
    /// Real part, 1/s.
    pub re_per_s: f64,
    /// Imaginary part, rad/s.
    pub im_rad_s: f64,
    /// Natural frequency `|s| / 2π`, Hz.
    pub natural_hz: f64,
    /// Damping ratio `−Re(s) / |s|`.
    pub damping: f64,
}

/// What the start-up design produced (for reports; the `compare` binary prints it).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LqrDesign {
    /// Control period, s.
    pub period_s: f64,
    /// Design rotor speed, rad/s.
    pub design_speed_rad_s: f64,
    /// Translational gain on `[e, v, ∫e]`: N/m, N·s/m, N/(m·s).
    pub position_gain: [f64; 3],
    /// Tilt gain, rows τx, τy, on `[eθx, eθy, θ̇x, θ̇y, ∫eθx, ∫eθy]`: N·m/rad,
    /// N·m·s/rad, N·m/(rad·s).
    pub tilt_gain: [[f64; 6]; 2],
    /// Observer gains (current estimator) of a translational axis on `[x, v, d]` per
    /// metre of innovation: 1, 1/s, N/m.
    pub position_observer_gain: [f64; 3],
    /// Riccati iterations of the four designs: position, tilt, position observer,
    /// tilt observer.
    pub iterations: [usize; 4],
    /// Closed-loop poles of the translational state feedback (3).
    pub position_poles: Vec<Pole>,
    /// Closed-loop poles of the tilt state feedback (6).
    pub tilt_poles: Vec<Pole>,
    /// Poles of the translational observer error (3).
    pub position_observer_poles: Vec<Pole>,
    /// Poles of the tilt observer error (6).
    pub tilt_observer_poles: Vec<Pole>,
}

/// Solution of the discrete algebraic Riccati equation.
#[derive(Debug, Clone, PartialEq)]
pub struct Riccati {
    /// The stabilising solution `P`.
    pub p: DMatrix<f64>,
    /// The gain `K = (R + BᵀPB)⁻¹ BᵀPA` (the control is `u = −K x`).
    pub k: DMatrix<f64>,
    /// Iterations until convergence.
    pub iterations: usize,
}

/// Solves `P = Q + AᵀPA − AᵀPB (R + BᵀPB)⁻¹ BᵀPA` by iterating it from `P = Q` until
/// every element of the gain `K` changes by less than [`RICCATI_TOLERANCE`] of its
/// column's largest element (at most [`MAX_RICCATI_ITERATIONS`]). `what` names the
/// design in errors. Start-up only: it allocates.
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    what: &'static str,
) -> Result<Riccati, LqrError> {
    let at = a.transpose();
    let bt = b.transpose();
    let mut p = q.clone();
    let mut k_prev = DMatrix::<f64>::zeros(b.ncols(), a.ncols());
    for it in 1..=MAX_RICCATI_ITERATIONS {
        let bt_p = &bt * &p;
        let s = r + &bt_p * b;
        let s_inv = s.try_inverse().ok_or(LqrError::Singular(what))?;
        let k = s_inv * &bt_p * a;
        let at_p_a = &at * &p * a;
        let next = q + &at_p_a - (&at * &p * b) * &k;
        p = (&next + next.transpose()) * 0.5;
        if !p.iter().all(|v| v.is_finite()) {
            return Err(LqrError::NoConvergence(what));
        }
        let converged = (0..k.ncols()).all(|j| {
            let scale = k.column(j).amax().max(f64::MIN_POSITIVE);
            (k.column(j) - k_prev.column(j)).amax() <= RICCATI_TOLERANCE * scale
        });
        k_prev = k;
        if converged && it > 1 {
            return Ok(Riccati {
                p,
                k: k_prev,
                iterations: it,
            });
        }
    }
    Err(LqrError::NoConvergence(what))
}

/// Zero-order-hold discretisation of `ẋ = A x + B u` with period `t` (s): the
/// exponential of `[[A, B], [0, 0]]·t` holds `A_d` and `B_d`.
pub fn discretise(ac: &DMatrix<f64>, bc: &DMatrix<f64>, t: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (ac.nrows(), bc.ncols());
    let mut big = DMatrix::<f64>::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(ac * t));
    big.view_mut((0, n), (n, m)).copy_from(&(bc * t));
    let e = big.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

/// Adds one error integrator per measured position (the first `positions` states):
/// `z_{k+1} = z_k + t·x_k`, the way [`LqrController`] integrates.
fn with_integrators(
    ad: &DMatrix<f64>,
    bd: &DMatrix<f64>,
    positions: usize,
    t: f64,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (ad.nrows(), bd.ncols());
    let mut a = DMatrix::<f64>::zeros(n + positions, n + positions);
    a.view_mut((0, 0), (n, n)).copy_from(ad);
    for i in 0..positions {
        a[(n + i, i)] = t;
        a[(n + i, n + i)] = 1.0;
    }
    let mut b = DMatrix::<f64>::zeros(n + positions, m);
    b.view_mut((0, 0), (n, m)).copy_from(bd);
    (a, b)
}

/// Bryson weight `1/scale²` (0 for an infinite scale).
fn bryson(scale: f64, name: &str) -> Result<f64, LqrError> {
    if scale.is_nan() || scale <= 0.0 {
        return Err(LqrError::InvalidConfig(format!(
            "{name} must be a positive number (or inf), got {scale}"
        )));
    }
    Ok(if scale.is_infinite() {
        0.0
    } else {
        1.0 / (scale * scale)
    })
}

/// Positive finite standard deviation → variance.
fn variance(sigma: f64, name: &str) -> Result<f64, LqrError> {
    if !(sigma.is_finite() && sigma > 0.0) {
        return Err(LqrError::InvalidConfig(format!(
            "{name} must be a positive number, got {sigma}"
        )));
    }
    Ok(sigma * sigma)
}

fn poles(m: &DMatrix<f64>, t: f64) -> Vec<Pole> {
    let mut v: Vec<Pole> = m
        .complex_eigenvalues()
        .iter()
        .map(|l| {
            let s = l.ln() / t;
            let w = s.norm();
            Pole {
                re_per_s: s.re,
                im_rad_s: s.im,
                natural_hz: w / std::f64::consts::TAU,
                damping: if w > 0.0 { -s.re / w } else { 1.0 },
            }
        })
        .collect();
    v.sort_by(|a, b| a.natural_hz.total_cmp(&b.natural_hz));
    v
}

fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max)
}

fn stable(m: &DMatrix<f64>, what: &'static str) -> Result<(), LqrError> {
    let rho = spectral_radius(m);
    if rho < 1.0 {
        Ok(())
    } else {
        Err(LqrError::Unstable(what, rho))
    }
}

fn to_static<const R: usize, const C: usize>(m: &DMatrix<f64>) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_fn(|i, j| m.get((i, j)).copied().unwrap_or(0.0))
}

/// Continuous translational model of one axis `[x, v, d]` with input F: `m v̇ = F + d`.
fn translation_model(mass: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut a = DMatrix::<f64>::zeros(3, 3);
    a[(0, 1)] = 1.0;
    a[(1, 2)] = 1.0 / mass;
    let mut b = DMatrix::<f64>::zeros(3, 1);
    b[(1, 0)] = 1.0 / mass;
    (a, b)
}

/// Continuous tilt model `[θx, θy, θ̇x, θ̇y, dx, dy]` with inputs `[τx, τy]` (Eq. 14 at
/// angular momentum `h = ωz Iz`, plus constant disturbance torques).
fn tilt_model(ix: f64, iy: f64, h: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut a = DMatrix::<f64>::zeros(6, 6);
    a[(0, 2)] = 1.0;
    a[(1, 3)] = 1.0;
    a[(2, 3)] = -h / ix;
    a[(3, 2)] = h / iy;
    a[(2, 4)] = 1.0 / ix;
    a[(3, 5)] = 1.0 / iy;
    let mut b = DMatrix::<f64>::zeros(6, 2);
    b[(2, 0)] = 1.0 / ix;
    b[(3, 1)] = 1.0 / iy;
    (a, b)
}

/// Current-estimator gain `M = P Cᵀ (C P Cᵀ + V)⁻¹` of the steady-state Kalman filter
/// of `(A, C)` with process noise `W` and measurement noise `V`, and the observer's
/// error dynamics `(I − M C) A` (for the poles). Also returns the iterations.
fn kalman(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    w: &DMatrix<f64>,
    v: &DMatrix<f64>,
    what: &'static str,
) -> Result<(DMatrix<f64>, DMatrix<f64>, usize), LqrError> {
    let dual = dare(&a.transpose(), &c.transpose(), w, v, what)?;
    let p = &dual.p;
    let s = c * p * c.transpose() + v;
    let s_inv = s.try_inverse().ok_or(LqrError::Singular(what))?;
    let m = p * c.transpose() * s_inv;
    let n = a.nrows();
    let err = (DMatrix::<f64>::identity(n, n) - &m * c) * a;
    Ok((m, err, dual.iterations))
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

#[cfg(test)]
mod tests {
    use super::*;
    use maglev_controller::{Axis, ReferenceStep};
    use maglev_plant::Stator;
    use maglev_plant::config::MachineGeometry;

    fn ctl(cfg: &ControllerConfig) -> LqrController {
        match LqrController::new(cfg, &LqrConfig::default()) {
            Ok(c) => c,
            Err(e) => unreachable!("{e}"),
        }
    }

    fn stator() -> Stator {
        match Stator::nominal(&MachineGeometry::default()) {
            Ok(s) => s,
            Err(e) => unreachable!("{e}"),
        }
    }

    fn centred(tick: u64) -> SensorFrame {
        SensorFrame {
            tick,
            sim_time_ns: tick * 100_000,
            axial_z_m: -0.35,
            rotor_speed_rad_s: 1000.0 * std::f64::consts::PI / 30.0,
            ..SensorFrame::default()
        }
    }

    #[test]
    fn riccati_of_a_scalar_system_is_the_golden_ratio() {
        let one = DMatrix::from_element(1, 1, 1.0);
        let r = dare(&one, &one, &one, &one, "scalar").unwrap();
        let phi = 0.5 * (1.0 + 5f64.sqrt());
        assert!((r.p[(0, 0)] - phi).abs() < 1e-12, "{}", r.p[(0, 0)]);
        assert!((r.k[(0, 0)] - phi / (1.0 + phi)).abs() < 1e-12);
    }

    #[test]
    fn riccati_solution_satisfies_the_equation() {
        let c = ctl(&ControllerConfig::default());
        let d = c.design();
        assert!(
            d.iterations
                .iter()
                .all(|&n| n > 1 && n < MAX_RICCATI_ITERATIONS)
        );
        // Translation: check the residual of the DARE for the defaults.
        let (ac, bc) = translation_model(17.0);
        let (ad, bd) = discretise(&ac, &bc, 1e-4);
        let (a, b) = with_integrators(
            &ad.view((0, 0), (2, 2)).into_owned(),
            &bd.view((0, 0), (2, 1)).into_owned(),
            1,
            1e-4,
        );
        let w = TranslationWeights::default();
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
            1.0 / (w.error_m * w.error_m),
            1.0 / (w.velocity_m_s * w.velocity_m_s),
            1.0 / (w.integral_m_s * w.integral_m_s),
        ]));
        let r = DMatrix::from_element(1, 1, 1.0 / (w.force_n * w.force_n));
        let sol = dare(&a, &b, &q, &r, "test").unwrap();
        let p = &sol.p;
        let s = (&r + b.transpose() * p * &b).try_inverse().unwrap();
        let rhs = &q + a.transpose() * p * &a - a.transpose() * p * &b * s * b.transpose() * p * &a;
        let rel = (&rhs - p).amax() / p.amax();
        assert!(rel < 1e-9, "relative DARE residual {rel:e}");
        assert!((sol.k[(0, 0)] - d.position_gain[0]).abs() < 1e-6 * d.position_gain[0]);
    }

    #[test]
    fn the_default_design_is_stable_and_within_the_output_limits() {
        let cfg = ControllerConfig::default();
        let c = ctl(&cfg);
        let d = c.design();
        // A 1 mm position step and a 3 mrad tilt step ask less than the limits at once.
        assert!(
            d.position_gain[0] * 1e-3 < cfg.force_limit_n,
            "{:?}",
            d.position_gain
        );
        assert!(
            d.tilt_gain[0][0] * 3e-3 < cfg.torque_limit_nm,
            "{:?}",
            d.tilt_gain
        );
        for p in d
            .position_poles
            .iter()
            .chain(&d.tilt_poles)
            .chain(&d.position_observer_poles)
            .chain(&d.tilt_observer_poles)
        {
            assert!(p.re_per_s < 0.0, "{p:?}");
        }
        // The tilt design is symmetric under the gyroscopic rotation (θx, θy) →
        // (θy, −θx): τy's own-axis gain equals τx's.
        let t = d.tilt_gain;
        assert!((t[0][0] - t[1][1]).abs() < 1e-6 * t[0][0]);
        assert!((t[0][1] + t[1][0]).abs() < 1e-6 * t[0][0]);
    }

    #[test]
    fn centred_rotor_gets_gravity_feedforward_only() {
        let mut c = ctl(&ControllerConfig::default());
        let cmd = c.step(&centred(0));
        assert!(cmd.control_currents_a.iter().all(|v| v.abs() < 1e-12));
        let fz = cmd.axial_imbalance_a * stator().axial_n_per_a;
        assert!((fz - 17.0 * 9.81).abs() < 1e-9, "Fz {fz}");
        assert_eq!(cmd.status, 0);
        assert_eq!(cmd.controller_id, 1);
    }

    #[test]
    fn displacement_is_pushed_back() {
        let mut c = ctl(&ControllerConfig::default());
        let frame = SensorFrame {
            upper_x_m: 1e-4,
            lower_x_m: 1e-4,
            ..centred(0)
        };
        let cmd = c.step(&frame);
        let (f, t) = stator().wrench(&cmd.control_currents_a.into(), 0.0, 0.0);
        assert!(f.x < -1.0, "Fx {}", f.x);
        assert!(f.y.abs() < 1e-9 && t.x.abs() < 1e-9 && t.y.abs() < 1e-9);
        // A positive θx (lower_y > upper_y) gets a negative τx.
        let mut c = ctl(&ControllerConfig::default());
        let frame = SensorFrame {
            upper_y_m: -3e-4,
            lower_y_m: 3e-4,
            ..centred(0)
        };
        let cmd = c.step(&frame);
        let (_, t) = stator().wrench(&cmd.control_currents_a.into(), 0.0, 0.0);
        assert!(t.x < -1.0, "τx {}", t.x);
    }

    #[test]
    fn a_large_error_saturates_and_the_current_limit_is_reported() {
        let mut c = match LqrController::new(
            &ControllerConfig {
                current_limit_a: 1.0,
                ..ControllerConfig::default()
            },
            &LqrConfig::default(),
        ) {
            Ok(c) => c,
            Err(e) => unreachable!("{e}"),
        };
        let frame = SensorFrame {
            upper_x_m: 3e-3,
            lower_x_m: 3e-3,
            ..centred(0)
        };
        let cmd = c.step(&frame);
        assert!(cmd.status & status::SATURATED != 0);
        assert!(cmd.status & status::CURRENT_LIMITED != 0);
        let peak = cmd
            .control_currents_a
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        assert!((peak - 1.0).abs() < 1e-12);
        assert!(c.internals.wrench_ref[0].abs() <= 2.0 * 17.0 * 9.81 + 1e-9);
    }

    #[test]
    fn bad_frame_holds_last_command() {
        let mut c = ctl(&ControllerConfig::default());
        let first = c.step(&centred(0));
        let bad = SensorFrame {
            upper_x_m: f64::NAN,
            ..centred(1)
        };
        let cmd = c.step(&bad);
        assert!(cmd.status & status::BAD_INPUT != 0);
        assert_eq!(cmd.control_currents_a, first.control_currents_a);
        assert_eq!(cmd.tick, 1);
    }

    #[test]
    fn reset_replays_the_same_commands() {
        let mut c = ctl(&ControllerConfig::default());
        let frames: Vec<SensorFrame> = (0..50)
            .map(|k| SensorFrame {
                upper_x_m: 1e-5 * k as f64,
                lower_y_m: -2e-6 * k as f64,
                ..centred(k)
            })
            .collect();
        let a: Vec<_> = frames.iter().map(|f| c.step(f)).collect();
        c.reset();
        let b: Vec<_> = frames.iter().map(|f| c.step(f)).collect();
        assert_eq!(a, b);
    }

    #[test]
    fn the_observers_track_the_true_rates_under_disturbances() {
        let s = match maglev_sim::scenario::Scenario::resolve("dynamic-environment") {
            Ok(s) => s,
            Err(e) => unreachable!("{e}"),
        };
        let spec = &s.runs[0];
        let mut plant = maglev_plant::Plant::new(&spec.plant, 3).unwrap();
        let mut c = ctl(&spec.controller);
        let (mut err2, mut sig2) = ([0.0f64; 5], [0.0f64; 5]);
        let mut tilt = plant.truth().tilt_rad;
        for k in 0..5000 {
            let f = plant.sense();
            let cmd = c.step(&f);
            plant.apply(&cmd);
            plant.advance();
            // After a step the estimates are predictions for the next tick. The tilt
            // rates are not the world angular velocity (that holds the spin on the
            // tilted axis too): difference the true tilt.
            let t = plant.truth();
            let prev = std::mem::replace(&mut tilt, t.tilt_rad);
            if k < 500 {
                continue;
            }
            let dt = 1e-4;
            let v = t.velocity_m_s;
            let truth = [
                v[0],
                v[1],
                v[2],
                (t.tilt_rad[0] - prev[0]) / dt,
                (t.tilt_rad[1] - prev[1]) / dt,
            ];
            let est = c.estimated_rates();
            for i in 0..5 {
                err2[i] += (est[i] - truth[i]).powi(2);
                sig2[i] += truth[i].powi(2);
            }
        }
        for i in 0..5 {
            let rel = (err2[i] / sig2[i]).sqrt();
            eprintln!("axis {i}: rms rate error {rel:.4} of the rms rate");
            assert!(
                rel < 0.08,
                "axis {i}: rms rate error {rel:.3} of the rms rate"
            );
        }
    }

    #[test]
    fn lqr_table_parses_with_defaults_and_refuses_unknown_keys() {
        let t: toml::Table = toml::from_str(
            "[lqr]\nrotor_speed_rpm = 100.0\n[lqr.tilt]\nerror_rad = 0.001\nrate_rad_s = inf\n",
        )
        .unwrap();
        let c = LqrConfig::from_table(&t).unwrap();
        assert_eq!(c.rotor_speed_rpm, 100.0);
        assert_eq!(c.tilt.error_rad, 0.001);
        assert!(c.tilt.rate_rad_s.is_infinite());
        assert_eq!(c.position, TranslationWeights::default());
        assert!(LqrController::new(&ControllerConfig::default(), &c).is_ok());
        let bad: toml::Table = toml::from_str("[lqr]\nrotor_speed = 100.0\n").unwrap();
        assert!(matches!(
            LqrConfig::from_table(&bad),
            Err(LqrError::InvalidConfig(_))
        ));
        assert_eq!(
            LqrConfig::from_table(&toml::Table::new()).unwrap(),
            LqrConfig::default()
        );
        let neg = LqrConfig {
            position: TranslationWeights {
                force_n: -1.0,
                ..TranslationWeights::default()
            },
            ..LqrConfig::default()
        };
        assert!(matches!(
            LqrController::new(&ControllerConfig::default(), &neg),
            Err(LqrError::InvalidConfig(_))
        ));
    }

    #[test]
    fn follows_a_reference_step_in_the_closed_loop() {
        let s = match maglev_sim::scenario::Scenario::resolve("step-position") {
            Ok(s) => s,
            Err(e) => unreachable!("{e}"),
        };
        let spec = &s.runs[0];
        let mut c = ctl(&spec.controller);
        let r =
            maglev_sim::closed_loop::run_closed_loop_with("lqr", &spec.plant, &mut c, 1, 4000, 0)
                .unwrap();
        assert!(r.within_limits);
        let x = r.pose.last().map(|p| p[0]).unwrap_or(f64::NAN);
        assert!((x - 1e-3).abs() < 2e-5, "x after 0.4 s: {x}");
    }

    #[test]
    fn follows_a_tilt_step_at_another_speed_than_designed() {
        let s = match maglev_sim::scenario::Scenario::resolve("step-orientation") {
            Ok(s) => s,
            Err(e) => unreachable!("{e}"),
        };
        let spec = &s.runs[0];
        let mut plant = spec.plant;
        plant.drive.speed_rpm = 300.0;
        let mut c = ctl(&spec.controller);
        let r = maglev_sim::closed_loop::run_closed_loop_with("lqr", &plant, &mut c, 1, 4000, 0)
            .unwrap();
        assert!(r.within_limits);
        let th = r.pose.last().map(|p| p[3]).unwrap_or(f64::NAN);
        assert!((th - 3e-3).abs() < 6e-5, "θx after 0.4 s: {th}");
    }

    #[test]
    fn reference_steps_are_followed_on_the_right_axis() {
        let cfg = ControllerConfig {
            reference: Reference {
                pose: [0.0; 5],
                steps: vec![ReferenceStep {
                    at_s: 0.0,
                    axis: Axis::Y,
                    value: 1e-4,
                }],
            },
            ..ControllerConfig::default()
        };
        let mut c = ctl(&cfg);
        let cmd = c.step(&centred(0));
        let (f, _) = stator().wrench(&cmd.control_currents_a.into(), 0.0, 0.0);
        assert!(f.y > 1.0 && f.x.abs() < 1e-9, "F {f:?}");
    }
}
