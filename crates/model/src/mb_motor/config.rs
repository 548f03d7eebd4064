//! Configuration of the passive magnetic-bearing (MB) miniature motor.
//!
//! Every field states its meaning, unit, default, range and why the default was
//! chosen. The defaults (in `impl Default`) are the seed's Table 2-1 where it gives a
//! value, and documented choices where it does not (the axial distances, the pivot
//! contact, the damper plane, the actuator, the probes). World frame: Z up, gravity
//! along −Z, origin at the rotor's CM in its rest-centred position; body z is the
//! symmetry (spin) axis; axial offsets below are measured from the CM along body z,
//! positive upwards.

use maglev_validate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// Rated speed of the seed's motor, rpm (Chapter 2: "rated speed 3840 rpm"; the
/// 0.1617 N unbalance force is 1e-6 kg·m · (3840·2π/60)²).
pub const RATED_RPM: f64 = 3840.0;

/// Mass properties of the rotor (Table 2-1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbRotor {
    /// Rotor mass m, kg. Default 0.071 (Table 2-1).
    /// Range: 1e-4 to 100.
    pub mass_kg: f64,
    /// Transverse moment of inertia Ix = Iy about the CM, kg·m². Default 1.254e-5
    /// (Table 2-1).
    /// Range: 1e-9 to 1.
    pub transverse_inertia_kg_m2: f64,
    /// Polar moment of inertia Iz about the spin axis, kg·m². Default 2.092e-5
    /// (Table 2-1; Iz > Ix: a disc-like rotor, the 41 mm ferrite rotor magnet and its
    /// yoke dominate).
    /// Range: 1e-9 to 1.
    pub polar_inertia_kg_m2: f64,
}

impl Default for MbRotor {
    fn default() -> Self {
        MbRotor {
            mass_kg: 0.071,
            transverse_inertia_kg_m2: 1.254e-5,
            polar_inertia_kg_m2: 2.092e-5,
        }
    }
}

/// The two radial permanent-magnet bearings (Eqs. 23-30) and their axial force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbBearings {
    /// Radial stiffness k of **each** bearing (upper and lower identical, as the seed
    /// assumes), N/m. Default 774: Table 2-1's 1548 N/m is read as both bearings
    /// together, because 1548 N/m on 0.071 kg alone is 23.5 Hz and 1548 per bearing
    /// (3096 in total) would give 33 Hz, while the measured natural frequency is 22 Hz.
    /// Cross-coupled stiffness is ignored (the seed does).
    /// Range: 0 to 1e6.
    pub radial_stiffness_n_m: f64,
    /// Axial distance l1 of the upper bearing plane above the CM, m. Default 0.01244:
    /// the seed gives no distances; with l1 = l2 = l the non-spinning conical mode
    /// about the CM, √(2·k·l²/Ix)/2π, is 21.998 Hz (the measured 22 Hz: l = 12.441 mm
    /// exactly, rounded to 12.44 mm).
    /// Range: 1e-4 to 1.
    pub upper_offset_m: f64,
    /// Axial distance l2 of the lower bearing plane below the CM, m. Default 0.01244
    /// (symmetric with l1, see there).
    /// Range: 1e-4 to 1.
    pub lower_offset_m: f64,
    /// Lateral viscous damping c_b of **each** bearing plane, on the velocity of the
    /// rotor axis at that plane (stator-fixed, so the spin itself is not damped),
    /// N·s/m. Table 2-1 gives the MB's own damping as 0 and the system's damping ratio
    /// as 0.0655; this is that system damping (eddy currents, air, the pivot's
    /// micro-slip) lumped at the bearings. Default 0.677: with the pivot friction, the
    /// documented impulse test ([`crate::mb_motor::analysis::impulse_test`]) measures
    /// ζ = 0.06546 (bisection on that test gave 0.6774 for 0.0655). Nearly all of it
    /// is this damper: the pivot sticks after the first quarter cycle, and the rotor
    /// rocks about it with ζ ≈ c_b·Σ(l3 + a)²/(2√(K·I_P)) = 0.096·c_b.
    /// Range: 0 to 1e4.
    pub damping_n_s_m: f64,
    /// Axial preload Fa of the magnetic bearings, pulling the rotor down onto its
    /// pivot, N. Default 1.887 (Table 2-1).
    /// Range: 0 to 1e4.
    pub axial_preload_n: f64,
    /// Ratio of the destabilising axial stiffness to the total radial stiffness, 1.
    /// Default 2: Earnshaw's theorem for a passive permanent-magnet bearing (the seed,
    /// section 2.2) gives |k_axial| = 2·k_radial, with the sign that pushes the rotor
    /// further from its rest height: F_z = −Fa + ratio·(2k)·(z_cm − z_rest). The
    /// pivot contact and the preload are what keep the axial direction stable.
    /// Range: 0 to 100.
    pub axial_stiffness_ratio: f64,
    /// Radial clearance between rotor and stator, m: the run-out at which the rotor
    /// touches (the model does not include the collision; the truth reports it).
    /// Default 5e-4 (Table 2-1).
    /// Range: above 0, at most 0.1.
    pub clearance_m: f64,
}

impl Default for MbBearings {
    fn default() -> Self {
        MbBearings {
            radial_stiffness_n_m: 774.0,
            upper_offset_m: 0.01244,
            lower_offset_m: 0.01244,
            damping_n_s_m: 0.677,
            axial_preload_n: 1.887,
            axial_stiffness_ratio: 2.0,
            clearance_m: 5e-4,
        }
    }
}

/// The single pivot: the shaft bottom on the thrust plate (Eqs. 9-22).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbPivot {
    /// Axial distance l3 from the CM down to the shaft bottom, m. Default 0.018: the
    /// seed gives none; 18 mm puts the pivot 5.6 mm below the lower bearing plane
    /// (3.6 mm below its 4 mm tall magnet rings). It barely moves the frequency of
    /// the rocking about the (stuck) pivot that the impulse test measures: 22.1 to
    /// 22.4 Hz for l3 = 16 to 20 mm.
    /// Range: above lower_offset_m, at most 1.
    pub offset_m: f64,
    /// Radius r_f of the spherical fillet at the shaft bottom, m. Default 5e-4: a
    /// 1 mm ball end, typical for a miniature pivot (the seed names the fillet, Eq. 11,
    /// without a value). A tilted spinning rotor slides on it at Ω·r_f·sin θ.
    /// Range: 0 to offset_m.
    pub fillet_radius_m: f64,
    /// Penalty stiffness k_p of the contact, N/m. Default 5e6: the Hertz tangent
    /// stiffness 2·E*·a of a steel ball end of r_f = 0.5 mm on a steel plate at the
    /// static load m·g + Fa = 2.58 N is 4.7e6 (E* = 115 GPa, contact radius a = 20
    /// µm); static penetration 0.52 µm; axial mode √(k_p/m) = 8.4e3 rad/s, ω·h = 0.084
    /// at the default 100 kHz RK4 rate. [`crate::mb_motor::MbMotor::new`] rejects
    /// ω·h > 0.5.
    /// Range: above 0, at most 1e10.
    pub stiffness_n_m: f64,
    /// Penalty damping c_p of the contact, N·s/m. Default 240: ζ = c/(2√(k_p·m)) =
    /// 0.2 for the rotor on its pivot (a hard contact that still dissipates the
    /// axial rattle); decay rate c_p/m = 3.4e3 /s, ·h = 0.034.
    /// Range: 0 to 1e7.
    pub damping_n_s_m: f64,
    /// Coulomb friction coefficient μ between shaft and thrust plate, 1. Default 0.01
    /// (Table 2-1).
    /// Range: 0 to 2.
    pub friction: f64,
    /// Regularisation speed v_s of the friction law F_f = −μ·N·v_t/√(|v_t|² + v_s²),
    /// m/s: Eq. 19's unit vector v/|v| is undefined at zero slip; this law is viscous
    /// (slope μ·N/v_s) below v_s and Coulomb above. Default 1e-4: the impulse
    /// response (22 Hz, tens of µm) slides at mm/s, 40× above it, so the slip is
    /// Coulomb; the viscous slope 0.0258 N / 1e-4 m/s = 258 N·s/m on the pivot's
    /// effective lateral mass (1/m + l3²/Ix)⁻¹ = 25 g is a rate of 1e4 /s, ·h = 0.1
    /// at 100 kHz (rejected above 0.5). Static friction is not modelled: a steady
    /// tangential load F < μN makes the pivot creep at F·v_s/(μN).
    /// Range: above 0, at most 100.
    pub slip_speed_m_s: f64,
    /// Effective friction radius r_s of the contact patch for the spin friction
    /// torque T = −μ·N·r_s·s/√(s² + v_s²), s = ω_Z·r_s, m. Default 1.2e-5: the Hertz
    /// patch radius a = 20 µm at the static load times 3π/16 (uniform slip over a
    /// Hertz pressure distribution); 3e-7 N·m, negligible against the drive. 0 turns
    /// it off. (Not in the seed.)
    /// Range: 0 to 0.01.
    pub spin_friction_radius_m: f64,
}

impl Default for MbPivot {
    fn default() -> Self {
        MbPivot {
            offset_m: 0.018,
            fillet_radius_m: 5e-4,
            stiffness_n_m: 5e6,
            damping_n_s_m: 240.0,
            friction: 0.01,
            slip_speed_m_s: 1e-4,
            spin_friction_radius_m: 1.2e-5,
        }
    }
}

/// The magnetic damper: a high-permeability ring and a rubber pad on the stator
/// 0.55 mm below the rotor's ferrite magnet (the seed, section 1.6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbDamper {
    /// Whether the damper is fitted. Default false (the seed's base motor, ζ =
    /// 0.0655).
    pub enabled: bool,
    /// Axial position of the rotor-magnet plane where the damper acts, from the CM
    /// along the spin axis (negative is below), m. Default −0.004: the 41 mm rotor
    /// magnet and yoke carry most of the mass and the polar inertia, so the CM lies
    /// just above the magnet; its lower face, 0.55 mm above the ring, is taken 4 mm
    /// below the CM.
    /// Range: -1 to 1.
    pub offset_m: f64,
    /// Lateral viscous damping c_d at that plane, N·s/m. Default 3.75: with the
    /// system damping and the pivot friction, the documented impulse test measures
    /// ζ = 0.14014 (bisection on that test gave 3.748 for 0.1401).
    /// Range: 0 to 1e4.
    pub damping_n_s_m: f64,
}

impl Default for MbDamper {
    fn default() -> Self {
        MbDamper {
            enabled: false,
            offset_m: -0.004,
            damping_n_s_m: 3.75,
        }
    }
}

/// The rotor's static mass unbalance (Eqs. 31-33).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbUnbalance {
    /// Unbalance m_u·e, kg·m. Default 1e-6 (Table 2-1's 0.10e-5; 0.1617 N at 3840
    /// rpm). It lies along the body x axis; at t = 0 that is world +X.
    /// Range: 0 to 1e-2.
    pub mass_eccentricity_kg_m: f64,
    /// Axial position le of the unbalance plane from the CM, m. Default 0: the seed
    /// gives none and nothing in it places the unbalance off the CM plane, so the
    /// unbalance is static (no couple).
    /// Range: -1 to 1.
    pub axial_offset_m: f64,
}

impl Default for MbUnbalance {
    fn default() -> Self {
        MbUnbalance {
            mass_eccentricity_kg_m: 1e-6,
            axial_offset_m: 0.0,
        }
    }
}

/// The spin-speed drive (the motor's PCB windings on the rotor magnet).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbDrive {
    /// Speed reference at t = 0, rpm. Default 3840 (rated; no ramp).
    /// Range: -1e5 to 1e5.
    pub start_rpm: f64,
    /// Final speed reference, rpm. Default 3840 (rated).
    /// Range: -1e5 to 1e5.
    pub speed_rpm: f64,
    /// Ramp rate of the reference from start_rpm to speed_rpm, rpm/s; 0 = a step to
    /// speed_rpm at t = 0. Default 0.
    /// Range: 0 to 1e6.
    pub ramp_rpm_per_s: f64,
    /// Proportional gain g of T_z = clamp(g·(Ω_ref − Ω), ±T_max), N·m per rad/s.
    /// Default 1e-3: time constant Iz/g = 21 ms, a 0.33 rad/s lag on a 150 rpm/s ramp.
    /// 0 switches the drive off (torque-free spin).
    /// Range: 0 to 10.
    pub gain_nm_s: f64,
    /// Torque limit T_max, N·m. Default 2e-3: a miniature spindle motor (the seed's
    /// 0.24 W at 402 rad/s is 6e-4 N·m); a 150 rpm/s ramp needs 3.3e-4.
    /// Range: 0 to 10.
    pub torque_limit_nm: f64,
}

impl Default for MbDrive {
    fn default() -> Self {
        MbDrive {
            start_rpm: RATED_RPM,
            speed_rpm: RATED_RPM,
            ramp_rpm_per_s: 0.0,
            gain_nm_s: 1e-3,
            torque_limit_nm: 2e-3,
        }
    }
}

/// The active radial damper a controller commands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbActuator {
    /// Axial position of the plane where the commanded force [Fx, Fy] acts, from the
    /// CM along the spin axis, m. Default −0.004: the rotor-magnet plane, where the
    /// stator's PCB windings face the rotor magnet and could produce a radial force
    /// (as in a bearingless motor).
    /// Range: -1 to 1.
    pub offset_m: f64,
    /// Largest force magnitude, N: a larger command is scaled down along its
    /// direction. Default 0.5: three times the 0.1617 N unbalance force at rated
    /// speed (room for a controller that cancels it), forty times the 12 mN the
    /// velocity feedback of the analysis uses after the documented impulse.
    /// Range: 0 to 1000.
    pub force_limit_n: f64,
}

impl Default for MbActuator {
    fn default() -> Self {
        MbActuator {
            offset_m: -0.004,
            force_limit_n: 0.5,
        }
    }
}

/// The radial displacement probes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbProbes {
    /// Axial distance l_s of the upper (+l_s) and lower (−l_s) probe planes from the
    /// CM, m. Default 0.015: just outside the bearings' magnet rings (±12.44 mm ± 2
    /// mm), above the pivot (18 mm).
    /// Range: above 0, below the pivot offset.
    pub offset_m: f64,
    /// Peak amplitude of each probe's noise, m (uniform in ±amplitude at the knots).
    /// Default 5e-7: a capacitive or eddy-current probe's resolution at 10 kHz.
    /// Range: 0 to 1e-3.
    pub noise_amplitude_m: f64,
    /// Bandwidth of the noise, Hz: knots drawn at this rate, linearly interpolated
    /// ([`crate::noise::BandLimited`]). Default 10 000: one knot per sample at the
    /// default control rate, i.e. white at the samples.
    /// Range: above 0, at most the internal rate (control_rate_hz × substeps).
    pub noise_bandwidth_hz: f64,
}

impl Default for MbProbes {
    fn default() -> Self {
        MbProbes {
            offset_m: 0.015,
            noise_amplitude_m: 5e-7,
            noise_bandwidth_hz: 10_000.0,
        }
    }
}

/// A lateral force impulse: a rectangular pulse along +X at the CM.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbImpulse {
    /// Whether the pulse is applied in a run. Default false (the analysis functions
    /// switch it on).
    pub enabled: bool,
    /// Impulse J = F·duration, N·s. Default 3e-4 (the "documented impulse"): first
    /// peak 30.7 µm at the upper probe plane at rest (28.8 µm run-out at the upper
    /// bearing), a light tap well inside the 75 µm run-out target.
    /// Range: -1 to 1.
    pub impulse_n_s: f64,
    /// Pulse length, s; rounded to whole RK4 substeps (at least one), with the force
    /// scaled so that the impulse is exact. Default 1e-3 (a hammer tap, short
    /// against the 45 ms period).
    /// Range: above 0, at most 10.
    pub duration_s: f64,
    /// Start of the pulse, s; rounded to a substep. Default 0.01.
    /// Range: 0 to 1e6.
    pub at_s: f64,
}

impl Default for MbImpulse {
    fn default() -> Self {
        MbImpulse {
            enabled: false,
            impulse_n_s: 3e-4,
            duration_s: 1e-3,
            at_s: 0.01,
        }
    }
}

/// Initial state, relative to the rest-centred pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbInitial {
    /// Initial spin about the body axis, rpm. Default 3840 (rated, as the drive's
    /// default reference).
    /// Range: -1e5 to 1e5.
    pub spin_rpm: f64,
    /// CM position, m. Default `[0, 0, 0]` (centred, resting on the pivot).
    /// Range: each -1e-3 to 1e-3.
    pub position_m: [f64; 3],
    /// CM velocity, m/s. Default `[0, 0, 0]`.
    /// Range: each -10 to 10.
    pub velocity_m_s: [f64; 3],
    /// Tilt `[θx, θy]` of the spin axis, rad (convention of
    /// [`crate::rigid_body::tilt`]). Default `[0, 0]`.
    /// Range: each -0.1 to 0.1.
    pub tilt_rad: [f64; 2],
    /// Tilt rates `[ω_X, ω_Y]` added to the spin, rad/s (world). Default `[0, 0]`.
    /// Range: each -1000 to 1000.
    pub tilt_rate_rad_s: [f64; 2],
}

impl Default for MbInitial {
    fn default() -> Self {
        MbInitial {
            spin_rpm: RATED_RPM,
            position_m: [0.0; 3],
            velocity_m_s: [0.0; 3],
            tilt_rad: [0.0; 2],
            tilt_rate_rad_s: [0.0; 2],
        }
    }
}

/// Everything the MB motor model needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MbMotorConfig {
    /// Rotor mass and inertia.
    pub rotor: MbRotor,
    /// Radial magnetic bearings and their axial force.
    pub bearings: MbBearings,
    /// Pivot contact and friction.
    pub pivot: MbPivot,
    /// Magnetic damper (off by default).
    pub damper: MbDamper,
    /// Mass unbalance.
    pub unbalance: MbUnbalance,
    /// Spin drive.
    pub drive: MbDrive,
    /// Active radial damper actuator.
    pub actuator: MbActuator,
    /// Displacement probes.
    pub probes: MbProbes,
    /// Lateral force impulse (off by default).
    pub impulse: MbImpulse,
    /// Initial state.
    pub initial: MbInitial,
    /// Gravitational acceleration along −Z, m/s². Default 9.81.
    /// Range: 0 to 100.
    pub gravity_m_s2: f64,
    /// Rate of the sensor samples and actuator updates, Hz. Default 10 000 (the
    /// testbed's control rate).
    /// Range: 1 to 1e6.
    pub control_rate_hz: f64,
    /// RK4 substeps per control period, 1. Default 10 (100 kHz: the stiffest mode,
    /// the pivot contact, has ω·h = 0.084).
    /// Range: 1 to 1000.
    pub substeps: u32,
    /// Radial run-out limit, m: the largest distance of the rotor axis from the
    /// stator axis at either bearing plane that counts as within limits. Default
    /// 7.5e-5 (the seed's design target, 75 µm peak / 150 µm peak to peak).
    /// Range: above 0, at most bearings.clearance_m.
    pub runout_limit_m: f64,
}

impl Default for MbMotorConfig {
    fn default() -> Self {
        MbMotorConfig {
            rotor: MbRotor::default(),
            bearings: MbBearings::default(),
            pivot: MbPivot::default(),
            damper: MbDamper::default(),
            unbalance: MbUnbalance::default(),
            drive: MbDrive::default(),
            actuator: MbActuator::default(),
            probes: MbProbes::default(),
            impulse: MbImpulse::default(),
            initial: MbInitial::default(),
            gravity_m_s2: crate::config::GRAVITY_M_S2,
            control_rate_hz: 10_000.0,
            substeps: 10,
            runout_limit_m: 7.5e-5,
        }
    }
}

impl MbMotorConfig {
    /// Control period, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.control_rate_hz
    }

    /// RK4 step, s.
    pub fn substep_s(&self) -> f64 {
        self.period_s() / f64::from(self.substeps.max(1))
    }

    /// Internal (RK4) rate, Hz.
    pub fn internal_rate_hz(&self) -> f64 {
        self.control_rate_hz * f64::from(self.substeps)
    }

    /// The same machine set up for the seed's impulse method: at rest (no spin, the
    /// drive holding 0 rpm) with the impulse switched on. The seed measured its 22 Hz
    /// on the standing rotor; spinning, the gyroscopic coupling (Iz/Ix = 1.67) splits
    /// the rocking mode into a backward and a forward whirl (11 and 50 Hz at
    /// 3840 rpm) and a single-mode log decrement no longer applies.
    pub fn at_rest_with_impulse(&self) -> MbMotorConfig {
        let mut c = *self;
        c.initial.spin_rpm = 0.0;
        c.drive.start_rpm = 0.0;
        c.drive.speed_rpm = 0.0;
        c.drive.ramp_rpm_per_s = 0.0;
        c.impulse.enabled = true;
        c
    }
}

fn each(c: &mut Checker, name: &str, v: &[f64], lo: f64, hi: f64, unit: &str) {
    for (k, x) in v.iter().enumerate() {
        c.float(&format!("{name}[{k}]"), *x, lo, hi, unit);
    }
}

impl Validate for MbMotorConfig {
    fn validate(&self, c: &mut Checker) {
        c.float("gravity_m_s2", self.gravity_m_s2, 0.0, 100.0, " m/s²");
        c.float("control_rate_hz", self.control_rate_hz, 1.0, 1e6, " Hz");
        c.int("substeps", u64::from(self.substeps), 1, 1000, "");
        let clearance = self.bearings.clearance_m;
        c.require(
            self.runout_limit_m.is_finite()
                && self.runout_limit_m > 0.0
                && self.runout_limit_m <= clearance,
            "runout_limit_m",
            self.runout_limit_m,
            "must be above 0 and at most bearings.clearance_m",
        );
        c.table("rotor", |t| {
            let r = &self.rotor;
            t.float("mass_kg", r.mass_kg, 1e-4, 100.0, " kg");
            let ix = r.transverse_inertia_kg_m2;
            t.float("transverse_inertia_kg_m2", ix, 1e-9, 1.0, " kg·m²");
            let iz = r.polar_inertia_kg_m2;
            t.float("polar_inertia_kg_m2", iz, 1e-9, 1.0, " kg·m²");
        });
        c.table("bearings", |t| {
            let b = &self.bearings;
            t.float(
                "radial_stiffness_n_m",
                b.radial_stiffness_n_m,
                0.0,
                1e6,
                " N/m",
            );
            t.float("upper_offset_m", b.upper_offset_m, 1e-4, 1.0, " m");
            t.float("lower_offset_m", b.lower_offset_m, 1e-4, 1.0, " m");
            t.float("damping_n_s_m", b.damping_n_s_m, 0.0, 1e4, " N·s/m");
            t.float("axial_preload_n", b.axial_preload_n, 0.0, 1e4, " N");
            t.float(
                "axial_stiffness_ratio",
                b.axial_stiffness_ratio,
                0.0,
                100.0,
                "",
            );
            t.positive("clearance_m", b.clearance_m, 0.1, " m");
        });
        c.table("pivot", |t| {
            let p = &self.pivot;
            t.require(
                p.offset_m.is_finite() && p.offset_m > self.bearings.lower_offset_m && p.offset_m <= 1.0,
                "offset_m",
                p.offset_m,
                "must be above bearings.lower_offset_m (the pivot is below the lower bearing) and at most 1 m",
            );
            t.require(
                p.fillet_radius_m.is_finite()
                    && p.fillet_radius_m >= 0.0
                    && p.fillet_radius_m < p.offset_m,
                "fillet_radius_m",
                p.fillet_radius_m,
                "must be from 0 to below offset_m",
            );
            t.positive("stiffness_n_m", p.stiffness_n_m, 1e10, " N/m");
            t.float("damping_n_s_m", p.damping_n_s_m, 0.0, 1e7, " N·s/m");
            t.float("friction", p.friction, 0.0, 2.0, "");
            t.positive("slip_speed_m_s", p.slip_speed_m_s, 100.0, " m/s");
            let rs = p.spin_friction_radius_m;
            t.float("spin_friction_radius_m", rs, 0.0, 0.01, " m");
        });
        c.table("damper", |t| {
            let d = &self.damper;
            t.float("offset_m", d.offset_m, -1.0, 1.0, " m");
            t.float("damping_n_s_m", d.damping_n_s_m, 0.0, 1e4, " N·s/m");
        });
        c.table("unbalance", |t| {
            let u = &self.unbalance;
            let me = u.mass_eccentricity_kg_m;
            t.float("mass_eccentricity_kg_m", me, 0.0, 1e-2, " kg·m");
            t.float("axial_offset_m", u.axial_offset_m, -1.0, 1.0, " m");
        });
        c.table("drive", |t| {
            let d = &self.drive;
            t.float("start_rpm", d.start_rpm, -1e5, 1e5, " rpm");
            t.float("speed_rpm", d.speed_rpm, -1e5, 1e5, " rpm");
            t.float("ramp_rpm_per_s", d.ramp_rpm_per_s, 0.0, 1e6, " rpm/s");
            t.float("gain_nm_s", d.gain_nm_s, 0.0, 10.0, " N·m·s/rad");
            t.float("torque_limit_nm", d.torque_limit_nm, 0.0, 10.0, " N·m");
        });
        c.table("actuator", |t| {
            let a = &self.actuator;
            t.float("offset_m", a.offset_m, -1.0, 1.0, " m");
            t.float("force_limit_n", a.force_limit_n, 0.0, 1e3, " N");
        });
        c.table("probes", |t| {
            let p = &self.probes;
            t.require(
                p.offset_m.is_finite() && p.offset_m > 0.0 && p.offset_m < self.pivot.offset_m,
                "offset_m",
                p.offset_m,
                "must be above 0 and below pivot.offset_m",
            );
            t.float("noise_amplitude_m", p.noise_amplitude_m, 0.0, 1e-3, " m");
            let band = self.internal_rate_hz();
            t.positive(
                "noise_bandwidth_hz",
                p.noise_bandwidth_hz,
                band,
                " Hz (at most the internal rate, control_rate_hz × substeps)",
            );
        });
        c.table("impulse", |t| {
            let i = &self.impulse;
            t.float("impulse_n_s", i.impulse_n_s, -1.0, 1.0, " N·s");
            t.positive("duration_s", i.duration_s, 10.0, " s");
            t.float("at_s", i.at_s, 0.0, 1e6, " s");
        });
        c.table("initial", |t| {
            let i = &self.initial;
            t.float("spin_rpm", i.spin_rpm, -1e5, 1e5, " rpm");
            each(t, "position_m", &i.position_m, -1e-3, 1e-3, " m");
            each(t, "velocity_m_s", &i.velocity_m_s, -10.0, 10.0, " m/s");
            each(t, "tilt_rad", &i.tilt_rad, -0.1, 0.1, " rad");
            each(
                t,
                "tilt_rate_rad_s",
                &i.tilt_rate_rad_s,
                -1e3,
                1e3,
                " rad/s",
            );
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maglev_validate::check;

    #[test]
    fn defaults_are_valid_and_round_trip() {
        let cfg = MbMotorConfig::default();
        assert!(
            check(&cfg, "plant").is_empty(),
            "{:?}",
            check(&cfg, "plant")
        );
        let text = toml::to_string(&cfg).unwrap();
        let back: MbMotorConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, cfg);
        // Partial tables take the defaults; unknown keys are rejected.
        let partial: MbMotorConfig = toml::from_str("[damper]\nenabled = true\n").unwrap();
        assert!(partial.damper.enabled);
        assert_eq!(partial.bearings, MbBearings::default());
        assert!(toml::from_str::<MbMotorConfig>("[pivot]\nstifness_n_m = 1.0\n").is_err());
    }

    #[test]
    fn out_of_range_fields_are_named() {
        let mut cfg = MbMotorConfig::default();
        cfg.rotor.mass_kg = -1.0;
        // Above the lower bearing (12.44 mm), and now above the probes (15 mm) too.
        cfg.pivot.offset_m = 0.01;
        cfg.pivot.slip_speed_m_s = 0.0;
        cfg.probes.noise_bandwidth_hz = 1e9;
        cfg.runout_limit_m = 1e-3; // beyond the clearance
        cfg.substeps = 0;
        cfg.initial.tilt_rad[1] = f64::NAN;
        let v = check(&cfg, "plant");
        let keys: Vec<&str> = v.iter().map(|x| x.key.as_str()).collect();
        for k in [
            "plant.rotor.mass_kg",
            "plant.pivot.offset_m",
            "plant.probes.offset_m",
            "plant.pivot.slip_speed_m_s",
            "plant.probes.noise_bandwidth_hz",
            "plant.runout_limit_m",
            "plant.substeps",
            "plant.initial.tilt_rad[1]",
        ] {
            assert!(keys.contains(&k), "{k} not named in {keys:?}");
        }
        assert_eq!(v.len(), 8, "{keys:?}");
    }
}
