//! iceoryx2 domains (`MAGLEV_IOX_DOMAIN`): two runs of the same namespace in two
//! domains on one host do not see each other, and a bad domain name is refused
//! before anything starts. (What a controller on another host needs: its own
//! domain, bridged.)

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::Duration;

use maglev_e2e::{run_with_env, scratch_dir, unique};

/// The realtime runs pin SCHED_FIFO threads to both cores: one at a time.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn run_in(
    dir: &std::path::Path,
    domain: &str,
    ns: &str,
    mode: &str,
    duration: &str,
) -> (i32, String, String) {
    let d = dir.to_string_lossy().to_string();
    let out = run_with_env(
        "maglev",
        &[
            "run",
            "--mode",
            mode,
            "--duration",
            duration,
            "--namespace",
            ns,
            "--out",
            &d,
            "--json",
        ],
        &[("MAGLEV_IOX_DOMAIN", domain)],
        Duration::from_secs(120),
    )
    .unwrap();
    let plant = std::fs::read_to_string(dir.join("plant.json")).unwrap_or_default();
    (
        out.status.code().unwrap_or(-1),
        format!("{}{}", out.stdout, out.stderr),
        plant,
    )
}

/// The same namespace in two domains at the same time: while a realtime run holds
/// it in domain A, a lockstep run of it in domain B starts and finishes cleanly,
/// and one in domain A is refused (the namespace is in use there).
#[test]
fn two_domains_keep_the_same_namespace_apart() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ns = unique("e2e-dom");
    let a_ns = ns.clone();
    let pid = std::process::id() % 100_000;
    let (a_dom, b_dom) = (format!("e2e_a{pid}"), format!("e2e_b{pid}"));
    let a_dom2 = a_dom.clone();
    let a_dir = scratch_dir("domain-a").unwrap();
    let a_dir2 = a_dir.clone();
    let a = std::thread::spawn(move || run_in(&a_dir2, &a_dom2, &a_ns, "realtime", "4"));
    // Until A's plant has bound its controller: it owns the namespace then.
    let t0 = std::time::Instant::now();
    while !std::fs::read_to_string(a_dir.join("plant.log"))
        .unwrap_or_default()
        .contains("bound the controller")
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "run A did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let dir = |n: &str| scratch_dir(n).unwrap();
    let (code_b, out_b, plant_b) = run_in(&dir("domain-b"), &b_dom, &ns, "lockstep", "0.5");
    let (code_c, out_c, _) = run_in(&dir("domain-c"), &a_dom, &ns, "lockstep", "0.5");
    let (code_a, out_a, _) = a.join().unwrap();
    // Run A ran to its end (its verdict on a loaded host is not what this checks):
    // 0 stable, 1 not stable, 3 faults recovered; never 2 (refused or failed).
    assert!(matches!(code_a, 0 | 1 | 3), "{out_a}");
    assert_eq!(code_b, 0, "{out_b}");
    let v: serde_json::Value = serde_json::from_str(&plant_b).unwrap();
    assert_eq!(v["ticks"], 5000, "{plant_b}");
    assert_eq!(code_c, 2, "{out_c}");
    assert!(out_c.contains("in use"), "{out_c}");
    // The test's domains were its own: leave nothing of them in /dev/shm.
    for d in [&a_dom, &b_dom] {
        maglev_runtime::ipc::remove_domain_leftovers(d);
    }
}

/// A domain name that is not one is refused by the launcher, naming the variable.
#[test]
fn a_bad_domain_name_is_refused_before_anything_starts() {
    let dir = scratch_dir("domain-bad").unwrap();
    let d = dir.to_string_lossy().to_string();
    let out = run_with_env(
        "maglev",
        &["run", "--duration", "0.1", "--out", &d],
        &[("MAGLEV_IOX_DOMAIN", "Bad name")],
        Duration::from_secs(60),
    )
    .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}{}", out.stdout, out.stderr);
    assert!(
        out.stderr
            .contains("MAGLEV_IOX_DOMAIN = \"Bad name\": an iceoryx2 domain is 1 to 16 characters"),
        "{}",
        out.stderr
    );
    assert!(!dir.join("plant.log").exists(), "no service was started");
    // `maglev ipc list` too: never the default domain's services instead.
    let out = run_with_env(
        "maglev",
        &["ipc", "list"],
        &[("MAGLEV_IOX_DOMAIN", "../x")],
        Duration::from_secs(60),
    )
    .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}{}", out.stdout, out.stderr);
    assert!(
        out.stderr.contains("MAGLEV_IOX_DOMAIN = \"../x\""),
        "{}",
        out.stderr
    );
}

/// A run in domain A, its stats and events bridged by `maglev bridge` over Zenoh
/// TCP on localhost into domain B, where a second bridge republishes them: both
/// bridges count what crossed, and nothing of another type.
#[test]
fn a_runs_stats_and_events_cross_two_domains_over_zenoh() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let pid = std::process::id() % 100_000;
    let (a_dom, b_dom) = (format!("e2e_za{pid}"), format!("e2e_zb{pid}"));
    let ns = unique("e2e-zenoh");
    let port = 30_000 + pid % 20_000;
    let dir = scratch_dir("zenoh-bridge").unwrap();
    let write = |name: &str, role: &str| {
        // A is on the plant's side (it opens the run's streams), B on the remote
        // side (it creates the streams it republishes).
        let (endpoints, direction) = if role == "a" {
            (
                format!("side = \"plant\"\nlisten = [\"tcp/127.0.0.1:{port}\"]"),
                "to-zenoh",
            )
        } else {
            (
                format!("side = \"remote\"\nconnect = [\"tcp/127.0.0.1:{port}\"]"),
                "from-zenoh",
            )
        };
        let text = format!(
            "[run]\nnamespace = \"{ns}\"\n\n[bridge]\n{endpoints}\nstreams = [\n  {{ stream = \"stats\", direction = \"{direction}\" }},\n  {{ stream = \"events\", direction = \"{direction}\" }},\n]\n"
        );
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let (cfg_a, cfg_b) = (write("bridge-a.toml", "a"), write("bridge-b.toml", "b"));
    let run_dir = dir.join("run");
    let (rd, ns2, ad) = (run_dir.clone(), ns.clone(), a_dom.clone());
    let run = std::thread::spawn(move || run_in(&rd, &ad, &ns2, "realtime", "4"));
    let t0 = std::time::Instant::now();
    while !std::fs::read_to_string(run_dir.join("plant.log"))
        .unwrap_or_default()
        .contains("bound the controller")
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let bridge = |cfg: std::path::PathBuf, domain: String, stats: std::path::PathBuf| {
        std::thread::spawn(move || {
            let c = cfg.to_string_lossy().to_string();
            let s = stats.to_string_lossy().to_string();
            run_with_env(
                "maglev",
                &["bridge", "--config", &c, "--seconds", "2.5", "--stats", &s],
                &[("MAGLEV_IOX_DOMAIN", domain.as_str())],
                Duration::from_secs(60),
            )
            .unwrap()
        })
    };
    let (stats_a, stats_b) = (dir.join("a.json"), dir.join("b.json"));
    let b = bridge(cfg_b, b_dom, stats_b.clone());
    let a = bridge(cfg_a, a_dom, stats_a.clone());
    let (out_a, out_b) = (a.join().unwrap(), b.join().unwrap());
    assert!(out_a.status.success(), "{}", out_a.stderr);
    assert!(out_b.status.success(), "{}", out_b.stderr);
    let (code, out, _) = run.join().unwrap();
    assert!(matches!(code, 0 | 1 | 3), "{out}");
    let counts = |p: &std::path::Path| -> serde_json::Value {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        assert_eq!(v["service"], "bridge", "{v:#}");
        v["extra"]["routes"].clone()
    };
    let (ca, cb) = (counts(&stats_a), counts(&stats_b));
    for (c, side) in [(&ca, "a"), (&cb, "b")] {
        assert_eq!(c[0]["counts"]["wrong_type"], 0, "{side}: {c:#}");
        assert_eq!(c[1]["counts"]["wrong_type"], 0, "{side}: {c:#}");
    }
    // B republishes what reached it: at most what A sent (samples A sent before
    // the sessions met are gone), and at least one of each.
    let fwd = |c: &serde_json::Value, i: usize| c[i]["counts"]["forwarded"].as_u64().unwrap();
    for i in 0..2 {
        assert!(
            fwd(&cb, i) >= 1 && fwd(&cb, i) <= fwd(&ca, i),
            "{ca:#}\n{cb:#}"
        );
    }
    for d in [format!("e2e_za{pid}"), format!("e2e_zb{pid}")] {
        maglev_runtime::ipc::remove_domain_leftovers(&d);
    }
}
