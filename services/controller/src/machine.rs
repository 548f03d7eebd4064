//! The machine as a controller sees it: the pose from the five sensors (thesis Eqs.
//! 21-22), and the way from a wrench demand `[Fx, Fy, Fz, τx, τy]` to the currents of
//! an [`ActuatorCommand`](maglev_types::ActuatorCommand): the lateral allocation of
//! Eq. 50 (pseudo-inverse or basic solution), the axial gain of Eq. 48 (ΔI_P) and
//! the thermal current limit. With it a user writes a wrench controller, not a
//! current one; `maglev model allocation --json` prints the same numbers for other
//! languages (the Python SDK's `Machine` reads them).
//!
//! Frames and signs: world frame, stator fixed, z up, origin at the nominal CM;
//! forces and torques act on the rotor; tilt `θx` is the rotation of the rotor axis
//! about x (its top moves to −y), `θy` about y (its top moves to +x).

use maglev_model::Stator;
use maglev_model::config::GRAVITY_M_S2;
use maglev_types::{LATERAL_CURRENTS, SensorFrame};
use nalgebra::{Vector4, Vector6};
use serde_json::{Value, json};

use crate::{AllocationMethod, Allocator, ControllerError, NominalModel};

/// Currents for one wrench, ready for an `ActuatorCommand`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Currents {
    /// Lateral control currents A_U, B_U, C_U, A_L, B_L, C_L, A.
    pub lateral_a: [f64; LATERAL_CURRENTS],
    /// Axial imbalance ΔI_P, A.
    pub axial_imbalance_a: f64,
    /// The thermal limit scaled the lateral currents down or clipped ΔI_P.
    pub limited: bool,
}

impl Currents {
    /// The command carrying these currents, with `controller_id` and the `status`
    /// bits (`CURRENT_LIMITED` added when the limit acted). The runner fills the
    /// tick and the stamps.
    pub fn command(&self, controller_id: u64, status: u32) -> maglev_types::ActuatorCommand {
        let limited = if self.limited {
            maglev_types::status::CURRENT_LIMITED
        } else {
            0
        };
        maglev_types::ActuatorCommand {
            control_currents_a: self.lateral_a,
            axial_imbalance_a: self.axial_imbalance_a,
            controller_id,
            status: status | limited,
            ..maglev_types::ActuatorCommand::default()
        }
    }
}

/// The controller's nominal view of the machine.
#[derive(Debug, Clone)]
pub struct MachineView {
    nominal: NominalModel,
    allocator: Allocator,
    lateral_per_a: nalgebra::Matrix4x6<f64>,
    axial_n_per_a: f64,
    current_limit_a: f64,
}

impl MachineView {
    /// Builds the view from the nominal model, with an allocation method and a
    /// thermal limit per control current (A; 0 = the nominal geometry's limit, 131 A
    /// for the thesis machine).
    pub fn new(
        nominal: &NominalModel,
        method: AllocationMethod,
        current_limit_a: f64,
    ) -> Result<Self, ControllerError> {
        let stator = Stator::nominal(&nominal.geometry)?;
        let allocator = Allocator::new(&stator.lateral, method)?;
        let limit = if current_limit_a > 0.0 {
            current_limit_a
        } else {
            nominal.geometry.thermal_current_limit_a()
        };
        if !(limit.is_finite() && limit > 0.0) {
            return Err(ControllerError::InvalidConfig(
                "the current limit (current_limit_a, or the nominal geometry's thermal limit) must be a positive number",
            ));
        }
        let spacing = nominal.sensors.radial_spacing_m;
        if !(spacing.is_finite() && spacing > 0.0) {
            return Err(ControllerError::InvalidConfig(
                "nominal.sensors.radial_spacing_m must be a positive number",
            ));
        }
        Ok(MachineView {
            nominal: *nominal,
            allocator,
            lateral_per_a: stator.lateral,
            axial_n_per_a: stator.axial_n_per_a,
            current_limit_a: limit,
        })
    }

    /// The nominal model.
    pub fn nominal(&self) -> &NominalModel {
        &self.nominal
    }

    /// The allocation in use.
    pub fn allocator(&self) -> &Allocator {
        &self.allocator
    }

    /// Axial force per ampere of ΔI_P, N/A (Eq. 48: 48·N·K_Fz·B).
    pub fn axial_n_per_a(&self) -> f64 {
        self.axial_n_per_a
    }

    /// Thermal limit of each control current, A.
    pub fn current_limit_a(&self) -> f64 {
        self.current_limit_a
    }

    /// Rotor weight m·g, N (the Fz that holds it up).
    pub fn weight_n(&self) -> f64 {
        self.nominal.rotor.mass_kg * GRAVITY_M_S2
    }

    /// Pose `[x, y, z, θx, θy]` (m, rad) from the five sensor readings (Eqs. 21-22).
    #[inline]
    pub fn pose(&self, f: &SensorFrame) -> [f64; 5] {
        let s = &self.nominal.sensors;
        [
            0.5 * (f.upper_x_m + f.lower_x_m),
            0.5 * (f.upper_y_m + f.lower_y_m),
            f.axial_z_m + s.axial_offset_m,
            (f.lower_y_m - f.upper_y_m) / s.radial_spacing_m,
            (f.upper_x_m - f.lower_x_m) / s.radial_spacing_m,
        ]
    }

    /// Currents for the wrench `[Fx, Fy, Fz, τx, τy]` (N, N·m; Fz includes the weight
    /// if the rotor is to be held up): lateral by the allocation, ΔI_P by the axial
    /// gain, then the thermal limit (the lateral vector scaled down as a whole, ΔI_P
    /// clipped). Allocation-free.
    #[inline]
    pub fn currents(&self, wrench: &[f64; 5]) -> Currents {
        let demand = Vector4::new(wrench[0], wrench[1], wrench[3], wrench[4]);
        let mut di: Vector6<f64> = self.allocator.currents(&demand);
        let mut dip = wrench[2] / self.axial_n_per_a;
        let mut limited = false;
        let peak = di.amax();
        if peak > self.current_limit_a {
            di *= self.current_limit_a / peak;
            limited = true;
        }
        if dip.abs() > self.current_limit_a {
            dip = dip.clamp(-self.current_limit_a, self.current_limit_a);
            limited = true;
        }
        Currents {
            lateral_a: di.into(),
            axial_imbalance_a: dip,
            limited,
        }
    }

    /// The wrench `[Fx, Fy, Fz, τx, τy]` (N, N·m) the nominal machine makes of
    /// `cmd`'s currents: Eq. 50 forward for the lateral ones, the axial gain for
    /// ΔI_P (what [`MachineView::currents`] inverts; a current in the null space
    /// of the lateral matrix makes no wrench). Allocation-free.
    #[inline]
    pub fn wrench(&self, cmd: &maglev_types::ActuatorCommand) -> [f64; 5] {
        let lateral = self.lateral_per_a * Vector6::from(cmd.control_currents_a);
        [
            lateral[0],
            lateral[1],
            cmd.axial_imbalance_a * self.axial_n_per_a,
            lateral[2],
            lateral[3],
        ]
    }

    /// Everything a controller in another language needs, as JSON (what `maglev
    /// model allocation --json` prints).
    pub fn to_json(&self) -> Value {
        let map = self.allocator.matrix();
        let rows = |m: &dyn Fn(usize, usize) -> f64, r: usize, c: usize| -> Vec<Vec<f64>> {
            (0..r).map(|i| (0..c).map(|j| m(i, j)).collect()).collect()
        };
        let s = &self.nominal.sensors;
        let r = &self.nominal.rotor;
        json!({
            "allocation": {
                "method": match self.allocator.method() {
                    AllocationMethod::PseudoInverse => "pseudo-inverse",
                    AllocationMethod::Basic => "basic",
                },
                "demand": ["Fx_n", "Fy_n", "tau_x_nm", "tau_y_nm"],
                "currents": maglev_types::CURRENT_NAMES,
                "matrix_a_per_demand": rows(&|i, j| map[(i, j)], 6, 4),
                "active": self.allocator.active(),
                "note": "lateral currents = matrix (6x4) * [Fx, Fy, tau_x, tau_y]",
            },
            "lateral_wrench_per_ampere": {
                "rows": ["Fx_n", "Fy_n", "tau_x_nm", "tau_y_nm"],
                "matrix": rows(&|i, j| self.lateral_per_a[(i, j)], 4, 6),
                "note": "[Fx, Fy, tau_x, tau_y] = matrix (4x6) * lateral currents (Eq. 50)",
            },
            "axial_n_per_a": self.axial_n_per_a,
            "current_limit_a": self.current_limit_a,
            "limit_rule": "if max |lateral| > limit, scale all six by limit / max; clip delta_I_P to +-limit",
            "sensors": {
                "radial_spacing_m": s.radial_spacing_m,
                "axial_offset_m": s.axial_offset_m,
                "pose": [
                    "x = (upper_x_m + lower_x_m) / 2",
                    "y = (upper_y_m + lower_y_m) / 2",
                    "z = axial_z_m + axial_offset_m",
                    "theta_x = (lower_y_m - upper_y_m) / radial_spacing_m",
                    "theta_y = (upper_x_m - lower_x_m) / radial_spacing_m",
                ],
            },
            "rotor": {
                "mass_kg": r.mass_kg,
                "inertia_kg_m2": r.inertia_kg_m2,
                "gravity_m_s2": GRAVITY_M_S2,
                "weight_n": self.weight_n(),
            },
            "gyroscopic_coupling": "tau_x = Ix*theta_x'' + omega_z*Iz*theta_y', tau_y = Iy*theta_y'' - omega_z*Iz*theta_x' (Eq. 14)",
            "frames": "world frame, stator fixed, z up, origin at the nominal CM; forces and torques on the rotor",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(method: AllocationMethod) -> MachineView {
        match MachineView::new(&NominalModel::default(), method, 0.0) {
            Ok(v) => v,
            Err(e) => unreachable!("{e}"),
        }
    }

    #[test]
    fn wrench_inverts_currents() {
        for method in [AllocationMethod::PseudoInverse, AllocationMethod::Basic] {
            let v = view(method);
            let w = [12.0, -7.0, v.weight_n(), 3.0, -2.0];
            let back = v.wrench(&v.currents(&w).command(1, 0));
            for (a, b) in w.iter().zip(back) {
                assert!((a - b).abs() < 1e-9, "{w:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn a_wrench_comes_back_through_the_lateral_matrix() {
        for method in [AllocationMethod::PseudoInverse, AllocationMethod::Basic] {
            let v = view(method);
            let w = [12.0, -7.0, v.weight_n(), 3.0, -2.0];
            let c = v.currents(&w);
            assert!(!c.limited);
            let back = v.lateral_per_a * Vector6::from(c.lateral_a);
            for (got, want) in back.iter().zip([w[0], w[1], w[3], w[4]]) {
                assert!((got - want).abs() < 1e-9, "{method:?}: {got} vs {want}");
            }
            assert!((c.axial_imbalance_a * v.axial_n_per_a() - v.weight_n()).abs() < 1e-9);
        }
    }

    #[test]
    fn the_limit_keeps_the_direction() {
        let v = view(AllocationMethod::PseudoInverse);
        let small = v.currents(&[1.0, 2.0, 0.0, 0.5, 0.1]);
        let big = v.currents(&[1e6, 2e6, 0.0, 0.5e6, 0.1e6]);
        assert!(big.limited);
        let peak = big.lateral_a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!((peak - v.current_limit_a()).abs() < 1e-9);
        let ratio = big.lateral_a[0] / small.lateral_a[0];
        for (b, s) in big.lateral_a.iter().zip(small.lateral_a) {
            assert!((b / s - ratio).abs() < 1e-9 * ratio.abs());
        }
    }

    #[test]
    fn json_has_the_matrices_and_gains() {
        let j = view(AllocationMethod::PseudoInverse).to_json();
        assert_eq!(
            j["allocation"]["matrix_a_per_demand"]
                .as_array()
                .map(Vec::len),
            Some(6)
        );
        assert!(j["axial_n_per_a"].as_f64().is_some_and(|g| g > 0.0));
        assert!(
            j["current_limit_a"]
                .as_f64()
                .is_some_and(|g| (g - 131.2).abs() < 1.0)
        );
    }
}
