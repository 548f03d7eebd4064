//! iceoryx2 domains (`MAGLEV_IOX_DOMAIN`): two runs of the same namespace in two
//! domains on one host do not see each other, and a bad domain name is refused
//! before anything starts. (What a controller on another host needs: its own
//! domain, bridged.)

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::Duration;

use maglev_e2e::{run_with_env, scratch_dir, unique};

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
    assert_eq!(code_a, 0, "{out_a}");
    assert_eq!(code_b, 0, "{out_b}");
    let v: serde_json::Value = serde_json::from_str(&plant_b).unwrap();
    assert_eq!(v["ticks"], 5000, "{plant_b}");
    assert_eq!(code_c, 2, "{out_c}");
    assert!(out_c.contains("in use"), "{out_c}");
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
}
