//! # maglev-logger: the logging service
//!
//! Subscribes to the sensor, command and truth streams of a namespace and records
//! every sample it receives as raw little-endian records (`maglev_types::le`) in
//! `DIR/{sensor,command,truth}.bin`. It runs at normal priority and never blocks a
//! publisher: the streams use iceoryx2's safe overflow, so if the logger falls behind
//! the oldest queued samples are dropped, and the logger detects each drop as a gap
//! in the tick sequence and counts it as lost, per stream. (Issue 4 replaces the raw
//! files with MCAP.)

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use maglev_runtime::config::{RtSection, RunSection};
use maglev_runtime::{PeriodicTimer, ServiceStats, Termination, ipc, now_ns, rt};
use maglev_types::{ActuatorCommand, PlantTruth, SensorFrame, Stream, le};
use serde::Deserialize;
use serde_json::json;

/// The part of a run config file the logger reads.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
pub struct LoggerFile {
    /// `[run]`.
    pub run: RunSection,
    /// `[rt]`.
    pub rt: RtSection,
}

/// Options of one logger run.
#[derive(Debug, Clone, Default)]
pub struct LoggerOptions {
    /// Run config file.
    pub config: Option<PathBuf>,
    /// Overrides `[run] namespace`.
    pub namespace: Option<String>,
    /// Folder for the recordings (created if needed).
    pub out: PathBuf,
    /// Where to write the stats JSON at exit.
    pub stats: Option<PathBuf>,
    /// Polling period, µs (default 1000).
    pub poll_us: u64,
}

/// Per-stream bookkeeping: counts, and gaps in the tick sequence.
#[derive(Debug, Clone, Default)]
pub struct StreamLog {
    /// Samples received.
    pub received: u64,
    /// Ticks missing between consecutive received samples.
    pub gaps: u64,
    /// Samples whose tick did not increase (duplicates, reordering).
    pub out_of_order: u64,
    /// First tick seen.
    pub first: Option<u64>,
    /// Last tick seen.
    pub last: Option<u64>,
}

impl StreamLog {
    /// Accounts for a sample of tick `t`.
    #[inline]
    pub fn see(&mut self, t: u64) {
        self.received += 1;
        match self.last {
            Some(l) if t > l => self.gaps += t - l - 1,
            Some(_) => self.out_of_order += 1,
            None => self.first = Some(t),
        }
        if self.last.is_none_or(|l| t > l) {
            self.last = Some(t);
        }
    }

    fn json(&self) -> serde_json::Value {
        json!({"received": self.received, "gaps": self.gaps, "out_of_order": self.out_of_order,
               "first_tick": self.first, "last_tick": self.last})
    }
}

fn open(dir: &Path, name: &str) -> Result<BufWriter<File>> {
    let p = dir.join(name);
    let f = File::create(&p).with_context(|| format!("creating {}", p.display()))?;
    Ok(BufWriter::with_capacity(1 << 20, f))
}

/// Runs the logger until SIGINT/SIGTERM, then drains, flushes and reports.
pub fn run(opts: &LoggerOptions) -> Result<ServiceStats> {
    let mut file: LoggerFile = match &opts.config {
        None => LoggerFile::default(),
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("parsing {}", p.display()))?
        }
    };
    if let Some(ns) = &opts.namespace {
        file.run.namespace = ns.clone();
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let term = Termination::install().context("installing signal handlers")?;
    ipc::quiet_iceoryx();
    let node = ipc::node("maglev-logger")?;
    let ns = file.run.namespace.as_str();
    let s_svc = ipc::open_stream::<SensorFrame>(&node, ns, Stream::Sensor)?;
    let c_svc = ipc::open_stream::<ActuatorCommand>(&node, ns, Stream::Command)?;
    let t_svc = ipc::open_stream::<PlantTruth>(&node, ns, Stream::Truth)?;
    // Sensor last: the plant starts its clock once the sensor stream has its
    // subscribers, so by then the other two subscriptions exist and nothing is missed.
    let t_sub = ipc::subscriber(&t_svc, ns, Stream::Truth)?;
    let c_sub = ipc::subscriber(&c_svc, ns, Stream::Command)?;
    let s_sub = ipc::subscriber(&s_svc, ns, Stream::Sensor)?;
    let mut s_out = open(&opts.out, "sensor.bin")?;
    let mut c_out = open(&opts.out, "command.bin")?;
    let mut t_out = open(&opts.out, "truth.bin")?;
    let grant = rt::apply("logger", &file.rt.logger.spec, file.run.require_rt)?;
    let (mut sl, mut cl, mut tl) = (
        StreamLog::default(),
        StreamLog::default(),
        StreamLog::default(),
    );
    let poll_ns = opts.poll_us.max(50) * 1000;
    let mut timer = PeriodicTimer::new(now_ns(), poll_ns, file.rt.logger.wait);
    let mut passes = 0u64;
    let mut max_batch = 0u64;
    let mut jitter = maglev_runtime::LatencyHist::new()?;
    let mut exec = maglev_runtime::LatencyHist::new()?;
    let mut drain = |sl: &mut StreamLog, cl: &mut StreamLog, tl: &mut StreamLog| -> Result<u64> {
        let mut n = 0;
        while let Some(f) = ipc::receive(&s_sub)? {
            sl.see(f.tick);
            s_out.write_all(&le::sensor(&f))?;
            n += 1;
        }
        while let Some(c) = ipc::receive(&c_sub)? {
            cl.see(c.tick);
            c_out.write_all(&le::command(&c))?;
            n += 1;
        }
        while let Some(t) = ipc::receive(&t_sub)? {
            tl.see(t.tick);
            t_out.write_all(&le::truth(&t))?;
            n += 1;
        }
        Ok(n)
    };
    while !term.requested() {
        let wake = timer.wait();
        jitter.record(wake.jitter_ns());
        let n = drain(&mut sl, &mut cl, &mut tl)?;
        exec.record(now_ns() - wake.actual_ns);
        max_batch = max_batch.max(n);
        passes += 1;
    }
    drain(&mut sl, &mut cl, &mut tl)?;

    for (w, name) in [
        (&mut s_out, "sensor"),
        (&mut c_out, "command"),
        (&mut t_out, "truth"),
    ] {
        w.flush().with_context(|| format!("flushing {name}.bin"))?;
    }
    let mut extra = serde_json::Map::new();
    extra.insert(
        "streams".into(),
        json!({"sensor": sl.json(), "command": cl.json(), "truth": tl.json()}),
    );
    extra.insert("max_samples_per_pass".into(), json!(max_batch));
    extra.insert("out".into(), json!(opts.out.display().to_string()));
    let stats = ServiceStats {
        service: "logger".into(),
        pid: std::process::id(),
        rt: grant,
        ticks: passes,
        deadline_misses: 0,
        overruns: timer.overruns(),
        period_jitter_ns: jitter.summary(),
        exec_ns: exec.summary(),
        extra,
    };
    if let Some(p) = &opts.stats {
        stats
            .write(p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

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
