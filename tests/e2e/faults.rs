//! Faults injected into a live `maglev run`: SIGKILL and SIGSTOP of each service and
//! SIGKILL of the launcher. Each test asserts what the report says and that nothing
//! is left behind (no process of the run, no iceoryx2 service of its namespace).
//!
//! One test at a time (a lock): they pin processes and signal them by the run
//! folder's path, each in its own namespace, each with a hard timeout.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use maglev_e2e::{binary, repo_root, run, scratch_dir, services_left, unique};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
const T: Duration = Duration::from_secs(120);

/// A `maglev run` in the background.
struct Live {
    child: Child,
    dir: PathBuf,
    ns: String,
}

impl Live {
    /// The run started, its loop running (every controller bound, the
    /// logger subscribed: a service killed before then fails the start-up, not
    /// the run).
    fn start(prefix: &str, args: &[&str]) -> Live {
        let live = Live::spawn(prefix, &unique(&format!("e2e-{prefix}")), args);
        live.wait_for_log("plant", "the loop starts");
        live
    }

    /// The run started, in namespace `ns`, not waited for.
    fn spawn(prefix: &str, ns: &str, args: &[&str]) -> Live {
        Live::spawn_from(Command::new(binary("maglev").unwrap()), prefix, ns, args)
    }

    /// [`Live::spawn`] with SIGINT and SIGTERM blocked in the launcher from its
    /// start (as a Ray worker starts its tasks: the mask survives `exec`).
    fn spawn_with_sigint_blocked(prefix: &str, ns: &str, args: &[&str]) -> Live {
        let mut c = Command::new(maglev_e2e::python().unwrap());
        c.args([
            "-c",
            "import os, signal, sys; \
             signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGINT, signal.SIGTERM]); \
             os.execv(sys.argv[1], sys.argv[1:])",
        ])
        .arg(binary("maglev").unwrap());
        Live::spawn_from(c, prefix, ns, args)
    }

    fn spawn_from(mut c: Command, prefix: &str, ns: &str, args: &[&str]) -> Live {
        let dir = scratch_dir(prefix).unwrap();
        let ns = ns.to_string();
        let child = c
            .args(["run", "--namespace", &ns, "--out"])
            .arg(&dir)
            .args(args)
            .current_dir(repo_root())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        Live { child, dir, ns }
    }

    fn wait_for_log(&self, service: &str, text: &str) {
        let start = Instant::now();
        while !std::fs::read_to_string(self.dir.join(format!("{service}.log")))
            .unwrap_or_default()
            .contains(text)
        {
            assert!(start.elapsed() < T, "{service}.log never said `{text}`");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The pid of `service` of this run: the controller's from the plant's log
    /// (it is started without arguments), the others matched by their config path.
    fn pid(&self, service: &str) -> i32 {
        if service == "controller" {
            // The last binding of the controller named `main` (a run may bind a
            // fallback or shadows too).
            let log = std::fs::read_to_string(self.dir.join("plant.log")).unwrap();
            let line = log
                .lines()
                .rfind(|l| l.contains("bound the controller pid ") && l.contains(" as `main` "))
                .unwrap();
            let tail = line.rsplit("bound the controller pid ").next().unwrap();
            return tail
                .split(|c: char| !c.is_ascii_digit())
                .next()
                .and_then(|p| p.parse().ok())
                .unwrap();
        }
        let pattern = format!(
            "{service} --config {}",
            self.dir.join("config.toml").display()
        );
        let out = Command::new("pgrep")
            .args(["-f", &pattern])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        let pids: Vec<i32> = text
            .split_whitespace()
            .filter_map(|p| p.parse().ok())
            .collect();
        assert_eq!(pids.len(), 1, "processes matching `{pattern}`: {pids:?}");
        pids[0]
    }

    fn signal(pid: i32, sig: &str) {
        let ok = Command::new("kill")
            .args([&format!("-{sig}"), &pid.to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill -{sig} {pid}");
    }

    /// Waits for the launcher (hard timeout); its exit code and stdout.
    fn finish(mut self) -> (i32, String, PathBuf, String) {
        let start = Instant::now();
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            if start.elapsed() > T {
                let _ = self.child.kill();
                panic!("the run did not end within {T:?}");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut stdout = String::new();
        if let Some(mut o) = self.child.stdout.take() {
            use std::io::Read as _;
            let _ = o.read_to_string(&mut stdout);
        }
        (
            status.code().unwrap_or(-1),
            stdout,
            self.dir.clone(),
            self.ns.clone(),
        )
    }
}

fn report(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

fn stats(dir: &Path, service: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join(format!("{service}.json"))).unwrap())
        .unwrap()
}

/// No process of the run is left, and no iceoryx2 service of its namespace.
fn nothing_left(dir: &Path, ns: &str) {
    let pattern = dir.join("config.toml").display().to_string();
    let start = Instant::now();
    loop {
        let out = Command::new("pgrep")
            .args(["-f", &pattern])
            .output()
            .unwrap();
        if out.stdout.is_empty() {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "processes of the run left: {}",
            String::from_utf8_lossy(&out.stdout)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let left = services_left(ns).unwrap();
    assert!(left.is_none(), "iceoryx2 services of {ns} left:\n{left:?}");
}

/// `maglev report DIR` rebuilds the report from what the run left.
fn report_rebuilds(dir: &Path) -> Value {
    let out = run("maglev", &["report", dir.to_str().unwrap(), "--json"], T).unwrap();
    let r: Value = serde_json::from_str(&out.stdout)
        .unwrap_or_else(|e| panic!("maglev report: {e}: {}", out.stderr));
    // 4 (damaged_recording) exactly when the recording is cut short or damaged.
    let damaged = r["mcap_truncated"] == Value::Bool(true) || !r["mcap_damaged"].is_null();
    assert_eq!(
        out.status.code(),
        Some(if damaged { 4 } else { 0 }),
        "{}",
        out.stderr
    );
    r
}

#[test]
fn a_killed_plant_stops_controller_and_logger_and_the_report_names_its_death() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // Lockstep, so that a host stall before the kill cannot drop the rotor.
    let live = Live::start("kill-plant", &["--duration", "120", "--mode", "lockstep"]);
    std::thread::sleep(Duration::from_millis(500));
    Live::signal(live.pid("plant"), "KILL");
    let (code, stdout, dir, ns) = live.finish();
    assert_eq!(code, 2, "{stdout}");
    assert!(stdout.contains("rotor: NO VERDICT"), "{stdout}");
    assert!(stdout.contains("killed by signal 9 (SIGKILL)"), "{stdout}");
    // Both saw the plant end through their watchdog and stopped on their own, with
    // their final statistics written.
    for svc in ["controller", "logger"] {
        let s = stats(&dir, svc);
        let why = s["extra"]["stopped_because"].as_str().unwrap_or_default();
        assert!(why.starts_with("the plant (pid "), "{svc}: {s:#}");
        assert!(
            s["extra"]["plant_death_seen_unix_s"].is_f64(),
            "{svc}: {s:#}"
        );
    }
    let r = report(&dir);
    assert!(r["stable"].is_null(), "{r:#}");
    assert!(r["incomplete"].is_string(), "{r:#}");
    assert_eq!(r["exit"]["plant"]["signal"], 9, "{r:#}");
    let rebuilt = report_rebuilds(&dir);
    assert!(rebuilt["stable"].is_null(), "{rebuilt:#}");
    nothing_left(&dir, &ns);
}

/// A controller SIGKILLed with no restart policy: the rotor drops, and the why
/// line names the loss and how the controller ended, not a stall.
#[test]
fn a_killed_controller_is_named_as_the_cause_of_the_safe_state() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let live = Live::start("kill-ctl", &["--duration", "3"]);
    std::thread::sleep(Duration::from_millis(500));
    Live::signal(live.pid("controller"), "KILL");
    let (code, stdout, dir, ns) = live.finish();
    // 2: a service failed (the controller, killed).
    assert_eq!(code, 2, "{stdout}");
    let why = stdout
        .lines()
        .find(|l| l.starts_with("why: for "))
        .unwrap_or_default();
    assert!(
        why.contains("was lost at tick")
            && why.contains("killed by signal 9 (SIGKILL)")
            && !why.contains("stall"),
        "{stdout}"
    );
    nothing_left(&dir, &ns);
}

/// A same-user process outside the run forges a final plant `LoopStats` (and four
/// events), then the plant is SIGKILLed: the verdict stays NO VERDICT, naming the
/// death, and the forgeries are counted as foreign, not believed.
#[test]
fn a_forged_final_plant_statistics_does_not_hide_a_killed_plant() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ns = unique("e2e-forge-kill");
    let mut probe = maglev_e2e::foreign_probe(&["forge", &ns], None).unwrap();
    let live = Live::spawn(
        "forge-kill",
        &ns,
        &["--mode", "lockstep", "--duration", "120"],
    );
    // The probe has sent its forgeries by the time it speaks (the plant 1000
    // ticks further); the run is long enough that it cannot come too late. It
    // stays until the frames stop.
    let sent = maglev_e2e::probe_said(&mut probe).unwrap();
    assert_eq!(sent["stats"], 3, "{sent}");
    assert_eq!(sent["run_went_on"], true, "{sent}");
    Live::signal(live.pid("plant"), "KILL");
    let (code, stdout, dir, ns) = live.finish();
    let _ = probe.wait();
    assert_eq!(code, 2, "{stdout}");
    assert!(stdout.contains("rotor: NO VERDICT"), "{stdout}");
    let r = report(&dir);
    assert!(r["stable"].is_null(), "{r:#}");
    assert_eq!(r["exit"]["plant"]["signal"], 9, "{r:#}");
    let cpu = r["services"]["plant"]["cpu_s"].as_f64().unwrap_or(0.0);
    assert!(
        cpu < 1000.0,
        "the forged plant CPU time was believed: {cpu} s"
    );
    assert_eq!(r["foreign_samples"]["events"], 4, "{r:#}");
    assert_eq!(r["foreign_samples"]["stats"], 3, "{r:#}");
    let rebuilt = report_rebuilds(&dir);
    assert!(rebuilt["stable"].is_null(), "{rebuilt:#}");
    nothing_left(&dir, &ns);
}

#[test]
fn a_stopped_plant_is_not_a_dead_one() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let live = Live::start("stop-plant", &["--duration", "2"]);
    std::thread::sleep(Duration::from_millis(300));
    let pid = live.pid("plant");
    Live::signal(pid, "STOP");
    std::thread::sleep(Duration::from_millis(200));
    Live::signal(pid, "CONT");
    let (code, stdout, dir, ns) = live.finish();
    // Nobody failed: the controller and the logger waited for the plant.
    assert_ne!(code, 2, "{stdout}");
    let r = report(&dir);
    for svc in ["plant", "controller", "logger"] {
        assert_eq!(r["exit"][svc]["success"], Value::Bool(true), "{svc}: {r:#}");
    }
    assert_eq!(r["services"]["plant"]["ticks"], 20_000, "{r:#}");
    for svc in ["controller", "logger"] {
        let why = &stats(&dir, svc)["extra"]["stopped_because"];
        // At the end of the run the plant exits first: that ending is fine, a
        // death during the stop is not what stopped them.
        assert!(
            why.is_null() || r["exit"]["plant"]["success"] == Value::Bool(true),
            "{svc}: {why}"
        );
    }
    // The stall shows: the plant's largest wake-up lateness is the stop.
    let max = r["services"]["plant"]["period_jitter_ns"]["max"]
        .as_u64()
        .unwrap();
    assert!(max >= 150_000_000, "plant jitter max {max} ns");
    assert!(
        stdout.contains("plant: its loop stalled for up to"),
        "{stdout}"
    );
    nothing_left(&dir, &ns);
}

#[test]
fn a_killed_logger_loses_samples_counted_by_the_producers() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let live = Live::start("kill-logger", &["--duration", "60", "--mode", "lockstep"]);
    // Killed once its recording holds a chunk (1 MiB uncompressed, flushed every
    // second): a logger killed before its first chunk leaves no readable message,
    // and the report then rightly says the count is unknown.
    let mcap = live.dir.join("run.mcap");
    let until = std::time::Instant::now() + Duration::from_secs(20);
    while std::fs::metadata(&mcap).map_or(0, |m| m.len()) < 100_000
        && std::time::Instant::now() < until
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    Live::signal(live.pid("logger"), "KILL");
    let (code, stdout, dir, ns) = live.finish();
    assert_eq!(code, 2, "the logger failed: {stdout}");
    let r = report(&dir);
    // Simulated time is the plant's ticks, not the recording's end.
    assert_eq!(r["services"]["plant"]["ticks"], 600_000, "{r:#}");
    assert!(
        (r["simulated_s"].as_f64().unwrap() - 60.0).abs() < 1e-9,
        "{r:#}"
    );
    // The producers' own counts against what the (truncated) recording holds.
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}");
    let lost = r["lost_samples"].as_u64().unwrap();
    assert!(lost > 100_000, "lost {lost}: {r:#}");
    assert!(
        r["source"]["losses"]
            .as_str()
            .unwrap()
            .starts_with("published: plant.json, controller.json"),
        "{r:#}"
    );
    assert_eq!(r["exit"]["logger"]["signal"], 9, "{r:#}");
    let rebuilt = report_rebuilds(&dir);
    assert_eq!(rebuilt["lost_samples"], r["lost_samples"]);
    nothing_left(&dir, &ns);
}

#[test]
fn a_killed_launcher_takes_its_services_with_it_and_the_report_can_be_rebuilt() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let live = Live::start("kill-launcher", &["--duration", "30"]);
    std::thread::sleep(Duration::from_millis(500));
    let launcher = i32::try_from(live.child.id()).unwrap();
    Live::signal(launcher, "KILL");
    let (code, _, dir, ns) = live.finish();
    assert_eq!(code, -1, "killed by a signal");
    // The services got SIGTERM (parent-death signal) and stopped cleanly, each with
    // its final statistics.
    let start = Instant::now();
    while !["plant", "controller", "logger"]
        .iter()
        .all(|s| dir.join(format!("{s}.json")).is_file())
    {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the services did not stop"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    nothing_left(&dir, &ns);
    let r = report_rebuilds(&dir);
    assert_eq!(r["interrupted"], Value::Bool(true), "{r:#}");
    let ticks = r["services"]["plant"]["ticks"].as_u64().unwrap();
    assert!(ticks < 300_000, "the plant stopped early: {ticks}");
    assert!(r["stable"].is_boolean(), "{r:#}");
}

/// The same SIGKILL with a Rust SDK program as the fallback (the PID through
/// the SDK) and a Python shadow: the plant applies the fallback's answer from
/// the first tick the killed controller did not answer, so the rotor never
/// goes unpowered and stays levitated (the run without a fallback above lands
/// it); the shadow answers throughout.
#[test]
fn a_killed_controller_with_a_fallback_leaves_the_rotor_levitated() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let rust = format!(
        "env ROGUE=nan:999999999:1 {}",
        maglev_e2e::bin_dir().join("rogue-controller").display()
    );
    let py = maglev_e2e::python_cmd("examples/python/pid.py").unwrap();
    let live = Live::start(
        "kill-ctl-fallback",
        &["--duration", "3", "--fallback", &rust, "--shadow-cmd", &py],
    );
    live.wait_for_log("plant", "as `fallback` (fallback)");
    std::thread::sleep(Duration::from_millis(500));
    Live::signal(live.pid("controller"), "KILL");
    let (code, stdout, dir, ns) = live.finish();
    // 2: a service failed (the controller, killed), whatever the rotor did.
    assert_eq!(code, 2, "{stdout}");
    let r = report(&dir);
    let lost = r["controller"]["lost_at_tick"].as_u64().unwrap();
    let ticks = r["ticks_requested"].as_u64().unwrap();
    let peers = r["peers"].as_array().unwrap();
    let fb = peers.iter().find(|p| p["role"] == "fallback").unwrap();
    assert_eq!(fb["runner"], "rust-sdk", "{r:#}");
    let shadow = peers.iter().find(|p| p["role"] == "shadow").unwrap();
    assert_eq!(shadow["runner"], "python-sdk", "{r:#}");
    // A shadow runs at SCHED_OTHER: it answers with what the real-time
    // services leave of the core (one clean-clone CI: under half the ticks),
    // so only that it answered, and never more ticks than the run had.
    let answered = shadow["answered"].as_u64().unwrap();
    let missed = shadow["missed"].as_u64().unwrap();
    assert!(answered > 0, "{r:#}");
    assert!(answered + missed <= ticks, "{r:#}");
    // The ticks after the loss were the fallback's (and some before it: the
    // killed controller's last unanswered frames, before the loss was seen), but
    // for the few the fallback itself missed on a loaded host.
    assert!(
        fb["applied_ticks"].as_u64().unwrap() >= (ticks - lost) * 9 / 10,
        "{r:#}"
    );
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}");
    assert_eq!(r["touchdown"]["contacts"], 0, "{r:#}");
    assert!(
        stdout.contains("the plant applied the fallback `fallback`'s answers"),
        "{stdout}"
    );
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("## Controllers side by side"), "{md}");
    assert!(md.contains("fallback_engaged"), "{md}");
    nothing_left(&dir, &ns);
}

/// `maglev ctl switch` on a live realtime run: the plant takes a switch to its
/// shadow at the next tick and says which; it refuses an unknown name, the
/// active one, and a request without the run's key (an unverified process).
#[test]
fn a_running_plant_switches_to_a_shadow_when_asked_and_refuses_what_it_must() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let live = Live::start(
        "ctl-switch",
        &["--duration", "4", "--shadow-cmd", "builtin"],
    );
    live.wait_for_log("plant", "as `shadow` (shadow)");
    let dir = live.dir.to_str().unwrap().to_string();
    let ctl = |name: &str, run: &str| {
        let out = run_ctl(&["ctl", "switch", name, "--run", run]);
        (out.status.code(), out.stdout)
    };
    // Not one of the run's controllers, and the active one: refused by the plant.
    let (code, said) = ctl("lqr", &dir);
    assert_eq!(code, Some(1), "{said}");
    assert!(said.contains("unknown_controller"), "{said}");
    let (code, said) = ctl("main", &dir);
    assert_eq!(code, Some(1), "{said}");
    assert!(said.contains("already_active"), "{said}");
    // Without the run's key (a copy of the folder with another one).
    let other = scratch_dir("ctl-wrong-key").unwrap();
    std::fs::copy(live.dir.join("config.toml"), other.join("config.toml")).unwrap();
    std::fs::write(other.join("control.key"), "12345\n").unwrap();
    let (code, said) = ctl("shadow", other.to_str().unwrap());
    assert_eq!(code, Some(1), "{said}");
    assert!(said.contains("wrong_key"), "{said}");
    // The switch itself.
    let (code, said) = ctl("shadow", &dir);
    assert_eq!(code, Some(0), "{said}");
    let tick: u64 = said
        .rsplit("at tick ")
        .next()
        .and_then(|t| t.trim().parse().ok())
        .unwrap_or_else(|| panic!("{said}"));
    let (_, stdout, dir, ns) = live.finish();
    let r = report(&dir);
    let s = &r["switches"][0];
    assert_eq!(s["tick"], tick, "{r:#}");
    assert_eq!(
        (s["from"].as_str(), s["to"].as_str()),
        (Some("main"), Some("shadow"))
    );
    assert!(
        stdout.contains(&format!("switch at tick {tick}: main → shadow")),
        "{stdout}"
    );
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("switch_refused × 3"), "{md}");
    nothing_left(&dir, &ns);
}

/// `maglev ARGS`, with a hard timeout.
fn run_ctl(args: &[&str]) -> maglev_e2e::Finished {
    run("maglev", args, Duration::from_secs(30)).unwrap()
}

fn restart_config(dir: &Path) -> String {
    let cfg = dir.join("restart.toml");
    std::fs::write(
        &cfg,
        "[run]\ncontroller_restart = \"on-failure\"\ncontroller_restart_max = 2\n",
    )
    .unwrap();
    cfg.display().to_string()
}

#[test]
fn a_killed_controller_is_restarted_and_the_rotor_relevitates() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = restart_config(&scratch_dir("restart-cfg").unwrap());
    let live = Live::start("kill-controller", &["--duration", "3", "--config", &cfg]);
    std::thread::sleep(Duration::from_millis(800));
    let first = live.pid("controller");
    Live::signal(first, "KILL");
    let (code, stdout, dir, ns) = live.finish();
    // Faults occurred and were recovered.
    assert_eq!(code, 3, "{stdout}");
    let r = report(&dir);
    let c = &r["controller"];
    assert_eq!(c["restarts"], 1, "{r:#}");
    assert_eq!(c["bindings"], 2, "{r:#}");
    assert!(c["lost_at_tick"].as_u64().is_some(), "{r:#}");
    assert_ne!(c["pid"], first, "the successor is the bound one: {r:#}");
    // (A host stall may add an episode of its own.)
    assert!(
        c["relevitation_s"].as_array().map(Vec::len) >= Some(1),
        "{r:#}"
    );
    // The unpowered rotor landed on the touchdown bearings in between.
    assert!(r["touchdown"]["contacts"].as_u64() >= Some(1), "{r:#}");
    assert_eq!(r["stable"], Value::Bool(false), "{r:#}");
    let l: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("launcher.json")).unwrap()).unwrap();
    assert_eq!(l["restarts"][0]["ended"]["signal"], 9, "{l:#}");
    // The launcher's restart event is in the recording, and the folder rebuilds.
    assert_eq!(
        r["services"]["launcher"],
        Value::Null,
        "the launcher is no service of the report"
    );
    let rebuilt = report_rebuilds(&dir);
    assert_eq!(rebuilt["controller"], r["controller"]);
    let m = maglev_e2e::run("maglev", &["report", dir.to_str().unwrap()], T).unwrap();
    assert!(m.status.success());
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("launcher: controller_restarted × 1"), "{md}");
    assert!(
        stdout.contains("faults: the controller failed and was restarted 1 time(s)"),
        "{stdout}"
    );
    nothing_left(&dir, &ns);
}

#[test]
fn a_stopped_controller_drops_the_rotor_and_it_relevitates_when_continued() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let live = Live::start("stop-controller", &["--duration", "3"]);
    std::thread::sleep(Duration::from_millis(800));
    let pid = live.pid("controller");
    Live::signal(pid, "STOP");
    std::thread::sleep(Duration::from_millis(200));
    Live::signal(pid, "CONT");
    let (code, stdout, dir, ns) = live.finish();
    // It touched down: NOT STABLE, but nobody failed and nothing was restarted.
    assert_eq!(code, 1, "{stdout}");
    let r = report(&dir);
    let c = &r["controller"];
    assert!(
        c["lost_at_tick"].is_null(),
        "a stopped controller is not lost: {r:#}"
    );
    assert_eq!(c["restarts"], 0);
    assert!(r["touchdown"]["contacts"].as_u64() >= Some(1), "{r:#}");
    assert!(r["safe_state_ticks"].as_u64() > Some(1_000), "{r:#}");
    // (A host stall may add an episode of its own.)
    assert!(
        c["relevitation_s"].as_array().map(Vec::len) >= Some(1),
        "{r:#}"
    );
    nothing_left(&dir, &ns);
}

#[test]
fn a_full_disk_is_named_and_leaves_nothing_behind() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // A 1 MiB tmpfs in a private mount namespace (root only; `unshare` from
    // util-linux): the recording fills it within a fraction of a second.
    let mnt = scratch_dir("full-disk").unwrap();
    let ns = unique("e2e-full-disk");
    let maglev = binary("maglev").unwrap();
    let script = format!(
        "mount -t tmpfs -o size=1m tmpfs {m} && {b} run --duration 5 --mode lockstep --namespace {ns} --out {m}/run",
        m = mnt.display(),
        b = maglev.display()
    );
    let out = maglev_e2e::run_program(
        Path::new("unshare"),
        &["--mount", "--propagation", "private", "sh", "-c", &script],
        &[],
        T,
    );
    let out = match out {
        Ok(o) => o,
        Err(e) => panic!("unshare: {e}"),
    };
    let stdout = out.stdout;
    assert!(
        !out.stderr.contains("mount:"),
        "cannot mount a tmpfs here: {}",
        out.stderr
    );
    assert_eq!(out.status.code(), Some(2), "{stdout}\n{}", out.stderr);
    assert!(!stdout.contains("rotor: STABLE"), "{stdout}");
    let all = format!("{stdout}{}", out.stderr);
    assert!(
        all.contains("No space left on device") && all.contains(&format!("{}/run/", mnt.display())),
        "the message must name the full disk and a path in it: {all}"
    );
    assert!(!all.contains("panicked"), "{all}");
    let left = services_left(&ns).unwrap();
    assert!(left.is_none(), "iceoryx2 services of {ns} left:\n{left:?}");
    let procs = Command::new("pgrep").args(["-f", &ns]).output().unwrap();
    assert!(
        procs.stdout.is_empty(),
        "processes left: {}",
        String::from_utf8_lossy(&procs.stdout)
    );
}

/// A `maglev run` started with SIGINT and SIGTERM blocked (as a Ray worker
/// starts its tasks: the mask survives `exec`) is still interrupted by SIGINT,
/// and stops its services with it: each exits by itself, none is SIGKILLed after
/// the grace period.
#[test]
fn a_run_started_with_sigint_blocked_still_stops_on_sigint() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ns = unique("e2e-blocked-sigint");
    let live = Live::spawn_with_sigint_blocked("blocked-sigint", &ns, &["--duration", "60"]);
    live.wait_for_log("plant", "bound the controller");
    Live::signal(live.child.id() as i32, "INT");
    let (_, stdout, dir, ns) = live.finish();
    let r = report(&dir);
    assert_eq!(r["interrupted"], true, "{stdout}");
    for service in ["plant", "controller", "logger"] {
        let e = &r["exit"][service];
        assert_eq!(e["killed"], false, "{service}: {e}");
    }
    nothing_left(&dir, &ns);
}
