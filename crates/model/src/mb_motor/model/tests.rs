use super::*;

fn motor(cfg: &MbMotorConfig, seed: u64) -> MbMotor {
    match MbMotor::new(cfg, seed) {
        Ok(m) => m,
        Err(e) => unreachable!("{e}"),
    }
}

fn at_rest() -> MbMotorConfig {
    let mut c = MbMotorConfig::default();
    c.initial.spin_rpm = 0.0;
    c.drive.start_rpm = 0.0;
    c.drive.speed_rpm = 0.0;
    c
}

/// At rest, without an impulse, the rotor stays centred on its pivot and the
/// pivot carries m·g + Fa.
#[test]
fn static_equilibrium() {
    let cfg = at_rest();
    let mut m = motor(&cfg, 1);
    let n0 = cfg.rotor.mass_kg * cfg.gravity_m_s2 + cfg.bearings.axial_preload_n;
    let mut worst = 0.0f64;
    for _ in 0..5_000 {
        let s = m.sense();
        assert!(s.probes_m.iter().all(|v| v.abs() <= 5e-7 + 1e-9));
        m.apply_safe_state();
        m.advance();
        let t = m.truth();
        worst = worst.max(t.runout_m).max(t.position_m[2].abs());
        assert!(
            (t.pivot_normal_n - n0).abs() < 0.01 * n0,
            "N = {} vs {n0}",
            t.pivot_normal_n
        );
    }
    eprintln!("static equilibrium over 0.5 s: largest excursion {worst:e} m");
    assert!(worst < 1e-6, "{worst}");
    assert!(m.within_limits());
}

/// The same seed gives bit-identical runs; another seed other probe noise.
#[test]
fn deterministic_for_a_seed() {
    let mut cfg = MbMotorConfig::default();
    cfg.impulse.enabled = true;
    let run = |seed| {
        let mut m = motor(&cfg, seed);
        let mut probes = Vec::new();
        for k in 0..3_000 {
            let s = m.sense();
            probes.push(s.probes_m);
            m.apply([1e-3 * (k as f64 * 0.01).sin(), 0.0]);
            m.advance();
        }
        (m.truth(), probes)
    };
    let (a, pa) = run(7);
    let (b, pb) = run(7);
    let (_, pc) = run(8);
    assert_eq!(a, b);
    assert_eq!(pa, pb);
    assert_ne!(pa, pc);
}

/// At rated speed the unbalance force is the seed's 0.1617 N, along body x.
#[test]
fn unbalance_force_at_rated_speed() {
    let m = motor(&MbMotorConfig::default(), 1);
    let t = m.truth();
    let f = t.unbalance_force_n;
    eprintln!("unbalance force at 3840 rpm: {f:?} N");
    assert!((f[0].hypot(f[1]) - 0.1617).abs() < 5e-4, "{f:?}");
    assert!(f[0] > 0.0 && f[1].abs() < 1e-12);
    assert!((t.spin_rad_s - rpm_to_rad_s(3840.0)).abs() < 1e-9);
}

/// The default machine starts centred at rated speed: the unbalance's start-up
/// transient stays within the 75 µm target and settles to the synchronous
/// run-out; the drive holds the speed against the spin friction.
#[test]
fn default_machine_runs_at_rated_speed_within_limits() {
    let mut m = motor(&MbMotorConfig::default(), 3);
    let mut transient = 0.0f64;
    let mut settled = 0.0f64;
    for k in 0..15_000 {
        let _ = m.sense();
        m.apply_safe_state();
        m.advance();
        assert!(m.within_limits(), "tick {k}: run-out {}", m.runout_m());
        if k < 5_000 {
            transient = transient.max(m.runout_m());
        } else {
            settled = settled.max(m.runout_m());
        }
    }
    let t = m.truth();
    eprintln!(
        "default at 3840 rpm: transient run-out {:.1} µm, settled {:.1} µm, spin {:.2} rpm, drive torque {:e} N·m",
        transient * 1e6,
        settled * 1e6,
        rad_s_to_rpm(t.spin_rad_s),
        t.drive_torque_nm
    );
    assert!(settled < transient && settled < 2.5e-5, "{settled}");
    assert!((rad_s_to_rpm(t.spin_rad_s) - 3840.0).abs() < 0.1);
    assert!(t.safe_state && !t.touching && !t.lifted_off);
}

#[test]
fn actuator_clamps_along_its_direction_and_safe_state_zeroes_it() {
    let mut m = motor(&MbMotorConfig::default(), 1);
    assert!(!m.apply([0.3, 0.0]));
    assert!(m.apply([0.6, 0.8]));
    let t = m.truth();
    assert!((t.actuator_force_n[0] - 0.3).abs() < 1e-12);
    assert!((t.actuator_force_n[1] - 0.4).abs() < 1e-12);
    assert!(t.actuator_clamped && !t.safe_state);
    assert!(!m.apply([f64::NAN, 0.0]));
    let t = m.truth();
    assert_eq!(t.actuator_force_n, [0.0, 0.0]);
    assert!(t.safe_state);
}

#[test]
fn rejects_configs_it_cannot_integrate() {
    let mut c = MbMotorConfig::default();
    c.pivot.stiffness_n_m = 1e9;
    assert!(matches!(
        MbMotor::new(&c, 1),
        Err(ModelError::InvalidConfig(_))
    ));
    let mut c = MbMotorConfig::default();
    c.pivot.slip_speed_m_s = 1e-6;
    assert!(matches!(
        MbMotor::new(&c, 1),
        Err(ModelError::InvalidConfig(_))
    ));
    let mut c = MbMotorConfig::default();
    c.rotor.mass_kg = f64::NAN;
    assert!(matches!(
        MbMotor::new(&c, 1),
        Err(ModelError::InvalidConfig(_))
    ));
    assert!(MbMotor::new(&MbMotorConfig::default(), 1).is_ok());
}

/// With the system damping, the pivot friction and damping and the unbalance
/// off and no drive torque, the spinning rotor, rocking and rattling on its
/// pivot, conserves its mechanical energy.
#[test]
fn conservative_rotor_conserves_energy() {
    let mut c = MbMotorConfig::default();
    c.bearings.damping_n_s_m = 0.0;
    c.pivot.damping_n_s_m = 0.0;
    c.pivot.friction = 0.0;
    c.unbalance.mass_eccentricity_kg_m = 0.0;
    c.drive.gain_nm_s = 0.0;
    c.initial.velocity_m_s = [4e-3, -2e-3, 1e-4];
    c.initial.tilt_rate_rad_s = [0.2, 0.4];
    let mut m = motor(&c, 1);
    let e0 = m.energy_j();
    let t0 = m.truth();
    let spin_e = 0.5 * c.rotor.polar_inertia_kg_m2 * t0.spin_rad_s.powi(2);
    let vib = e0 - spin_e;
    let mut worst = 0.0f64;
    let mut runout = 0.0f64;
    for _ in 0..10_000 {
        m.advance();
        worst = worst.max((m.energy_j() - e0).abs());
        runout = runout.max(m.runout_m());
    }
    let t = m.truth();
    eprintln!(
        "energy over 1 s at 3840 rpm: E0 = {e0:e} J (vibration {vib:e} J), worst |ΔE| = {worst:e} J: {:e} of E0, {:e} of the vibration energy; largest run-out {runout:e} m, pivot N = {} N at the end",
        worst / e0,
        worst / vib,
        t.pivot_normal_n
    );
    assert!(runout > 1e-5, "the rotor really moves: {runout:e}");
    assert!(!t.lifted_off);
    assert!(worst / e0 < 1e-6, "{}", worst / e0);
    // Even against the vibration energy alone (E0 is mostly spin).
    assert!(worst / vib < 1e-6, "{}", worst / vib);
}
