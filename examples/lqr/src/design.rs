//! The design: the discretised models, the Riccati equation, the gains and the
//! estimator, their poles.

use super::*;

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
pub(crate) fn with_integrators(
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
pub(crate) fn bryson(scale: f64, name: &str) -> Result<f64, LqrError> {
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
pub(crate) fn variance(sigma: f64, name: &str) -> Result<f64, LqrError> {
    if !(sigma.is_finite() && sigma > 0.0) {
        return Err(LqrError::InvalidConfig(format!(
            "{name} must be a positive number, got {sigma}"
        )));
    }
    Ok(sigma * sigma)
}

pub(crate) fn poles(m: &DMatrix<f64>, t: f64) -> Vec<Pole> {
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

pub(crate) fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max)
}

pub(crate) fn stable(m: &DMatrix<f64>, what: &'static str) -> Result<(), LqrError> {
    let rho = spectral_radius(m);
    if rho < 1.0 {
        Ok(())
    } else {
        Err(LqrError::Unstable(what, rho))
    }
}

pub(crate) fn to_static<const R: usize, const C: usize>(m: &DMatrix<f64>) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_fn(|i, j| m.get((i, j)).copied().unwrap_or(0.0))
}

/// Continuous translational model of one axis `[x, v, d]` with input F: `m v̇ = F + d`.
pub(crate) fn translation_model(mass: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut a = DMatrix::<f64>::zeros(3, 3);
    a[(0, 1)] = 1.0;
    a[(1, 2)] = 1.0 / mass;
    let mut b = DMatrix::<f64>::zeros(3, 1);
    b[(1, 0)] = 1.0 / mass;
    (a, b)
}

/// Continuous tilt model `[θx, θy, θ̇x, θ̇y, dx, dy]` with inputs `[τx, τy]` (Eq. 14 at
/// angular momentum `h = ωz Iz`, plus constant disturbance torques).
pub(crate) fn tilt_model(ix: f64, iy: f64, h: f64) -> (DMatrix<f64>, DMatrix<f64>) {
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
pub(crate) fn kalman(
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
