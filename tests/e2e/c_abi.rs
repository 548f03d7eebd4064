//! The C ABI runner (`libmaglev_c.so`, `sdk/c/maglev_controller.h`) end to end:
//! the C and C++ examples, compiled here with `cc`/`c++` against the workspace's
//! library, run as `maglev run --controller-cmd` programs. The C ports of the
//! built-in laws (the thesis PID, the MB motor's damper) are bit-exact with them
//! in lockstep; the C PID and the C++ hover levitate the rotor in realtime; a C
//! controller that fails (its step or setup callback returns an error code, it
//! was built against another contract, it has no step) is stopped, naming why.
//!
//! The realtime runs take SCHED_FIFO where permitted, so every run of this file
//! goes one at a time (a lock), each in its own iceoryx2 namespace, each with a
//! hard timeout.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};

use maglev_e2e::{compile_controller, run_log, run_logs, scratch_dir};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// `maglev run --json ARGS`, one at a time: the report and the exit code.
fn maglev_run(args: &[&str]) -> (Value, i32) {
    maglev_run_env(args, &[])
}

fn maglev_run_env(args: &[&str], env: &[(&str, &str)]) -> (Value, i32) {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    maglev_e2e::maglev_run_with_env("cabi", args, env).unwrap()
}

/// The example `source` compiled once for this test process.
fn program(source: &'static str) -> String {
    static BUILT: Mutex<Vec<(&'static str, PathBuf)>> = Mutex::new(Vec::new());
    let mut built = BUILT.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, p)) = built.iter().find(|(s, _)| *s == source) {
        return p.display().to_string();
    }
    let p = compile_controller(source, &[]).unwrap_or_else(|e| panic!("{e}"));
    built.push((source, p.clone()));
    p.display().to_string()
}

/// The run of a C controller: it ran to the end, bound as runner `c`.
fn assert_c_ran(r: &Value, code: i32, ticks: u64) {
    assert_eq!(code, 0, "{r:#}\n{}", run_logs(r));
    assert_eq!(r["controller"]["runner"], "c", "{r:#}");
    assert_eq!(r["controller"]["lost_at_tick"], Value::Null, "{r:#}");
    let done = r["services"]["controller"]["ticks"].as_u64().unwrap_or(0);
    assert!(
        done >= ticks,
        "the controller answered {done} frames: {r:#}"
    );
}

#[test]
fn the_c_ports_of_the_built_in_laws_are_bit_exact_with_them_in_lockstep() {
    let pid = program("examples/c/pid.c");
    // The default scenario (disturbances, gyroscopic compensation) at another
    // seed, and a reference step (the [controller] reference of the run config).
    let dir = scratch_dir("cabi-step").unwrap();
    let step = dir.join("step-position.toml");
    std::fs::write(&step, "scenario = \"step-position\"\nduration_s = 0.1\n").unwrap();
    let step = step.to_str().unwrap();
    let mb = maglev_e2e::repo_root().join("deploy/mb-motor.toml");
    let mb = mb.to_str().unwrap();
    let damper = program("examples/c/mb_damper.c");
    for (base, c) in [
        (&["--duration", "0.3", "--seed", "3"][..], &pid),
        (&["--config", step][..], &pid),
        (&["--config", mb, "--duration", "0.3"][..], &damper),
    ] {
        let base = [&["--mode", "lockstep"][..], base].concat();
        let (c_run, cc) = maglev_run(&[&base[..], &["--controller-cmd", c]].concat());
        let (rs, cr) = maglev_run(&base);
        assert_c_ran(&c_run, cc, 1000);
        assert_eq!(cr, 0, "{rs:#}");
        assert_eq!(rs["controller"]["runner"], "builtin");
        assert_eq!(c_run["stable"], Value::Bool(true), "{c_run:#}");
        assert_eq!(
            c_run["digest"], rs["digest"],
            "{base:?}: the C port diverges from the Rust law"
        );
    }
}

#[test]
fn the_c_pid_and_the_cpp_hover_levitate_the_rotor_in_realtime_and_lockstep() {
    for source in ["examples/c/pid.c", "examples/cpp/hover.cpp"] {
        let c = program(source);
        for mode in ["realtime", "lockstep"] {
            let (r, code) =
                maglev_run(&["--mode", mode, "--duration", "0.5", "--controller-cmd", &c]);
            assert_c_ran(&r, code, 4_500);
            assert_eq!(r["stable"], Value::Bool(true), "{source} {mode}: {r:#}");
            let stats = &r["services"]["controller"];
            for k in ["sched", "priority", "mlocked", "deadline_misses"] {
                assert!(
                    !stats[k].is_null(),
                    "{source}: controller {k} missing: {stats:#}"
                );
            }
        }
    }
}

/// The faulty test controller (tests/c/faulty.c), compiled once.
fn faulty() -> &'static str {
    static P: OnceLock<String> = OnceLock::new();
    P.get_or_init(|| program("tests/c/faulty.c"))
}

/// A lockstep run of 5000 ticks with the faulty controller, misbehaving as `fault` says.
fn faulty_run(fault: &str) -> (Value, i32) {
    let args = [
        "--mode",
        "lockstep",
        "--duration",
        "0.5",
        "--controller-cmd",
        faulty(),
    ];
    maglev_run_env(&args, &[("MAGLEV_C_FAULT", fault)])
}

#[test]
fn a_step_callback_that_returns_an_error_code_stops_the_controller_naming_it() {
    let (r, code) = faulty_run("step:2000:7");
    // 2: a service (the controller) exited with an error.
    assert_eq!(code, 2, "{r:#}");
    let c = &r["controller"];
    assert_eq!(c["runner"], "c", "{r:#}");
    assert_eq!(c["lost_at_tick"], 2000, "{r:#}");
    let why = c["failure"].as_str().unwrap_or_default();
    assert!(
        why.contains("error code 7") && why.contains("tick 2000"),
        "{r:#}"
    );
    assert_eq!(r["services"]["controller"]["ticks"], 2000, "{r:#}");
    let dir = PathBuf::from(r["run_dir"].as_str().unwrap());
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("STOPPED on its own error"), "{md}");
    assert!(run_log(&r, "controller").contains("returned error code 7"));
}

#[test]
fn a_c_controller_that_cannot_start_is_refused_naming_why() {
    let version = format!(
        "built against contract version 5 (its maglev_controller.h), this libmaglev_c speaks version {}",
        maglev_types::CONTRACT_VERSION
    );
    for (fault, says) in [
        (
            "setup:5",
            "the setup callback of `c faulty` returned error code 5",
        ),
        ("version:5", version.as_str()),
        ("nostep", "no step callback"),
    ] {
        let (r, code) = faulty_run(fault);
        assert_eq!(code, 2, "{fault}: {r:#}");
        assert_eq!(
            r["controller"]["bound"],
            Value::Bool(false),
            "{fault}: {r:#}"
        );
        let log = run_log(&r, "controller");
        assert!(log.contains(says), "{fault}: {log}");
    }
}
