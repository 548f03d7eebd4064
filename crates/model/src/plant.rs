//! The plant: stator, rigid body, sensors, disturbances and noise, stepped one control
//! period at a time. Nothing here allocates after [`Plant::new`].

use maglev_types::{
    ActuatorCommand, MAX_EXCURSIONS, PLANT_FLAG_OUT_OF_LIMITS, PLANT_FLAG_SAFE_STATE, PlantTruth,
    SensorFrame,
};
use nalgebra::{Quaternion, Vector3, Vector6};

use crate::ModelError;
use crate::config::PlantConfig;
use crate::model::{CommandCheck, Maxima, PlantModel};
use crate::noise::{BandLimited, streams};
use crate::rigid_body::{BodyState, RigidBody, rotation, tilt, tilted};
use crate::stator::Stator;
use crate::touchdown::{self, ContactStats};

/// Number of disturbed axes: Fx, Fy, Fz, τx, τy.
const DISTURBED_AXES: usize = 5;
/// Number of position sensors.
const SENSORS: usize = 5;
/// Number of noisy current channels: six lateral and ΔI_P.
const CURRENT_CHANNELS: usize = 7;

/// Converts rpm to rad/s.
pub fn rpm_to_rad_s(rpm: f64) -> f64 {
    rpm * std::f64::consts::PI / 30.0
}

/// The simulated machine.
#[derive(Debug, Clone)]
pub struct Plant {
    cfg: PlantConfig,
    body: RigidBody,
    state: BodyState,
    stator: Stator,
    tick: u64,
    period_s: f64,
    substep_s: f64,
    speed_ref: f64,
    current_limit_a: f64,
    // Inputs held over the current period (zero-order hold).
    di: Vector6<f64>,
    dip: f64,
    im: f64,
    stator_force: Vector3<f64>,
    stator_torque: Vector3<f64>,
    disturbance: [f64; DISTURBED_AXES],
    command_tick: u64,
    stale_ticks: u64,
    flags: u32,
    sensor_noise: [[BandLimited; 2]; SENSORS],
    disturbance_src: [[BandLimited; 2]; DISTURBED_AXES],
    disturbance_amp: [f64; DISTURBED_AXES],
    disturbance_frac: f64,
    current_noise: [BandLimited; CURRENT_CHANNELS],
    contact: ContactStats,
}

/// Disturbance `[Fx, Fy, Fz, τx, τy]` at time `t` (N, N·m).
#[inline]
fn evaluate_disturbance(
    out: &mut [f64; DISTURBED_AXES],
    src: &mut [[BandLimited; 2]; DISTURBED_AXES],
    amp: &[f64; DISTURBED_AXES],
    frac: f64,
    t: f64,
) {
    for (a, v) in out.iter_mut().enumerate() {
        *v = if amp[a] == 0.0 {
            0.0
        } else {
            let s = &mut src[a];
            amp[a] * ((1.0 - frac) * s[0].value(t) + frac * s[1].value(t))
        };
    }
}

/// Whether every simulated value of a truth sample is finite.
#[inline]
pub fn truth_is_finite(t: &maglev_types::PlantTruth) -> bool {
    t.position_m
        .iter()
        .chain(&t.velocity_m_s)
        .chain(&t.orientation_wxyz)
        .chain(&t.angular_velocity_rad_s)
        .chain(&t.tilt_rad)
        .chain(&t.stator_force_n)
        .chain(&t.stator_torque_nm)
        .chain(&t.applied_currents_a)
        .all(|v| v.is_finite())
        && t.rotor_speed_rad_s.is_finite()
}

/// Checks a command from a controller against the thermal limit `limit_a` (A): a
/// non-finite value rejects it; if the largest lateral current exceeds the limit,
/// the six are scaled down together (direction kept), and ΔI_P is clipped, as the
/// built-in PID's own limit does. A relative tolerance of 1e-12 lets a command that
/// a controller already scaled to exactly the limit through. Allocation-free.
#[inline]
pub fn check_command(cmd: &ActuatorCommand, limit_a: f64) -> CommandCheck<ActuatorCommand> {
    let lat = &cmd.control_currents_a;
    if !(lat.iter().all(|v| v.is_finite()) && cmd.axial_imbalance_a.is_finite()) {
        return CommandCheck::NonFinite;
    }
    let peak = lat.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let tol = limit_a * (1.0 + 1e-12);
    if peak <= tol && cmd.axial_imbalance_a.abs() <= tol {
        return CommandCheck::Valid;
    }
    let mut out = *cmd;
    if peak > tol {
        let k = limit_a / peak;
        for v in &mut out.control_currents_a {
            *v *= k;
        }
    }
    out.axial_imbalance_a = out.axial_imbalance_a.clamp(-limit_a, limit_a);
    CommandCheck::Clamped(out, peak.max(cmd.axial_imbalance_a.abs()))
}

impl Plant {
    /// A plant at tick 0 in its configured initial state, all random sources seeded
    /// from `seed`.
    pub fn new(cfg: &PlantConfig, seed: u64) -> Result<Self, ModelError> {
        if !(cfg.control_rate_hz > 0.0 && cfg.control_rate_hz.is_finite()) {
            return Err(ModelError::InvalidConfig("control_rate_hz must be > 0"));
        }
        if cfg.substeps == 0 {
            return Err(ModelError::InvalidConfig("substeps must be ≥ 1"));
        }
        if !(cfg.rotor.mass_kg > 0.0 && cfg.rotor.inertia_kg_m2.iter().all(|i| *i > 0.0)) {
            return Err(ModelError::InvalidConfig("mass and inertia must be > 0"));
        }
        let limit = cfg.command_current_limit_a();
        if !(limit.is_finite() && limit > 0.0) {
            return Err(ModelError::InvalidConfig(
                "the thermal current limit (current_limit_a, or the geometry's current_density_a_mm2 and fill_factor) must be a positive number",
            ));
        }
        // Noise and disturbance knots are drawn per 1/frequency: a frequency above the
        // internal (RK4) rate adds work per step and no signal; NaN or ∞ never ends.
        let internal_hz = cfg.control_rate_hz * f64::from(cfg.substeps);
        let band_ok = |f: f64| f.is_finite() && f <= internal_hz;
        if ![
            cfg.sensor_noise.low_frequency_hz,
            cfg.sensor_noise.high_frequency_hz,
            cfg.disturbance.fundamental_hz,
            cfg.disturbance.variation_hz,
            cfg.current_noise.frequency_hz,
        ]
        .into_iter()
        .all(band_ok)
        {
            return Err(ModelError::InvalidConfig(
                "noise and disturbance frequencies must be finite and at most the internal rate (control_rate_hz × substeps)",
            ));
        }
        let stator = Stator::nominal(&cfg.geometry)?.with_mismatch(&cfg.mismatch, seed);
        let body = RigidBody::new(cfg.rotor.mass_kg, cfg.rotor.inertia_kg_m2);
        if let Some(why) = cfg
            .touchdown
            .check(&body, cfg.period_s() / f64::from(cfg.substeps))
        {
            return Err(ModelError::InvalidConfig(why));
        }
        let speed_ref = rpm_to_rad_s(cfg.drive.speed_rpm);
        let q: Quaternion<f64> = tilted(cfg.initial.tilt_rad);
        let ez = rotation(&q).column(2).into_owned();
        let omega = ez * speed_ref
            + Vector3::new(
                cfg.initial.tilt_rate_rad_s[0],
                cfg.initial.tilt_rate_rad_s[1],
                0.0,
            );
        let state = BodyState {
            x: Vector3::from(cfg.initial.position_m),
            q,
            p: Vector3::from(cfg.initial.velocity_m_s) * cfg.rotor.mass_kg,
            l: body.momentum_for(&q, &omega),
        };
        let n = &cfg.sensor_noise;
        let sensor_noise = std::array::from_fn(|c| {
            let base = streams::SENSOR_BASE + 2 * c as u64;
            [
                BandLimited::new(seed, base, n.low_amplitude_m, n.low_frequency_hz),
                BandLimited::new(seed, base + 1, n.high_amplitude_m, n.high_frequency_hz),
            ]
        });
        let d = &cfg.disturbance;
        let disturbance_src = std::array::from_fn(|a| {
            let base = streams::DISTURBANCE_BASE + 2 * a as u64;
            [
                BandLimited::new(seed, base, 1.0, d.fundamental_hz),
                BandLimited::new(seed, base + 1, 1.0, d.variation_hz),
            ]
        });
        let disturbance_amp = [
            d.force_amplitude_n,
            d.force_amplitude_n,
            d.force_amplitude_n,
            d.torque_amplitude_nm,
            d.torque_amplitude_nm,
        ];
        let c = &cfg.current_noise;
        let current_noise = std::array::from_fn(|ch| {
            BandLimited::new(
                seed,
                streams::CURRENT_BASE + ch as u64,
                c.amplitude_a,
                c.frequency_hz,
            )
        });
        let period_s = cfg.period_s();
        Ok(Plant {
            cfg: *cfg,
            body,
            state,
            stator,
            tick: 0,
            period_s,
            substep_s: period_s / f64::from(cfg.substeps),
            speed_ref,
            current_limit_a: cfg.geometry.thermal_current_limit_a(),
            di: Vector6::zeros(),
            dip: 0.0,
            im: 0.0,
            stator_force: Vector3::zeros(),
            stator_torque: Vector3::zeros(),
            disturbance: [0.0; DISTURBED_AXES],
            command_tick: u64::MAX,
            stale_ticks: 0,
            flags: 0,
            sensor_noise,
            disturbance_src,
            disturbance_amp,
            disturbance_frac: d.variation_fraction.clamp(0.0, 1.0),
            current_noise,
            contact: ContactStats::default(),
        })
    }

    /// The configuration this plant runs.
    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    /// The current control tick `k` (the state is at `k · period`).
    pub fn tick(&self) -> u64 {
        self.tick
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

    /// The plant-side stator model (with mismatch).
    pub fn stator(&self) -> &Stator {
        &self.stator
    }

    /// Rotor speed about its own axis, rad/s.
    pub fn spin_rate(&self) -> f64 {
        let w = self.body.angular_velocity(&self.state);
        let ez = rotation(&self.state.q).column(2).into_owned();
        w.dot(&ez)
    }

    /// Samples the sensors at the current tick (Eqs. 21-22 geometry, with noise).
    pub fn sense(&mut self) -> SensorFrame {
        let t = self.time_s();
        let r = rotation(&self.state.q);
        let x = self.state.x;
        let half = 0.5 * self.cfg.sensors.radial_spacing_m;
        let ez = r.column(2).into_owned();
        let upper = x + ez * half;
        let lower = x - ez * half;
        let axial = x - ez * self.cfg.sensors.axial_offset_m;
        let raw = [upper.x, upper.y, lower.x, lower.y, axial.z];
        let mut v = [0.0; SENSORS];
        for (i, (out, src)) in v.iter_mut().zip(self.sensor_noise.iter_mut()).enumerate() {
            *out = raw[i] + src[0].value(t) + src[1].value(t);
        }
        SensorFrame {
            tick: self.tick,
            sim_time_ns: (t * 1e9).round() as u64,
            publish_time_ns: 0,
            upper_x_m: v[0],
            upper_y_m: v[1],
            lower_x_m: v[2],
            lower_y_m: v[3],
            axial_z_m: v[4],
            rotor_speed_rad_s: self.spin_rate(),
        }
    }

    /// Applies `cmd` for the coming period (zero-order hold), with current noise;
    /// returns `false` (and applies the safe state) if a current came out non-finite.
    /// Commands from outside should pass [`check_command`] first.
    pub fn apply(&mut self, cmd: &ActuatorCommand) -> bool {
        let t = self.time_s();
        let mut di = Vector6::from(cmd.control_currents_a);
        for (v, src) in di.iter_mut().zip(self.current_noise.iter_mut()) {
            *v += src.value(t);
        }
        let dip = cmd.axial_imbalance_a + self.current_noise[6].value(t);
        let finite = di.iter().all(|v| v.is_finite()) && dip.is_finite();
        if finite {
            self.di = di;
            self.dip = dip;
            self.command_tick = cmd.tick;
            self.flags &= !PLANT_FLAG_SAFE_STATE;
            true
        } else {
            self.apply_safe_state();
            false
        }
    }

    /// No valid command for this period: count a stale tick and apply the safe state
    /// (all control currents zero: the rotor is released onto its backup bearing).
    pub fn apply_safe_state(&mut self) {
        self.di = Vector6::zeros();
        self.dip = 0.0;
        self.stale_ticks += 1;
        self.flags |= PLANT_FLAG_SAFE_STATE;
    }

    /// Counts a period for which the command arrived late and the previous one is held.
    pub fn count_stale(&mut self) {
        self.stale_ticks += 1;
    }

    /// Integrates one control period (the configured number of RK4 substeps) with the
    /// inputs applied last, then moves to the next tick.
    pub fn advance(&mut self) {
        // Speed drive: proportional speed loop through the motoring current.
        let gain = self.cfg.drive.speed_gain_nm_s;
        self.im = if gain > 0.0 && self.stator.motoring_nm_per_a != 0.0 {
            (gain * (self.speed_ref - self.spin_rate()) / self.stator.motoring_nm_per_a)
                .clamp(-self.current_limit_a, self.current_limit_a)
        } else {
            0.0
        };
        let (sf, st) = self.stator.wrench(&self.di, self.dip, self.im);
        self.stator_force = sf;
        self.stator_torque = st;
        let gravity = Vector3::new(0.0, 0.0, -self.body.mass() * self.cfg.gravity_m_s2);
        let base_force = sf + gravity;
        let t0 = self.time_s();
        let h = self.substep_s;
        let bearings = self.cfg.touchdown;
        let rigid = self.body;
        let Plant {
            body,
            state,
            disturbance_src,
            disturbance_amp,
            disturbance_frac,
            disturbance,
            ..
        } = self;
        let frac = *disturbance_frac;
        // RK4 asks for the load at t, t+h/2 (twice) and t+h, and the next substep
        // starts where this one ended: evaluate each distinct time once.
        let mut last_t = f64::NAN;
        let mut load = |t: f64, s: &BodyState| {
            if t != last_t {
                last_t = t;
                evaluate_disturbance(disturbance, disturbance_src, disturbance_amp, frac, t);
            }
            let d = &*disturbance;
            let mut force = base_force + Vector3::new(d[0], d[1], d[2]);
            let mut torque = st + Vector3::new(d[3], d[4], 0.0);
            // Backup bearings: nothing is added while no bearing is penetrated, so a
            // levitated trajectory is bit-identical with and without them.
            if let Some((cf, ct)) = touchdown::wrench(&bearings, &rigid, s) {
                force += cf;
                torque += ct;
            }
            (force, torque)
        };
        for j in 0..self.cfg.substeps {
            body.rk4_step(state, t0 + f64::from(j) * h, h, &mut load);
        }
        self.tick += 1;
        if !self.within_limits() {
            self.flags |= PLANT_FLAG_OUT_OF_LIMITS;
        }
        let touching = self.cfg.touchdown.enabled && self.bearing_gaps().iter().any(|g| *g < 0.0);
        if touching {
            if !self.contact.in_contact {
                self.contact.contacts += 1;
            }
            self.contact.contact_ticks += 1;
        }
        self.contact.in_contact = touching;
    }

    /// Touchdown statistics of the backup bearings (all zero while they are disabled).
    pub fn contact(&self) -> ContactStats {
        self.contact
    }

    /// Remaining clearance of the backup bearings now, m: `[upper radial plane, lower
    /// radial plane, axial]`; negative is penetration (see [`touchdown::gaps`]).
    pub fn bearing_gaps(&self) -> [f64; 3] {
        touchdown::gaps(&self.cfg.touchdown, &self.state)
    }

    /// Radial displacement of the CM from the axis, m.
    pub fn radial_displacement(&self) -> f64 {
        self.state.x.x.hypot(self.state.x.y)
    }

    /// Magnitude of the tilt, rad.
    pub fn tilt_magnitude(&self) -> f64 {
        let t = tilt(&self.state.q);
        t[0].hypot(t[1])
    }

    /// Axial displacement of the CM, m (absolute).
    pub fn axial_displacement(&self) -> f64 {
        self.state.x.z.abs()
    }

    /// Whether the rotor is within dmax, θmax and the axial limit now.
    pub fn within_limits(&self) -> bool {
        Maxima::of(self).within(&<Self as PlantModel>::limits(self))
    }

    /// Ground truth at the current tick. `disturbance_*` are the values at the end of
    /// the last integrated period (= this tick's start).
    pub fn truth(&self) -> PlantTruth {
        let s = &self.state;
        let r = rotation(&s.q);
        let w = self.body.angular_velocity(s);
        let v = s.p / self.body.mass();
        let d = &self.disturbance;
        let twist = (r[(1, 0)] - r[(0, 1)]).atan2(r[(0, 0)] + r[(1, 1)]);
        PlantTruth {
            tick: self.tick,
            sim_time_ns: (self.time_s() * 1e9).round() as u64,
            publish_time_ns: 0,
            command_tick: self.command_tick,
            position_m: s.x.into(),
            velocity_m_s: v.into(),
            orientation_wxyz: [s.q.w, s.q.i, s.q.j, s.q.k],
            angular_velocity_rad_s: w.into(),
            linear_momentum: s.p.into(),
            angular_momentum: s.l.into(),
            tilt_rad: tilt(&s.q),
            rotor_angle_rad: twist.rem_euclid(std::f64::consts::TAU),
            rotor_speed_rad_s: self.spin_rate(),
            stator_force_n: self.stator_force.into(),
            stator_torque_nm: self.stator_torque.into(),
            disturbance_force_n: [d[0], d[1], d[2]],
            disturbance_torque_nm: [d[3], d[4], 0.0],
            applied_currents_a: self.di.into(),
            axial_imbalance_a: self.dip,
            motoring_current_a: self.im,
            stale_ticks: self.stale_ticks,
            flags: self.flags,
            reserved: 0,
        }
    }
}

#[cfg(test)]
mod command_tests;

#[cfg(test)]
mod tests;

impl crate::registry::MachineModel for maglev_types::Cone {
    type Model = Plant;
}

impl PlantModel for Plant {
    type Machine = maglev_types::Cone;
    type Config = PlantConfig;

    fn new(cfg: &PlantConfig, seed: u64) -> Result<Self, ModelError> {
        Plant::new(cfg, seed)
    }
    fn config(&self) -> &PlantConfig {
        &self.cfg
    }
    fn period_s(&self) -> f64 {
        self.cfg.period_s()
    }
    #[inline]
    fn tick(&self) -> u64 {
        self.tick
    }
    #[inline]
    fn sense(&mut self) -> SensorFrame {
        Plant::sense(self)
    }
    #[inline]
    fn check(&self, cmd: &ActuatorCommand) -> CommandCheck<ActuatorCommand> {
        check_command(cmd, self.cfg.command_current_limit_a())
    }
    #[inline]
    fn apply(&mut self, cmd: &ActuatorCommand) -> bool {
        Plant::apply(self, cmd)
    }
    #[inline]
    fn apply_safe_state(&mut self) {
        Plant::apply_safe_state(self);
    }
    #[inline]
    fn count_stale(&mut self) {
        Plant::count_stale(self);
    }
    #[inline]
    fn stale_ticks(&self) -> u64 {
        self.stale_ticks
    }
    #[inline]
    fn advance(&mut self) {
        Plant::advance(self);
    }
    #[inline]
    fn truth(&self) -> PlantTruth {
        Plant::truth(self)
    }
    #[inline]
    fn truth_excursions(t: &PlantTruth) -> [f64; MAX_EXCURSIONS] {
        let p = &t.position_m;
        [
            p[0].hypot(p[1]),
            t.tilt_rad[0].hypot(t.tilt_rad[1]),
            p[2].abs(),
            0.0,
        ]
    }
    fn limits_of(cfg: &PlantConfig) -> [f64; MAX_EXCURSIONS] {
        [
            cfg.radial_limit_m,
            cfg.tilt_limit_rad,
            cfg.axial_limit_m,
            f64::INFINITY,
        ]
    }
    #[inline]
    fn contact(&self) -> ContactStats {
        self.contact
    }
    #[inline]
    fn levitated(&self, within_m: f64) -> bool {
        // The CM radially and axially, and the shaft at the touchdown planes.
        let plane = self.cfg.touchdown.plane_offset_m;
        !self.contact.in_contact
            && self.radial_displacement() <= within_m
            && self.axial_displacement() <= within_m
            && self.tilt_magnitude() * plane <= within_m
    }
}
