//! Controllers side by side in one run (`[[controllers]]`, `--shadow-cmd`,
//! `--fallback`): shadows of every kind of runner (the built-in, a Rust SDK
//! program, a Python SDK program) are bit-exact in lockstep and change nothing;
//! each one's commands are recorded and replay re-checks any of them;
//! the fallback's answer is applied in the same tick when the active controller
//! sends a non-finite command or stops answering, giving the trajectory of a
//! run with a correct controller throughout; bad controller lists are refused
//! before anything starts; a shadow becomes the active controller at its
//! `switch_at_tick`, in either mode. The realtime SIGKILL of the active controller with a
//! fallback is in `faults.rs`, with the other kills.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::OnceLock;

use maglev_e2e::{bin_dir, maglev_run, python_cmd, scratch_dir};
use serde_json::Value;

const LEN: &str = "0.3";
const TICKS: u64 = 3000;

/// The rogue fixture (the built-in PID through the Rust SDK, wrong in the
/// window `spec`) as a program.
fn rogue(spec: &str) -> String {
    format!(
        "env ROGUE={spec} {}",
        bin_dir().join("rogue-controller").display()
    )
}

/// The digest of the plain lockstep run (the built-in alone), once.
fn plain_digest() -> &'static str {
    static D: OnceLock<String> = OnceLock::new();
    D.get_or_init(|| {
        let (r, code) =
            maglev_run("sbs-plain", &["--mode", "lockstep", "--duration", LEN]).unwrap();
        assert_eq!(code, 0, "{r:#}");
        r["digest"].as_str().unwrap().to_string()
    })
}

fn peer<'a>(r: &'a Value, name: &str) -> &'a Value {
    r["peers"]
        .as_array()
        .and_then(|p| p.iter().find(|p| p["name"] == name))
        .unwrap_or_else(|| panic!("no peer `{name}`: {r:#}"))
}

#[test]
fn shadows_of_every_runner_are_bit_exact_in_lockstep_and_change_nothing() {
    let pid_py = python_cmd("examples/python/pid.py").unwrap();
    // A window past the run's end: the Rust SDK program is the PID throughout.
    let rust = rogue("nan:999999:1");
    let (r, code) = maglev_run(
        "sbs-shadows",
        &[
            "--mode",
            "lockstep",
            "--duration",
            LEN,
            "--shadow-cmd",
            "builtin",
            "--shadow-cmd",
            &pid_py,
            "--shadow-cmd",
            &rust,
        ],
    )
    .unwrap();
    assert_eq!(code, 0, "{r:#}");
    assert_eq!(
        r["digest"],
        plain_digest(),
        "shadows changed the trajectory"
    );
    for (name, runner) in [
        ("shadow", "builtin"),
        ("shadow-2", "python-sdk"),
        ("shadow-3", "rust-sdk"),
    ] {
        let p = peer(&r, name);
        assert_eq!(p["role"], "shadow");
        assert_eq!(p["runner"], runner, "{p:#}");
        assert_eq!(p["answered"], TICKS, "{p:#}");
        assert_eq!(p["compared_ticks"], TICKS, "{p:#}");
        assert_eq!(p["identical_ticks"], TICKS, "{p:#}");
        assert_eq!(p["applied_ticks"], 0, "a shadow is never applied: {p:#}");
        let norm = p["difference"].as_array().unwrap().last().unwrap();
        assert_eq!(norm["channel"], "norm");
        assert_eq!(norm["max"], 0.0, "{p:#}");
    }
    // The active controller's row is its own; each shadow has its own files.
    let dir = std::path::PathBuf::from(r["run_dir"].as_str().unwrap());
    assert_eq!(r["controller"]["runner"], "builtin", "{r:#}");
    for n in ["shadow", "shadow-2", "shadow-3"] {
        let f = dir.join("controllers").join(n).join("controller.json");
        let s: Value = serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
        assert!(s["ticks"].as_u64() >= Some(TICKS), "{}: {s:#}", f.display());
    }
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("## Controllers side by side"), "{md}");
    // The figure of every controller's commands over time.
    assert!(md.contains("![commands.png](commands.png)"), "{md}");
    let png = std::fs::read(dir.join("commands.png")).unwrap();
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 10_000,
        "{}",
        png.len()
    );
    // Every controller's commands are recorded, and replay re-checks each
    // through its own program.
    for n in ["main", "shadow", "shadow-2", "shadow-3"] {
        let out = maglev_e2e::run(
            "maglev",
            &["replay", dir.to_str().unwrap(), "--controller", n, "--json"],
            std::time::Duration::from_secs(120),
        )
        .unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{n}: {}{}",
            out.stdout,
            out.stderr
        );
        let o: Value = serde_json::from_str(&out.stdout).unwrap();
        assert_eq!(o["reproduced"], TICKS, "{n}: {o:#}");
    }
    let out = maglev_e2e::run(
        "maglev",
        &["replay", dir.to_str().unwrap(), "--controller", "lqr"],
        std::time::Duration::from_secs(60),
    )
    .unwrap();
    assert!(
        out.stderr
            .contains("no controller `lqr`; its controllers: main, shadow, shadow-2, shadow-3"),
        "{}",
        out.stderr
    );
}

#[test]
fn a_python_fallback_answers_the_frames_the_active_controller_got_wrong_in_the_same_tick() {
    let pid_py = python_cmd("examples/python/pid.py").unwrap();
    let (r, code) = maglev_run(
        "sbs-fallback-nan",
        &[
            "--mode",
            "lockstep",
            "--duration",
            LEN,
            "--controller-cmd",
            &rogue("nan:2000:50"),
            "--fallback",
            &pid_py,
        ],
    )
    .unwrap();
    assert_eq!(code, 0, "{r:#}");
    // The 50 non-finite commands were rejected, and the fallback's answers to
    // the same frames applied: the trajectory of the correct PID throughout.
    assert_eq!(r["commands"]["invalid"], 50, "{r:#}");
    assert_eq!(r["safe_state_ticks"], 0, "{r:#}");
    assert_eq!(r["stale_ticks"], 0, "{r:#}");
    let f = peer(&r, "fallback");
    assert_eq!(f["role"], "fallback");
    assert_eq!(f["runner"], "python-sdk");
    assert_eq!(f["applied_ticks"], 50, "{f:#}");
    assert_eq!(f["identical_ticks"], TICKS - 50, "{f:#}");
    assert_eq!(r["digest"], plain_digest());
}

#[test]
fn a_controller_that_exits_in_lockstep_is_replaced_by_the_fallback_at_that_tick() {
    let (r, code) = maglev_run(
        "sbs-fallback-exit",
        &[
            "--mode",
            "lockstep",
            "--duration",
            LEN,
            "--controller-cmd",
            &rogue("exit:1000:1"),
            "--fallback",
            "builtin",
        ],
    )
    .unwrap();
    // 2: a service failed (the controller exited with status 3); the rotor was
    // never unpowered.
    assert_eq!(code, 2, "{r:#}");
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}");
    assert_eq!(r["controller"]["lost_at_tick"], 1000, "{r:#}");
    assert_eq!(r["safe_state_ticks"], 0, "{r:#}");
    let f = peer(&r, "fallback");
    assert_eq!(f["applied_ticks"], TICKS - 1000, "{f:#}");
    assert_eq!(r["digest"], plain_digest());
}

#[test]
fn bad_controller_lists_and_a_fallback_that_never_connects_are_refused() {
    let dir = scratch_dir("sbs-bad").unwrap();
    let two_actives = dir.join("two-actives.toml");
    std::fs::write(
        &two_actives,
        "[[controllers]]\nname = \"main\"\n\n[[controllers]]\nname = \"lqr\"\nprogram = \"builtin\"\nrole = \"active\"\n",
    )
    .unwrap();
    let bad_name = dir.join("bad-name.toml");
    std::fs::write(
        &bad_name,
        "[[controllers]]\nname = \"main\"\n\n[[controllers]]\nname = \"My LQR\"\nrole = \"shadow\"\n",
    )
    .unwrap();
    for (cfg, says) in [
        (
            &two_actives,
            "exactly one controller is `active`; these are: main, lqr",
        ),
        (&bad_name, "controller name `My LQR` may hold only a-z"),
    ] {
        let out = maglev_e2e::run(
            "maglev",
            &[
                "run",
                "--config",
                cfg.to_str().unwrap(),
                "--duration",
                "0.1",
            ],
            std::time::Duration::from_secs(60),
        )
        .unwrap();
        assert_eq!(out.status.code(), Some(2), "{}", out.stderr);
        assert!(out.stderr.contains(says), "{}", out.stderr);
    }
    // A fallback that exits before it is bound ends the run at once, named.
    let (r, code) = maglev_run(
        "sbs-dead-fallback",
        &[
            "--mode",
            "lockstep",
            "--duration",
            "0.1",
            "--fallback",
            "sh -c 'exit 7'",
        ],
    )
    .unwrap();
    assert_eq!(code, 2, "{r:#}");
    let why = r["early_failure"].as_str().unwrap_or_default();
    assert!(
        why.contains("controller-fallback exited before connecting") && why.contains("exit code 7"),
        "{r:#}"
    );
}

/// A config with `main` (the built-in) and `to`, running `program`, a shadow
/// that becomes the active controller at `tick`; the scenario of
/// deploy/default.toml, which the plain run has.
fn switch_config(prefix: &str, program: &str, tick: u64) -> String {
    let cfg = scratch_dir(prefix).unwrap().join("switch.toml");
    std::fs::write(
        &cfg,
        format!(
            "scenario = \"dynamic-environment\"\n\n[[controllers]]\nname = \"main\"\n\n[[controllers]]\nname = \"to\"\nprogram = {}\nrole = \"shadow\"\nswitch_at_tick = {tick}\n",
            toml::Value::String(program.to_string())
        ),
    )
    .unwrap();
    cfg.display().to_string()
}

#[test]
fn a_python_shadow_becomes_the_active_controller_at_its_tick_in_lockstep() {
    let pid_py = python_cmd("examples/python/pid.py").unwrap();
    let cfg = switch_config("sbs-switch-cfg", &pid_py, 1500);
    let (r, code) = maglev_run(
        "sbs-switch",
        &["--mode", "lockstep", "--duration", LEN, "--config", &cfg],
    )
    .unwrap();
    assert_eq!(code, 0, "{r:#}");
    // The same law on both sides of the switch: the plain run's trajectory.
    assert_eq!(r["digest"], plain_digest());
    let s = &r["switches"][0];
    assert_eq!(s["tick"], 1500, "{r:#}");
    assert_eq!(
        (s["from"].as_str(), s["to"].as_str()),
        (Some("main"), Some("to"))
    );
    assert!(
        s["command_jump"].as_f64().is_some_and(f64::is_finite),
        "{s:#}"
    );
    assert!(
        s["max_after"]["max_radial_displacement_m"].as_f64() > Some(0.0),
        "{s:#}"
    );
    // Each was compared while it was not the active one, bit-identical.
    let was_shadow = peer(&r, "to");
    assert_eq!(was_shadow["role"], "active");
    assert_eq!(was_shadow["compared_ticks"], 1500, "{r:#}");
    assert_eq!(was_shadow["identical_ticks"], 1500, "{r:#}");
    let now_shadow = peer(&r, "main");
    assert_eq!(now_shadow["role"], "shadow");
    assert_eq!(now_shadow["compared_ticks"], TICKS - 1500, "{r:#}");
    assert_eq!(now_shadow["identical_ticks"], TICKS - 1500, "{r:#}");
    assert_eq!(
        r["controller"]["runner"], "python-sdk",
        "the active one at the end: {r:#}"
    );
}

#[test]
fn a_rust_shadow_becomes_the_active_controller_at_its_tick_in_realtime() {
    let cfg = switch_config("sbs-switch-rt-cfg", &rogue("nan:99999999:1"), 10_000);
    let (r, code) = maglev_run("sbs-switch-rt", &["--duration", "2", "--config", &cfg]).unwrap();
    assert_eq!(code, 0, "{r:#}");
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}");
    let s = &r["switches"][0];
    assert_eq!(s["tick"], 10_000, "{r:#}");
    assert_eq!(s["to"], "to", "{r:#}");
    assert_eq!(r["controller"]["runner"], "rust-sdk", "{r:#}");
    // The built-in, a shadow from then on, answered on its own.
    let main = peer(&r, "main");
    assert_eq!(main["role"], "shadow", "{r:#}");
    assert!(main["answered"].as_u64() > Some(0), "{r:#}");
}

#[test]
fn a_switch_to_a_shadow_that_is_gone_is_refused_and_the_run_goes_on() {
    // The shadow exits at tick 1000 (it is unbound), its switch is due at 2000.
    let cfg = switch_config("sbs-switch-lost-cfg", &rogue("exit:1000:1"), 2000);
    let (r, code) = maglev_run(
        "sbs-switch-lost",
        &["--mode", "lockstep", "--duration", LEN, "--config", &cfg],
    )
    .unwrap();
    // 2: a service (the shadow) exited with an error; the run itself went on.
    assert_eq!(code, 2, "{r:#}");
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}");
    assert!(r["switches"].as_array().is_none_or(Vec::is_empty), "{r:#}");
    let to = peer(&r, "to");
    assert_eq!(
        to["lost_at_tick"].as_u64().map(|t| t >= 1000),
        Some(true),
        "{r:#}"
    );
    assert_eq!(r["controller"]["runner"], "builtin", "{r:#}");
    assert_eq!(r["digest"], plain_digest(), "the active one never changed");
    let dir = std::path::PathBuf::from(r["run_dir"].as_str().unwrap());
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(
        md.contains("peer_lost × 1") && md.contains("switch_refused × 1"),
        "{md}"
    );
}

#[test]
fn a_hung_shadow_never_delays_the_active_controller_in_realtime() {
    // The shadow stops answering at the first frame it sees from tick 5000 on,
    // alive. (A window of one tick would not do: a shadow on a loaded host
    // may never see the frame of tick 5000, and then it never hangs.)
    let (r, code) = maglev_run(
        "sbs-hung-shadow",
        &[
            "--duration",
            "2",
            "--shadow-cmd",
            &rogue("hang:5000:100000"),
        ],
    )
    .unwrap();
    assert_eq!(r["stable"], Value::Bool(true), "{r:#}");
    let s = peer(&r, "shadow");
    // It answered (about) the first 5000 ticks and none after; the plant went on.
    assert!(s["answered"].as_u64() <= Some(5000), "{s:#}");
    assert!(s["missed"].as_u64() >= Some(14_000), "{s:#}");
    assert_eq!(
        s["lost_at_tick"],
        Value::Null,
        "alive, so still bound: {s:#}"
    );
    assert_eq!(r["services"]["plant"]["ticks"], 20_000, "{r:#}");
    // The hung process is stopped with the run (SIGKILL after the grace period
    // if it ignores SIGINT): 0, or 2 if it had to be killed.
    assert!(code == 0 || code == 2, "{code}: {r:#}");
}

/// A lockstep run of 6 000 ticks: the LQR example active, `program` a shadow
/// promoted at tick 3 000 with `[controller] align_on_switch = align`; the
/// report, with the promoted one's commands replayed (aligned as in the run).
fn lqr_then(prefix: &str, program: &str, align: bool) -> Value {
    let lqr = bin_dir().join("maglev-lqr");
    assert!(lqr.is_file(), "build the workspace's binaries first");
    let cfg = scratch_dir(&format!("{prefix}-cfg"))
        .unwrap()
        .join("s.toml");
    std::fs::write(
        &cfg,
        format!(
            "scenario = \"dynamic-environment\"\n\n[controller]\nalign_on_switch = {align}\n\n[[controllers]]\nname = \"main\"\nprogram = {}\n\n[[controllers]]\nname = \"pid\"\nprogram = {}\nrole = \"shadow\"\nswitch_at_tick = 3000\n",
            toml::Value::String(format!("'{}'", lqr.display())),
            toml::Value::String(program.to_string())
        ),
    )
    .unwrap();
    let cfg = cfg.display().to_string();
    let (r, code) = maglev_run(
        prefix,
        &["--mode", "lockstep", "--duration", "0.6", "--config", &cfg],
    )
    .unwrap();
    assert_eq!(code, 0, "{r:#}");
    let dir = r["run_dir"].as_str().unwrap().to_string();
    let out = maglev_e2e::run(
        "maglev",
        &["replay", &dir, "--controller", "pid", "--json"],
        std::time::Duration::from_secs(120),
    )
    .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}{}", out.stdout, out.stderr);
    let o: Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(o["reproduced"], 6000, "{o:#}");
    r
}

/// Bumpless transfer in both SDKs: the PID promoted over the LQR aligns its
/// integrators with the command applied last (the plant's align sample), so
/// the applied currents hardly move at the switch; with `align_on_switch =
/// false` they jump by the two laws' difference. The built-in runs through the
/// Rust SDK's runner, `examples/python/pid.py` through the Python SDK's.
#[test]
fn an_aligned_pid_takes_over_from_the_lqr_without_a_jump_in_both_sdks() {
    let py = python_cmd("examples/python/pid.py").unwrap();
    for (name, program) in [("rust", "builtin"), ("python", py.as_str())] {
        let aligned = lqr_then(&format!("sbs-align-{name}"), program, true);
        let raw = lqr_then(&format!("sbs-noalign-{name}"), program, false);
        let (a, b) = (&aligned["switches"][0], &raw["switches"][0]);
        assert_eq!(
            (a["tick"].as_u64(), b["tick"].as_u64()),
            (Some(3000), Some(3000))
        );
        assert_eq!(
            (a["aligned"].as_bool(), b["aligned"].as_bool()),
            (Some(true), Some(false)),
            "{a:#} {b:#}"
        );
        let (ja, jb) = (
            a["command_jump"].as_f64().unwrap(),
            b["command_jump"].as_f64().unwrap(),
        );
        // The two laws differ by amperes; aligned, what is left is the change of
        // the command over one tick.
        assert!(jb > 1.0, "{name}: unaligned jump {jb} A");
        assert!(
            ja < jb / 100.0,
            "{name}: aligned jump {ja} A, unaligned {jb} A"
        );
        for r in [&aligned, &raw] {
            assert_eq!(r["stable"], Value::Bool(true), "{r:#}");
        }
    }
}
