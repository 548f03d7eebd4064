//! `transport`: one-way latency between two processes, iceoryx2 against the
//! classic IPC baselines, measured in the same run.
//!
//! Question: how long does a message take from one process to another, for the
//! project's real payloads (SensorFrameV1 72 B, ActuatorCommandV1 104 B,
//! PlantTruthV1 392 B) and for byte payloads from 64 B to 64 KiB, over iceoryx2
//! (busy-polling subscriber, and woken by an iceoryx2 event), a Unix domain socket,
//! UDP on loopback, a pipe, and — as the floor — a crossbeam channel between two
//! threads of one process?
//!
//! Method: the sender (pinned to core 0, SCHED_FIFO 80 where permitted) stamps each
//! message with CLOCK_MONOTONIC just before sending, one message every
//! `--interval-us`; the receiver (a child process pinned to core 1) records
//! `now − stamp` on receipt into an hdrhistogram. Blocking receivers run SCHED_FIFO
//! 80; busy-polling receivers run SCHED_OTHER (a SCHED_FIFO thread spinning 100 %
//! is throttled by the kernel for 50 ms every second). UDP has no 64 KiB case
//! (65 507 B is its limit).
//!
//! ```text
//! cargo run --release -p maglev-bench --bin transport -- [--messages 20000] [--interval-us 50] [--json transport.json]
//! ```

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Parser;
use iceoryx2::prelude::*;
use maglev_bench::{header, hist, machine, pct, row, setup_thread, write_json};
use maglev_runtime::{Percentiles, now_ns};
use maglev_types::{ActuatorCommand, PlantTruth, SensorFrame};
use serde_json::{Value, json};

/// One-way IPC latency benchmark.
#[derive(Debug, Parser)]
#[command(about)]
struct Args {
    /// Messages per case.
    #[arg(long, default_value_t = 20_000)]
    messages: u64,
    /// Gap between two messages, µs.
    #[arg(long, default_value_t = 50)]
    interval_us: u64,
    /// Byte-payload sizes.
    #[arg(long, value_delimiter = ',', default_values_t = vec![64usize, 1024, 16384, 65536])]
    sizes: Vec<usize>,
    /// Write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// SCHED_FIFO priority of the sender and the blocking receivers (0: SCHED_OTHER).
    #[arg(long, default_value_t = 0)]
    priority: u8,
    /// Internal: run as the receiving child.
    #[arg(long, hide = true)]
    role: Option<String>,
    /// Internal: transport of the child.
    #[arg(long, hide = true)]
    transport: Option<String>,
    /// Internal: payload of the child (`sensor`, `command`, `truth` or a byte count).
    #[arg(long, hide = true)]
    payload: Option<String>,
    /// Internal: rendezvous name.
    #[arg(long, hide = true)]
    name: Option<String>,
}

/// A receiver that has seen nothing for this long gives up (a message lost before
/// the connection was up must not hang the benchmark), ns.
const IDLE_NS: u64 = 2_000_000_000;

const TRANSPORTS: [&str; 5] = ["iceoryx2-poll", "iceoryx2-event", "uds", "udp", "pipe"];

fn payload_size(p: &str) -> Result<usize> {
    Ok(match p {
        "sensor" => size_of::<SensorFrame>(),
        "command" => size_of::<ActuatorCommand>(),
        "truth" => size_of::<PlantTruth>(),
        n => n.parse().context("payload size")?,
    })
}

fn stamp(buf: &mut [u8]) {
    buf[..8].copy_from_slice(&now_ns().to_le_bytes());
}

fn read_stamp(buf: &[u8]) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&buf[..8]);
    u64::from_le_bytes(b)
}

// ---------------------------------------------------------------- receiver side

/// Takes iceoryx2 samples until `n` arrived or none came for [`IDLE_NS`], recording
/// each one's latency: busy-polling, or blocking on `wait_on` between drains.
/// `next` returns the stamp of the next queued sample.
fn drain(
    n: u64,
    wait_on: Option<&iceoryx2::port::listener::Listener<ipc::Service>>,
    h: &mut maglev_runtime::LatencyHist,
    mut next: impl FnMut() -> Result<Option<u64>>,
) -> Result<()> {
    let mut got = 0;
    let mut last = now_ns();
    while got < n && now_ns() - last < IDLE_NS {
        if let Some(l) = wait_on {
            l.timed_wait(|_| {}, Duration::from_millis(200))?;
        }
        while let Some(stamp) = next()? {
            h.record(now_ns().saturating_sub(stamp));
            got += 1;
            last = now_ns();
        }
    }
    Ok(())
}

fn receiver(a: &Args) -> Result<()> {
    let t = a.transport.clone().unwrap_or_default();
    let p = a.payload.clone().unwrap_or_default();
    let name = a.name.clone().unwrap_or_default();
    let size = payload_size(&p)?;
    let spinning = t == "iceoryx2-poll";
    // RT setup happens right before "ready" (after the transport is set up).
    // Busy-polling receivers stay SCHED_OTHER (a SCHED_FIFO thread spinning 100 % is
    // throttled by the kernel); blocking ones take --priority.
    let rt_prio = if spinning { 0 } else { a.priority };
    let mut rt = String::new();
    let mut h = hist()?;
    let n = a.messages;
    let out = std::io::stdout();
    let mut ready = |extra: &str| -> Result<()> {
        rt = setup_thread("receiver", Some(1), rt_prio);
        let mut o = out.lock();
        writeln!(o, "ready {extra}")?;
        o.flush()?;
        Ok(())
    };
    match t.as_str() {
        "iceoryx2-poll" | "iceoryx2-event" => {
            set_log_level(LogLevel::Error);
            let node = NodeBuilder::new().create::<ipc::Service>()?;
            let ev = node
                .service_builder(&format!("{name}/ev").as_str().try_into()?)
                .event()
                .open_or_create()?;
            let listener = ev.listener_builder().create()?;
            let wait_on = (!spinning).then_some(&listener);
            let svc_name: ServiceName = format!("{name}/data").as_str().try_into()?;
            macro_rules! typed {
                ($ty:ty) => {{
                    let svc = node
                        .service_builder(&svc_name)
                        .publish_subscribe::<$ty>()
                        .subscriber_max_buffer_size(64)
                        .open_or_create()?;
                    let sub = svc.subscriber_builder().buffer_size(64).create()?;
                    ready("")?;
                    drain(n, wait_on, &mut h, || {
                        Ok(sub.receive()?.map(|s| s.payload().publish_time_ns))
                    })?;
                }};
            }
            match p.as_str() {
                "sensor" => typed!(SensorFrame),
                "command" => typed!(ActuatorCommand),
                "truth" => typed!(PlantTruth),
                _ => {
                    let svc = node
                        .service_builder(&svc_name)
                        .publish_subscribe::<[u8]>()
                        .subscriber_max_buffer_size(64)
                        .open_or_create()?;
                    let sub = svc.subscriber_builder().buffer_size(64).create()?;
                    ready("")?;
                    drain(n, wait_on, &mut h, || {
                        Ok(sub.receive()?.map(|s| read_stamp(s.payload())))
                    })?;
                }
            }
        }
        "uds" => {
            let path = std::env::temp_dir().join(format!("{name}.sock"));
            let _ = std::fs::remove_file(&path);
            let l = UnixListener::bind(&path)?;
            ready("")?;
            let (mut s, _) = l.accept()?;
            let mut buf = vec![0u8; size];
            for _ in 0..n {
                s.read_exact(&mut buf)?;
                h.record(now_ns().saturating_sub(read_stamp(&buf)));
            }
            let _ = std::fs::remove_file(&path);
        }
        "udp" => {
            let s = std::net::UdpSocket::bind("127.0.0.1:0")?;
            let port = s.local_addr()?.port();
            ready(&port.to_string())?;
            // UDP may drop datagrams (a full receive buffer): stop after a quiet
            // spell instead of waiting for messages that will never come; the
            // shortfall is reported as lost.
            s.set_read_timeout(Some(Duration::from_nanos(IDLE_NS)))?;
            let mut buf = vec![0u8; size.max(8)];
            for _ in 0..n {
                let k = match s.recv(&mut buf) {
                    Ok(k) => k,
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                        ) =>
                    {
                        break;
                    }
                    Err(e) => return Err(e.into()),
                };
                if k >= 8 {
                    h.record(now_ns().saturating_sub(read_stamp(&buf)));
                }
            }
        }
        "pipe" => {
            ready("")?;
            let mut input = std::io::stdin().lock();
            let mut buf = vec![0u8; size];
            for _ in 0..n {
                input.read_exact(&mut buf)?;
                h.record(now_ns().saturating_sub(read_stamp(&buf)));
            }
        }
        other => bail!("unknown transport {other}"),
    }
    let mut o = out.lock();
    writeln!(o, "{}", json!({"latency": pct(&h.summary()), "rt": rt}))?;
    Ok(())
}

// ------------------------------------------------------------------ sender side

fn wait_for_subscriber(subscribers: impl Fn() -> usize) -> Result<()> {
    let give_up = now_ns() + 5_000_000_000;
    while subscribers() == 0 {
        if now_ns() > give_up {
            bail!("no subscriber connected");
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(10));
    Ok(())
}

/// Sends `n` messages on absolute deadlines `interval_ns` apart. The sender sleeps to
/// 20 µs before each deadline and busy-waits the rest (like the plant), so that it is
/// awake when it stamps: a sender stamping right after a wake-up from idle would
/// charge its own wake-up to the transport.
///
/// Returns the distribution of the time the send call itself took (stamp included),
/// which is part of the one-way latency.
fn paced(n: u64, interval_ns: u64, mut send: impl FnMut() -> Result<()>) -> Result<Percentiles> {
    let wait = maglev_runtime::WaitStrategy {
        kind: maglev_runtime::WaitKind::Hybrid,
        spin_us: 20,
    };
    let mut cost = hist()?;
    let mut next = now_ns() + 1_000_000;
    for _ in 0..n {
        wait.wait_until(next);
        let t0 = now_ns();
        send()?;
        cost.record(now_ns() - t0);
        next += interval_ns;
    }
    Ok(cost.summary())
}

fn run_case(a: &Args, transport: &str, payload: &str) -> Result<Value> {
    let size = payload_size(payload)?;
    let name = format!("maglev-bench-{}-{}", std::process::id(), now_ns());
    let exe = std::env::current_exe()?;
    let pipe = if transport == "pipe" {
        Some(std::io::pipe()?)
    } else {
        None
    };
    let mut cmd = Command::new(exe);
    cmd.args([
        "--role",
        "receiver",
        "--transport",
        transport,
        "--payload",
        payload,
        "--name",
        &name,
    ])
    .args(["--messages", &a.messages.to_string()])
    .stdout(Stdio::piped())
    .stderr(Stdio::null());
    let mut writer = None;
    if let Some((r, w)) = pipe {
        cmd.stdin(r);
        writer = Some(w);
    } else {
        cmd.stdin(Stdio::null());
    }
    let mut child = cmd.spawn()?;
    let stdout = child.stdout.take().context("child stdout")?;
    let mut lines = BufReader::new(stdout).lines();
    let first = lines
        .next()
        .context("receiver died before it was ready")??;
    let port: Option<u16> = first
        .strip_prefix("ready ")
        .and_then(|s| s.trim().parse().ok());
    let interval = a.interval_us * 1000;
    let n = a.messages;
    let send_cost = match transport {
        "iceoryx2-poll" | "iceoryx2-event" => {
            let node = NodeBuilder::new().create::<ipc::Service>()?;
            let ev = node
                .service_builder(&format!("{name}/ev").as_str().try_into()?)
                .event()
                .open_or_create()?;
            let notifier = ev.notifier_builder().create()?;
            let svc_name: ServiceName = format!("{name}/data").as_str().try_into()?;
            let event = transport == "iceoryx2-event";
            macro_rules! typed {
                ($ty:ty) => {{
                    let svc = node
                        .service_builder(&svc_name)
                        .publish_subscribe::<$ty>()
                        .subscriber_max_buffer_size(64)
                        .open_or_create()?;
                    let publisher = svc.publisher_builder().create()?;
                    wait_for_subscriber(|| svc.dynamic_config().number_of_subscribers())?;
                    paced(n, interval, || {
                        let sample = publisher.loan_uninit()?;
                        let mut v = <$ty>::default();
                        v.publish_time_ns = now_ns();
                        sample.write_payload(v).send()?;
                        if event {
                            notifier.notify()?;
                        }
                        Ok(())
                    })?
                }};
            }
            match payload {
                "sensor" => typed!(SensorFrame),
                "command" => typed!(ActuatorCommand),
                "truth" => typed!(PlantTruth),
                _ => {
                    let svc = node
                        .service_builder(&svc_name)
                        .publish_subscribe::<[u8]>()
                        .subscriber_max_buffer_size(64)
                        .open_or_create()?;
                    let publisher = svc
                        .publisher_builder()
                        .initial_max_slice_len(size)
                        .create()?;
                    wait_for_subscriber(|| svc.dynamic_config().number_of_subscribers())?;
                    paced(n, interval, || {
                        let sample = publisher.loan_slice_uninit(size)?;
                        let mut sample = sample.write_from_fn(|_| 0u8);
                        stamp(sample.payload_mut());
                        sample.send()?;
                        if event {
                            notifier.notify()?;
                        }
                        Ok(())
                    })?
                }
            }
        }
        "uds" => {
            let path = std::env::temp_dir().join(format!("{name}.sock"));
            let mut s = UnixStream::connect(&path)?;
            let mut buf = vec![0u8; size];
            paced(n, interval, || {
                stamp(&mut buf);
                s.write_all(&buf)?;
                Ok(())
            })?
        }
        "udp" => {
            let s = std::net::UdpSocket::bind("127.0.0.1:0")?;
            s.connect(("127.0.0.1", port.context("receiver port")?))?;
            let mut buf = vec![0u8; size];
            paced(n, interval, || {
                stamp(&mut buf);
                s.send(&buf)?;
                Ok(())
            })?
        }
        "pipe" => {
            let mut w = writer.context("pipe writer")?;
            let mut buf = vec![0u8; size];
            paced(n, interval, || {
                stamp(&mut buf);
                w.write_all(&buf)?;
                Ok(())
            })?
        }
        other => bail!("unknown transport {other}"),
    };
    let result = lines.next().context("receiver gave no result")??;
    let status = child.wait()?;
    if !status.success() {
        bail!("receiver failed: {status}");
    }
    let v: Value = serde_json::from_str(&result)?;
    let received = v["latency"]["count"].as_u64().unwrap_or(0);
    Ok(
        json!({"transport": transport, "payload": payload, "bytes": size, "latency": v["latency"],
               "sent": n, "lost": n.saturating_sub(received),
               "send_cost": pct(&send_cost), "receiver_rt": v["rt"]}),
    )
}

fn crossbeam_case(a: &Args, size: usize) -> Result<Value> {
    let (tx, rx) = crossbeam::channel::bounded::<Vec<u8>>(64);
    let (back_tx, back_rx) = crossbeam::channel::bounded::<Vec<u8>>(64);
    for _ in 0..64 {
        back_tx.send(vec![0u8; size])?;
    }
    let n = a.messages;
    let prio = a.priority;
    let recv = std::thread::spawn(move || -> Result<Percentiles> {
        setup_thread("crossbeam-receiver", Some(1), prio);
        let mut h = hist()?;
        for _ in 0..n {
            let buf = rx.recv()?;
            h.record(now_ns().saturating_sub(read_stamp(&buf)));
            back_tx.send(buf)?;
        }
        Ok(h.summary())
    });
    let send_cost = paced(n, a.interval_us * 1000, || {
        let mut buf = back_rx.recv()?;
        stamp(&mut buf);
        tx.send(buf)?;
        Ok(())
    })?;
    let p = recv
        .join()
        .map_err(|_| anyhow::anyhow!("receiver thread panicked"))??;
    Ok(
        json!({"transport": "crossbeam (in-process)", "payload": size.to_string(), "bytes": size,
               "latency": pct(&p), "send_cost": pct(&send_cost)}),
    )
}

fn parse_pct(v: &Value) -> Percentiles {
    let g = |k: &str| v[k].as_u64().unwrap_or(0);
    Percentiles {
        count: g("count"),
        p50: g("p50"),
        p90: g("p90"),
        p99: g("p99"),
        p999: g("p999"),
        p9999: g("p9999"),
        max: g("max"),
        min: g("min"),
    }
}

/// The sender's own cost (p50 and p99 of the send call), as two table columns.
fn cost_cols(r: &Value) -> String {
    let c = parse_pct(&r["send_cost"]);
    format!(
        "  {:.2}/{:.2}",
        c.p50 as f64 / 1000.0,
        c.p99 as f64 / 1000.0
    )
}

fn main() -> Result<()> {
    let a = Args::parse();
    if a.role.as_deref() == Some("receiver") {
        return receiver(&a).map_err(|e| anyhow::anyhow!("receiver: {e:?}"));
    }
    set_log_level(LogLevel::Error);
    let rt = setup_thread("sender", Some(0), a.priority);
    let mut payloads: Vec<String> = vec!["sensor".into(), "command".into(), "truth".into()];
    payloads.extend(a.sizes.iter().map(|s| s.to_string()));
    let mut results = Vec::new();
    println!(
        "one-way latency, {} messages per case, one every {} µs; sender {rt}",
        a.messages, a.interval_us
    );
    println!("{}  send p50/p99 µs", header("transport / payload"));
    for p in &payloads {
        let size = payload_size(p)?;
        for t in TRANSPORTS {
            if t == "udp" && size > 65_507 {
                continue;
            }
            let r = run_case(&a, t, p).map_err(|e| anyhow::anyhow!("{t} {p}: {e:?}"))?;
            println!(
                "{}{}",
                row(&format!("{t} / {p} ({size} B)"), &parse_pct(&r["latency"])),
                cost_cols(&r)
            );
            results.push(r);
        }
        let r = crossbeam_case(&a, size)?;
        println!(
            "{}{}",
            row(
                &format!("crossbeam in-process / {size} B"),
                &parse_pct(&r["latency"])
            ),
            cost_cols(&r)
        );
        results.push(r);
    }
    if let Some(path) = &a.json {
        write_json(
            path,
            &json!({"benchmark": "transport", "machine": machine(), "messages": a.messages,
                                  "interval_us": a.interval_us, "sender_rt": rt, "results": results}),
        )?;
    }
    Ok(())
}
