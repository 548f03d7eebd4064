//! `maglev simulate`: the thesis's section 5 reproduced through the real binary.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::Duration;

use maglev_e2e::{run, scratch_dir};
use serde_json::Value;

const T: Duration = Duration::from_secs(300);

fn simulate(args: &[&str]) -> Value {
    let mut full = vec!["simulate", "--json"];
    full.extend_from_slice(args);
    let out = run("maglev", &full, T).unwrap();
    assert!(
        out.status.success(),
        "maglev {full:?} failed:\n{}",
        out.stderr
    );
    serde_json::from_str(&out.stdout).unwrap()
}

fn f(m: &Value, key: &str) -> f64 {
    m[key]
        .as_f64()
        .unwrap_or_else(|| panic!("no number `{key}` in {m}"))
}

fn assert_within_limits(m: &Value) {
    assert_eq!(m["within_limits"], Value::Bool(true), "{m}");
    assert!(f(m, "max_radial_displacement_m") <= 0.002);
    assert!(f(m, "max_tilt_rad") <= 0.0067);
}

#[test]
fn position_step_settles_with_moderate_overshoot() {
    let m = simulate(&["--scenario", "step-position"]);
    assert_within_limits(&m);
    let os = f(&m, "overshoot_pct");
    assert!(os > 0.0 && os < 50.0, "overshoot {os} %");
    let rise = f(&m, "rise_time_s");
    assert!(rise > 0.0 && rise < 0.1, "rise {rise} s");
    let settle = f(&m, "settling_time_s");
    assert!(settle > rise && settle < 0.35, "settling {settle} s");
}

#[test]
fn orientation_step_settles_with_moderate_overshoot() {
    let m = simulate(&["--scenario", "step-orientation"]);
    assert_within_limits(&m);
    let os = f(&m, "overshoot_pct");
    assert!(os > 0.0 && os < 50.0, "overshoot {os} %");
    let settle = f(&m, "settling_time_s");
    assert!(settle > 0.0 && settle < 0.35, "settling {settle} s");
}

#[test]
fn dynamic_environment_stays_within_limits_and_is_deterministic() {
    let a = simulate(&["--scenario", "dynamic-environment", "--seed", "11"]);
    assert_within_limits(&a);
    // The disturbance really moved the rotor (a still rotor would pass trivially).
    assert!(f(&a, "max_radial_displacement_m") > 1e-5, "{a}");
    let b = simulate(&["--scenario", "dynamic-environment", "--seed", "11"]);
    assert_eq!(a["runs"][0]["digest"], b["runs"][0]["digest"]);
    let c = simulate(&["--scenario", "dynamic-environment", "--seed", "12"]);
    assert_ne!(a["runs"][0]["digest"], c["runs"][0]["digest"]);
}

#[test]
fn noise_scenarios_stay_within_limits() {
    for s in ["position-noise", "current-noise"] {
        let m = simulate(&["--scenario", s]);
        assert_within_limits(&m);
        // Thesis Figs. 31-34: the actual position stays within a few µm.
        let r = f(&m, "max_radial_displacement_m");
        assert!(r > 0.0 && r < 1e-5, "{s}: {r} m");
    }
}

#[test]
fn gyro_compensator_cuts_cross_axis_motion() {
    let m = simulate(&["--scenario", "gyro-compensation"]);
    assert_within_limits(&m);
    let r1000 = f(&m, "cross_axis_ratio_1000rpm");
    assert!(r1000 >= 20.0, "1000 rpm ratio {r1000}");
    let r100 = f(&m, "cross_axis_ratio_100rpm");
    assert!(r100 >= 20.0, "100 rpm ratio {r100}");
    assert!(f(&m, "cross_axis_peak_off_1000rpm_rad") > f(&m, "cross_axis_peak_on_1000rpm_rad"));
}

#[test]
fn pseudo_inverse_loses_less_than_the_basic_solution_at_every_sample() {
    let m = simulate(&["--scenario", "allocation"]);
    assert_within_limits(&m);
    assert_eq!(m["pinv_lower_every_sample"], Value::Bool(true), "{m}");
    assert!(f(&m, "loss_pinv_mean_w_per_ohm") < f(&m, "loss_basic_mean_w_per_ohm"));
    assert!(f(&m, "compared_samples") >= 100_000.0);
}

#[test]
fn out_dir_gets_metrics_csv_and_plots() {
    let dir = scratch_dir("simulate-out").unwrap();
    let d = dir.to_str().unwrap();
    let m = simulate(&["--scenario", "step-position", "--out", d]);
    let metrics: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["runs"][0]["digest"], m["runs"][0]["digest"]);
    let csv = std::fs::read_to_string(dir.join("main.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("t_s,x_m,y_m,z_m,theta_x_rad"));
    let cols = header.split(',').count();
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 4000, "one row per tick of 0.4 s at 10 kHz");
    assert!(rows.iter().all(|r| r.split(',').count() == cols));
    for png in ["main-pose.png", "step-response.png"] {
        let bytes = std::fs::read(dir.join(png)).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{png} is not a PNG"
        );
        assert!(bytes.len() > 20_000, "{png} is suspiciously small");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn any_scenario_file_works_and_bad_input_is_explained() {
    let dir = scratch_dir("scenario-file").unwrap();
    let path = dir.join("custom.toml");
    std::fs::write(
        &path,
        "name = \"custom\"\nduration_s = 0.05\n[plant.initial]\nposition_m = [0.0005, 0.0, 0.0]\n",
    )
    .unwrap();
    let m = simulate(&["--scenario", path.to_str().unwrap()]);
    assert_eq!(m["scenario"], "custom");
    assert!(f(&m, "max_radial_displacement_m") >= 0.0005);

    let out = run("maglev", &["simulate", "--scenario", "no-such-scenario"], T).unwrap();
    assert!(!out.status.success());
    assert!(
        out.stderr.contains("unknown scenario") && out.stderr.contains("step-position"),
        "{}",
        out.stderr
    );

    std::fs::write(
        &path,
        "name = \"bad\"\nduration_s = 1.0\n[plant]\nmass = 3\n",
    )
    .unwrap();
    let out = run(
        "maglev",
        &["simulate", "--scenario", path.to_str().unwrap()],
        T,
    )
    .unwrap();
    assert!(!out.status.success());
    assert!(out.stderr.contains("mass"), "{}", out.stderr);
    let _ = std::fs::remove_dir_all(&dir);
}
