//! `bridge`: the latency of the Zenoh bridge next to iceoryx2, in one run.
//!
//! Question: how long does a sensor frame take to reach a controller, and its
//! command to come back, through `maglev bridge` over Zenoh on localhost (two
//! bridges, the controller in its own iceoryx2 domain: what `maglev run
//! --via-zenoh` does), over plain TCP and over mutual TLS, against the same path
//! over iceoryx2 alone?
//!
//! This process stands in for the plant: it creates the namespace's streams,
//! waits for the announcement, publishes a `SensorFrameV1` at `--rate-hz` on
//! absolute deadlines (pinned to core 0, SCHED_OTHER, busy-polling for the answers
//! between deadlines) and matches each `ActuatorCommandV1` to its frame by tick.
//! The controller is the real built-in one (`maglev controller`, core 1, SCHED_FIFO
//! 80); the bridges run with the default `[rt.bridge]` (core 1, SCHED_FIFO 90).
//! The two cases run one after the other in the same invocation. All stamps are
//! CLOCK_MONOTONIC of this host:
//!
//! - there: frame publish → the controller's receipt (the command's
//!   `receive_time_ns − frame_publish_time_ns`);
//! - compute: the controller's receipt → its command publish;
//! - back: the command publish → this process sees it;
//! - round trip: frame publish → this process sees the command.
//!
//! ```text
//! cargo run --release -p maglev-bench --bin bridge -- [--seconds 5] [--rate-hz 10000] [--json bridge.json]
//! ```

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use maglev_bench::{header, hist, machine, pct, row, setup_thread, write_json};
use maglev_harness::procs::ControllerEnv;
use maglev_harness::via_zenoh::ViaZenoh;
use maglev_runtime::{Mode, ipc, now_ns};
use maglev_sim::run::ConfigRequest;
use maglev_types::{ActuatorCommand, Event, Handshake, LoopStats, SensorFrame, Stream};
use serde_json::{Value, json};

/// Bridge latency benchmark.
#[derive(Debug, Parser)]
#[command(about)]
struct Args {
    /// Seconds of frames per case.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Frames per second.
    #[arg(long, default_value_t = 10_000.0)]
    rate_hz: f64,
    /// Folder for the services' configs and logs (default: under target/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Children stopped with SIGINT (SIGKILL after 3 s) however the case ends.
struct Children(Vec<(String, Child)>);

impl Children {
    fn spawn(&mut self, name: &str, mut cmd: Command, dir: &Path) -> Result<()> {
        let log = maglev_runtime::files::create(&dir.join(format!("{name}.log")))?;
        let child = cmd
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting the {name}"))?;
        self.0.push((name.to_string(), child));
        Ok(())
    }

    fn stop(&mut self) {
        // The controller first, then the remote bridge, then the plant-side one.
        for (_, c) in self.0.iter().rev() {
            if let Ok(pid) = libc::pid_t::try_from(c.id()) {
                // SAFETY: kill(2) with a child's pid and SIGINT has no memory effects.
                #[allow(unsafe_code)]
                unsafe {
                    libc::kill(pid, libc::SIGINT);
                }
            }
            std::thread::sleep(Duration::from_millis(300));
        }
        let start = Instant::now();
        for (name, c) in &mut self.0 {
            while c.try_wait().ok().flatten().is_none() {
                if start.elapsed() > Duration::from_secs(3) {
                    eprintln!("bridge bench: the {name} did not stop: SIGKILL");
                    let _ = c.kill();
                    let _ = c.wait();
                    break;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        self.0.clear();
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.stop();
    }
}

/// One case's figures.
struct Figures {
    there: maglev_runtime::LatencyHist,
    compute: maglev_runtime::LatencyHist,
    back: maglev_runtime::LatencyHist,
    rtt: maglev_runtime::LatencyHist,
    sent: u64,
    answered: u64,
}

/// The paths measured: iceoryx2 alone, and the two bridges over plain TCP and
/// over mutual TLS (what `maglev run --via-zenoh` uses), all on localhost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Path3 {
    Shm,
    Tcp,
    Tls,
}

impl Path3 {
    fn label(self) -> &'static str {
        match self {
            Path3::Shm => "iceoryx2",
            Path3::Tcp => "zenoh-tcp",
            Path3::Tls => "zenoh-tls",
        }
    }

    fn title(self) -> &'static str {
        match self {
            Path3::Shm => "iceoryx2 (shared memory)",
            Path3::Tcp => "zenoh (two bridges, TCP localhost)",
            Path3::Tls => "zenoh (two bridges, mutual TLS localhost)",
        }
    }
}

fn case(a: &Args, dir: &Path, path: Path3) -> Result<Figures> {
    let bridged = path != Path3::Shm;
    let label = path.label();
    let dir = dir.join(label);
    maglev_runtime::files::dir(&dir)?;
    let ns = format!("bench-bridge-{}-{label}", std::process::id());
    let mut resolved = maglev_sim::run::resolve(&ConfigRequest {
        mode: Some(Mode::Realtime),
        ..ConfigRequest::default()
    })?;
    resolved.run.namespace = ns.clone();
    resolved.run.connect_timeout_ms = 20_000;
    let config = dir.join("config.toml");
    maglev_runtime::files::write(&config, toml::to_string_pretty(&resolved)?)?;
    maglev_sim::run::write_machine(&dir, &resolved)?;

    // The plant's streams, as the plant makes them.
    let node = ipc::node("bench-bridge")?;
    let hello_svc = ipc::create_stream::<Handshake>(&node, &ns, Stream::Handshake)?;
    let hello_sub = ipc::subscriber(&hello_svc, &ns, Stream::Handshake)?;
    let sensor_svc = ipc::create_stream::<SensorFrame>(&node, &ns, Stream::Sensor)?;
    let command_svc = ipc::create_stream::<ActuatorCommand>(&node, &ns, Stream::Command)?;
    let _stats = ipc::create_stream::<LoopStats>(&node, &ns, Stream::Stats)?;
    let _events = ipc::create_stream::<Event>(&node, &ns, Stream::Events)?;
    let sensor_pub = ipc::publisher(&sensor_svc, &ns, Stream::Sensor, "bench")?;
    let command_sub = ipc::subscriber(&command_svc, &ns, Stream::Command)?;

    let mut kids = Children(Vec::new());
    let via = if bridged {
        let v = ViaZenoh::prepare(&dir, &resolved, None, path == Path3::Tls)?;
        kids.spawn(
            "bridge-plant",
            v.bridge(&dir, maglev_bridge::Side::Plant)?,
            &dir,
        )?;
        kids.spawn(
            "bridge-remote",
            v.bridge(&dir, maglev_bridge::Side::Remote)?,
            &dir,
        )?;
        Some(v)
    } else {
        None
    };
    let ctl_dir = via.as_ref().map_or(dir.clone(), |v| v.remote_dir.clone());
    let ctl = maglev_harness::procs::controller_command(
        None,
        &ControllerEnv {
            config: &config,
            namespace: &ns,
            stats: ctl_dir.join("controller.json"),
            mode: Mode::Realtime,
            hist_dir: &ctl_dir,
            nonce: 0,
            domain: via.as_ref().map(|v| v.record.domain.as_str()),
            name: maglev_types::MAIN_CONTROLLER,
        },
    )?;
    kids.spawn("controller", ctl, &dir)?;

    // Until the controller (or the bridge standing in for it) has announced itself
    // and its command publisher reaches us.
    let start = Instant::now();
    loop {
        if ipc::receive(&hello_sub)?.is_some() {
            break;
        }
        if start.elapsed() > Duration::from_secs(30) {
            bail!(
                "{label}: no announcement within 30 s; see the logs in {}",
                dir.display()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = ipc::update_connections(&command_sub);
    std::thread::sleep(Duration::from_millis(200));

    let grant = setup_thread("bench-plant", Some(0), 0);
    eprintln!("bridge bench, {label}: this thread {grant}");
    let period = (1e9 / a.rate_hz).round() as u64;
    let n = (a.seconds * a.rate_hz).round() as u64;
    const RING: usize = 1 << 16;
    let mut sent_at = vec![0u64; RING];
    let mut f = Figures {
        there: hist()?,
        compute: hist()?,
        back: hist()?,
        rtt: hist()?,
        sent: 0,
        answered: 0,
    };
    let take = |c: ActuatorCommand, now: u64, f: &mut Figures, sent_at: &[u64]| {
        let k = c.tick as usize % RING;
        if sent_at[k] == 0 || c.frame_publish_time_ns != sent_at[k] {
            return;
        }
        f.there
            .record(c.receive_time_ns.saturating_sub(c.frame_publish_time_ns));
        f.compute
            .record(c.publish_time_ns.saturating_sub(c.receive_time_ns));
        f.back.record(now.saturating_sub(c.publish_time_ns));
        f.rtt.record(now.saturating_sub(c.frame_publish_time_ns));
        f.answered += 1;
    };
    let t0 = now_ns() + 1_000_000;
    for k in 0..n {
        let deadline = t0 + k * period;
        // Busy-poll for answers until the deadline (SCHED_OTHER: no RT throttling).
        loop {
            while let Some(c) = ipc::receive(&command_sub)? {
                take(c, now_ns(), &mut f, &sent_at);
            }
            if now_ns() >= deadline {
                break;
            }
            std::hint::spin_loop();
        }
        let now = now_ns();
        let frame = SensorFrame {
            tick: k,
            sim_time_ns: k * period,
            publish_time_ns: now,
            ..SensorFrame::default()
        };
        sent_at[k as usize % RING] = now;
        ipc::send(&sensor_pub, frame)?;
        f.sent += 1;
    }
    let end = now_ns() + 200_000_000;
    while now_ns() < end {
        while let Some(c) = ipc::receive(&command_sub)? {
            take(c, now_ns(), &mut f, &sent_at);
        }
        std::thread::sleep(Duration::from_micros(50));
    }
    kids.stop();
    Ok(f)
}

fn main() -> Result<()> {
    let a = Args::parse();
    if !(a.rate_hz > 0.0 && a.rate_hz <= 100_000.0) {
        bail!("--rate-hz {} is out of range (0, 100000]", a.rate_hz);
    }
    if !(a.seconds > 0.0 && a.seconds <= 3600.0) {
        bail!("--seconds {} is out of range (0, 3600]", a.seconds);
    }
    ipc::quiet_iceoryx();
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("target/bench-bridge"));
    maglev_runtime::files::dir(&dir)?;
    let mut results = Vec::new();
    println!(
        "bridge: a frame at {} Hz for {} s per case, the built-in controller answering\n",
        a.rate_hz, a.seconds
    );
    println!("{}", header("path"));
    for path in [Path3::Shm, Path3::Tcp, Path3::Tls] {
        let label = path.title();
        let f = case(&a, &dir, path)?;
        for (name, h) in [
            ("there", &f.there),
            ("compute", &f.compute),
            ("back", &f.back),
            ("round trip", &f.rtt),
        ] {
            println!("{}", row(&format!("{label}: {name}"), &h.summary()));
        }
        println!("{label}: {} of {} frames answered\n", f.answered, f.sent);
        results.push(json!({
            "path": path.label(),
            "sent": f.sent,
            "answered": f.answered,
            "there_ns": pct(&f.there.summary()),
            "compute_ns": pct(&f.compute.summary()),
            "back_ns": pct(&f.back.summary()),
            "round_trip_ns": pct(&f.rtt.summary()),
        }));
    }
    let v: Value = json!({
        "machine": machine(),
        "rate_hz": a.rate_hz,
        "seconds": a.seconds,
        "cases": results,
    });
    if let Some(p) = &a.json {
        write_json(p, &v)?;
    }
    Ok(())
}
