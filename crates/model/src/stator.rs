//! Stator model: currents → forces and torques on the rotor (thesis section 4.3.3,
//! Eqs. 44-50 and 56), under the thesis's ideal square-wave field with synchronous
//! commutation, so that the phase coefficients hold at every rotor angle.
//!
//! - Lateral: `[Fx, Fy, τx, τy] = B·N·M·ΔI` with `M` the 4×6 matrix of Eq. 50.
//! - Axial: `Fz = 48·N·|K_Fz|·B·ΔI_P` (Eq. 48).
//! - Motoring: `τz = 48·N·K_τz·B·I_m`, `I_m` the motoring current amplitude.
//!
//! By the machine's symmetry the motoring currents and ΔI_P create no lateral force,
//! and the lateral control currents create no axial force or motoring torque; the
//! model keeps that decoupling. A plant-side [`CoefficientMismatch`] scales and
//! perturbs the lateral matrix (and scales the axial and motoring gains) so that the
//! controller's nominal model can be wrong, as a real prototype's would be.

use nalgebra::{Matrix4x6, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::ModelError;
use crate::coefficients::MachineCoefficients;
use crate::config::{CoefficientMismatch, MachineGeometry};
use crate::noise::streams;

/// Strands per unit (24 positions of Fig. 6); two units give the 48 of Eq. 48.
pub const STRANDS_PER_UNIT: f64 = 24.0;

/// Gains of the stator model, per ampere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stator {
    /// `B·N·M`: lateral `[Fx, Fy, τx, τy]` per ampere of each control current,
    /// N/A and N·m/A.
    pub lateral: Matrix4x6<f64>,
    /// Axial force per ampere of ΔI_P, N/A.
    pub axial_n_per_a: f64,
    /// Motoring torque per ampere of motoring current, N·m/A.
    pub motoring_nm_per_a: f64,
}

impl Stator {
    /// The nominal (analytic) stator of `geometry`.
    pub fn nominal(geometry: &MachineGeometry) -> Result<Self, ModelError> {
        let c = MachineCoefficients::from_geometry(geometry)?;
        Ok(Self::from_coefficients(geometry, &c))
    }

    /// The stator for given coefficients.
    pub fn from_coefficients(geometry: &MachineGeometry, c: &MachineCoefficients) -> Self {
        let bn = geometry.flux_density_t * geometry.turns;
        Stator {
            lateral: c.lateral_matrix() * bn,
            axial_n_per_a: 2.0 * STRANDS_PER_UNIT * bn * c.axial_strand(),
            motoring_nm_per_a: 2.0 * STRANDS_PER_UNIT * bn * c.motoring_strand(),
        }
    }

    /// This stator with a plant-side mismatch applied (draws are seeded).
    pub fn with_mismatch(mut self, m: &CoefficientMismatch, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(streams::MISMATCH);
        for v in self.lateral.iter_mut() {
            let u: f64 = rng.random_range(-1.0..=1.0);
            *v *= m.scale * (1.0 + m.spread * u);
        }
        self.axial_n_per_a *= m.scale;
        self.motoring_nm_per_a *= m.scale;
        self
    }

    /// Force (N) and torque (N·m) on the rotor, world frame, for the lateral control
    /// currents `di` (A), the axial imbalance `dip` (A) and the motoring current `im`
    /// (A).
    #[inline]
    pub fn wrench(&self, di: &Vector6<f64>, dip: f64, im: f64) -> (Vector3<f64>, Vector3<f64>) {
        let lat = self.lateral * di;
        (
            Vector3::new(lat[0], lat[1], self.axial_n_per_a * dip),
            Vector3::new(lat[2], lat[3], self.motoring_nm_per_a * im),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nominal() -> Stator {
        match Stator::nominal(&MachineGeometry::default()) {
            Ok(s) => s,
            Err(e) => unreachable!("{e}"),
        }
    }

    #[test]
    fn axial_gain_is_eq48() {
        let s = nominal();
        // 48 · N · |K_Fz| · B with N = 10, |K_Fz| = 0.1647, B = 0.4
        assert!((s.axial_n_per_a - 48.0 * 10.0 * 0.4 * 0.16468).abs() < 0.01);
        let (f, t) = s.wrench(&Vector6::zeros(), 1.0, 0.0);
        assert_eq!((f.x, f.y, t.x, t.y, t.z), (0.0, 0.0, 0.0, 0.0, 0.0));
        assert!(f.z > 0.0);
    }

    #[test]
    fn equal_phase_currents_give_no_lateral_wrench() {
        let (f, t) = nominal().wrench(&Vector6::from_element(3.0), 0.0, 0.0);
        assert!(f.norm() < 1e-9 && t.norm() < 1e-9, "{f} {t}");
    }

    #[test]
    fn mismatch_changes_the_plant_reproducibly() {
        let m = CoefficientMismatch {
            scale: 1.1,
            spread: 0.05,
        };
        let a = nominal().with_mismatch(&m, 3);
        let b = nominal().with_mismatch(&m, 3);
        assert_eq!(a, b);
        assert_ne!(a.lateral, nominal().lateral);
        assert!((a.axial_n_per_a / nominal().axial_n_per_a - 1.1).abs() < 1e-12);
    }
}
