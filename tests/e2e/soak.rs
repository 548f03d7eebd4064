//! `maglev soak`: a realtime soak with chaos faults (counted, recovered, the
//! recording replayed bit-exact across controller restarts) and a lockstep soak
//! against the in-process reference under a disk budget. Both spawn the real
//! binaries with hard timeouts and unique namespaces; nothing here asserts timing.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::sync::Mutex;
use std::time::Duration;

use maglev_e2e::{run, scratch_dir, unique};
use serde_json::Value;

/// The soaks take both cores: one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn soak(prefix: &str, args: &[&str]) -> (Value, i32, String, std::path::PathBuf) {
    soak_with_env(prefix, args, &[])
}

/// The exit status the verdicts of soak.json call for: 1 a FAIL, 3 a PARTIAL or
/// NOT CHECKED, else 0 (among those that apply).
fn expected_status(r: &Value) -> i32 {
    let words: Vec<&str> = ["determinism", "resources", "timing"]
        .iter()
        .filter(|v| r[**v]["applies"] == true)
        .map(|v| r[*v]["verdict"].as_str().unwrap())
        .collect();
    if words.contains(&"FAIL") {
        1
    } else if words.iter().any(|w| *w == "PARTIAL" || *w == "NOT CHECKED") {
        3
    } else {
        0
    }
}

fn soak_with_env(
    prefix: &str,
    args: &[&str],
    env: &[(&str, &str)],
) -> (Value, i32, String, std::path::PathBuf) {
    let dir = scratch_dir(prefix).unwrap();
    let ns = unique(&format!("e2e-{prefix}"));
    let d = dir.to_str().unwrap().to_string();
    let mut full = vec!["soak", "--json", "--out", &d, "--namespace", &ns];
    full.extend_from_slice(args);
    let out = maglev_e2e::run_with_env("maglev", &full, env, Duration::from_secs(180)).unwrap();
    let report: Value = serde_json::from_str(&out.stdout)
        .unwrap_or_else(|e| panic!("soak.json on stdout ({e}): {}{}", out.stdout, out.stderr));
    (report, out.status.code().unwrap_or(-1), out.stderr, dir)
}

fn exists(dir: &Path, name: &str) -> bool {
    dir.join(name).is_file()
}

#[test]
fn a_realtime_soak_with_chaos_counts_recovers_and_replays_its_faults() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (r, code, stderr, dir) = soak(
        "soak-chaos",
        &[
            "--duration",
            "20s",
            "--chaos",
            "--chaos-every",
            "3s",
            "--row-every",
            "5s",
            "--cyclictest",
            "0",
        ],
    );
    let faults = r["faults"].as_array().unwrap();
    assert!(
        faults.len() >= 4,
        "a fault every ~3 s after a 2 s warm-up: {r:#}"
    );
    for f in faults {
        if f["safe_state"] == Value::Bool(true) {
            assert_eq!(
                f["recovered"],
                Value::Bool(true),
                "every safe state is followed by a re-levitation: {f}"
            );
        }
    }
    let kills = faults
        .iter()
        .filter(|f| f["kind"] == "controller_kill")
        .count();
    // Determinism across the faults: one replay segment per controller process.
    assert_eq!(
        r["determinism"]["pass"],
        Value::Bool(true),
        "{:#}",
        r["determinism"]
    );
    let replay = &r["replay"];
    assert_eq!(
        replay["segments"].as_array().unwrap().len(),
        kills + 1,
        "{replay:#}"
    );
    assert!(replay["first_divergence"].is_null(), "{replay:#}");
    // Every command replayed reproduced; how many were replayed depends on
    // where the chaos stopped the logger (a hole in the recording ends its
    // segment: 99 326 of 190 759 in one run, the rest not checked, and said).
    assert_eq!(replay["reproduced"], replay["replayed"], "{replay:#}");
    assert!(
        replay["reproduced"].as_u64().unwrap() > 10_000,
        "{replay:#}"
    );
    // Each kill leaves ticks no controller answered: the determinism verdict
    // names them, and every tick is either checked or in a gap.
    let cov = &r["determinism"]["coverage"];
    let gaps = cov["gaps"].as_array().unwrap();
    let restarts = gaps.iter().filter(|g| g["cause"] == "restart").count();
    assert_eq!(restarts, kills, "{cov:#}");
    let unchecked: u64 = gaps
        .iter()
        .map(|g| g["to_tick"].as_u64().unwrap() + 1 - g["from_tick"].as_u64().unwrap())
        .sum();
    assert_eq!(
        cov["ticks"].as_u64().unwrap() + unchecked,
        cov["run_ticks"].as_u64().unwrap(),
        "{cov:#}"
    );
    // Timing does not apply under chaos; the exit status follows the others.
    assert_eq!(r["timing"]["applies"], Value::Bool(false));
    assert_eq!(code, expected_status(&r), "{:#}\n{stderr}", r["resources"]);
    assert!(r["rows"].as_array().unwrap().len() >= 3, "{r:#}");
    for f in [
        "soak.json",
        "soak.md",
        "soak-timeline.png",
        "run.mcap",
        "report.json",
    ] {
        assert!(exists(&dir, f), "{f} in {}", dir.display());
    }
    let md = std::fs::read_to_string(dir.join("soak.md")).unwrap();
    assert!(md.contains("## Chaos faults"), "{md}");
    // The flight recorder wrote the seconds around the safe states out at full
    // rate: each file is an MCAP spanning the anomaly.
    let files = r["flight_recorder"]["files"].as_array().unwrap();
    let safe = faults.iter().filter(|f| f["safe_state"] == true).count();
    assert!(safe == 0 || !files.is_empty(), "{:#}", r["flight_recorder"]);
    for f in files {
        let path = dir.join("flight").join(f["file"].as_str().unwrap());
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.starts_with(b"\x89MCAP0\r\n"), "{}", path.display());
        assert!(
            bytes.len() > 100_000,
            "{} bytes in {}",
            bytes.len(),
            path.display()
        );
        assert!(f["until_tick"].as_u64() > f["tick"].as_u64(), "{f}");
    }
}

/// One of the run's own processes (a child of the controller's command) claims to
/// be the plant on the statistics stream, every 5 ms for 4 s, with 10^9 deadline
/// misses and 999 000 s of CPU: the soak's rows, its timing figures and the report
/// are the plant's own, and the report counts the forgeries as foreign.
#[test]
fn a_run_process_posing_as_the_plant_changes_no_soak_figure() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ns = unique("e2e-soak-pose");
    let py = maglev_e2e::python().unwrap();
    let root = maglev_e2e::repo_root();
    let cmd = format!(
        "'{py}' '{forge}' forge '{ns}' 4 >/dev/null & exec '{py}' '{pid}'",
        py = py.display(),
        forge = root.join("tests/python/foreign.py").display(),
        pid = root.join("examples/python/pid.py").display(),
    );
    let dir = scratch_dir("soak-pose").unwrap();
    let d = dir.to_str().unwrap().to_string();
    let args = [
        "soak",
        "--json",
        "--out",
        &d,
        "--namespace",
        &ns,
        "--duration",
        "8s",
        "--row-every",
        "2s",
        "--warm-up",
        "1s",
        "--cyclictest",
        "0",
        "--controller-cmd",
        &cmd,
    ];
    let out = run("maglev", &args, Duration::from_secs(180)).unwrap();
    let r: Value = serde_json::from_str(&out.stdout)
        .unwrap_or_else(|e| panic!("soak.json on stdout ({e}): {}{}", out.stdout, out.stderr));
    let rows = r["rows"].as_array().unwrap();
    assert!(rows.len() >= 3, "{r:#}");
    for row in rows {
        let p = &row["services"]["plant"];
        assert!(p["cpu_pct"].as_f64().unwrap() < 1000.0, "{row}");
        assert!(p["misses"].as_u64().unwrap() < 1_000_000, "{row}");
    }
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let cpu = report["services"]["plant"]["cpu_s"].as_f64().unwrap();
    assert!(cpu < 1000.0, "plant CPU {cpu} s");
    let misses = report["services"]["plant"]["deadline_misses"]
        .as_u64()
        .unwrap_or(0);
    assert!(misses < 1_000_000, "{report:#}");
    let forged = report["foreign_samples"]["stats"].as_u64().unwrap_or(0);
    assert!(forged > 100, "{:#}", report["foreign_samples"]);
}

#[test]
fn a_lockstep_soak_matches_the_reference_within_its_disk_budget() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (r, code, stderr, dir) = soak(
        "soak-lockstep",
        &[
            "--duration",
            "8s",
            "--mode",
            "lockstep",
            "--row-every",
            "2s",
            "--max-disk",
            "12MB",
        ],
    );
    assert_eq!(code, 0, "{r:#}\n{stderr}");
    let d = &r["determinism"];
    assert_eq!(d["verdict"], "PASS", "{d:#}");
    let c = &d["coverage"];
    assert!(c["ticks"].as_u64().unwrap() > 100_000, "{d:#}");
    assert_eq!(c["ticks"], c["run_ticks"], "{d:#}");
    assert_eq!(r["timing"]["applies"], Value::Bool(false));
    // The budget: 70 % at full rate, then decimated, then nothing of the 10 kHz
    // streams; the logger says where the full rate ended.
    let logger: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("logger.json")).unwrap()).unwrap();
    let reduced = logger["extra"]["recording_reduced"].as_array().unwrap();
    assert!(!reduced.is_empty(), "{logger:#}");
    let mcap = std::fs::metadata(dir.join("run.mcap")).unwrap().len();
    assert!(mcap < 12_000_000, "run.mcap is {mcap} bytes");
    // One count of lost samples: what the budget left out is not lost, and the
    // soak prints the run report's count.
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["lost_samples"], 0, "{:#}", report["lost_by_stream"]);
    assert_eq!(r["lost_samples"], report["lost_samples"]);
    let left_out = &report["not_recorded_by_stream"];
    assert!(left_out["sensor"].as_u64().unwrap() > 0, "{left_out}");
    let streams = &logger["extra"]["streams"];
    for s in ["sensor", "command", "truth"] {
        assert_eq!(left_out[s], streams[s]["not_recorded"], "{s}");
    }
    // The recording's full-rate span replays bit-exact, and no further.
    let out = run(
        "maglev",
        &["replay", dir.to_str().unwrap(), "--json"],
        Duration::from_secs(120),
    )
    .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}{}", out.stdout, out.stderr);
    let o: Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(
        o["full_rate_until"], reduced[0]["last_full_rate_tick"],
        "{o:#}"
    );
    assert!(o["beyond_full_rate"].as_u64().unwrap() > 0, "{o:#}");
}

/// The logger's writer stalls 1.5 s with 0.2 s of queue: it loses frames and
/// commands together in the middle of a realtime soak. The replay cannot feed
/// the controller what it saw there, so the determinism verdict is PARTIAL
/// (exit status 3), names the hole and checks nothing after it; never FAIL.
#[test]
fn a_hole_in_the_recording_gives_a_partial_determinism_verdict_not_a_fail() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg_dir = scratch_dir("soak-hole-cfg").unwrap();
    let cfg = cfg_dir.join("small-queue.toml");
    std::fs::write(
        &cfg,
        "scenario = \"dynamic-environment\"\n[logger]\nbuffer_s = 0.2\n",
    )
    .unwrap();
    let (r, code, stderr, _) = soak_with_env(
        "soak-hole",
        &[
            "--duration",
            "8s",
            "--config",
            cfg.to_str().unwrap(),
            "--cyclictest",
            "0",
        ],
        &[("MAGLEV_LOGGER_STALL", "3000:1500")],
    );
    let d = &r["determinism"];
    assert_eq!(d["verdict"], "PARTIAL", "{d:#}\n{stderr}");
    assert!(r["replay"]["first_divergence"].is_null(), "{d:#}");
    let gaps = d["coverage"]["gaps"].as_array().unwrap();
    let hole = gaps
        .iter()
        .find(|g| g["cause"] == "recording_gap")
        .unwrap_or_else(|| panic!("no recording gap named: {d:#}"));
    assert!(
        hole["to_tick"].as_u64() >= hole["from_tick"].as_u64(),
        "{hole}"
    );
    assert!(d["coverage"]["pct"].as_f64().unwrap() < 99.9, "{d:#}");
    assert!(
        d["detail"].as_str().unwrap().contains("lacks frames"),
        "{d:#}"
    );
    assert_eq!(code, expected_status(&r), "{r:#}");
}

/// A lockstep soak of a run with two controllers: the LQR example active (from
/// `[[controllers]]`, not `--controller-cmd`) and the built-in as a shadow. The
/// in-process reference (the built-in) is not this run's law: the soak compares
/// two passes instead (the same digest: PASS), where the reference would have
/// failed a deterministic controller.
#[test]
fn a_soak_with_a_shadow_judges_the_active_controller_of_the_run_config() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let lqr = maglev_e2e::bin_dir().join("maglev-lqr");
    assert!(lqr.is_file(), "build the workspace's binaries first");
    let cfg = scratch_dir("soak-shadow-cfg").unwrap().join("c.toml");
    std::fs::write(
        &cfg,
        format!(
            "scenario = \"dynamic-environment\"\n\n[[controllers]]\nname = \"main\"\nprogram = {}\n\n[[controllers]]\nname = \"shadow\"\nprogram = \"builtin\"\nrole = \"shadow\"\n",
            toml::Value::String(format!("'{}'", lqr.display()))
        ),
    )
    .unwrap();
    let cfg = cfg.display().to_string();
    let (r, code, stderr, dir) = soak(
        "soak-shadow",
        &["--duration", "6s", "--mode", "lockstep", "--config", &cfg],
    );
    assert_eq!(r["two_passes"], Value::Bool(true), "{r:#}");
    assert_eq!(r["determinism"]["verdict"], "PASS", "{r:#}\n{stderr}");
    assert_eq!(code, expected_status(&r), "{r:#}");
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    // The two laws differ: the built-in reference would not have been this run's.
    let shadow = &report["peers"][0];
    assert_eq!(shadow["name"], "shadow", "{report:#}");
    let compared = shadow["compared_ticks"].as_u64().unwrap();
    assert!(compared > 1000, "{report:#}");
    // Identical at most at the start (the rotor at rest: the weight alone).
    assert!(
        shadow["identical_ticks"].as_u64() < Some(compared / 100),
        "{report:#}"
    );
}
