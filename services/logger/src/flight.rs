//! The flight recorder: the last `[logger] flight_recorder_ms` of every stream at
//! full rate, kept in preallocated rings, written out to `DIR/flight/` around each
//! anomaly (that much before it, that much after), whatever the main recording's
//! disk budget left of the full rate.
//!
//! Anomalies are plant events: five deadline misses in a row (`deadline_miss` with
//! `a[0] = 5`), the safe state (after tick 0, where every run starts in it), a
//! touchdown, a non-finite state, a command rejected or invalid, the controller lost.
//! An anomaly during a capture extends it, up to four windows in all; at most
//! `flight_recorder_max` files are written (the rest are counted). Measured: about
//! 480 bytes per tick (zstd), so 20-40 MB per file with a 2 s window at 10 kHz.
//!
//! The logger's draining loop only copies into the rings and, during a capture,
//! into the capture's queues: each capture's file is created, written and
//! finished by a recording thread of its own (`crate::writer`), whose queues hold
//! five windows (a capture is at most four). One set of queues is made with the
//! rings, when the logger starts, and reused by one capture after another, so
//! that an anomaly costs no allocation and the logger's memory does not step up
//! at the first one; only a capture starting while an earlier one's file is still
//! being finished makes another set (freed when it is done).

use std::path::PathBuf;

use anyhow::Result;
use maglev_runtime::config::RunSection;
pub use maglev_runtime::stats::{FlightFile, FlightReport};
use maglev_types::{Event, Machine, Stamped, event_kind, service_id};

use crate::writer::{Queues, Shared, Sink};
use crate::{LoggerConfig, Recorder, UNATTRIBUTED};

/// The last `cap` values; all memory allocated in [`Ring::new`].
struct Ring<T: Copy + Default> {
    buf: Vec<T>,
    next: usize,
    full: bool,
}

impl<T: Copy + Default> Ring<T> {
    fn new(cap: usize) -> Self {
        Ring {
            buf: vec![T::default(); cap.max(1)],
            next: 0,
            full: false,
        }
    }

    #[inline]
    fn push(&mut self, v: T) {
        self.buf[self.next] = v;
        self.next += 1;
        if self.next == self.buf.len() {
            self.next = 0;
            self.full = true;
        }
    }

    /// Oldest first.
    fn iter(&self) -> impl Iterator<Item = &T> {
        let (newer, older) = self.buf.split_at(self.next);
        let older: &[T] = if self.full { older } else { &[] };
        older.iter().chain(newer.iter())
    }
}

/// The flight recorder of a logger, for the streams of the machine `M`.
pub struct Flight<M: Machine> {
    dir: PathBuf,
    cfg: LoggerConfig,
    run: RunSection,
    period_ns: u64,
    window_ticks: u64,
    sensor: Ring<M::Sensor>,
    command: Ring<M::Command>,
    truth: Ring<M::Truth>,
    events: Ring<Event>,
    /// The open capture: its recording thread, its last tick, its longest
    /// possible last tick.
    active: Option<(Sink<M>, u64, u64)>,
    /// Captures ended, their threads still finishing their files.
    closing: Vec<Sink<M>>,
    /// Queues ready for the next capture (one kept).
    spare: Option<Queues<M>>,
    report: FlightReport,
}

impl<M: Machine> Flight<M> {
    /// A recorder keeping `cfg.flight_recorder_ms` of each stream (`None` when 0).
    pub fn new(
        dir: PathBuf,
        cfg: &LoggerConfig,
        run: &RunSection,
        period_ns: u64,
    ) -> Option<Flight<M>> {
        if cfg.flight_recorder_ms == 0 {
            return None;
        }
        let window_ticks = (cfg.flight_recorder_ms * 1_000_000).div_ceil(period_ns.max(1));
        let cap = usize::try_from(window_ticks).unwrap_or(usize::MAX);
        Some(Flight {
            dir,
            cfg: cfg.clone(),
            run: run.clone(),
            period_ns,
            window_ticks,
            sensor: Ring::new(cap),
            command: Ring::new(cap),
            truth: Ring::new(cap),
            events: Ring::new(1024),
            active: None,
            closing: Vec::new(),
            spare: Some(Shared::new(capture_caps(window_ticks), 0)),
            report: FlightReport {
                window_s: cfg.flight_recorder_ms as f64 / 1e3,
                ..FlightReport::default()
            },
        })
    }

    /// A sensor frame.
    #[inline]
    pub fn sensor(&mut self, f: &M::Sensor) -> Result<()> {
        self.sensor.push(*f);
        if let Some((q, _, _)) = &mut self.active {
            let t = [f.tick() * self.period_ns, f.publish_time_ns()];
            q.sensor(*f, UNATTRIBUTED, None, t);
        }
        Ok(())
    }

    /// A command.
    #[inline]
    pub fn command(&mut self, c: &M::Command) -> Result<()> {
        self.command.push(*c);
        if let Some((q, _, _)) = &mut self.active {
            let t = [c.tick() * self.period_ns, c.publish_time_ns()];
            q.command(*c, UNATTRIBUTED, None, t);
        }
        Ok(())
    }

    /// A truth sample.
    #[inline]
    pub fn truth(&mut self, t: &M::Truth) -> Result<()> {
        self.truth.push(*t);
        if let Some((q, _, _)) = &mut self.active {
            let at = [t.tick() * self.period_ns, t.publish_time_ns()];
            q.truth(*t, UNATTRIBUTED, None, at);
        }
        Ok(())
    }

    /// An event: kept, and a capture opened or extended if it is an anomaly.
    pub fn event(&mut self, e: &Event) -> Result<()> {
        self.events.push(*e);
        if let Some((q, _, _)) = &mut self.active {
            q.event(*e, UNATTRIBUTED, None, [e.sim_time_ns, e.publish_time_ns]);
        }
        if let Some(kind) = anomaly(e) {
            self.trigger(kind, e.tick)?;
        }
        Ok(())
    }

    fn trigger(&mut self, kind: &'static str, tick: u64) -> Result<()> {
        self.report.anomalies += 1;
        let until = tick.saturating_add(self.window_ticks);
        if let Some((_, u, cap)) = &mut self.active {
            *u = (*u).max(until).min(*cap);
            if let Some(f) = self.report.files.last_mut() {
                f.until_tick = *u;
            }
            return Ok(());
        }
        if self.report.files.len() as u64 >= self.cfg.flight_recorder_max {
            self.report.not_captured += 1;
            return Ok(());
        }
        let file = format!("{tick:012}-{kind}.mcap");
        let (dir, path) = (self.dir.clone(), self.dir.join(&file));
        let (cfg, run, period) = (self.cfg.clone(), self.run.clone(), self.period_ns);
        let make = move || {
            maglev_runtime::files::dir(&dir)?;
            Recorder::create(&path, &cfg, &run, &M::DESC, None, period)
        };
        let queues = self
            .spare
            .take()
            .unwrap_or_else(|| Shared::new(capture_caps(self.window_ticks), 0));
        let mut q = Sink::<M>::spawn_on(queues, make, self.cfg.flush_ms, None, true)?;
        let p = self.period_ns;
        for f in self.sensor.iter() {
            q.sensor(*f, UNATTRIBUTED, None, [f.tick() * p, f.publish_time_ns()]);
        }
        for c in self.command.iter() {
            q.command(*c, UNATTRIBUTED, None, [c.tick() * p, c.publish_time_ns()]);
        }
        for t in self.truth.iter() {
            q.truth(*t, UNATTRIBUTED, None, [t.tick() * p, t.publish_time_ns()]);
        }
        for e in self.events.iter() {
            q.event(*e, UNATTRIBUTED, None, [e.sim_time_ns, e.publish_time_ns]);
        }
        tracing::info!("logger: flight recorder: {kind} at tick {tick}, writing {file}");
        self.report.files.push(FlightFile {
            file,
            tick,
            anomaly: kind.to_string(),
            until_tick: until,
        });
        // A capture is at most four windows long: the window before the first
        // anomaly, then up to three more while anomalies keep coming.
        let cap = tick.saturating_add(3 * self.window_ticks);
        self.active = Some((q, until, cap));
        Ok(())
    }

    /// Closes the capture once the streams are past its end (`tick`: the newest
    /// sensor tick seen).
    pub fn advance(&mut self, tick: u64) -> Result<()> {
        if self.active.as_ref().is_some_and(|(_, u, _)| tick > *u) {
            self.release();
        }
        // A capture whose file is finished gives its queues' memory back.
        if self.closing.iter().any(Sink::is_finished) {
            let (done, open): (Vec<_>, Vec<_>) =
                self.closing.drain(..).partition(Sink::is_finished);
            self.closing = open;
            for q in done {
                let (r, queues) = q.join_keeping();
                self.spare.get_or_insert(queues);
                r?;
            }
        }
        Ok(())
    }

    /// Ends the open capture: its thread writes what is queued and finishes the
    /// file, unwaited for.
    fn release(&mut self) {
        if let Some((mut q, _, _)) = self.active.take() {
            q.release();
            self.closing.push(q);
        }
    }

    /// Ends the open capture and waits for every capture's file to be finished.
    pub fn finish(&mut self) -> Result<()> {
        self.release();
        for q in self.closing.drain(..) {
            q.join()?;
        }
        Ok(())
    }

    /// What it did.
    pub fn report(&self) -> &FlightReport {
        &self.report
    }
}

/// The queue sizes of a capture of `window_ticks` windows: five windows of each
/// stream (a capture is at most four long), 4096 events.
fn capture_caps(window_ticks: u64) -> [usize; 4] {
    let w = usize::try_from(window_ticks.saturating_mul(5)).unwrap_or(usize::MAX);
    [w, w, w, 4096]
}

/// The anomaly an event stands for, if any.
fn anomaly(e: &Event) -> Option<&'static str> {
    if e.service != service_id::PLANT {
        return None;
    }
    match e.kind {
        event_kind::DEADLINE_MISS if e.a[0] == 5 => Some("misses"),
        event_kind::SAFE_STATE_ENTER if e.tick > 0 => Some("safe-state"),
        event_kind::TOUCHDOWN => Some("touchdown"),
        event_kind::NON_FINITE_STATE => Some("non-finite"),
        event_kind::COMMAND_REJECTED => Some("rejected-command"),
        event_kind::COMMAND_INVALID => Some("invalid-command"),
        event_kind::CONTROLLER_LOST => Some("controller-lost"),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ring_keeps_the_newest_in_order() {
        let mut r: Ring<u64> = Ring::new(3);
        assert_eq!(r.iter().count(), 0);
        for v in 1..=2 {
            r.push(v);
        }
        assert_eq!(r.iter().copied().collect::<Vec<_>>(), [1, 2]);
        for v in 3..=7 {
            r.push(v);
        }
        assert_eq!(r.iter().copied().collect::<Vec<_>>(), [5, 6, 7]);
    }

    #[test]
    fn plant_anomalies_are_named_and_tick_zero_safe_state_is_not_one() {
        let ev = |kind, tick, a0| Event {
            service: service_id::PLANT,
            kind,
            tick,
            a: [a0, 0, 0, 0],
            ..Event::default()
        };
        assert_eq!(anomaly(&ev(event_kind::SAFE_STATE_ENTER, 0, 0)), None);
        assert_eq!(
            anomaly(&ev(event_kind::SAFE_STATE_ENTER, 9, 0)),
            Some("safe-state")
        );
        assert_eq!(anomaly(&ev(event_kind::DEADLINE_MISS, 9, 4)), None);
        assert_eq!(
            anomaly(&ev(event_kind::DEADLINE_MISS, 9, 5)),
            Some("misses")
        );
        assert_eq!(anomaly(&ev(event_kind::TOUCHDOWN, 9, 1)), Some("touchdown"));
    }
}
