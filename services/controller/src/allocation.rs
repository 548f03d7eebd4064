//! Current allocation: the lateral force/torque demand `[Fx, Fy, τx, τy]` to the six
//! control currents, by solving the under-determined Eq. 50 (4 equations, 6 unknowns).
//!
//! Both methods reduce to one fixed 6×4 matrix computed once at start-up, so a control
//! step is a single stack-allocated matrix-vector product.

use nalgebra::{Matrix4, Matrix4x6, Matrix6x4, Vector4, Vector6};
use serde::{Deserialize, Serialize};

use crate::ControllerError;

/// How Eq. 50 is solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AllocationMethod {
    /// Moore-Penrose pseudo-inverse: the minimum-norm currents, i.e. the least
    /// resistive loss Σ ΔI² (MATLAB `pinv(A)*b`).
    #[default]
    PseudoInverse,
    /// A basic solution with as many zero currents as possible: four currents chosen
    /// by QR with column pivoting, the other two zero (what MATLAB's `A\b` returns).
    Basic,
}

/// A precomputed allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocator {
    method: AllocationMethod,
    map: Matrix6x4<f64>,
    active: [bool; 6],
}

impl Allocator {
    /// The allocation for the lateral matrix `a` (rows Fx, Fy, τx, τy; per ampere).
    pub fn new(a: &Matrix4x6<f64>, method: AllocationMethod) -> Result<Self, ControllerError> {
        match method {
            AllocationMethod::PseudoInverse => {
                let aat: Matrix4<f64> = a * a.transpose();
                let inv = aat.try_inverse().ok_or(ControllerError::RankDeficient)?;
                Ok(Allocator {
                    method,
                    map: a.transpose() * inv,
                    active: [true; 6],
                })
            }
            AllocationMethod::Basic => {
                let cols = pivot_columns(a);
                let mut sub = Matrix4::zeros();
                for (j, &c) in cols.iter().enumerate() {
                    sub.set_column(j, &a.column(c));
                }
                let inv = sub.try_inverse().ok_or(ControllerError::RankDeficient)?;
                let mut map = Matrix6x4::zeros();
                let mut active = [false; 6];
                for (j, &c) in cols.iter().enumerate() {
                    map.set_row(c, &inv.row(j));
                    active[c] = true;
                }
                Ok(Allocator {
                    method,
                    map,
                    active,
                })
            }
        }
    }

    /// The method in use.
    pub fn method(&self) -> AllocationMethod {
        self.method
    }

    /// Which of the six currents the method may use.
    pub fn active(&self) -> [bool; 6] {
        self.active
    }

    /// The 6×4 map from demand to currents.
    pub fn matrix(&self) -> &Matrix6x4<f64> {
        &self.map
    }

    /// Currents (A) for a demand `[Fx, Fy, τx, τy]` (N, N·m).
    #[inline]
    pub fn currents(&self, demand: &Vector4<f64>) -> Vector6<f64> {
        self.map * demand
    }
}

/// Indices of 4 columns chosen by Householder-free QR with column pivoting
/// (modified Gram-Schmidt): at each stage the column with the largest remaining norm.
fn pivot_columns(a: &Matrix4x6<f64>) -> [usize; 4] {
    let mut work = *a;
    let mut chosen = [usize::MAX; 4];
    for stage in 0..4 {
        let mut best = 0;
        let mut best_norm = -1.0;
        for c in 0..6 {
            if chosen[..stage].contains(&c) {
                continue;
            }
            let n = work.column(c).norm_squared();
            if n > best_norm {
                best_norm = n;
                best = c;
            }
        }
        chosen[stage] = best;
        let q = work.column(best) / best_norm.sqrt().max(f64::MIN_POSITIVE);
        for c in 0..6 {
            let proj = q.dot(&work.column(c));
            let mut col = work.column_mut(c);
            col -= q * proj;
        }
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;
    use maglev_model::Stator;
    use maglev_model::config::MachineGeometry;

    fn a() -> Matrix4x6<f64> {
        match Stator::nominal(&MachineGeometry::default()) {
            Ok(s) => s.lateral,
            Err(e) => unreachable!("{e}"),
        }
    }

    fn alloc(m: AllocationMethod) -> Allocator {
        match Allocator::new(&a(), m) {
            Ok(x) => x,
            Err(e) => unreachable!("{e}"),
        }
    }

    #[test]
    fn both_methods_meet_the_demand() {
        let b = Vector4::new(80.0, -40.0, 30.0, 12.0);
        for m in [AllocationMethod::PseudoInverse, AllocationMethod::Basic] {
            let i = alloc(m).currents(&b);
            let r = a() * i - b;
            assert!(r.norm() < 1e-9, "{m:?} residual {r}");
        }
    }

    #[test]
    fn basic_is_sparse_and_pinv_has_lower_norm() {
        let basic = alloc(AllocationMethod::Basic);
        assert_eq!(basic.active().iter().filter(|x| **x).count(), 4);
        let pinv = alloc(AllocationMethod::PseudoInverse);
        for k in 0..50 {
            let t = f64::from(k);
            let b = Vector4::new(t.sin() * 80.0, t.cos() * 60.0, (2.0 * t).sin() * 40.0, 10.0);
            let ib = basic.currents(&b);
            assert_eq!(ib.iter().filter(|v| **v == 0.0).count(), 2);
            assert!(pinv.currents(&b).norm_squared() < ib.norm_squared());
        }
    }
}
