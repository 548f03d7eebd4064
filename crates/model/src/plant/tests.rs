use super::*;
use crate::config::PlantConfig;
use crate::worst;

#[test]
fn rejects_configs_that_would_panic_or_hang_the_loop() {
    let mut c = PlantConfig::default();
    c.sensor_noise.high_frequency_hz = f64::INFINITY;
    assert!(matches!(
        Plant::new(&c, 1),
        Err(ModelError::InvalidConfig(_))
    ));
    let mut c = PlantConfig::default();
    c.disturbance.variation_hz = f64::NAN;
    assert!(matches!(
        Plant::new(&c, 1),
        Err(ModelError::InvalidConfig(_))
    ));
    let mut c = PlantConfig::default();
    c.geometry.current_density_a_mm2 = -1.0;
    assert!(matches!(
        Plant::new(&c, 1),
        Err(ModelError::InvalidConfig(_))
    ));
    assert!(Plant::new(&PlantConfig::default(), 1).is_ok());
}

fn plant(cfg: &PlantConfig, seed: u64) -> Plant {
    match Plant::new(cfg, seed) {
        Ok(p) => p,
        Err(e) => unreachable!("{e}"),
    }
}

#[test]
fn unsupported_rotor_falls_under_gravity_without_backup_bearings() {
    let mut cfg = PlantConfig::default();
    cfg.touchdown.enabled = false;
    let mut p = plant(&cfg, 1);
    for _ in 0..1000 {
        p.apply_safe_state();
        p.advance();
    }
    // 0.1 s free fall: z = −g t²/2
    let z = p.truth().position_m[2];
    assert!((z + 0.5 * 9.81 * 0.01).abs() < 1e-9, "z = {z}");
    assert_eq!(p.truth().stale_ticks, 1000);
    assert_eq!(p.contact(), ContactStats::default());
}

/// Runs `ticks` periods in the safe state; returns the largest distance of a
/// bearing plane from the axis (m; above the clearance is penetration), the
/// largest tilt (rad), and whether every truth sample was finite.
fn release(p: &mut Plant, ticks: u32) -> (f64, f64, bool) {
    let (mut radial, mut tilt, mut finite) = (0.0f64, 0.0f64, true);
    let clearance = p.config().touchdown.radial_clearance_m;
    for _ in 0..ticks {
        p.apply_safe_state();
        p.advance();
        let g = p.bearing_gaps();
        radial = worst(radial, worst(clearance - g[0], clearance - g[1]));
        tilt = worst(tilt, p.tilt_magnitude());
        finite &= truth_is_finite(&p.truth());
    }
    (radial, tilt, finite)
}

#[test]
fn unsupported_rotor_lands_and_rests_on_the_lower_axial_bearing() {
    let mut p = plant(&PlantConfig::default(), 1);
    let (_, _, finite) = release(&mut p, 10_000);
    let t = p.truth();
    let (z, vz) = (t.position_m[2], t.velocity_m_s[2]);
    let c = p.contact();
    eprintln!("after 1 s: z = {z:e} m, vz = {vz:e} m/s, {c:?}");
    assert!(finite);
    assert!((-2.1e-3..=-2e-3).contains(&z), "z = {z}");
    // Static penetration m·g/k = 16.7 µm.
    assert!((z + 2e-3 + 17.0 * 9.81 / 1e7).abs() < 1e-7, "z = {z}");
    assert!(vz.abs() < 1e-3, "vz = {vz}");
    assert!(
        c.in_contact && c.contacts >= 1 && c.contact_ticks > 0,
        "{c:?}"
    );
    assert!(c.contact_ticks < 10_000);
    // Still flagged: the resting rotor is beyond the axial limit.
    assert_ne!(t.flags & PLANT_FLAG_OUT_OF_LIMITS, 0);
}

#[test]
fn rotor_pushed_sideways_stays_within_the_radial_clearance() {
    let mut cfg = PlantConfig::default();
    cfg.initial.velocity_m_s = [0.1, 0.0, 0.0];
    let mut p = plant(&cfg, 1);
    let (radial, tilt, finite) = release(&mut p, 10_000);
    let c = p.contact();
    eprintln!(
        "pushed sideways: max radial at the planes {radial:e} m, max tilt {tilt:e} rad, \
         final gaps {:?}, {c:?}",
        p.bearing_gaps()
    );
    assert!(finite);
    assert!(radial < 2.5e-3, "radial {radial}");
    assert!(radial > 2e-3, "it must have hit the radial bearing");
    assert!(c.contacts >= 1);
}

/// Known physics, not a defect: a spinning rotor left on a sliding backup bearing
/// is driven into dry-friction backward whirl (the contact friction pushes the
/// journal against its spin), after a time that shrinks with μ; the whirl grows
/// until the journal rolls, so its orbit stays below the rolling limit
/// δ·(clearance + δ) = m·(ω·r_j)²/k.
#[test]
fn high_friction_drives_a_bounded_backward_whirl() {
    let mut cfg = PlantConfig::default();
    cfg.initial.velocity_m_s = [0.1, 0.0, 0.0];
    cfg.touchdown.friction = 0.1;
    let mut p = plant(&cfg, 1);
    let (radial, tilt, finite) = release(&mut p, 20_000);
    let t = p.truth();
    let (x, v) = (t.position_m, t.velocity_m_s);
    let orbit = x[0] * v[1] - x[1] * v[0];
    let td = &cfg.touchdown;
    let c = td.radial_clearance_m;
    let surface = p.spin_rate() * td.journal_radius_m;
    let b = 17.0 * surface * surface / td.stiffness_n_m;
    let rolling = 0.5 * (-c + (c * c + 4.0 * b).sqrt());
    eprintln!(
        "μ = 0.1: max radial {radial:e} m, max tilt {tilt:e} rad, orbit (x × v)_z \
         {orbit:e} m²/s, rolling-limit penetration {rolling:e} m"
    );
    assert!(finite);
    assert!(radial > c + 1e-3, "no whirl: radial {radial}");
    assert!(
        radial < c + rolling,
        "radial {radial} beyond the rolling limit"
    );
    assert!(orbit < 0.0, "the whirl must be backward (against the spin)");
}

#[test]
fn tilting_rotor_is_caught_by_the_radial_bearings() {
    // Without gravity only the radial bearings act; 2 rad/s of tilt rate gives a
    // 14 mrad nutation at 1000 rpm, twice the 6.7 mrad the planes allow.
    let mut cfg = PlantConfig {
        gravity_m_s2: 0.0,
        ..PlantConfig::default()
    };
    cfg.initial.tilt_rate_rad_s = [2.0, 0.0];
    let mut p = plant(&cfg, 1);
    let (radial, tilt, finite) = release(&mut p, 10_000);
    let c = p.contact();
    eprintln!(
        "tilting: max radial at the planes {radial:e} m, max tilt {tilt:e} rad, \
         final gaps {:?}, {c:?}",
        p.bearing_gaps()
    );
    assert!(finite);
    assert!(radial > 2e-3, "it must have hit the radial bearings");
    assert!(tilt < 8e-3, "tilt {tilt}");
    assert!(c.contacts >= 1);
}

#[test]
fn friction_brakes_the_spin_on_the_thrust_bearing() {
    let mut cfg = PlantConfig::default();
    cfg.drive.speed_gain_nm_s = 0.0;
    let mut p = plant(&cfg, 1);
    let w0 = p.spin_rate();
    let (_, _, finite) = release(&mut p, 10_000);
    let w1 = p.spin_rate();
    // ∫N dt = m·g·T (the rotor starts and ends at rest axially), so the spin loses
    // μ·r_a·m·g·T/Iz = 0.531 rad/s in T = 1 s.
    let td = &cfg.touchdown;
    let expected = td.friction * td.thrust_radius_m * 17.0 * 9.81 * 1.0 / 1.57;
    eprintln!("spin {w0} → {w1} rad/s, expected loss {expected}");
    assert!(finite);
    assert!(w1 < w0);
    assert!(
        ((w0 - w1) - expected).abs() < 0.02 * expected,
        "{w0} → {w1}"
    );
}

#[test]
fn levitated_rotor_is_bit_identical_with_and_without_backup_bearings() {
    let run = |enabled: bool| {
        let mut cfg = PlantConfig {
            gravity_m_s2: 0.0,
            ..PlantConfig::default()
        };
        cfg.touchdown.enabled = enabled;
        // Drifting and wobbling, but inside the clearance for the whole run.
        cfg.initial.position_m = [1e-4, -2e-4, 3e-4];
        cfg.initial.velocity_m_s = [1e-3, 0.0, -1e-3];
        cfg.initial.tilt_rate_rad_s = [0.1, -0.05];
        let mut p = plant(&cfg, 1);
        let cmd = ActuatorCommand {
            control_currents_a: [1e-4, -2e-4, 0.0, 5e-5, 0.0, 0.0],
            ..ActuatorCommand::default()
        };
        for _ in 0..5000 {
            p.apply(&cmd);
            p.advance();
        }
        assert!(p.bearing_gaps().iter().all(|g| *g > 0.0));
        (*p.state(), p.truth(), p.contact())
    };
    let (on, off) = (run(true), run(false));
    assert_eq!(on.0, off.0);
    assert_eq!(on.1, off.1);
    assert_eq!(on.2, ContactStats::default());
}

#[test]
fn axial_imbalance_balances_gravity() {
    let cfg = PlantConfig::default();
    let mut p = plant(&cfg, 1);
    let dip = cfg.rotor.mass_kg * cfg.gravity_m_s2 / p.stator().axial_n_per_a;
    let cmd = ActuatorCommand {
        axial_imbalance_a: dip,
        ..ActuatorCommand::default()
    };
    for _ in 0..1000 {
        p.apply(&cmd);
        p.advance();
    }
    assert!(p.truth().position_m[2].abs() < 1e-12);
    assert!((p.spin_rate() - rpm_to_rad_s(1000.0)).abs() < 1e-9);
}

#[test]
fn sensors_see_the_pose() {
    let mut cfg = PlantConfig::default();
    cfg.initial.position_m = [1e-4, -2e-4, 3e-4];
    cfg.initial.tilt_rad = [1e-3, -2e-3];
    let mut p = plant(&cfg, 1);
    let f = p.sense();
    let hp = cfg.sensors.radial_spacing_m;
    // Eq. 21 (the axial reading carries the second-order hz·(1 − cos θ) ≈ 0.9 µm)
    assert!(((f.upper_x_m + f.lower_x_m) / 2.0 - 1e-4).abs() < 1e-9);
    assert!(((f.upper_y_m + f.lower_y_m) / 2.0 + 2e-4).abs() < 1e-9);
    assert!((f.axial_z_m + cfg.sensors.axial_offset_m - 3e-4).abs() < 1e-6);
    // Eq. 22
    assert!(((f.lower_y_m - f.upper_y_m) / hp - 1e-3).abs() < 1e-8);
    assert!(((f.upper_x_m - f.lower_x_m) / hp + 2e-3).abs() < 1e-8);
}

#[test]
fn disturbances_and_noise_are_seeded_and_bounded() {
    let mut cfg = PlantConfig::default();
    cfg.disturbance.force_amplitude_n = 83.0;
    cfg.disturbance.torque_amplitude_nm = 41.0;
    cfg.sensor_noise.low_amplitude_m = 1.5e-6;
    cfg.sensor_noise.high_amplitude_m = 1.5e-6;
    let run = |seed| {
        let mut p = plant(&cfg, seed);
        let mut out = Vec::new();
        let mut fmax = 0.0f64;
        for _ in 0..2000 {
            let f = p.sense();
            p.apply_safe_state();
            p.advance();
            let t = p.truth();
            fmax = fmax.max(t.disturbance_force_n[0].abs());
            assert!(t.disturbance_torque_nm[1].abs() <= 41.0);
            out.push((f.upper_x_m, t.disturbance_force_n[0]));
        }
        (out, fmax)
    };
    let (a, fmax) = run(5);
    assert_eq!(a, run(5).0);
    assert_ne!(a, run(6).0);
    assert!(fmax <= 83.0 && fmax > 10.0, "fmax {fmax}");
}
