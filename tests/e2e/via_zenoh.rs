//! `maglev run --via-zenoh`: the controller in its own iceoryx2 domain, bridged
//! over Zenoh TCP on localhost by two `maglev bridge` processes, as on another
//! host. Lockstep gives the digest of a local run; the report takes the remote
//! controller's row from its bridged statistics and events; a killed remote
//! controller is seen lost by the plant through the bridges, and its restarted
//! successor is bound through them.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::time::{Duration, Instant};

use maglev_e2e::{maglev_run, run_logs, services_left};
use serde_json::Value;

/// The realtime run pins SCHED_FIFO threads to both cores: one run at a time.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn logs(r: &Value) -> String {
    let dir = Path::new(r["run_dir"].as_str().unwrap());
    let mut s = run_logs(r);
    for b in ["bridge-plant", "bridge-remote"] {
        s += &format!(
            "--- {b}.log\n{}",
            std::fs::read_to_string(dir.join(format!("{b}.log"))).unwrap_or_default()
        );
    }
    s
}

#[test]
fn lockstep_over_the_bridge_gives_the_local_digest_and_the_remote_row() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let args = ["--mode", "lockstep", "--duration", "0.3"];
    let (local, code_l) = maglev_run("vz-local", &args).unwrap();
    assert_eq!(code_l, 0, "{}", run_logs(&local));
    let mut via_args = args.to_vec();
    via_args.push("--via-zenoh");
    let (r, code) = maglev_run("vz-lockstep", &via_args).unwrap();
    assert_eq!(code, 0, "{}", logs(&r));
    let d = r["digest"].as_str().unwrap();
    assert_eq!(d.len(), 64, "{r:#}");
    assert_eq!(
        d,
        local["digest"].as_str().unwrap(),
        "the digest over the bridge"
    );
    // The plant bound the bridge; the report names the controller behind it.
    let c = &r["controller"];
    let b = &c["bridged"];
    assert_eq!(c["pid"], b["bridge_pid"], "{c:#}");
    assert_ne!(b["host_pid"], b["bridge_pid"], "{c:#}");
    assert!(b["files"].as_str().unwrap().contains("remote/"), "{c:#}");
    // The controller's row comes from its bridged statistics: its own files are
    // on its side, not in the run folder.
    let dir = Path::new(r["run_dir"].as_str().unwrap());
    assert!(!dir.join("controller.json").exists());
    assert!(dir.join("remote/controller.json").is_file());
    assert!(dir.join("remote/controller-jitter.hlog").is_file());
    let row = &r["services"]["controller"];
    assert_eq!(row["ticks"], 3000, "{row:#}");
    assert_eq!(row["pid"], b["host_pid"], "{row:#}");
    assert_eq!(row["final_stats"], Value::Bool(true), "{row:#}");
    // Every frame out and every command back crossed; nothing dropped.
    let routes = b["routes"].as_array().unwrap();
    let count = |name: &str, k: &str| {
        routes
            .iter()
            .find(|x| x["route"].as_str().unwrap().starts_with(name))
            .map(|x| x["counts"][k].as_u64().unwrap())
            .unwrap()
    };
    assert_eq!(count("sensor → zenoh", "forwarded"), 3000, "{routes:#?}");
    assert_eq!(count("zenoh → command", "forwarded"), 3000, "{routes:#?}");
    for k in ["wrong_type", "undecodable", "foreign", "send_failures"] {
        assert_eq!(count("zenoh → command", k), 0, "{routes:#?}");
    }
    assert_eq!(r["lost_samples"], 0, "{r:#}");
    let ns = r["namespace"].as_str().unwrap();
    assert_eq!(services_left(ns).unwrap(), None);
    // Nor in the remote side's domain.
    let l: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("launcher.json")).unwrap()).unwrap();
    let domain = l["via_zenoh"]["domain"].as_str().unwrap();
    let left = maglev_e2e::run_with_env(
        "maglev",
        &["ipc", "list", "--namespace", ns],
        &[("MAGLEV_IOX_DOMAIN", domain)],
        Duration::from_secs(30),
    )
    .unwrap();
    assert!(
        left.status.success() && left.stdout.trim().is_empty(),
        "{}",
        left.stdout
    );
}

#[test]
fn a_killed_remote_controller_is_lost_through_the_bridge_and_its_successor_bound() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg_dir = maglev_e2e::scratch_dir("vz-restart-cfg").unwrap();
    let cfg = cfg_dir.join("restart.toml");
    std::fs::write(
        &cfg,
        "[run]\ncontroller_restart = \"on-failure\"\ncontroller_restart_max = 1\n",
    )
    .unwrap();
    let dir = maglev_e2e::scratch_dir("vz-kill").unwrap();
    let ns = maglev_e2e::unique("e2e-vz-kill");
    let mut child = std::process::Command::new(maglev_e2e::binary("maglev").unwrap())
        .args([
            "run",
            "--json",
            "--via-zenoh",
            // Long enough for the loss to cross the bridge and the successor to
            // be started, bridged and bound on a loaded host: in a 4 s run CI
            // once saw the loss at 3.03 s and the run end before the successor.
            "--duration",
            "10",
            "--namespace",
            &ns,
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The remote side's bridge names the controller it forwards.
    let t0 = Instant::now();
    let pid = loop {
        let log = std::fs::read_to_string(dir.join("bridge-remote.log")).unwrap_or_default();
        if let Some(p) = log
            .split("announced itself")
            .next()
            .filter(|_| log.contains("announced itself"))
            .and_then(|head| head.rsplit("(pid ").next())
            .and_then(|t| t.split(')').next())
            .and_then(|p| p.parse::<i32>().ok())
        {
            break p;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no controller announced:\n{log}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        std::process::Command::new("kill")
            .args(["-KILL", &pid.to_string()])
            .status()
            .unwrap()
            .success()
    );
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("the run did not end");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let c = &r["controller"];
    // Its verdict at 10 kHz over Zenoh on this host is not what this checks (the
    // commands arrive late); the loss and the rebinding are. Never 2 (a failure).
    assert!(matches!(status.code(), Some(1 | 3)), "{status:?} {r:#}");
    assert!(c["lost_at_tick"].as_u64().is_some(), "{c:#}");
    assert_eq!(c["restarts"], 1, "{c:#}");
    assert_eq!(c["bindings"], 2, "{c:#}");
    let b = &c["bridged"];
    assert_ne!(b["host_pid"], pid, "the successor is bound: {c:#}");
    assert_eq!(c["pid"], b["bridge_pid"], "{c:#}");
    assert_eq!(services_left(&ns).unwrap(), None);
}

/// A Python controller (the SDK's runner reads `MAGLEV_IOX_DOMAIN`) behind the
/// bridge: bound through it, bit-exact with the same controller run locally.
#[test]
fn a_python_controller_behind_the_bridge_is_bound_through_it_and_bit_exact() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cmd = maglev_e2e::python_cmd("examples/python/pid.py").unwrap_or_else(|e| panic!("{e}"));
    let args = [
        "--mode",
        "lockstep",
        "--duration",
        "0.2",
        "--controller-cmd",
        &cmd,
    ];
    let (local, code_l) = maglev_run("vz-py-local", &args).unwrap();
    assert_eq!(code_l, 0, "{}", run_logs(&local));
    let mut via_args = args.to_vec();
    via_args.push("--via-zenoh");
    let (r, code) = maglev_run("vz-py", &via_args).unwrap();
    assert_eq!(code, 0, "{}", logs(&r));
    let c = &r["controller"];
    assert_eq!(c["runner"], "python-sdk", "{c:#}");
    assert!(c["bridged"].is_object(), "bound through the bridge: {c:#}");
    assert_eq!(r["digest"], local["digest"]);
    assert_eq!(r["services"]["controller"]["ticks"], 2000, "{r:#}");
}

/// A controller that ignores `MAGLEV_IOX_DOMAIN` reaches the plant directly, not
/// through the bridge: the run says so and fails, never passing for a bridged one.
/// `maglev run --via-zenoh` of 0.1 s in lockstep into `out`, with `extra`.
fn short_lockstep(out: &str, extra: &[&str]) -> maglev_e2e::Finished {
    let ns = maglev_e2e::unique("e2e-vz-short");
    let mut args = vec![
        "run",
        "--via-zenoh",
        "--mode",
        "lockstep",
        "--duration",
        "0.1",
        "--namespace",
        &ns,
        "--out",
        out,
    ];
    args.extend_from_slice(extra);
    maglev_e2e::run("maglev", &args, Duration::from_secs(120)).unwrap()
}

#[test]
fn a_controller_that_bypasses_the_bridge_fails_the_run_naming_why() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let maglev = maglev_e2e::binary("maglev").unwrap();
    let cmd = format!("env -u MAGLEV_IOX_DOMAIN '{}' controller", maglev.display());
    let dir = maglev_e2e::scratch_dir("vz-bypass").unwrap();
    let out = short_lockstep(&dir.to_string_lossy(), &["--controller-cmd", &cmd]);
    assert_eq!(out.status.code(), Some(2), "{}{}", out.stdout, out.stderr);
    assert!(
        out.stdout
            .contains("--via-zenoh, but the plant bound the controller")
            && out.stdout.contains("not through the bridge"),
        "{}",
        out.stdout
    );
}

/// A remote-side bridge that is not the run's: it connects to `endpoint` (TLS
/// with its own CA's certificate when `certs` is given, plain TCP otherwise) and
/// would send statistics and events; it runs for `seconds` in its own domain.
fn intruder(
    dir: &Path,
    name: &str,
    ns: &str,
    endpoint: &str,
    certs: Option<&Path>,
) -> std::thread::JoinHandle<maglev_e2e::Finished> {
    let tls = certs.map_or(String::new(), |c| {
        format!(
            "[bridge.tls]\nca = \"{0}/ca.pem\"\ncertificate = \"{0}/remote.pem\"\nprivate_key = \"{0}/remote.key\"\npeer_name = \"maglev-plant\"\n",
            c.display()
        )
    });
    let cfg = dir.join(format!("{name}.toml"));
    std::fs::write(
        &cfg,
        format!(
            "[run]\nnamespace = \"{ns}\"\nconnect_timeout_ms = 2500\n\n[bridge]\nside = \"remote\"\nconnect = [\"{endpoint}\"]\nstreams = [\n  {{ stream = \"stats\", direction = \"to-zenoh\" }},\n  {{ stream = \"events\", direction = \"to-zenoh\" }},\n]\n{tls}"
        ),
    )
    .unwrap();
    let stats = dir.join(format!("{name}.json"));
    let domain = format!("i{}{}", std::process::id() % 10_000, &name[..1]);
    std::thread::spawn(move || {
        maglev_e2e::run_with_env(
            "maglev",
            &[
                "bridge",
                "--config",
                cfg.to_str().unwrap(),
                "--seconds",
                "2",
                "--stats",
                stats.to_str().unwrap(),
            ],
            &[("MAGLEV_IOX_DOMAIN", domain.as_str())],
            Duration::from_secs(60),
        )
        .unwrap()
    })
}

#[test]
fn third_peers_are_refused_at_the_tls_handshake_and_change_nothing() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let args = ["--mode", "lockstep", "--duration", "2", "--via-zenoh"];
    let (clean, code) = maglev_run("vz-clean", &args).unwrap();
    assert_eq!(code, 0, "{}", logs(&clean));
    // The same run, with two third peers knocking on the plant side's port: one
    // with a certificate of another CA, one speaking plain TCP.
    let dir = maglev_e2e::scratch_dir("vz-intruded").unwrap();
    let intr = maglev_e2e::scratch_dir("vz-intruders").unwrap();
    let certs = intr.join("certs");
    let made = maglev_e2e::run(
        "maglev",
        &["bridge", "certs", certs.to_str().unwrap()],
        Duration::from_secs(30),
    )
    .unwrap();
    assert!(made.status.success(), "{}", made.stderr);
    let ns = maglev_e2e::unique("e2e-vz-intruded");
    let (d, n) = (dir.to_string_lossy().to_string(), ns.clone());
    let run = std::thread::spawn(move || {
        let mut full = vec!["run", "--json", "--out", &d, "--namespace", &n];
        full.extend_from_slice(&args);
        maglev_e2e::run("maglev", &full, Duration::from_secs(120)).unwrap()
    });
    let t0 = Instant::now();
    let endpoint = loop {
        let text = std::fs::read_to_string(dir.join("bridge-plant.toml")).unwrap_or_default();
        if let Some(i) = text.find("tls/127.0.0.1:") {
            let rest = &text[i..];
            break rest[..rest.find('"').unwrap()].to_string();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no bridge-plant.toml"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let plain = endpoint.replace("tls/", "tcp/");
    let a = intruder(&intr, "other-ca", &ns, &endpoint, Some(&certs));
    let b = intruder(&intr, "plain-tcp", &ns, &plain, None);
    let (a, b) = (a.join().unwrap(), b.join().unwrap());
    let out = run.join().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}{}", out.stdout, out.stderr);
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(
        r["digest"], clean["digest"],
        "the digest with third peers knocking"
    );
    let bridged = &r["controller"]["bridged"];
    assert!(
        bridged["refused_connections"].as_u64().unwrap() >= 2,
        "both third peers are refused and counted: {bridged:#}\n{}{}",
        a.stderr,
        b.stderr
    );
    assert_eq!(r["controller"]["restarts"], 0, "{r:#}");
    maglev_e2e::assert_nothing_foreign(&r);
    // Neither third peer ever reached the plant: it saw no plant across the link
    // and forwarded nothing.
    for (name, o) in [("other-ca", &a), ("plain-tcp", &b)] {
        let s: Value = serde_json::from_str(
            &std::fs::read_to_string(intr.join(format!("{name}.json"))).unwrap_or_default(),
        )
        .unwrap_or(Value::Null);
        let fwd: u64 = s["extra"]["routes"].as_array().map_or(0, |v| {
            v.iter()
                .map(|r| r["counts"]["forwarded"].as_u64().unwrap_or(0))
                .sum()
        });
        assert_eq!(fwd, 0, "{name}: {s:#}\n{}", o.stderr);
    }
}

/// A run folder given as a relative path (the default `runs/…` is one): the
/// bridges find the run's certificates beside their configs.
#[test]
fn a_relative_run_folder_works_over_the_bridge() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let abs = maglev_e2e::scratch_dir("vz-relative").unwrap();
    let rel = abs
        .strip_prefix(maglev_e2e::repo_root())
        .unwrap()
        .to_string_lossy()
        .to_string();
    let out = short_lockstep(&rel, &[]);
    assert_eq!(out.status.code(), Some(0), "{}{}", out.stdout, out.stderr);
    assert!(abs.join("certs/ca.pem").is_file());
    // The remote side's iceoryx2 domain was the run's alone: nothing of it is
    // left in /dev/shm (iceoryx2 leaves its global management segment, 0666).
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(abs.join("report.json")).unwrap()).unwrap();
    let domain = r["via_zenoh"]["domain"].as_str().unwrap();
    let prefix = format!("iox2_{domain}_");
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}

/// With no logger there is no recording of the bridge's `controller_bridged`:
/// the plant-side bridge's statistics file says the bound process is the bridge,
/// so the run passes (it failed, claiming the controller bypassed the bridge).
#[test]
fn a_run_over_the_bridge_without_a_logger_is_bridged() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = maglev_e2e::scratch_dir("vz-no-logger").unwrap();
    let out = short_lockstep(&dir.to_string_lossy(), &["--no-logger"]);
    assert_eq!(out.status.code(), Some(0), "{}{}", out.stdout, out.stderr);
    assert!(
        !out.stdout.contains("directly, not through the bridge"),
        "{}",
        out.stdout
    );
    assert!(
        out.stdout.contains("on its host, through the bridge (pid "),
        "{}",
        out.stdout
    );
}

/// A same-user process on the controller's side (its iceoryx2 domain) forges the
/// plant's `non_finite_state` and `controller_lost`, the launcher's
/// `controller_restarted`, the logger's `recording_reduced` and a final plant
/// `LoopStats`: the remote bridge forwards only the bound controller's statistics
/// and events, so none crosses; the run is the one without the intruder.
#[test]
fn forgeries_on_the_controller_side_do_not_cross_the_bridge() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ((dir, duration), sent) = maglev_e2e::while_forging(|duration| {
        let (dir, sent) = forged_zenoh_run(&["--mode", "lockstep", "--duration", duration]);
        ((dir, duration.to_owned()), sent)
    })
    .unwrap();
    let args = ["--mode", "lockstep", "--duration", &duration];
    let (local, code) = maglev_run("vz-forge-local", &args).unwrap();
    assert_eq!(code, 0, "{}", run_logs(&local));
    assert_eq!(sent["events"], 4, "the probe sent its forgeries: {sent}");
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}");
    assert!(r["non_finite_at_tick"].is_null(), "{r:#}");
    assert!(r["controller"]["lost_at_tick"].is_null(), "{r:#}");
    assert_eq!(r["controller"]["restarts"], 0, "{r:#}");
    assert_eq!(r["digest"], local["digest"], "the digest");
    let remote: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("remote/bridge-remote.json")).unwrap(),
    )
    .unwrap();
    let foreign = |name: &str| -> u64 {
        remote["extra"]["routes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["route"].as_str().unwrap().starts_with(name))
            .map_or(0, |x| x["counts"]["foreign"].as_u64().unwrap())
    };
    assert_eq!(foreign("events"), 4, "{remote:#}");
    assert_eq!(foreign("stats"), 3, "{remote:#}");
}

/// One `--via-zenoh` run with a `foreign.py forge` probe on its controller side
/// (the iceoryx2 domain `z<launcher pid>`): its folder and what the probe sent.
fn forged_zenoh_run(args: &[&str]) -> (std::path::PathBuf, Value) {
    let dir = maglev_e2e::scratch_dir("vz-forge").unwrap();
    let ns = maglev_e2e::unique("e2e-vz-forge");
    let mut run = std::process::Command::new(maglev_e2e::binary("maglev").unwrap())
        .args(["run", "--json", "--via-zenoh", "--namespace", &ns, "--out"])
        .arg(&dir)
        .args(args)
        .current_dir(maglev_e2e::repo_root())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let probe =
        maglev_e2e::foreign_probe(&["forge", &ns], Some(&format!("z{}", run.id()))).unwrap();
    let t0 = Instant::now();
    while run.try_wait().unwrap().is_none() {
        if t0.elapsed() > Duration::from_secs(120) {
            let _ = run.kill();
            panic!("the run did not end");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    (dir, maglev_e2e::probe_sent(probe).unwrap())
}
