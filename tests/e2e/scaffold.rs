//! `maglev new controller`: each template (Python, Rust, C; the cone machine and
//! the MB motor) is written, built as its README says and run in lockstep to
//! STABLE, bound with its language's runner. The Rust template builds against
//! `sdk/rust` (maglev-sdk) as a crate of its own, with the checkout's Cargo.lock
//! and the workspace's target folder, so only the maglev crates and its own
//! compile. Bad names and an existing folder are refused.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

use maglev_e2e::{bin_dir, run, run_logs, run_program, scratch_dir};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

const MACHINES: [&str; 2] = ["cone", "mb-motor"];

/// `maglev new controller NAME --lang LANG --machine MACHINE` in a scratch folder:
/// the project's folder.
fn new_project(lang: &str, machine: &str) -> PathBuf {
    let parent = scratch_dir(&format!("new-{lang}")).unwrap();
    let name = format!("my-{lang}-{machine}");
    let out = run(
        "maglev",
        &[
            "new",
            "controller",
            &name,
            "--lang",
            lang,
            "--machine",
            machine,
            "--dir",
            parent.to_str().unwrap(),
        ],
        Duration::from_secs(30),
    )
    .unwrap();
    assert!(out.status.success(), "{}{}", out.stdout, out.stderr);
    assert!(out.stdout.contains("Build it:"), "{}", out.stdout);
    let dir = parent.join(&name);
    let readme = std::fs::read_to_string(dir.join("README.md")).unwrap();
    for cmd in [
        "maglev run",
        "maglev replay",
        "maglev soak",
        "maglev evaluate",
    ] {
        assert!(readme.contains(cmd), "{cmd}: {readme}");
    }
    dir
}

/// A lockstep run of `cmd` on `machine`: it is STABLE, its controller bound as `runner`.
fn assert_levitates(machine: &str, cmd: &str, runner: &str) {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = maglev_e2e::repo_root().join("deploy/mb-motor.toml");
    let mut args = vec![
        "--mode",
        "lockstep",
        "--duration",
        "0.5",
        "--controller-cmd",
        cmd,
    ];
    if machine == "mb-motor" {
        args.extend(["--config", cfg.to_str().unwrap()]);
    }
    let (r, code) = maglev_e2e::maglev_run("new", &args).unwrap();
    assert_eq!(code, 0, "{machine} {cmd}: {r:#}\n{}", run_logs(&r));
    assert_eq!(r["stable"], Value::Bool(true), "{machine} {cmd}: {r:#}");
    assert_eq!(r["controller"]["runner"], runner, "{r:#}");
    assert_eq!(r["services"]["controller"]["ticks"], 5000, "{r:#}");
}

/// Runs `program args` in `dir` with a hard timeout; fails the test if it fails.
fn build(dir: &Path, program: &str, args: &[&str], env: &[(&str, &str)], secs: u64) {
    let mut full = vec!["-C", dir.to_str().unwrap(), program];
    full.extend_from_slice(args);
    // `env -C DIR`: the build runs in the project's folder, as its README says.
    let out = run_program(Path::new("env"), &full, env, Duration::from_secs(secs)).unwrap();
    assert!(
        out.status.success(),
        "{program} {args:?} in {}: {}{}",
        dir.display(),
        out.stdout,
        out.stderr
    );
}

#[test]
fn the_python_template_levitates_both_machines() {
    let py = maglev_e2e::python().unwrap();
    for machine in MACHINES {
        let dir = new_project("python", machine);
        let cmd = format!(
            "'{}' '{}'",
            py.display(),
            dir.join("controller.py").display()
        );
        assert_levitates(machine, &cmd, "python-sdk");
    }
}

#[test]
fn the_c_template_levitates_both_machines() {
    for machine in MACHINES {
        let dir = new_project("c", machine);
        build(&dir, "make", &[], &[], 120);
        let exe = dir.join(format!("my-c-{machine}"));
        assert_levitates(machine, exe.to_str().unwrap(), "c");
    }
}

#[test]
fn the_rust_template_builds_outside_the_workspace_and_levitates_both_machines() {
    // The workspace's target folder: the dependencies built there are reused.
    let target = bin_dir().parent().unwrap().to_path_buf();
    for machine in MACHINES {
        let dir = new_project("rust", machine);
        let env = [("CARGO_TARGET_DIR", target.to_str().unwrap())];
        build(&dir, "cargo", &["build", "--release"], &env, 900);
        let exe = bin_dir().join(format!("my-rust-{machine}"));
        assert_levitates(machine, exe.to_str().unwrap(), "rust-sdk");
    }
}

#[test]
fn bad_names_and_an_existing_folder_are_refused() {
    let parent = scratch_dir("new-bad").unwrap();
    let p = parent.to_str().unwrap();
    let new = |name: &str| {
        run(
            "maglev",
            &["new", "controller", name, "--lang", "c", "--dir", p],
            Duration::from_secs(30),
        )
        .unwrap()
    };
    for (name, says) in [
        ("2fast", "must start with a letter"),
        ("My", "must start with a letter"),
        ("a/b", "may hold only"),
        ("", "1 to 64 characters"),
    ] {
        let out = new(name);
        assert!(!out.status.success(), "{name}: {}", out.stdout);
        assert!(out.stderr.contains(says), "{name}: {}", out.stderr);
    }
    assert!(new("twice").status.success());
    let out = new("twice");
    assert!(!out.status.success());
    assert!(out.stderr.contains("exists already"), "{}", out.stderr);
    let out = run(
        "maglev",
        &["new", "controller", "x", "--lang", "cobol", "--dir", p],
        Duration::from_secs(30),
    )
    .unwrap();
    assert!(
        !out.status.success() && out.stderr.contains("cobol"),
        "{}",
        out.stderr
    );
}
