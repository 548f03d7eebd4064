//! The live view: a Foxglove WebSocket server (`[bridge.live]`) of the
//! namespace's truth (the rotor's pose), commands (the currents or forces),
//! latency and loop statistics, decimated to `rate_hz` messages per second per
//! channel. Each channel is JSON with a JSON Schema made from the payload's field
//! table (every field's unit and meaning as its description), which Foxglove
//! shows in its Raw Messages and Plot panels without configuration. Open
//! Foxglove, "Open connection", `ws://<listen>`.
//!
//! Channels: `/maglev/truth`, `/maglev/command`, `/maglev/latency` (the command's
//! frame → command publish, µs, from its stamps) and `/maglev/stats` (every loop
//! statistics sample, about 1 Hz per service, not decimated). Log time: this
//! host's wall clock when the bridge forwarded it.
//!
//! The server runs on its own tokio runtime (the SDK's); the bridge's polling
//! thread only encodes the decimated samples and hands them over (one JSON string
//! each: the live view allocates, at `rate_hz`).

use std::sync::Arc;

use anyhow::{Context, Result};
use foxglove::{ChannelBuilder, PartialMetadata, RawChannel, Schema, WebSocketServer};
use maglev_runtime::ipc;
use maglev_types::{CommandWire, LoopStats, Machine, Stamped, Stream};
use serde::{Deserialize, Serialize};

use crate::route::{Counts, Ctx, Factory, Forward, Wire};

/// `[bridge.live]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiveConfig {
    /// Serve the live view. Default false.
    pub enabled: bool,
    /// Where the WebSocket server listens, `host:port`. Default `127.0.0.1:8765`
    /// (Foxglove's default; `0.0.0.0:8765` for other hosts).
    pub listen: String,
    /// Messages per second per channel (truth, command, latency). Range: 1 to
    /// 1000. Default 100.
    pub rate_hz: f64,
    /// A file to write the served address to (`ws://host:port\n`, with the port
    /// the system chose when `listen` ends in `:0`) once the server listens;
    /// relative to the config file's folder. Default none.
    pub url_file: Option<std::path::PathBuf>,
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            enabled: false,
            listen: "127.0.0.1:8765".into(),
            rate_hz: 100.0,
            url_file: None,
        }
    }
}

impl LiveConfig {
    /// The listen address as host and port.
    pub fn host_port(&self) -> Option<(String, u16)> {
        let e = crate::tls::parse_endpoint(&format!("tcp/{}", self.listen)).ok()?;
        Some((e.host, e.port))
    }
}

impl maglev_runtime::validate::Validate for LiveConfig {
    fn validate(&self, c: &mut maglev_runtime::validate::Checker) {
        c.require(
            self.host_port().is_some(),
            "listen",
            format!("{:?}", self.listen),
            "must be host:port (an IPv4 address, [IPv6] or a DNS name, port 0 to 65535), e.g. 127.0.0.1:8765",
        );
        c.require(
            self.rate_hz.is_finite() && (1.0..=1000.0).contains(&self.rate_hz),
            "rate_hz",
            self.rate_hz,
            "1 to 1000 messages per second",
        );
    }
}

fn channel<T: Wire>(topic: &str) -> Result<Arc<RawChannel>> {
    let schema = maglev_runtime::json::json_schema(&T::DESC);
    ChannelBuilder::new(topic)
        .message_encoding("json")
        .schema(Schema::new(
            T::DESC.type_name,
            "jsonschema",
            serde_json::to_vec(&schema)?,
        ))
        .build_raw()
        .map_err(|e| anyhow::anyhow!("foxglove channel {topic}: {e}"))
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// The latency channel's message type.
const LATENCY_SCHEMA: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"maglev::Latency","type":"object","properties":{"tick":{"type":"integer","description":"Control tick the command answers [1]"},"frame_to_command_publish_us":{"type":"number","description":"From the plant publishing the frame to the controller publishing its answer, from the command's stamps [µs]"}}}"#;

/// One decimated stream into one channel.
struct Tap<T: Wire> {
    _svc: Factory<T>,
    sub: ipc::Sub<T>,
    channel: Arc<RawChannel>,
    every_ns: u64,
    next_ns: u64,
    buf: Vec<u8>,
    counts: Counts,
}

impl<T: Wire> Tap<T> {
    fn new(cx: &Ctx<'_>, s: Stream, topic: &str, rate_hz: f64) -> Result<Self> {
        let svc = cx.local::<T>(s)?;
        let sub = ipc::subscriber(&svc, cx.ns, s)?;
        Ok(Tap {
            _svc: svc,
            sub,
            channel: channel::<T>(topic)?,
            every_ns: if rate_hz > 0.0 {
                (1e9 / rate_hz) as u64
            } else {
                0
            },
            next_ns: 0,
            buf: Vec::with_capacity(512),
            counts: Counts::default(),
        })
    }

    /// The newest sample due now (the others counted as decimated).
    fn due(&mut self, now: u64) -> Result<Option<T>> {
        let mut last = None;
        while let Some(v) = ipc::receive(&self.sub)? {
            if last.replace(v).is_some() || now < self.next_ns {
                self.counts.decimated += 1;
            }
        }
        if now < self.next_ns {
            return Ok(None);
        }
        if last.is_some() {
            self.next_ns = now + self.every_ns;
        }
        Ok(last)
    }

    fn send(&mut self, v: &T) {
        self.buf.clear();
        v.write_cdr(&mut self.buf);
        match maglev_runtime::json::cdr_json(&T::DESC, &self.buf) {
            Some(j) => {
                self.channel.log_with_meta(
                    j.to_string().as_bytes(),
                    PartialMetadata::with_log_time(wall_ns()),
                );
                self.counts.forwarded += 1;
            }
            None => self.counts.undecodable += 1,
        }
    }
}

/// The live view of the machine `M`.
pub struct LiveView<M: Machine> {
    server: Option<foxglove::WebSocketServerHandle>,
    truth: Tap<M::Truth>,
    command: Tap<M::Command>,
    stats: Tap<LoopStats>,
    latency: Arc<RawChannel>,
    latency_counts: Counts,
}

impl<M: Machine> LiveView<M> {
    /// Starts the server on `cfg.listen` and subscribes to the local streams.
    pub fn start(cx: &Ctx<'_>, cfg: &LiveConfig) -> Result<Self> {
        let (host, port) = cfg
            .host_port()
            .with_context(|| format!("[bridge.live] listen {:?}", cfg.listen))?;
        let truth = Tap::new(cx, Stream::Truth, "/maglev/truth", cfg.rate_hz)?;
        let command = Tap::new(cx, Stream::Command, "/maglev/command", cfg.rate_hz)?;
        let stats = Tap::new(cx, Stream::Stats, "/maglev/stats", 0.0)?;
        let latency = ChannelBuilder::new("/maglev/latency")
            .message_encoding("json")
            .schema(Schema::new(
                "maglev::Latency",
                "jsonschema",
                LATENCY_SCHEMA.as_bytes().to_vec(),
            ))
            .build_raw()
            .map_err(|e| anyhow::anyhow!("foxglove channel /maglev/latency: {e}"))?;
        let server = WebSocketServer::new()
            .name(format!("maglev-rt {} ({})", M::DESC.name, cx.ns))
            .bind(host.clone(), port)
            .start_blocking()
            .map_err(|e| anyhow::anyhow!("starting the live view on {host}:{port}: {e}"))?;
        let url = format!("ws://{host}:{}", server.port());
        tracing::info!(
            "bridge: live view (Foxglove WebSocket) on {url}, {} Hz per channel",
            cfg.rate_hz
        );
        if let Some(f) = &cfg.url_file {
            maglev_runtime::files::write(f, format!("{url}\n"))?;
        }
        Ok(LiveView {
            server: Some(server),
            truth,
            command,
            stats,
            latency,
            latency_counts: Counts::default(),
        })
    }
}

impl<M: Machine> Forward for LiveView<M> {
    fn poll(&mut self, now: u64) -> Result<u64> {
        let mut n = 0;
        if let Some(t) = self.truth.due(now)? {
            self.truth.send(&t);
            n += 1;
        }
        if let Some(c) = self.command.due(now)? {
            self.command.send(&c);
            let us = c
                .publish_time_ns()
                .saturating_sub(c.frame_publish_time_ns()) as f64
                / 1e3;
            let msg = format!(
                "{{\"tick\":{},\"frame_to_command_publish_us\":{us}}}",
                c.tick()
            );
            self.latency
                .log_with_meta(msg.as_bytes(), PartialMetadata::with_log_time(wall_ns()));
            self.latency_counts.forwarded += 1;
            n += 1;
        }
        while let Some(s) = ipc::receive(&self.stats.sub)? {
            self.stats.send(&s);
            n += 1;
        }
        Ok(n)
    }

    fn report(&self) -> Vec<(String, Counts)> {
        vec![
            ("truth → live view".into(), self.truth.counts),
            ("command → live view".into(), self.command.counts),
            ("latency → live view".into(), self.latency_counts),
            ("stats → live view".into(), self.stats.counts),
        ]
    }
}

impl<M: Machine> Drop for LiveView<M> {
    fn drop(&mut self) {
        if let Some(s) = self.server.take() {
            let _ = s.stop();
        }
    }
}
