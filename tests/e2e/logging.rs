//! The logging service's artifacts, read back by standard tools: the MCAP by the
//! official Python `mcap` reader, the interval logs by the Python `hdrhistogram`
//! package (both installed by `tests/run`), and a logger killed with SIGKILL.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use maglev_e2e::{binary, repo_root, run, scratch_dir, unique};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
const T: Duration = Duration::from_secs(120);

fn python(script: &str, args: &[&str]) -> Value {
    let path = repo_root().join("tests").join("python").join(script);
    let out = Command::new(maglev_e2e::python().unwrap_or_else(|e| panic!("{e}")))
        .arg(&path)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python {script} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn run_into(dir: &Path, args: &[&str]) -> Value {
    let ns = unique("e2e-log");
    let mut full = vec![
        "run",
        "--json",
        "--namespace",
        &ns,
        "--out",
        dir.to_str().unwrap(),
    ];
    full.extend_from_slice(args);
    let out = run("maglev", &full, T).unwrap();
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    // The recording is the point here: the run must complete with every service
    // clean (0), or 1 if a host stall dropped the rotor (a true NOT STABLE verdict).
    let expected = if r["stable"] == Value::Bool(true) {
        0
    } else {
        1
    };
    assert_eq!(
        out.status.code(),
        Some(expected),
        "stable {}\n{}\n{}",
        r["stable"],
        out.stderr,
        std::fs::read_to_string(dir.join("launcher.json")).unwrap_or_default()
    );
    r
}

#[test]
fn mcap_decodes_with_the_official_reader_and_counts_match_the_ticks() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("mcap").unwrap();
    let r = run_into(&dir, &["--duration", "2"]);
    let m = python("check_mcap.py", &[dir.join("run.mcap").to_str().unwrap()]);
    assert_eq!(m["bad"].as_array().unwrap().len(), 0, "{m}");
    for topic in [
        "/maglev/sensor",
        "/maglev/command",
        "/maglev/truth",
        "/maglev/stats",
        "/maglev/events",
    ] {
        assert!(
            m["counts"][topic].as_u64().unwrap_or(0) > 0,
            "no messages on {topic}"
        );
        assert_eq!(
            m["counts"][topic], m["decoded"][topic],
            "{topic} not all decoded"
        );
    }
    let lost = &r["lost_by_stream"];
    assert_eq!(
        m["counts"]["/maglev/sensor"].as_u64().unwrap() + lost["sensor"].as_u64().unwrap(),
        20_000
    );
    // The truth is recorded every `truth_every` ticks (10 by default).
    let every = r["truth_every"].as_u64().unwrap();
    assert_eq!(every, 10, "the default decimation of the truth");
    assert_eq!(
        m["counts"]["/maglev/truth"].as_u64().unwrap() + lost["truth"].as_u64().unwrap(),
        20_000 / every
    );
    let answered = r["services"]["controller"]["ticks"].as_u64().unwrap();
    assert_eq!(
        m["counts"]["/maglev/command"].as_u64().unwrap() + lost["command"].as_u64().unwrap(),
        answered
    );
    assert_eq!(
        m["services_started"],
        serde_json::json!(["controller", "logger", "plant"])
    );
    for s in ["plant", "controller", "logger"] {
        assert!(m["final_stats"][s].is_object(), "no final stats of {s}");
    }
    assert_eq!(m["final_stats"]["plant"]["iterations"], 20_000);
    // Bit for bit: the digest bytes decoded by the official reader are the plant's.
    let digest: String = m["final_stats"]["plant"]["digest"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| format!("{:02x}", b.as_u64().unwrap()))
        .collect();
    assert_eq!(Some(digest.as_str()), r["trajectory_digest"].as_str());
}

#[test]
fn hlogs_read_back_with_hdrhistogram_match_report_json() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("hlog").unwrap();
    let r = run_into(&dir, &["--duration", "2.5"]);
    for (svc, file, key) in [
        ("plant", "plant-jitter.hlog", "period_jitter_ns"),
        ("plant", "plant-exec.hlog", "exec_ns"),
        ("controller", "controller-jitter.hlog", "period_jitter_ns"),
        ("logger", "logger-jitter.hlog", "period_jitter_ns"),
    ] {
        let h = python("check_hlog.py", &[dir.join(file).to_str().unwrap()]);
        let rep = &r["services"][svc][key];
        assert!(h["intervals"].as_u64().unwrap() >= 2, "{file}: {h}");
        for k in ["count", "p50", "p99", "max"] {
            assert_eq!(h[k], rep[k], "{file} {k}: python {h} vs report {rep}");
        }
    }
    let lat = python(
        "check_hlog.py",
        &[dir.join("plant-latency.hlog").to_str().unwrap()],
    );
    let rep = &r["closed_loop"]["sensor_to_command_ns"];
    for k in ["count", "p50", "p99", "p999", "max"] {
        assert_eq!(lat[k], rep[k], "latency {k}");
    }
    // The report is a pure function of the run folder: regenerate and compare.
    for f in ["report.json", "report.md", "pose.png", "plant-latency.png"] {
        assert!(dir.join(f).is_file(), "{f} missing");
        std::fs::remove_file(dir.join(f)).unwrap();
    }
    let out = run("maglev", &["report", "--json", dir.to_str().unwrap()], T).unwrap();
    assert!(out.status.success(), "{}", out.stderr);
    let again: Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(again, r);
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for s in [
        "Real-time grants",
        "Stability",
        "Latency and jitter",
        "Lost samples",
        "pose.png",
    ] {
        assert!(md.contains(s), "report.md lacks {s}");
    }
    let png = std::fs::read(dir.join("plant-latency.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
}

#[test]
fn a_logger_killed_with_sigkill_leaves_a_readable_file() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("sigkill").unwrap();
    let ns = unique("e2e-kill");
    let spawn = |service: &str, args: &[&str]| {
        Command::new(binary("maglev").unwrap())
            .arg(service)
            .args(args)
            .current_dir(repo_root())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut logger = spawn(
        "logger",
        &["--namespace", &ns, "--out", dir.to_str().unwrap()],
    );
    let mut controller = spawn("controller", &["--namespace", &ns]);
    let mut plant = spawn(
        "plant",
        &[
            "--namespace",
            &ns,
            "--ticks",
            "40000",
            "--wait-for-subscribers",
            "2",
        ],
    );
    std::thread::sleep(Duration::from_millis(2600));
    logger.kill().unwrap(); // SIGKILL: no destructor, no MCAP footer
    logger.wait().unwrap();
    let start = Instant::now();
    while plant.try_wait().unwrap().is_none() {
        assert!(start.elapsed() < T, "plant did not finish");
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = Command::new("kill")
        .args(["-INT", &controller.id().to_string()])
        .status();
    let _ = controller.wait();
    let m = python(
        "check_mcap.py",
        &[dir.join("run.mcap").to_str().unwrap(), "--partial"],
    );
    assert_eq!(m["bad"].as_array().unwrap().len(), 0, "{m}");
    // Chunks are closed every second: at least the first second of frames survived,
    // and nothing after the kill (4 s of frames) can be there.
    let sensor = m["counts"]["/maglev/sensor"].as_u64().unwrap_or(0);
    assert!(
        (10_000..40_000).contains(&sensor),
        "{sensor} sensor frames: {m}"
    );
    assert_eq!(
        m["counts"]["/maglev/sensor"],
        m["decoded"]["/maglev/sensor"]
    );
    assert!(
        m["stopped_early"].is_string(),
        "a killed logger leaves no footer: {m}"
    );
}

#[test]
fn a_recording_replays_bit_exact_and_a_changed_gain_diverges() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    for mode in ["lockstep", "realtime"] {
        let dir = scratch_dir("replay").unwrap();
        run_into(&dir, &["--duration", "1", "--mode", mode]);
        let d = dir.to_str().unwrap();
        let out = run("maglev", &["replay", d, "--json"], Duration::from_secs(60)).unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{mode}: {}{}",
            out.stdout,
            out.stderr
        );
        let o: serde_json::Value = serde_json::from_str(&out.stdout).unwrap();
        let n = o["commands"].as_u64().unwrap();
        assert!(n > 9_000, "{mode}: {o}");
        assert_eq!(o["reproduced"], n, "{mode}: {o}");
        if mode == "lockstep" {
            assert_eq!(o["unanswered_frames"], 0, "{o}");
        }
    }
    // The same recording against a controller whose gain differs in the 7th digit:
    // the first divergent tick and the fields are named, exit status 1.
    let dir = scratch_dir("replay-diverge").unwrap();
    run_into(&dir, &["--duration", "0.5", "--mode", "lockstep"]);
    let cfg = dir.join("config.toml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    let changed = text.replacen(
        "[controller.position]\nkp = 160000.0",
        "[controller.position]\nkp = 160000.016",
        1,
    );
    assert_ne!(changed, text, "the position gain is in config.toml");
    std::fs::write(&cfg, changed).unwrap();
    let out = run(
        "maglev",
        &["replay", dir.to_str().unwrap()],
        Duration::from_secs(60),
    )
    .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}{}", out.stdout, out.stderr);
    assert!(
        out.stdout
            .contains("first divergence at tick 1: control_currents_a[0]"),
        "{}",
        out.stdout
    );
}

/// The logger's draining loop never waits for the disk: a recording thread that
/// stalls for 1.5 s (a disk that stops) loses nothing with the default 30 s of
/// queue, and with 0.2 s of queue the samples that did not fit are dropped,
/// counted exactly (the run's lost samples are the logger's dropped ones, stream
/// by stream) and evented where the loss began and ended.
#[test]
fn a_stalled_disk_loses_nothing_within_the_buffer_and_counts_what_it_drops_beyond() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stall = [("MAGLEV_LOGGER_STALL", "500:1500")];
    let (r, code) =
        maglev_e2e::maglev_run_with_env("stall-buffered", &["--duration", "3"], &stall).unwrap();
    assert!(code == 0 || code == 1, "{}", maglev_e2e::run_logs(&r));
    assert_eq!(r["lost_samples"], 0, "{:#}", r["lost_by_stream"]);
    assert!(
        r["services"]["logger"]["events"]["recording_overflow"].is_null(),
        "{:#}",
        r["services"]["logger"]["events"]
    );
    let dir = scratch_dir("stall-cfg").unwrap();
    let cfg = dir.join("small-buffer.toml");
    std::fs::write(
        &cfg,
        "scenario = \"dynamic-environment\"\n[logger]\nbuffer_s = 0.2\n",
    )
    .unwrap();
    let args = ["--duration", "3", "--config", cfg.to_str().unwrap()];
    let (r, code) = maglev_e2e::maglev_run_with_env("stall-overflow", &args, &stall).unwrap();
    assert!(code == 0 || code == 1, "{}", maglev_e2e::run_logs(&r));
    let logger: Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(r["run_dir"].as_str().unwrap()).join("logger.json"))
            .unwrap(),
    )
    .unwrap();
    for s in ["sensor", "command", "truth"] {
        let dropped = logger["extra"]["streams"][s]["overflowed"]
            .as_u64()
            .unwrap();
        assert_eq!(r["lost_by_stream"][s].as_u64(), Some(dropped), "{s}: {r:#}");
    }
    assert!(logger["extra"]["streams"]["sensor"]["overflowed"].as_u64() > Some(1000));
    // A start and an end per stream that overflowed.
    let events = r["services"]["logger"]["events"]["recording_overflow"]
        .as_u64()
        .unwrap();
    assert!(events >= 2 && events.is_multiple_of(2), "{events}");
}

/// `[logger] split_mb`: a recording split into parts is one recording to the
/// report and replay (every message counted once, every command replayed), each
/// part a complete MCAP file the official reader reads alone, and a damaged
/// chunk in a later part is named with its part.
#[test]
fn a_recording_split_into_parts_reads_as_one_and_names_the_damaged_part() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("split").unwrap();
    let cfg = dir.join("split.toml");
    std::fs::write(
        &cfg,
        "scenario = \"dynamic-environment\"\n[logger]\nsplit_mb = 16\n",
    )
    .unwrap();
    let r = run_into(
        &dir,
        &[
            "--duration",
            "15",
            "--mode",
            "lockstep",
            "--config",
            cfg.to_str().unwrap(),
        ],
    );
    let parts: Vec<_> = ["run.mcap", "run.0001.mcap"]
        .iter()
        .map(|p| dir.join(p))
        .collect();
    assert!(
        parts[1].exists(),
        "a second part: {:?}",
        std::fs::read_dir(&dir).unwrap().collect::<Vec<_>>()
    );
    let first = std::fs::metadata(&parts[0]).unwrap().len();
    assert!(
        (16_000_000..16_000_000 + (4 << 20)).contains(&first),
        "the first part ends within a few chunks past 16 MB: {first}"
    );
    let mut sensor = 0;
    for p in &parts {
        let m = python("check_mcap.py", &[p.to_str().unwrap()]);
        assert_eq!(
            m["bad"].as_array().unwrap().len(),
            0,
            "{}: {m}",
            p.display()
        );
        sensor += m["counts"]["/maglev/sensor"].as_u64().unwrap();
    }
    assert_eq!(
        r["recorded_by_stream"]["sensor"], sensor,
        "{}",
        r["recorded_by_stream"]
    );
    assert_eq!(
        sensor + r["lost_by_stream"]["sensor"].as_u64().unwrap(),
        150_000
    );
    let d = dir.to_str().unwrap();
    let out = run("maglev", &["replay", d, "--json"], Duration::from_secs(120)).unwrap();
    assert_eq!(out.status.code(), Some(0), "{}{}", out.stdout, out.stderr);
    let o: Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(o["reproduced"], o["commands"], "{o}");
    assert!(o["commands"].as_u64().unwrap() >= 149_000, "{o}");
    // A bit flipped in the second part's first chunk: replay stops there, names it.
    let flip = python("flip_chunk.py", &[parts[1].to_str().unwrap(), "first"]);
    assert_eq!(flip["flipped"].as_array().map(Vec::len), Some(1), "{flip}");
    let out = run("maglev", &["replay", d], Duration::from_secs(120)).unwrap();
    assert_eq!(out.status.code(), Some(4), "{}{}", out.stdout, out.stderr);
    assert!(out.stdout.contains("run.0001.mcap"), "{}", out.stdout);
}
