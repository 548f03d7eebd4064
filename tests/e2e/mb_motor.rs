//! The second machine, the passive magnetic-bearing motor of seed 000, through the
//! same harness as the cone machine: `maglev simulate` of its scenarios (the seed's
//! figures), `maglev run --config deploy/mb-motor.toml` as three processes in
//! lockstep (the digest equal to the in-process loop's, replay bit-exact), and a
//! controller of the other machine refused naming both machines.
//!
//! The processes run one at a time (a lock), each in its own namespace and output
//! folder, with hard timeouts. The assertions are on the physics and the verdicts,
//! never on timing.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::Mutex;
use std::time::Duration;

use maglev_e2e::{bin_dir, run};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn simulate(scenario: &str, extra: &[&str]) -> Value {
    let mut args = vec!["simulate", "-s", scenario, "--json"];
    args.extend_from_slice(extra);
    let out = run("maglev", &args, Duration::from_secs(120)).unwrap();
    assert!(out.status.success(), "{}{}", out.stdout, out.stderr);
    serde_json::from_str(&out.stdout).unwrap()
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("{k} missing or not a number in {v}"))
}

/// The seed's impulse method: 22 Hz and ζ 0.0655 passive, 0.1401 with the magnetic
/// damper, and at least 0.14 with the velocity-feedback controller; the impulse
/// stays within the run-out target.
#[test]
fn impulse_scenarios_give_the_seeds_frequency_and_damping() {
    let within = |v: f64, aim: f64, tol: f64| (v - aim).abs() <= tol * aim;
    let p = simulate("mb-impulse", &[]);
    assert!(within(f(&p, "natural_frequency_hz"), 22.0, 0.10), "{p}");
    assert!(within(f(&p, "damping_ratio"), 0.0655, 0.10), "{p}");
    assert_eq!(p["within_limits"], true, "{p}");
    let d = simulate("mb-impulse-damper", &[]);
    assert!(within(f(&d, "natural_frequency_hz"), 22.0, 0.10), "{d}");
    assert!(within(f(&d, "damping_ratio"), 0.1401, 0.10), "{d}");
    let c = simulate("mb-impulse-controller", &[]);
    assert!(f(&c, "damping_ratio") >= 0.14, "{c}");
    assert!(within(f(&c, "natural_frequency_hz"), 22.0, 0.10), "{c}");
    // The controller adds damping: more than the passive machine's, by far.
    assert!(f(&c, "damping_ratio") > 2.0 * f(&p, "damping_ratio"));
    // The list names each scenario's machine.
    let out = run("maglev", &["scenarios"], Duration::from_secs(30)).unwrap();
    assert!(out.status.success(), "{}", out.stderr);
    let line = out
        .stdout
        .lines()
        .find(|l| l.starts_with("mb-runup"))
        .unwrap();
    assert!(line.contains("mb-motor"), "{line}");
    assert!(
        out.stdout
            .lines()
            .any(|l| l.starts_with("step-position") && l.contains("cone"))
    );
}

/// The run-up passes a critical speed (a peak of the unbalance response below the
/// rated speed) and the run-out at rated speed is within the 75 µm target.
#[test]
fn a_run_up_passes_the_critical_speed_and_runs_out_within_the_target() {
    let r = simulate("mb-runup", &[]);
    let crit = f(&r, "critical_speed_rpm");
    assert!(crit > 500.0 && crit < 3500.0, "{r}");
    // Resonance: the peak is well above the run-out at rated speed.
    assert!(f(&r, "peak_runout_m") > 1.5 * f(&r, "max_runout_m"), "{r}");
    assert!(f(&r, "max_runout_m") < 75e-6, "{r}");
    assert_eq!(r["within_limits"], true, "{r}");
}

/// Three processes in lockstep give the in-process digest; the recording replays
/// bit-exact through the built-in controller in process and as a process; the
/// report judges the MB motor's own excursions.
#[test]
fn three_processes_in_lockstep_match_the_in_process_loop_and_replay() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (r, code) = maglev_e2e::maglev_run(
        "mb-lockstep",
        &[
            "--config",
            "deploy/mb-motor.toml",
            "--mode",
            "lockstep",
            "--duration",
            "0.5",
        ],
    )
    .unwrap();
    assert_eq!(code, 0, "{}", maglev_e2e::run_logs(&r));
    assert_eq!(r["stable"], true, "{r:#}");
    assert_eq!(r["model"], "mb-motor");
    let names: Vec<&str> = r["excursions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["max_runout_m", "max_radial_displacement_m"]);
    let runout = r["max_runout_m"].as_f64().unwrap();
    assert!(
        runout > 1e-6 && runout < 75e-6,
        "the impulse moved the rotor: {runout}"
    );
    assert_eq!(r["limits"]["max_runout_m"], 7.5e-5);
    let dir = r["run_dir"].as_str().unwrap().to_string();
    let plant: Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{dir}/plant.json")).unwrap())
            .unwrap();
    let digest = plant["extra"]["digest"].as_str().unwrap().to_string();
    let inproc = simulate("mb-impulse-controller", &["--duration", "0.5"]);
    assert_eq!(inproc["digest"], digest.as_str(), "{inproc}");
    for extra in [&[][..], &["--process"][..]] {
        let mut args = vec!["replay", dir.as_str(), "--json"];
        args.extend_from_slice(extra);
        let out = run("maglev", &args, Duration::from_secs(120)).unwrap();
        assert_eq!(out.status.code(), Some(0), "{}{}", out.stdout, out.stderr);
        let o: Value = serde_json::from_str(&out.stdout).unwrap();
        assert_eq!(o["reproduced"], 5000, "{o}");
        assert_eq!(o["commands"], 5000, "{o}");
    }
}

/// A controller of the cone machine started against the MB motor's plant stops at
/// the streams and says which machine each side is for; the run fails (exit 2).
#[test]
fn a_controller_of_the_other_machine_is_refused_naming_both() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let lqr = bin_dir().join("maglev-lqr");
    assert!(lqr.is_file(), "build the workspace's binaries first");
    let cmd = format!("'{}'", lqr.display());
    let (r, code) = maglev_e2e::maglev_run(
        "mb-wrong",
        &[
            "--config",
            "deploy/mb-motor.toml",
            "--mode",
            "lockstep",
            "--duration",
            "0.2",
            "--controller-cmd",
            &cmd,
        ],
    )
    .unwrap();
    assert_eq!(code, 2, "{r:#}");
    let log = maglev_e2e::run_log(&r, "controller");
    assert!(
        log.contains(
            "this process is for the cone machine, the plant simulates the mb-motor machine"
        ),
        "{log}"
    );
    assert_ne!(r["stable"], true);
}

/// A Python controller of the MB motor (`examples/python/mb_damper.py` on the SDK,
/// speaking `MbSensorFrame`/`MbDamperCommand`) drives the plant in lockstep, and
/// its recording replays bit-exact through it.
#[test]
fn a_python_controller_of_the_mb_motor_runs_and_replays() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = maglev_e2e::python_cmd("examples/python/mb_damper.py").unwrap();
    let (r, code) = maglev_e2e::maglev_run(
        "mb-python",
        &[
            "--config",
            "deploy/mb-motor.toml",
            "--mode",
            "lockstep",
            "--duration",
            "0.3",
            "--controller-cmd",
            &cmd,
        ],
    )
    .unwrap();
    assert_eq!(code, 0, "{}", maglev_e2e::run_logs(&r));
    assert_eq!(r["stable"], true, "{r:#}");
    assert_eq!(r["controller"]["runner"], "python-sdk", "{r:#}");
    let dir = r["run_dir"].as_str().unwrap().to_string();
    let out = run(
        "maglev",
        &["replay", &dir, "--json", "--controller-cmd", &cmd],
        Duration::from_secs(120),
    )
    .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}{}", out.stdout, out.stderr);
    let o: Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(o["reproduced"], 3000, "{o}");
}
