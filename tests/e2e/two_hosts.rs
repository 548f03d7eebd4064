//! Two hosts in network namespaces: the plant host (plant, logger, plant-side
//! bridge) and the controller host (remote-side bridge, controller) joined by a
//! veth pair, the bridges with mutual TLS; a third namespace holds the third
//! peers. The namespaces share /dev/shm, so each host has its own iceoryx2 domain
//! (`MAGLEV_IOX_DOMAIN`), and the test checks that the controller host's domain
//! does not hold the plant's streams: the controller reaches the plant through
//! the bridges only.
//!
//! Needs root (`ip netns`). Without it the test is SKIPPED with the reason; with
//! `MAGLEV_REQUIRE_NETNS=1` (set by `.ci/run`) a skip is a failure.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use maglev_e2e::{binary, maglev_run, run, run_logs, scratch_dir};
use serde_json::Value;

const T: Duration = Duration::from_secs(120);

/// The namespaces and links of the test; removed on drop (a namespace's
/// removal takes its veth ends with it).
struct Net {
    names: Vec<String>,
}

impl Drop for Net {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = Command::new("ip").args(["netns", "del", n]).status();
        }
    }
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// Plant host `a` (10.231.1.1 towards `b`, 10.231.2.1 towards `c`), controller
/// host `b` (10.231.1.2), third-peer host `c` (10.231.2.2).
fn make_net(tag: &str) -> Result<(Net, [String; 3]), String> {
    let ns = [
        format!("mga{tag}"),
        format!("mgb{tag}"),
        format!("mgc{tag}"),
    ];
    let mut net = Net { names: Vec::new() };
    for n in &ns {
        ip(&["netns", "add", n])?;
        net.names.push(n.clone());
        ip(&["-n", n, "link", "set", "lo", "up"])?;
    }
    for (i, (peer, a_ip, p_ip)) in [
        (&ns[1], "10.231.1.1/24", "10.231.1.2/24"),
        (&ns[2], "10.231.2.1/24", "10.231.2.2/24"),
    ]
    .into_iter()
    .enumerate()
    {
        let (x, y) = (format!("mx{i}{tag}"), format!("my{i}{tag}"));
        ip(&["link", "add", &x, "type", "veth", "peer", "name", &y])?;
        ip(&["link", "set", &x, "netns", &ns[0]])?;
        ip(&["link", "set", &y, "netns", peer])?;
        ip(&["-n", &ns[0], "addr", "add", a_ip, "dev", &x])?;
        ip(&["-n", peer, "addr", "add", p_ip, "dev", &y])?;
        ip(&["-n", &ns[0], "link", "set", &x, "up"])?;
        ip(&["-n", peer, "link", "set", &y, "up"])?;
    }
    Ok((net, ns))
}

/// A process in a namespace, killed (SIGINT, then SIGKILL) on drop.
struct Proc {
    child: Child,
}

impl Proc {
    fn start(netns: &str, env: &[(&str, String)], args: &[&str], log: &Path) -> Proc {
        let log = std::fs::File::create(log).unwrap();
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", netns, "env"]);
        for (k, v) in env {
            cmd.arg(format!("{k}={v}"));
        }
        let child = cmd
            .arg(binary("maglev").unwrap())
            .args(args)
            .current_dir(maglev_e2e::repo_root())
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap();
        Proc { child }
    }

    /// Waits for the exit, at most `t`; the exit code (None: killed or timed out).
    fn wait(&mut self, t: Duration) -> Option<i32> {
        let t0 = Instant::now();
        while t0.elapsed() < t {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// SIGINT (the services stop cleanly and write their statistics), then waits.
    fn stop(&mut self) {
        let _ = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status();
        if self.wait(Duration::from_secs(10)).is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A bridge config: the two-host routes of `side`, over `endpoint`, with the
/// certificates in `certs` (`me` the side's pair, `peer` the other's name).
fn bridge_toml(
    dir: &Path,
    name: &str,
    ns: &str,
    side: &str,
    endpoint: &str,
    certs: &Path,
) -> PathBuf {
    let (ends, out, back, me, peer) = if side == "plant" {
        (
            format!("listen = [\"{endpoint}\"]"),
            "to-zenoh",
            "from-zenoh",
            "plant",
            "maglev-remote",
        )
    } else {
        (
            format!("connect = [\"{endpoint}\"]"),
            "from-zenoh",
            "to-zenoh",
            "remote",
            "maglev-plant",
        )
    };
    let text = format!(
        "machine = \"cone\"\n[run]\nnamespace = \"{ns}\"\nconnect_timeout_ms = 30000\n\n[bridge]\nside = \"{side}\"\n{ends}\nstreams = [\n  {{ stream = \"sensor\", direction = \"{out}\" }},\n  {{ stream = \"handshake\", direction = \"{back}\" }},\n  {{ stream = \"command\", direction = \"{back}\" }},\n  {{ stream = \"stats\", direction = \"{back}\" }},\n  {{ stream = \"events\", direction = \"{back}\" }},\n]\n\n[bridge.tls]\nca = \"{c}/ca.pem\"\ncertificate = \"{c}/{me}.pem\"\nprivate_key = \"{c}/{me}.key\"\npeer_name = \"{peer}\"\n",
        c = certs.display()
    );
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// `maglev ipc list NS` in `domain`: whether any of the namespace's services
/// exist there (exit 1).
fn streams_in(netns: &str, domain: &str, ns: &str) -> bool {
    let maglev = binary("maglev").unwrap();
    let out = Command::new("ip")
        .args([
            "netns",
            "exec",
            netns,
            "env",
            &format!("MAGLEV_IOX_DOMAIN={domain}"),
        ])
        .arg(maglev)
        .args(["ipc", "list", "--namespace", ns])
        .output()
        .unwrap();
    out.status.code() == Some(1)
}

/// Why the test cannot run here, if it cannot.
fn cannot_run(tag: &str) -> Option<String> {
    if Command::new("id")
        .arg("-u")
        .output()
        .map(|o| o.stdout != b"0\n")
        .unwrap_or(true)
    {
        return Some("not root: `ip netns` needs root".into());
    }
    let probe = format!("mgp{tag}");
    match ip(&["netns", "add", &probe]) {
        Ok(()) => {
            let _ = ip(&["netns", "del", &probe]);
            None
        }
        Err(e) => Some(format!("network namespaces are not available: {e}")),
    }
}

/// The local run: the reference digest, and the resolved config both hosts use
/// (with time to bring the five processes up).
fn local_reference() -> (Value, PathBuf) {
    let (local, code) = maglev_run(
        "two-hosts-local",
        &["--mode", "lockstep", "--ticks", "8000"],
    )
    .unwrap();
    assert_eq!(code, 0, "{}", run_logs(&local));
    let local_cfg = Path::new(local["run_dir"].as_str().unwrap()).join("config.toml");
    let text = std::fs::read_to_string(&local_cfg).unwrap();
    assert!(text.contains("connect_timeout_ms = 5000"), "{text}");
    let config = scratch_dir("two-hosts-config").unwrap().join("config.toml");
    std::fs::write(
        &config,
        text.replace("connect_timeout_ms = 5000", "connect_timeout_ms = 60000"),
    )
    .unwrap();
    (local, config)
}

/// One CA for the two hosts (`DIR/certs`); another for a third peer
/// (`DIR/other-ca`).
fn make_certs(dir: &Path) -> (PathBuf, PathBuf) {
    let certs = dir.join("certs");
    let other = dir.join("other-ca");
    for (d, host) in [(&certs, "10.231.1.1"), (&other, "10.231.2.1")] {
        let out = run(
            "maglev",
            &[
                "bridge",
                "certs",
                d.to_str().unwrap(),
                "--plant-host",
                host,
                "--plant-host",
                "10.231.2.1",
            ],
            T,
        )
        .unwrap();
        assert!(out.status.success(), "{}", out.stderr);
    }
    (certs, other)
}

/// Third peers on host `c`: a bridge with a certificate of another CA; one with
/// a certificate of the right CA but the plant's own name (access control gives
/// it nothing); plain bytes on the port (three times).
fn third_peers(
    third_dir: &Path,
    c: &str,
    ns: &str,
    tag: &str,
    certs: &Path,
    other: &Path,
) -> [Proc; 2] {
    let third = |name: &str, certs: &Path| {
        let p = bridge_toml(
            third_dir,
            &format!("{name}.toml"),
            ns,
            "remote",
            "tls/10.231.2.1:7447",
            certs,
        );
        let td = third_dir
            .join(format!("{name}.json"))
            .to_string_lossy()
            .to_string();
        Proc::start(
            c,
            &[("MAGLEV_IOX_DOMAIN", format!("hc{}{tag}", &name[..1]))],
            &["bridge", "--config", p.to_str().unwrap(), "--stats", &td],
            &third_dir.join(format!("{name}.log")),
        )
    };
    let other_ca = third("other-ca", other);
    let wrong_name_certs = third_dir.join("wrong-name");
    std::fs::create_dir_all(&wrong_name_certs).unwrap();
    std::fs::copy(certs.join("ca.pem"), wrong_name_certs.join("ca.pem")).unwrap();
    std::fs::copy(certs.join("plant.pem"), wrong_name_certs.join("remote.pem")).unwrap();
    std::fs::copy(certs.join("plant.key"), wrong_name_certs.join("remote.key")).unwrap();
    let wrong_name = third("wrong-name", &wrong_name_certs);
    for _ in 0..3 {
        let _ = Command::new("ip")
            .args([
                "netns",
                "exec",
                c,
                "bash",
                "-c",
                "exec 3<>/dev/tcp/10.231.2.1/7447 && echo not-tls >&3 && sleep 0.2",
            ])
            .status();
    }
    [other_ca, wrong_name]
}

/// The plant host's run folder (the report given the run's config): the digest of
/// the local run, one binding, the third peers refused and counted, nothing of
/// theirs crossed.
fn check_report(local: &Value, config: &Path, plant_dir: &Path, third_dir: &Path) {
    let log = |p: &Path| std::fs::read_to_string(p).unwrap_or_default();
    // The services wrote no config.toml (as under systemd): the report is given
    // the config they ran with.
    assert!(!plant_dir.join("config.toml").exists());
    let out = run(
        "maglev",
        &[
            "report",
            plant_dir.to_str().unwrap(),
            "--json",
            "--config",
            config.to_str().unwrap(),
        ],
        T,
    )
    .unwrap();
    let r: Value = serde_json::from_str(&out.stdout)
        .unwrap_or_else(|_| panic!("{}{}", out.stdout, out.stderr));
    assert_eq!(r["digest"], local["digest"], "the digest across two hosts");
    let plant_log = log(&plant_dir.join("plant.log"));
    assert_eq!(
        plant_log.matches("bound the controller").count(),
        1,
        "{plant_log}"
    );
    let bridged = &r["controller"]["bridged"];
    assert_ne!(bridged["host_pid"], bridged["bridge_pid"], "{bridged:#}");
    assert!(
        bridged["refused_connections"].as_u64().unwrap() >= 2,
        "the other CA's peer and the plain bytes are refused and counted: {bridged:#}"
    );
    assert!(
        bridged["denied_peers"].as_u64().unwrap() >= 1,
        "the peer with the right CA but the wrong name is denied and counted: {bridged:#}"
    );
    maglev_e2e::assert_nothing_foreign(&r);
    // Neither third bridge saw the plant across the link, nor forwarded a sample.
    for name in ["other-ca", "wrong-name"] {
        let text = log(&third_dir.join(format!("{name}.json")));
        let s: Value = serde_json::from_str(&text).unwrap_or(Value::Null);
        let fwd: u64 = s["extra"]["routes"].as_array().map_or(0, |v| {
            v.iter()
                .map(|r| r["counts"]["forwarded"].as_u64().unwrap_or(0))
                .sum()
        });
        assert_eq!(
            fwd,
            0,
            "{name}: {text}\n{}",
            log(&third_dir.join(format!("{name}.log")))
        );
    }
}

#[test]
fn two_hosts_in_network_namespaces_give_the_local_digest_and_refuse_third_peers() {
    let tag = format!("{}", std::process::id() % 100_000);
    if let Some(why) = cannot_run(&tag) {
        assert!(
            std::env::var("MAGLEV_REQUIRE_NETNS").as_deref() != Ok("1"),
            "MAGLEV_REQUIRE_NETNS=1 but the two-host test cannot run: {why}"
        );
        eprintln!("SKIPPED two_hosts: {why}");
        return;
    }
    let (local, config) = local_reference();
    let (_net, [a, b, c]) = make_net(&tag).unwrap();
    let dir = scratch_dir("two-hosts").unwrap();
    let (plant_dir, ctl_dir, third_dir) = (
        dir.join("plant-host"),
        dir.join("controller-host"),
        dir.join("third"),
    );
    for d in [&plant_dir, &ctl_dir, &third_dir] {
        std::fs::create_dir_all(d).unwrap();
    }
    let (certs, other) = make_certs(&dir);
    let ns = maglev_e2e::unique("e2e-2h");
    let (dom_a, dom_b) = (format!("ha{tag}"), format!("hb{tag}"));
    let cfg = config.to_string_lossy().to_string();
    let with_a = [("MAGLEV_IOX_DOMAIN", dom_a.clone())];
    let pd = |f: &str| plant_dir.join(f).to_string_lossy().to_string();
    let mut plant = Proc::start(
        &a,
        &with_a,
        &[
            "plant",
            "--config",
            &cfg,
            "--namespace",
            &ns,
            "--stats",
            &pd("plant.json"),
            "--hist-dir",
            &pd(""),
            "--wait-for-subscribers",
            "2",
        ],
        &plant_dir.join("plant.log"),
    );
    let t0 = Instant::now();
    while !streams_in(&a, &dom_a, &ns) {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the plant's streams did not appear"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // The controller host's domain does not hold the plant's streams: a
    // controller there reaches the plant only through the bridges.
    assert!(
        !streams_in(&b, &dom_b, &ns),
        "the controller host sees the plant's streams directly"
    );
    let mut logger = Proc::start(
        &a,
        &with_a,
        &[
            "logger",
            "--config",
            &cfg,
            "--namespace",
            &ns,
            "--out",
            &pd(""),
            "--stats",
            &pd("logger.json"),
        ],
        &plant_dir.join("logger.log"),
    );
    let plant_bridge = bridge_toml(
        &dir,
        "bridge-plant.toml",
        &ns,
        "plant",
        "tls/0.0.0.0:7447",
        &certs,
    );
    let mut bridge_a = Proc::start(
        &a,
        &with_a,
        &[
            "bridge",
            "--config",
            plant_bridge.to_str().unwrap(),
            "--stats",
            &pd("bridge-plant.json"),
        ],
        &plant_dir.join("bridge-plant.log"),
    );
    // Third peers, before the controller host connects.
    let [mut other_ca, mut wrong_name] = third_peers(&third_dir, &c, &ns, &tag, &certs, &other);
    let remote_bridge = bridge_toml(
        &dir,
        "bridge-remote.toml",
        &ns,
        "remote",
        "tls/10.231.1.1:7447",
        &certs,
    );
    let cd = |f: &str| ctl_dir.join(f).to_string_lossy().to_string();
    let with_b = [("MAGLEV_IOX_DOMAIN", dom_b.clone())];
    let mut bridge_b = Proc::start(
        &b,
        &with_b,
        &[
            "bridge",
            "--config",
            remote_bridge.to_str().unwrap(),
            "--stats",
            &cd("bridge-remote.json"),
        ],
        &ctl_dir.join("bridge-remote.log"),
    );
    let mut controller = Proc::start(
        &b,
        &[
            ("MAGLEV_IOX_DOMAIN", dom_b.clone()),
            ("MAGLEV_CONFIG", cfg.clone()),
            ("MAGLEV_NAMESPACE", ns.clone()),
            ("MAGLEV_STATS", cd("controller.json")),
            ("MAGLEV_HIST_DIR", cd("")),
        ],
        &["controller"],
        &ctl_dir.join("controller.log"),
    );
    let plant_code = plant.wait(T);
    let log = |p: &Path| std::fs::read_to_string(p).unwrap_or_default();
    assert_eq!(
        plant_code,
        Some(0),
        "plant:\n{}\nbridge:\n{}",
        log(&plant_dir.join("plant.log")),
        log(&plant_dir.join("bridge-plant.log"))
    );
    logger.wait(Duration::from_secs(30));
    for p in [
        &mut controller,
        &mut bridge_b,
        &mut other_ca,
        &mut wrong_name,
        &mut bridge_a,
    ] {
        p.stop();
    }
    check_report(&local, &config, &plant_dir, &third_dir);
}
