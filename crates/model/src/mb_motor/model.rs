//! The MB motor: rigid rotor on two radial magnetic bearings and one pivot, stepped
//! one control period at a time. Nothing here allocates after [`MbMotor::new`].

use nalgebra::{Matrix3, Quaternion, Vector3};

use super::config::MbMotorConfig;
use crate::ModelError;
use crate::noise::BandLimited;
use crate::rigid_body::{BodyState, RigidBody, rotation, tilt, tilted};

/// Stream id of the first probe's noise; probe `i` (order `[x_upper, y_upper,
/// x_lower, y_lower]`) uses `PROBE_NOISE_STREAM + i`. Fixed: part of the
/// reproducibility contract for a seed (the cone machine's streams are 100-400).
pub const PROBE_NOISE_STREAM: u64 = 500;

/// Largest `ω·h` (or decay rate × h) the model accepts for its stiffest modes.
pub const MAX_OMEGA_H: f64 = 0.5;

/// rpm → rad/s.
#[inline]
pub fn rpm_to_rad_s(rpm: f64) -> f64 {
    rpm * std::f64::consts::PI / 30.0
}

/// rad/s → rpm.
#[inline]
pub fn rad_s_to_rpm(w: f64) -> f64 {
    w * 30.0 / std::f64::consts::PI
}

/// One sample of the sensors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MbSensors {
    /// Control tick of the sample.
    pub tick: u64,
    /// Simulated time, s.
    pub time_s: f64,
    /// Radial probes `[x_upper, y_upper, x_lower, y_lower]`, m: the world X and Y of
    /// the rotor axis at the probe planes ±`probes.offset_m`, plus the seeded noise.
    pub probes_m: [f64; 4],
    /// Spin rate about the rotor axis, rad/s (noise-free, as from the motor's
    /// commutation).
    pub spin_rad_s: f64,
}

/// Ground truth at one tick. Forces are world-frame `[X, Y]` unless noted,
/// evaluated at the current state with the inputs held over the coming period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MbTruth {
    /// Control tick.
    pub tick: u64,
    /// Simulated time, s.
    pub time_s: f64,
    /// CM position, m (world; 0 = rest-centred).
    pub position_m: [f64; 3],
    /// CM velocity, m/s.
    pub velocity_m_s: [f64; 3],
    /// Orientation quaternion body→world `[w, x, y, z]`.
    pub orientation_wxyz: [f64; 4],
    /// Angular velocity, rad/s (world).
    pub angular_velocity_rad_s: [f64; 3],
    /// Tilt `[θx, θy]` of the spin axis, rad ([`crate::rigid_body::tilt`]).
    pub tilt_rad: [f64; 2],
    /// Rates of the tilt angles, rad/s.
    pub tilt_rate_rad_s: [f64; 2],
    /// Spin rate about the rotor axis, rad/s.
    pub spin_rad_s: f64,
    /// Rotor angle about its axis, rad in [0, 2π).
    pub spin_angle_rad: f64,
    /// Drive speed reference of the current period, rad/s.
    pub spin_ref_rad_s: f64,
    /// Drive torque about the rotor axis held over the current period, N·m.
    pub drive_torque_nm: f64,
    /// Rotor axis `[X, Y]` at the upper bearing plane, m.
    pub upper_bearing_m: [f64; 2],
    /// Rotor axis `[X, Y]` at the lower bearing plane, m.
    pub lower_bearing_m: [f64; 2],
    /// Run-out: the larger distance of the rotor axis from the stator axis at the
    /// two bearing planes, m.
    pub runout_m: f64,
    /// Noise-free probe readings `[x_upper, y_upper, x_lower, y_lower]`, m.
    pub probe_axis_m: [f64; 4],
    /// Pivot normal force N, N (0 when lifted off).
    pub pivot_normal_n: f64,
    /// Pivot penetration into the thrust plate, m (negative: lifted off).
    pub pivot_penetration_m: f64,
    /// Pivot friction force, N.
    pub pivot_friction_n: [f64; 2],
    /// Sliding speed of the rotor's material point at the contact, m/s.
    pub pivot_slip_m_s: f64,
    /// Spin friction torque of the contact about world Z, N·m.
    pub spin_friction_torque_nm: f64,
    /// Radial stiffness force of both bearings, N.
    pub bearing_force_n: [f64; 2],
    /// System damping force at both bearing planes, N.
    pub bearing_damping_force_n: [f64; 2],
    /// Magnetic damper force, N (0 when not fitted).
    pub damper_force_n: [f64; 2],
    /// Actuator force applied (after the limit), N.
    pub actuator_force_n: [f64; 2],
    /// Whether the last applied command was clamped to the force limit.
    pub actuator_clamped: bool,
    /// Whether the safe state (zero actuator force) is applied.
    pub safe_state: bool,
    /// Unbalance force, N.
    pub unbalance_force_n: [f64; 2],
    /// Impulse force along X now, N.
    pub impulse_force_n: f64,
    /// Kinetic energy (translation and rotation), J.
    pub kinetic_energy_j: f64,
    /// Potential energy of the conservative forces (bearing springs, gravity, axial
    /// magnetic force, contact spring), J; 0 at the rest pose less the contact's
    /// static spring energy.
    pub potential_energy_j: f64,
    /// Run-out at or beyond the radial clearance: the rotor touches the stator (the
    /// model does not include that collision).
    pub touching: bool,
    /// The pivot has lifted off the thrust plate.
    pub lifted_off: bool,
}

/// Parameters derived from the configuration (SI, signs resolved).
#[derive(Debug, Clone, Copy)]
struct Params {
    mass: f64,
    inertia: Vector3<f64>,
    weight: f64,
    k: f64,
    planes: [f64; 2],
    c_b: f64,
    preload: f64,
    k_axial: f64,
    arm_c: f64,
    r_f: f64,
    plate_z: f64,
    k_p: f64,
    c_p: f64,
    mu: f64,
    v_s: f64,
    r_s: f64,
    c_d: f64,
    z_d: f64,
    mue: f64,
    le: f64,
    z_a: f64,
    l_s: f64,
}

/// Inputs held over a substep.
#[derive(Debug, Clone, Copy, Default)]
struct Inputs {
    actuator: [f64; 2],
    drive_torque: f64,
    spin_accel: f64,
    pulse_n: f64,
}

/// Every load on the rotor in one state, and their sum.
#[derive(Debug, Clone, Copy)]
struct Loads {
    force: Vector3<f64>,
    torque: Vector3<f64>,
    bearing: Vector3<f64>,
    bearing_damping: Vector3<f64>,
    normal: f64,
    penetration: f64,
    friction: Vector3<f64>,
    slip: f64,
    spin_friction: f64,
    damper: Vector3<f64>,
    unbalance: Vector3<f64>,
}

#[inline]
fn kinematics(p: &Params, s: &BodyState) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>) {
    let r = rotation(&s.q);
    let w = r * (r.transpose() * s.l).component_div(&p.inertia);
    (r, s.p / p.mass, w)
}

/// Lateral part of a vector.
#[inline]
fn lateral(v: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, v.y, 0.0)
}

/// The loads of state `s` with inputs `u`: force (N) and torque about the CM (N·m),
/// world frame, with their parts.
#[inline]
fn loads(p: &Params, s: &BodyState, u: &Inputs) -> Loads {
    let (r, v, w) = kinematics(p, s);
    let ez: Vector3<f64> = r.column(2).into_owned();
    // Gravity, the axial preload and the Earnshaw axial stiffness through the CM, and
    // the impulse at the CM.
    let mut force = Vector3::new(u.pulse_n, 0.0, -p.weight - p.preload + p.k_axial * s.x.z);
    let mut torque = Vector3::zeros();
    // Radial bearings (Eqs. 23-30) and the system damping at their planes.
    let mut bearing = Vector3::zeros();
    let mut bearing_damping = Vector3::zeros();
    for a in p.planes {
        let arm = ez * a;
        let f_k = lateral(s.x + arm) * -p.k;
        let f_c = lateral(v + w.cross(&arm)) * -p.c_b;
        let f = f_k + f_c;
        torque += arm.cross(&f);
        bearing += f_k;
        bearing_damping += f_c;
    }
    force += bearing + bearing_damping;
    // Magnetic damper at the rotor-magnet plane.
    let damper = if p.c_d > 0.0 {
        let arm = ez * p.z_d;
        let f = lateral(v + w.cross(&arm)) * -p.c_d;
        torque += arm.cross(&f);
        force += f;
        f
    } else {
        Vector3::zeros()
    };
    // Active radial damper (zero-order hold).
    if u.actuator[0] != 0.0 || u.actuator[1] != 0.0 {
        let arm = ez * p.z_a;
        let f = Vector3::new(u.actuator[0], u.actuator[1], 0.0);
        torque += arm.cross(&f);
        force += f;
    }
    // Unbalance (Eqs. 31-33): the d'Alembert force of m_u at e along body x.
    let unbalance = if p.mue != 0.0 {
        let spin = w.dot(&ez);
        let ex: Vector3<f64> = r.column(0).into_owned();
        let ey: Vector3<f64> = r.column(1).into_owned();
        let f = (ex * (spin * spin) - ey * u.spin_accel) * p.mue;
        if p.le != 0.0 {
            torque += (ez * p.le).cross(&f);
        }
        force += f;
        f
    } else {
        Vector3::zeros()
    };
    // Drive torque about the rotor axis.
    torque += ez * u.drive_torque;
    // Pivot (Eqs. 9-22): sphere centre c = x − (l3 − r_f)·e_z, contact point
    // p = c − r_f·Z, penalty normal force and regularised Coulomb friction.
    let arm_c = ez * -p.arm_c;
    let arm_p = Vector3::new(arm_c.x, arm_c.y, arm_c.z - p.r_f);
    let penetration = p.plate_z - (s.x.z + arm_p.z);
    let mut normal = 0.0;
    let mut friction = Vector3::zeros();
    let mut slip = 0.0;
    let mut spin_friction = 0.0;
    if penetration > 0.0 {
        let vp = v + w.cross(&arm_p);
        normal = (p.k_p * penetration - p.c_p * vp.z).max(0.0);
        let slip2 = vp.x * vp.x + vp.y * vp.y;
        slip = slip2.sqrt();
        if normal > 0.0 {
            let g = p.mu * normal / (slip2 + p.v_s * p.v_s).sqrt();
            friction = Vector3::new(-g * vp.x, -g * vp.y, 0.0);
            let f3 = friction + Vector3::new(0.0, 0.0, normal);
            force += f3;
            torque += arm_p.cross(&f3);
            if p.r_s > 0.0 {
                let sl = w.z * p.r_s;
                spin_friction = -p.mu * normal * p.r_s * sl / (sl * sl + p.v_s * p.v_s).sqrt();
                torque.z += spin_friction;
            }
        }
    }
    Loads {
        force,
        torque,
        bearing,
        bearing_damping,
        normal,
        penetration,
        friction,
        slip,
        spin_friction,
        damper,
        unbalance,
    }
}

/// Potential energy of the conservative forces in state `s`, J.
fn potential(p: &Params, s: &BodyState) -> f64 {
    let ez: Vector3<f64> = rotation(&s.q).column(2).into_owned();
    let mut u = 0.0;
    for a in p.planes {
        let c = s.x + ez * a;
        u += 0.5 * p.k * (c.x * c.x + c.y * c.y);
    }
    let z = s.x.z;
    u += (p.weight + p.preload) * z - 0.5 * p.k_axial * z * z;
    let pen = p.plate_z - (z - p.arm_c * ez.z - p.r_f);
    if pen > 0.0 {
        u += 0.5 * p.k_p * pen * pen;
    }
    u
}

/// The passive magnetic-bearing miniature motor (see the [module
/// documentation](crate::mb_motor)).
#[derive(Debug, Clone)]
pub struct MbMotor {
    cfg: MbMotorConfig,
    params: Params,
    body: RigidBody,
    state: BodyState,
    tick: u64,
    period_s: f64,
    substep_s: f64,
    inputs: Inputs,
    actuator_clamped: bool,
    safe_state: bool,
    spin_ref: f64,
    start_rad_s: f64,
    final_rad_s: f64,
    ramp_rad_s2: f64,
    pulse_on: u64,
    pulse_off: u64,
    pulse_n: f64,
    noise: [BandLimited; 4],
}

impl MbMotor {
    /// The motor at tick 0 in its configured initial state (by default resting
    /// centred on its pivot, in static equilibrium), the probe noise seeded from
    /// `seed`. Rejects a configuration out of its documented ranges (the
    /// [`maglev_validate::Validate`] implementation names the fields) and one
    /// whose stiffest modes RK4 cannot integrate at the substep h: the contact's
    /// `√(k_p/m)·h`, `c_p/m·h`, the friction's viscous rate `(μ·N0/v_s)/m_lat·h` and
    /// the lateral damping rate `(2c_b + c_d)/m_lat·h` must be ≤ 0.5, with
    /// `N0 = m·g + Fa` and `m_lat = (1/m + l²/Ix)⁻¹` the effective mass at the
    /// farthest plane l.
    pub fn new(cfg: &MbMotorConfig, seed: u64) -> Result<Self, ModelError> {
        if !maglev_validate::check(cfg, "").is_empty() {
            return Err(ModelError::InvalidConfig(
                "MB motor: a configuration value is out of range (maglev_validate::check names it)",
            ));
        }
        let m = cfg.rotor.mass_kg;
        let ix = cfg.rotor.transverse_inertia_kg_m2;
        let iz = cfg.rotor.polar_inertia_kg_m2;
        let h = cfg.substep_s();
        let b = &cfg.bearings;
        let pv = &cfg.pivot;
        let weight = m * cfg.gravity_m_s2;
        let n0 = weight + b.axial_preload_n;
        let m_lat = |l: f64| 1.0 / (1.0 / m + l * l / ix);
        if (pv.stiffness_n_m / m).sqrt() * h > MAX_OMEGA_H || pv.damping_n_s_m / m * h > MAX_OMEGA_H
        {
            return Err(ModelError::InvalidConfig(
                "MB motor: pivot stiffness or damping too high for the RK4 step: √(k_p/m)·h and c_p/m·h must be ≤ 0.5",
            ));
        }
        if pv.friction * n0 / pv.slip_speed_m_s / m_lat(pv.offset_m) * h > MAX_OMEGA_H {
            return Err(ModelError::InvalidConfig(
                "MB motor: pivot friction too stiff for the RK4 step: (μ·(m·g + Fa)/v_s)/m_lat·h must be ≤ 0.5 (raise slip_speed_m_s or substeps)",
            ));
        }
        let c_d = if cfg.damper.enabled {
            cfg.damper.damping_n_s_m
        } else {
            0.0
        };
        let l_max = b
            .upper_offset_m
            .max(b.lower_offset_m)
            .max(cfg.damper.offset_m.abs());
        let k_rate = (2.0 * b.radial_stiffness_n_m / m_lat(l_max)).sqrt();
        let c_rate = (2.0 * b.damping_n_s_m + c_d) / m_lat(l_max);
        if k_rate.max(c_rate) * h > MAX_OMEGA_H {
            return Err(ModelError::InvalidConfig(
                "MB motor: bearing stiffness or damping too high for the RK4 step",
            ));
        }
        let params = Params {
            mass: m,
            inertia: Vector3::new(ix, ix, iz),
            weight,
            k: b.radial_stiffness_n_m,
            planes: [b.upper_offset_m, -b.lower_offset_m],
            c_b: b.damping_n_s_m,
            preload: b.axial_preload_n,
            k_axial: b.axial_stiffness_ratio * 2.0 * b.radial_stiffness_n_m,
            arm_c: pv.offset_m - pv.fillet_radius_m,
            r_f: pv.fillet_radius_m,
            // The plate sits where the contact's static penetration carries m·g + Fa
            // with the CM at z = 0.
            plate_z: -pv.offset_m + n0 / pv.stiffness_n_m,
            k_p: pv.stiffness_n_m,
            c_p: pv.damping_n_s_m,
            mu: pv.friction,
            v_s: pv.slip_speed_m_s,
            r_s: pv.spin_friction_radius_m,
            c_d,
            z_d: cfg.damper.offset_m,
            mue: cfg.unbalance.mass_eccentricity_kg_m,
            le: cfg.unbalance.axial_offset_m,
            z_a: cfg.actuator.offset_m,
            l_s: cfg.probes.offset_m,
        };
        let body = RigidBody::new(m, [ix, ix, iz]);
        let init = &cfg.initial;
        let q: Quaternion<f64> = tilted(init.tilt_rad);
        let ez: Vector3<f64> = rotation(&q).column(2).into_owned();
        let omega = ez * rpm_to_rad_s(init.spin_rpm)
            + Vector3::new(init.tilt_rate_rad_s[0], init.tilt_rate_rad_s[1], 0.0);
        let state = BodyState {
            x: Vector3::from(init.position_m),
            q,
            p: Vector3::from(init.velocity_m_s) * m,
            l: body.momentum_for(&q, &omega),
        };
        let imp = &cfg.impulse;
        let (pulse_on, pulse_off, pulse_n) = if imp.enabled && imp.impulse_n_s != 0.0 {
            let on = (imp.at_s / h).round() as u64;
            let n = ((imp.duration_s / h).round() as u64).max(1);
            (on, on + n, imp.impulse_n_s / (n as f64 * h))
        } else {
            (0, 0, 0.0)
        };
        let pr = &cfg.probes;
        let noise = std::array::from_fn(|i| {
            BandLimited::new(
                seed,
                PROBE_NOISE_STREAM + i as u64,
                pr.noise_amplitude_m,
                pr.noise_bandwidth_hz,
            )
        });
        let period_s = cfg.period_s();
        let mut motor = MbMotor {
            cfg: *cfg,
            params,
            body,
            state,
            tick: 0,
            period_s,
            substep_s: h,
            inputs: Inputs::default(),
            actuator_clamped: false,
            safe_state: false,
            spin_ref: 0.0,
            start_rad_s: rpm_to_rad_s(cfg.drive.start_rpm),
            final_rad_s: rpm_to_rad_s(cfg.drive.speed_rpm),
            ramp_rad_s2: rpm_to_rad_s(cfg.drive.ramp_rpm_per_s),
            pulse_on,
            pulse_off,
            pulse_n,
            noise,
        };
        motor.spin_ref = motor.spin_reference(0.0);
        Ok(motor)
    }

    /// The configuration this motor runs.
    pub fn config(&self) -> &MbMotorConfig {
        &self.cfg
    }

    /// Control periods advanced so far (the state is at `tick · period`).
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Control period, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Simulated time of the current tick, s.
    pub fn time_s(&self) -> f64 {
        self.tick as f64 * self.period_s
    }

    /// The rigid-body model.
    pub fn body(&self) -> &RigidBody {
        &self.body
    }

    /// The integrated state.
    pub fn state(&self) -> &BodyState {
        &self.state
    }

    /// The drive's speed reference at time `t`, rad/s: a ramp from `drive.start_rpm`
    /// to `drive.speed_rpm` at `drive.ramp_rpm_per_s` (a step at t = 0 when the ramp
    /// rate is 0), then constant.
    pub fn spin_reference(&self, t: f64) -> f64 {
        let (a, b) = (self.start_rad_s, self.final_rad_s);
        if self.ramp_rad_s2 <= 0.0 {
            return b;
        }
        let span = (b - a).abs();
        a + (b - a).signum() * (self.ramp_rad_s2 * t).min(span)
    }

    /// Spin rate about the rotor axis, rad/s.
    pub fn spin_rate(&self) -> f64 {
        let (r, _, w) = kinematics(&self.params, &self.state);
        w.dot(&r.column(2).into_owned())
    }

    /// Rotor axis `[X, Y]` at axial offset `a` (m, from the CM along the axis).
    #[inline]
    fn axis_at(&self, ez: &Vector3<f64>, a: f64) -> [f64; 2] {
        let c = self.state.x + ez * a;
        [c.x, c.y]
    }

    /// Run-out now: the larger distance of the rotor axis from the stator axis at
    /// the two bearing planes, m.
    pub fn runout_m(&self) -> f64 {
        let ez: Vector3<f64> = rotation(&self.state.q).column(2).into_owned();
        self.params
            .planes
            .iter()
            .map(|a| {
                let c = self.axis_at(&ez, *a);
                c[0].hypot(c[1])
            })
            .fold(0.0, f64::max)
    }

    /// Whether the run-out has reached the radial clearance (rotor on the stator).
    pub fn touching(&self) -> bool {
        let r = self.runout_m();
        r.is_nan() || r >= self.cfg.bearings.clearance_m
    }

    /// Samples the probes and the spin rate at the current tick (noise included).
    pub fn sense(&mut self) -> MbSensors {
        let t = self.time_s();
        let ez: Vector3<f64> = rotation(&self.state.q).column(2).into_owned();
        let up = self.axis_at(&ez, self.params.l_s);
        let lo = self.axis_at(&ez, -self.params.l_s);
        let raw = [up[0], up[1], lo[0], lo[1]];
        let mut probes_m = [0.0; 4];
        for ((out, src), r) in probes_m.iter_mut().zip(self.noise.iter_mut()).zip(raw) {
            *out = r + src.value(t);
        }
        MbSensors {
            tick: self.tick,
            time_s: t,
            probes_m,
            spin_rad_s: self.spin_rate(),
        }
    }

    /// Holds the active damper force `[Fx, Fy]` (N, world X/Y, at the actuator
    /// plane) over the coming period (zero-order hold). A force beyond
    /// `actuator.force_limit_n` is scaled down along its direction; returns whether
    /// it was. A non-finite value applies the safe state (zero force) instead and
    /// returns `false`: callers that must tell the two apart check finiteness first.
    pub fn apply(&mut self, damper_force_n: [f64; 2]) -> bool {
        let [fx, fy] = damper_force_n;
        if !(fx.is_finite() && fy.is_finite()) {
            self.apply_safe_state();
            return false;
        }
        let limit = self.cfg.actuator.force_limit_n;
        let mag = fx.hypot(fy);
        let clamped = mag > limit;
        let k = if clamped { limit / mag } else { 1.0 };
        self.inputs.actuator = [fx * k, fy * k];
        self.actuator_clamped = clamped;
        self.safe_state = false;
        clamped
    }

    /// Zero actuator force over the coming period (the passive machine alone).
    pub fn apply_safe_state(&mut self) {
        self.inputs.actuator = [0.0, 0.0];
        self.actuator_clamped = false;
        self.safe_state = true;
    }

    /// Integrates one control period (`substeps` RK4 steps) with the inputs applied
    /// last; the drive torque is computed once at the start of the period from the
    /// speed reference and the spin rate, and held.
    pub fn advance(&mut self) {
        let t0 = self.time_s();
        self.spin_ref = self.spin_reference(t0);
        let d = &self.cfg.drive;
        let torque = if d.gain_nm_s > 0.0 {
            (d.gain_nm_s * (self.spin_ref - self.spin_rate()))
                .clamp(-d.torque_limit_nm, d.torque_limit_nm)
        } else {
            0.0
        };
        self.inputs.drive_torque = torque;
        // The unbalance's tangential term uses Ω̇ ≈ T_drive/Iz (Euler's third
        // equation of the symmetric rotor without the small friction torque).
        self.inputs.spin_accel = torque / self.params.inertia.z;
        let h = self.substep_s;
        let p = self.params;
        let n = u64::from(self.cfg.substeps);
        for j in 0..n {
            let k = self.tick * n + j;
            let mut u = self.inputs;
            if (self.pulse_on..self.pulse_off).contains(&k) {
                u.pulse_n = self.pulse_n;
            }
            self.body
                .rk4_step(&mut self.state, t0 + j as f64 * h, h, |_, s| {
                    let l = loads(&p, s, &u);
                    (l.force, l.torque)
                });
        }
        self.tick += 1;
    }

    /// Whether the state is finite and the run-out within `runout_limit_m`.
    pub fn within_limits(&self) -> bool {
        let s = &self.state;
        let finite =
            s.x.iter()
                .chain(s.p.iter())
                .chain(s.l.iter())
                .all(|v| v.is_finite())
                && s.q.coords.iter().all(|v| v.is_finite());
        finite && self.runout_m() <= self.cfg.runout_limit_m
    }

    /// Total mechanical energy now (kinetic plus the conservative potentials), J.
    pub fn energy_j(&self) -> f64 {
        self.body.kinetic_energy(&self.state) + potential(&self.params, &self.state)
    }

    /// Ground truth at the current tick.
    pub fn truth(&self) -> MbTruth {
        let s = &self.state;
        let p = &self.params;
        let (r, v, w) = kinematics(p, s);
        let ez: Vector3<f64> = r.column(2).into_owned();
        let mut u = self.inputs;
        let k = self.tick * u64::from(self.cfg.substeps);
        if (self.pulse_on..self.pulse_off).contains(&k) {
            u.pulse_n = self.pulse_n;
        }
        let l = loads(p, s, &u);
        let ez_dot = w.cross(&ez);
        let dy = ez.y * ez.y + ez.z * ez.z;
        let dx = ez.x * ez.x + ez.z * ez.z;
        let tilt_rate = [
            (-ez_dot.y * ez.z + ez.y * ez_dot.z) / dy,
            (ez_dot.x * ez.z - ez.x * ez_dot.z) / dx,
        ];
        let up = self.axis_at(&ez, p.planes[0]);
        let lo = self.axis_at(&ez, p.planes[1]);
        let runout = up[0].hypot(up[1]).max(lo[0].hypot(lo[1]));
        let pu = self.axis_at(&ez, p.l_s);
        let pl = self.axis_at(&ez, -p.l_s);
        let twist = (r[(1, 0)] - r[(0, 1)]).atan2(r[(0, 0)] + r[(1, 1)]);
        let xy = |v: Vector3<f64>| [v.x, v.y];
        MbTruth {
            tick: self.tick,
            time_s: self.time_s(),
            position_m: s.x.into(),
            velocity_m_s: v.into(),
            orientation_wxyz: [s.q.w, s.q.i, s.q.j, s.q.k],
            angular_velocity_rad_s: w.into(),
            tilt_rad: tilt(&s.q),
            tilt_rate_rad_s: tilt_rate,
            spin_rad_s: w.dot(&ez),
            spin_angle_rad: twist.rem_euclid(std::f64::consts::TAU),
            spin_ref_rad_s: self.spin_ref,
            drive_torque_nm: self.inputs.drive_torque,
            upper_bearing_m: up,
            lower_bearing_m: lo,
            runout_m: runout,
            probe_axis_m: [pu[0], pu[1], pl[0], pl[1]],
            pivot_normal_n: l.normal,
            pivot_penetration_m: l.penetration,
            pivot_friction_n: xy(l.friction),
            pivot_slip_m_s: l.slip,
            spin_friction_torque_nm: l.spin_friction,
            bearing_force_n: xy(l.bearing),
            bearing_damping_force_n: xy(l.bearing_damping),
            damper_force_n: xy(l.damper),
            actuator_force_n: self.inputs.actuator,
            actuator_clamped: self.actuator_clamped,
            safe_state: self.safe_state,
            unbalance_force_n: xy(l.unbalance),
            impulse_force_n: u.pulse_n,
            kinetic_energy_j: self.body.kinetic_energy(s),
            potential_energy_j: potential(p, s),
            touching: runout.is_nan() || runout >= self.cfg.bearings.clearance_m,
            lifted_off: l.penetration <= 0.0,
        }
    }
}

#[cfg(test)]
mod tests;
