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
    // One flipped bit in each of two chunks: what came before the first replays,
    // nothing of it nor after it, and the damage is no divergence (exit 4).
    std::fs::write(&mcap, &good).unwrap();
    let flipped = flip_chunks(&mcap, "2");
    assert!(
        flipped["chunks"].as_u64() > Some(4),
        "small chunks: {flipped}"
    );
    let chunks = flipped["flipped"].as_array().unwrap();
    let (o, code, err) = replay(&dir, &[], &[]);
    assert_eq!(code, 4, "{o:#}\n{err}");
    assert!(o["first_divergence"].is_null(), "{o:#}");
    let text = o["damaged"].as_str().unwrap();
    assert!(text.contains("Chunk CRC failed"), "{o:#}");
    // Where: replay stops at the first flipped chunk: its bytes, and the ticks of
    // the messages around it.
    let damage = o["damage"].as_array().unwrap();
    assert_eq!(damage.len(), 1, "{o:#}");
    assert_where(&damage[0], &chunks[0]);
    let (start, end) = (&chunks[0]["start"], &chunks[0]["end"]);
    assert!(text.contains(&format!("bytes {start}–{end}")), "{o:#}");
    let ticks = &damage[0]["ticks"];
    assert!(
        text.contains(&format!("of ticks {}–{}", ticks[0], ticks[1])),
        "{o:#}"
    );
    let reproduced = o["reproduced"].as_u64().unwrap();
    assert!(reproduced > 0 && reproduced < 5000, "{o:#}");
    // Every command read before the damage is reproduced, or excluded because
    // its frame sat in the damaged chunk (the streams share chunks as they
    // arrive, so the frames may stop before the commands do): none diverged.
    assert_eq!(
        o["commands"].as_u64(),
        Some(reproduced + o["excluded"].as_u64().unwrap()),
        "{o:#}"
    );
    // The report skips both damaged chunks and reads the rest: the verdict is the
    // plant's, every damage is said, exit 4.
    let out = run(
        "maglev",
        &["report", dir.to_str().unwrap(), "--force", "--json"],
        T,
    )
    .unwrap();
    assert_eq!(out.status.code(), Some(4), "{}", out.stderr);
    let r: Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}");
    let text = r["mcap_damaged"].as_str().unwrap();
    assert!(text.contains("Chunk CRC failed"), "{r:#}");
    assert!(text.contains("2 damaged records in all"), "{r:#}");
    let damage = r["mcap_damage"].as_array().unwrap();
    assert_eq!(damage.len(), 2, "{r:#}");
    for (d, c) in damage.iter().zip(chunks) {
        assert_where(d, c);
    }
    // Past the first damaged chunk the report reads on (more frames than replay
    // used), and the two damaged chunks' messages are missing (of whichever
    // streams they held: the logger writes what each pass drained, stream by
    // stream).
    let sensor = r["mcap_messages"]["/maglev/sensor"].as_u64().unwrap();
    let commands = r["mcap_messages"]["/maglev/command"].as_u64().unwrap();
    assert!(
        sensor > reproduced && sensor + commands < 10_000,
        "the rest read: {sensor} sensor frames, {reproduced} commands replayed; damage {:#}; messages {:#}; flipped {flipped}",
        r["mcap_damage"],
        r["mcap_messages"]
    );
    // The first chunk damaged: replay checks nothing, and says the recording is
    // damaged (exit 4), not that the controller failed.
    std::fs::write(&mcap, &good).unwrap();
    let flipped = flip_chunks(&mcap, "first");
    let (o, code, err) = replay(&dir, &[], &[]);
    assert_eq!(code, 4, "{o:#}\n{err}");
    assert_eq!(o["commands"], 0, "{o:#}");
    assert_where(&o["damage"][0], &flipped["flipped"][0]);
    // Every chunk damaged: nothing of the recording is used, and the report says
    // so (exit 4), every damaged chunk located.
    std::fs::write(&mcap, &good).unwrap();
    let flipped = flip_chunks(&mcap, "all");
    let out = run("maglev", &["report", dir.to_str().unwrap(), "--force"], T).unwrap();
    assert_eq!(out.status.code(), Some(4), "{}{}", out.stdout, out.stderr);
    assert!(
        out.stdout.contains("run.mcap is DAMAGED")
            && out.stdout.contains("nothing of it could be used"),
        "{}",
        out.stdout
    );
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let damage = r["mcap_damage"].as_array().unwrap();
    let chunks = flipped["flipped"].as_array().unwrap();
    assert_eq!(damage.len(), chunks.len(), "{r:#}");
    for (d, c) in damage.iter().zip(chunks) {
        assert_where(d, c);
    }
    // A recording of the other machine in this folder: refused naming both
    // types, in replay and report, never decoded as this machine's.
    let cfg = repo_root().join("deploy/mb-motor.toml");
    let mb = record("replay-mb", &["--config", cfg.to_str().unwrap()], &[]);
    std::fs::write(mb.join("run.mcap"), &good).unwrap();
    for args in [
        &["replay"][..],
        &["report"][..],
        &["replay", "--process"][..],
    ] {
        let mut full = args.to_vec();
        full.push(mb.to_str().unwrap());
        let out = run("maglev", &full, T).unwrap();
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}{}",
            out.stdout,
            out.stderr
        );
        assert!(
            out.stderr.contains("maglev::SensorFrameV1")
                && out.stderr.contains("maglev::MbSensorFrameV1"),
            "{args:?}: {}",
            out.stderr
        );
    }
    // A missing recording.
    std::fs::remove_file(&mcap).unwrap();
    let out = run("maglev", &["replay", dir.to_str().unwrap()], T).unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", out.stderr);
    assert!(out.stderr.contains("run.mcap"), "{}", out.stderr);
}

/// `flip_chunk.py MCAP WHICH`: what it flipped.
fn flip_chunks(mcap: &Path, which: &str) -> Value {
    let flip = Command::new(python().unwrap())
        .arg(repo_root().join("tests/python/flip_chunk.py"))
        .arg(mcap)
        .arg(which)
        .output()
        .unwrap();
    assert!(
        flip.status.success(),
        "{}",
        String::from_utf8_lossy(&flip.stderr)
    );
    serde_json::from_slice(&flip.stdout).unwrap()
}

/// A damage record names the flipped chunk's bytes and the ticks of its messages
/// (log time is simulated time: tick × 100 µs at 10 kHz).
fn assert_where(damage: &Value, chunk: &Value) {
    assert_eq!(
        damage["bytes"],
        serde_json::json!([chunk["start"], chunk["end"]]),
        "{damage}\n{chunk}"
    );
    let ticks = serde_json::json!([
        chunk["first_ns"].as_u64().unwrap() / 100_000,
        chunk["last_ns"].as_u64().unwrap() / 100_000
    ]);
    assert_eq!(damage["ticks"], ticks, "{damage}\n{chunk}");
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
