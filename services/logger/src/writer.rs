//! The recording thread: the logger's draining loop never writes to disk (the
//! flight recorder's captures go through one too, `crate::flight`).
//!
//! The loop that drains iceoryx2 hands every sample it records to this thread
//! through bounded queues, preallocated and sized in seconds of traffic (`[logger]
//! buffer_s`, default 30 s: about 90 MB with the default truth decimation), one
//! per stream; the thread serialises the samples into `run.mcap`, flushes a chunk
//! every `flush_ms` and measures the file for the disk budgets. A disk stall then
//! only fills the queues: iceoryx2's own buffers (4 096 samples, 0.4 s at 10 kHz)
//! keep being drained. If a queue fills anyway, its samples are dropped and
//! counted (`StreamLog::overflowed`), and a `recording_overflow` event marks where
//! the loss began and where it ended; the report counts them as lost (published
//! minus recorded).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use anyhow::{Context, Result};
use crossbeam::queue::ArrayQueue;
use maglev_runtime::now_ns;
use maglev_types::{Described, Event, LoopStats, Machine};

use crate::Recorder;

/// One sample for the recording, with its origin and times.
#[derive(Debug, Clone, Copy)]
struct Item<T> {
    v: T,
    /// The stream's index in the recorder's tables (`crate::STREAMS`, then
    /// [`crate::PEER_STREAMS`] + n for the n-th other controller's commands).
    stream: usize,
    from: u128,
    pid: Option<u32>,
    log_time: u64,
    publish_time: u64,
}

/// The queues and what the two threads share (made once with [`Queues::new`]
/// and, for the flight recorder's captures, reused by one capture after another).
pub(crate) struct Shared<M: Machine> {
    sensor: ArrayQueue<Item<M::Sensor>>,
    command: ArrayQueue<Item<M::Command>>,
    /// The commands of the controllers other than `main`.
    peer_command: ArrayQueue<Item<M::Command>>,
    truth: ArrayQueue<Item<M::Truth>>,
    stats: ArrayQueue<Item<LoopStats>>,
    events: ArrayQueue<Item<Event>>,
    stop: AtomicBool,
    /// Messages written so far.
    written: AtomicU64,
    /// The recording's size on disk, bytes (measured every 10 ms).
    bytes: AtomicU64,
    /// The thread ended on an error (the loop then fails with it).
    failed: AtomicBool,
}

/// Queue slots of the recording thread per align stream.
const ALIGN_SLOTS: usize = 64;

/// Queues of a recording thread, allocated (every slot written: resident at
/// once) before any thread uses them.
pub(crate) type Queues<M> = Arc<Shared<M>>;

impl<M: Machine> Shared<M> {
    /// Queues of `caps` samples (sensor, command, truth, statistics and events
    /// each), and of `peers` commands of the controllers other than `main`.
    pub(crate) fn new([s, c, t, o]: [usize; 4], peers: usize) -> Queues<M> {
        Arc::new(Shared::<M> {
            sensor: ArrayQueue::new(s),
            command: ArrayQueue::new(c),
            peer_command: ArrayQueue::new(peers.max(1)),
            truth: ArrayQueue::new(t),
            stats: ArrayQueue::new(o),
            events: ArrayQueue::new(o),
            stop: AtomicBool::new(false),
            written: AtomicU64::new(0),
            bytes: AtomicU64::new(0),
            failed: AtomicBool::new(false),
        })
    }
}

/// The queue sizes for `buffer_s` seconds at `rate_hz`, the truth recorded every
/// `truth_every` ticks.
fn capacities(buffer_s: f64, rate_hz: f64, truth_every: u64) -> [usize; 4] {
    let ticks = (buffer_s * rate_hz).ceil().max(1024.0) as usize;
    let truth = (ticks / truth_every.max(1) as usize).max(1024);
    let other = ((buffer_s * 1000.0) as usize).max(4096);
    [ticks, ticks, truth, other]
}

/// A fault for tests: stall the writer for `for_ms` once `at_ms` after it starts.
#[derive(Debug, Clone, Copy, Default)]
pub struct Stall {
    /// When, ms after the thread starts.
    pub at_ms: u64,
    /// How long, ms.
    pub for_ms: u64,
}

impl std::str::FromStr for Stall {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (a, f) = s
            .split_once(':')
            .ok_or_else(|| format!("{s:?}: AT_MS:FOR_MS expected"))?;
        let n = |v: &str| v.trim().parse::<u64>().map_err(|e| format!("{v:?}: {e}"));
        Ok(Stall {
            at_ms: n(a)?,
            for_ms: n(f)?,
        })
    }
}

/// The draining loop's end of the queues.
pub(crate) struct Sink<M: Machine> {
    shared: Arc<Shared<M>>,
    thread: Option<JoinHandle<Result<Recorder>>>,
    /// Samples dropped on a full queue, per stream (sensor, command, truth,
    /// stats and events), and whether each is in a loss episode.
    pub(crate) dropped: [u64; 4],
    episode: [Option<u64>; 4],
    /// Commands of the controllers other than `main` dropped on a full queue.
    pub(crate) peer_dropped: u64,
}

impl<M: Machine> Sink<M> {
    /// Starts the recording thread on `rec`, with queues for `buffer_s` seconds
    /// at `rate_hz`, the truth every `truth_every` ticks, the commands of `peers`
    /// controllers other than `main`.
    pub(crate) fn start(
        rec: Recorder,
        [buffer_s, rate_hz]: [f64; 2],
        truth_every: u64,
        [peers, aligns]: [usize; 2],
        flush_ms: u64,
        stall: Option<Stall>,
    ) -> Result<Self> {
        let caps = capacities(buffer_s, rate_hz, truth_every);
        // An align stream carries a sample a switch: a few slots each, not a
        // 10 kHz stream's (touched before the loop starts, they would delay it).
        let slots = caps[1].saturating_mul(peers) + ALIGN_SLOTS.saturating_mul(aligns);
        let shared = Shared::new(caps, slots);
        Self::spawn_on(shared, move || Ok(rec), flush_ms, stall, false)
    }

    /// Starts a recording thread that first makes its recorder with `make` (so
    /// that even creating the file happens off the caller's thread), on queues
    /// made before (empty: a finished thread's, given back by
    /// [`Sink::join_keeping`]); `finish`: the thread finishes the file itself
    /// once stopped (a flight recording), so that nobody need wait for it before
    /// the logger's end.
    pub(crate) fn spawn_on(
        shared: Queues<M>,
        make: impl FnOnce() -> Result<Recorder> + Send + 'static,
        flush_ms: u64,
        stall: Option<Stall>,
        finish: bool,
    ) -> Result<Self> {
        shared.stop.store(false, Ordering::Release);
        shared.failed.store(false, Ordering::Release);
        shared.written.store(0, Ordering::Relaxed);
        shared.bytes.store(0, Ordering::Relaxed);
        let sh = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("logger-writer".into())
            .spawn(move || {
                let r = make().and_then(|rec| write_loop(rec, &sh, flush_ms, stall, finish));
                if r.is_err() {
                    sh.failed.store(true, Ordering::Release);
                }
                r
            })
            .context("starting the logger's recording thread")?;
        Ok(Sink {
            shared,
            thread: Some(thread),
            dropped: [0; 4],
            episode: [None; 4],
            peer_dropped: 0,
        })
    }

    /// Messages written so far.
    pub(crate) fn written(&self) -> u64 {
        self.shared.written.load(Ordering::Relaxed)
    }

    /// The recording's size on disk, bytes.
    pub(crate) fn bytes(&self) -> u64 {
        self.shared.bytes.load(Ordering::Relaxed)
    }

    /// Whether the recording thread failed (its error comes with [`Sink::close`]).
    pub(crate) fn failed(&self) -> bool {
        self.shared.failed.load(Ordering::Acquire)
    }

    /// Queues a sensor frame; false if its queue was full (dropped, counted).
    #[inline]
    pub(crate) fn sensor(
        &mut self,
        v: M::Sensor,
        from: u128,
        pid: Option<u32>,
        t: [u64; 2],
    ) -> bool {
        self.push(|s| &s.sensor, 0, item(v, 0, from, pid, t))
    }

    /// Queues a command.
    #[inline]
    pub(crate) fn command(
        &mut self,
        v: M::Command,
        from: u128,
        pid: Option<u32>,
        t: [u64; 2],
    ) -> bool {
        self.push(|s| &s.command, 1, item(v, 1, from, pid, t))
    }

    /// Queues a command of the `n`-th controller other than `main`; false if its
    /// queue was full (dropped, counted in `peer_dropped`).
    #[inline]
    pub(crate) fn peer_command(
        &mut self,
        n: usize,
        v: M::Command,
        from: u128,
        pid: Option<u32>,
        t: [u64; 2],
    ) -> bool {
        let it = item(v, crate::PEER_STREAMS + n, from, pid, t);
        let ok = self.shared.peer_command.push(it).is_ok();
        if !ok {
            self.peer_dropped += 1;
        }
        ok
    }

    /// Queues a truth sample.
    #[inline]
    pub(crate) fn truth(&mut self, v: M::Truth, from: u128, pid: Option<u32>, t: [u64; 2]) -> bool {
        self.push(|s| &s.truth, 2, item(v, 2, from, pid, t))
    }

    /// Queues loop statistics.
    #[inline]
    pub(crate) fn stats(
        &mut self,
        v: LoopStats,
        from: u128,
        pid: Option<u32>,
        t: [u64; 2],
    ) -> bool {
        self.push(|s| &s.stats, 3, item(v, 3, from, pid, t))
    }

    /// Queues an event (counted with the statistics, queue 3).
    #[inline]
    pub(crate) fn event(&mut self, v: Event, from: u128, pid: Option<u32>, t: [u64; 2]) -> bool {
        self.push(|s| &s.events, 3, item(v, 4, from, pid, t))
    }

    /// Queues `it` on the queue `queue` picks, counted as queue `q`.
    #[inline]
    fn push<T>(
        &mut self,
        queue: fn(&Shared<M>) -> &ArrayQueue<Item<T>>,
        q: usize,
        it: Item<T>,
    ) -> bool {
        let ok = queue(&self.shared).push(it).is_ok();
        self.note(q, ok)
    }

    /// Counts a drop on queue `q`, and opens or closes its loss episode.
    #[inline]
    fn note(&mut self, q: usize, ok: bool) -> bool {
        if ok {
            if let Some(from) = self.episode[q].take() {
                self.overflow_event(q, self.dropped[q] - from, 0);
            }
        } else {
            self.dropped[q] += 1;
            if self.episode[q].is_none() {
                self.episode[q] = Some(self.dropped[q] - 1);
                self.overflow_event(q, 0, 1);
            }
        }
        ok
    }

    /// The `recording_overflow` event of queue `q` (its start or its end, with
    /// the samples dropped in it), into the events queue when there is room.
    fn overflow_event(&mut self, q: usize, dropped: u64, start: u64) {
        let now = now_ns();
        let e = Event {
            service: maglev_types::service_id::LOGGER,
            kind: maglev_types::event_kind::RECORDING_OVERFLOW,
            publish_time_ns: now,
            a: [q as u64, dropped, start, self.dropped[q]],
            ..Event::default()
        };
        let _ = self.shared.events.push(item(
            e,
            4,
            crate::OWN_PUBLISHER,
            Some(std::process::id()),
            [0, now],
        ));
    }

    /// Closes any loss episode, lets the thread write what is queued and finish,
    /// and returns the recorder.
    pub(crate) fn close(mut self) -> Result<Recorder> {
        self.release();
        self.join()
    }

    /// Tells the thread to stop once it has written what is queued (closing any
    /// loss episode first); [`Sink::join`] waits for it.
    pub(crate) fn release(&mut self) {
        for q in 0..4 {
            if let Some(from) = self.episode[q].take() {
                self.overflow_event(q, self.dropped[q] - from, 0);
            }
        }
        self.shared.stop.store(true, Ordering::Release);
    }

    /// Whether the thread has ended (a released one then joins at once).
    pub(crate) fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// [`Sink::join`], giving the queues back for another thread (emptied: a
    /// thread that ended on an error may have left items).
    pub(crate) fn join_keeping(mut self) -> (Result<Recorder>, Queues<M>) {
        let shared = Arc::clone(&self.shared);
        let r = self.join_thread();
        while shared.sensor.pop().is_some() {}
        while shared.command.pop().is_some() {}
        while shared.truth.pop().is_some() {}
        while shared.stats.pop().is_some() {}
        while shared.events.pop().is_some() {}
        (r, shared)
    }

    /// Waits for the released thread: its recorder, or its error.
    pub(crate) fn join(mut self) -> Result<Recorder> {
        self.join_thread()
    }

    fn join_thread(&mut self) -> Result<Recorder> {
        let t = self
            .thread
            .take()
            .context("the recording thread is joined once")?;
        t.join()
            .map_err(|_| anyhow::anyhow!("the logger's recording thread panicked"))?
    }
}

fn item<T>(
    v: T,
    stream: usize,
    from: u128,
    pid: Option<u32>,
    [log_time, publish_time]: [u64; 2],
) -> Item<T> {
    Item {
        v,
        stream,
        from,
        pid,
        log_time,
        publish_time,
    }
}

/// Writes at most [`BATCH`] queued items of `q`, each on its stream; returns
/// how many.
fn write_some<T: Described + Copy>(rec: &mut Recorder, q: &ArrayQueue<Item<T>>) -> Result<u64> {
    let mut n = 0;
    while n < BATCH
        && let Some(it) = q.pop()
    {
        rec.write(
            it.stream,
            it.from,
            || it.pid,
            it.log_time,
            it.publish_time,
            &it.v,
        )?;
        n += 1;
    }
    Ok(n)
}

/// Items taken from one queue before the next one's turn: the streams stay
/// interleaved in the file as they came (a backlog written stream by stream
/// would fill chunks with one stream each, and a file cut short would then hold
/// frames but no truth).
const BATCH: u64 = 32;

/// The thread: write what is queued, flush every `flush_ms`, measure the file
/// every 10 ms, until told to stop and everything is written.
fn write_loop<M: Machine>(
    mut rec: Recorder,
    sh: &Shared<M>,
    flush_ms: u64,
    stall: Option<Stall>,
    finish: bool,
) -> Result<Recorder> {
    let start = now_ns();
    let mut stall_at = stall.map(|s| (start + s.at_ms * 1_000_000, s.for_ms));
    let flush_ns = flush_ms.max(10) * 1_000_000;
    let mut next_flush = start + flush_ns;
    let mut next_measure = start;
    loop {
        let stopping = sh.stop.load(Ordering::Acquire);
        let n = write_some(&mut rec, &sh.stats)?
            + write_some(&mut rec, &sh.events)?
            + write_some(&mut rec, &sh.sensor)?
            + write_some(&mut rec, &sh.command)?
            + write_some(&mut rec, &sh.peer_command)?
            + write_some(&mut rec, &sh.truth)?;
        sh.written.store(rec.written, Ordering::Relaxed);
        let now = now_ns();
        if let Some((at, ms)) = stall_at
            && now >= at
        {
            // Fault injection (tests): the disk stalls.
            stall_at = None;
            std::thread::sleep(std::time::Duration::from_millis(ms));
        }
        if now >= next_flush {
            next_flush = now + flush_ns;
            rec.w
                .flush()
                .with_context(|| format!("writing {}", rec.path.display()))?;
        }
        if now >= next_measure {
            next_measure = now + crate::BUDGET_CHECK_NS;
            let bytes = rec.measure()?;
            sh.bytes.store(bytes, Ordering::Relaxed);
        }
        if n == 0 {
            if stopping {
                if finish {
                    rec.w
                        .finish()
                        .with_context(|| format!("finishing {}", rec.path.display()))?;
                }
                return Ok(rec);
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thirty_seconds_of_traffic_fit_the_default_queues() {
        let [s, c, t, o] = capacities(30.0, 10_000.0, 10);
        assert_eq!((s, c, t), (300_000, 300_000, 30_000));
        assert!(o >= 4096);
        assert!(
            "500:2000"
                .parse::<Stall>()
                .is_ok_and(|s| s.at_ms == 500 && s.for_ms == 2000)
        );
        assert!("500".parse::<Stall>().is_err());
    }
}
