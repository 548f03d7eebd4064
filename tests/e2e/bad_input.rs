//! Bad input gets a clear error before anything starts: each probe is a run config,
//! a scenario file or a command line that `maglev` must refuse with exit status 2,
//! a message naming the key (or option) and what is allowed, and no backtrace or
//! panic; and no process may have been started (no run folder with service logs).

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::Duration;

use maglev_e2e::{run, scratch_dir};

const T: Duration = Duration::from_secs(30);

/// Run config files: (content, what the message must name).
const CONFIGS: &[(&str, &str)] = &[
    ("[custom]\ngain = nan\n", "`custom.gain` = NaN"),
    (
        "[plant]\ngravity_m_s2 = nan\n",
        "`plant.gravity_m_s2` = NaN",
    ),
    (
        "[plant]\ngravity_m_s2 = inf\n",
        "`plant.gravity_m_s2` = inf",
    ),
    (
        "[plant]\ncontrol_rate_hz = 0.0\n",
        "`plant.control_rate_hz` = 0",
    ),
    ("[plant]\nsubsteps = 0\n", "`plant.substeps` = 0"),
    (
        "[plant]\nradial_limit_m = -1.0\n",
        "`plant.radial_limit_m` = -1",
    ),
    (
        "[plant]\ncurrent_limit_a = -5.0\n",
        "`plant.current_limit_a` = -5",
    ),
    (
        "[plant.rotor]\nmass_kg = 0.0\n",
        "`plant.rotor.mass_kg` = 0",
    ),
    (
        "[plant.rotor]\ninertia_kg_m2 = [1.0, nan, 1.0]\n",
        "`plant.rotor.inertia_kg_m2[1]` = NaN",
    ),
    (
        "[plant.disturbance]\nforce_amplitude_n = nan\n",
        "`plant.disturbance.force_amplitude_n` = NaN",
    ),
    (
        "[plant.disturbance]\nforce_amplitude_n = 1.7e308\n",
        "`plant.disturbance.force_amplitude_n` = 1.7e308: must be a number from 0 to 10000 N",
    ),
    (
        "[plant.sensor_noise]\nlow_amplitude_m = -1e-6\n",
        "`plant.sensor_noise.low_amplitude_m` = -0.000001: must be a number from 0 to 0.001 m",
    ),
    (
        "[plant.current_noise]\nfrequency_hz = 1e7\n",
        "`plant.current_noise.frequency_hz` = 10000000: must be a number above 0 and at most 100000",
    ),
    (
        "[plant.geometry]\nstrand_end_m = 0.4\n",
        "`plant.geometry.strand_end_m` = 0.4: must be above strand_start_m",
    ),
    (
        "[plant.geometry]\nhalf_aperture_deg = 90.0\n",
        "`plant.geometry.half_aperture_deg` = 90",
    ),
    (
        "[plant.mismatch]\nspread = 1.5\n",
        "`plant.mismatch.spread` = 1.5",
    ),
    (
        "[plant.initial]\nposition_m = [0.0, 0.5, 0.0]\n",
        "`plant.initial.position_m[1]` = 0.5",
    ),
    (
        "[plant.rotor]\nmass_kg = 1e-300\n",
        "`plant.rotor.mass_kg` = 1e-300: must be a number from 0.01",
    ),
    (
        "[controller.position]\nkp = -1.0\n",
        "`controller.position.kp` = -1: must be a number from 0",
    ),
    (
        "[controller.reference]\npose = [0.0, 0.0, 0.5, 0.0, 0.0]\n",
        "`controller.reference.pose[2]` = 0.5: must be a number from -0.01 to 0.01 m",
    ),
    (
        "[[controller.reference.steps]]\nat_s = -1.0\naxis = \"x\"\nvalue = 0.001\n",
        "`controller.reference.steps[0].at_s` = -1",
    ),
    (
        "[controller.nominal.geometry]\nturns = 0.0\n",
        "`controller.nominal.geometry.turns` = 0",
    ),
    (
        "[controller]\nrate_hz = -1.0\n",
        "`controller.rate_hz` = -1",
    ),
    (
        "[controller]\nforce_limit_n = 0.0\n",
        "`controller.force_limit_n` = 0",
    ),
    (
        "[controller.position]\nkp = nan\n",
        "`controller.position.kp` = NaN",
    ),
    (
        "[controller]\nderivative_filter_hz = inf\n",
        "`controller.derivative_filter_hz` = inf",
    ),
    ("[run]\nticks = 0\n", "`run.ticks` = 0"),
    ("[run]\nnamespace = \"a/b\"\n", "`run.namespace` = \"a/b\""),
    ("[run]\nnamespace = \"\"\n", "`run.namespace` = \"\""),
    (
        "[run]\nsafe_state_after_ticks = 0\n",
        "`run.safe_state_after_ticks` = 0",
    ),
    (
        "[run]\nconnect_timeout_ms = 0\n",
        "`run.connect_timeout_ms` = 0",
    ),
    (
        "[run]\nlockstep_wall_limit_ms = 999999999\n",
        "`run.lockstep_wall_limit_ms` = 999999999",
    ),
    (
        "[run]\nlockstep_timeout_ms = 1000\n",
        "`run.lockstep_timeout_ms` = 1000: is gone: in lockstep the plant waits for each answer as long as the controller lives",
    ),
    ("[rt.plant]\ncore = 64\n", "`rt.plant.core` = 64"),
    (
        "[rt.controller]\npriority = 200\n",
        "`rt.controller.priority` = 200",
    ),
    (
        "[rt.plant]\nprefault_stack_kib = 16384\n",
        "`rt.plant.prefault_stack_kib` = 16384",
    ),
    (
        "[rt.logger]\ntimer_slack_ns = 0\n",
        "`rt.logger.timer_slack_ns` = 0",
    ),
    (
        "[rt.plant.wait]\nspin_us = 5000000\n",
        "`rt.plant.wait.spin_us` = 5000000",
    ),
    ("[rt.plant]\nbogus = 1\n", "bogus"),
    (
        "[logger]\ncompression = \"gz\"\n",
        "`logger.compression` = \"gz\"",
    ),
    ("[logger]\ntruth_every = 0\n", "`logger.truth_every` = 0"),
    ("[logger]\npoll_us = 1\n", "`logger.poll_us` = 1"),
    ("[logger]\nflush_ms = 0\n", "`logger.flush_ms` = 0"),
    ("[logger]\nchunk_kib = 1\n", "`logger.chunk_kib` = 1"),
    ("duration_s = 1e12\n", "at most 864000"),
    ("duration_s = -1\n", "above 0"),
    ("duration_s = \"5 minutes\"\n", "unknown unit `minutes`"),
    ("duration_s = \"soon\"\n", "is not a duration"),
    ("[lqr]\nrotor_speed_rpm = 1.0\n", "unknown field `lqr`"),
    (
        "scenario = \"no-such-scenario\"\n",
        "unknown scenario `no-such-scenario`",
    ),
    ("this is not toml\n", "parsing"),
    (
        "[run]\ncontroller_restart = \"always\"\n",
        "unknown variant `always`",
    ),
    (
        "[run]\ncontroller_restart_max = 1000000\n",
        "`run.controller_restart_max` = 1000000: must be 0 to 100000",
    ),
    (
        "[run]\ncontroller_restart_backoff_ms = \"2h\"\n",
        "`run.controller_restart_backoff_ms` = 7200000: must be 0 to 60000",
    ),
    (
        "[plant.touchdown]\nstiffness_n_m = -1.0\n",
        "`plant.touchdown.stiffness_n_m` = -1",
    ),
    // The machine: an unknown one, a scenario of another, and the MB motor's own
    // tables checked as its types.
    (
        "machine = \"mb-moter\"\n",
        "unknown variant `mb-moter`, expected `cone` or `mb-motor`",
    ),
    (
        "machine = \"cone\"\nscenario = \"mb-runup\"\n",
        "scenario mb-runup is a scenario of the mb-motor machine, but `machine` = \"cone\"",
    ),
    (
        "machine = \"mb-motor\"\n[plant]\nrunout_limit_m = -1.0\n",
        "`plant.runout_limit_m` = -1: must be above 0",
    ),
    (
        "machine = \"mb-motor\"\n[controller]\ngain_n_s_m = nan\n",
        "`controller.gain_n_s_m` = NaN",
    ),
    (
        "machine = \"mb-motor\"\n[plant]\nposition_limit = 1\n",
        "unknown field `position_limit`",
    ),
    (
        "scenario = \"mb-impulse\"\nvariant = \"x\"\n",
        "an mb-motor scenario has no variants (asked for `x`)",
    ),
];

/// Scenario files: (content, what the message must name).
const SCENARIOS: &[(&str, &str)] = &[
    (
        "name = \"s\"\nduration_s = 1.0\n[[variant]]\nname = \"../../x\"\n",
        "variant name \"../../x\"",
    ),
    (
        "name = \"s\"\nduration_s = 1.0\n[[variant]]\nname = \"a\"\n[[variant]]\nname = \"a\"\n",
        "two variants are named `a`",
    ),
    ("name = \"s\"\nduration_s = 1e12\n", "at most 864000"),
    (
        "name = \"s\"\nduration_s = \"1h\"\n[plant]\ngravity_m_s2 = nan\n",
        "`plant.gravity_m_s2` = NaN",
    ),
    ("name = \"s\"\nduration_s = 0.0\n", "above 0"),
];

fn assert_clear_refusal(out: &maglev_e2e::Finished, want: &str, what: &str) {
    assert_eq!(
        out.status.code(),
        Some(2),
        "{what}: exit {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status.code(),
        out.stdout,
        out.stderr
    );
    assert!(
        out.stderr.contains(want),
        "{what}: the message does not name `{want}`:\n{}",
        out.stderr
    );
    for bad in ["panicked", "RUST_BACKTRACE", "stack backtrace"] {
        assert!(!out.stderr.contains(bad), "{what}: {bad}:\n{}", out.stderr);
    }
}

#[test]
fn bad_run_configs_are_refused_before_anything_starts() {
    let dir = scratch_dir("bad-config").unwrap();
    for (i, (content, want)) in CONFIGS.iter().enumerate() {
        let cfg = dir.join(format!("bad-{i}.toml"));
        std::fs::write(&cfg, content).unwrap();
        let out_dir = dir.join(format!("out-{i}"));
        let out = run(
            "maglev",
            &[
                "run",
                "--config",
                cfg.to_str().unwrap(),
                "--out",
                out_dir.to_str().unwrap(),
            ],
            T,
        )
        .unwrap();
        assert_clear_refusal(&out, want, &format!("config {content:?}"));
        assert!(
            !out_dir.join("plant.log").exists(),
            "config {content:?}: a service was started"
        );
    }
}

#[test]
fn bad_scenario_files_are_refused() {
    let dir = scratch_dir("bad-scenario").unwrap();
    for (i, (content, want)) in SCENARIOS.iter().enumerate() {
        let path = dir.join(format!("bad-{i}.toml"));
        std::fs::write(&path, content).unwrap();
        let out = run(
            "maglev",
            &["simulate", "--scenario", path.to_str().unwrap()],
            T,
        )
        .unwrap();
        assert_clear_refusal(&out, want, &format!("scenario {content:?}"));
    }
}

#[test]
fn bad_command_lines_are_refused() {
    for (args, want) in [
        (&["run", "--duration", "0"][..], "above 0"),
        (&["run", "--duration", "1e12"][..], "at most 864000"),
        (&["run", "--duration", "5 parsecs"][..], "unknown unit"),
        (&["run", "--duration", "nan"][..], "is not a duration"),
        (&["run", "--ticks", "0"][..], "--ticks: `run.ticks` = 0"),
        (&["run", "--mode", "fast"][..], "invalid value 'fast'"),
        (
            &["run", "--config", "/no/such/file.toml"][..],
            "/no/such/file.toml",
        ),
        (
            &["simulate", "--scenario", "step-position", "--duration=-3"][..],
            "is negative",
        ),
        (
            &["simulate", "--scenario", "no-such"][..],
            "unknown scenario",
        ),
        (
            &["run", "--namespace", "a/b"][..],
            "--namespace: `run.namespace` = \"a/b\"",
        ),
        (&["run", "--seed=-1"][..], "invalid value '-1'"),
        (&["report"][..], "required arguments were not provided"),
        (&["frobnicate"][..], "unrecognized subcommand 'frobnicate'"),
        (
            &["soak", "--duration", "0s"][..],
            "--duration must be a number of seconds above 0",
        ),
        (
            &["soak", "--chaos", "--mode", "lockstep"][..],
            "--chaos needs --mode realtime",
        ),
        (&["soak", "--max-disk", "5 parsecs"][..], "unknown unit"),
        (&["soak", "--max-disk", "10kB"][..], "between 1 MB and 1 PB"),
        (&["soak", "--row-every", "nan"][..], "is not a duration"),
        (&["soak", "--warm-up=-5s"][..], "`-5s` is negative"),
        (&["soak", "--flight-recorder=-1s"][..], "`-1s` is negative"),
        (&["soak", "--cyclictest=-1s"][..], "`-1s` is negative"),
        (
            &["soak", "--flight-recorder", "1h"][..],
            "--flight-recorder 3600 s: at most 60 s",
        ),
        (&["soak", "--max-disk", "2PB"][..], "between 1 MB and 1 PB"),
        (
            &["soak", "--controller-miss-budget", "nan"][..],
            "--controller-miss-budget NaN: a number of misses per million",
        ),
        (
            &["soak", "--controller-miss-budget=-3"][..],
            "--controller-miss-budget -3: a number of misses per million",
        ),
        (
            &["soak", "--duration", "1ns"][..],
            "a soak lasts at least 1 s",
        ),
        (
            &["run", "--seed", "9223372036854775808"][..],
            "--seed: `run.seed` = 9223372036854775808",
        ),
        (
            &["run", "--duration", "40us"][..],
            "--duration (at 10000 Hz): `run.ticks` = 0",
        ),
        (
            &["run", "--ticks", "8640000001"][..],
            "--ticks: `run.ticks` = 8640000001",
        ),
        (
            &["run", "--namespace", ""][..],
            "--namespace: `run.namespace` = \"\"",
        ),
        (&["plant", "--ticks", "0"][..], "--ticks: `run.ticks` = 0"),
        (
            &["plant", "--namespace", "a/b"][..],
            "--namespace: `run.namespace` = \"a/b\"",
        ),
        (
            &["run", "--config", "/dev/urandom"][..],
            "/dev/urandom: not a regular file",
        ),
        (&["replay", "/no/such/run"][..], "/no/such/run"),
        (
            &["replay", "/tmp", "--process", "--controller-cmd", "x"][..],
            "cannot be used with",
        ),
    ] {
        let out = run("maglev", args, T).unwrap();
        assert_clear_refusal(&out, want, &format!("{args:?}"));
    } // A FIFO as the config: refused at once, never waited on.
    let fifo = scratch_dir("fifo").unwrap().join("config.toml");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let out = run("maglev", &["run", "--config", fifo.to_str().unwrap()], T).unwrap();
    assert_clear_refusal(
        &out,
        "config.toml: not a regular file",
        "a FIFO as --config",
    );
}

#[test]
fn a_corrupt_or_truncated_recording_never_replaces_a_good_report() {
    // Small chunks: a cut anywhere keeps complete chunks before it.
    let cfg = maglev_e2e::small_chunks_config().unwrap();
    let (r, code) = maglev_e2e::maglev_run(
        "corrupt",
        &["--mode", "lockstep", "--duration", "0.3", "--config", &cfg],
    )
    .unwrap();
    assert_eq!(code, 0, "{}", maglev_e2e::run_logs(&r));
    let dir = std::path::PathBuf::from(r["run_dir"].as_str().unwrap());
    // A missing interval log falls back to the service's own statistics file, and
    // the report says so; without either, the figure is unknown (null), never zeros.
    let rebuild = || {
        let out = run("maglev", &["report", dir.to_str().unwrap(), "--json"], T).unwrap();
        assert!(out.status.success(), "{}", out.stderr);
        serde_json::from_str::<serde_json::Value>(&out.stdout).unwrap()
    };
    std::fs::remove_file(dir.join("controller-jitter.hlog")).unwrap();
    let rebuilt = rebuild();
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("controller.json")).unwrap())
            .unwrap();
    assert_eq!(
        rebuilt["services"]["controller"]["period_jitter_ns"], stats["period_jitter_ns"],
        "{rebuilt:#}"
    );
    assert!(
        rebuilt["source"]["percentiles"]
            .as_str()
            .unwrap()
            .contains("statistics files where a .hlog is missing"),
        "{rebuilt:#}"
    );
    let controller_stats = std::fs::read(dir.join("controller.json")).unwrap();
    std::fs::remove_file(dir.join("controller.json")).unwrap();
    let rebuilt = rebuild();
    assert!(
        rebuilt["services"]["controller"]["period_jitter_ns"].is_null(),
        "{}",
        rebuilt["services"]["controller"]
    );
    assert!(rebuilt["services"]["plant"]["exec_ns"]["count"].as_u64() > Some(0));
    std::fs::write(dir.join("controller.json"), controller_stats).unwrap();
    rebuild();
    let good = std::fs::read_to_string(dir.join("report.json")).unwrap();
    let mcap = std::fs::read(dir.join("run.mcap")).unwrap();
    let report = |extra: &[&str]| {
        let mut args = vec!["report", dir.to_str().unwrap()];
        args.extend_from_slice(extra);
        run("maglev", &args, T).unwrap()
    };
    // Random bytes: refused, the good report kept.
    let noise: Vec<u8> = (0..4096u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    std::fs::write(dir.join("run.mcap"), &noise).unwrap();
    let out = report(&[]);
    assert_clear_refusal(&out, "is not a readable MCAP recording", "random run.mcap");
    assert_eq!(
        std::fs::read_to_string(dir.join("report.json")).unwrap(),
        good
    );
    // Truncated: refused without --force, the good report kept ...
    std::fs::write(dir.join("run.mcap"), &mcap[..mcap.len() / 3]).unwrap();
    let out = report(&[]);
    assert_clear_refusal(&out, "pass --force", "truncated run.mcap");
    assert_eq!(
        std::fs::read_to_string(dir.join("report.json")).unwrap(),
        good
    );
    // ... and with --force a partial report: the verdict still comes from the
    // plant's own final statistics (plant.json), the losses are published minus
    // what the partial file holds ...
    let out = report(&["--force", "--json"]);
    assert_eq!(
        out.status.code(),
        Some(4),
        "damaged_recording: {}",
        out.stderr
    );
    let partial: serde_json::Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(
        partial["stable"],
        serde_json::Value::Bool(true),
        "{partial:#}"
    );
    assert_eq!(partial["mcap_truncated"], serde_json::Value::Bool(true));
    assert!(partial["lost_samples"].as_u64() > Some(0), "{partial:#}");
    assert!(
        partial["source"]["losses"]
            .as_str()
            .unwrap()
            .starts_with("published: plant.json, controller.json; recorded: messages in run.mcap"),
        "{partial:#}"
    );
    // ... and without plant.json no verdict it cannot give: only the plant's
    // final loop statistics, if the part of the file left holds them (the
    // recording thread writes statistics ahead of a backlog of frames), give one.
    std::fs::remove_file(dir.join("plant.json")).unwrap();
    let json = report(&["--force", "--json"]);
    assert_eq!(json.status.code(), Some(4), "{}", json.stderr);
    let partial: serde_json::Value = serde_json::from_str(&json.stdout).unwrap();
    let source = partial["source"]["verdict"].as_str().unwrap().to_string();
    let out = report(&["--force"]);
    assert_eq!(out.status.code(), Some(4), "{}", out.stderr);
    if source == "run.mcap (the plant's final loop statistics)" {
        assert!(out.stdout.contains("rotor: STABLE"), "{}", out.stdout);
    } else {
        assert!(
            out.stdout.contains("rotor: NO VERDICT"),
            "{source}: {}",
            out.stdout
        );
    }
}

/// A finished run folder to corrupt, copied per probe.
fn good_run() -> std::path::PathBuf {
    let (r, code) =
        maglev_e2e::maglev_run("folder", &["--mode", "lockstep", "--duration", "0.2"]).unwrap();
    assert_eq!(code, 0, "{}", maglev_e2e::run_logs(&r));
    std::path::PathBuf::from(r["run_dir"].as_str().unwrap())
}

fn copy_of(src: &std::path::Path, name: &str) -> std::path::PathBuf {
    let dst = scratch_dir(name).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dst.join(e.file_name())).unwrap();
    }
    dst
}

#[test]
fn corrupt_run_folders_get_a_clear_error_or_a_true_report() {
    let good = good_run();
    let report = |dir: &std::path::Path, extra: &[&str]| {
        let mut args = vec!["report", dir.to_str().unwrap()];
        args.extend_from_slice(extra);
        run("maglev", &args, T).unwrap()
    };
    // Refused: (what to do to the folder, what the message must name).
    type Corrupt = fn(&std::path::Path);
    let refused: &[(&str, Corrupt, &str)] = &[
        (
            "no config",
            |d| std::fs::remove_file(d.join("config.toml")).unwrap(),
            "a maglev run folder?",
        ),
        (
            "config garbage",
            |d| std::fs::write(d.join("config.toml"), "\u{0}\u{1}not toml").unwrap(),
            "parsing",
        ),
        (
            "empty recording",
            |d| std::fs::write(d.join("run.mcap"), b"").unwrap(),
            "is not a readable MCAP recording",
        ),
        (
            "recording is a folder",
            |d| {
                std::fs::remove_file(d.join("run.mcap")).unwrap();
                std::fs::create_dir(d.join("run.mcap")).unwrap();
            },
            "run.mcap",
        ),
    ];
    for (what, corrupt, want) in refused {
        let d = copy_of(&good, "corrupt");
        corrupt(&d);
        let out = report(&d, &[]);
        assert_clear_refusal(&out, want, what);
    }
    let missing = scratch_dir("missing").unwrap().join("nothing-here");
    assert_clear_refusal(&report(&missing, &[]), "a maglev run folder?", "no folder");

    // Reported truly: a damaged side file is missing (unknown), never zero, and the
    // verdict stays the plant's.
    let d = copy_of(&good, "bad-hlog");
    std::fs::write(d.join("plant-jitter.hlog"), "#[garbage]\nnot,a,histogram\n").unwrap();
    std::fs::remove_file(d.join("plant.json")).unwrap();
    let out = report(&d, &["--json"]);
    assert!(out.status.success(), "{}", out.stderr);
    let r: serde_json::Value = serde_json::from_str(&out.stdout).unwrap();
    assert!(
        r["services"]["plant"]["period_jitter_ns"].is_null(),
        "{r:#}"
    );
    assert_eq!(
        r["stable"],
        serde_json::Value::Bool(true),
        "from the final loop stats: {r:#}"
    );

    let d = copy_of(&good, "bad-stats");
    std::fs::write(d.join("plant.json"), "{ not json").unwrap();
    std::fs::write(d.join("launcher.json"), "[1, 2").unwrap();
    let out = report(&d, &["--json"]);
    assert!(out.status.success(), "{}", out.stderr);
    let r: serde_json::Value = serde_json::from_str(&out.stdout).unwrap();
    assert!(
        r["source"]["verdict"]
            .as_str()
            .unwrap()
            .starts_with("run.mcap"),
        "an unreadable plant.json is not a source: {r:#}"
    );
    assert_eq!(r["stable"], serde_json::Value::Bool(true), "{r:#}");
    assert!(
        r["exit"].as_object().unwrap().is_empty(),
        "no exit records invented: {r:#}"
    );
}

/// Bridge configs and live-view options that are not valid: each refused with a
/// message naming the problem (`maglev bridge --check` loads and validates only),
/// and a bridge that cannot reach its plant ends with an error saying so.
#[test]
fn bad_bridge_configs_and_live_options_are_refused() {
    let dir = scratch_dir("bad-bridge").unwrap();
    let ev = r#"{ stream = "events", direction = "to-zenoh" }"#;
    for (i, (content, want)) in [
        (
            "[bridge]\nstreams = [{ stream = \"handshake\", direction = \"from-zenoh\" }]\n",
            "handshake and command cross together",
        ),
        ("[bridge]\nside = \"sideways\"\n", "unknown variant `sideways`"),
        (
            &*format!(
                "[bridge]\nstreams = [{ev}, {{ stream = \"events\", direction = \"from-zenoh\" }}]\n"
            ),
            "is listed twice",
        ),
        (
            "[bridge]\nstreams = [{ stream = \"command\", direction = \"from-zenoh\", every = 2 }, { stream = \"handshake\", direction = \"from-zenoh\" }]\n",
            "never decimated",
        ),
        ("[bridge]\nstreams = []\n", "nothing to do"),
        (
            &*format!("[bridge]\nlease_ms = 5\nstreams = [{ev}]\n"),
            "`bridge.lease_ms` = 5",
        ),
        (
            &*format!("[bridge]\nstreams = [{ev}]\n[bridge.live]\nenabled = true\nrate_hz = 0\n"),
            "`bridge.live.rate_hz` = 0",
        ),
        (
            &*format!("[bridge]\nconnect = [\"udp/1.2.3.4:5\"]\nstreams = [{ev}]\n"),
            "this build has tcp/ (loopback only) and tls/",
        ),
        (
            &*format!("[bridge]\nconnect = [\"tcp/\"]\nstreams = [{ev}]\n"),
            "has no :<port>",
        ),
        (
            &*format!("[bridge]\nconnect = [\"tcp/127.0.0.1:99999\"]\nstreams = [{ev}]\n"),
            "is not a number from 0 to 65535",
        ),
        (
            &*format!("[bridge]\nconnect = [\"tcp/not a host!:1\"]\nstreams = [{ev}]\n"),
            "is not an IPv4 address",
        ),
        (
            &*format!("[bridge]\nconnect = [\"tcp/192.0.2.10:7447\"]\nstreams = [{ev}]\n"),
            "is not loopback",
        ),
        (
            &*format!("[bridge]\nconnect = [\"tls/127.0.0.1:7447\"]\nstreams = [{ev}]\n"),
            "tls/ needs [bridge.tls]",
        ),
        (
            &*format!("[bridge]\nkey_prefix = \"a//b\"\nstreams = [{ev}]\n"),
            "`bridge.key_prefix`",
        ),
        (
            &*format!("[bridge]\nstreams = [{ev}]\n[bridge.live]\nenabled = true\nlisten = \":8765\"\n"),
            "`bridge.live.listen`",
        ),
        (
            &*format!("[bridge]\nstreams = [{ev}]\n[bridge.live]\nenabled = true\nlisten = \"999.1.1.1:80\"\n"),
            "`bridge.live.listen`",
        ),
        (
            "[bridge]\nstreams = [{ stream = \"truth\", direction = \"from-zenoh\" }]\n",
            "the plant's truth crosses to-zenoh on the plant side",
        ),
        (
            "[bridge]\nside = \"remote\"\nstreams = [{ stream = \"sensor\", direction = \"to-zenoh\" }]\n",
            "the plant's sensor crosses from-zenoh on the remote side",
        ),
    ]
    .iter()
    .enumerate()
    {
        let cfg = dir.join(format!("bridge-{i}.toml"));
        std::fs::write(&cfg, content).unwrap();
        let out = run(
            "maglev",
            &["bridge", "--config", cfg.to_str().unwrap(), "--check"],
            T,
        )
        .unwrap();
        assert_clear_refusal(&out, want, &format!("bridge config {content:?}"));
    }
    // No plant behind the plant side; no plant across the link for the remote side.
    for (content, want) in [
        (
            "[run]\nconnect_timeout_ms = 200\n[bridge]\nstreams = [{ stream = \"sensor\", direction = \"to-zenoh\" }]\n",
            "start the plant first",
        ),
        (
            "[run]\nconnect_timeout_ms = 300\n[bridge]\nside = \"remote\"\nconnect = [\"tcp/127.0.0.1:9\"]\nstreams = [{ stream = \"sensor\", direction = \"from-zenoh\" }]\n",
            "no plant seen across the bridge within 300 ms",
        ),
    ] {
        let cfg = dir.join("bridge-alone.toml");
        std::fs::write(&cfg, content).unwrap();
        let ns = maglev_e2e::unique("e2e-bad-bridge");
        let out = run(
            "maglev",
            &[
                "bridge",
                "--config",
                cfg.to_str().unwrap(),
                "--namespace",
                &ns,
            ],
            T,
        )
        .unwrap();
        assert_clear_refusal(&out, want, &format!("bridge {content:?}"));
    }
    for (args, want) in [
        (
            &["run", "--live", "nonsense"][..],
            "`--live.listen` = \"nonsense\"",
        ),
        (
            &["run", "--live", "127.0.0.1:8765", "--live-rate-hz", "5000"][..],
            "`--live.rate_hz` = 5000",
        ),
        (&["run", "--live-rate-hz", "50"][..], "--live"),
        (
            &["run", "--live", "nohost.invalid:8765"][..],
            "--live nohost.invalid:8765: the live view cannot listen there",
        ),
    ] {
        let out = run("maglev", args, T).unwrap();
        assert_clear_refusal(&out, want, &format!("{args:?}"));
    }
}

/// A live-view address that cannot be listened on, and `report --config` on a
/// folder that has its config: each refused before anything is done, naming it.
#[test]
fn unusable_live_addresses_and_a_second_config_are_refused() {
    // `report --config` on a folder that has its config.toml: refused, the file
    // untouched.
    let folder = scratch_dir("report-config").unwrap();
    std::fs::write(folder.join("config.toml"), "# the run's own\n").unwrap();
    let f = folder.to_str().unwrap();
    let out = run(
        "maglev",
        &["report", f, "--config", "deploy/default.toml"],
        T,
    )
    .unwrap();
    assert_clear_refusal(
        &out,
        "--config is for a run folder without one",
        "report --config",
    );
    let kept = std::fs::read_to_string(folder.join("config.toml")).unwrap();
    assert_eq!(kept, "# the run's own\n");
    // A busy address: refused before anything starts, naming it.
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = busy.local_addr().unwrap().to_string();
    let dir = scratch_dir("live-busy").unwrap().join("run");
    let d = dir.to_str().unwrap();
    let out = run("maglev", &["run", "--live", &addr, "--out", d], T).unwrap();
    let want = format!("--live {addr}: the live view cannot listen there");
    assert_clear_refusal(&out, &want, "a busy live address");
    assert!(
        out.stderr.contains("Address already in use"),
        "{}",
        out.stderr
    );
    assert!(!dir.exists(), "nothing started: no run folder");
}
