//! The replay as the recording streams by, in bounded memory.
//!
//! A command is replayed once the frames have passed its tick (the plant
//! publishes a frame every tick, in order, so a tick the frames have passed and
//! the window lacks is a frame the recording lost) or the recording has ended.
//! Frames older than the last command replayed are dropped (counted if none
//! answered them). What the window holds at once is then how far apart the
//! recording holds a frame and its command: the logger writes its streams
//! interleaved, 32 messages of each in turn, so that is a few hundred messages,
//! whatever the run's length. If a recording holds them further apart than
//! [`MAX_WINDOW`] messages (a controller silent for longer than that, a
//! recording made otherwise), the oldest frame is dropped, or the oldest command
//! replayed with what is there: it is then counted and said
//! ([`ReplayOutcome::window_dropped`]), and its segment ends as at a frame the
//! recording lacks (not checked, never a divergence).

use std::collections::{BTreeMap, VecDeque};

use anyhow::{Context, Result};
use maglev_types::{Machine, Stamped};

use super::{Integrity, Msg, Preamble, ReplayOutcome, ReplayTarget, Segment, SegmentEnd};

/// Most frames (or commands) waiting for the other stream: 10⁶, 100 s at 10 kHz
/// (about 100 MB of frames).
pub const MAX_WINDOW: usize = 1_000_000;

/// The segment being replayed: one controller process.
struct Open<M: Machine> {
    s: Segment,
    /// `None` once the segment stopped (a divergence, a frame lacking): its
    /// remaining commands are counted, not replayed.
    target: Option<Box<dyn ReplayTarget<M>>>,
    /// The first tick whose frame the segment's next command needs the recording
    /// to hold (every frame from it to the command's): after the previous command
    /// of the segment; for the run's first segment, the plant's first frame (tick
    /// 0), so that a recording that lacks the run's start is never replayed as if
    /// the controller had started later; for a restarted controller, its first
    /// command (which frames it saw before is not recorded).
    from: Option<u64>,
}

/// The replay's state as the recording streams by.
pub(super) struct Engine<'a, M: Machine> {
    out: ReplayOutcome,
    /// Commands after this tick were recorded decimated: not replayed.
    cut: u64,
    restarts: Vec<u64>,
    next_restart: usize,
    fresh: &'a mut dyn FnMut() -> Result<Box<dyn ReplayTarget<M>>>,
    /// Frames not yet dropped, by tick, and whether a command answered each.
    frames: BTreeMap<u64, (M::Sensor, bool)>,
    /// The highest frame tick seen.
    max_frame: Option<u64>,
    /// Commands waiting for the frames to pass their tick.
    pending: VecDeque<M::Command>,
    seg: Option<Open<M>>,
    /// A segment diverged: no later segment is replayed.
    stopped: bool,
    /// Most frames, and most commands, waiting ([`MAX_WINDOW`]).
    window: usize,
    /// The align samples not given yet, by the frame they precede.
    aligns: VecDeque<M::Command>,
}

impl<'a, M: Machine> Engine<'a, M> {
    pub(super) fn new(
        controller: &str,
        pre: Preamble,
        fresh: &'a mut dyn FnMut() -> Result<Box<dyn ReplayTarget<M>>>,
        window: usize,
    ) -> Self {
        Engine {
            out: ReplayOutcome {
                controller: controller.to_string(),
                full_rate_until: pre.full_rate_until,
                ..ReplayOutcome::default()
            },
            cut: pre.full_rate_until.unwrap_or(u64::MAX),
            restarts: pre.restarts_ns,
            next_restart: 0,
            fresh,
            frames: BTreeMap::new(),
            max_frame: None,
            pending: VecDeque::new(),
            seg: None,
            stopped: false,
            window,
            aligns: VecDeque::new(),
        }
    }

    /// The align samples of the replayed controller, each given to it before
    /// the first frame it answers from the sample's tick on (as in the run).
    pub(super) fn with_aligns(mut self, mut aligns: Vec<M::Command>) -> Self {
        aligns.sort_by_key(|a| a.tick());
        self.aligns = aligns.into();
        self
    }

    /// The next message of the recording.
    pub(super) fn take(&mut self, m: Msg<M>) -> Result<()> {
        match m {
            Msg::Frame(f) => {
                self.out.frames += 1;
                let t = f.tick();
                if t <= self.cut {
                    self.frames.insert(t, (f, false));
                    self.max_frame = Some(self.max_frame.map_or(t, |m| m.max(t)));
                }
            }
            Msg::Command(c) => {
                self.out.commands += 1;
                if c.tick() > self.cut {
                    self.out.beyond_full_rate += 1;
                } else {
                    self.pending.push_back(c);
                }
            }
        }
        self.replay_ready(false)?;
        if self.pending.len() > self.window
            && let Some(c) = self.pending.pop_front()
        {
            self.out.window_dropped += 1;
            self.command(&c)?;
            self.drop_frames_before(c.tick());
        }
        if self.frames.len() > self.window
            && let Some(e) = self.frames.first_entry()
        {
            self.out.window_dropped += 1;
            if !e.remove().1 {
                self.out.unanswered_frames += 1;
            }
        }
        Ok(())
    }

    /// Replays the waiting commands whose frames are all in (all of them at the
    /// end of the recording).
    fn replay_ready(&mut self, end: bool) -> Result<()> {
        while let Some(c) = self.pending.front().copied() {
            if !end && self.max_frame.is_none_or(|m| m < c.tick()) {
                break;
            }
            self.pending.pop_front();
            self.command(&c)?;
            self.drop_frames_before(c.tick());
        }
        Ok(())
    }

    /// Drops the frames before `tick`, counting those no command answered.
    fn drop_frames_before(&mut self, tick: u64) {
        while let Some(e) = self.frames.first_entry() {
            if *e.key() >= tick {
                break;
            }
            if !e.remove().1 {
                self.out.unanswered_frames += 1;
            }
        }
    }

    /// One command of the full-rate span, in recorded order.
    fn command(&mut self, recorded: &M::Command) -> Result<()> {
        let tick = recorded.tick();
        if let Some((_, answered)) = self.frames.get_mut(&tick) {
            *answered = true;
        }
        if self.stopped {
            return Ok(());
        }
        // A command published after restart i belongs to the (i+1)-th process.
        while self
            .restarts
            .get(self.next_restart)
            .is_some_and(|&t| recorded.publish_time_ns() > t)
        {
            self.next_restart += 1;
            self.close_segment();
            if self.stopped {
                return Ok(());
            }
        }
        if self.seg.is_none() {
            self.seg = Some(Open {
                s: Segment {
                    first_tick: tick,
                    last_tick: tick,
                    commands: 0,
                    reproduced: 0,
                    checked_to: None,
                    end: SegmentEnd::Complete,
                },
                target: Some((self.fresh)()?),
                from: (self.next_restart == 0).then_some(0),
            });
        }
        self.in_segment(recorded)
    }

    /// A command of the open segment: replayed and compared, or counted.
    fn in_segment(&mut self, recorded: &M::Command) -> Result<()> {
        let tick = recorded.tick();
        let lacking = self.seg.as_ref().and_then(|o| {
            o.target
                .as_ref()
                .and_then(|_| self.lacking_frames(o.from.unwrap_or(tick), tick))
        });
        let Some(open) = self.seg.as_mut() else {
            return Ok(());
        };
        open.s.commands += 1;
        open.s.last_tick = tick;
        open.from = Some(tick + 1);
        let Some(target) = open.target.as_mut() else {
            if matches!(open.s.end, SegmentEnd::MissingFrame { .. }) {
                self.out.excluded += 1;
            }
            return Ok(());
        };
        let frame = self.frames.get(&tick).map(|f| f.0);
        let (Some(frame), None) = (frame, lacking) else {
            let (from, to) = lacking.unwrap_or((tick, tick));
            open.s.end = SegmentEnd::MissingFrame { tick: from, to };
            open.target = None;
            self.out.missing_frames += 1;
            self.out.missing_frame.get_or_insert(from);
            self.out.excluded += 1;
            return Ok(());
        };
        while let Some(a) = self.aligns.front().filter(|a| a.tick() <= tick) {
            target
                .align(a)
                .with_context(|| format!("aligning before tick {tick}"))?;
            self.aligns.pop_front();
        }
        let cmd = target
            .answer(&frame)
            .with_context(|| format!("replaying tick {tick}"))?;
        self.out.replayed += 1;
        let d = super::differing(recorded, &cmd);
        if d.is_empty() {
            open.s.reproduced += 1;
            open.s.checked_to = Some(tick);
        } else {
            self.out
                .first_divergence
                .get_or_insert_with(|| (tick, d.clone()));
            open.s.end = SegmentEnd::Diverged { tick, fields: d };
            open.target = None;
        }
        Ok(())
    }

    /// The first run of frames the window lacks from `from` to `tick` (both
    /// inclusive), as `(first, last)`: a frame every tick is published, so a tick
    /// between with no frame is a frame lost (the controller may have seen it).
    fn lacking_frames(&self, from: u64, tick: u64) -> Option<(u64, u64)> {
        let mut expect = from;
        for (&t, _) in self.frames.range(from..=tick) {
            if t != expect {
                return Some((expect, t - 1));
            }
            expect = t + 1;
        }
        (expect <= tick).then_some((expect, tick))
    }

    /// Closes the open segment; after a divergence nothing more is replayed.
    fn close_segment(&mut self) {
        let Some(open) = self.seg.take() else {
            return;
        };
        let s = open.s;
        if let Some(last) = s.checked_to {
            self.out.ticks_covered += last - s.first_tick + 1;
        }
        self.out.reproduced += s.reproduced;
        self.stopped = matches!(s.end, SegmentEnd::Diverged { .. });
        self.out.segments.push(s);
    }

    /// The end of the recording: what waits is replayed, the last segment closed.
    pub(super) fn finish(mut self, integrity: Integrity) -> Result<ReplayOutcome> {
        self.replay_ready(true)?;
        self.close_segment();
        self.drop_frames_before(u64::MAX);
        self.out.truncated = integrity.truncated;
        self.out.damaged = integrity.damaged;
        self.out.damage = integrity.damage;
        self.out.foreign = integrity.foreign;
        Ok(self.out)
    }
}
