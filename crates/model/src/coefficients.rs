//! Force and torque coefficients of the stator strands and phases (thesis section 3.3,
//! Eqs. 25-39, and Appendix A.2, Tables 5-8), derived from the geometry by numerical
//! integration.
//!
//! A coefficient `K` gives the force (N) or torque (N·m) on the rotor per ampere of
//! strand current and per tesla of air-gap flux density: `F = K · B · I`.
//! The six entries are always in the order `K_Fx, K_Fy, K_Fz, K_τx, K_τy, K_τz`.

use serde::{Deserialize, Serialize};

use crate::ModelError;
use crate::config::MachineGeometry;

/// Number of Simpson intervals for the strand integrals (even). The integrands are
/// smooth on `[h1, h2]`; 2000 intervals put the quadrature error far below the
/// 4-digit precision of the thesis tables.
const SIMPSON_INTERVALS: usize = 2000;

/// Six coefficients, in the order `K_Fx, K_Fy, K_Fz, K_τx, K_τy, K_τz`.
///
/// Units: N·A⁻¹·T⁻¹ for the forces, N·m·A⁻¹·T⁻¹ for the torques.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Coefficients(pub [f64; 6]);

impl Coefficients {
    /// Rotates the x-y parts of the force and of the torque by `angle` (rad) about z;
    /// the z parts are rotation invariant (Eq. 53).
    pub fn rotated(self, angle: f64) -> Self {
        let (s, c) = angle.sin_cos();
        let k = self.0;
        Coefficients([
            c * k[0] - s * k[1],
            s * k[0] + c * k[1],
            k[2],
            c * k[3] - s * k[4],
            s * k[3] + c * k[4],
            k[5],
        ])
    }

    fn add_scaled(&mut self, other: Self, factor: f64) {
        for (a, b) in self.0.iter_mut().zip(other.0) {
            *a += factor * b;
        }
    }
}

/// The coefficient set of one stator unit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UnitCoefficients {
    /// One strand at the reference position (Table 5 upper, Table 7 lower).
    pub strand: Coefficients,
    /// Phase totals `[A, B, C]` (Table 6 upper, Table 8 lower), per ampere of control
    /// current ΔI and per turn: `F = B · N · K_phase · ΔI` (Eq. 56).
    pub phase: [Coefficients; 3],
}

/// Coefficients of the whole machine, both units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MachineCoefficients {
    /// Upper unit (skew `+β`, CM at `hc_upper` from its apex frame).
    pub upper: UnitCoefficients,
    /// Lower unit (skew `−β`, CM at `hc_lower`).
    pub lower: UnitCoefficients,
}

/// Stator positions (in units of π/12) of the four strands of subphase A1 (Fig. 6).
const SUBPHASE_A1_POSITIONS: [u32; 4] = [0, 5, 6, 11];
/// Offset (in units of π/12) between phases A→B and B→C.
const PHASE_OFFSET: u32 = 8;

/// Coefficients of one strand of a unit with skew `beta` (rad, signed) and CM height
/// `hc` (m), in the strand's own parametrisation (Eqs. 32-39).
fn strand_raw(g: &MachineGeometry, beta: f64, hc: f64) -> Result<Coefficients, ModelError> {
    let alpha = g.half_aperture_deg.to_radians();
    let (h1, h2) = (g.strand_start_m, g.strand_end_m);
    if !(alpha > 0.0 && alpha < std::f64::consts::FRAC_PI_2) {
        return Err(ModelError::InvalidGeometry(
            "half aperture must be in (0°, 90°)",
        ));
    }
    if !(h1 > 0.0 && h2 > h1) {
        return Err(ModelError::InvalidGeometry("need 0 < h1 < h2"));
    }
    if beta == 0.0 {
        return Err(ModelError::InvalidGeometry("skew must be non-zero"));
    }
    let (sa, ca) = alpha.sin_cos();
    let phi = beta * sa;
    // Eq. 27 (signed: C takes the sign of the skew).
    let c = h1 * h2 * phi.sin() / (h1 * h1 + h2 * h2 - 2.0 * h1 * h2 * phi.cos()).sqrt();
    let asin_c_h1 = (c / h1).asin();
    // Eq. 26: θ(h1) = 0, θ(h2) = β.
    let theta = |h: f64| (asin_c_h1 - (c / h).asin()) / sa;
    let s = |h: f64| (h * h - c * c).sqrt();

    let fx = -simpson(h1, h2, |h| {
        let t = theta(h);
        t.sin() + c * sa * t.cos() / s(h)
    }) / ca;
    let fy = simpson(h1, h2, |h| {
        let t = theta(h);
        t.cos() - c * sa * t.sin() / s(h)
    }) / ca;
    let fz = -c * ((h2 + s(h2)) / (h1 + s(h1))).ln();
    let tx = -simpson(h1, h2, |h| {
        let t = theta(h);
        (h - hc) * t.cos() + c * hc * sa * t.sin() / s(h)
    }) / ca;
    let ty = -simpson(h1, h2, |h| {
        let t = theta(h);
        (h - hc) * t.sin() - c * hc * sa * t.cos() / s(h)
    }) / ca;
    let tz = alpha.tan() * (h2 * h2 - h1 * h1) / (2.0 * ca);
    let out = Coefficients([fx, fy, fz, tx, ty, tz]);
    if out.0.iter().all(|v| v.is_finite()) {
        Ok(out)
    } else {
        Err(ModelError::InvalidGeometry(
            "strand integrals are not finite",
        ))
    }
}

/// Phase totals from one strand's coefficients (Appendix A.2): rotate to the four
/// positions of subphase 1, sum, and double (`K_A = 2·K_A1`, Eqs. 54-56). Phases B and
/// C sit 8 and 16 positions further on.
fn phases(strand: Coefficients) -> [Coefficients; 3] {
    let step = std::f64::consts::PI / 12.0;
    let mut out = [Coefficients::default(); 3];
    for (phase, total) in out.iter_mut().enumerate() {
        let offset = PHASE_OFFSET * phase as u32;
        for k in SUBPHASE_A1_POSITIONS {
            total.add_scaled(strand.rotated(f64::from(k + offset) * step), 2.0);
        }
    }
    out
}

impl MachineCoefficients {
    /// Derives every coefficient from `geometry`.
    pub fn from_geometry(geometry: &MachineGeometry) -> Result<Self, ModelError> {
        let beta = geometry.skew_deg.to_radians();
        let upper_strand = strand_raw(geometry, beta, geometry.hc_upper_m)?;
        // The lower unit is wound with the opposite skew; Table 7 measures its strand
        // from the other end, which turns the x-y parts by −β.
        let lower_strand = strand_raw(geometry, -beta, geometry.hc_lower_m)?.rotated(-beta);
        Ok(MachineCoefficients {
            upper: UnitCoefficients {
                strand: upper_strand,
                phase: phases(upper_strand),
            },
            lower: UnitCoefficients {
                strand: lower_strand,
                phase: phases(lower_strand),
            },
        })
    }

    /// The lateral allocation matrix of Eq. 50 per ampere and per `B·N`: rows
    /// `Fx, Fy, τx, τy`, columns `A_U, B_U, C_U, A_L, B_L, C_L`.
    pub fn lateral_matrix(&self) -> nalgebra::Matrix4x6<f64> {
        let mut m = nalgebra::Matrix4x6::zeros();
        let cols = self.upper.phase.iter().chain(self.lower.phase.iter());
        for (j, k) in cols.enumerate() {
            m[(0, j)] = k.0[0];
            m[(1, j)] = k.0[1];
            m[(2, j)] = k.0[3];
            m[(3, j)] = k.0[4];
        }
        m
    }

    /// Magnitude of the axial strand coefficient `|K_Fz|`, N·A⁻¹·T⁻¹ (Eq. 33).
    pub fn axial_strand(&self) -> f64 {
        self.upper.strand.0[2].abs()
    }

    /// Motoring torque strand coefficient `K_τz`, N·m·A⁻¹·T⁻¹ (Eq. 37).
    pub fn motoring_strand(&self) -> f64 {
        self.upper.strand.0[5]
    }
}

/// Composite Simpson rule on `[a, b]`.
fn simpson(a: f64, b: f64, f: impl Fn(f64) -> f64) -> f64 {
    let n = SIMPSON_INTERVALS;
    let h = (b - a) / n as f64;
    let mut sum = f(a) + f(b);
    for i in 1..n {
        let w = if i % 2 == 1 { 4.0 } else { 2.0 };
        sum += w * f(a + i as f64 * h);
    }
    sum * h / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Agreement with a printed table entry to 4 significant digits: within half a
    /// unit of the 4th significant digit, or of the last printed digit where the table
    /// prints fewer (Tables 5 and 7 print 4 decimals, so -0.0136 has 3 digits).
    fn assert_as_printed(derived: f64, printed: &str, what: &str) {
        let table: f64 = match printed.parse() {
            Ok(v) => v,
            Err(e) => unreachable!("bad literal {printed}: {e}"),
        };
        let decimals = printed.split('.').nth(1).map_or(0, str::len);
        let printed_half_ulp = 0.5 * 10f64.powi(-(decimals as i32));
        let four_digit_half_unit = 0.5 * 10f64.powf(table.abs().log10().floor() - 3.0);
        let half_ulp = printed_half_ulp.max(four_digit_half_unit);
        assert!(
            (derived - table).abs() <= half_ulp * (1.0 + 1e-9),
            "{what}: derived {derived:.7} vs table {printed}"
        );
    }

    fn derived() -> MachineCoefficients {
        match MachineCoefficients::from_geometry(&MachineGeometry::default()) {
            Ok(c) => c,
            Err(e) => unreachable!("default geometry is valid: {e}"),
        }
    }

    const NAMES: [&str; 6] = ["K_Fx", "K_Fy", "K_Fz", "K_tx", "K_ty", "K_tz"];

    #[test]
    fn table5_upper_strand() {
        let table: &[_] = &[
            "-0.2738", "0.4515", "-0.1647", "-0.0788", "-0.0136", "0.1452",
        ];
        for (i, t) in table.iter().enumerate() {
            assert_as_printed(derived().upper.strand.0[i], t, NAMES[i]);
        }
    }

    #[test]
    fn table6_upper_phases() {
        let table: &[_] = &[
            [
                "-2.1692", "-0.95374", "-1.3177", "0.014524", "-0.35864", "1.1620",
            ],
            [
                "1.9106", "-1.4017", "-1.3177", "0.30333", "0.1919", "1.1620",
            ],
            [
                "0.25862", "2.3554", "-1.3177", "-0.31786", "0.16674", "1.1620",
            ],
        ];
        let d = derived();
        for (p, row) in table.iter().enumerate() {
            for (i, t) in row.iter().enumerate() {
                assert_as_printed(d.upper.phase[p].0[i], t, NAMES[i]);
            }
        }
    }

    #[test]
    fn table7_lower_strand() {
        let table: &[_] = &["0.4999", "0.1699", "0.1647", "-0.0346", "0.0111", "0.1452"];
        for (i, t) in table.iter().enumerate() {
            assert_as_printed(derived().lower.strand.0[i], t, NAMES[i]);
        }
    }

    #[test]
    fn table8_lower_phases() {
        // K_Fy of phase A reads "23239" in the extracted text: a lost decimal point.
        // It is checked against its derivation from Table 7 ("2.3239") below, separately.
        let table: &[_] = &[
            ["-0.46293", "", "1.3177", "-0.069721", "-0.14752", "1.1620"],
            [
                "-1.7811", "-1.5629", "1.3177", "0.16262", "0.013379", "1.1620",
            ],
            [
                "2.244",
                "-0.76106",
                "1.3177",
                "-0.092894",
                "0.13414",
                "1.1620",
            ],
        ];
        let d = derived();
        for (p, row) in table.iter().enumerate() {
            for (i, t) in row.iter().enumerate() {
                if !t.is_empty() {
                    assert_as_printed(d.lower.phase[p].0[i], t, NAMES[i]);
                }
            }
        }
        assert_as_printed(
            d.lower.phase[0].0[1],
            "2.3239",
            "garbled K_Fy of lower phase A",
        );
    }

    #[test]
    fn phases_cancel_for_equal_currents() {
        // Equal control currents in all three phases give no lateral force or torque.
        let d = derived();
        for unit in [d.upper, d.lower] {
            for i in [0, 1, 3, 4] {
                let sum: f64 = unit.phase.iter().map(|k| k.0[i]).sum();
                assert!(sum.abs() < 1e-9, "component {i} sums to {sum}");
            }
        }
    }

    #[test]
    fn rejects_bad_geometry() {
        let g = MachineGeometry {
            strand_end_m: 0.4,
            ..MachineGeometry::default()
        };
        assert!(MachineCoefficients::from_geometry(&g).is_err());
    }
}
