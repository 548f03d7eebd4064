//! `maglev evaluate`: controllers side by side through a suite, in lockstep. The
//! built-in as a process gives the in-process built-in's digests; the figures are
//! `maglev simulate`'s; the Python example runs through the same loop; a
//! controller that exits or hangs fails its case while the others complete; bad
//! suites are refused naming the problem. Every run spawns the real binary with
//! a hard timeout; each case's controller gets a namespace of its own.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::sync::Mutex;
use std::time::Duration;

use maglev_e2e::{bin_dir, run, run_with_env, scratch_dir};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
const T: Duration = Duration::from_secs(240);

fn evaluate(prefix: &str, args: &[&str], env: &[(&str, &str)]) -> (Value, i32, String) {
    let dir = scratch_dir(prefix).unwrap();
    let d = dir.to_str().unwrap().to_string();
    let mut full = vec!["evaluate", "--json", "--out", &d];
    full.extend_from_slice(args);
    let out = run_with_env("maglev", &full, env, T).unwrap();
    let v = serde_json::from_str(&out.stdout).unwrap_or(Value::Null);
    (v, out.status.code().unwrap_or(-1), out.stderr)
}

fn record<'a>(card: &'a Value, case: &str, controller: &str) -> &'a Value {
    card["records"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["case"] == case && r["controller"] == controller)
        .unwrap_or_else(|| panic!("no record of {case} by {controller}: {card}"))
}

fn suite_file(dir: &Path, name: &str, body: &str) -> String {
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, format!("name = \"test\"\n{body}")).unwrap();
    p.display().to_string()
}

#[test]
fn controllers_side_by_side_give_simulates_figures_and_equal_digests() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let py = maglev_e2e::python_cmd("examples/python/pid.py").unwrap();
    let (card, code, err) = evaluate(
        "eval-side",
        &[
            "--case",
            "step-position",
            "--case",
            "step-orientation",
            "--process",
            "--against",
            "builtin",
            "--against",
            &py,
            "--jobs",
            "2",
        ],
        &[],
    );
    assert_eq!(code, 0, "{err}\n{card}");
    assert_eq!(card["records"].as_array().unwrap().len(), 6, "{card}");
    for case in ["step-position", "step-orientation"] {
        let inproc = record(&card, case, "builtin");
        let process = record(&card, case, "builtin-process");
        assert!(inproc["digest"].is_string(), "{inproc}");
        assert_eq!(
            inproc["digest"], process["digest"],
            "{case}: the process is bit-exact"
        );
        assert_eq!(inproc["figures"], process["figures"]);
        let python = record(&card, case, &py);
        assert_eq!(python["within_limits"], true, "{python}");
        assert!(python["error"].is_null(), "{python}");
        // The figures are `maglev simulate`'s, from one implementation.
        let sim = run("maglev", &["simulate", "-s", case, "--json"], T).unwrap();
        assert_eq!(sim.status.code(), Some(0), "{}", sim.stderr);
        let m: Value = serde_json::from_str(&sim.stdout).unwrap();
        for k in ["overshoot_pct", "rise_time_s", "settling_time_s"] {
            assert_eq!(inproc["figures"][k], m[k], "{case} {k}");
        }
        assert_eq!(
            inproc["digest"], m["runs"][0]["digest"],
            "{case}: simulate's trajectory"
        );
    }
    let position = record(&card, "step-position", "builtin");
    let overshoot = position["figures"]["overshoot_pct"].as_f64().unwrap();
    assert!((overshoot - 31.4).abs() < 0.05, "{overshoot}");
    assert!(
        record(&card, "step-position", "builtin")["replay"]
            .as_str()
            .unwrap()
            .contains("--case step-position")
    );
    assert_eq!(card["jobs"], 2);
}

/// The MB motor's Python damper (`examples/python/mb_damper.py`) and the built-in
/// give one trajectory, and ζ and the natural frequency are `maglev simulate`'s.
#[test]
fn the_mb_motors_python_damper_gives_the_builtins_trajectory_and_simulates_zeta() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let py = maglev_e2e::python_cmd("examples/python/mb_damper.py").unwrap();
    let case = "mb-impulse-controller";
    let args = [
        "--suite",
        "mb-motor",
        "--case",
        case,
        "--controller-cmd",
        &py,
    ];
    let (card, code, err) = evaluate(
        "eval-mb",
        &[&args[..], &["--against", "builtin"]].concat(),
        &[],
    );
    assert_eq!(code, 0, "{err}\n{card}");
    let python = record(&card, case, &py);
    let builtin = record(&card, case, "builtin");
    assert!(builtin["digest"].is_string(), "{builtin}");
    assert_eq!(python["digest"], builtin["digest"], "bit for bit");
    let sim = run("maglev", &["simulate", "-s", case, "--json"], T).unwrap();
    assert_eq!(sim.status.code(), Some(0), "{}", sim.stderr);
    let m: Value = serde_json::from_str(&sim.stdout).unwrap();
    let z = builtin["figures"]["damping_ratio"].as_f64().unwrap();
    assert_eq!(z, m["damping_ratio"].as_f64().unwrap(), "{m:#}");
    assert!((z - 0.1466).abs() < 5e-5, "{z}");
    assert_eq!(
        builtin["figures"]["natural_frequency_hz"], m["natural_frequency_hz"],
        "{m:#}"
    );
    assert_eq!(builtin["digest"], m["digest"], "simulate's trajectory");
}

#[test]
fn a_controller_that_exits_or_hangs_fails_its_case_and_the_rest_complete() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("eval-rogue-suite").unwrap();
    // The short case ends before the misbehaviour, the long one meets it.
    let suite = suite_file(
        &dir,
        "rogue",
        "[[case]]\nname = \"short\"\nscenario = \"step-position\"\nduration_s = 0.2\n\
         [[case]]\nname = \"long\"\nscenario = \"step-position\"\nduration_s = 0.4\n",
    );
    let rogue = bin_dir().join("rogue-controller").display().to_string();
    for (spec, why) in [
        ("exit:3000:1", "exited"),
        ("hang:3000:1", "did not answer tick 3000 within 1.0 s"),
    ] {
        let (card, code, err) = evaluate(
            "eval-rogue",
            &[
                "--suite",
                &suite,
                "--controller-cmd",
                &rogue,
                "--answer-timeout",
                "1s",
            ],
            &[("ROGUE", spec)],
        );
        assert_eq!(code, 1, "{spec}: {err}\n{card}");
        let short = record(&card, "short", &rogue);
        assert_eq!(short["within_limits"], true, "{spec}: {short}");
        assert!(short["error"].is_null(), "{spec}: {short}");
        let long = record(&card, "long", &rogue);
        let e = long["error"].as_str().unwrap_or("");
        assert!(e.contains("at tick 3000") && e.contains(why), "{spec}: {e}");
        assert!(
            long["digest"].is_null(),
            "{spec}: a failed case has no digest"
        );
        assert_eq!(card["passed"][0], 1, "{spec}");
    }
}

#[test]
fn bad_suites_and_options_are_refused_naming_the_problem() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("eval-bad").unwrap();
    let empty = suite_file(&dir, "empty", "");
    let cases = [
        (
            vec!["--suite", "no-such-suite"],
            "unknown suite `no-such-suite`",
        ),
        (vec!["--case", "nope"], "no case `nope`"),
        (vec!["--jobs", "0"], "--jobs 0"),
        (vec!["--against", "builtin"], "already evaluated"),
        (vec!["--suite", &empty], "no cases"),
    ];
    for (args, what) in cases {
        let (_, code, err) = evaluate("eval-bad", &args, &[]);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(what), "{args:?}: {err}");
    }
    let unknown = suite_file(
        &dir,
        "unknown-key",
        "[[case]]\nscenario = \"step-position\"\nspeed = 1\n",
    );
    let (_, code, err) = evaluate("eval-bad", &["--suite", &unknown], &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("unknown field `speed`"), "{err}");
    let scenario = suite_file(
        &dir,
        "unknown-scenario",
        "[[case]]\nscenario = \"no-such-scenario\"\n",
    );
    let (_, code, err) = evaluate("eval-bad", &["--suite", &scenario], &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("unknown scenario `no-such-scenario`"), "{err}");
}

/// The two-node local Ray cluster of `tests/python/ray_cluster.py`, shut down on
/// drop (its standard input closed, then killed if it lingers).
struct RayCluster {
    child: std::process::Child,
    address: String,
}

impl RayCluster {
    fn start() -> RayCluster {
        use std::io::BufRead;
        let mut child = std::process::Command::new(maglev_e2e::python().unwrap())
            .arg(maglev_e2e::repo_root().join("tests/python/ray_cluster.py"))
            .arg("2")
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = std::io::BufReader::new(stdout).read_line(&mut line);
            let _ = tx.send(line);
        });
        let address = rx
            .recv_timeout(Duration::from_secs(180))
            .unwrap_or_default();
        let address = address.trim().to_string();
        let cluster = RayCluster { child, address };
        assert!(
            cluster.address.contains(':'),
            "the Ray cluster did not start"
        );
        cluster
    }
}

impl Drop for RayCluster {
    fn drop(&mut self) {
        drop(self.child.stdin.take());
        for _ in 0..300 {
            if matches!(self.child.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn digests(card: &Value) -> Vec<(String, String, Value)> {
    let mut d: Vec<_> = card["records"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["case"].as_str().unwrap().to_string(),
                r["controller"].as_str().unwrap().to_string(),
                r["digest"].clone(),
            )
        })
        .collect();
    d.sort_by(|a, b| (&a.0, &a.1).cmp(&(&b.0, &b.1)));
    d
}

#[test]
fn cases_on_a_local_ray_cluster_give_the_local_digests_and_survive_a_dying_worker() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let python = maglev_e2e::python().unwrap().display().to_string();
    let env = [("MAGLEV_PYTHON", python.as_str())];
    // An address nobody listens on: a clear error, at once.
    let (_, code, err) = evaluate(
        "eval-ray-none",
        &["--case", "step-position", "--ray", "127.0.0.1:9"],
        &env,
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("cannot reach the Ray cluster at 127.0.0.1:9"),
        "{err}"
    );

    let args = [
        "--case",
        "step-position",
        "--case",
        "step-orientation",
        "--against",
        "builtin-process",
    ];
    let (local, code, err) = evaluate("eval-ray-local", &args, &env);
    assert_eq!(code, 0, "{err}");
    let cluster = RayCluster::start();
    let mut on_ray: Vec<&str> = args.to_vec();
    on_ray.extend(["--ray", &cluster.address]);
    let (ray, code, err) = evaluate("eval-ray", &on_ray, &env);
    assert_eq!(code, 0, "{err}\n{ray}");
    assert_eq!(
        digests(&ray),
        digests(&local),
        "the cluster's digests are the local run's"
    );
    assert!(
        ray["runner"].as_str().unwrap().contains("2 nodes"),
        "{}",
        ray["runner"]
    );

    // A worker that dies once is retried; one that dies every time fails its case.
    let marks = scratch_dir("eval-ray-die").unwrap();
    let once = format!("once:{}", marks.join("died").display());
    let one_case = ["--case", "step-position", "--ray", &cluster.address];
    let (card, code, err) = evaluate(
        "eval-ray-once",
        &one_case,
        &[env[0], ("MAGLEV_RAY_TEST_DIE", &once)],
    );
    assert_eq!(code, 0, "{err}\n{card}");
    assert!(marks.join("died").exists(), "the first attempt died");
    assert_eq!(
        record(&card, "step-position", "builtin")["digest"],
        record(&local, "step-position", "builtin")["digest"]
    );
    let (card, code, err) = evaluate(
        "eval-ray-always",
        &one_case,
        &[env[0], ("MAGLEV_RAY_TEST_DIE", "always")],
    );
    assert_eq!(code, 1, "{err}\n{card}");
    let e = record(&card, "step-position", "builtin")["error"]
        .as_str()
        .unwrap_or("")
        .to_string();
    assert!(e.contains("died twice"), "{e}");
}
