//! Touchdown (backup) bearings at the mechanical limits.
//!
//! Two radial backup bearings, fixed in the world and centred on the world z axis,
//! catch the rotor's journal at two planes `±plane_offset_m` along the rotor's spin
//! axis from the CM; an axial (thrust) bearing catches the CM at `±axial_clearance_m`.
//! Each contact is a penalty spring-damper plus regularised Coulomb friction:
//!
//! - gap at a radial plane `c = x ± l·e_z`: `g = clearance − hypot(c_x, c_y)`; axial:
//!   `g = clearance − |z|`; contact while the penetration `δ = −g > 0`;
//! - normal force `N = max(0, k·δ + c·δ̇)` (the damper never pulls), pushing back along
//!   the inward normal;
//! - friction `F_t = −μ·N·v_t / √(|v_t|² + v_s²)`: Coulomb `μ·N` against the slip
//!   velocity `v_t` above the regularisation speed `v_s`, viscous below it, so that the
//!   right-hand side stays smooth for RK4;
//! - radial slip `v_t` is the tangential part of the rotor surface velocity
//!   `v + ω × r` at the contact point `r = ±l·e_z + r_j·n` (journal radius `r_j`, `n`
//!   the outward radial normal): it includes the spin, so the friction brakes the spin
//!   and drives the whirl, and `r × F` is its torque about the CM;
//! - axial: the thrust face is an annulus of radius `r_a`; the slip is the generalised
//!   vector (lateral CM velocity, spin slip `ω_s·r_a`), and the friction `μ·N`
//!   opposes it as a whole: a lateral force and a spin-braking torque
//!   `−μ·N·r_a·(ω_s·r_a)/s` about the spin axis, `s` the regularised slip magnitude.
//!   The thrust normal and friction forces act through the CM (no tilting torque).
//!
//! When no bearing is penetrated, [`wrench`] returns `None` and the caller adds
//! nothing, so a levitated rotor's trajectory is bit-identical with and without the
//! bearings. Nothing here allocates.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::rigid_body::{BodyState, RigidBody, rotation};

/// The backup bearings.
///
/// Stability at the default RK4 step (1e-5 s, 17 kg, Ix = Iy = 1.14 kg·m²): the
/// translational mode `√(2k/m)` = 1085 rad/s (both planes in contact) and the tilting
/// mode `√(2k·l²/Ix)` = 1257 rad/s give ω·h ≈ 0.013; [`crate::Plant::new`] rejects
/// values for which ω·h exceeds 0.5.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TouchdownConfig {
    /// Whether the backup bearings are modelled; `false` lets an unsupported rotor
    /// fall freely (the old behaviour). Default true.
    pub enabled: bool,
    /// Radial clearance between journal and backup bearing at each bearing plane, m.
    /// Default 0.002 (the radial limit dmax).
    pub radial_clearance_m: f64,
    /// Distance of each radial bearing plane from the CM along the spin axis, m.
    /// Default 0.3 (2 mm / 0.3 m = the 6.7 mrad tilt limit).
    pub plane_offset_m: f64,
    /// Axial clearance of the CM, up and down along z, m. Default 0.002 (the axial
    /// limit).
    pub axial_clearance_m: f64,
    /// Contact stiffness k of every contact, N/m. Default 1e7 (17 µm static
    /// penetration under the rotor's weight, 17 kg · 9.81 m/s²).
    pub stiffness_n_m: f64,
    /// Contact damping c of every contact, N·s/m. Default 5200 (damping ratio
    /// c / (2√(k·m)) = 0.2 for the 17 kg rotor on one contact; restitution ≈ 0.5).
    pub damping_n_s_m: f64,
    /// Coulomb friction coefficient μ of every contact, 1. Default 0.03 (a
    /// solid-lubricated touchdown sleeve). A rotor spinning on the radial bearings goes
    /// into dry-friction backward whirl after a time that shrinks with μ (at 1000 rpm
    /// ≈ 10 s at 0.03, < 1 s at 0.1; see the plant tests).
    pub friction: f64,
    /// Regularisation speed v_s of the friction law, m/s: below it the friction is
    /// viscous (μ·N·v/v_s). Default 0.01 (well below the 5.2 m/s journal surface
    /// speed at 1000 rpm; friction slope μ·N/v_s stays far below the RK4 limit).
    pub slip_speed_m_s: f64,
    /// Radius r_j of the rotor's journal in the radial backup bearings, m. Default
    /// 0.05 (a shaft journal of 100 mm diameter).
    pub journal_radius_m: f64,
    /// Effective friction radius r_a of the axial (thrust) contact annulus, m.
    /// Default 0.05 (the thrust face on the same 100 mm journal).
    pub thrust_radius_m: f64,
}

impl Default for TouchdownConfig {
    fn default() -> Self {
        TouchdownConfig {
            enabled: true,
            radial_clearance_m: 0.002,
            plane_offset_m: 0.3,
            axial_clearance_m: 0.002,
            stiffness_n_m: 1e7,
            damping_n_s_m: 5200.0,
            friction: 0.03,
            slip_speed_m_s: 0.01,
            journal_radius_m: 0.05,
            thrust_radius_m: 0.05,
        }
    }
}

impl TouchdownConfig {
    /// Why these values cannot be integrated with step `h` (s) for `body`, if so:
    /// non-positive or non-finite geometry, negative coefficients, or a contact mode
    /// (translation `√(2k/m)`, tilting `√(2k·l²/I)`, damping rate `2c/m`) faster than
    /// 0.5/h. `None` when disabled.
    pub fn check(&self, body: &RigidBody, h: f64) -> Option<&'static str> {
        if !self.enabled {
            return None;
        }
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let non_neg = |v: f64| v.is_finite() && v >= 0.0;
        if ![
            self.radial_clearance_m,
            self.plane_offset_m,
            self.axial_clearance_m,
            self.stiffness_n_m,
            self.slip_speed_m_s,
        ]
        .into_iter()
        .all(pos)
            || ![
                self.damping_n_s_m,
                self.friction,
                self.journal_radius_m,
                self.thrust_radius_m,
            ]
            .into_iter()
            .all(non_neg)
        {
            return Some(
                "touchdown clearances, plane offset, stiffness and slip speed must be > 0, damping, friction and radii ≥ 0",
            );
        }
        let i = body.inertia();
        let l2 = self.plane_offset_m * self.plane_offset_m;
        // The lightest effective mass the contact springs act on: the rotor for
        // translation, I/l² for tilting.
        let m_eff = body.mass().min(i.x.min(i.y) / l2);
        let omega = (2.0 * self.stiffness_n_m / m_eff).sqrt();
        let rate = 2.0 * self.damping_n_s_m / m_eff;
        if omega.max(rate) * h > 0.5 {
            return Some(
                "touchdown stiffness or damping too high for the RK4 step: √(2k/m_eff)·h and 2c/m_eff·h must be ≤ 0.5 (m_eff = min(m, I/l²))",
            );
        }
        None
    }
}

/// Contact statistics of the backup bearings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ContactStats {
    /// Whether a bearing was penetrated at the end of the last tick.
    pub in_contact: bool,
    /// Touchdowns: ticks that ended in contact after a tick that ended free.
    pub contacts: u64,
    /// Ticks that ended in contact.
    pub contact_ticks: u64,
}

/// Remaining clearance `[upper plane, lower plane, axial]` of state `s`, m; negative
/// is penetration. Independent of [`TouchdownConfig::enabled`].
#[inline]
pub fn gaps(cfg: &TouchdownConfig, s: &BodyState) -> [f64; 3] {
    let ez = rotation(&s.q).column(2).into_owned();
    let up = s.x + ez * cfg.plane_offset_m;
    let lo = s.x - ez * cfg.plane_offset_m;
    [
        cfg.radial_clearance_m - up.x.hypot(up.y),
        cfg.radial_clearance_m - lo.x.hypot(lo.y),
        cfg.axial_clearance_m - s.x.z.abs(),
    ]
}

/// Regularised Coulomb factor: `μ·N / √(|slip|² + v_s²)`, to be multiplied by the
/// slip vector (negated).
#[inline]
fn friction_factor(cfg: &TouchdownConfig, normal: f64, slip2: f64) -> f64 {
    cfg.friction * normal / (slip2 + cfg.slip_speed_m_s * cfg.slip_speed_m_s).sqrt()
}

/// The contact force (N) and torque about the CM (N·m), world frame, that the backup
/// bearings exert on the rotor in state `s`; `None` when no bearing is penetrated (or
/// the bearings are disabled), in which case the caller must add nothing.
#[inline]
pub fn wrench(
    cfg: &TouchdownConfig,
    body: &RigidBody,
    s: &BodyState,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    if !cfg.enabled {
        return None;
    }
    let ez = rotation(&s.q).column(2).into_owned();
    let arm_up = ez * cfg.plane_offset_m;
    let planes = [arm_up, -arm_up];
    // Squared radii first: the common no-contact case costs no square root.
    let mut radial = [0.0; 2];
    for (arm, r2) in planes.iter().zip(&mut radial) {
        let c = s.x + arm;
        *r2 = c.x * c.x + c.y * c.y;
    }
    let c2 = cfg.radial_clearance_m * cfg.radial_clearance_m;
    let pen_axial = s.x.z.abs() - cfg.axial_clearance_m;
    if !(radial[0] > c2 || radial[1] > c2 || pen_axial > 0.0) {
        return None;
    }
    let mut pen = [0.0; 2];
    for (r, p) in radial.iter_mut().zip(&mut pen) {
        *r = r.sqrt();
        *p = *r - cfg.radial_clearance_m;
    }
    let v = s.p / body.mass();
    let w = body.angular_velocity(s);
    let (k, c) = (cfg.stiffness_n_m, cfg.damping_n_s_m);
    let mut force = Vector3::zeros();
    let mut torque = Vector3::zeros();
    for i in 0..2 {
        if pen[i] <= 0.0 {
            continue;
        }
        let arm = planes[i];
        let centre = s.x + arm;
        // Outward radial normal at the plane (r > clearance > 0 here).
        let n = Vector3::new(centre.x / radial[i], centre.y / radial[i], 0.0);
        let r_cp = arm + n * cfg.journal_radius_m;
        let v_cp = v + w.cross(&r_cp);
        let vn = v_cp.dot(&n);
        let normal = (k * pen[i] + c * vn).max(0.0);
        if normal > 0.0 {
            let v_t = v_cp - n * vn;
            let f = -n * normal - v_t * friction_factor(cfg, normal, v_t.norm_squared());
            force += f;
            torque += r_cp.cross(&f);
        }
    }
    if pen_axial > 0.0 {
        let sign = s.x.z.signum();
        let normal = (k * pen_axial + c * v.z * sign).max(0.0);
        if normal > 0.0 {
            let slip_spin = w.dot(&ez) * cfg.thrust_radius_m;
            let (vx, vy) = (v.x, v.y);
            let g = friction_factor(cfg, normal, vx * vx + vy * vy + slip_spin * slip_spin);
            force += Vector3::new(-g * vx, -g * vy, -sign * normal);
            torque -= ez * (g * slip_spin * cfg.thrust_radius_m);
        }
    }
    Some((force, torque))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Quaternion;

    fn body() -> RigidBody {
        RigidBody::new(17.0, [1.14, 1.14, 1.57])
    }

    fn at(x: [f64; 3], v: [f64; 3], spin: f64) -> BodyState {
        let b = body();
        let q = Quaternion::identity();
        BodyState {
            x: Vector3::from(x),
            q,
            p: Vector3::from(v) * 17.0,
            l: b.momentum_for(&q, &Vector3::new(0.0, 0.0, spin)),
        }
    }

    #[test]
    fn defaults_are_stable_and_bad_values_rejected() {
        let cfg = TouchdownConfig::default();
        assert_eq!(cfg.check(&body(), 1e-5), None);
        // Even at one substep per 10 kHz period.
        assert_eq!(cfg.check(&body(), 1e-4), None);
        let stiff = TouchdownConfig {
            stiffness_n_m: 1e11,
            ..cfg
        };
        assert!(stiff.check(&body(), 1e-5).is_some());
        let bad = TouchdownConfig {
            slip_speed_m_s: 0.0,
            ..cfg
        };
        assert!(bad.check(&body(), 1e-5).is_some());
        let off = TouchdownConfig {
            enabled: false,
            ..bad
        };
        assert_eq!(off.check(&body(), 1e-5), None);
    }

    #[test]
    fn no_wrench_inside_the_clearance() {
        let cfg = TouchdownConfig::default();
        let s = at([1.9e-3, 0.0, -1.9e-3], [1.0, 0.0, -1.0], 100.0);
        assert!(wrench(&cfg, &body(), &s).is_none());
        let g = gaps(&cfg, &s);
        assert!(g.iter().all(|v| *v > 0.0), "{g:?}");
    }

    #[test]
    fn axial_contact_pushes_back_and_brakes_the_spin() {
        let cfg = TouchdownConfig::default();
        let s = at([0.0, 0.0, -2.01e-3], [0.0, 0.0, 0.0], 100.0);
        let Some((f, t)) = wrench(&cfg, &body(), &s) else {
            unreachable!("penetrating")
        };
        assert!((f.z - 1e7 * 1e-5).abs() < 1e-6, "{f}");
        assert_eq!((f.x, f.y), (0.0, 0.0));
        // Spin-braking torque ≈ −μ·N·r_a about +z.
        assert!((t.z + cfg.friction * 100.0 * 0.05).abs() < 1e-6, "{t}");
        assert!(gaps(&cfg, &s)[2] < 0.0);
    }

    #[test]
    fn the_damper_never_pulls() {
        let cfg = TouchdownConfig::default();
        // Penetrating by 1 µm but leaving at 1 m/s: k·δ + c·δ̇ = 10 − 5200 < 0.
        let s = at([2.001e-3, 0.0, 0.0], [-1.0, 0.0, 0.0], 100.0);
        let Some((f, t)) = wrench(&cfg, &body(), &s) else {
            unreachable!("penetrating")
        };
        assert_eq!(f, Vector3::zeros());
        assert_eq!(t, Vector3::zeros());
    }

    #[test]
    fn radial_contact_pushes_inwards_with_friction_against_the_surface_speed() {
        let cfg = TouchdownConfig::default();
        // Both planes 10 µm into the bearing at +x, spinning about +z: the journal
        // surface moves towards +y at the contact point, friction pushes towards −y.
        let s = at([2.01e-3, 0.0, 0.0], [0.0, 0.0, 0.0], 100.0);
        let Some((f, t)) = wrench(&cfg, &body(), &s) else {
            unreachable!("penetrating")
        };
        let n_total = 2.0 * 1e7 * 1e-5;
        assert!((f.x + n_total).abs() < 1e-6, "{f}");
        let mu = cfg.friction;
        assert!(f.y < 0.0 && (f.y + mu * n_total).abs() < 1e-3, "{f}");
        // Spin braking: −μ·N·r_j from both planes; the tilting moments cancel.
        assert!((t.z + mu * n_total * 0.05).abs() < 1e-3, "{t}");
        assert!(t.x.abs() < 1e-9 && t.y.abs() < 1e-9, "{t}");
    }
}
