//! The two-host deployment in `deploy/`: its configs are valid for the services
//! that read them, and its systemd units pass `systemd-analyze verify` (with
//! `ExecStart` pointed at the built binary; this machine does not run systemd as
//! PID 1, so the units are checked, not started).

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::Duration;

use maglev_e2e::{binary, repo_root, run, scratch_dir, unique};

const T: Duration = Duration::from_secs(120);

#[test]
fn the_systemd_units_verify_without_a_warning() {
    let bin = binary("maglev").unwrap();
    let dir = scratch_dir("units").unwrap();
    let src = repo_root().join("deploy/systemd");
    let mut units = Vec::new();
    for e in std::fs::read_dir(&src).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "service") {
            let text = std::fs::read_to_string(&p).unwrap();
            assert!(text.contains("/usr/local/bin/maglev "), "{}", p.display());
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            std::fs::write(
                dir.join(&name),
                text.replace("/usr/local/bin/maglev", &bin.to_string_lossy()),
            )
            .unwrap();
            if name.ends_with("@.service") {
                for i in ["plant", "remote"] {
                    units.push(format!("./{}", name.replace("@.", &format!("@{i}."))));
                }
            } else {
                units.push(format!("./{name}"));
            }
        }
    }
    assert_eq!(units.len(), 5, "{units:?}");
    let out = std::process::Command::new("systemd-analyze")
        .arg("verify")
        .arg("--man=no")
        .args(&units)
        .current_dir(&dir)
        .output()
        .expect("systemd-analyze (Debian package systemd) is needed by this test");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // Unknown keys and bad values are only warnings to systemd: none allowed.
    assert!(stderr.trim().is_empty(), "{stderr}");
}

#[test]
fn the_two_host_configs_are_valid_for_the_services_that_read_them() {
    let d = repo_root().join("deploy/two-host");
    // The bridges' configs name certificates beside them: without them the check
    // names the missing file; with a set made by `maglev bridge certs`, valid.
    let p = d.join("bridge-plant.toml").to_string_lossy().to_string();
    let out = run("maglev", &["bridge", "--config", &p, "--check"], T).unwrap();
    assert!(
        !out.status.success()
            && out.stderr.contains("[bridge.tls] ca = ")
            && out.stderr.contains("certs/ca.pem"),
        "{}",
        out.stderr
    );
    let copy = scratch_dir("two-host-certs").unwrap();
    let certs = copy.join("certs").to_string_lossy().to_string();
    let made = run(
        "maglev",
        &["bridge", "certs", &certs, "--plant-host", "192.0.2.10"],
        T,
    )
    .unwrap();
    assert!(made.status.success(), "{}", made.stderr);
    let key_mode = std::os::unix::fs::PermissionsExt::mode(
        &std::fs::metadata(copy.join("certs/plant.key"))
            .unwrap()
            .permissions(),
    );
    assert_eq!(key_mode & 0o777, 0o600, "a private key is the owner's only");
    for (f, side) in [
        ("bridge-plant.toml", "plant"),
        ("bridge-remote.toml", "remote"),
    ] {
        std::fs::copy(d.join(f), copy.join(f)).unwrap();
        let p = copy.join(f).to_string_lossy().to_string();
        let out = run("maglev", &["bridge", "--config", &p, "--check"], T).unwrap();
        assert!(out.status.success(), "{f}: {}", out.stderr);
        assert!(
            out.stdout.contains(&format!("side {side}")),
            "{}",
            out.stdout
        );
        assert!(out.stdout.contains("handshake"), "{}", out.stdout);
    }
    // The run configs: a short lockstep run with each (in its own namespace).
    for f in ["plant-host.toml", "controller-host.toml"] {
        let p = d.join(f).to_string_lossy().to_string();
        let out_dir = scratch_dir("two-host-cfg").unwrap();
        let o = out_dir.to_string_lossy().to_string();
        let ns = unique("e2e-two-host");
        let out = run(
            "maglev",
            &[
                "run",
                "--config",
                &p,
                "--mode",
                "lockstep",
                "--ticks",
                "200",
                "--namespace",
                &ns,
                "--out",
                &o,
                "--json",
            ],
            T,
        )
        .unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{f}: {}{}",
            out.stdout,
            out.stderr
        );
    }
}
