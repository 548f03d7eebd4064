//! The Python controller SDK (`sdk/python`, `maglev_sdk.run`) end to end: the
//! examples in `examples/python` run as `maglev run --controller-cmd` programs with
//! the test environment's interpreter (`MAGLEV_PYTHON`, set by `tests/run`), in
//! lockstep and in realtime, and a controller speaking the wrong command type is
//! refused with both type names.
//!
//! The runs pin processes to cores with SCHED_FIFO where permitted, so they run one
//! at a time (a lock), each in its own iceoryx2 namespace, each with a hard timeout.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use maglev_e2e::scratch_dir;
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The shell command running `script` (relative to the repository) with the test
/// environment's Python.
fn python_cmd(script: &str) -> String {
    maglev_e2e::python_cmd(script).unwrap_or_else(|e| panic!("{e}"))
}

/// `maglev run --json ARGS`: the report (with `run_dir` added), the exit code and
/// how long the run took.
fn maglev_run(args: &[&str]) -> (Value, i32, Duration) {
    let started = Instant::now();
    let (r, code) = maglev_e2e::maglev_run("py", args).unwrap();
    (r, code, started.elapsed())
}

fn log(r: &Value, service: &str) -> String {
    maglev_e2e::run_log(r, service)
}

fn logs(r: &Value) -> String {
    maglev_e2e::run_logs(r)
}

fn no_services_left(ns: &str) {
    let left = maglev_e2e::services_left(ns).unwrap();
    assert!(left.is_none(), "stale iceoryx2 services of {ns}:\n{left:?}");
}

/// The checks every successful run of a Python controller must pass: exit 0,
/// stable, bound as a Python SDK controller, and the controller's row of the report
/// filled from its statistics and HdrHistogram logs.
fn assert_python_controller_ran(r: &Value, code: i32, min_ticks: u64) {
    assert_eq!(code, 0, "exit {}\n{}", r["exit"], logs(r));
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}\n{}", logs(r));
    assert_eq!(r["controller"]["runner"], "python-sdk", "{r:#}");
    assert_eq!(r["controller"]["bound"], Value::Bool(true), "{r:#}");
    let c = &r["services"]["controller"];
    assert_eq!(c["pid"], r["controller"]["pid"], "{c:#}");
    assert!(c["pid"].as_u64().is_some_and(|p| p > 0), "{c:#}");
    let ticks = c["ticks"].as_u64().unwrap_or(0);
    assert!(
        (min_ticks..=5_000).contains(&ticks),
        "controller answered {ticks} frames"
    );
    assert_eq!(c["final_stats"], Value::Bool(true), "{c:#}");
    for k in ["period_jitter_ns", "exec_ns"] {
        let n = c[k]["count"].as_u64().unwrap_or(0);
        assert!(
            n > 0 && n <= ticks,
            "{k} count {n} of {ticks} frames: {c:#}"
        );
        assert!(c[k]["p50"].as_u64().unwrap_or(0) > 0, "{k}: {c:#}");
    }
    let dir = Path::new(r["run_dir"].as_str().unwrap());
    let stats: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("controller.json")).unwrap())
            .unwrap();
    assert_eq!(stats["extra"]["runner"], "python-sdk", "{stats:#}");
    assert_eq!(stats["ticks"], c["ticks"], "{stats:#}");
    assert_eq!(
        stats["period_jitter_ns"]["p99"], c["period_jitter_ns"]["p99"],
        "the stats file and the report (from the .hlog) disagree"
    );
    for f in [
        "controller-jitter.hlog",
        "controller-exec.hlog",
        "controller-jitter.hgrm",
        "controller-exec.hgrm",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    no_services_left(r["namespace"].as_str().unwrap());
}

/// The SDK's interval log keeps every count, packs what is complete, and grows
/// by a fraction of what dicts did (tests/python/check_histogram.py).
#[test]
fn the_python_interval_log_keeps_every_count_in_packed_entries() {
    let py = maglev_e2e::python().unwrap();
    let script = maglev_e2e::repo_root().join("tests/python/check_histogram.py");
    let out = maglev_e2e::run_program(
        &py,
        &[script.to_str().unwrap()],
        &[],
        Duration::from_secs(120),
    )
    .unwrap();
    assert!(
        out.status.success() && out.stdout.starts_with("ok"),
        "{}{}",
        out.stdout,
        out.stderr
    );
}

#[test]
fn the_python_pid_in_lockstep_is_bit_exact_and_reported_like_the_built_in_controller() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = python_cmd("examples/python/pid.py");
    let args = [
        "--mode",
        "lockstep",
        "--duration",
        "0.5",
        "--controller-cmd",
        &cmd,
    ];
    let (a, ca, _) = maglev_run(&args);
    let (b, cb, _) = maglev_run(&args);
    for (r, code) in [(&a, ca), (&b, cb)] {
        assert_python_controller_ran(r, code, 5_000);
        assert_eq!(r["stale_ticks"], 0, "{r:#}");
    }
    let da = a["digest"].as_str().unwrap();
    assert_eq!(da.len(), 64);
    assert_eq!(a["digest"], b["digest"]);
}

#[test]
fn the_python_port_of_the_thesis_pid_matches_the_built_in_one_bit_for_bit() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = python_cmd("examples/python/pid.py");
    // The default scenario (disturbances, gyroscopic compensation) and a reference
    // step (the [controller] reference of the run config).
    let dir = scratch_dir("py-step").unwrap();
    let step = dir.join("step-position.toml");
    std::fs::write(&step, "scenario = \"step-position\"\nduration_s = 0.1\n").unwrap();
    let step = step.to_str().unwrap();
    for scenario in [
        &["--duration", "0.3", "--seed", "3"][..],
        &["--config", step][..],
    ] {
        let base = [&["--mode", "lockstep"][..], scenario].concat();
        let (py, cp, _) = maglev_run(&[&base[..], &["--controller-cmd", &cmd]].concat());
        let (rs, cr, _) = maglev_run(&base);
        assert_eq!((cp, cr), (0, 0), "{scenario:?}\n{}", logs(&py));
        assert_eq!(rs["controller"]["runner"], "builtin");
        assert_eq!(py["controller"]["runner"], "python-sdk");
        assert_eq!(
            py["digest"], rs["digest"],
            "{scenario:?}: the Python PID diverges from the Rust one"
        );
    }
}

#[test]
fn the_python_pid_levitates_the_rotor_in_realtime() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = python_cmd("examples/python/pid.py");
    let (r, code, _) = maglev_run(&["--duration", "0.5", "--controller-cmd", &cmd]);
    assert_eq!(r["mode"], "realtime");
    assert_python_controller_ran(&r, code, 4_500);
    let c = &r["services"]["controller"];
    for k in [
        "sched",
        "priority",
        "mlocked",
        "deadline_misses",
        "overruns",
    ] {
        assert!(!c[k].is_null(), "controller {k} missing: {c:#}");
    }
    assert!(
        r["closed_loop"]["sensor_to_command_ns"]["count"]
            .as_u64()
            .is_some_and(|n| n >= 4_500),
        "{r:#}"
    );
}

#[test]
fn the_python_hover_example_levitates_the_rotor_in_lockstep() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = python_cmd("examples/python/hover.py");
    let (r, code, _) = maglev_run(&[
        "--mode",
        "lockstep",
        "--duration",
        "0.5",
        "--controller-cmd",
        &cmd,
    ]);
    assert_python_controller_ran(&r, code, 5_000);
}

#[test]
fn without_the_logger_the_report_reads_the_python_stats_file() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = python_cmd("examples/python/hover.py");
    let (r, code, _) = maglev_run(&[
        "--mode",
        "lockstep",
        "--duration",
        "0.3",
        "--no-logger",
        "--controller-cmd",
        &cmd,
    ]);
    assert_eq!(code, 0, "exit {}\n{}", r["exit"], logs(&r));
    // The launcher parsed controller.json as the Rust services' stats format.
    let c = &r["services"]["controller"];
    assert_eq!(c["ticks"], 3_000, "{r:#}");
    assert!(c["exec_ns"]["p50"].as_u64().is_some_and(|v| v > 0), "{c:#}");
    assert!(c["mlocked"].is_boolean(), "{c:#}");
}

#[test]
fn a_python_controller_speaking_the_wrong_command_type_is_refused_naming_both_types() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = python_cmd("tests/python/wrong_command_type.py");
    let (r, code, _) = maglev_run(&["--duration", "5", "--controller-cmd", &cmd]);
    assert_eq!(code, 2, "{r:#}\n{}", logs(&r));
    assert!(r["stable"].is_null(), "nothing was simulated: {r:#}");
    // At once: the plant ends on the mismatch, not on its connect timeout.
    let plant = log(&r, "plant");
    assert!(
        plant.contains("contract mismatch") && !plant.contains("no controller announced itself"),
        "{plant}"
    );
    for name in ["maglev::ActuatorCommandV1", "maglev::ActuatorCommandV0"] {
        assert!(
            plant.contains(name),
            "plant.log does not name {name}:\n{plant}"
        );
    }
    let controller = log(&r, "controller");
    assert!(
        controller.contains("/command`") && controller.contains("maglev::ActuatorCommandV0"),
        "{controller}"
    );
    assert_eq!(r["exit"]["controller"]["code"], 2, "{r:#}");
    no_services_left(r["namespace"].as_str().unwrap());
}
