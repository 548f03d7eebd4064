//! HdrHistogram interval logs written off the hot path.
//!
//! The loop owns one [`HistLog`] per measured quantity. Recording is two
//! `saturating_record`s into preallocated histograms (interval and total); about once
//! a second [`HistLog::rotate`] swaps the interval histogram with a spare from a
//! pool and hands the full one to a writer thread through a lock-free bounded queue
//! (`crossbeam::queue::ArrayQueue`; no allocation, no lock, no syscall, no I/O in the
//! loop; if the writer is behind and no spare is ready, the interval simply grows).
//! The writer thread polls the queue every [`WRITER_POLL`] and appends each interval to
//! `<dir>/<service>-<name>.hlog` (the standard HdrHistogram interval log, V2 deflate
//! encoding, readable by HdrHistogram's tools) and returns the reset histogram to the
//! pool. At the end [`HistLogs::finish`] writes the last intervals and the whole-run
//! percentile distribution `<dir>/<service>-<name>.hgrm`.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime};

use crossbeam::queue::ArrayQueue;
use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::serialization::interval_log::IntervalLogWriterBuilder;

use crate::hist::{MAX_TRACKABLE_NS, Percentiles};

/// Spare histograms per log (the pool the loop swaps with).
const SPARES: usize = 4;

/// How often the writer thread looks for finished intervals. The loop never wakes
/// it (a wake-up would be a syscall and, in a channel, a lock shared with a
/// normal-priority thread).
pub const WRITER_POLL: Duration = Duration::from_millis(20);

/// What the loop side and the writer thread share.
struct Shared {
    /// Finished intervals, loop → writer.
    full: ArrayQueue<Interval>,
    /// Reset histograms, writer → loop, one pool per log.
    spares: Vec<ArrayQueue<Histogram<u64>>>,
    /// Set by [`HistLogs::finish`] after its last push: the writer drains and ends.
    done: AtomicBool,
}

/// Errors of the histogram logs.
#[derive(Debug, thiserror::Error)]
pub enum HistLogError {
    /// Creating a histogram failed.
    #[error("histogram: {0}")]
    Create(#[from] hdrhistogram::CreationError),
    /// File I/O failed.
    #[error("writing {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A log file could not be created (a symbolic link is refused).
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    /// The writer thread failed.
    #[error("histogram writer: {0}")]
    Writer(String),
}

struct Interval {
    log: usize,
    hist: Histogram<u64>,
    start_ns: u64,
    end_ns: u64,
}

/// One measured quantity, owned by the loop.
pub struct HistLog {
    index: usize,
    interval: Histogram<u64>,
    total: Histogram<u64>,
    interval_start_ns: u64,
    interval_max: u64,
    shared: Arc<Shared>,
}

impl std::fmt::Debug for HistLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HistLog")
            .field("index", &self.index)
            .finish_non_exhaustive()
    }
}

fn new_hist() -> Result<Histogram<u64>, hdrhistogram::CreationError> {
    Histogram::new_with_bounds(1, MAX_TRACKABLE_NS, 3)
}

impl HistLog {
    /// Records a value, ns (saturating). Allocation-free.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let v = ns.max(1);
        self.interval.saturating_record(v);
        self.total.saturating_record(v);
        self.interval_max = self.interval_max.max(ns);
    }

    /// Largest value since the last rotation, ns.
    pub fn interval_max(&self) -> u64 {
        self.interval_max
    }

    /// The `q` quantile (0..1) of the values since the last rotation, ns (0 when
    /// none). Walks the preallocated buckets: no allocation, a few µs; for the
    /// once-a-second statistics, not for every tick.
    pub fn interval_quantile(&self, q: f64) -> u64 {
        if self.interval.is_empty() {
            0
        } else {
            self.interval.value_at_quantile(q)
        }
    }

    /// Writes this interval's jitter figures (max, p99, p99.9) into `s`.
    pub fn fill_jitter(&self, s: &mut maglev_types::LoopStats) {
        s.interval_max_jitter_ns = self.interval_max;
        s.interval_p99_jitter_ns = self.interval_quantile(0.99);
        s.interval_p999_jitter_ns = self.interval_quantile(0.999);
    }

    /// Writes this interval's execution-time figures (max, p99) into `s`.
    pub fn fill_exec(&self, s: &mut maglev_types::LoopStats) {
        s.interval_max_exec_ns = self.interval_max;
        s.interval_p99_exec_ns = self.interval_quantile(0.99);
    }

    /// Starts a new interval at `now_ns` and hands the finished one to the writer, if
    /// a spare histogram is available (else the current interval continues).
    /// Allocation-free.
    #[inline]
    pub fn rotate(&mut self, now_ns: u64) {
        if let Some(mut spare) = self.shared.spares[self.index].pop() {
            std::mem::swap(&mut spare, &mut self.interval);
            let full = Interval {
                log: self.index,
                hist: spare,
                start_ns: self.interval_start_ns,
                end_ns: now_ns,
            };
            // The queue holds as many slots as there are histograms: never full.
            let _ = self.shared.full.push(full);
            self.interval_start_ns = now_ns;
            self.interval_max = 0;
        }
    }

    /// Percentiles of everything recorded so far.
    pub fn summary(&self) -> Percentiles {
        percentiles(&self.total)
    }
}

/// Percentiles of a histogram.
pub fn percentiles(h: &Histogram<u64>) -> Percentiles {
    if h.is_empty() {
        return Percentiles::default();
    }
    let q = |p: f64| h.value_at_quantile(p);
    Percentiles {
        count: h.len(),
        p50: q(0.5),
        p90: q(0.9),
        p99: q(0.99),
        p999: q(0.999),
        p9999: q(0.9999),
        max: h.max(),
        min: h.min(),
    }
}

/// The writer side of a service's logs.
pub struct HistLogs {
    names: Vec<String>,
    dir: Option<PathBuf>,
    service: String,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<Result<(), HistLogError>>>,
}

impl std::fmt::Debug for HistLogs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HistLogs")
            .field("names", &self.names)
            .finish_non_exhaustive()
    }
}

impl HistLogs {
    /// [`HistLogs::start`] for a fixed set of `N` histograms, returned as an array
    /// in the order of `names`.
    pub fn start_set<const N: usize>(
        service: &str,
        names: [&str; N],
        dir: Option<&Path>,
        start_ns: u64,
    ) -> Result<(Self, [HistLog; N]), HistLogError> {
        let (logs, hists) = Self::start(service, &names, dir, start_ns)?;
        match <[HistLog; N]>::try_from(hists) {
            Ok(set) => Ok((logs, set)),
            Err(v) => Err(HistLogError::Writer(format!(
                "{} histograms made for a set of {N}",
                v.len()
            ))),
        }
    }

    /// Creates logs `names` of `service`, writing into `dir` (`None`: keep nothing,
    /// only the in-memory totals). Starts the writer thread: call this *before*
    /// raising the calling thread to SCHED_FIFO, so the writer stays SCHED_OTHER.
    pub fn start(
        service: &str,
        names: &[&str],
        dir: Option<&Path>,
        start_ns: u64,
    ) -> Result<(Self, Vec<HistLog>), HistLogError> {
        // A service without histograms (the bridge) gets no writer thread.
        let slots = (names.len() * (SPARES + 1)).max(1);
        let mut spares = Vec::with_capacity(names.len());
        for _ in names {
            let pool = ArrayQueue::new(SPARES + 1);
            for _ in 0..SPARES {
                let _ = pool.push(new_hist()?);
            }
            spares.push(pool);
        }
        let shared = Arc::new(Shared {
            full: ArrayQueue::new(slots),
            spares,
            done: AtomicBool::new(false),
        });
        let mut logs = Vec::with_capacity(names.len());
        for (index, _) in names.iter().enumerate() {
            logs.push(HistLog {
                index,
                interval: new_hist()?,
                total: new_hist()?,
                interval_start_ns: start_ns,
                interval_max: 0,
                shared: Arc::clone(&shared),
            });
        }
        let paths: Option<Vec<PathBuf>> = dir.map(|d| {
            names
                .iter()
                .map(|n| d.join(format!("{service}-{n}.hlog")))
                .collect()
        });
        let svc = service.to_string();
        let for_writer = Arc::clone(&shared);
        let thread = if names.is_empty() {
            None
        } else {
            let t = std::thread::Builder::new()
                .name(format!("{service}-hlog"))
                .spawn(move || writer_thread(&svc, paths, start_ns, &for_writer))
                .map_err(|e| HistLogError::Writer(e.to_string()))?;
            Some(t)
        };
        Ok((
            HistLogs {
                names: names.iter().map(|s| s.to_string()).collect(),
                dir: dir.map(Path::to_path_buf),
                service: service.to_string(),
                shared,
                thread,
            },
            logs,
        ))
    }

    /// Sends the last intervals, stops the writer, and writes a `.hgrm` percentile
    /// distribution per log. Returns the whole-run percentiles, in `names` order.
    pub fn finish(
        mut self,
        logs: Vec<HistLog>,
        end_ns: u64,
    ) -> Result<Vec<Percentiles>, HistLogError> {
        let mut out = Vec::with_capacity(logs.len());
        let mut totals = Vec::with_capacity(logs.len());
        for log in logs {
            out.push(log.summary());
            let HistLog {
                index,
                interval,
                total,
                interval_start_ns,
                ..
            } = log;
            let mut last = Interval {
                log: index,
                hist: interval,
                start_ns: interval_start_ns,
                end_ns,
            };
            // Off the hot path: wait for the writer to make room if it must.
            while let Err(back) = self.shared.full.push(last) {
                last = back;
                std::thread::sleep(WRITER_POLL);
            }
            totals.push(total);
        }
        self.shared.done.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.join()
                .map_err(|_| HistLogError::Writer("writer thread panicked".into()))??;
        }
        if let Some(dir) = &self.dir {
            for (name, total) in self.names.iter().zip(&totals) {
                let path = dir.join(format!("{}-{name}.hgrm", self.service));
                write_hgrm(&path, total).map_err(|source| HistLogError::Io {
                    path: path.clone(),
                    source,
                })?;
            }
        }
        Ok(out)
    }
}

fn writer_thread(
    service: &str,
    paths: Option<Vec<PathBuf>>,
    start_ns: u64,
    shared: &Shared,
) -> Result<(), HistLogError> {
    // Every finished interval, in order, until `finish` says it pushed the last one.
    let next = || loop {
        if let Some(iv) = shared.full.pop() {
            return Some(iv);
        }
        if shared.done.load(Ordering::Acquire) {
            // `done` is stored after the last push: one more look sees it.
            return shared.full.pop();
        }
        std::thread::sleep(WRITER_POLL);
    };
    let give_back = |mut h: Histogram<u64>, log: usize| {
        h.reset();
        if let Some(pool) = shared.spares.get(log) {
            let _ = pool.push(h);
        }
    };
    let io = |path: &Path| {
        let p = path.to_path_buf();
        move |source| HistLogError::Io { path: p, source }
    };
    let Some(paths) = paths else {
        while let Some(iv) = next() {
            give_back(iv.hist, iv.log);
        }
        return Ok(());
    };
    let mut files = Vec::with_capacity(paths.len());
    for p in &paths {
        files.push(BufWriter::new(crate::files::create(p)?));
    }
    let mut serializers: Vec<V2DeflateSerializer> =
        paths.iter().map(|_| V2DeflateSerializer::new()).collect();
    grow_to_the_largest_interval(&mut serializers)?;
    let now = SystemTime::now();
    let mut writers = Vec::with_capacity(paths.len());
    for (f, s) in files.iter_mut().zip(serializers.iter_mut()) {
        let w = IntervalLogWriterBuilder::new()
            .add_comment(&format!(
                "maglev-rt {service}: values in ns; one interval per ~1 s"
            ))
            .with_start_time(now)
            .with_base_time(now)
            .begin_log_with(f, s)
            .map_err(|e| HistLogError::Writer(e.to_string()))?;
        writers.push(w);
    }
    while let Some(iv) = next() {
        let start = Duration::from_nanos(iv.start_ns.saturating_sub(start_ns));
        let len = Duration::from_nanos(iv.end_ns.saturating_sub(iv.start_ns));
        if !iv.hist.is_empty()
            && let Some(w) = writers.get_mut(iv.log)
        {
            w.write_histogram(&iv.hist, start, len, None)
                .map_err(|e| HistLogError::Writer(e.to_string()))?;
        }
        give_back(iv.hist, iv.log);
    }
    drop(writers);
    for (f, p) in files.iter_mut().zip(&paths) {
        f.flush().map_err(io(p))?;
    }
    Ok(())
}

/// Serialises, with each of `serializers`, an interval larger than any the loop
/// can hand over (a count in every bucket up to [`MAX_TRACKABLE_NS`], each count
/// an incompressible 40-bit number), so that their buffers reach their largest
/// size now. A serializer sizes its buffers by the interval's largest value, and
/// keeps them: without this its memory steps up the first time an interval holds
/// a larger value than before (a stall of seconds), a step of up to 0.5 MiB per
/// log that a soak's resource verdict would see as growth.
fn grow_to_the_largest_interval(
    serializers: &mut [V2DeflateSerializer],
) -> Result<(), HistLogError> {
    use hdrhistogram::serialization::Serializer as _;
    let mut h = Histogram::<u64>::new_with_bounds(1, MAX_TRACKABLE_NS, 3)?;
    let (mut v, mut x) = (1u64, 0x9E37_79B9_7F4A_7C15u64);
    while v <= MAX_TRACKABLE_NS {
        x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        h.saturating_record_n(v, (x >> 24) | (1 << 39));
        v = h.next_non_equivalent(v);
    }
    for s in serializers {
        s.serialize(&h, &mut std::io::sink())
            .map_err(|e| HistLogError::Writer(e.to_string()))?;
    }
    Ok(())
}

/// Writes the whole-run percentile distribution in HdrHistogram's `.hgrm` text format
/// (as `outputPercentileDistribution` prints it, 5 ticks per half distance), values
/// in microseconds.
pub fn write_hgrm(path: &Path, h: &Histogram<u64>) -> std::io::Result<()> {
    let mut out = BufWriter::new(crate::files::create(path).map_err(std::io::Error::other)?);
    let scale = 1000.0;
    writeln!(
        out,
        "{:>12} {:>14} {:>10} {:>14}\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    )?;
    if !h.is_empty() {
        let mut cumulative = 0u64;
        for v in h.iter_quantiles(5) {
            cumulative += v.count_since_last_iteration();
            let q = v.quantile_iterated_to();
            let inv = if q < 1.0 {
                1.0 / (1.0 - q)
            } else {
                f64::INFINITY
            };
            if inv.is_finite() {
                writeln!(
                    out,
                    "{:>12.3} {:>2.12} {:>10} {:>14.2}",
                    v.value_iterated_to() as f64 / scale,
                    q,
                    cumulative,
                    inv
                )?;
            } else {
                writeln!(
                    out,
                    "{:>12.3} {:>2.12} {:>10}",
                    v.value_iterated_to() as f64 / scale,
                    q,
                    cumulative
                )?;
            }
        }
    }
    writeln!(
        out,
        "#[Mean    = {:>12.3}, StdDeviation   = {:>12.3}]",
        h.mean() / scale,
        h.stdev() / scale
    )?;
    writeln!(
        out,
        "#[Max     = {:>12.3}, Total count    = {:>12}]",
        h.max() as f64 / scale,
        h.len()
    )?;
    writeln!(
        out,
        "#[Buckets = {:>12}, SubBuckets     = {:>12}]",
        h.buckets(),
        h.distinct_values()
    )?;
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_reach_the_log_and_totals_are_kept() {
        let dir = std::env::temp_dir().join(format!("histlog-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (logs, mut l) = HistLogs::start("svc", &["a", "b"], Some(&dir), 0).unwrap();
        for k in 1..=3000u64 {
            l[0].record(k * 1000);
            l[1].record(7);
            if k % 1000 == 0 {
                for x in l.iter_mut() {
                    x.rotate(k * 1_000_000);
                }
            }
        }
        let p = logs.finish(l, 3_000_000_000).unwrap();
        assert_eq!(p[0].count, 3000);
        assert_eq!(p[1].max, 7);
        let text = std::fs::read_to_string(dir.join("svc-a.hlog")).unwrap();
        let intervals = text
            .lines()
            .filter(|l| !l.starts_with('#') && l.contains("HISTF"))
            .count();
        assert_eq!(intervals, 3, "{text}");
        let iter =
            hdrhistogram::serialization::interval_log::IntervalLogIterator::new(text.as_bytes());
        let mut total = 0;
        for item in iter {
            if let Ok(hdrhistogram::serialization::interval_log::LogEntry::Interval(h)) = item {
                let mut d = hdrhistogram::serialization::Deserializer::new();
                use base64::Engine as _;
                let raw = base64::engine::general_purpose::STANDARD
                    .decode(h.encoded_histogram())
                    .unwrap();
                let hist: Histogram<u64> = d.deserialize(&mut raw.as_slice()).unwrap();
                total += hist.len();
            }
        }
        assert_eq!(total, 3000);
        let hgrm = std::fs::read_to_string(dir.join("svc-a.hgrm")).unwrap();
        assert!(hgrm.contains("Total count    =         3000"), "{hgrm}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
