//! Unconstrained rigid body in the thesis's Eq. 11 form, integrated by classic RK4.
//!
//! State: CM position `x`, orientation quaternion `q` (body→world), linear momentum
//! `p` and angular momentum `L` about the CM, all in the world frame. The derivative
//! is `(v, ½·ω⊗q, F, τ)` with `v = p/m` and `ω = R·I⁻¹·Rᵀ·L`, which contains the full
//! gyroscopic coupling (Eq. 12) without linearisation.

use nalgebra::{Matrix3, Quaternion, Vector3};

/// The integrated state of the rotor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// CM position, m (world).
    pub x: Vector3<f64>,
    /// Orientation quaternion body→world (kept normalised after each step).
    pub q: Quaternion<f64>,
    /// Linear momentum, kg·m/s (world).
    pub p: Vector3<f64>,
    /// Angular momentum about the CM, kg·m²/s (world).
    pub l: Vector3<f64>,
}

impl BodyState {
    #[inline]
    fn add_scaled(&self, d: &BodyState, h: f64) -> BodyState {
        BodyState {
            x: self.x + d.x * h,
            q: self.q + d.q * h,
            p: self.p + d.p * h,
            l: self.l + d.l * h,
        }
    }
}

/// Mass properties and the integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBody {
    mass: f64,
    inertia: Vector3<f64>,
    inv_inertia: Vector3<f64>,
}

/// Rotation matrix of a (not necessarily unit) quaternion, normalised on the fly.
#[inline]
pub fn rotation(q: &Quaternion<f64>) -> Matrix3<f64> {
    let n2 = q.norm_squared();
    let s = 2.0 / n2;
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    Matrix3::new(
        1.0 - s * (y * y + z * z),
        s * (x * y - w * z),
        s * (x * z + w * y),
        s * (x * y + w * z),
        1.0 - s * (x * x + z * z),
        s * (y * z - w * x),
        s * (x * z - w * y),
        s * (y * z + w * x),
        1.0 - s * (x * x + y * y),
    )
}

impl RigidBody {
    /// A body of `mass` (kg) and principal inertia `inertia` (kg·m², body axes).
    pub fn new(mass: f64, inertia: [f64; 3]) -> Self {
        let i = Vector3::from(inertia);
        RigidBody {
            mass,
            inertia: i,
            inv_inertia: i.map(|v| 1.0 / v),
        }
    }

    /// Mass, kg.
    pub fn mass(&self) -> f64 {
        self.mass
    }

    /// Principal inertia, kg·m².
    pub fn inertia(&self) -> Vector3<f64> {
        self.inertia
    }

    /// World-frame angular velocity for a state, rad/s.
    #[inline]
    pub fn angular_velocity(&self, s: &BodyState) -> Vector3<f64> {
        let r = rotation(&s.q);
        r * (r.transpose() * s.l).component_mul(&self.inv_inertia)
    }

    /// Angular momentum (world) of a body at orientation `q` turning at world-frame
    /// angular velocity `omega`.
    pub fn momentum_for(&self, q: &Quaternion<f64>, omega: &Vector3<f64>) -> Vector3<f64> {
        let r = rotation(q);
        r * (r.transpose() * omega).component_mul(&self.inertia)
    }

    /// Kinetic energy (translation plus rotation), J.
    pub fn kinetic_energy(&self, s: &BodyState) -> f64 {
        let w = self.angular_velocity(s);
        0.5 * s.p.norm_squared() / self.mass + 0.5 * s.l.dot(&w)
    }

    #[inline]
    fn derivative(&self, s: &BodyState, force: Vector3<f64>, torque: Vector3<f64>) -> BodyState {
        let w = self.angular_velocity(s);
        BodyState {
            x: s.p / self.mass,
            q: Quaternion::new(0.0, w.x, w.y, w.z) * s.q * 0.5,
            p: force,
            l: torque,
        }
    }

    /// One classic RK4 step of length `h` (s) from time `t`. `load(t, state)` returns
    /// the total external force (N) and torque about the CM (N·m), both in the world
    /// frame; it is called at `t`, `t+h/2` (twice) and `t+h`, in that order.
    #[inline]
    pub fn rk4_step<F>(&self, s: &mut BodyState, t: f64, h: f64, mut load: F)
    where
        F: FnMut(f64, &BodyState) -> (Vector3<f64>, Vector3<f64>),
    {
        let (f1, t1) = load(t, s);
        let k1 = self.derivative(s, f1, t1);
        let s2 = s.add_scaled(&k1, 0.5 * h);
        let (f2, t2) = load(t + 0.5 * h, &s2);
        let k2 = self.derivative(&s2, f2, t2);
        let s3 = s.add_scaled(&k2, 0.5 * h);
        let (f3, t3) = load(t + 0.5 * h, &s3);
        let k3 = self.derivative(&s3, f3, t3);
        let s4 = s.add_scaled(&k3, h);
        let (f4, t4) = load(t + h, &s4);
        let k4 = self.derivative(&s4, f4, t4);
        let h6 = h / 6.0;
        s.x += (k1.x + (k2.x + k3.x) * 2.0 + k4.x) * h6;
        s.q += (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * h6;
        s.p += (k1.p + (k2.p + k3.p) * 2.0 + k4.p) * h6;
        s.l += (k1.l + (k2.l + k3.l) * 2.0 + k4.l) * h6;
        let n = s.q.norm();
        s.q /= n;
    }
}

/// Tilt angles `[θx, θy]` (thesis Fig. 4) of the body's symmetry axis, rad: a rotation
/// θx about +x moves the axis tip towards −y, θy about +y moves it towards +x.
#[inline]
pub fn tilt(q: &Quaternion<f64>) -> [f64; 2] {
    let r = rotation(q);
    let ez = r.column(2);
    [(-ez.y).atan2(ez.z), ez.x.atan2(ez.z)]
}

/// Quaternion of a pose tilted by `[θx, θy]` (rotation about x, then about y).
pub fn tilted(tilt: [f64; 2]) -> Quaternion<f64> {
    let (sx, cx) = (0.5 * tilt[0]).sin_cos();
    let (sy, cy) = (0.5 * tilt[1]).sin_cos();
    let qx = Quaternion::new(cx, sx, 0.0, 0.0);
    let qy = Quaternion::new(cy, 0.0, sy, 0.0);
    qy * qx
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPIN: f64 = 1000.0 * std::f64::consts::PI / 30.0;

    fn spinning(tilt_rate: f64) -> (RigidBody, BodyState) {
        let body = RigidBody::new(17.0, [1.14, 1.14, 1.57]);
        let q = Quaternion::identity();
        let omega = Vector3::new(tilt_rate, 0.0, SPIN);
        let s = BodyState {
            x: Vector3::zeros(),
            q,
            p: Vector3::new(0.01, -0.02, 0.0),
            l: body.momentum_for(&q, &omega),
        };
        (body, s)
    }

    /// Torque-free spin for 10 s at 100 kHz: energy and angular momentum are conserved.
    #[test]
    fn torque_free_rotor_conserves_energy_and_momentum() {
        let (body, mut s) = spinning(0.5);
        let e0 = body.kinetic_energy(&s);
        let l0 = s.l;
        let h = 1e-5;
        for k in 0..1_000_000u32 {
            body.rk4_step(&mut s, f64::from(k) * h, h, |_, _| {
                (Vector3::zeros(), Vector3::zeros())
            });
        }
        let drift = (body.kinetic_energy(&s) - e0).abs() / e0;
        eprintln!("torque-free 10 s at 100 kHz: relative energy drift {drift:e}");
        assert!(drift < 1e-9, "relative energy drift {drift:e} over 10 s");
        // No torque: L is integrated exactly (its derivative is zero).
        assert_eq!(s.l, l0);
        // The body really moved: the symmetry axis wobbles around L.
        assert!(tilt(&s.q)[0].abs() > 0.0 || tilt(&s.q)[1].abs() > 0.0);
    }

    /// The same check on an asymmetric body (Ix ≠ Iy), where the body-frame momentum
    /// really moves, so the energy is a sensitive test of the integrator.
    #[test]
    fn torque_free_asymmetric_body_conserves_energy() {
        let body = RigidBody::new(17.0, [1.0, 1.14, 1.57]);
        let q = Quaternion::identity();
        let omega = Vector3::new(3.0, -2.0, SPIN);
        let mut s = BodyState {
            x: Vector3::zeros(),
            q,
            p: Vector3::zeros(),
            l: body.momentum_for(&q, &omega),
        };
        let e0 = body.kinetic_energy(&s);
        let h = 1e-5;
        for k in 0..1_000_000u32 {
            body.rk4_step(&mut s, f64::from(k) * h, h, |_, _| {
                (Vector3::zeros(), Vector3::zeros())
            });
        }
        let drift = (body.kinetic_energy(&s) - e0).abs() / e0;
        eprintln!("asymmetric body, 10 s at 100 kHz: relative energy drift {drift:e}");
        assert!(drift < 1e-9, "relative energy drift {drift:e}");
        let w = body.angular_velocity(&s);
        assert!(
            (w - omega).norm() > 1e-3,
            "the body-frame motion must be non-trivial"
        );
    }

    /// A symmetric top nudged off its spin axis nutates: its symmetry axis circles the
    /// fixed angular momentum at Ω = |L|/Ix (space-frame rate of the free top).
    #[test]
    fn free_tilt_nutates_at_theoretical_frequency() {
        let (body, mut s) = spinning(0.05);
        let omega_theory = s.l.norm() / 1.14;
        let h = 1e-5;
        let mut crossings = Vec::new();
        // θy of the axis oscillates around the small tilt of L; detect upward zero
        // crossings of θy minus its mean (L's tilt about y is zero here: L ∝ (ωx·Ix, 0, ·)).
        let l_tilt = tilt_of_vector(&s.l);
        let mut prev = tilt(&s.q)[0] - l_tilt[0];
        for k in 0..200_000u32 {
            let t = f64::from(k) * h;
            body.rk4_step(&mut s, t, h, |_, _| (Vector3::zeros(), Vector3::zeros()));
            let cur = tilt(&s.q)[0] - l_tilt[0];
            if prev < 0.0 && cur >= 0.0 {
                // linear interpolation of the crossing time
                crossings.push(t + h * (-prev / (cur - prev)));
            }
            prev = cur;
        }
        assert!(crossings.len() > 10, "{} crossings", crossings.len());
        let n = crossings.len() - 1;
        let period = (crossings[n] - crossings[0]) / n as f64;
        let omega_measured = 2.0 * std::f64::consts::PI / period;
        let rel = (omega_measured - omega_theory).abs() / omega_theory;
        eprintln!("nutation {omega_measured} rad/s, theory {omega_theory} rad/s, rel {rel:e}");
        assert!(
            rel < 1e-4,
            "nutation {omega_measured} rad/s vs theory {omega_theory} rad/s ({rel:e})"
        );
    }

    fn tilt_of_vector(v: &Vector3<f64>) -> [f64; 2] {
        [(-v.y).atan2(v.z), v.x.atan2(v.z)]
    }

    #[test]
    fn tilt_convention_matches_thesis() {
        let q = tilted([0.01, 0.0]);
        let r = rotation(&q);
        assert!(r[(1, 2)] < 0.0, "θx>0 moves the axis tip to −y");
        let t = tilt(&tilted([0.003, -0.002]));
        assert!(
            (t[0] - 0.003).abs() < 1e-8 && (t[1] + 0.002).abs() < 1e-8,
            "{t:?}"
        );
    }
}
