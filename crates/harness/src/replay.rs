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
//! report the divergence of a controller fed a history with a hole in it.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use anyhow::{Context, Result};
use maglev_controller::Controller;
use maglev_types::desc::{Described, Scalar};
use maglev_types::{Cone, Machine, Stamped, event_kind, exit_status};
use serde::Serialize;

/// A recording of a run of the machine `M` as replay reads it.
#[derive(Debug, Clone)]
pub struct Recording<M: Machine = Cone> {
    /// Sensor frames by tick.
    pub frames: HashMap<u64, M::Sensor>,
    /// Commands in the order they were recorded.
    pub commands: Vec<M::Command>,
    /// Host publish times of the launcher's `controller_restarted` events, ns.
    pub restarts_ns: Vec<u64>,
    /// The last tick recorded at full rate, when a disk budget reduced the
    /// recording (the logger's first `recording_reduced` event).
    pub full_rate_until: Option<u64>,
    /// The file ends in the middle of a record (a killed logger, a cut copy): what
    /// was read before is replayed.
    pub truncated: Option<String>,
    /// A chunk's checksum does not match: what was read before it is replayed.
    pub damaged: Option<String>,
    /// The damaged record the reading stopped at (replay reads no further).
    pub damage: Vec<maglev_report::records::Damage>,
    /// Messages of publishers that are not the run's own: not replayed.
    pub foreign: u64,
}

impl<M: Machine> Default for Recording<M> {
    fn default() -> Self {
        Recording {
            frames: HashMap::new(),
            commands: Vec::new(),
            restarts_ns: Vec::new(),
            full_rate_until: None,
            truncated: None,
            damaged: None,
            damage: Vec::new(),
            foreign: 0,
        }
    }
}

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

/// Reads the sensor frames, commands and restart events of `DIR/run.mcap` through
/// the report's one reader ([`maglev_report::records`]): streaming, every chunk's
/// checksum checked, only the run's own publishers. A truncated or damaged file
/// gives what was read before, and says so; a file that is not MCAP, or of
/// another contract, is an error naming the file.
pub fn read_recording<M: Machine>(dir: &Path) -> Result<Recording<M>> {
    use maglev_report::records::{self, Item};
    use maglev_types::Stream;
    let mcap_path = dir.join("run.mcap");
    let mut rec = Recording::<M>::default();
    let want = [Stream::Sensor, Stream::Command, Stream::Events];
    let out = records::read::<M>(&mcap_path, &want, records::OnDamage::Stop, |_, item| {
        match item {
            Item::Sensor(f) => {
                rec.frames.insert(f.tick(), f);
            }
            Item::Command(c) => rec.commands.push(c),
            Item::Event(e) => {
                if e.kind == event_kind::CONTROLLER_RESTARTED {
                    rec.restarts_ns.push(e.publish_time_ns);
                }
                if e.kind == event_kind::RECORDING_REDUCED && rec.full_rate_until.is_none() {
                    rec.full_rate_until = Some(e.a[0]);
                }
            }
            Item::Truth(_) | Item::Stats(_) => {}
        }
        Ok(())
    })?;
    rec.truncated = out.truncated;
    rec.damaged = out.damaged;
    rec.damage = out.damage;
    rec.foreign = out.foreign.values().sum();
    rec.restarts_ns.sort_unstable();
    Ok(rec)
}

/// A controller a replay drives: the built-in or any Rust [`Controller`] in this
/// process, or a controller process over iceoryx2 in lockstep.
pub trait ReplayTarget<M: Machine = Cone> {
    /// The command for `frame` (its `tick` set to the frame's).
    fn answer(&mut self, frame: &M::Sensor) -> Result<M::Command>;
}

/// A [`Controller`] in this process as a replay target.
pub struct InProcess<M: Machine = Cone>(pub Box<dyn Controller<M>>);

impl<M: Machine> ReplayTarget<M> for InProcess<M> {
    fn answer(&mut self, frame: &M::Sensor) -> Result<M::Command> {
        // The runner's part of the answer, as in every loop.
        Ok(maglev_sim::closed_loop::answer(self.0.as_mut(), frame))
    }
}

/// Replays `rec`, one segment per controller process, each through a fresh target
/// from `fresh`.
pub fn replay<M: Machine>(
    rec: &Recording<M>,
    controller: &str,
    fresh: &mut dyn FnMut() -> Result<Box<dyn ReplayTarget<M>>>,
) -> Result<ReplayOutcome> {
    let mut out = ReplayOutcome {
        controller: controller.to_string(),
        commands: rec.commands.len() as u64,
        frames: rec.frames.len() as u64,
        ..ReplayOutcome::default()
    };
    let cut = rec.full_rate_until.unwrap_or(u64::MAX);
    let commands: Vec<M::Command> = rec
        .commands
        .iter()
        .filter(|c| c.tick() <= cut)
        .copied()
        .collect();
    out.full_rate_until = rec.full_rate_until;
    out.truncated = rec.truncated.clone();
    out.damaged = rec.damaged.clone();
    out.damage = rec.damage.clone();
    out.foreign = rec.foreign;
    out.beyond_full_rate = out.commands - commands.len() as u64;
    let answered: HashSet<u64> = commands.iter().map(|c| c.tick()).collect();
    let frames_in_span = rec.frames.keys().filter(|&&t| t <= cut).count() as u64;
    out.unanswered_frames = frames_in_span.saturating_sub(answered.len() as u64);
    // Split at the restarts: a command published after restart i belongs to the
    // (i+1)-th controller process.
    let mut segments: Vec<&[M::Command]> = Vec::new();
    let mut start = 0;
    for &t in &rec.restarts_ns {
        let end = start
            + commands[start..]
                .iter()
                .position(|c| c.publish_time_ns() > t)
                .unwrap_or(commands.len() - start);
        if end > start {
            segments.push(&commands[start..end]);
        }
        start = end;
    }
    if start < commands.len() {
        segments.push(&commands[start..]);
    }
    for seg in segments {
        let mut target = fresh()?;
        let mut s = Segment {
            first_tick: seg.first().map_or(0, |c| c.tick()),
            last_tick: seg.last().map_or(0, |c| c.tick()),
            commands: seg.len() as u64,
            reproduced: 0,
            checked_to: None,
            end: SegmentEnd::Complete,
        };
        let mut last_ok: Option<u64> = None;
        let mut prev: Option<u64> = None;
        for (i, recorded) in seg.iter().enumerate() {
            let tick = recorded.tick();
            let lacking = lacking_frames(rec, prev, tick);
            prev = Some(tick);
            let (Some(frame), None) = (rec.frames.get(&tick), lacking) else {
                let (from, to) = lacking.unwrap_or((tick, tick));
                s.end = SegmentEnd::MissingFrame { tick: from, to };
                out.missing_frames += 1;
                out.missing_frame.get_or_insert(from);
                out.excluded += (seg.len() - i) as u64;
                break;
            };
            let cmd = target
                .answer(frame)
                .with_context(|| format!("replaying tick {tick}"))?;
            out.replayed += 1;
            let d = differing(recorded, &cmd);
            if d.is_empty() {
                s.reproduced += 1;
                last_ok = Some(tick);
            } else {
                out.first_divergence
                    .get_or_insert_with(|| (tick, d.clone()));
                s.end = SegmentEnd::Diverged { tick, fields: d };
                break;
            }
        }
        if let Some(last) = last_ok {
            out.ticks_covered += last - s.first_tick + 1;
        }
        s.checked_to = last_ok;
        out.reproduced += s.reproduced;
        let diverged = matches!(s.end, SegmentEnd::Diverged { .. });
        out.segments.push(s);
        if diverged {
            break;
        }
    }
    Ok(out)
}

/// The first run of frames the recording lacks between the previous answered
/// frame `prev` (exclusive) and `tick` (inclusive), as `(first, last)`: a frame
/// every tick is published, so a tick between with no frame is a frame lost (the
/// controller may have seen it). Within a segment only: its first command has no
/// `prev`.
fn lacking_frames<M: Machine>(
    rec: &Recording<M>,
    prev: Option<u64>,
    tick: u64,
) -> Option<(u64, u64)> {
    let from = prev.map_or(tick, |p| p + 1);
    let first = (from..=tick).find(|t| !rec.frames.contains_key(t))?;
    let last = (first..=tick)
        .take_while(|t| !rec.frames.contains_key(t))
        .last()
        .unwrap_or(first);
    Some((first, last))
}

/// Replays the recording in `dir` through the built-in controller of its
/// `config.toml`, in this process.
pub fn replay_builtin(dir: &Path) -> Result<ReplayOutcome> {
    let cfg = maglev_sim::run::read_config(dir)?;
    maglev_sim::with_run!(cfg.machine, R => replay_builtin_as::<R>(dir, &cfg))
}

fn replay_builtin_as<R: maglev_sim::machines::MachineRun>(
    dir: &Path,
    cfg: &maglev_sim::run::ResolvedRun,
) -> Result<ReplayOutcome> {
    let ccfg: R::Settings = cfg.controller_config()?;
    let rec = read_recording::<R>(dir)?;
    let name = format!(
        "built-in controller of the {} machine, in process",
        cfg.machine.name()
    );
    replay(&rec, &name, &mut || {
        let c = R::builtin(&ccfg)?;
        Ok(Box::new(InProcess::<R>(Box::new(c))) as Box<dyn ReplayTarget<R>>)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use maglev_types::{ActuatorCommand, SensorFrame};

    /// A controller whose answer is the frame's tick as a current.
    struct Echo(u64);
    impl ReplayTarget for Echo {
        fn answer(&mut self, f: &SensorFrame) -> Result<ActuatorCommand> {
            self.0 += 1;
            let mut c = ActuatorCommand {
                tick: f.tick,
                ..ActuatorCommand::default()
            };
            // The state: how many frames this process has seen.
            c.control_currents_a[0] = self.0 as f64;
            Ok(c)
        }
    }

    fn recording(ticks: &[u64], restart_after: Option<usize>) -> Recording {
        let mut rec = Recording::<Cone>::default();
        let mut seen = 0u64;
        for (i, &t) in ticks.iter().enumerate() {
            rec.frames.insert(
                t,
                SensorFrame {
                    tick: t,
                    ..SensorFrame::default()
                },
            );
            if restart_after == Some(i) {
                seen = 0;
                rec.restarts_ns.push(1000 * i as u64 + 500);
            }
            seen += 1;
            let mut c = ActuatorCommand {
                tick: t,
                publish_time_ns: 1000 * i as u64 + 600,
                ..ActuatorCommand::default()
            };
            c.control_currents_a[0] = seen as f64;
            rec.commands.push(c);
        }
        rec
    }

    fn run(rec: &Recording) -> ReplayOutcome {
        let r = replay(rec, "echo", &mut || {
            Ok(Box::new(Echo(0)) as Box<dyn ReplayTarget>)
        });
        let Ok(r) = r else { unreachable!("{r:?}") };
        r
    }

    #[test]
    fn a_restart_starts_a_fresh_segment() {
        let rec = recording(&[0, 1, 2, 3, 4, 5], Some(3));
        let o = run(&rec);
        assert_eq!(o.segments.len(), 2, "{o:?}");
        assert!(o.all_reproduced(), "{o:?}");
        assert_eq!(o.exit_code(), 0);
        assert_eq!(o.ticks_covered, 6);
    }

    #[test]
    fn without_the_restart_marker_the_second_process_diverges() {
        let mut rec = recording(&[0, 1, 2, 3, 4, 5], Some(3));
        rec.restarts_ns.clear();
        let o = run(&rec);
        assert_eq!(o.first_divergence.as_ref().map(|d| d.0), Some(3), "{o:?}");
        assert_eq!(o.exit_code(), 1);
    }

    #[test]
    fn a_missing_frame_excludes_the_rest_of_its_segment_only() {
        let mut rec = recording(&[0, 1, 2, 3, 4, 5, 6], Some(4));
        rec.frames.remove(&2);
        let o = run(&rec);
        assert_eq!(o.missing_frame, Some(2));
        assert_eq!(o.excluded, 2, "ticks 2 and 3: {o:?}");
        assert_eq!(o.reproduced, 2 + 3, "{o:?}");
        assert_eq!(o.exit_code(), 3);
        assert!(
            o.describe()
                .contains("lacks frames the controller saw, in 1 place (ticks 2;"),
            "{}",
            o.describe()
        );
    }

    #[test]
    fn frames_lost_with_their_commands_end_the_segment_instead_of_a_divergence() {
        // The logger lost frames and commands 3-5 together (a stalled disk): the
        // controller saw them, the replay cannot, so 6 is not compared.
        let mut rec = recording(&[0, 1, 2, 3, 4, 5, 6, 7], None);
        for t in [3, 4, 5] {
            rec.frames.remove(&t);
        }
        rec.commands.retain(|c| !(3..=5).contains(&c.tick));
        let o = run(&rec);
        assert_eq!(o.first_divergence, None, "{o:?}");
        assert_eq!(o.missing_frame, Some(3), "{o:?}");
        assert_eq!(
            o.segments[0].end,
            SegmentEnd::MissingFrame { tick: 3, to: 5 },
            "{o:?}"
        );
        assert_eq!((o.reproduced, o.excluded), (3, 2), "{o:?}");
        assert_eq!(o.segments[0].checked_to, Some(2));
        assert_eq!(o.exit_code(), 3);
    }

    #[test]
    fn commands_past_the_full_rate_span_are_not_replayed() {
        let mut rec = recording(&[0, 1, 2, 3], None);
        // Decimated after tick 3: frame and command 10 are there, 4..9 are not.
        rec.frames.insert(
            10,
            SensorFrame {
                tick: 10,
                ..SensorFrame::default()
            },
        );
        rec.commands.push(ActuatorCommand {
            tick: 10,
            publish_time_ns: 99_000,
            ..ActuatorCommand::default()
        });
        rec.full_rate_until = Some(3);
        let o = run(&rec);
        assert_eq!(o.beyond_full_rate, 1, "{o:?}");
        assert_eq!(o.reproduced, 4, "{o:?}");
        assert_eq!(o.exit_code(), 0, "{o:?}");
        assert!(o.describe().contains("tick 3"), "{}", o.describe());
    }

    #[test]
    fn skipped_frames_are_skipped_again() {
        // Realtime: the controller answered 0, 1, 4, 5 (2 and 3 were skipped).
        let mut rec = recording(&[0, 1, 4, 5], None);
        for t in [2, 3] {
            rec.frames.insert(
                t,
                SensorFrame {
                    tick: t,
                    ..SensorFrame::default()
                },
            );
        }
        let o = run(&rec);
        assert!(o.all_reproduced(), "{o:?}");
        assert_eq!(o.unanswered_frames, 2);
    }
}
