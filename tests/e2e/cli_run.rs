//! `maglev run`: the three services as separate processes over iceoryx2.
//!
//! These tests pin processes to cores with SCHED_FIFO where permitted, so they run
//! one at a time (a lock), each in its own iceoryx2 namespace, each with a hard
//! timeout.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use maglev_e2e::{bin_dir, binary, repo_root, run, scratch_dir, unique};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
const T: Duration = Duration::from_secs(120);

fn maglev_run(args: &[&str]) -> (Value, i32) {
    maglev_e2e::maglev_run("run", args).unwrap()
}

/// A core registry of this test's own (mode 0700, as the launcher requires), so
/// that pinned runs of other tests cannot change where this one's runs go.
fn own_core_registry(prefix: &str) -> std::path::PathBuf {
    use std::os::unix::fs::PermissionsExt as _;
    let reg = scratch_dir(prefix).unwrap().join("cores");
    std::fs::create_dir(&reg).unwrap();
    std::fs::set_permissions(&reg, std::fs::Permissions::from_mode(0o700)).unwrap();
    reg
}

fn logs(r: &Value) -> String {
    maglev_e2e::run_logs(r)
}

fn no_services_left(ns: &str) {
    let left = maglev_e2e::services_left(ns).unwrap();
    assert!(left.is_none(), "stale iceoryx2 services of {ns}:\n{left:?}");
}

#[test]
fn realtime_run_levitates_the_rotor_across_processes() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (r, code) = maglev_run(&["--duration", "2"]);
    assert_eq!(code, 0, "exit {}\n{}", r["exit"], logs(&r));
    assert_eq!(r["mode"], "realtime");
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}");
    let plant = &r["services"]["plant"];
    assert_eq!(plant["ticks"], 20_000);
    // The controller answered (nearly) every frame, across the process boundary.
    let answered = r["services"]["controller"]["ticks"].as_u64().unwrap();
    assert!(answered >= 19_000, "controller answered {answered} frames");
    assert!(
        r["closed_loop"]["sensor_to_command_ns"]["count"]
            .as_u64()
            .unwrap()
            >= 19_000
    );
    // The disturbance really moved the rotor, and it was held within limits.
    let rmax = r["max_radial_displacement_m"].as_f64().unwrap();
    assert!(rmax > 1e-5 && rmax < 0.002, "max r {rmax}");
    // Every published sample is accounted for: recorded by the logger or lost.
    let recorded = &r["mcap_messages"];
    let lost = &r["lost_by_stream"];
    assert_eq!(
        recorded["/maglev/sensor"].as_u64().unwrap() + lost["sensor"].as_u64().unwrap(),
        20_000
    );
    for s in ["plant", "controller", "logger"] {
        let svc = &r["services"][s];
        for k in [
            "pid",
            "sched",
            "priority",
            "mlocked",
            "ticks",
            "deadline_misses",
        ] {
            assert!(!svc[k].is_null(), "{s}.{k} missing");
        }
        for k in ["p50", "p99", "p999", "max"] {
            assert!(svc["period_jitter_ns"][k].is_u64(), "{s} jitter {k}");
        }
    }
    no_services_left(r["namespace"].as_str().unwrap());
}

#[test]
fn lockstep_runs_are_bit_exact_and_match_the_in_process_simulation() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let args = ["--mode", "lockstep", "--duration", "1", "--seed", "7"];
    let (a, ca) = maglev_run(&args);
    let (b, cb) = maglev_run(&args);
    assert_eq!((ca, cb), (0, 0));
    let da = a["digest"].as_str().unwrap();
    assert_eq!(da.len(), 64);
    assert_eq!(a["digest"], b["digest"]);
    assert_eq!(a["stale_ticks"], 0);
    let out = run(
        "maglev",
        &[
            "simulate",
            "--json",
            "--scenario",
            "dynamic-environment",
            "--duration",
            "1",
            "--seed",
            "7",
        ],
        T,
    )
    .unwrap();
    let sim: Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(sim["runs"][0]["digest"].as_str().unwrap(), da);
    // A different seed is a different trajectory.
    let (c, _) = maglev_run(&["--mode", "lockstep", "--duration", "1", "--seed", "8"]);
    assert_ne!(c["digest"], a["digest"]);
}

#[test]
fn sigint_stops_everything_and_leaves_no_iceoryx2_resources() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("sigint").unwrap();
    let ns = unique("e2e-sigint");
    let mut child = Command::new(binary("maglev").unwrap())
        .args([
            "run",
            "--json",
            "--duration",
            "60",
            "--namespace",
            &ns,
            "--out",
        ])
        .arg(&dir)
        .current_dir(repo_root())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Let the services come up and run for a while.
    let start = Instant::now();
    while !dir.join("config.toml").exists() && start.elapsed() < T {
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(1500));
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("maglev run did not stop within 30 s of SIGINT");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    // A clean stop: 3 (STABLE for the part that ran: a verdict not fully
    // checked), or 1 if a host stall dropped the rotor before the SIGINT; never a
    // failed service, never 0 (the run did not cover what was asked).
    let expected = if r["stable"] == Value::Bool(true) {
        3
    } else {
        1
    };
    assert_eq!(
        status.code(),
        Some(expected),
        "{status:?}: stable {}",
        r["stable"]
    );
    assert_eq!(r["interrupted"], Value::Bool(true));
    let ticks = r["services"]["plant"]["ticks"].as_u64().unwrap();
    assert!(ticks > 0 && ticks < 600_000, "plant ticks {ticks}");
    for s in ["plant", "controller", "logger"] {
        assert_eq!(
            r["exit"][s]["killed"],
            Value::Bool(false),
            "{s} needed SIGKILL"
        );
    }
    no_services_left(&ns);
}

fn short_timeouts_config(dir: &std::path::Path) -> String {
    let p = dir.join("fast-timeouts.toml");
    std::fs::write(
        &p,
        "scenario = \"dynamic-environment\"\n[run]\nconnect_timeout_ms = 300\n",
    )
    .unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn a_controller_that_never_connects_ends_the_run_at_the_connect_timeout() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("nocontroller").unwrap();
    let cfg = short_timeouts_config(&dir);
    // A "controller" that never announces itself (and stops cleanly on SIGINT).
    let idle = "sh -c 'trap \"exit 0\" INT TERM; while :; do sleep 0.05; done'";
    let (r, code) = maglev_run(&[
        "--config",
        &cfg,
        "--duration",
        "0.5",
        "--controller-cmd",
        idle,
    ]);
    assert_eq!(code, 2, "a run that never got a controller failed: {r:#}");
    // Never an unpowered run with a verdict: nothing was simulated.
    assert!(r["stable"].is_null(), "{r:#}");
    assert!(r["services"]["plant"]["ticks"].is_null(), "{r:#}");
    let log = std::fs::read_to_string(
        std::path::Path::new(r["run_dir"].as_str().unwrap()).join("plant.log"),
    )
    .unwrap();
    assert!(
        log.contains("no controller announced itself") && log.contains("300 ms"),
        "{log}"
    );
}

#[test]
fn a_controller_that_exits_before_connecting_ends_the_run_at_once() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (r, code) = maglev_run(&[
        "--duration",
        "5",
        "--controller-cmd",
        "sh -c 'echo cannot load my gains >&2; exit 3'",
    ]);
    assert_eq!(code, 2, "{r:#}");
    let why = r["early_failure"].as_str().unwrap_or_default();
    assert!(
        why.contains("exited before connecting")
            && why.contains("exit status: 3")
            && why.contains("cannot load my gains"),
        "{why}"
    );
    assert!(r["stable"].is_null(), "{r:#}");
    // At once: the launcher ended the run on the controller's exit, the plant did not
    // wait out its connect timeout.
    let plant = maglev_e2e::run_log(&r, "plant");
    assert!(!plant.contains("no controller announced itself"), "{plant}");
}

#[test]
fn controller_crash_mid_run_is_detected_and_reported() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("crash").unwrap();
    let cfg = short_timeouts_config(&dir);
    let ctl = bin_dir().join("maglev");
    let cmd = format!("{} controller --die-after-frames 3000", ctl.display());
    for mode in ["realtime", "lockstep"] {
        let (r, code) = maglev_run(&[
            "--config",
            &cfg,
            "--mode",
            mode,
            "--duration",
            "1",
            "--controller-cmd",
            &cmd,
        ]);
        assert_eq!(
            code, 2,
            "{mode}: the crashed controller must be reported: {r:#}"
        );
        assert_eq!(r["exit"]["controller"]["success"], Value::Bool(false));
        assert_eq!(
            r["services"]["plant"]["ticks"], 10_000,
            "{mode}: the plant ran to the end"
        );
        let stale = r["stale_ticks"].as_u64().unwrap();
        assert!(stale >= 6_000, "{mode}: stale ticks {stale}");
        assert!(r["safe_state_ticks"].as_u64().unwrap() > 0);
        // Controller lost: an event and a report line, in both modes.
        let lost = r["controller"]["lost_at_tick"].as_u64();
        assert!(
            lost.is_some_and(|t| (3_000..10_000).contains(&t)),
            "{mode}: lost at {lost:?}: {r:#}"
        );
        let md = std::fs::read_to_string(
            std::path::Path::new(r["run_dir"].as_str().unwrap()).join("report.md"),
        )
        .unwrap();
        assert!(md.contains("controller lost"), "{mode}: {md}");
        // The unpowered rotor lands on the touchdown bearings instead of falling:
        // NOT STABLE, contacts counted, |z| within the 2 mm clearance plus the
        // contact's penetration.
        assert_eq!(r["stable"], Value::Bool(false), "{mode}: {r:#}");
        let td = &r["touchdown"];
        assert!(td["contacts"].as_u64() >= Some(1), "{mode}: {td}");
        assert!(td["on_bearings_s"].as_f64() > Some(0.1), "{mode}: {td}");
        let z = r["max_axial_displacement_m"].as_f64().unwrap();
        assert!((0.002..0.0025).contains(&z), "{mode}: max |z| {z}");
        assert!(md.contains("touchdown(s)"), "{mode}: {md}");
        // The dead controller's iceoryx2 node was cleaned up.
        no_services_left(r["namespace"].as_str().unwrap());
    }
}

#[test]
fn a_second_controller_is_refused_with_a_clear_error() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ns = unique("e2e-two");
    let maglev = binary("maglev").unwrap();
    let spawn = |args: &[&str]| {
        Command::new(&maglev)
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut plant = spawn(&["plant", "--namespace", &ns, "--ticks", "40000"]);
    let mut first = spawn(&["controller", "--namespace", &ns]);
    std::thread::sleep(Duration::from_millis(800));
    let second = run(
        "maglev",
        &["controller", "--namespace", &ns],
        Duration::from_secs(20),
    )
    .unwrap();
    for p in [&first, &plant] {
        let _ = Command::new("kill")
            .args(["-INT", &p.id().to_string()])
            .status();
    }
    let _ = first.wait();
    let _ = plant.wait();
    assert!(!second.status.success());
    assert!(
        second.stderr.contains("already has a publisher") && second.stderr.contains("controller"),
        "{}",
        second.stderr
    );
    no_services_left(&ns);
}

#[test]
fn a_run_without_logger_reports_losses_as_unknown_and_still_writes_report_md() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (r, code) = maglev_run(&["--duration", "0.5", "--no-logger"]);
    assert_eq!(code, 0, "exit {}\n{}", r["exit"], logs(&r));
    assert_eq!(r["services"]["plant"]["ticks"], 5_000);
    assert!(r["services"]["logger"].is_null(), "{r:#}");
    // Nothing was recorded, so nothing can be called lost (or not lost).
    assert!(r["lost_samples"].is_null(), "{}", r["lost_samples"]);
    let dir = std::path::Path::new(r["run_dir"].as_str().unwrap());
    assert!(!dir.join("run.mcap").exists());
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("No recording"), "{md}");
    assert!(
        md.contains(
            "Losses unknown (published: plant.json, controller.json; recorded: nothing recorded)"
        ),
        "{md}"
    );
    // Percentiles come from the interval logs: one jitter sample per tick.
    assert_eq!(
        r["services"]["plant"]["period_jitter_ns"]["count"], 5_000,
        "{r:#}"
    );
    assert!(dir.join("plant-latency.png").is_file());
}

#[test]
fn a_controller_program_gets_the_rt_controller_placement_of_the_mode() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = format!("{} controller", bin_dir().join("maglev").display());
    // Neither the registry nor its parent exists, as after a reboot empties
    // /dev/shm: the launcher makes both.
    let reg = scratch_dir("placement-registry")
        .unwrap()
        .join("after-reboot")
        .join("cores");
    let env = [("MAGLEV_CORE_REGISTRY", reg.to_str().unwrap())];
    for mode in ["realtime", "lockstep"] {
        let (r, code) = maglev_e2e::maglev_run_with_env(
            "run",
            &[
                "--mode",
                mode,
                "--duration",
                "0.3",
                "--controller-cmd",
                &cmd,
            ],
            &env,
        )
        .unwrap();
        assert_eq!(code, 0, "{mode}: {}\n{}", r["exit"], logs(&r));
        let p = &r["controller"]["placement"];
        // The built-in [rt.controller]: core 1, SCHED_FIFO 80 in realtime; lockstep
        // keeps SCHED_OTHER and, as deploy/default.toml sets no core, no pinning:
        // every CPU this process may use.
        let all = std::thread::available_parallelism().unwrap().get();
        match mode {
            "realtime" => assert_eq!(p["cpus"], serde_json::json!([1]), "{mode}: {p}"),
            _ => assert_eq!(p["cpus"].as_array().unwrap().len(), all, "{mode}: {p}"),
        }
        let privileged = r["services"]["plant"]["sched"] == "fifo"
            || r["services"]["controller"]["sched"] == "fifo";
        match (mode, privileged) {
            ("realtime", true) => {
                assert_eq!(
                    (p["sched"].as_str(), p["priority"].as_i64()),
                    (Some("fifo"), Some(80)),
                    "{p}"
                );
            }
            ("realtime", false) => assert_eq!(p["sched"], "other", "{p}"),
            _ => assert_eq!(
                (p["sched"].as_str(), p["priority"].as_i64()),
                (Some("other"), Some(0)),
                "{p}"
            ),
        }
        assert_eq!(r["controller"]["runner"], "builtin");
    }
    // A core the config sets is kept in lockstep too.
    let dir = scratch_dir("pinned-lockstep").unwrap();
    let cfg = dir.join("pinned.toml");
    std::fs::write(
        &cfg,
        "scenario = \"dynamic-environment\"\n[rt.controller]\ncore = 1\n",
    )
    .unwrap();
    let (r, code) = maglev_run(&[
        "--config",
        cfg.to_str().unwrap(),
        "--mode",
        "lockstep",
        "--duration",
        "0.3",
        "--controller-cmd",
        &cmd,
    ]);
    assert_eq!(code, 0, "{}\n{}", r["exit"], logs(&r));
    let p = &r["controller"]["placement"];
    assert_eq!(p["cpus"], serde_json::json!([1]), "{p}");
}

#[test]
fn lockstep_keeps_off_a_core_a_pinned_run_holds_and_a_pinned_run_names_the_sharer() {
    use std::io::Write as _;
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let reg = own_core_registry("held-core");
    // This test plays a pinned run on core 0: it holds the core's lock.
    let mut held = std::fs::File::create(reg.join("core-0.lock")).unwrap();
    writeln!(held, "4242").unwrap();
    held.lock().unwrap();
    let env = [("MAGLEV_CORE_REGISTRY", reg.to_str().unwrap())];
    let cmd = format!("{} controller", bin_dir().join("maglev").display());
    let ctl = ["--duration", "0.3", "--controller-cmd", &cmd];
    let lockstep: Vec<&str> = ["--mode", "lockstep"].iter().chain(&ctl).copied().collect();
    let (r, code) = maglev_e2e::maglev_run_with_env("held-lockstep", &lockstep, &env).unwrap();
    assert_eq!(code, 0, "{}\n{}", r["exit"], logs(&r));
    let note = r["placement"]["note"].as_str().unwrap();
    assert!(note.contains("core 0 (launcher pid 4242)"), "{note}");
    assert_eq!(r["placement"]["how"], "unpinned", "{:#}", r["placement"]);
    let cpus: Vec<u64> = r["controller"]["placement"]["cpus"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_u64().unwrap())
        .collect();
    let all = std::thread::available_parallelism().unwrap().get();
    if all >= 2 {
        // Every core but the held one.
        assert!(
            !cpus.contains(&0) && cpus.len() == all - 1,
            "{cpus:?}: {note}"
        );
    } else {
        assert!(note.contains("all held"), "{note}");
    }
    // A realtime run pins where its config says, and names the run it shares with.
    let (r, code) = maglev_e2e::maglev_run_with_env("held-realtime", &ctl, &env).unwrap();
    assert_eq!(code, 0, "{}\n{}", r["exit"], logs(&r));
    let note = r["placement"]["note"].as_str().unwrap();
    assert_eq!(r["placement"]["how"], "pinned", "{:#}", r["placement"]);
    assert!(
        note.contains("shared with another maglev run")
            && note.contains("core 0 (launcher pid 4242)"),
        "{note}"
    );
    // The cores the realtime run held are free again once it ended.
    let core1 = std::fs::OpenOptions::new()
        .write(true)
        .open(reg.join("core-1.lock"))
        .unwrap();
    assert!(core1.try_lock().is_ok(), "core 1 still held after the run");
}

#[test]
fn a_second_run_on_a_live_namespace_is_refused_naming_the_owner() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ns = unique("e2e-owned");
    let first_dir = scratch_dir("owned-first").unwrap();
    let mut first = Command::new(binary("maglev").unwrap())
        // Lockstep: long enough (seconds of wall time) and immune to host stalls, so
        // that only the second run could disturb it.
        .args([
            "run",
            "--mode",
            "lockstep",
            "--duration",
            "20",
            "--namespace",
            &ns,
            "--out",
        ])
        .arg(&first_dir)
        .current_dir(repo_root())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the first run's plant is up (its stats file is written at the end,
    // its log at the start).
    let start = Instant::now();
    while !std::fs::read_to_string(first_dir.join("plant.log"))
        .unwrap_or_default()
        .contains("bound the controller")
    {
        assert!(start.elapsed() < T, "the first run did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    let second_dir = scratch_dir("owned-second").unwrap();
    let second = run(
        "maglev",
        &[
            "run",
            "--duration",
            "1",
            "--namespace",
            &ns,
            "--out",
            second_dir.to_str().unwrap(),
        ],
        T,
    )
    .unwrap();
    let status = first.wait().unwrap();
    assert!(status.success(), "the first run was disturbed: {status:?}");
    assert_eq!(second.status.code(), Some(2), "{}", second.stderr);
    assert!(
        second
            .stderr
            .contains(&format!("namespace `{ns}` is in use"))
            && second
                .stderr
                .contains(&format!("launcher pid {}", first.id())),
        "{}",
        second.stderr
    );
    assert!(
        !second_dir.join("plant.log").exists(),
        "the second run started a service"
    );
    no_services_left(&ns);
}

/// Two launchers started at the same moment on one namespace: exactly one runs
/// (to its end, undisturbed), the other is refused naming the namespace, and
/// starts nothing. Repeated, since a race shows only now and then.
#[test]
fn of_two_runs_started_together_on_one_namespace_exactly_one_runs() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    for round in 0..3 {
        let ns = unique("e2e-race");
        let dirs = [
            scratch_dir("race-a").unwrap(),
            scratch_dir("race-b").unwrap(),
        ];
        let runs: Vec<_> = dirs
            .iter()
            .map(|d| {
                let (ns, d) = (ns.clone(), d.to_str().unwrap().to_string());
                std::thread::spawn(move || {
                    let args = ["run", "--mode", "lockstep", "--duration", "0.3"];
                    let mut all = args.to_vec();
                    all.extend(["--namespace", &ns, "--out", &d]);
                    run("maglev", &all, T).unwrap()
                })
            })
            .collect();
        let outs: Vec<_> = runs.into_iter().map(|h| h.join().unwrap()).collect();
        let codes: Vec<_> = outs.iter().map(|o| o.status.code()).collect();
        let ran = codes.iter().filter(|c| **c == Some(0)).count();
        let refused: Vec<_> = outs.iter().filter(|o| o.status.code() == Some(2)).collect();
        assert_eq!(
            (ran, refused.len()),
            (1, 1),
            "round {round}: {codes:?}: {outs:?}"
        );
        assert!(
            refused[0]
                .stderr
                .contains(&format!("namespace `{ns}` is in use")),
            "{}",
            refused[0].stderr
        );
        no_services_left(&ns);
    }
}

#[test]
fn a_non_finite_plant_state_is_not_stable_and_names_the_tick() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // Every config that passes validation keeps the state finite, so the plant's
    // hidden fault injection publishes a NaN position in the truth of tick 700.
    let (r, code) = maglev_e2e::maglev_run_with_env(
        "non-finite",
        &["--mode", "lockstep", "--duration", "0.2"],
        &[("MAGLEV_INJECT_NAN_AT_TICK", "700")],
    )
    .unwrap();
    assert_eq!(r["stable"], Value::Bool(false), "{r:#}");
    assert_eq!(code, 1, "NOT STABLE: {}", logs(&r));
    assert_eq!(r["non_finite_at_tick"].as_u64(), Some(700), "{r:#}");
    // No finite maximum is claimed for a trajectory that went non-finite.
    assert!(r["max_radial_displacement_m"].is_null(), "{r:#}");
}

#[test]
fn a_plant_killed_mid_run_gives_no_verdict_and_names_its_death() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("plant-killed").unwrap();
    let ns = unique("e2e-plant-killed");
    let child = Command::new(binary("maglev").unwrap())
        .args(["run", "--duration", "4", "--namespace", &ns, "--out"])
        .arg(&dir)
        .current_dir(repo_root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !std::fs::read_to_string(dir.join("plant.log"))
        .unwrap_or_default()
        .contains("bound the controller")
    {
        assert!(start.elapsed() < T, "the run did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(1000));
    let config = format!("plant --config {}", dir.join("config.toml").display());
    let killed = Command::new("pkill")
        .args(["-KILL", "-f", &config])
        .status()
        .unwrap();
    assert!(killed.success(), "no plant process matched `{config}`");
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(2), "{stdout}");
    assert!(stdout.contains("rotor: NO VERDICT"), "{stdout}");
    assert!(
        stdout.contains("FAILED: the plant did not exit cleanly (killed by signal 9 (SIGKILL))"),
        "{stdout}"
    );
    assert!(!stdout.contains("rotor: STABLE"), "{stdout}");
    no_services_left(&ns);
}
