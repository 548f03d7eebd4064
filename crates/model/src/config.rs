//! Plant configuration. Every field states its meaning, unit and default; the defaults
//! (in `impl Default`) are the thesis's values (Tables 1-4, section 4.5).

use maglev_validate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// Standard gravity, m/s².
pub const GRAVITY_M_S2: f64 = 9.81;

/// Geometry and electrical parameters of the machine (thesis Table 1, section 3.4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MachineGeometry {
    /// Half cone aperture α, degrees. Default 20.
    /// Range: 1 to 89.
    pub half_aperture_deg: f64,
    /// Skew β of the upper unit's strands, degrees; the lower unit uses −β. Default 40.
    /// Range: 1 to 89.
    pub skew_deg: f64,
    /// Strand start height h1 along the cone, m. Default 0.5.
    /// Range: 0.01 to 10.
    pub strand_start_m: f64,
    /// Strand end height h2 along the cone, m. Default 1.0.
    /// Range: above strand_start_m, at most 10.
    pub strand_end_m: f64,
    /// CM height hc in the upper unit's apex frame, m. Default 0.6.
    /// Range: 0.01 to 10.
    pub hc_upper_m: f64,
    /// CM height hc in the lower unit's apex frame, m. Default 0.7.
    /// Range: 0.01 to 10.
    pub hc_lower_m: f64,
    /// Radial air gap d (stator thickness), m. Default 0.03.
    /// Range: 1e-4 to 1.
    pub airgap_m: f64,
    /// Air-gap flux density B, T (ideal square wave). Default 0.4.
    /// Range: 0.01 to 10.
    pub flux_density_t: f64,
    /// Turns N per winding. Not given by the thesis; default 10.
    /// Range: 1 to 10 000.
    pub turns: f64,
    /// Copper fill factor of the stator cross-section, 1. Default 0.25.
    /// Range: 0.01 to 1.
    pub fill_factor: f64,
    /// Maximum continuous current density, A/mm². Default 4.
    /// Range: 0.1 to 100.
    pub current_density_a_mm2: f64,
}

impl Default for MachineGeometry {
    fn default() -> Self {
        MachineGeometry {
            half_aperture_deg: 20.0,
            skew_deg: 40.0,
            strand_start_m: 0.5,
            strand_end_m: 1.0,
            hc_upper_m: 0.6,
            hc_lower_m: 0.7,
            airgap_m: 0.03,
            flux_density_t: 0.4,
            turns: 10.0,
            fill_factor: 0.25,
            current_density_a_mm2: 4.0,
        }
    }
}

impl MachineGeometry {
    /// Cross-section of one collection of strands, mm² (Eqs. 41-43; 328 mm² for the
    /// defaults).
    pub fn strand_collection_area_mm2(&self) -> f64 {
        let r_out = self.strand_start_m * self.half_aperture_deg.to_radians().tan();
        let r_in = r_out - self.airgap_m;
        let a_stator = std::f64::consts::PI * (r_out * r_out - r_in * r_in);
        self.fill_factor * a_stator / 24.0 * 1e6
    }

    /// Thermal limit of the current in one strand (one of N turns), A: the continuous
    /// current density times the collection area, shared by N turns.
    pub fn thermal_current_limit_a(&self) -> f64 {
        self.current_density_a_mm2 * self.strand_collection_area_mm2() / self.turns
    }
}

/// Mass properties of the rotor (thesis Eq. 40).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RotorParams {
    /// Rotor mass m, kg. Default 17.
    /// Range: 0.01 to 1e6.
    pub mass_kg: f64,
    /// Principal moments of inertia `[Ix, Iy, Iz]` about the CM, kg·m²; z is the spin
    /// axis. Default `[1.14, 1.14, 1.57]`.
    /// Range: each 1e-6 to 1e6.
    pub inertia_kg_m2: [f64; 3],
}

impl Default for RotorParams {
    fn default() -> Self {
        RotorParams {
            mass_kg: 17.0,
            inertia_kg_m2: [1.14, 1.14, 1.57],
        }
    }
}

/// The sensor arrangement (thesis section 3.1.3, Eqs. 21-22).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorGeometry {
    /// Axial distance hp between the upper and lower radial sensor pairs, m; the CM is
    /// midway. Default 0.6.
    /// Range: above 0, at most 10.
    pub radial_spacing_m: f64,
    /// Distance hz of the axial sensor's target point below the CM, m. Default 0.35.
    /// Range: -10 to 10.
    pub axial_offset_m: f64,
}

impl Default for SensorGeometry {
    fn default() -> Self {
        SensorGeometry {
            radial_spacing_m: 0.6,
            axial_offset_m: 0.35,
        }
    }
}

/// Position-sensor noise (thesis section 4.5.2): two band-limited random components.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorNoise {
    /// Peak amplitude of the low-frequency component, m. Default 0 (off); the
    /// `position-noise` scenario uses 1.5e-6.
    /// Range: 0 to 1e-3.
    pub low_amplitude_m: f64,
    /// Bandwidth of the low-frequency component, Hz. Default 25.
    /// Range: above 0, at most the internal rate.
    pub low_frequency_hz: f64,
    /// Peak amplitude of the high-frequency component, m. Default 0 (off); the
    /// `position-noise` scenario uses 1.5e-6 (so the sum stays within 3 µm).
    /// Range: 0 to 1e-3.
    pub high_amplitude_m: f64,
    /// Bandwidth of the high-frequency component, Hz. Default 500.
    /// Range: above 0, at most the internal rate.
    pub high_frequency_hz: f64,
}

impl Default for SensorNoise {
    fn default() -> Self {
        SensorNoise {
            low_amplitude_m: 0.0,
            low_frequency_hz: 25.0,
            high_amplitude_m: 0.0,
            high_frequency_hz: 500.0,
        }
    }
}

/// External force and torque disturbances (thesis section 4.5.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DisturbanceConfig {
    /// Peak external force on each of x, y, z, N. Default 0 (off); the thesis uses 83
    /// (0.5 g on 17 kg).
    /// Range: 0 to 10 000.
    pub force_amplitude_n: f64,
    /// Peak external torque on each of x and y, N·m. Default 0 (off); the thesis uses
    /// 41 (83 N on a 0.5 m lever arm).
    /// Range: 0 to 10 000.
    pub torque_amplitude_nm: f64,
    /// Bandwidth of the fundamental variation, Hz. Default 2.
    /// Range: above 0, at most the internal rate.
    pub fundamental_hz: f64,
    /// Bandwidth of the fractional variation on top, Hz. Default 20.
    /// Range: above 0, at most the internal rate.
    pub variation_hz: f64,
    /// Share of the peak given to the fractional variation, 1 (0..1). Default 0.2.
    /// Range: 0 to 1.
    pub variation_fraction: f64,
}

impl Default for DisturbanceConfig {
    fn default() -> Self {
        DisturbanceConfig {
            force_amplitude_n: 0.0,
            torque_amplitude_nm: 0.0,
            fundamental_hz: 2.0,
            variation_hz: 20.0,
            variation_fraction: 0.2,
        }
    }
}

/// Noise on the currents the power electronics deliver (thesis section 4.5.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CurrentNoise {
    /// Peak noise on each control current (six lateral and ΔI_P), A. Default 0 (off);
    /// the thesis measured 0.03.
    /// Range: 0 to 1000.
    pub amplitude_a: f64,
    /// Bandwidth of the noise, Hz. Default 200.
    /// Range: above 0, at most the internal rate.
    pub frequency_hz: f64,
}

impl Default for CurrentNoise {
    fn default() -> Self {
        CurrentNoise {
            amplitude_a: 0.0,
            frequency_hz: 200.0,
        }
    }
}

/// How far the plant's real coefficients differ from the analytic ones (thesis
/// section 7.2): the controller keeps the nominal model, the plant uses this one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoefficientMismatch {
    /// Common factor on every stator coefficient, 1. Default 1 (exact model).
    /// Range: 0.01 to 100.
    pub scale: f64,
    /// Relative spread of each lateral coefficient: each entry of the Eq. 50 matrix is
    /// multiplied by `1 + spread·u`, `u` seeded uniform in [-1, 1]. Default 0.
    /// Range: 0 to 0.99.
    pub spread: f64,
}

impl Default for CoefficientMismatch {
    fn default() -> Self {
        CoefficientMismatch {
            scale: 1.0,
            spread: 0.0,
        }
    }
}

/// The motor drive that holds the rotor speed with the motoring currents.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriveConfig {
    /// Rotor speed set-point and initial speed, rpm. Default 1000.
    /// Range: -1e5 to 1e5.
    pub speed_rpm: f64,
    /// Proportional gain of the speed loop, N·m per rad/s. Default 10 (time constant
    /// Iz/gain = 0.16 s). 0 switches the drive off (torque-free spin).
    /// Range: 0 to 1e6.
    pub speed_gain_nm_s: f64,
}

impl Default for DriveConfig {
    fn default() -> Self {
        DriveConfig {
            speed_rpm: 1000.0,
            speed_gain_nm_s: 10.0,
        }
    }
}

/// Initial state offsets from the nominal centred, upright pose.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitialState {
    /// CM position, m. Default `[0, 0, 0]`.
    /// Range: each -0.01 to 0.01.
    pub position_m: [f64; 3],
    /// CM velocity, m/s. Default `[0, 0, 0]`.
    /// Range: each -10 to 10.
    pub velocity_m_s: [f64; 3],
    /// Tilt `[θx, θy]`, rad. Default `[0, 0]`.
    /// Range: each -0.1 to 0.1.
    pub tilt_rad: [f64; 2],
    /// Tilt rates `[θ̇x, θ̇y]` added to the spin, rad/s. Default `[0, 0]`.
    /// Range: each -100 to 100.
    pub tilt_rate_rad_s: [f64; 2],
}

/// Everything the plant integrator needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantConfig {
    /// Machine geometry and electrical parameters.
    pub geometry: MachineGeometry,
    /// Rotor mass and inertia.
    pub rotor: RotorParams,
    /// Gravitational acceleration along −z, m/s². Default 9.81.
    /// Range: -100 to 100.
    pub gravity_m_s2: f64,
    /// Rate of the sensor frames and command updates, Hz. Default 10 000.
    /// Range: above 0, at most 1e6.
    pub control_rate_hz: f64,
    /// RK4 substeps per control period, 1. Default 10 (100 kHz internal rate).
    /// Range: 1 to 1000.
    pub substeps: u32,
    /// Sensor arrangement.
    pub sensors: SensorGeometry,
    /// Position-sensor noise.
    pub sensor_noise: SensorNoise,
    /// External disturbances.
    pub disturbance: DisturbanceConfig,
    /// Current noise.
    pub current_noise: CurrentNoise,
    /// Plant-side coefficient mismatch.
    pub mismatch: CoefficientMismatch,
    /// Speed drive.
    pub drive: DriveConfig,
    /// Initial state.
    pub initial: InitialState,
    /// Radial limit dmax for the CM (backup-bearing clearance), m. Default 0.002.
    /// Range: above 0, at most 1.
    pub radial_limit_m: f64,
    /// Tilt limit θmax, rad. Default 0.0067.
    /// Range: above 0, at most 1.
    pub tilt_limit_rad: f64,
    /// Axial limit for the CM height, m (the thesis gives none; the same clearance as
    /// dmax is assumed). Default 0.002.
    /// Range: above 0, at most 1.
    pub axial_limit_m: f64,
    /// Thermal limit the plant enforces on every command, A: if the largest of the
    /// six lateral currents exceeds it, all six are scaled down together (their
    /// direction kept), and ΔI_P is clipped to ±limit, as the built-in PID's own limit
    /// does; the command is counted as clamped. 0 = the geometry's thermal limit
    /// (4 A/mm² × 328 mm² / N = 131 A for the defaults). Default 0.
    /// Range: 0 to 1e6.
    pub current_limit_a: f64,
    /// Touchdown (backup) bearings at the mechanical limits: clearances, contact
    /// stiffness, damping and friction. Default: enabled, 2 mm radial at ±0.3 m and
    /// 2 mm axial.
    pub touchdown: crate::touchdown::TouchdownConfig,
}

impl Default for PlantConfig {
    fn default() -> Self {
        PlantConfig {
            geometry: MachineGeometry::default(),
            rotor: RotorParams::default(),
            gravity_m_s2: GRAVITY_M_S2,
            control_rate_hz: 10_000.0,
            substeps: 10,
            sensors: SensorGeometry::default(),
            sensor_noise: SensorNoise::default(),
            disturbance: DisturbanceConfig::default(),
            current_noise: CurrentNoise::default(),
            mismatch: CoefficientMismatch::default(),
            drive: DriveConfig::default(),
            initial: InitialState::default(),
            radial_limit_m: 0.002,
            tilt_limit_rad: 0.0067,
            axial_limit_m: 0.002,
            current_limit_a: 0.0,
            touchdown: crate::touchdown::TouchdownConfig::default(),
        }
    }
}

impl PlantConfig {
    /// Control period, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.control_rate_hz
    }

    /// The thermal limit the plant enforces on commands, A (see
    /// [`PlantConfig::current_limit_a`]).
    pub fn command_current_limit_a(&self) -> f64 {
        if self.current_limit_a > 0.0 {
            self.current_limit_a
        } else {
            self.geometry.thermal_current_limit_a()
        }
    }

    /// Internal integration rate, Hz.
    pub fn internal_rate_hz(&self) -> f64 {
        self.control_rate_hz * f64::from(self.substeps)
    }
}

impl Validate for MachineGeometry {
    fn validate(&self, c: &mut Checker) {
        c.float(
            "half_aperture_deg",
            self.half_aperture_deg,
            1.0,
            89.0,
            " degrees",
        );
        c.float("skew_deg", self.skew_deg, 1.0, 89.0, " degrees");
        c.float("strand_start_m", self.strand_start_m, 0.01, 10.0, " m");
        c.require(
            self.strand_end_m.is_finite()
                && self.strand_end_m > self.strand_start_m
                && self.strand_end_m <= 10.0,
            "strand_end_m",
            self.strand_end_m,
            "must be above strand_start_m and at most 10 m",
        );
        c.float("hc_upper_m", self.hc_upper_m, 0.01, 10.0, " m");
        c.float("hc_lower_m", self.hc_lower_m, 0.01, 10.0, " m");
        c.float("airgap_m", self.airgap_m, 1e-4, 1.0, " m");
        c.float("flux_density_t", self.flux_density_t, 0.01, 10.0, " T");
        c.float("turns", self.turns, 1.0, 1e4, "");
        c.float("fill_factor", self.fill_factor, 0.01, 1.0, "");
        let j = self.current_density_a_mm2;
        c.float("current_density_a_mm2", j, 0.1, 100.0, " A/mm²");
    }
}

impl Validate for RotorParams {
    fn validate(&self, c: &mut Checker) {
        c.float("mass_kg", self.mass_kg, 0.01, 1e6, " kg");
        for (i, v) in self.inertia_kg_m2.iter().enumerate() {
            c.float(&format!("inertia_kg_m2[{i}]"), *v, 1e-6, 1e6, " kg·m²");
        }
    }
}

impl Validate for SensorGeometry {
    fn validate(&self, c: &mut Checker) {
        c.positive("radial_spacing_m", self.radial_spacing_m, 10.0, " m");
        c.float("axial_offset_m", self.axial_offset_m, -10.0, 10.0, " m");
    }
}

impl Validate for PlantConfig {
    fn validate(&self, c: &mut Checker) {
        c.positive("control_rate_hz", self.control_rate_hz, 1e6, " Hz");
        c.int("substeps", u64::from(self.substeps), 1, 1000, "");
        c.float("gravity_m_s2", self.gravity_m_s2, -100.0, 100.0, " m/s²");
        c.positive("radial_limit_m", self.radial_limit_m, 1.0, " m");
        c.positive("tilt_limit_rad", self.tilt_limit_rad, 1.0, " rad");
        c.positive("axial_limit_m", self.axial_limit_m, 1.0, " m");
        c.float(
            "current_limit_a",
            self.current_limit_a,
            0.0,
            1e6,
            " A (0 = the geometry's limit)",
        );
        c.table("rotor", |t| self.rotor.validate(t));
        c.table("touchdown", |t| {
            let d = &self.touchdown;
            t.positive("radial_clearance_m", d.radial_clearance_m, 1.0, " m");
            t.positive("plane_offset_m", d.plane_offset_m, 10.0, " m");
            t.positive("axial_clearance_m", d.axial_clearance_m, 1.0, " m");
            t.positive("stiffness_n_m", d.stiffness_n_m, 1e10, " N/m");
            t.float("damping_n_s_m", d.damping_n_s_m, 0.0, 1e7, " N·s/m");
            t.float("friction", d.friction, 0.0, 2.0, "");
            t.positive("slip_speed_m_s", d.slip_speed_m_s, 100.0, " m/s");
            t.float("journal_radius_m", d.journal_radius_m, 0.0, 10.0, " m");
            t.float("thrust_radius_m", d.thrust_radius_m, 0.0, 10.0, " m");
        });
        c.table("geometry", |t| self.geometry.validate(t));
        let band = self.internal_rate_hz();
        let band_unit = " Hz (at most the internal rate, control_rate_hz × substeps)";
        c.table("sensors", |t| self.sensors.validate(t));
        c.table("sensor_noise", |t| {
            let n = &self.sensor_noise;
            t.float("low_amplitude_m", n.low_amplitude_m, 0.0, 1e-3, " m");
            t.positive("low_frequency_hz", n.low_frequency_hz, band, band_unit);
            t.float("high_amplitude_m", n.high_amplitude_m, 0.0, 1e-3, " m");
            t.positive("high_frequency_hz", n.high_frequency_hz, band, band_unit);
        });
        c.table("disturbance", |t| {
            let d = &self.disturbance;
            t.float("force_amplitude_n", d.force_amplitude_n, 0.0, 1e4, " N");
            t.float(
                "torque_amplitude_nm",
                d.torque_amplitude_nm,
                0.0,
                1e4,
                " N·m",
            );
            t.positive("fundamental_hz", d.fundamental_hz, band, band_unit);
            t.positive("variation_hz", d.variation_hz, band, band_unit);
            t.float("variation_fraction", d.variation_fraction, 0.0, 1.0, "");
        });
        c.table("current_noise", |t| {
            let n = &self.current_noise;
            t.float("amplitude_a", n.amplitude_a, 0.0, 1e3, " A");
            t.positive("frequency_hz", n.frequency_hz, band, band_unit);
        });
        c.table("mismatch", |t| {
            t.float("scale", self.mismatch.scale, 0.01, 100.0, "");
            t.float("spread", self.mismatch.spread, 0.0, 0.99, "");
        });
        c.table("drive", |t| {
            let d = &self.drive;
            t.float("speed_rpm", d.speed_rpm, -1e5, 1e5, " rpm");
            t.float("speed_gain_nm_s", d.speed_gain_nm_s, 0.0, 1e6, " N·m·s/rad");
        });
        c.table("initial", |t| {
            let i = &self.initial;
            let each = |t: &mut Checker, name: &str, v: &[f64], bound: f64, unit: &str| {
                for (k, x) in v.iter().enumerate() {
                    t.float(&format!("{name}[{k}]"), *x, -bound, bound, unit);
                }
            };
            each(t, "position_m", &i.position_m, 0.01, " m");
            each(t, "velocity_m_s", &i.velocity_m_s, 10.0, " m/s");
            each(t, "tilt_rad", &i.tilt_rad, 0.1, " rad");
            each(t, "tilt_rate_rad_s", &i.tilt_rate_rad_s, 100.0, " rad/s");
        });
    }
}
