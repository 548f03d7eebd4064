//! The design and the controller against the linear and the full model.

use super::*;
use maglev_controller::{Axis, ReferenceStep};
use maglev_plant::Stator;
use maglev_plant::config::MachineGeometry;

fn ctl(cfg: &ControllerConfig) -> LqrController {
    match LqrController::new(cfg, &LqrConfig::default()) {
        Ok(c) => c,
        Err(e) => unreachable!("{e}"),
    }
}

fn stator() -> Stator {
    match Stator::nominal(&MachineGeometry::default()) {
        Ok(s) => s,
        Err(e) => unreachable!("{e}"),
    }
}

fn centred(tick: u64) -> SensorFrame {
    SensorFrame {
        tick,
        sim_time_ns: tick * 100_000,
        axial_z_m: -0.35,
        rotor_speed_rad_s: 1000.0 * std::f64::consts::PI / 30.0,
        ..SensorFrame::default()
    }
}

#[test]
fn riccati_of_a_scalar_system_is_the_golden_ratio() {
    let one = DMatrix::from_element(1, 1, 1.0);
    let r = dare(&one, &one, &one, &one, "scalar").unwrap();
    let phi = 0.5 * (1.0 + 5f64.sqrt());
    assert!((r.p[(0, 0)] - phi).abs() < 1e-12, "{}", r.p[(0, 0)]);
    assert!((r.k[(0, 0)] - phi / (1.0 + phi)).abs() < 1e-12);
}

#[test]
fn riccati_solution_satisfies_the_equation() {
    let c = ctl(&ControllerConfig::default());
    let d = c.design();
    assert!(
        d.iterations
            .iter()
            .all(|&n| n > 1 && n < MAX_RICCATI_ITERATIONS)
    );
    // Translation: check the residual of the DARE for the defaults.
    let (ac, bc) = translation_model(17.0);
    let (ad, bd) = discretise(&ac, &bc, 1e-4);
    let (a, b) = with_integrators(
        &ad.view((0, 0), (2, 2)).into_owned(),
        &bd.view((0, 0), (2, 1)).into_owned(),
        1,
        1e-4,
    );
    let w = TranslationWeights::default();
    let q = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
        1.0 / (w.error_m * w.error_m),
        1.0 / (w.velocity_m_s * w.velocity_m_s),
        1.0 / (w.integral_m_s * w.integral_m_s),
    ]));
    let r = DMatrix::from_element(1, 1, 1.0 / (w.force_n * w.force_n));
    let sol = dare(&a, &b, &q, &r, "test").unwrap();
    let p = &sol.p;
    let s = (&r + b.transpose() * p * &b).try_inverse().unwrap();
    let rhs = &q + a.transpose() * p * &a - a.transpose() * p * &b * s * b.transpose() * p * &a;
    let rel = (&rhs - p).amax() / p.amax();
    assert!(rel < 1e-9, "relative DARE residual {rel:e}");
    assert!((sol.k[(0, 0)] - d.position_gain[0]).abs() < 1e-6 * d.position_gain[0]);
}

#[test]
fn the_default_design_is_stable_and_within_the_output_limits() {
    let cfg = ControllerConfig::default();
    let c = ctl(&cfg);
    let d = c.design();
    // A 1 mm position step and a 3 mrad tilt step ask less than the limits at once.
    assert!(
        d.position_gain[0] * 1e-3 < cfg.force_limit_n,
        "{:?}",
        d.position_gain
    );
    assert!(
        d.tilt_gain[0][0] * 3e-3 < cfg.torque_limit_nm,
        "{:?}",
        d.tilt_gain
    );
    for p in d
        .position_poles
        .iter()
        .chain(&d.tilt_poles)
        .chain(&d.position_observer_poles)
        .chain(&d.tilt_observer_poles)
    {
        assert!(p.re_per_s < 0.0, "{p:?}");
    }
    // The tilt design is symmetric under the gyroscopic rotation (θx, θy) →
    // (θy, −θx): τy's own-axis gain equals τx's.
    let t = d.tilt_gain;
    assert!((t[0][0] - t[1][1]).abs() < 1e-6 * t[0][0]);
    assert!((t[0][1] + t[1][0]).abs() < 1e-6 * t[0][0]);
}

#[test]
fn centred_rotor_gets_gravity_feedforward_only() {
    let mut c = ctl(&ControllerConfig::default());
    let cmd = c.step(&centred(0));
    assert!(cmd.control_currents_a.iter().all(|v| v.abs() < 1e-12));
    let fz = cmd.axial_imbalance_a * stator().axial_n_per_a;
    assert!((fz - 17.0 * 9.81).abs() < 1e-9, "Fz {fz}");
    assert_eq!(cmd.status, 0);
    assert_eq!(cmd.controller_id, 1);
}

#[test]
fn displacement_is_pushed_back() {
    let mut c = ctl(&ControllerConfig::default());
    let frame = SensorFrame {
        upper_x_m: 1e-4,
        lower_x_m: 1e-4,
        ..centred(0)
    };
    let cmd = c.step(&frame);
    let (f, t) = stator().wrench(&cmd.control_currents_a.into(), 0.0, 0.0);
    assert!(f.x < -1.0, "Fx {}", f.x);
    assert!(f.y.abs() < 1e-9 && t.x.abs() < 1e-9 && t.y.abs() < 1e-9);
    // A positive θx (lower_y > upper_y) gets a negative τx.
    let mut c = ctl(&ControllerConfig::default());
    let frame = SensorFrame {
        upper_y_m: -3e-4,
        lower_y_m: 3e-4,
        ..centred(0)
    };
    let cmd = c.step(&frame);
    let (_, t) = stator().wrench(&cmd.control_currents_a.into(), 0.0, 0.0);
    assert!(t.x < -1.0, "τx {}", t.x);
}

#[test]
fn a_large_error_saturates_and_the_current_limit_is_reported() {
    let mut c = match LqrController::new(
        &ControllerConfig {
            current_limit_a: 1.0,
            ..ControllerConfig::default()
        },
        &LqrConfig::default(),
    ) {
        Ok(c) => c,
        Err(e) => unreachable!("{e}"),
    };
    let frame = SensorFrame {
        upper_x_m: 3e-3,
        lower_x_m: 3e-3,
        ..centred(0)
    };
    let cmd = c.step(&frame);
    assert!(cmd.status & status::SATURATED != 0);
    assert!(cmd.status & status::CURRENT_LIMITED != 0);
    let peak = cmd
        .control_currents_a
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    assert!((peak - 1.0).abs() < 1e-12);
    assert!(c.internals.wrench_ref[0].abs() <= 2.0 * 17.0 * 9.81 + 1e-9);
}

#[test]
fn bad_frame_holds_last_command() {
    let mut c = ctl(&ControllerConfig::default());
    let first = c.step(&centred(0));
    let bad = SensorFrame {
        upper_x_m: f64::NAN,
        ..centred(1)
    };
    let cmd = c.step(&bad);
    assert!(cmd.status & status::BAD_INPUT != 0);
    assert_eq!(cmd.control_currents_a, first.control_currents_a);
    assert_eq!(cmd.tick, 1);
}

#[test]
fn reset_replays_the_same_commands() {
    let mut c = ctl(&ControllerConfig::default());
    let frames: Vec<SensorFrame> = (0..50)
        .map(|k| SensorFrame {
            upper_x_m: 1e-5 * k as f64,
            lower_y_m: -2e-6 * k as f64,
            ..centred(k)
        })
        .collect();
    let a: Vec<_> = frames.iter().map(|f| c.step(f)).collect();
    c.reset();
    let b: Vec<_> = frames.iter().map(|f| c.step(f)).collect();
    assert_eq!(a, b);
}

#[test]
fn the_observers_track_the_true_rates_under_disturbances() {
    let s = match maglev_sim::scenario::Scenario::resolve("dynamic-environment") {
        Ok(s) => s,
        Err(e) => unreachable!("{e}"),
    };
    let spec = &s.runs[0];
    let mut plant = maglev_plant::Plant::new(&spec.plant, 3).unwrap();
    let mut c = ctl(&spec.controller);
    let (mut err2, mut sig2) = ([0.0f64; 5], [0.0f64; 5]);
    let mut tilt = plant.truth().tilt_rad;
    for k in 0..5000 {
        let f = plant.sense();
        let cmd = c.step(&f);
        plant.apply(&cmd);
        plant.advance();
        // After a step the estimates are predictions for the next tick. The tilt
        // rates are not the world angular velocity (that holds the spin on the
        // tilted axis too): difference the true tilt.
        let t = plant.truth();
        let prev = std::mem::replace(&mut tilt, t.tilt_rad);
        if k < 500 {
            continue;
        }
        let dt = 1e-4;
        let v = t.velocity_m_s;
        let truth = [
            v[0],
            v[1],
            v[2],
            (t.tilt_rad[0] - prev[0]) / dt,
            (t.tilt_rad[1] - prev[1]) / dt,
        ];
        let est = c.estimated_rates();
        for i in 0..5 {
            err2[i] += (est[i] - truth[i]).powi(2);
            sig2[i] += truth[i].powi(2);
        }
    }
    for i in 0..5 {
        let rel = (err2[i] / sig2[i]).sqrt();
        eprintln!("axis {i}: rms rate error {rel:.4} of the rms rate");
        assert!(
            rel < 0.08,
            "axis {i}: rms rate error {rel:.3} of the rms rate"
        );
    }
}

#[test]
fn lqr_table_parses_with_defaults_and_refuses_unknown_keys() {
    let t: toml::Table = toml::from_str(
        "[lqr]\nrotor_speed_rpm = 100.0\n[lqr.tilt]\nerror_rad = 0.001\nrate_rad_s = inf\n",
    )
    .unwrap();
    let c = LqrConfig::from_table(&t).unwrap();
    assert_eq!(c.rotor_speed_rpm, 100.0);
    assert_eq!(c.tilt.error_rad, 0.001);
    assert!(c.tilt.rate_rad_s.is_infinite());
    assert_eq!(c.position, TranslationWeights::default());
    assert!(LqrController::new(&ControllerConfig::default(), &c).is_ok());
    let bad: toml::Table = toml::from_str("[lqr]\nrotor_speed = 100.0\n").unwrap();
    assert!(matches!(
        LqrConfig::from_table(&bad),
        Err(LqrError::InvalidConfig(_))
    ));
    assert_eq!(
        LqrConfig::from_table(&toml::Table::new()).unwrap(),
        LqrConfig::default()
    );
    let neg = LqrConfig {
        position: TranslationWeights {
            force_n: -1.0,
            ..TranslationWeights::default()
        },
        ..LqrConfig::default()
    };
    assert!(matches!(
        LqrController::new(&ControllerConfig::default(), &neg),
        Err(LqrError::InvalidConfig(_))
    ));
}

#[test]
fn follows_a_reference_step_in_the_closed_loop() {
    let s = match maglev_sim::scenario::Scenario::resolve("step-position") {
        Ok(s) => s,
        Err(e) => unreachable!("{e}"),
    };
    let spec = &s.runs[0];
    let mut c = ctl(&spec.controller);
    let r = maglev_sim::closed_loop::run_closed_loop_with("lqr", &spec.plant, &mut c, 1, 4000, 0)
        .unwrap();
    assert!(r.within_limits);
    let x = r.pose.last().map(|p| p[0]).unwrap_or(f64::NAN);
    assert!((x - 1e-3).abs() < 2e-5, "x after 0.4 s: {x}");
}

#[test]
fn follows_a_tilt_step_at_another_speed_than_designed() {
    let s = match maglev_sim::scenario::Scenario::resolve("step-orientation") {
        Ok(s) => s,
        Err(e) => unreachable!("{e}"),
    };
    let spec = &s.runs[0];
    let mut plant = spec.plant;
    plant.drive.speed_rpm = 300.0;
    let mut c = ctl(&spec.controller);
    let r =
        maglev_sim::closed_loop::run_closed_loop_with("lqr", &plant, &mut c, 1, 4000, 0).unwrap();
    assert!(r.within_limits);
    let th = r.pose.last().map(|p| p[3]).unwrap_or(f64::NAN);
    assert!((th - 3e-3).abs() < 6e-5, "θx after 0.4 s: {th}");
}

#[test]
fn reference_steps_are_followed_on_the_right_axis() {
    let cfg = ControllerConfig {
        reference: Reference {
            pose: [0.0; 5],
            steps: vec![ReferenceStep {
                at_s: 0.0,
                axis: Axis::Y,
                value: 1e-4,
            }],
        },
        ..ControllerConfig::default()
    };
    let mut c = ctl(&cfg);
    let cmd = c.step(&centred(0));
    let (f, _) = stator().wrench(&cmd.control_currents_a.into(), 0.0, 0.0);
    assert!(f.y > 1.0 && f.x.abs() < 1e-9, "F {f:?}");
}
