//! The live view (`maglev run --live`): a Foxglove WebSocket server of the run's
//! truth, commands, latency and statistics. A Python client speaking the Foxglove
//! protocol (`tests/python/foxglove_client.py`, `websockets`) connects, checks that
//! each channel is advertised as JSON with a JSON Schema, subscribes and decodes
//! the messages.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::{Duration, Instant};

use maglev_e2e::{binary, python, repo_root, run_program, scratch_dir, unique};
use serde_json::Value;

#[test]
fn a_foxglove_client_subscribes_and_decodes_the_live_view() {
    let dir = scratch_dir("live").unwrap();
    let ns = unique("e2e-live");
    // Port 0: the system chooses; the run says which.
    let addr = "127.0.0.1:0";
    // Lockstep: many ticks in little time, no SCHED_FIFO (the client shares the cores).
    let mut child = std::process::Command::new(binary("maglev").unwrap())
        .args([
            "run",
            "--json",
            "--mode",
            "lockstep",
            "--duration",
            "60",
            "--namespace",
            &ns,
        ])
        .args(["--live", addr, "--live-rate-hz", "200", "--out"])
        .arg(&dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let url = loop {
        let text = std::fs::read_to_string(dir.join("live.url")).unwrap_or_default();
        if text.ends_with('\n') {
            break text.trim().to_string();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the live view never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(
        url.starts_with("ws://127.0.0.1:") && !url.ends_with(":0"),
        "{url}"
    );
    let script = repo_root().join("tests/python/foxglove_client.py");
    let py = python().unwrap();
    let out = run_program(
        &py,
        &[
            script.to_str().unwrap(),
            &url,
            "30",
            "/maglev/truth",
            "/maglev/command",
            "/maglev/latency",
        ],
        &[],
        Duration::from_secs(60),
    )
    .unwrap();
    // Done: stop the run (SIGINT) and wait for it (hard timeout).
    let _ = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let t1 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t1.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            panic!("the run did not stop");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // Off a terminal the run printed the address it serves on stderr.
    let mut stderr = String::new();
    use std::io::Read as _;
    let _ = child.stderr.take().unwrap().read_to_string(&mut stderr);
    assert!(
        stderr.contains(&format!("maglev run: live view on {url}")),
        "{stderr}"
    );
    assert!(out.status.success(), "{}{}", out.stdout, out.stderr);
    let v: Value = serde_json::from_str(out.stdout.trim()).unwrap();
    assert!(v["server"].as_str().unwrap().contains(&ns), "{v:#}");
    let t = &v["topics"];
    for (topic, title, field) in [
        ("/maglev/truth", "maglev::PlantTruthV1", "position_m"),
        (
            "/maglev/command",
            "maglev::ActuatorCommandV1",
            "control_currents_a",
        ),
        (
            "/maglev/latency",
            "maglev::Latency",
            "frame_to_command_publish_us",
        ),
    ] {
        let c = &t[topic];
        assert_eq!(c["encoding"], "json", "{c:#}");
        assert_eq!(c["schema_encoding"], "jsonschema", "{c:#}");
        assert_eq!(c["schema_title"], title, "{c:#}");
        assert_eq!(c["decoded"], 30, "{c:#}");
        assert!(
            c["properties"]
                .as_array()
                .unwrap()
                .iter()
                .any(|p| p == field),
            "{c:#}"
        );
        assert!(!c["last"]["msg"][field].is_null(), "{c:#}");
        // Later messages are of later ticks.
        let tick = |m: &Value| m["msg"]["tick"].as_u64().unwrap();
        assert!(tick(&c["last"]) > tick(&c["first"]), "{c:#}");
    }
    assert_eq!(
        t["/maglev/truth"]["last"]["msg"]["position_m"]
            .as_array()
            .unwrap()
            .len(),
        3
    );
    assert_eq!(
        t["/maglev/command"]["last"]["msg"]["control_currents_a"]
            .as_array()
            .unwrap()
            .len(),
        6
    );
    // The view is decimated: the bridge forwarded a small part of the commands.
    let b: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("bridge-live.json")).unwrap())
            .unwrap();
    assert_eq!(b["service"], "bridge", "{b:#}");
    let cmd = b["extra"]["routes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["route"] == "command → live view")
        .unwrap();
    let (fwd, dec) = (
        cmd["counts"]["forwarded"].as_u64().unwrap(),
        cmd["counts"]["decimated"].as_u64().unwrap(),
    );
    assert!(fwd >= 30 && dec > fwd, "{b:#}");
}
