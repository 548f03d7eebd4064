//! `maglev replay RUN_DIR`: feeds a recording's sensor frames, in the order the
//! controller answered them, through a controller and compares every command with
//! the recorded one, bit for bit (host timestamps excluded:
//! `frame_publish_time_ns`, `receive_time_ns`, `publish_time_ns`).
//!
//! Works on realtime recordings (frames the controller skipped are skipped again:
//! only answered frames are fed) and on lockstep ones. The recording is replayed in
//! **segments**, one per controller process: a restart by the launcher (event
//! `controller_restarted`) starts a fresh controller, so its commands are replayed
//! by a fresh one too. A frame the recording lacks (lost by a stopped logger, or
//! past the full-rate disk budget) ends its segment there: the controller saw it, so
//! its state after it is unknown, and the rest of that segment is excluded (and
//! counted). A plant publishes a frame every tick, so a tick missing between two
//! answered frames is a frame the recording lost too (perhaps with the command
//! answering it): the segment ends at the first such tick as well, rather than
//! report the divergence of a controller fed a history with a hole in it. The
//! run's first segment needs every frame from tick 0 (a logger that lost the
//! run's start leaves that segment not checked, never divergent).

use std::path::Path;

use anyhow::Result;
use maglev_controller::Controller;
use maglev_types::desc::{Described, Scalar};
use maglev_types::{Cone, Machine, exit_status};
use serde::Serialize;

pub mod engine;
mod source;

pub use source::{Integrity, Msg, Preamble, Recording, RunFile, Source};

/// How a segment ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum SegmentEnd {
    /// Every command of the segment reproduced.
    Complete,
    /// A command differed: its tick and the fields.
    Diverged {
        /// Tick of the command.
        tick: u64,
        /// The fields that differ (recorded and replayed values).
        fields: Vec<String>,
    },
    /// The recording lacks frames from `from` to `to` (the frame the controller
    /// answered next, or frames before it that the plant published): the
    /// controller's history is unknown from there, and the rest is excluded.
    MissingFrame {
        /// Tick of the first frame lacking.
        tick: u64,
        /// Tick of the last one lacking before the next recorded frame.
        to: u64,
    },
}

/// One controller process's commands, replayed by a fresh controller.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Segment {
    /// Tick of the segment's first command.
    pub first_tick: u64,
    /// Tick of its last command.
    pub last_tick: u64,
    /// Commands in it.
    pub commands: u64,
    /// Commands reproduced bit-exact.
    pub reproduced: u64,
    /// Tick of the last command reproduced (the segment's checked ticks are
    /// `first_tick..=checked_to`); null if none was.
    pub checked_to: Option<u64>,
    /// How it ended.
    pub end: SegmentEnd,
}

/// What a replay found.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ReplayOutcome {
    /// Which controller replayed.
    pub controller: String,
    /// Commands in the recording.
    pub commands: u64,
    /// Commands replayed.
    pub replayed: u64,
    /// Commands reproduced bit-exact.
    pub reproduced: u64,
    /// Commands not replayed because their segment lacked an earlier frame.
    pub excluded: u64,
    /// The last tick recorded at full rate, if a disk budget cut the recording.
    pub full_rate_until: Option<u64>,
    /// Commands past that tick (recorded decimated): not replayed.
    pub beyond_full_rate: u64,
    /// The recording ends early (where it was cut): the commands after are unknown.
    pub truncated: Option<String>,
    /// The recording is damaged (a chunk's checksum): replayed up to the damage.
    pub damaged: Option<String>,
    /// The damaged record replay stopped at: its bytes and the ticks around it
    /// (replay reads no further: a controller's state after a gap is not the
    /// recorded one).
    pub damage: Vec<maglev_report::records::Damage>,
    /// Messages of publishers that are not the run's own (not replayed).
    pub foreign: u64,
    /// The first divergent command: its tick and the fields that differ.
    pub first_divergence: Option<(u64, Vec<String>)>,
    /// The first answered frame the recording lacks.
    pub missing_frame: Option<u64>,
    /// Answered frames the recording lacks (one per segment at most: a segment stops
    /// at its first).
    pub missing_frames: u64,
    /// Sensor frames in the recording.
    pub frames: u64,
    /// Recorded frames no command answered (skipped by the controller, or their
    /// command was lost).
    pub unanswered_frames: u64,
    /// Frames or commands the replay's window could not hold (the recording held
    /// a frame and its command more than [`engine::MAX_WINDOW`] messages apart):
    /// their segment ended as at a frame lacking.
    pub window_dropped: u64,
    /// Ticks from the first to the last reproduced command, summed over segments.
    pub ticks_covered: u64,
    /// The segments (controller processes).
    pub segments: Vec<Segment>,
}

impl ReplayOutcome {
    /// Every recorded command reproduced bit-exact.
    pub fn all_reproduced(&self) -> bool {
        self.commands > 0 && self.reproduced == self.commands
    }

    /// Commands of the full-rate span that could be replayed.
    fn replayable(&self) -> u64 {
        self.commands - self.beyond_full_rate
    }

    /// Exit status of `maglev replay`: 0 every command reproduced, 1 a command
    /// differed (or an intact recording holds none), 4 none differed but the
    /// recording is damaged or ends early (even before its first command), 3 none
    /// differed but the recording lacks frames (the commands after could not be
    /// checked).
    pub fn exit_code(&self) -> u8 {
        let status = if self.first_divergence.is_some() {
            exit_status::NOT_STABLE
        } else if self.damaged.is_some() || self.truncated.is_some() {
            exit_status::DAMAGED_RECORDING
        } else if self.commands == 0 {
            exit_status::NOT_STABLE
        } else if self.reproduced == self.replayable() && self.truncated.is_none() {
            exit_status::CLEAN
        } else {
            exit_status::RECOVERED
        };
        u8::try_from(status).unwrap_or(u8::MAX)
    }

    /// The outcome in a few lines of text.
    pub fn describe(&self) -> String {
        let mut s = format!(
            "{} of {} commands reproduced bit-exact ({}; {} segment{}, {} ticks covered; {} recorded frames, {} not answered)",
            self.reproduced,
            self.commands,
            self.controller,
            self.segments.len(),
            if self.segments.len() == 1 { "" } else { "s" },
            self.ticks_covered,
            self.frames,
            self.unanswered_frames
        );
        if let Some(t) = &self.truncated {
            s += &format!("\nthe recording is cut short ({t}): replayed up to there");
        }
        if let Some(t) = &self.damaged {
            s += &format!(
                "\nthe recording is DAMAGED ({t}): what was read before the damage was replayed, nothing of a damaged chunk"
            );
        }
        if self.foreign > 0 {
            s += &format!(
                "\n{} recorded messages from processes that are not the run's own were not used",
                self.foreign
            );
        }
        if let Some(t) = self.full_rate_until {
            s += &format!(
                "\nthe disk budget ended the full-rate recording at tick {t}: the {} commands after it (recorded decimated) were not replayed",
                self.beyond_full_rate
            );
        }
        if let Some((tick, fields)) = &self.first_divergence {
            s += &format!("\nfirst divergence at tick {tick}: {}", fields.join(", "));
        }
        if self.window_dropped > 0 {
            s += &format!(
                "\n{} frames or commands were more than {} messages from their counterpart in the recording: dropped from the replay's window (their segment ends there, as at a frame lacking)",
                self.window_dropped,
                engine::MAX_WINDOW
            );
        }
        if let Some(t) = self.missing_frame {
            let gaps: Vec<String> = self
                .segments
                .iter()
                .filter_map(|g| match g.end {
                    SegmentEnd::MissingFrame { tick, to } if tick == to => Some(format!("{tick}")),
                    SegmentEnd::MissingFrame { tick, to } => Some(format!("{tick}-{to}")),
                    _ => None,
                })
                .collect();
            s += &format!(
                "\nthe recording lacks frames the controller saw, in {} place{} (ticks {}; the first: tick {t}); the controller's history is unknown after a hole, so the {} commands after were not checked",
                self.missing_frames,
                if self.missing_frames == 1 { "" } else { "s" },
                gaps.join(", "),
                self.excluded,
            );
        }
        s
    }
}

/// The host stamps a replay does not compare.
const HOST_STAMPS: [&str; 3] = [
    "frame_publish_time_ns",
    "receive_time_ns",
    "publish_time_ns",
];

/// The fields of two commands that differ in any bit (host timestamps excluded),
/// named from the command's field table: `name` or `name[i]`, with both values.
fn differing<C: Described>(a: &C, b: &C) -> Vec<String> {
    let (mut ca, mut cb) = (Vec::new(), Vec::new());
    a.write_cdr(&mut ca);
    b.write_cdr(&mut cb);
    let show = |kind: Scalar, name: &str, bits: u64| match kind {
        Scalar::F64 => format!("{:e}", f64::from_bits(bits)),
        _ if name == "status" => format!("{bits:#x}"),
        _ => bits.to_string(),
    };
    let mut d = Vec::new();
    for f in C::DESC
        .fields
        .iter()
        .filter(|f| !HOST_STAMPS.contains(&f.name))
    {
        let (Some(x), Some(y)) = (
            maglev_types::cdr::field_bits(f, &ca),
            maglev_types::cdr::field_bits(f, &cb),
        ) else {
            d.push(format!("{} (not decodable)", f.name));
            continue;
        };
        for (i, (u, v)) in x.iter().zip(&y).enumerate() {
            if u != v {
                let name = if f.array {
                    format!("{}[{i}]", f.name)
                } else {
                    f.name.to_string()
                };
                d.push(format!(
                    "{name} (recorded {}, replayed {})",
                    show(f.kind, f.name, *u),
                    show(f.kind, f.name, *v)
                ));
            }
        }
    }
    d
}

/// A controller a replay drives: the built-in or any Rust [`Controller`] in this
/// process, or a controller process over iceoryx2 in lockstep.
pub trait ReplayTarget<M: Machine = Cone> {
    /// The command for `frame` (its `tick` set to the frame's).
    fn answer(&mut self, frame: &M::Sensor) -> Result<M::Command>;
    /// The sample the plant sent on the controller's align stream, given before
    /// the frame it names, as in the run; whether the controller aligned.
    fn align(&mut self, applied: &M::Command) -> Result<bool>;
}

/// A [`Controller`] in this process as a replay target.
pub struct InProcess<M: Machine = Cone>(pub Box<dyn Controller<M>>);

impl<M: Machine> ReplayTarget<M> for InProcess<M> {
    fn answer(&mut self, frame: &M::Sensor) -> Result<M::Command> {
        // The runner's part of the answer, as in every loop.
        Ok(maglev_sim::closed_loop::answer(self.0.as_mut(), frame))
    }

    fn align(&mut self, applied: &M::Command) -> Result<bool> {
        Ok(self.0.align(applied))
    }
}

/// Replays the recording `src` streams, one segment per controller process, each
/// through a fresh target from `fresh`, in memory bounded by how far apart the
/// recording holds a frame and its command (not by its length): see [`engine`].
pub fn replay<M: Machine>(
    src: &mut dyn Source<M>,
    controller: &str,
    fresh: &mut dyn FnMut() -> Result<Box<dyn ReplayTarget<M>>>,
) -> Result<ReplayOutcome> {
    replay_in_window(src, controller, fresh, engine::MAX_WINDOW)
}

/// [`replay`] with a window of `window` messages.
fn replay_in_window<M: Machine>(
    src: &mut dyn Source<M>,
    controller: &str,
    fresh: &mut dyn FnMut() -> Result<Box<dyn ReplayTarget<M>>>,
    window: usize,
) -> Result<ReplayOutcome> {
    let pre = src.preamble()?;
    let aligns = src.aligns()?;
    let mut e = engine::Engine::new(controller, pre, fresh, window).with_aligns(aligns);
    let integrity = src.stream(&mut |m| e.take(m))?;
    e.finish(integrity)
}

/// Replays the recording in `dir` through the built-in controller of its
/// `config.toml`, in this process.
pub fn replay_builtin(dir: &Path) -> Result<ReplayOutcome> {
    replay_builtin_of(dir, maglev_types::MAIN_CONTROLLER)
}

/// [`replay_builtin`] of the commands of the controller `name` of the run's
/// `[[controllers]]`.
pub fn replay_builtin_of(dir: &Path, name: &str) -> Result<ReplayOutcome> {
    let cfg = maglev_sim::run::read_config(dir)?;
    maglev_sim::with_run!(cfg.machine, R => replay_builtin_as::<R>(dir, &cfg, name))
}

fn replay_builtin_as<R: maglev_sim::machines::MachineRun>(
    dir: &Path,
    cfg: &maglev_sim::run::ResolvedRun,
    controller: &str,
) -> Result<ReplayOutcome> {
    let ccfg: R::Settings = cfg.controller_config()?;
    let mut rec = RunFile::of(dir, controller);
    let name = format!(
        "built-in controller of the {} machine, in process",
        cfg.machine.name()
    );
    replay(&mut rec, &name, &mut || {
        let c = R::builtin(&ccfg)?;
        Ok(Box::new(InProcess::<R>(Box::new(c))) as Box<dyn ReplayTarget<R>>)
    })
}

#[cfg(test)]
mod tests;
