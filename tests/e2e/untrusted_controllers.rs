//! A controller the testbed did not write, and processes that are not the chosen
//! controller at all: each gets a clear error or a counted rejection, the right
//! verdict and the right exit status (0 clean and stable, 1 NOT STABLE, 2 a
//! service failed). Lockstep where counts must be exact (it is bit-exact).
//!
//! The foreign processes are `tests/python/foreign.py` (the iceoryx2 Python
//! binding and the generated contract mirrors only) and `rogue-controller` (the
//! built-in PID through the Rust SDK, misbehaving in a window of ticks).

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use maglev_e2e::{bin_dir, python, repo_root, run, scratch_dir, unique};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
const T: Duration = Duration::from_secs(120);

struct Run {
    report: Value,
    code: i32,
    dir: PathBuf,
    stdout: String,
}

fn maglev_run(ns: &str, args: &[&str]) -> Run {
    maglev_run_in(scratch_dir("untrusted").unwrap(), ns, args)
}

fn maglev_run_in(dir: PathBuf, ns: &str, args: &[&str]) -> Run {
    let d = dir.to_str().unwrap();
    let mut full = vec!["run", "--out", d, "--namespace", ns];
    full.extend_from_slice(args);
    let out = run("maglev", &full, T).unwrap();
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("report.json"))
            .unwrap_or_else(|e| panic!("no report.json ({e}); stderr:\n{}", out.stderr)),
    )
    .unwrap();
    Run {
        report,
        code: out.status.code().unwrap_or(-1),
        dir,
        stdout: out.stdout,
    }
}

/// The dynamic-environment scenario with `keys` in its `[run]` table.
fn config(dir: &Path, keys: &str) -> String {
    maglev_e2e::run_config(dir, keys).unwrap()
}

fn foreign(args: &[&str]) -> Child {
    maglev_e2e::foreign_probe(args, None).unwrap_or_else(|e| panic!("{e}"))
}

/// Reads the child's stdout until a line containing `what`.
fn wait_for_line(child: &mut Child, what: &str) {
    let out = child.stdout.take().unwrap();
    let mut lines = BufReader::new(out).lines();
    let start = Instant::now();
    for line in lines.by_ref() {
        let line = line.unwrap();
        if line.contains(what) {
            // Keep draining in the background so the child never blocks on a pipe.
            std::thread::spawn(move || for _ in lines {});
            return;
        }
        assert!(start.elapsed() < T, "no `{what}` from the foreign process");
    }
    panic!("the foreign process ended before `{what}`");
}

fn stop(mut child: Child) {
    let _ = child.kill();
    let _ = child.wait();
}

fn check_mcap(dir: &Path) -> Value {
    let out = Command::new(python().unwrap_or_else(|e| panic!("{e}")))
        .arg(repo_root().join("tests/python/check_mcap.py"))
        .arg(dir.join("run.mcap"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn rogue(spec: &str) -> String {
    format!(
        "env ROGUE={spec} {}",
        bin_dir().join("rogue-controller").display()
    )
}

#[test]
fn a_pre_created_command_stream_is_refused_naming_the_difference() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ns = unique("untrusted-pre");
    let mut squatter = foreign(&["precreate", &ns]);
    wait_for_line(&mut squatter, "ready");
    // The launcher refuses the live namespace before starting anything, naming the
    // squatter's process.
    let dir = scratch_dir("untrusted-pre").unwrap();
    let out = run(
        "maglev",
        &[
            "run",
            "--duration",
            "0.5",
            "--namespace",
            &ns,
            "--out",
            dir.to_str().unwrap(),
        ],
        T,
    )
    .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", out.stderr);
    assert!(
        out.stderr.contains(&format!("namespace `{ns}` is in use"))
            && out.stderr.contains(&format!("maglev/{ns}/command used by"))
            && out.stderr.contains(&format!("(pid {})", squatter.id())),
        "{}",
        out.stderr
    );
    assert!(!dir.join("plant.log").exists(), "nothing may start");
    // A plant started by hand (no launcher check) refuses the stream it does not
    // own, naming the attributes that differ.
    let plant = run("maglev", &["plant", "--namespace", &ns, "--ticks", "10"], T).unwrap();
    stop(squatter);
    assert!(!plant.status.success());
    assert!(
        plant
            .stderr
            .contains(&format!("`maglev/{ns}/command` exists already"))
            && plant.stderr.contains("max publishers: found 2, expected 1"),
        "{}",
        plant.stderr
    );
}

#[test]
fn commands_of_an_intruder_with_a_copied_controller_id_are_rejected() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("intruder-cfg").unwrap();
    let cfg = config(&dir, "");
    let ns = unique("untrusted-intruder");
    // The real controller leaves cleanly after 3000 frames; the intruder takes the
    // free publisher slot and answers every frame with 1e6 A and controller id 1.
    // The plant no longer waits once its controller is gone, so the run is long
    // enough for the intruder to be seen: 97 000 ticks after the loss.
    let mut intruder = foreign(&["intrude", &ns, "4"]);
    let ctl = format!(
        "{} controller --exit-after-frames 3000",
        bin_dir().join("maglev").display()
    );
    let r = maglev_run(
        &ns,
        &[
            "--config",
            &cfg,
            "--mode",
            "lockstep",
            "--duration",
            "10",
            "--controller-cmd",
            &ctl,
        ],
    );
    let _ = intruder.wait();
    let rep = &r.report;
    let rejected = rep["commands"]["rejected"].as_u64().unwrap();
    assert!(rejected > 10, "rejected {rejected}: {rep:#}");
    assert_eq!(rep["commands"]["clamped"], 0, "{rep:#}");
    assert_eq!(rep["commands"]["invalid"], 0, "{rep:#}");
    assert_eq!(rep["controller"]["lost_at_tick"], 3000, "{rep:#}");
    // Nothing of the intruder's reached the stator.
    let m = check_mcap(&r.dir);
    let max = m["max_abs_applied_current_a"].as_f64().unwrap();
    assert!(max < 200.0, "applied {max} A");
    // An unsupported rotor falls: the verdict says so, and so does the exit status.
    assert_eq!(rep["stable"], Value::Bool(false));
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(
        r.stdout
            .contains("rejected (not from the bound controller)"),
        "{}",
        r.stdout
    );
}

/// Processes that are not the run's own announce themselves before the real
/// controller (started 2 s late): a thief with its own command publisher and the
/// nonce read from the plant's environment, a ghost (a made-up publisher id), one
/// claiming the plant's pid. Each is refused with its reason and named in the
/// report; the run is the run without them: the real controller bound once, the
/// same digest. The nonce is on no command line.
#[test]
fn announcements_from_outside_the_run_are_refused_and_change_nothing() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg_dir = scratch_dir("origin-cfg").unwrap();
    let cfg = config(&cfg_dir, "connect_timeout_ms = 30000\n");
    let ctl = format!(
        "sh -c 'sleep 2; exec {} controller'",
        bin_dir().join("maglev").display()
    );
    let args = [
        "--config",
        &cfg,
        "--mode",
        "lockstep",
        "--duration",
        "0.3",
        "--controller-cmd",
        &ctl,
    ];
    let base = maglev_run(&unique("origin-base"), &args);
    assert_eq!(base.code, 0, "{}", base.stdout);
    let digest = base.report["digest"].as_str().unwrap().to_string();
    assert_eq!(base.report["controller"]["refused_total"], 0);
    for (kind, code, reason) in [
        ("thief", 7, "not_of_this_run"),
        ("ghost", 6, "ghost_publisher"),
        ("wrong-pid", 5, "wrong_pid"),
    ] {
        let dir = scratch_dir("origin").unwrap();
        let ns = unique("origin");
        let probe = foreign(&["first", &ns, dir.to_str().unwrap(), kind]);
        let r = maglev_run_in(dir, &ns, &args);
        let out = probe.wait_with_output().unwrap();
        let seen: Value = serde_json::from_slice(&out.stdout)
            .unwrap_or_else(|e| panic!("{kind}: {e}: {}", String::from_utf8_lossy(&out.stdout)));
        assert_eq!(seen["verdict"], format!("refused {code}"), "{kind}: {seen}");
        assert_eq!(seen["nonce_found"], true, "{kind}: {seen}");
        assert_eq!(seen["nonce_on_a_command_line"], false, "{kind}: {seen}");
        let c = &r.report["controller"];
        assert_eq!(r.code, 0, "{kind}: {}", r.stdout);
        assert_eq!(r.report["digest"], digest.as_str(), "{kind}: the digest");
        assert_eq!(c["bindings"], 1, "{kind}: {c:#}");
        assert_eq!(c["runner"], "builtin", "{kind}: {c:#}");
        assert_eq!(c["refused_total"], 1, "{kind}: {c:#}");
        assert_eq!(c["refused"][0]["reason"], reason, "{kind}: {c:#}");
        assert!(
            r.stdout.contains("announcements refused: 1 (pid "),
            "{kind}: {}",
            r.stdout
        );
    }
}

/// A same-user process forges, during the run, one of everything the report and
/// replay read: the plant's `non_finite_state` and `controller_lost`, a final
/// plant `LoopStats` with 999 000 s of CPU, the launcher's `controller_restarted`
/// and the logger's `recording_reduced`. In lockstep and realtime the verdict is
/// the run's own (STABLE, no loss, no restart, the plant's real CPU time), the
/// lockstep digest and replay are those of the run without the intruder, and the
/// report counts the forgeries as foreign samples.
#[test]
fn forged_events_and_statistics_change_no_verdict_and_are_counted() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg_dir = scratch_dir("forge-cfg").unwrap();
    let cfg = config(&cfg_dir, "");
    for mode in ["lockstep", "realtime"] {
        let ((r, duration), sent) = maglev_e2e::while_forging(|duration| {
            let ns = unique("forge");
            let probe = foreign(&["forge", &ns]);
            let args = ["--config", &cfg, "--mode", mode, "--duration", duration];
            let r = maglev_run(&ns, &args);
            let sent = maglev_e2e::probe_sent(probe).unwrap_or_else(|e| panic!("{mode}: {e}"));
            ((r, duration.to_owned()), sent)
        })
        .unwrap();
        assert_eq!(sent["events"], 4, "{mode}: {sent}");
        let rep = &r.report;
        assert_eq!(r.code, 0, "{mode}: {}", r.stdout);
        assert_eq!(rep["stable"], Value::Bool(true), "{mode}: {rep:#}");
        assert!(rep["non_finite_at_tick"].is_null(), "{mode}: {rep:#}");
        assert!(
            rep["controller"]["lost_at_tick"].is_null(),
            "{mode}: {rep:#}"
        );
        assert_eq!(rep["controller"]["restarts"], 0, "{mode}: {rep:#}");
        let cpu = rep["services"]["plant"]["cpu_s"].as_f64().unwrap();
        assert!(cpu < 1000.0, "{mode}: plant CPU {cpu} s");
        let foreign = &rep["foreign_samples"];
        assert_eq!(foreign["events"], 4, "{mode}: {rep:#}");
        assert_eq!(foreign["stats"], 3, "{mode}: {rep:#}");
        let pid = sent["pid"].as_u64().unwrap();
        assert!(
            r.stdout.contains("foreign samples: ") && r.stdout.contains(&format!("pid {pid}")),
            "{mode}: {}",
            r.stdout
        );
        if mode == "lockstep" {
            let lockstep = ["--config", &cfg, "--mode", mode, "--duration", &duration];
            let base = maglev_run(&unique("forge-base"), &lockstep);
            assert_eq!(base.code, 0, "{}", base.stdout);
            let none = base.report["foreign_samples"].as_object().unwrap();
            assert!(none.is_empty(), "{none:?}");
            assert_eq!(rep["digest"], base.report["digest"], "the digest");
            let d = r.dir.to_str().unwrap();
            let rp = run("maglev", &["replay", d, "--json"], T).unwrap();
            let o: Value = serde_json::from_str(&rp.stdout).unwrap();
            let ticks = rep["ticks_requested"].as_u64().unwrap();
            assert!(o["first_divergence"].is_null(), "{o:#}");
            if rep["lost_samples"] == 0 {
                assert_eq!(rp.status.code(), Some(0), "{}{}", rp.stdout, rp.stderr);
                assert_eq!(o["commands"], ticks, "{o:#}");
                assert_eq!(o["reproduced"], ticks, "{o:#}");
                assert_eq!(o["segments"].as_array().unwrap().len(), 1, "{o:#}");
            } else {
                // A logger starved of CPU on a loaded host lost samples (the report
                // counts them): what the recording lacks is not checked.
                assert_eq!(rp.status.code(), Some(3), "{}{}", rp.stdout, rp.stderr);
            }
            assert!(o["full_rate_until"].is_null(), "{o:#}");
        }
    }
}

/// A same-user process takes every subscriber slot of the plant's sensor stream:
/// the logger started after it cannot subscribe, and its error names the holder
/// and how many slots it holds.
#[test]
fn the_holder_of_every_sensor_subscriber_slot_is_named() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("hog").unwrap();
    let cfg = config(&dir, "");
    let ns = unique("untrusted-hog");
    let d = |f: &str| dir.join(f).to_string_lossy().to_string();
    let mut plant = Command::new(bin_dir().join("maglev"))
        .args([
            "plant",
            "--config",
            &cfg,
            "--namespace",
            &ns,
            "--stats",
            &d("plant.json"),
        ])
        .args(["--hist-dir", &d(""), "--wait-for-subscribers", "2"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut probe = foreign(&["hog", &ns]);
    let line = {
        let mut l = String::new();
        let mut r = BufReader::new(probe.stdout.take().unwrap());
        let _ = r.read_line(&mut l);
        l
    };
    let held: Value = serde_json::from_str(&line).unwrap_or(Value::Null);
    let (n, pid) = (
        held["held"].as_u64().unwrap_or(0),
        held["pid"].as_u64().unwrap_or(0),
    );
    assert!(n >= 1, "the probe took no slot: {line}");
    let args = [
        "logger",
        "--config",
        &cfg,
        "--namespace",
        &ns,
        "--out",
        &d(""),
    ];
    let out = run("maglev", &args, T).unwrap();
    stop(probe);
    let _ = plant.kill();
    let _ = plant.wait();
    assert_ne!(out.status.code(), Some(0), "{}", out.stderr);
    assert!(
        out.stderr.contains("every subscriber slot is taken")
            && out.stderr.contains(&format!("pid {pid} holds {n}")),
        "{}",
        out.stderr
    );
}

#[test]
fn non_finite_commands_are_rejected_and_held_like_missed_ones() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("nan-cfg").unwrap();
    // Every truth sample recorded: the flags are counted tick by tick below.
    let cfg = config(&dir, "[logger]\ntruth_every = 1\n");
    // 50 NaN commands: held over (under the 100-tick safe-state threshold).
    let r = maglev_run(
        &unique("untrusted-nan"),
        &[
            "--config",
            &cfg,
            "--mode",
            "lockstep",
            "--duration",
            "1",
            "--controller-cmd",
            &rogue("nan:2000:50"),
        ],
    );
    let rep = &r.report;
    assert_eq!(rep["commands"]["invalid"], 50, "{rep:#}");
    assert_eq!(rep["stale_ticks"], 50, "{rep:#}");
    assert_eq!(rep["safe_state_ticks"], 0, "{rep:#}");
    assert_eq!(rep["stable"], Value::Bool(true));
    assert_eq!(r.code, 0, "{}", r.stdout);
    assert_eq!(rep["controller"]["runner"], "rust-sdk");
    // 200 NaN commands: the safe state after 100, for the other 100; the count
    // agrees with the truth stream's flags.
    let r = maglev_run(
        &unique("untrusted-nan"),
        &[
            "--config",
            &cfg,
            "--mode",
            "lockstep",
            "--duration",
            "1",
            "--controller-cmd",
            &rogue("nan:2000:200"),
        ],
    );
    let rep = &r.report;
    assert_eq!(rep["commands"]["invalid"], 200, "{rep:#}");
    assert_eq!(rep["safe_state_ticks"], 100, "{rep:#}");
    let m = check_mcap(&r.dir);
    assert_eq!(m["truth_safe_state_flags"], 100, "{m}");
    assert!(r.code == 0 || r.code == 1, "{}", r.stdout);
    assert_eq!(r.code == 0, rep["stable"] == Value::Bool(true));
    // NaN from tick 2000 on: the rotor drops, and the why line names the NaN
    // commands, not a stall.
    let r = maglev_run(
        &unique("untrusted-nan"),
        &[
            "--config",
            &cfg,
            "--mode",
            "lockstep",
            "--duration",
            "1",
            "--controller-cmd",
            &rogue("nan:2000:8000"),
        ],
    );
    assert_eq!(r.code, 1, "{}", r.stdout);
    let why = r
        .stdout
        .lines()
        .find(|l| l.starts_with("why: for "))
        .unwrap_or_default();
    assert!(
        why.contains("the controller sent 8000 commands with non-finite values")
            && !why.contains("stall"),
        "{}",
        r.stdout
    );
}

/// The trajectory digest of the rogue controller `spec` on the plant of the run in
/// `dir`, in one process through `maglev_sim::closed_loop::step_once` (the same config, seed
/// and ticks as the run).
fn in_process_digest(dir: &Path, spec: &str) -> String {
    let text = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    let resolved: maglev_sim::run::ResolvedRun = toml::from_str(&text).unwrap();
    assert_eq!(
        resolved.run.safe_state_after_ticks,
        maglev_runtime::config::DEFAULT_SAFE_STATE_AFTER_TICKS,
        "the in-process kernel of run_closed_loop_with holds for the default"
    );
    let plant: maglev_plant::PlantConfig = resolved.plant_config().unwrap();
    let ctl: maglev_controller::ControllerConfig = resolved.controller_config().unwrap();
    let pid = maglev_controller::PidController::new(&ctl).unwrap();
    let mut rogue = maglev_e2e::rogue::Rogue::new(pid, spec).unwrap();
    let (seed, ticks) = (resolved.run.seed, resolved.run.ticks);
    let out =
        maglev_sim::closed_loop::run_closed_loop_with("rogue", &plant, &mut rogue, seed, ticks, 0);
    out.unwrap().digest
}

#[test]
fn an_over_limit_or_non_finite_controller_gives_one_digest_in_and_across_processes() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("kernel-cfg").unwrap();
    let cfg = config(&dir, "");
    // Scaled down for 20 ticks; then rejected for 150 ticks in a row (held for
    // 100, then the safe state), and the rotor caught again.
    for (spec, clamped, invalid) in [("amps:1000:20", 20, 0), ("nan:1000:150", 0, 150)] {
        let r = maglev_run(
            &unique("untrusted-kernel"),
            &[
                "--config",
                &cfg,
                "--mode",
                "lockstep",
                "--duration",
                "0.3",
                "--controller-cmd",
                &rogue(spec),
            ],
        );
        let rep = &r.report;
        assert_eq!(rep["commands"]["clamped"], clamped, "{spec}: {rep:#}");
        assert_eq!(rep["commands"]["invalid"], invalid, "{spec}: {rep:#}");
        let across = rep["digest"].as_str().unwrap();
        assert_eq!(
            in_process_digest(&r.dir, spec),
            across,
            "{spec}: {}",
            r.stdout
        );
    }
}

#[test]
fn currents_beyond_the_thermal_limit_are_scaled_down_and_counted() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("amps-cfg").unwrap();
    let cfg = config(&dir, "");
    let r = maglev_run(
        &unique("untrusted-amps"),
        &[
            "--config",
            &cfg,
            "--mode",
            "lockstep",
            "--duration",
            "1",
            "--controller-cmd",
            &rogue("amps:2000:20"),
        ],
    );
    let rep = &r.report;
    assert_eq!(rep["commands"]["clamped"], 20, "{rep:#}");
    assert_eq!(rep["commands"]["invalid"], 0);
    let m = check_mcap(&r.dir);
    let max = m["max_abs_applied_current_a"].as_f64().unwrap();
    // 131.15 A: 4 A/mm² × 328 mm² / 10 turns (the default geometry's limit).
    assert!(max <= 131.2, "applied {max} A beyond the thermal limit");
    assert!(
        max > 131.0,
        "the clamped commands did reach the limit: {max} A"
    );
    assert_eq!(
        r.code == 0,
        rep["stable"] == Value::Bool(true),
        "{}",
        r.stdout
    );
    assert!(r.code == 0 || r.code == 1, "{}", r.stdout);
}

#[test]
fn a_controller_of_another_contract_is_reported_naming_both_sides() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("contract-cfg").unwrap();
    // A long connect timeout: the mismatch must end the run long before it.
    let cfg = config(&dir, "connect_timeout_ms = 30000\n");
    let py = python().unwrap_or_else(|e| panic!("{e}"));
    let script = repo_root().join("tests/python/foreign.py");
    for (name, size, expect) in [
        (
            "maglev::ActuatorCommandV9",
            "104",
            "controller expects `maglev::ActuatorCommandV9` (104 B), plant speaks `maglev::ActuatorCommandV1` (104 B)",
        ),
        (
            "maglev::ActuatorCommandV1",
            "96",
            "controller expects `maglev::ActuatorCommandV1` (96 B), plant speaks `maglev::ActuatorCommandV1` (104 B)",
        ),
    ] {
        let cmd = format!(
            "{} {} announce \"$MAGLEV_NAMESPACE\" {name} {size}",
            py.display(),
            script.display()
        );
        let r = maglev_run(
            &unique("untrusted-contract"),
            &["--config", &cfg, "--controller-cmd", &cmd],
        );
        assert_eq!(r.code, 2, "{}", r.stdout);
        // The mismatch ended the run, not the connect timeout.
        assert!(
            !r.stdout.contains("no controller announced itself"),
            "{}",
            r.stdout
        );
        assert!(
            r.stdout.contains("contract mismatch") && r.stdout.contains(expect),
            "{}",
            r.stdout
        );
    }
}
