//! # maglev-controller: the control law of maglev-rt, and the controller SDK
//!
//! - [`Controller`]: the trait every controller implements (sensor frame in,
//!   actuator command out; the other methods have default bodies).
//! - [`serve`]: the complete controller service for any `Controller` (RT set-up from
//!   `[rt.controller]` before the ports open, the handshake, realtime and lockstep
//!   loops, stats and events, HdrHistogram logs, clean stop on SIGINT/SIGTERM). The
//!   built-in PID goes through it like any other controller (`maglev controller`).
//! - [`machine::MachineView`]: the machine as a controller sees it (pose from the
//!   sensors, wrench → currents), so a controller can be written in forces.
//!
//! [`PidController`] is the default: five PIDs (x, y, z, θx, θy) with filtered
//! derivative, anti-windup and saturation (2mg N, mg N·m), gravity feed-forward on Fz,
//! switchable gyroscopic compensation (Eq. 14), current allocation by pseudo-inverse
//! or basic solution ([`allocation`]), the axial imbalance ΔI_P (Eq. 48) and a thermal
//! current limit. After construction nothing is allocated.
//!
//! A controller names the machine it speaks to: `Controller<M>` for the machine `M`
//! (the cone machine by default). The MB motor's built-in controller is
//! [`mb::MbVelocityFeedback`]; [`serve_machine`] serves a controller of any machine.

pub mod allocation;
pub mod entry;
pub mod machine;
pub mod mb;
pub mod pid;
pub mod service;

use maglev_model::config::{GRAVITY_M_S2, MachineGeometry, RotorParams, SensorGeometry};
use maglev_runtime::config::MAX_DURATION_S;
use maglev_runtime::validate::{Checker, Validate};
use maglev_types::{ActuatorCommand, CommandWire, Cone, Machine, SensorFrame, Stamped, status};
use serde::{Deserialize, Serialize};

pub use allocation::{AllocationMethod, Allocator};
pub use entry::{serve, serve_machine, serve_machine_with};
pub use machine::{Currents, MachineView};
pub use pid::{Pid, PidGains};
pub use service::Setup;

/// Errors while building a controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    /// The nominal model cannot be built.
    #[error("nominal model: {0}")]
    Model(#[from] maglev_model::ModelError),
    /// The lateral coefficient matrix does not have full row rank.
    #[error("the lateral coefficient matrix (Eq. 50) is rank deficient")]
    RankDeficient,
    /// A configuration value is out of range.
    #[error("invalid controller configuration: {0}")]
    InvalidConfig(&'static str),
}

/// Settings of a machine's built-in controller: the `[controller]` table, which
/// every controller of that machine reads for its rate.
pub trait ControllerSettings: maglev_model::ModelConfig {
    /// Control rate, Hz (equal to the plant's).
    fn rate_hz(&self) -> f64;
}

impl ControllerSettings for ControllerConfig {
    fn rate_hz(&self) -> f64 {
        self.rate_hz
    }
}

/// The interface every controller implements: one sensor frame in, one command out.
///
/// `step` is called once per control period from the real-time loop: it must not
/// allocate, lock, block or print. The runner fills the command's `tick`,
/// `frame_publish_time_ns`, `receive_time_ns` and `publish_time_ns`; the controller
/// fills the currents, `controller_id` and `status`. Everything else has a default.
pub trait Controller<M: Machine = Cone> {
    /// Computes the command answering `frame`.
    fn step(&mut self, frame: &M::Sensor) -> M::Command;
    /// Returns to the initial state (integrators, filters, history). Default: nothing.
    fn reset(&mut self) {}
    /// Aligns the controller's state with `applied`, the command the plant
    /// applied last, called once just before the frame whose answer is the first
    /// the plant applies from this controller (a switch to it: bumpless
    /// transfer). The PID sets its integrators so that its output would have been
    /// `applied`. Returns whether it aligned. Default: nothing, `false` (the
    /// switch then jumps by the difference of the two controllers' commands).
    fn align(&mut self, _applied: &M::Command) -> bool {
        false
    }
    /// An error that ends the service, asked after each step: when it is
    /// `Some`, the runner sends nothing for that frame, stops, and exits with
    /// it (code 2; the plant then sees the controller gone). The C ABI's step
    /// callback returning an error code is one. Default: never.
    fn failure(&self) -> Option<&str> {
        None
    }
    /// A short name for the handshake and the report (at most 32 bytes are sent).
    fn name(&self) -> &str {
        "rust controller"
    }
    /// What the last step computed besides the command, for the in-process
    /// simulator's traces. Default: nothing to show.
    fn internals(&self) -> Option<&ControllerInternals> {
        None
    }
}

/// The runner's part of a controller's answer, the same in every loop (in process,
/// the controller service, replay): the command answers the frame's tick and
/// carries a copy of its publish stamp.
#[inline]
pub fn answer<M: Machine, C: Controller<M> + ?Sized>(
    controller: &mut C,
    frame: &M::Sensor,
) -> M::Command {
    let mut cmd = controller.step(frame);
    cmd.set_tick(frame.tick());
    cmd.set_frame_publish_time_ns(frame.publish_time_ns());
    cmd
}

/// An axis of the rotor pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Axis {
    /// CM x, m.
    X,
    /// CM y, m.
    Y,
    /// CM z, m.
    Z,
    /// Tilt θx, rad.
    ThetaX,
    /// Tilt θy, rad.
    ThetaY,
}

impl Axis {
    /// Index into `[x, y, z, θx, θy]`.
    pub const fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
            Axis::ThetaX => 3,
            Axis::ThetaY => 4,
        }
    }
}

/// A step added to the reference of one axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceStep {
    /// Simulated time at which the step happens, s. Range: 0 to 864 000 (10 days).
    pub at_s: f64,
    /// The axis.
    pub axis: Axis,
    /// Step size, m or rad. Range: the reference's (±0.01 m, ±0.1 rad).
    pub value: f64,
}

/// The reference pose: a constant plus steps.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Reference {
    /// Constant reference `[x, y, z, θx, θy]`, m and rad. Default all 0 (centred).
    /// Range: ±0.01 m, ±0.1 rad.
    pub pose: [f64; 5],
    /// Steps on top, in any order. Default none.
    pub steps: Vec<ReferenceStep>,
}

impl Reference {
    /// The reference of every axis at simulated time `t` (s).
    #[inline]
    pub fn at(&self, t: f64) -> [f64; 5] {
        let mut r = self.pose;
        for s in &self.steps {
            if t >= s.at_s {
                r[s.axis.index()] += s.value;
            }
        }
        r
    }
}

/// The controller's nominal model of the machine (may differ from the plant's).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NominalModel {
    /// Geometry used for the coefficients. Default: the thesis's.
    pub geometry: MachineGeometry,
    /// Mass and inertia. Default: 17 kg, diag(1.14, 1.14, 1.57) kg·m².
    pub rotor: RotorParams,
    /// Sensor arrangement. Default hp = 0.6 m, hz = 0.35 m.
    pub sensors: SensorGeometry,
}

/// Configuration of [`PidController`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Control rate, Hz. Default 10 000.
    pub rate_hz: f64,
    /// Position PID gains (x, y, z). Default Table 3: KP 160 000 N/m, KI 5 000 000
    /// N/(m·s), KD 3 000 N·s/m.
    pub position: PidGains,
    /// Orientation PID gains (θx, θy). Default Table 4: KP 25 000 N·m/rad, KI
    /// 1 000 000 N·m/(rad·s), KD 400 N·m·s/rad.
    pub orientation: PidGains,
    /// Cut-off of the first-order derivative filter, Hz. Default 1000.
    pub derivative_filter_hz: f64,
    /// Saturation of each force PID output, N. Default 2·m·g = 333.5.
    pub force_limit_n: f64,
    /// Saturation of each torque PID output, N·m. Default m·g = 166.8 (2mg on 0.5 m).
    pub torque_limit_nm: f64,
    /// Add m·g to the Fz reference. Default true.
    pub gravity_feedforward: bool,
    /// Add the Eq. 14 coupling terms to the torque references. Default true.
    pub gyro_compensation: bool,
    /// How the lateral currents are computed. Default `pseudo-inverse`.
    pub allocation: AllocationMethod,
    /// Bumpless transfer: when the plant is about to apply this controller's
    /// answers (a switch to it), set the integrators so that its output continues
    /// from the command applied last ([`Controller::align`]). Default true.
    pub align_on_switch: bool,
    /// Thermal limit on each control current, A; 0 = derive from the nominal geometry
    /// (4 A/mm² × 328 mm² / N = 131 A for the defaults). Default 0.
    pub current_limit_a: f64,
    /// Reference pose and steps.
    pub reference: Reference,
    /// The controller's model of the machine.
    pub nominal: NominalModel,
    /// Identifier written into every command. Default 1.
    pub controller_id: u64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        let rotor = RotorParams::default();
        let mg = rotor.mass_kg * GRAVITY_M_S2;
        ControllerConfig {
            rate_hz: 10_000.0,
            position: PidGains {
                kp: 160_000.0,
                ki: 5_000_000.0,
                kd: 3_000.0,
            },
            orientation: PidGains {
                kp: 25_000.0,
                ki: 1_000_000.0,
                kd: 400.0,
            },
            derivative_filter_hz: 1000.0,
            force_limit_n: 2.0 * mg,
            torque_limit_nm: mg,
            gravity_feedforward: true,
            gyro_compensation: true,
            allocation: AllocationMethod::PseudoInverse,
            align_on_switch: true,
            current_limit_a: 0.0,
            reference: Reference::default(),
            nominal: NominalModel::default(),
            controller_id: 1,
        }
    }
}

/// Bound of each reference coordinate: m for x, y, z and rad for the tilts (the
/// touchdown clearance is 2 mm and the tilt limit 6.7 mrad, so these are generous).
const REFERENCE_BOUND: [(f64, &str); 5] = [
    (0.01, " m"),
    (0.01, " m"),
    (0.01, " m"),
    (0.1, " rad"),
    (0.1, " rad"),
];

impl Validate for Reference {
    fn validate(&self, c: &mut Checker) {
        for (i, v) in self.pose.iter().enumerate() {
            let (b, unit) = REFERENCE_BOUND[i];
            c.float(&format!("pose[{i}]"), *v, -b, b, unit);
        }
        for (i, s) in self.steps.iter().enumerate() {
            let (b, unit) = REFERENCE_BOUND[s.axis.index()];
            c.table(&format!("steps[{i}]"), |t| {
                t.float("at_s", s.at_s, 0.0, MAX_DURATION_S, " s");
                t.float("value", s.value, -b, b, unit);
            });
        }
    }
}

impl Validate for ControllerConfig {
    fn validate(&self, c: &mut Checker) {
        c.positive("rate_hz", self.rate_hz, 1e6, " Hz");
        c.positive(
            "derivative_filter_hz",
            self.derivative_filter_hz,
            1e6,
            " Hz",
        );
        c.positive("force_limit_n", self.force_limit_n, 1e9, " N");
        c.positive("torque_limit_nm", self.torque_limit_nm, 1e9, " N·m");
        c.float(
            "current_limit_a",
            self.current_limit_a,
            0.0,
            1e6,
            " A (0 = the geometry's limit)",
        );
        c.table("position", |t| self.position.validate(t));
        c.table("orientation", |t| self.orientation.validate(t));
        c.table("reference", |t| self.reference.validate(t));
        c.table("nominal", |n| {
            n.table("geometry", |t| self.nominal.geometry.validate(t));
            n.table("rotor", |t| self.nominal.rotor.validate(t));
            n.table("sensors", |t| self.nominal.sensors.validate(t));
        });
    }
}

/// What the controller computed besides the command (for logging and analysis).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControllerInternals {
    /// Measured pose `[x, y, z, θx, θy]` (Eqs. 21-22), m and rad.
    pub measured: [f64; 5],
    /// Reference pose, m and rad.
    pub reference: [f64; 5],
    /// Force and torque references `[Fx, Fy, Fz, τx, τy]` after saturation,
    /// compensation and feed-forward, N and N·m.
    pub wrench_ref: [f64; 5],
}

/// A machine's built-in controller (what `maglev controller` runs), implemented by
/// the machine's wire type beside the controller. The machines themselves are
/// listed once, in the contract (`maglev_types::with_machine!`).
pub trait BuiltinController: Machine + Sized {
    /// Its `[controller]` table.
    type Settings: ControllerSettings;
    /// The controller.
    type Builtin: Controller<Self> + Send + 'static;
    /// The built-in controller of `settings`.
    fn builtin(settings: &Self::Settings) -> Result<Self::Builtin, ControllerError>;
}

impl BuiltinController for Cone {
    type Settings = ControllerConfig;
    type Builtin = PidController;

    fn builtin(settings: &ControllerConfig) -> Result<PidController, ControllerError> {
        PidController::new(settings)
    }
}

/// The thesis's PID controller.
#[derive(Debug, Clone)]
pub struct PidController {
    cfg: ControllerConfig,
    pids: [Pid; 5],
    rate_x: Pid,
    rate_y: Pid,
    machine: MachineView,
    mass: f64,
    iz: f64,
    /// ωz·Iz of the last frame, N·m·s (the compensator's gain).
    momentum: f64,
    last: ActuatorCommand,
    internals: ControllerInternals,
}

impl PidController {
    /// Builds the controller and precomputes its allocation.
    pub fn new(cfg: &ControllerConfig) -> Result<Self, ControllerError> {
        if !(cfg.rate_hz > 0.0 && cfg.rate_hz.is_finite()) {
            return Err(ControllerError::InvalidConfig("rate_hz must be > 0"));
        }
        if !(cfg.force_limit_n > 0.0 && cfg.torque_limit_nm > 0.0) {
            return Err(ControllerError::InvalidConfig("output limits must be > 0"));
        }
        let machine = MachineView::new(&cfg.nominal, cfg.allocation, cfg.current_limit_a)?;
        let dt = 1.0 / cfg.rate_hz;
        let f = cfg.derivative_filter_hz;
        let pos = |g| Pid::new(g, dt, f, cfg.force_limit_n);
        let ori = |g| Pid::new(g, dt, f, cfg.torque_limit_nm);
        // Pure filtered differentiators of the measured angles, for the compensator.
        let diff = PidGains {
            kp: 0.0,
            ki: 0.0,
            kd: 1.0,
        };
        Ok(PidController {
            pids: [
                pos(cfg.position),
                pos(cfg.position),
                pos(cfg.position),
                ori(cfg.orientation),
                ori(cfg.orientation),
            ],
            rate_x: Pid::new(diff, dt, f, f64::INFINITY),
            rate_y: Pid::new(diff, dt, f, f64::INFINITY),
            machine,
            mass: cfg.nominal.rotor.mass_kg,
            iz: cfg.nominal.rotor.inertia_kg_m2[2],
            momentum: 0.0,
            last: ActuatorCommand::default(),
            internals: ControllerInternals::default(),
            cfg: cfg.clone(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// The machine as the controller sees it (allocation, gains, limit).
    pub fn machine(&self) -> &MachineView {
        &self.machine
    }

    /// The allocation in use.
    pub fn allocator(&self) -> &Allocator {
        self.machine.allocator()
    }

    /// Pose from the five sensor readings (Eqs. 21-22).
    #[inline]
    pub fn measure(&self, f: &SensorFrame) -> [f64; 5] {
        self.machine.pose(f)
    }
}

impl Controller for PidController {
    fn step(&mut self, frame: &SensorFrame) -> ActuatorCommand {
        if !frame.is_finite() {
            let mut cmd = self.last;
            cmd.tick = frame.tick;
            cmd.frame_publish_time_ns = frame.publish_time_ns;
            cmd.status |= status::BAD_INPUT;
            return cmd;
        }
        let t = frame.sim_time_ns as f64 * 1e-9;
        let meas = self.measure(frame);
        let reference = self.cfg.reference.at(t);
        let mut out = [0.0; 5];
        let mut flags = 0;
        for (i, pid) in self.pids.iter_mut().enumerate() {
            let (u, sat) = pid.update(reference[i] - meas[i]);
            out[i] = u;
            if sat {
                flags |= status::SATURATED;
            }
        }
        // Measured tilt rates (the compensator needs the motion, not the error).
        self.rate_x.update(meas[3]);
        self.rate_y.update(meas[4]);
        if self.cfg.gravity_feedforward {
            out[2] += self.mass * GRAVITY_M_S2;
        }
        self.momentum = frame.rotor_speed_rad_s * self.iz;
        if self.cfg.gyro_compensation {
            // Eq. 14: τx = Ix θ̈x + ωz Iz θ̇y, τy = Iy θ̈y − ωz Iz θ̇x.
            let h = self.momentum;
            out[3] += h * self.rate_y.error_rate();
            out[4] -= h * self.rate_x.error_rate();
        }
        let currents = self.machine.currents(&out);
        self.internals = ControllerInternals {
            measured: meas,
            reference,
            wrench_ref: out,
        };
        let cmd = ActuatorCommand {
            tick: frame.tick,
            frame_publish_time_ns: frame.publish_time_ns,
            ..currents.command(self.cfg.controller_id, flags)
        };
        self.last = cmd;
        cmd
    }

    fn name(&self) -> &str {
        "builtin pid"
    }

    /// The wrench `applied` makes (nominal model), less the feed-forward and
    /// the compensation of the last frame, is what the five PIDs would have
    /// put out: each integral is set to give it. A command equal to this
    /// controller's own last one leaves it as it is (it is aligned already: a
    /// lockstep switch between two equal laws stays bit-exact).
    fn align(&mut self, applied: &ActuatorCommand) -> bool {
        if !self.cfg.align_on_switch {
            return false;
        }
        if applied.control_currents_a == self.last.control_currents_a
            && applied.axial_imbalance_a == self.last.axial_imbalance_a
        {
            return true;
        }
        let finite = applied.control_currents_a.iter().all(|v| v.is_finite());
        if !(finite && applied.axial_imbalance_a.is_finite()) {
            return false;
        }
        let mut w = self.machine.wrench(applied);
        if self.cfg.gravity_feedforward {
            w[2] -= self.mass * GRAVITY_M_S2;
        }
        if self.cfg.gyro_compensation {
            w[3] -= self.momentum * self.rate_y.error_rate();
            w[4] += self.momentum * self.rate_x.error_rate();
        }
        for (pid, target) in self.pids.iter_mut().zip(w) {
            pid.align(target);
        }
        true
    }

    fn internals(&self) -> Option<&ControllerInternals> {
        Some(&self.internals)
    }

    fn reset(&mut self) {
        for p in &mut self.pids {
            p.reset();
        }
        self.rate_x.reset();
        self.rate_y.reset();
        self.momentum = 0.0;
        self.last = ActuatorCommand::default();
        self.internals = ControllerInternals::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maglev_model::Stator;

    #[test]
    fn rejects_a_current_limit_that_is_not_a_positive_number() {
        let mut c = ControllerConfig::default();
        c.nominal.geometry.current_density_a_mm2 = -2.0;
        assert!(PidController::new(&c).is_err());
        c.current_limit_a = 20.0;
        assert!(PidController::new(&c).is_ok());
    }

    fn ctl(cfg: &ControllerConfig) -> PidController {
        match PidController::new(cfg) {
            Ok(c) => c,
            Err(e) => unreachable!("{e}"),
        }
    }

    #[test]
    fn centred_rotor_gets_gravity_feedforward_only() {
        let mut c = ctl(&ControllerConfig::default());
        let frame = SensorFrame {
            tick: 7,
            axial_z_m: -0.35,
            rotor_speed_rad_s: 104.7,
            ..SensorFrame::default()
        };
        let cmd = c.step(&frame);
        assert_eq!(cmd.tick, 7);
        assert!(cmd.control_currents_a.iter().all(|v| v.abs() < 1e-12));
        let stator = match Stator::nominal(&MachineGeometry::default()) {
            Ok(s) => s,
            Err(e) => unreachable!("{e}"),
        };
        let fz = cmd.axial_imbalance_a * stator.axial_n_per_a;
        assert!((fz - 17.0 * 9.81).abs() < 1e-9, "Fz {fz}");
    }

    #[test]
    fn displacement_is_pushed_back() {
        let mut c = ctl(&ControllerConfig::default());
        let stator = match Stator::nominal(&MachineGeometry::default()) {
            Ok(s) => s,
            Err(e) => unreachable!("{e}"),
        };
        // rotor displaced +x by 0.1 mm: the force must point to −x
        let frame = SensorFrame {
            upper_x_m: 1e-4,
            lower_x_m: 1e-4,
            axial_z_m: -0.35,
            ..SensorFrame::default()
        };
        let cmd = c.step(&frame);
        let (f, t) = stator.wrench(&cmd.control_currents_a.into(), 0.0, 0.0);
        assert!((f.x + 16.0).abs() < 1e-6, "Fx {}", f.x);
        assert!(f.y.abs() < 1e-9 && t.x.abs() < 1e-9 && t.y.abs() < 1e-9);
    }

    /// The current jump when a PID takes over from another controller: the two
    /// saw the same motion, but the one taking over started later (a shadow
    /// bound after the run began), so its integrals hold less. Aligned with the
    /// applied command, its next command continues from it.
    #[test]
    fn an_aligned_pid_takes_over_without_a_jump() {
        let f = |k: u64| SensorFrame {
            tick: k,
            sim_time_ns: k * 100_000,
            upper_x_m: 1e-5 + 2e-6 * (k as f64 * 0.01).sin(),
            lower_x_m: 1e-5,
            upper_y_m: -1e-5,
            axial_z_m: -0.35 + 1e-5,
            rotor_speed_rad_s: 100.0,
            ..SensorFrame::default()
        };
        let cfg = ControllerConfig::default();
        let (mut active, mut raw, mut aligned) = (ctl(&cfg), ctl(&cfg), ctl(&cfg));
        let mut applied = ActuatorCommand::default();
        for k in 0..2000 {
            applied = active.step(&f(k));
            if k >= 1500 {
                raw.step(&f(k));
                aligned.step(&f(k));
            }
        }
        let jump = |c: &ActuatorCommand| {
            c.control_currents_a
                .iter()
                .chain([&c.axial_imbalance_a])
                .zip(
                    applied
                        .control_currents_a
                        .iter()
                        .chain([&applied.axial_imbalance_a]),
                )
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt()
        };
        // The active one's own change from one tick to the next, for scale.
        let own = jump(&active.step(&f(2000)));
        assert!(aligned.align(&applied));
        let (raw_jump, aligned_jump) = (jump(&raw.step(&f(2000))), jump(&aligned.step(&f(2000))));
        assert!(raw_jump > 1.0, "the raw jump is {raw_jump} A");
        assert!(
            aligned_jump <= 2.0 * own + 1e-6,
            "{aligned_jump} A (own {own} A, raw {raw_jump} A)"
        );
    }

    #[test]
    fn gyro_compensation_adds_cross_coupling() {
        let mut on = ctl(&ControllerConfig::default());
        let mut off = ctl(&ControllerConfig {
            gyro_compensation: false,
            ..ControllerConfig::default()
        });
        let f = |k: u64, ty: f64| SensorFrame {
            tick: k,
            upper_x_m: 0.3 * ty,
            lower_x_m: -0.3 * ty,
            axial_z_m: -0.35,
            rotor_speed_rad_s: 100.0,
            ..SensorFrame::default()
        };
        for k in 0..20 {
            let ty = 1e-6 * k as f64; // θy ramps: θ̇y = 0.01 rad/s
            on.step(&f(k, ty));
            off.step(&f(k, ty));
        }
        let d = on.internals.wrench_ref[3] - off.internals.wrench_ref[3];
        // + ωz·Iz·θ̇y = 100 · 1.57 · 0.01 (filter nearly settled after 20 samples)
        assert!((d - 1.57).abs() < 0.1, "τx difference {d}");
    }

    #[test]
    fn current_limit_scales_down() {
        let mut c = ctl(&ControllerConfig {
            current_limit_a: 1.0,
            ..ControllerConfig::default()
        });
        let frame = SensorFrame {
            upper_x_m: 1e-3,
            lower_x_m: 1e-3,
            axial_z_m: -0.35,
            ..SensorFrame::default()
        };
        let cmd = c.step(&frame);
        assert!(cmd.status & status::CURRENT_LIMITED != 0);
        let peak = cmd
            .control_currents_a
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        assert!((peak - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_frame_holds_last_command() {
        let mut c = ctl(&ControllerConfig::default());
        let good = SensorFrame {
            axial_z_m: -0.35,
            ..SensorFrame::default()
        };
        let first = c.step(&good);
        let bad = SensorFrame {
            tick: 1,
            upper_x_m: f64::NAN,
            ..good
        };
        let cmd = c.step(&bad);
        assert!(cmd.status & status::BAD_INPUT != 0);
        assert_eq!(cmd.control_currents_a, first.control_currents_a);
        assert_eq!(cmd.tick, 1);
    }
}
