//! Lockstep that the host cannot perturb: the plant waits for each answer as
//! long as the controller lives, a stalled controller changes nothing of the
//! trajectory, and a wall-clock limit ends a run without altering it (the key
//! that used to insert safe-state ticks is refused by name: bad_input.rs).
//!
//! Each test spawns the real binaries with a hard timeout, in its own namespace.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::sync::Mutex;
use std::time::Duration;

use maglev_e2e::{binary, run, scratch_dir, unique};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// `maglev run ARGS` in a fresh folder and namespace: the report, the exit code,
/// and what the console showed (stdout and stderr).
fn maglev_run(prefix: &str, args: &[&str]) -> (Value, i32, String) {
    let dir = scratch_dir(prefix).unwrap();
    let ns = unique(&format!("e2e-{prefix}"));
    let d = dir.to_string_lossy().to_string();
    let mut full = vec!["run", "--out", &d, "--namespace", &ns];
    full.extend_from_slice(args);
    let out = run("maglev", &full, Duration::from_secs(120)).unwrap();
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("report.json"))
            .unwrap_or_else(|e| panic!("no report.json ({e}); stderr:\n{}", out.stderr)),
    )
    .unwrap();
    let console = format!("{}\n{}", out.stdout, out.stderr);
    (report, out.status.code().unwrap_or(-1), console)
}

/// The built-in controller as a program, stalled (alive, silent) for `ms` before
/// answering frame `at`.
fn stalled_controller(at: u64, ms: u64) -> String {
    let maglev = binary("maglev").unwrap();
    format!(
        "{} controller --stall-at-frame {at} --stall-ms {ms}",
        maglev.display()
    )
}

/// The dynamic-environment scenario with `keys` in its `[run]` table.
fn config(dir: &Path, keys: &str) -> String {
    maglev_e2e::run_config(dir, keys).unwrap()
}

#[test]
fn a_controller_silent_for_seconds_changes_nothing_and_the_run_says_it_waited() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let base_args = ["--mode", "lockstep", "--duration", "0.2", "--seed", "3"];
    let (base, code, _) = maglev_run("ls-base", &base_args);
    assert_eq!(code, 0, "{base:#}");
    assert_eq!(base["deterministic"], true, "{base:#}");
    // 5.5 s of silence at frame 500: longer than the old 1 s timeout and than the
    // 5 s after which the plant says it still waits.
    let ctl = stalled_controller(500, 5500);
    let mut args = base_args.to_vec();
    args.extend(["--controller-cmd", &ctl]);
    let (stalled, code, console) = maglev_run("ls-stalled", &args);
    assert_eq!(code, 0, "{stalled:#}\n{console}");
    assert_eq!(stalled["digest"], base["digest"], "{stalled:#}");
    assert_eq!(stalled["deterministic"], true, "{stalled:#}");
    assert_eq!(stalled["safe_state_ticks"], 0, "{stalled:#}");
    assert_eq!(stalled["stale_ticks"], 0, "{stalled:#}");
    assert!(
        stalled["longest_wait_s"].as_f64().unwrap() >= 5.5,
        "{stalled:#}"
    );
    assert!(
        stalled["handoff_sleeps"].as_u64().unwrap() > 0,
        "{stalled:#}"
    );
    let pid = stalled["controller"]["pid"].as_u64().unwrap();
    assert!(
        console.contains(&format!(
            "tick 500: waiting for the controller, pid {pid}, alive, 5 s"
        )),
        "{console}"
    );
    assert!(console.contains("the plant waited up to 5."), "{console}");
    assert_eq!(
        stalled["services"]["plant"]["events"]["controller_waiting"], 1,
        "{stalled:#}"
    );
}

#[test]
fn a_wall_clock_limit_ends_the_run_without_changing_a_tick() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("ls-limit-cfg").unwrap();
    let cfg = config(&dir, "lockstep_wall_limit_ms = \"1s\"\n");
    let ctl = stalled_controller(300, 30_000);
    let args = [
        "--config",
        &cfg,
        "--mode",
        "lockstep",
        "--duration",
        "0.2",
        "--controller-cmd",
        &ctl,
    ];
    let (r, code, console) = maglev_run("ls-limit", &args);
    assert_eq!(
        code, 3,
        "a run ended by its limit is not fully checked: {r:#}"
    );
    assert_eq!(r["wall_limit_reached"], true, "{r:#}");
    assert_eq!(r["services"]["plant"]["ticks"], 300, "{r:#}");
    assert_eq!(r["safe_state_ticks"], 0, "{r:#}");
    assert!(
        console.contains(
            "ENDED by the wall-clock limit (run.lockstep_wall_limit_ms) after 300 of 2000 ticks"
        ),
        "{console}"
    );
    // The ticks done are those of an unlimited run: the same digest as a run of
    // exactly those ticks.
    let (short, code, _) = maglev_run(
        "ls-limit-ref",
        &["--config", &cfg, "--mode", "lockstep", "--ticks", "300"],
    );
    assert_eq!(code, 0, "{short:#}");
    assert_eq!(r["digest"], short["digest"], "{r:#}");
}
