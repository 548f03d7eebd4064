//! # The passive magnetic-bearing miniature motor (the second plant)
//!
//! The machine of the seed's Chapter 2: a miniature spindle motor whose rotor is
//! levitated radially by two passive magnetic bearings (MB), each a pair of
//! axially magnetised NdFeB rings (inner ring on the rotor, outer on the stator),
//! and carried axially by a single pivot, the shaft's rounded bottom on a thrust
//! plate, onto which the bearings' axial force preloads it. A ferrite rotor magnet
//! (41 mm) with its yoke is driven by the stator's PCB windings. Optionally a
//! magnetic damper (a high-permeability ring and a rubber pad on the stator 0.55 mm
//! below the rotor magnet) adds lateral damping. There is no active control in the
//! seed; [`MbMotor::apply`] adds an active radial damper force for a controller.
//!
//! - [`config`]: [`MbMotorConfig`], every parameter with its unit, default, range
//!   and reason;
//! - [`model`]: [`MbMotor`], stepped one control period at a time without
//!   allocating (`sense` → `apply` → `advance` → `truth`), [`MbSensors`],
//!   [`MbTruth`];
//! - [`analysis`]: the seed's impulse method ([`impulse_test`], [`log_decrement`],
//!   [`damping_vs_impulse`]; an active damper, a control law, is passed in: the
//!   controller crate's `mb::VelocityFeedback`), and the run-up through the
//!   critical speed ([`runup`]).
//!
//! ## Frames
//!
//! World: Z up, gravity 9.81 m/s² along −Z, origin at the rotor's CM in its
//! rest-centred position; the stator axis is the world Z axis. Body: z is the
//! rotor's symmetry (spin) axis; axial offsets are measured from the CM along body
//! z, positive upwards: upper bearing +l1, lower bearing −l2, pivot −l3.
//!
//! ## Equations
//!
//! The rotor is a rigid body of mass m and inertia diag(Ix, Ix, Iz) integrated by
//! [`crate::rigid_body`]: state CM position x, orientation quaternion q, linear and
//! angular momentum in the world frame, `ẋ = p/m`, `q̇ = ½ω⊗q`, `ṗ = F`, `L̇ = T`,
//! `ω = R·I⁻¹·Rᵀ·L`, classic RK4 with the loads evaluated at every stage. This is
//! the seed's Eqs. 3-8 (Newton's equations for the CM and Euler's equations with the
//! full gyroscopic terms) without their linearisation, and unlike the seed's Euler
//! angles (φ, θ, ψ) the quaternion has no gimbal singularity. The loads, all world
//! frame, torques about the CM as `r × F` of the point `r − x` they act at:
//!
//! - **Radial bearings** (Eqs. 23-30): at each plane `p_i = x + R·(0, 0, a_i)`,
//!   `a_1 = +l1`, `a_2 = −l2`, the stator ring centred on the Z axis pulls
//!   `F_i = −k·(p_i,X, p_i,Y, 0)`. Cross-coupled stiffness ignored (as the seed).
//! - **Axial magnetic force** through the CM: `F_Z = −Fa + 2·(2k)·(z − 0)`, the
//!   preload plus the destabilising axial stiffness of a passive permanent-magnet
//!   bearing (Earnshaw: |k_axial| = 2·k_radial). The pivot contact and the preload
//!   are what make the axial direction stable: off the plate, weight, preload and
//!   the Earnshaw stiffness, −(m·g + Fa) + 3096·z, still push the rotor back down
//!   until z = 0.83 mm, far beyond any load here.
//! - **Gravity** −m·g·Z at the CM.
//! - **Pivot** (Eqs. 9-22): the shaft bottom is a spherical fillet of radius r_f
//!   whose centre is `c = x + R·(0, 0, −(l3 − r_f))`; the contact point is
//!   `p = c − r_f·Z` on the thrust plate at `z_plate = −l3 + (m·g + Fa)/k_p`, so that
//!   the rest pose (CM at 0, upright) is an exact equilibrium. Penetration
//!   `δ = z_plate − p_Z`; normal force `N = max(0, k_p·δ + c_p·δ̇)` (a penalty spring
//!   damper that never pulls); friction `F_f = −μ·N·v_t/√(|v_t|² + v_s²)` with v_t
//!   the horizontal velocity of the rotor's material point at p,
//!   `v + ω × (p − x)`, which includes the tilt rates and, through the fillet, the
//!   spin of a tilted rotor (`Ω·r_f·sin θ`). The seed's Eq. 19 uses `v/|v|`, which
//!   is undefined at zero slip; the regularisation is viscous below v_s and Coulomb
//!   above. A small spin friction torque `−μ·N·r_s·s/√(s² + v_s²)`, `s = ω_Z·r_s`,
//!   about Z is added (not in the seed). The seed assumes N = m·g + Fa at all times
//!   (permanent contact); the penalty model gives exactly that at rest and lets N
//!   vary (and the rotor lift off, reported in the truth) in motion.
//! - **System damping**: Table 2-1's MB damping is 0 but the system's damping ratio
//!   0.0655; it is modelled as stator-fixed lateral viscous dampers c_b at the two
//!   bearing planes, on the velocity of the rotor axis there (`v + ω × (p_i − x)`,
//!   which does not see the spin), tuned so that the impulse test measures 0.0655.
//! - **Magnetic damper** (`damper.enabled`): a further lateral viscous damper c_d at
//!   the rotor-magnet plane (−4 mm), tuned so that the impulse test measures
//!   0.1401.
//! - **Unbalance** (Eqs. 31-33): a static unbalance m_u·e = 1e-6 kg·m along body x
//!   in the CM plane (le = 0; an `axial_offset_m` adds the couple). It acts as the
//!   d'Alembert force of the unbalance mass, `F_e = m_u·e·(Ω²·e_x − Ω̇·e_y)` with
//!   e_x, e_y the body x and y axes in the world frame (the exact directions, so no
//!   small-tilt approximation: for an upright rotor this is
//!   `m_u·e·(Ω²·(cos φ, sin φ) − Ω̇·(−sin φ, cos φ))`, φ the rotor angle). The
//!   tangential term's sign is that of the inertial force `−m_u·a` (the brief wrote
//!   `+Ω̇`); it is at most 1e-4 of the radial term here. Ω̇ is taken as the held
//!   drive torque over Iz (Euler's third equation without the tiny friction
//!   torque). Whirl contributions to the unbalance mass's acceleration are
//!   neglected (they are O(m_u/m)).
//! - **Drive**: `T = clamp(g·(Ω_ref(t) − Ω), ±T_max)` about the body axis,
//!   computed at the start of each control period and held; Ω_ref ramps from
//!   `drive.start_rpm` to `drive.speed_rpm`.
//! - **Actuator**: `[Fx, Fy]` at the rotor-magnet plane (−4 mm, where the PCB
//!   windings face the rotor magnet), zero-order hold over the period, limited to
//!   0.5 N in magnitude.
//! - **Impulse**: a rectangular pulse along +X at the CM, whole RK4 substeps, the
//!   force scaled so that the impulse is exact.
//!
//! ## Sensors, limits, determinism
//!
//! Two probe planes at ±15 mm read the world X and Y of the rotor axis,
//! `[x_upper, y_upper, x_lower, y_lower]`, plus seeded noise (0.5 µm peak,
//! [`crate::noise::BandLimited`] at 10 kHz, i.e. white at the samples; streams
//! [`model::PROBE_NOISE_STREAM`] + channel), and the spin rate. The run-out is the
//! larger distance of the axis from the stator axis at the two bearing planes;
//! [`MbMotor::within_limits`] holds it to the seed's 75 µm design target; at the
//! 0.5 mm clearance the rotor touches the stator (flagged in the truth; the
//! collision itself is not modelled). A run is a pure function of the
//! configuration and the seed: bit-identical truth for the same pair.
//!
//! ## Modelling decisions
//!
//! 1. Table 2-1's radial stiffness 1548 N/m is both bearings together (774 N/m
//!    each): 1548 N/m on 0.071 kg alone is 23.5 Hz, 1548 per bearing would be 33
//!    Hz, and the measured natural frequency is 22 Hz.
//! 2. l1 = l2 = 12.44 mm (not in the seed): the non-spinning conical mode about the
//!    CM, √(2·774·l²/Ix)/2π, is then 21.998 Hz.
//! 3. l3 = 18 mm, r_f = 0.5 mm (not in the seed): the pivot 5.6 mm below the lower
//!    bearing, a 1 mm ball end.
//! 4. Pivot contact k_p = 5e6 N/m (the Hertz tangent stiffness of that ball end on
//!    steel at 2.58 N is 4.7e6), c_p = 240 N·s/m (ζ = 0.2 on the rotor mass): static
//!    penetration 0.52 µm, ω·h = 0.084 at 100 kHz; [`MbMotor::new`] rejects a
//!    contact, friction or damping rate with ω·h above 0.5.
//! 5. Friction regularisation v_s = 1e-4 m/s: the impulse response slides at mm/s
//!    (Coulomb), the viscous slope's rate is ·h = 0.1. There is no static friction:
//!    a tangential load F below μ·N lets the pivot creep at F·v_s/(μ·N). After a
//!    tap the pivot stops a few µm off centre and creeps back over about half a
//!    second, so the log decrement works on half swings (offset-free).
//! 6. Spin friction radius 12 µm (3π/16 of the 20 µm Hertz patch): 3e-7 N·m.
//! 7. Axial: constant preload plus Earnshaw's −2·k_radial stiffness, through the
//!    CM (the two bearings' axial moments cancel for l1 = l2).
//! 8. System damping lumped at the bearing planes: c_b = 0.677 N·s/m each (ζ =
//!    0.0655); magnetic damper at −4 mm: c_d = 3.75 N·s/m (ζ = 0.1401); both found
//!    by bisection on [`impulse_test`] and fixed in the defaults.
//! 9. The impulse test runs on the standing rotor (the seed's impulse method; at
//!    3840 rpm the gyroscopic coupling splits the mode into 11 Hz backward and 50 Hz
//!    forward whirl). The documented impulse is 3e-4 N·s over 1 ms at the CM: first
//!    peak 30.7 µm at the upper probe.
//! 10. Rated speed 3840 rpm (the seed's 0.1617 N unbalance force is
//!     1e-6·(3840·2π/60)²); Table 2-1's "60.5 Hz" is 3630 rpm, a discrepancy in the
//!     seed. The default drive holds 3840 rpm from the start (no ramp), and the rotor
//!     starts spinning at it.
//! 11. The analysis' run-up starts from rest and ramps at 150 rpm/s (quasi-steady:
//!     40 rpm/s moves the peak by 5 rpm), then holds 3 s.
//!
//! ## What the model gives, against the seed
//!
//! | quantity | model | seed |
//! |---|---|---|
//! | natural frequency, impulse at rest | 22.27 Hz (damper 22.25, feedback 22.42) | ~22 Hz |
//! | damping ratio, passive | 0.0655 | 0.0655 |
//! | damping ratio, magnetic damper | 0.1401 | 0.1401 |
//! | damping ratio, velocity feedback 4 N·s/m | 0.1445 (see below) | (none) |
//! | first critical speed (run-up) | 1660 rpm (damper: 1614) | 1305 rpm |
//! | run-out at 3840 rpm | 18.4 µm | < 75 µm (design target) |
//!
//! The figures above are [`impulse_test`]'s: the rotor axis's x at the upper
//! *probe* plane, seed [`analysis::EXPERIMENT_SEED`] (0x4d42), the first four
//! cycles after the pulse ([`log_decrement`]). `maglev simulate --scenario
//! mb-impulse-controller` and `maglev evaluate --suite mb-motor` run the same
//! loop (sense, answer, apply, advance) and the same [`log_decrement`] on the
//! axis's x at the upper *bearing* plane (the wire truth carries that plane),
//! with the run's seed (1 by default): ζ 0.1466 there. The difference is the
//! probe noise, which the velocity feedback feeds back as force: over seeds
//! 1-30 the scenario's ζ is 0.1452 ± 0.0008 (0.1438 to 0.1468), and seed 0x4d42
//! gives 0.1442 at the bearing plane and 0.1445 at the probe plane, the analysis'
//! figure. The passive and damper figures have no feedback of noise and do not
//! depend on the seed.
//!
//! Started centred at 3840 rpm (the default), the unbalance's start-up transient
//! peaks at 51 µm and settles to 18.4 µm within a second.
//!
//! The measured 22.27 Hz is neither the free conical (22.0 Hz) nor the cylindrical
//! (23.5 Hz) mode: after the tap the pivot's friction holds the shaft bottom, and
//! the rotor rocks about it (stiffness Σk·(l3 + a_i)² less the toppling moment of
//! the axial load, (m·g + Fa)·l3; inertia Ix + m·l3²: 22.25 Hz). For the same
//! reason the damping ratio hardly depends on the impulse (0.0653 at 3 µm to 0.0652
//! at 95 µm first peak; 0.061 only at 180 µm). The critical speed disagrees with
//! the seed: the unbalance response peaks at 1660 rpm, 18 % above the cylindrical
//! mode √(2k/m) = 1410 rpm and 27 % above the seed's 1305 rpm. Below ~1500 rpm the
//! unbalance force (< μ·N = 0.026 N) cannot make the pivot slide, and the stuck
//! rotor's forward whirl (gyroscopically stiffened, critical at 2081 rpm) governs;
//! then the pivot breaks loose and its Coulomb friction damps the whirl. With a
//! frictionless pivot the peak is at 1446 rpm (the cylindrical mode, at 150 rpm/s;
//! 1470 at 300 rpm/s), 108 µm high. Table 2-1 was not bent to reach 1305 rpm.
//!
//! ```text
//! let mut m = MbMotor::new(&MbMotorConfig::default(), seed)?;
//! loop {
//!     let s = m.sense();                 // probes at k·T
//!     m.apply(controller(s.probes_m));   // or m.apply_safe_state()
//!     m.advance();                       // to (k+1)·T
//!     let truth = m.truth();
//! }
//! ```

pub mod analysis;
pub mod config;
pub mod model;
pub mod plant;

pub use analysis::{
    DampingPoint, ImpulseResult, RunupResult, damping_vs_impulse, impulse_test, log_decrement,
    runup,
};
pub use config::MbMotorConfig;
pub use model::{MbMotor, MbSensors, MbTruth};
pub use plant::MbPlant;
