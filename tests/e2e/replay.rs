//! `maglev replay`: recordings replayed through a controller *process* in lockstep
//! (the built-in `maglev controller`, the Python example), a deliberately
//! non-deterministic controller caught at the right tick, and corrupt recordings
//! refused with a clear error. Every run spawns the real binaries with a hard
//! timeout and a unique namespace.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;

use maglev_e2e::{bin_dir, python, repo_root, run, run_with_env, scratch_dir, unique};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
const T: Duration = Duration::from_secs(120);

/// `maglev run` of 0.5 s in lockstep into a fresh folder, with `env`.
fn record(prefix: &str, args: &[&str], env: &[(&str, &str)]) -> std::path::PathBuf {
    let dir = scratch_dir(prefix).unwrap();
    let ns = unique(&format!("e2e-{prefix}"));
    let d = dir.to_str().unwrap().to_string();
    let mut full = vec![
        "run",
        "--json",
        "--out",
        &d,
        "--namespace",
        &ns,
        "--mode",
        "lockstep",
        "--duration",
        "0.5",
    ];
    full.extend_from_slice(args);
    let out = run_with_env("maglev", &full, env, T).unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", out.stderr);
    dir
}

fn replay(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> (Value, i32, String) {
    let mut full = vec!["replay", dir.to_str().unwrap(), "--json"];
    full.extend_from_slice(args);
    let out = run_with_env("maglev", &full, env, T).unwrap();
    let v = serde_json::from_str(&out.stdout).unwrap_or(Value::Null);
    (v, out.status.code().unwrap_or(-1), out.stderr)
}

fn python_cmd(script: &str) -> String {
    maglev_e2e::python_cmd(script).unwrap()
}

#[test]
fn the_builtin_controller_process_reproduces_its_recording() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = record("replay-proc", &[], &[]);
    let (o, code, err) = replay(&dir, &["--process"], &[]);
    assert_eq!(code, 0, "{o:#}\n{err}");
    assert_eq!(o["commands"], 5000, "{o:#}");
    assert_eq!(o["reproduced"], 5000, "{o:#}");
    assert!(dir.join("replay").join("controller-1.log").is_file());
}

#[test]
fn the_python_example_controller_reproduces_its_recording() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = python_cmd("examples/python/pid.py");
    let dir = record("replay-py", &["--controller-cmd", &cmd], &[]);
    let (o, code, err) = replay(&dir, &["--controller-cmd", &cmd], &[]);
    assert_eq!(code, 0, "{o:#}\n{err}");
    assert_eq!(o["reproduced"], o["commands"], "{o:#}");
    assert!(o["commands"].as_u64().unwrap() >= 5000, "{o:#}");
}

#[test]
fn a_controller_that_reads_the_clock_is_caught_at_its_first_tick() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = bin_dir().join("rogue-controller").display().to_string();
    let env = [("ROGUE", "clock:2000:1000000")];
    let dir = record("replay-clock", &["--controller-cmd", &cmd], &env);
    let (o, code, err) = replay(&dir, &["--controller-cmd", &cmd], &env);
    assert_eq!(code, 1, "{o:#}\n{err}");
    assert_eq!(
        o["reproduced"], 2000,
        "ticks 0..2000 are deterministic: {o:#}"
    );
    let d = &o["first_divergence"];
    assert_eq!(d[0], 2000, "{o:#}");
    assert!(
        d[1][0]
            .as_str()
            .unwrap()
            .starts_with("control_currents_a[0]"),
        "{o:#}"
    );
}

#[test]
fn a_corrupt_recording_is_refused_naming_the_file() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // Small chunks: a cut anywhere keeps complete chunks before it.
    let cfg = maglev_e2e::small_chunks_config().unwrap();
    let dir = record("replay-corrupt", &["--config", &cfg], &[]);
    let mcap = dir.join("run.mcap");
    let good = std::fs::read(&mcap).unwrap();
    // Not MCAP at all.
    std::fs::write(&mcap, b"this is not an mcap file, just text").unwrap();
    let out = run("maglev", &["replay", dir.to_str().unwrap()], T).unwrap();
    assert_eq!(out.status.code(), Some(2), "{}{}", out.stdout, out.stderr);
    assert!(
        out.stderr.contains("run.mcap") && out.stderr.contains("not an MCAP file"),
        "{}",
        out.stderr
    );
    // Cut in the middle: what was read replays, and the outcome says it was cut.
    std::fs::write(&mcap, &good[..good.len() / 2]).unwrap();
    let (o, code, err) = replay(&dir, &[], &[]);
    assert!(o["truncated"].is_string(), "{o:#}\n{err}");
    assert!(o["reproduced"].as_u64().unwrap() > 0, "{o:#}");
    assert_eq!(
        code, 4,
        "a truncated recording is not a complete check (damaged_recording): {o:#}"
    );
    assert!(o["first_divergence"].is_null(), "{o:#}");
    // One flipped bit in a chunk: what came before replays, nothing of the damaged
    // chunk nor after it, and the damage is no divergence (exit 4).
    std::fs::write(&mcap, &good).unwrap();
    let flip = Command::new(python().unwrap())
        .arg(repo_root().join("tests/python/flip_chunk.py"))
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(
        flip.status.success(),
        "{}",
        String::from_utf8_lossy(&flip.stderr)
    );
    let chunk: Value = serde_json::from_slice(&flip.stdout).unwrap();
    assert!(chunk["chunks"].as_u64() > Some(4), "small chunks: {chunk}");
    let (o, code, err) = replay(&dir, &[], &[]);
    assert_eq!(code, 4, "{o:#}\n{err}");
    assert!(o["first_divergence"].is_null(), "{o:#}");
    assert!(
        o["damaged"].as_str().unwrap().contains("Chunk CRC failed"),
        "{o:#}"
    );
    // Where: the flipped chunk's bytes, and the simulated time around its messages.
    let (start, end) = (
        chunk["start"].as_u64().unwrap(),
        chunk["end"].as_u64().unwrap(),
    );
    assert_eq!(
        o["damaged_bytes"],
        serde_json::json!([start, end]),
        "{o:#}\n{chunk}"
    );
    assert!(
        o["damaged"]
            .as_str()
            .unwrap()
            .contains(&format!("bytes {start}–{end}")),
        "{o:#}"
    );
    let reproduced = o["reproduced"].as_u64().unwrap();
    assert!(reproduced > 0 && reproduced < 5000, "{o:#}");
    assert_eq!(o["commands"].as_u64(), Some(reproduced), "{o:#}");
    // The report skips the damaged chunk and reads the rest: the verdict is the
    // plant's, the damage is said, exit 4.
    let out = run(
        "maglev",
        &["report", dir.to_str().unwrap(), "--force", "--json"],
        T,
    )
    .unwrap();
    assert_eq!(out.status.code(), Some(4), "{}", out.stderr);
    let r: Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}");
    assert!(
        r["mcap_damaged"]
            .as_str()
            .unwrap()
            .contains("Chunk CRC failed"),
        "{r:#}"
    );
    assert_eq!(
        r["mcap_damaged_bytes"],
        serde_json::json!([start, end]),
        "{r:#}"
    );
    let sensor = r["mcap_messages"]["/maglev/sensor"].as_u64().unwrap();
    assert!(sensor > reproduced && sensor < 5000, "the rest read: {r:#}");
    // A missing recording.
    std::fs::remove_file(&mcap).unwrap();
    let out = run("maglev", &["replay", dir.to_str().unwrap()], T).unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", out.stderr);
    assert!(out.stderr.contains("run.mcap"), "{}", out.stderr);
}

/// A symbolic link the project would write through, planted in a run folder.
fn plant_link(dir: &Path, name: &str, target: &Path) {
    let p = dir.join(name);
    if p.is_dir() {
        std::fs::remove_dir_all(&p).unwrap();
    } else {
        let _ = std::fs::remove_file(&p);
    }
    std::os::unix::fs::symlink(target, &p).unwrap();
}

/// The command failed, naming the link; the file it points to is untouched.
fn refused(out: &maglev_e2e::Finished, name: &str, target: &Path, what: &str) {
    let all = format!("{}{}", out.stdout, out.stderr);
    assert_ne!(out.status.code(), Some(0), "{what}: {all}");
    assert!(
        all.contains("is a symbolic link") && all.contains(name),
        "{what}: the error names {name}: {all}"
    );
    assert_eq!(
        std::fs::read_to_string(target).unwrap(),
        "precious",
        "{what} wrote through the link"
    );
}

#[test]
fn symlinks_in_a_run_folder_are_refused_and_their_targets_untouched() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let outside = scratch_dir("outside").unwrap();
    let target = outside.join("precious.txt");
    std::fs::write(&target, "precious").unwrap();
    // maglev run into a folder holding one link: each file it writes.
    for name in [
        "config.toml",
        "plant.log",
        "run.mcap",
        "report.md",
        "machine.json",
    ] {
        let dir = scratch_dir("links-run").unwrap();
        plant_link(&dir, name, &target);
        let ns = unique("e2e-links");
        let out = run(
            "maglev",
            &[
                "run",
                "--out",
                dir.to_str().unwrap(),
                "--namespace",
                &ns,
                "--mode",
                "lockstep",
                "--ticks",
                "500",
            ],
            T,
        )
        .unwrap();
        refused(
            &out,
            name,
            &target,
            &format!("maglev run with {name} a link"),
        );
    }
    // maglev report and maglev replay --process on a good run folder.
    let dir = record("links-report", &[], &[]);
    for name in ["report.json", "report.md", "pose.png"] {
        plant_link(&dir, name, &target);
        let out = run("maglev", &["report", dir.to_str().unwrap()], T).unwrap();
        refused(
            &out,
            name,
            &target,
            &format!("maglev report with {name} a link"),
        );
        std::fs::remove_file(dir.join(name)).unwrap();
    }
    let elsewhere = scratch_dir("links-elsewhere").unwrap();
    plant_link(&dir, "replay", &elsewhere);
    let out = run("maglev", &["replay", dir.to_str().unwrap(), "--process"], T).unwrap();
    let all = format!("{}{}", out.stdout, out.stderr);
    assert_ne!(out.status.code(), Some(0), "{all}");
    assert!(
        all.contains("is a symbolic link") && all.contains("replay"),
        "{all}"
    );
    assert_eq!(
        std::fs::read_dir(&elsewhere).unwrap().count(),
        0,
        "replay wrote into the linked folder"
    );
}
