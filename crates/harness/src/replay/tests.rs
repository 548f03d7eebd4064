//! The replay engine against recordings made in memory.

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

    /// Takes the count from the command it is given.
    fn align(&mut self, applied: &ActuatorCommand) -> Result<bool> {
        self.0 = applied.control_currents_a[0] as u64;
        Ok(true)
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
            rec.preamble.restarts_ns.push(1000 * i as u64 + 500);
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
    let r = replay(&mut rec.clone(), "echo", &mut || {
        Ok(Box::new(Echo(0)) as Box<dyn ReplayTarget>)
    });
    let Ok(r) = r else { unreachable!("{r:?}") };
    r
}

/// A controller aligned in the run (its count set to 100 before frame 3) is
/// aligned in the replay before the same frame, and reproduces; without the
/// align sample it diverges there.
#[test]
fn an_align_sample_is_given_before_the_frame_it_names() {
    let mut rec = recording(&[0, 1, 2, 3, 4, 5], None);
    for (i, c) in rec.commands.iter_mut().enumerate().skip(3) {
        c.control_currents_a[0] = (100 + i - 2) as f64;
    }
    let mut align = ActuatorCommand {
        tick: 3,
        ..ActuatorCommand::default()
    };
    align.control_currents_a[0] = 100.0;
    rec.aligns.push(align);
    let o = run(&rec);
    assert!(o.all_reproduced(), "{o:?}");
    rec.aligns.clear();
    assert_eq!(run(&rec).first_divergence.map(|d| d.0), Some(3));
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
    rec.preamble.restarts_ns.clear();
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
fn a_recording_that_lacks_the_start_of_the_run_is_not_checked_never_divergent() {
    // The logger's buffer overflowed before it first drained (a starved logger):
    // frames and commands 0-2 are gone. The controller saw them, so its state at
    // tick 3 is unknown: the segment is not checked, rather than a controller
    // that started fresh at tick 3 diverging.
    let mut rec = recording(&[0, 1, 2, 3, 4, 5], None);
    for t in [0, 1, 2] {
        rec.frames.remove(&t);
    }
    rec.commands.retain(|c| c.tick >= 3);
    let o = run(&rec);
    assert_eq!(o.first_divergence, None, "{o:?}");
    assert_eq!(
        o.segments[0].end,
        SegmentEnd::MissingFrame { tick: 0, to: 2 },
        "{o:?}"
    );
    assert_eq!(
        (o.reproduced, o.excluded, o.ticks_covered),
        (0, 3, 0),
        "{o:?}"
    );
    assert_eq!(o.exit_code(), 3);
    // A restarted controller's first frames are its own start: not lacking.
    let rec = recording(&[0, 1, 2, 5, 6], Some(3));
    let mut o = run(&rec);
    assert!(o.all_reproduced(), "{o:?}");
    o.segments.truncate(1);
    assert_eq!(o.segments[0].end, SegmentEnd::Complete);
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
    rec.preamble.full_rate_until = Some(3);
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

/// A recording read in another order than the logger's: every command, then
/// every frame.
struct CommandsFirst(Recording);
impl Source for CommandsFirst {
    fn preamble(&mut self) -> Result<Preamble> {
        Ok(self.0.preamble.clone())
    }
    fn stream(&mut self, visit: &mut dyn FnMut(Msg<Cone>) -> Result<()>) -> Result<Integrity> {
        for c in &self.0.commands {
            visit(Msg::Command(*c))?;
        }
        for f in self.0.frames.values() {
            visit(Msg::Frame(*f))?;
        }
        Ok(Integrity::default())
    }
}

fn run_commands_first(rec: &Recording, window: usize) -> ReplayOutcome {
    let mut src = CommandsFirst(rec.clone());
    let r = replay_in_window(
        &mut src,
        "echo",
        &mut || Ok(Box::new(Echo(0)) as Box<dyn ReplayTarget>),
        window,
    );
    let Ok(r) = r else { unreachable!("{r:?}") };
    r
}

#[test]
fn the_order_of_the_streams_in_the_file_does_not_change_the_outcome() {
    let mut rec = recording(&[0, 1, 2, 3, 4, 5, 6, 7], Some(5));
    rec.frames.remove(&2);
    let a = run(&rec);
    let b = run_commands_first(&rec, 1000);
    assert_eq!(a, b);
    assert_eq!(b.missing_frame, Some(2), "{b:?}");
    assert_eq!(
        (b.reproduced, b.excluded, b.window_dropped),
        (2 + 3, 3, 0),
        "{b:?}"
    );
}

#[test]
fn a_window_too_small_for_the_file_says_so_and_checks_less_never_diverges() {
    // Commands 4 ahead of their frames, a window of 2: commands are replayed
    // before their frames came, so they count as lacking, not as divergent.
    let rec = recording(&[0, 1, 2, 3, 4, 5], None);
    let o = run_commands_first(&rec, 2);
    assert!(o.window_dropped > 0, "{o:?}");
    assert_eq!(o.first_divergence, None, "{o:?}");
    assert_eq!(o.exit_code(), 3, "{o:?}");
    assert!(
        o.describe().contains("dropped from the replay's window"),
        "{}",
        o.describe()
    );
}

#[test]
fn memory_held_is_the_window_not_the_recording() {
    // 200 000 ticks, as the logger interleaves them, through a window of 4:
    // nothing dropped, every command reproduced.
    let ticks: Vec<u64> = (0..200_000).collect();
    let rec = recording(&ticks, Some(100_000));
    let o = replay_in_window(
        &mut rec.clone(),
        "echo",
        &mut || Ok(Box::new(Echo(0)) as Box<dyn ReplayTarget>),
        4,
    );
    let Ok(o) = o else { unreachable!("{o:?}") };
    assert!(o.all_reproduced(), "{o:?}");
    assert_eq!((o.segments.len(), o.window_dropped), (2, 0));
}
