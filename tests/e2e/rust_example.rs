//! The Rust example controller (`examples/lqr`, binary `maglev-lqr`) as its own
//! process: `maglev run --controller-cmd <bin_dir>/maglev-lqr`.
//!
//! The binary is spawned from the target folder, not linked: build it first
//! (`cargo build --release --workspace --bins`). These tests pin processes to cores
//! with SCHED_FIFO where permitted, so they run one at a time (a lock), each in its
//! own iceoryx2 namespace and output folder, each with a hard timeout. They assert
//! behaviour, never timing.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::Mutex;

use maglev_e2e::bin_dir;
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The `--controller-cmd` of the example (a shell command: the path is quoted).
fn lqr_cmd() -> String {
    let p = bin_dir().join("maglev-lqr");
    assert!(
        p.is_file(),
        "{} is not built: run `cargo build --release --workspace --bins` first",
        p.display()
    );
    format!("'{}'", p.display())
}

fn maglev_run(args: &[&str]) -> (Value, i32) {
    maglev_e2e::maglev_run("rust-example", args).unwrap()
}

fn logs(r: &Value) -> String {
    maglev_e2e::run_logs(r)
}

/// The run ended cleanly, the rotor stayed within its limits, and the controller
/// that drove it was the example, announced by the Rust SDK, with its row filled.
fn assert_lqr_drove(r: &Value, code: i32, min_ticks: u64) {
    assert_eq!(code, 0, "exit {}\n{}", r["exit"], logs(r));
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}\n{}", logs(r));
    assert_eq!(r["controller"]["bound"], Value::Bool(true), "{r:#}");
    assert_eq!(r["controller"]["runner"], "rust-sdk", "{r:#}");
    assert!(r["early_failure"].is_null(), "{}", r["early_failure"]);
    let ctl = &r["services"]["controller"];
    for k in [
        "pid",
        "sched",
        "priority",
        "mlocked",
        "ticks",
        "deadline_misses",
    ] {
        assert!(!ctl[k].is_null(), "controller.{k} missing: {ctl:#}");
    }
    for k in ["p50", "p99", "p999", "max"] {
        assert!(ctl["period_jitter_ns"][k].is_u64(), "controller jitter {k}");
    }
    for k in ["p50", "p99", "max"] {
        assert!(ctl["exec_ns"][k].is_u64(), "controller exec {k}");
    }
    let answered = ctl["ticks"].as_u64().unwrap();
    assert!(
        answered > min_ticks,
        "the controller answered {answered} frames"
    );
    assert_eq!(
        r["controller"]["pid"], ctl["pid"],
        "the bound controller is not the one whose stats were collected"
    );
    for s in ["plant", "controller", "logger"] {
        assert_eq!(
            r["exit"][s]["success"],
            Value::Bool(true),
            "{s}: {}",
            r["exit"]
        );
    }
    let commands = &r["commands"];
    assert_eq!(commands["rejected"], 0, "{commands}");
    assert_eq!(commands["invalid"], 0, "{commands}");
}

#[test]
fn lockstep_runs_of_the_lqr_example_are_stable_and_bit_exact() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = lqr_cmd();
    let args = [
        "--mode",
        "lockstep",
        "--duration",
        "0.5",
        "--controller-cmd",
        &cmd,
    ];
    let (a, ca) = maglev_run(&args);
    assert_lqr_drove(&a, ca, 4999);
    let (b, cb) = maglev_run(&args);
    assert_lqr_drove(&b, cb, 4999);
    assert_eq!(a["services"]["plant"]["ticks"], 5000);
    assert_eq!(a["stale_ticks"], 0, "lockstep: every command in time");
    let da = a["digest"].as_str().unwrap();
    assert_eq!(da.len(), 64);
    assert_eq!(a["digest"], b["digest"], "two lockstep runs differ");
    // The example drove the plant, not the built-in PID: another trajectory.
    let (pid, cp) = maglev_run(&["--mode", "lockstep", "--duration", "0.5"]);
    assert_eq!(cp, 0, "built-in PID run: exit {}", pid["exit"]);
    assert_eq!(pid["controller"]["runner"], "builtin");
    assert_ne!(pid["digest"], a["digest"]);
}

#[test]
fn realtime_run_of_the_lqr_example_levitates_the_rotor() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = lqr_cmd();
    let (r, code) = maglev_run(&["--duration", "0.5", "--controller-cmd", &cmd]);
    assert_eq!(r["mode"], "realtime");
    assert_lqr_drove(&r, code, 4500);
    assert_eq!(r["services"]["plant"]["ticks"], 5000);
    assert!(
        r["closed_loop"]["sensor_to_command_ns"]["count"]
            .as_u64()
            .unwrap()
            > 4500
    );
    // The disturbance really moved the rotor, and it was held within limits.
    let rmax = r["max_radial_displacement_m"].as_f64().unwrap();
    assert!(rmax > 1e-6 && rmax < 0.002, "max r {rmax}");
}
