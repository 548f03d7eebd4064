//! # maglev-logger: the logging service
//!
//! Subscribes to the five streams of a namespace (sensor, command, truth at 10 kHz;
//! loop statistics and events of every service) and records every sample it
//! receives into one MCAP file, `DIR/run.mcap`: a channel per stream, ROS 2 message
//! definitions and CDR messages generated from the contract's field tables (every
//! bit kept; decodable by Foxglove and the Python `mcap` + `mcap-ros2-support`
//! readers without project code), zstd-compressed chunks with a chunk index in
//! the summary but no per-chunk message indexes, a chunk closed and
//! flushed at least every `flush_ms` (1 s), so a killed logger loses at most that
//! and the file stays readable up to its last complete chunk. Disk budgets
//! (`max_full_rate_mb`, `max_total_mb`) reduce the 10 kHz streams for long runs;
//! the [`flight`] recorder keeps the last seconds of everything at full rate and
//! writes them out around each anomaly.
//!
//! Log time is **simulated time** (`sim_time_ns`, ns since the start of the run; for
//! commands `tick · period`), publish time the host CLOCK_MONOTONIC stamp of the
//! publisher. The logger runs at normal priority and never blocks a publisher: the
//! streams use iceoryx2's safe overflow, so if it falls behind the oldest queued
//! samples are dropped; it detects each drop as a gap in the tick sequence and counts
//! it as lost, per stream.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use maglev_runtime::config::{RtSection, RunSection};
use maglev_runtime::histlog::HistLog;
use maglev_runtime::service::{Cx, Service};
use maglev_runtime::stats::LoggerStats;
pub use maglev_runtime::stats::StreamLog;
use maglev_runtime::validate::{Checker, Validate};
use maglev_runtime::{PeriodicTimer, now_ns};
use maglev_types::{Described, Machine, MachineDesc};
use serde::{Deserialize, Serialize};

pub mod flight;
mod session;
pub mod writer;

/// `[logger]`: what and how the logger records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoggerConfig {
    /// Record every Nth truth sample (1 = all, at the full 10 kHz); 1 to 1 000 000.
    /// Default 10 (1 kHz): sensor frames and commands, all a replay needs, are
    /// recorded at full rate, and the decimated truth keeps a default recording near
    /// 1.5 MB per simulated second. The verdict, maxima and digest never depend on
    /// it (the plant computes them from every tick).
    pub truth_every: u64,
    /// Close the current MCAP chunk and flush it to disk at least this often, ms
    /// (or a string: "1s"); 10 to 60 000. Default 1000.
    #[serde(deserialize_with = "maglev_runtime::config::de_ms")]
    pub flush_ms: u64,
    /// Chunk compression: `zstd`, `lz4` or `none`. Default `zstd`.
    pub compression: String,
    /// Compression level: 0 the codec's default (zstd 3), else zstd 1 (fastest) to
    /// 19 or lz4 1 to 16; 0 to 19. Default 1.
    pub compression_level: u32,
    /// Target uncompressed chunk size, KiB; 16 to 1 048 576. Default 1024.
    pub chunk_kib: u64,
    /// Polling period of the subscribers, µs (or a string: "1ms"); 50 to
    /// 1 000 000. Default 1000.
    #[serde(deserialize_with = "maglev_runtime::config::de_us")]
    pub poll_us: u64,
    /// Recording size up to which sensor frames and commands are recorded at full
    /// rate (every tick), MB (10⁶ bytes); 0 = no limit. Beyond it they and the
    /// truth are recorded every `decimate_every` ticks (event `recording_reduced`
    /// names the last full-rate tick; a replay stops there). Checked once a second.
    /// 0 to 10⁹. Default 0 (`maglev soak` sets it from `--max-disk`).
    pub max_full_rate_mb: u64,
    /// Decimation beyond `max_full_rate_mb`: every Nth tick of the sensor, command
    /// and truth streams is recorded; 1 to 10⁹. Default 1000 (10 Hz at 10 kHz).
    pub decimate_every: u64,
    /// Recording size at which the sensor, command and truth streams stop being
    /// recorded (statistics and events go on), MB; 0 = no limit, else at least
    /// `max_full_rate_mb`. 0 to 10⁹. Default 0.
    pub max_total_mb: u64,
    /// Flight recorder: how much of every stream it keeps at full rate before an
    /// anomaly, and records after it, into `DIR/flight/<tick>-<anomaly>.mcap`, ms
    /// (or a string: "2s"); 0 = off. 0 to 60 000. Default 0 (`maglev soak` sets
    /// 2000). Costs about 600 bytes of memory per tick kept (12 MB for 2 s at
    /// 10 kHz).
    #[serde(deserialize_with = "maglev_runtime::config::de_ms")]
    pub flight_recorder_ms: u64,
    /// Most flight recordings in one run; 1 to 100 000. Default 100.
    pub flight_recorder_max: u64,
    /// How much traffic the queues between the draining loop and the recording
    /// thread hold, s (or a string: "1min"); 0.1 to 3600. Default 30 (about 90 MB,
    /// preallocated: 72 B sensor frames and 104 B commands at 10 kHz, 392 B truth at
    /// 10 kHz / `truth_every`). A disk that stalls for less loses nothing; beyond
    /// it the samples that do not fit are dropped, counted per stream and evented
    /// (`recording_overflow`).
    pub buffer_s: maglev_runtime::config::Seconds,
    /// Split the recording into files of about this size, MB (10⁶ bytes): `run.mcap`,
    /// then `run.0001.mcap`, `run.0002.mcap`, … (see [`part_path`]), each a complete
    /// MCAP file with the run's metadata, checked when measured (every 10 ms), so a
    /// file ends at most a chunk past it. The report, replay and soak read across
    /// the parts. 0 = one file. 0 or 16 to 10⁹. Default 256: the MCAP writer keeps
    /// the open file's index (about 0.8 KiB per MB) until the file ends; a part of
    /// 256 MB holds 0.2 MiB of it, under a soak's resolution (ARCHITECTURE.md).
    pub split_mb: u64,
}

/// The file of part `n` of the recording whose first part is `first`
/// (`DIR/run.mcap`): `n` = 0 is `first` itself, then `run.0001.mcap`, … .
pub fn part_path(first: &Path, n: u32) -> PathBuf {
    if n == 0 {
        return first.to_path_buf();
    }
    let stem = first
        .file_stem()
        .map_or_else(|| "run".into(), |s| s.to_string_lossy().into_owned());
    first.with_file_name(format!("{stem}.{n:04}.mcap"))
}

/// The parts of the recording whose first part is `first`: `first`, then each
/// next part that exists.
pub fn parts(first: &Path) -> Vec<PathBuf> {
    let mut v = vec![first.to_path_buf()];
    for n in 1.. {
        let p = part_path(first, n);
        if !p.exists() {
            break;
        }
        v.push(p);
    }
    v
}

impl Default for LoggerConfig {
    fn default() -> Self {
        LoggerConfig {
            truth_every: 10,
            flush_ms: 1000,
            compression: "zstd".into(),
            compression_level: 1,
            chunk_kib: 1024,
            poll_us: 1000,
            max_full_rate_mb: 0,
            decimate_every: 1000,
            max_total_mb: 0,
            flight_recorder_ms: 0,
            flight_recorder_max: 100,
            buffer_s: maglev_runtime::config::Seconds(30.0),
            split_mb: 256,
        }
    }
}

/// The part of a run config file the logger reads.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(default)]
pub struct LoggerFile {
    /// `[run]`.
    pub run: RunSection,
    /// `[logger]`.
    pub logger: LoggerConfig,
    /// `[rt]`.
    pub rt: RtSection,
    /// `[plant]`: only its control rate is read (command log times).
    pub plant: PlantRate,
    /// `[[controllers]]`: the commands of each are recorded, on its own topic.
    pub controllers: maglev_runtime::controllers::Controllers,
}

/// The plant's control rate, to turn command ticks into simulated time.
#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
#[serde(default)]
pub struct PlantRate {
    /// Hz. Default 10 000.
    pub control_rate_hz: f64,
}

impl Default for PlantRate {
    fn default() -> Self {
        PlantRate {
            control_rate_hz: 10_000.0,
        }
    }
}

impl Validate for LoggerConfig {
    fn validate(&self, c: &mut Checker) {
        c.int("truth_every", self.truth_every, 1, 1_000_000, " samples");
        c.int("flush_ms", self.flush_ms, 10, 60_000, " ms");
        c.require(
            matches!(self.compression.as_str(), "zstd" | "lz4" | "none"),
            "compression",
            format!("{:?}", self.compression),
            "must be \"zstd\", \"lz4\" or \"none\"",
        );
        c.int("chunk_kib", self.chunk_kib, 16, 1_048_576, " KiB");
        c.int(
            "compression_level",
            u64::from(self.compression_level),
            0,
            19,
            "",
        );
        c.int("poll_us", self.poll_us, 50, 1_000_000, " µs");
        c.float("buffer_s", self.buffer_s.0, 0.1, 3600.0, " s");
        c.int(
            "max_full_rate_mb",
            self.max_full_rate_mb,
            0,
            1_000_000_000,
            " MB",
        );
        c.int(
            "decimate_every",
            self.decimate_every,
            1,
            1_000_000_000,
            " ticks",
        );
        c.int("max_total_mb", self.max_total_mb, 0, 1_000_000_000, " MB");
        c.require(
            self.split_mb == 0 || (16..=1_000_000_000).contains(&self.split_mb),
            "split_mb",
            self.split_mb.to_string(),
            "must be 0 (one file) or 16 to 1000000000 MB",
        );
        c.int(
            "flight_recorder_ms",
            self.flight_recorder_ms,
            0,
            60_000,
            " ms",
        );
        c.int(
            "flight_recorder_max",
            self.flight_recorder_max,
            1,
            100_000,
            " files",
        );
        c.require(
            self.max_total_mb == 0 || self.max_total_mb >= self.max_full_rate_mb,
            "max_total_mb",
            self.max_total_mb.to_string(),
            "must be 0 (no limit) or at least max_full_rate_mb",
        );
    }
}

impl Validate for LoggerFile {
    fn validate(&self, c: &mut Checker) {
        c.table("run", |t| self.run.validate(t));
        c.table("logger", |t| self.logger.validate(t));
        c.table("rt", |t| self.rt.validate(t));
        c.table("plant", |t| {
            t.positive("control_rate_hz", self.plant.control_rate_hz, 1e6, " Hz");
        });
    }
}

/// Options of one logger run: the command line of `maglev logger`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct LoggerOptions {
    /// Run config file (TOML with [run], [logger], [rt.logger]); defaults apply
    /// without.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// iceoryx2 namespace (overrides [run] namespace): services maglev/<NS>/….
    #[arg(long, value_name = "NS")]
    pub namespace: Option<String>,
    /// Folder for run.mcap and the histogram logs (created if needed).
    #[arg(long, value_name = "DIR", default_value = ".")]
    pub out: PathBuf,
    /// Write the service's stats as JSON to this file at exit.
    #[arg(long, value_name = "PATH")]
    pub stats: Option<PathBuf>,
    /// The run's launcher (`maglev run` gives its own pid): its events are taken
    /// as the launcher's; recorded in the recording's roster. Unset: no launcher
    /// (an event claiming to be one is foreign).
    #[arg(long, value_name = "PID")]
    pub launcher_pid: Option<u32>,
    /// Fault injection for tests: stall the recording thread once, FOR_MS long,
    /// AT_MS after it starts (a disk that stops). Hidden.
    #[arg(
        long,
        value_name = "AT_MS:FOR_MS",
        hide = true,
        env = "MAGLEV_LOGGER_STALL"
    )]
    pub stall_writer: Option<writer::Stall>,
}

pub mod topics;

pub(crate) struct Recorder {
    /// The file being written.
    pub(crate) path: PathBuf,
    /// The recording's first file (the parts are named after it).
    first: PathBuf,
    /// How to make the next part (`None`: one file).
    split: Option<Split>,
    pub(crate) w: mcap::Writer<BufWriter<File>>,
    machine: &'static MachineDesc,
    /// The schema of each stream (sensor, command, truth, stats, events).
    schemas: [u16; 5],
    /// The channels made so far: one per stream and publisher, searched
    /// linearly (a run has about a dozen publishers).
    channels: Vec<RecChannel>,
    /// The topics of the controllers other than `main`, their stream indexes
    /// from [`PEER_STREAMS`] on.
    peer_topics: Vec<String>,
    pub(crate) buf: Vec<u8>,
    pub(crate) written: u64,
}

/// What a recording split into parts needs to start its next one.
struct Split {
    /// A part is closed once it holds this many bytes.
    bytes: u64,
    /// The part being written (0: the first).
    part: u32,
    /// Bytes of the parts closed so far.
    closed_bytes: u64,
    cfg: LoggerConfig,
    run: RunSection,
    roster: Option<maglev_runtime::origin::Roster>,
    period_ns: u64,
}

/// One MCAP channel: the samples of one publisher on one stream.
struct RecChannel {
    stream: usize,
    publisher: u128,
    id: u16,
    seq: u32,
}

/// The publisher key of what the logger records of its own (its statistics and
/// events, written where they are made).
pub const OWN_PUBLISHER: u128 = 0;

/// The publisher key of the flight recorder's excerpts, which keep no origin
/// (their readers are people; the run's recording is the one checked).
pub(crate) const UNATTRIBUTED: u128 = u128::MAX;

/// The streams in the order of [`Recorder`]'s tables.
const STREAMS: [maglev_types::Stream; 5] = [
    maglev_types::Stream::Sensor,
    maglev_types::Stream::Command,
    maglev_types::Stream::Truth,
    maglev_types::Stream::Stats,
    maglev_types::Stream::Events,
];

/// The recorder's stream index of the first controller other than `main`
/// (its commands; the next one's is one more, …).
pub(crate) const PEER_STREAMS: usize = STREAMS.len();

/// The `maglev-run` metadata key of a tick's simulated time, ns.
pub const PERIOD_KEY: &str = "period_ns";

impl Recorder {
    pub(crate) fn create(
        path: &Path,
        cfg: &LoggerConfig,
        run: &RunSection,
        machine: &'static MachineDesc,
        roster: Option<&maglev_runtime::origin::Roster>,
        period_ns: u64,
    ) -> Result<Self> {
        let compression = match cfg.compression.as_str() {
            "zstd" => Some(mcap::Compression::Zstd),
            "lz4" => Some(mcap::Compression::Lz4),
            "none" => None,
            other => anyhow::bail!("[logger] compression must be zstd, lz4 or none, not {other}"),
        };
        let file = maglev_runtime::files::create(path)?;
        let opts = mcap::WriteOptions::new()
            .compression(compression)
            .compression_level(cfg.compression_level)
            .chunk_size(Some(cfg.chunk_kib.max(16) * 1024))
            // No per-chunk message indexes: their vectors, grown message by
            // message and dropped with each chunk, crept the logger's heap up
            // ~13 KiB/s in realtime (RssAnon, 40 s: +420 KiB with them, flat
            // without). Readers find messages through the chunk indexes and by
            // reading the chunks, as the project's own reader does.
            .emit_message_indexes(false)
            .profile("")
            .library(format!("maglev-logger {}", env!("CARGO_PKG_VERSION")));
        // A flight-recorder capture (no roster) compresses in its own thread:
        // zstd's worker threads (one per physical CPU) hold a job buffer each, tens
        // of MB per capture, a step in the logger's memory at every anomaly. The
        // run's recording keeps them: it writes 10-15 % faster in lockstep with
        // them (14.0-15.3× against 16.7-17.6× real time, 20 s, three rounds).
        let opts = if roster.is_none() {
            opts.compression_threads(0)
        } else {
            opts
        };
        let mut w = opts.create(BufWriter::with_capacity(1 << 20, file))?;
        let mut meta = BTreeMap::new();
        meta.insert("namespace".to_string(), run.namespace.clone());
        meta.insert("mode".to_string(), run.mode.as_str().to_string());
        meta.insert("seed".to_string(), run.seed.to_string());
        meta.insert("ticks".to_string(), run.ticks.to_string());
        meta.insert("machine".to_string(), machine.name.to_string());
        for (k, v) in roster.map(|r| r.to_metadata()).into_iter().flatten() {
            meta.insert(k.to_string(), v);
        }
        meta.insert(
            "log_time".to_string(),
            "simulated time, ns since the start of the run".to_string(),
        );
        // A tick's simulated time: the 10 kHz streams' log time is tick × this.
        meta.insert(PERIOD_KEY.to_string(), period_ns.to_string());
        w.write_metadata(&mcap::records::Metadata {
            name: "maglev-run".into(),
            metadata: meta,
        })?;
        let mut schemas = [0u16; 5];
        for (i, stream) in STREAMS.iter().enumerate() {
            // ROS 2 message definitions and CDR: Foxglove and the Python
            // mcap-ros2-support reader decode them with no project code, bit-exact.
            let desc = stream.payload_for(machine);
            schemas[i] = w.add_schema(
                &maglev_types::cdr::schema_name(desc),
                "ros2msg",
                maglev_types::cdr::ros2msg(desc).as_bytes(),
            )?;
        }
        Ok(Recorder {
            path: path.to_path_buf(),
            first: path.to_path_buf(),
            split: None,
            w,
            machine,
            schemas,
            channels: Vec::with_capacity(32),
            peer_topics: Vec::new(),
            buf: Vec::with_capacity(4096),
            written: 0,
        })
    }

    /// Records the commands of the controllers other than `main`, named
    /// `names` in order, each on its own topic ([`topics::command_of`]), then the
    /// align samples of `all` the controllers ([`topics::align_of`]).
    pub(crate) fn with_peers(mut self, names: &[&str], all: &[&str]) -> Self {
        let commands = names.iter().map(|n| topics::command_of(n));
        let aligns = all.iter().map(|n| topics::align_of(n));
        self.peer_topics = commands.chain(aligns).collect();
        self
    }

    /// Splits the recording into parts of `mb` MB (0: one file).
    pub(crate) fn split_at(
        mut self,
        mb: u64,
        cfg: &LoggerConfig,
        run: &RunSection,
        roster: Option<&maglev_runtime::origin::Roster>,
        period_ns: u64,
    ) -> Self {
        self.split = (mb > 0).then(|| Split {
            bytes: mb.saturating_mul(1_000_000),
            part: 0,
            closed_bytes: 0,
            cfg: cfg.clone(),
            run: run.clone(),
            roster: roster.cloned(),
            period_ns,
        });
        self
    }

    /// The recording's size on disk, bytes, all parts (the current one
    /// measured); at its part's size, the current part is finished and the next
    /// begun.
    pub(crate) fn measure(&mut self) -> Result<u64> {
        let len = std::fs::metadata(&self.path).map_or(0, |m| m.len());
        let Some(sp) = self.split.as_mut() else {
            return Ok(len);
        };
        let total = sp.closed_bytes + len;
        if len < sp.bytes {
            return Ok(total);
        }
        sp.part += 1;
        sp.closed_bytes = total;
        let next = part_path(&self.first, sp.part);
        // The part is finished (its zstd context and worker threads freed) before
        // the next is made: made first, both were alive at once and the logger's
        // resident memory stepped up 16 MB for good at the first part's end (a
        // 27 min lockstep soak, 2 GB parts: 366.3 → 382.5 MiB, flat after).
        self.w
            .finish()
            .with_context(|| format!("finishing {}", self.path.display()))?;
        let mut new = Recorder::create(
            &next,
            &sp.cfg,
            &sp.run,
            self.machine,
            sp.roster.as_ref(),
            sp.period_ns,
        )?;
        new.first = self.first.clone();
        new.split = self.split.take();
        new.peer_topics = std::mem::take(&mut self.peer_topics);
        new.written = self.written;
        *self = new;
        Ok(total)
    }

    /// The channel of `publisher` on stream `stream`, made at its first sample:
    /// its metadata name the publisher and the process that owns it (`pid`, asked
    /// only then), which the report and replay check against the run's roster.
    fn channel(
        &mut self,
        stream: usize,
        publisher: u128,
        pid: impl FnOnce() -> Option<u32>,
    ) -> Result<usize> {
        if let Some(i) = self
            .channels
            .iter()
            .position(|c| c.stream == stream && c.publisher == publisher)
        {
            return Ok(i);
        }
        let (s, topic) = match STREAMS.get(stream) {
            Some(s) => (*s, topics::of(*s)),
            None => {
                let t = self.peer_topics.get(stream - PEER_STREAMS);
                (
                    maglev_types::Stream::Command,
                    t.context("no such stream")?.as_str(),
                )
            }
        };
        let desc = s.payload_for(self.machine);
        let mut meta = BTreeMap::new();
        meta.insert("maglev_type".to_string(), desc.type_name.to_string());
        meta.insert(
            "publisher_id".to_string(),
            match publisher {
                OWN_PUBLISHER => "logger".to_string(),
                UNATTRIBUTED => "unattributed".to_string(),
                p => format!("{p:032x}"),
            },
        );
        meta.insert(
            "publisher_pid".to_string(),
            pid().map_or_else(String::new, |p| p.to_string()),
        );
        let schema = self.schemas[if stream < PEER_STREAMS { stream } else { 1 }];
        let id = self.w.add_channel(schema, topic, "cdr", &meta)?;
        self.channels.push(RecChannel {
            stream,
            publisher,
            id,
            seq: 0,
        });
        Ok(self.channels.len() - 1)
    }

    /// Records `v` of `publisher` on stream `stream` (`pid`: who owns the
    /// publisher, asked at its first sample only).
    #[inline]
    pub(crate) fn write<T: Described>(
        &mut self,
        stream: usize,
        publisher: u128,
        pid: impl FnOnce() -> Option<u32>,
        log_time: u64,
        publish_time: u64,
        v: &T,
    ) -> Result<()> {
        let ch = self.channel(stream, publisher, pid)?;
        self.buf.clear();
        v.write_cdr(&mut self.buf);
        let c = &mut self.channels[ch];
        c.seq = c.seq.wrapping_add(1);
        self.w
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: c.id,
                    sequence: c.seq,
                    log_time,
                    publish_time,
                },
                &self.buf,
            )
            .with_context(|| format!("writing {}", self.path.display()))?;
        self.written += 1;
        Ok(())
    }
}

/// How often the logger compares its recording's size with the disk budgets, ns.
const BUDGET_CHECK_NS: u64 = 10_000_000;

/// How long the logger keeps recording after the plant died, ns (the controller's
/// final statistics and stop event arrive in this window).
const PLANT_GONE_GRACE_NS: u64 = 300_000_000;

/// Runs the logger until SIGINT/SIGTERM (or shortly after the plant's death), then
/// drains, finishes the MCAP and reports.
pub fn run(opts: &LoggerOptions) -> Result<LoggerStats> {
    let kind = maglev_runtime::validate::machine_of(opts.config.as_deref())?;
    maglev_types::with_machine!(kind, M => run_machine::<M>(opts))
}

/// [`run`] for the streams of the machine `M`: the logger knows a machine only
/// through its wire types' field tables.
pub fn run_machine<M: Machine>(opts: &LoggerOptions) -> Result<LoggerStats> {
    let mut file = maglev_runtime::validate::load::<LoggerFile>(opts.config.as_deref())?;
    if let Some(ns) = &opts.namespace {
        file.run.namespace = ns.clone();
    }
    maglev_runtime::files::dir(&opts.out)?;
    maglev_runtime::service::serve(&mut LoggerService::<M> {
        opts,
        file,
        overruns: 0,
        _machine: std::marker::PhantomData,
    })
}

impl<M> LoggerService<'_, M> {
    /// The names of the run's controllers other than `main`, in order.
    fn peer_names(&self) -> Vec<&str> {
        let all = self.file.controllers.iter().map(|c| c.name.as_str());
        all.filter(|n| *n != maglev_types::MAIN_CONTROLLER)
            .collect()
    }
}

/// The logger service of the machine `M`, for the runtime's skeleton.
struct LoggerService<'a, M> {
    opts: &'a LoggerOptions,
    file: LoggerFile,
    /// Polling periods its timer skipped.
    overruns: u64,
    _machine: std::marker::PhantomData<M>,
}

impl<M: Machine> Service<2> for LoggerService<'_, M> {
    type Ports = (session::Streams<M>, writer::Sink<M>);
    type Done = LoggerStats;
    type Figures = maglev_runtime::stats::LoggerFigures;
    type Error = anyhow::Error;
    const NAME: &'static str = "logger";
    const HISTOGRAMS: [&'static str; 2] = ["jitter", "exec"];

    fn hist_dir(&self) -> Option<&Path> {
        Some(&self.opts.out)
    }

    fn stats_path(&self) -> Option<&Path> {
        self.opts.stats.as_deref()
    }

    fn rt(&self) -> (maglev_runtime::RtSpec, bool) {
        (self.file.rt.logger.spec, self.file.run.require_rt)
    }

    /// The plant's streams (waited for), the logger's subscribers, its recording.
    fn open(&mut self, cx: &Cx) -> Result<Self::Ports> {
        let peers = self.peer_names();
        let all: Vec<&str> = self
            .file
            .controllers
            .iter()
            .map(|c| c.name.as_str())
            .collect();
        let streams =
            session::Streams::<M>::open(&cx.node, &self.file.run, (&peers, &all), &cx.term)?;
        let roster = maglev_runtime::origin::Roster {
            plant: streams.plant_pid(&self.file.run, &cx.term),
            logger: Some(std::process::id()),
            launcher: self.opts.launcher_pid,
            ..Default::default()
        };
        let mcap_path = self.opts.out.join("run.mcap");
        let period_ns = (1e9 / self.file.plant.control_rate_hz).round() as u64;
        let cfg = &self.file.logger;
        let rec = Recorder::create(
            &mcap_path,
            cfg,
            &self.file.run,
            &M::DESC,
            Some(&roster),
            period_ns,
        )?
        .split_at(cfg.split_mb, cfg, &self.file.run, Some(&roster), period_ns)
        .with_peers(&peers, &all);
        // The recording thread and its queues (tens of MB, preallocated) here;
        // the subscriptions in `run` (`Session::new`), after the RT set-up.
        let sink = writer::Sink::start(
            rec,
            [cfg.buffer_s.0, self.file.plant.control_rate_hz],
            cfg.truth_every,
            [peers.len(), all.len()],
            cfg.flush_ms,
            self.opts.stall_writer,
        )?;
        Ok((streams, sink))
    }

    fn run(
        &mut self,
        cx: &Cx,
        (streams, sink): Self::Ports,
        hists: [HistLog; 2],
        grant: &maglev_runtime::RtGrant,
    ) -> Result<(LoggerStats, [HistLog; 2])> {
        // Session::new subscribes, last of all.
        let mut s = session::Session::new(&self.file, self.opts, sink, hists, &streams)?;
        s.started(grant)?;
        let poll_ns = self.file.logger.poll_us.max(50) * 1000;
        let mut timer = PeriodicTimer::new(now_ns(), poll_ns, self.file.rt.logger.wait);
        s.record_until_stopped(&cx.term, &mut timer, &streams)?;
        self.overruns = timer.overruns();
        s.finish(self.overruns, &streams)
    }

    fn finish(
        &mut self,
        _cx: &Cx,
        mut stats: LoggerStats,
        grant: maglev_runtime::RtGrant,
        p: &[maglev_runtime::Percentiles],
    ) -> Result<LoggerStats> {
        let at = |i: usize| p.get(i).copied().unwrap_or_default();
        stats.rt = grant;
        stats.period_jitter_ns = at(0);
        stats.exec_ns = at(1);
        Ok(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_are_named_after_the_first_and_listed_while_they_exist() {
        let first = Path::new("/x/run.mcap");
        assert_eq!(part_path(first, 0), first);
        assert_eq!(part_path(first, 3), Path::new("/x/run.0003.mcap"));
        let dir = std::env::temp_dir().join(format!("maglev-parts-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let first = dir.join("run.mcap");
        for n in [0, 1, 2, 4] {
            std::fs::write(part_path(&first, n), b"").unwrap();
        }
        // Part 3 is missing: part 4 is not one of this recording's.
        assert_eq!(parts(&first).len(), 3);
        std::fs::remove_dir_all(&dir).unwrap();
        let mut c = LoggerConfig {
            split_mb: 8,
            ..LoggerConfig::default()
        };
        let mut k = Checker::default();
        c.validate(&mut k);
        let found = k.finish();
        assert!(
            found.iter().any(|v| format!("{v:?}").contains("split_mb")),
            "8 MB is refused: {found:?}"
        );
        c.split_mb = 16;
        let mut k = Checker::default();
        c.validate(&mut k);
        assert!(k.finish().is_empty());
    }

    #[test]
    fn gaps_and_reordering_are_counted() {
        let mut s = StreamLog::default();
        for t in [0, 1, 2, 5, 6, 6, 4, 7] {
            s.see(t);
        }
        assert_eq!(s.received, 8);
        assert_eq!(s.gaps, 2); // 3 and 4 missing when 5 arrived
        assert_eq!(s.out_of_order, 2); // the second 6, and 4
        assert_eq!((s.first, s.last), (Some(0), Some(7)));
    }
}
