//! `maglev replay RUN_DIR`: feeds a recording's sensor frames, in the order the
//! controller answered them, through the built-in controller in this process and
//! compares every command with the recorded one, bit for bit (host timestamps
//! excluded: `frame_publish_time_ns`, `receive_time_ns`, `publish_time_ns`).
//!
//! Works on realtime recordings (frames the controller skipped are skipped again:
//! only answered frames are fed) and on lockstep ones. A frame the recording lacks
//! ends the replay there: the controller saw it, so its state after it is unknown.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{Context, Result};
use maglev_controller::{Controller, PidController};
use maglev_types::desc::Described;
use maglev_types::{ActuatorCommand, SensorFrame};
use serde::Serialize;

/// What a replay found.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ReplayOutcome {
    /// Commands in the recording.
    pub commands: u64,
    /// Commands replayed before the end or the first divergence.
    pub replayed: u64,
    /// Commands reproduced bit-exact.
    pub reproduced: u64,
    /// The first divergent command: its tick and the fields that differ.
    pub first_divergence: Option<(u64, Vec<String>)>,
    /// The first answered frame the recording lacks (the replay stopped there).
    pub missing_frame: Option<u64>,
    /// Sensor frames in the recording.
    pub frames: u64,
    /// Recorded frames no command answered (skipped by the controller, or their
    /// command was lost).
    pub unanswered_frames: u64,
}

impl ReplayOutcome {
    /// Every recorded command reproduced bit-exact.
    pub fn all_reproduced(&self) -> bool {
        self.commands > 0 && self.reproduced == self.commands
    }
}

/// The fields of two commands that differ in any bit (timestamps excluded).
fn differing(a: &ActuatorCommand, b: &ActuatorCommand) -> Vec<String> {
    let mut d = Vec::new();
    if a.tick != b.tick {
        d.push("tick".to_string());
    }
    for i in 0..a.control_currents_a.len() {
        if a.control_currents_a[i].to_bits() != b.control_currents_a[i].to_bits() {
            d.push(format!(
                "control_currents_a[{i}] (recorded {:e}, replayed {:e})",
                a.control_currents_a[i], b.control_currents_a[i]
            ));
        }
    }
    if a.axial_imbalance_a.to_bits() != b.axial_imbalance_a.to_bits() {
        d.push(format!(
            "axial_imbalance_a (recorded {:e}, replayed {:e})",
            a.axial_imbalance_a, b.axial_imbalance_a
        ));
    }
    if a.controller_id != b.controller_id {
        d.push("controller_id".to_string());
    }
    if a.status != b.status {
        d.push("status".to_string());
    }
    if a.reserved != b.reserved {
        d.push("reserved".to_string());
    }
    d
}

/// Replays the recording in `dir` through the built-in controller of its
/// `config.toml`.
pub fn replay_builtin(dir: &Path) -> Result<ReplayOutcome> {
    let cfg = crate::report::read_config(dir)?;
    let mcap_path = dir.join("run.mcap");
    let bytes =
        std::fs::read(&mcap_path).with_context(|| format!("reading {}", mcap_path.display()))?;
    let mut frames: HashMap<u64, SensorFrame> = HashMap::new();
    let mut commands: Vec<ActuatorCommand> = Vec::new();
    let stream = mcap::MessageStream::new(&bytes)
        .with_context(|| format!("opening {}", mcap_path.display()))?;
    for item in stream {
        // A truncated file: replay what was read.
        let Ok(msg) = item else { break };
        if msg.channel.message_encoding != "cdr" {
            anyhow::bail!(
                "{} records {} as {}: replay needs a CDR recording (recordings made before the CDR logger are JSON)",
                mcap_path.display(),
                msg.channel.topic,
                msg.channel.message_encoding
            );
        }
        match msg.channel.topic.as_str() {
            maglev_logger::topics::SENSOR => {
                let f = SensorFrame::read_cdr(&msg.data).context("a sensor frame")?;
                frames.insert(f.tick, f);
            }
            maglev_logger::topics::COMMAND => {
                commands.push(ActuatorCommand::read_cdr(&msg.data).context("a command")?);
            }
            _ => {}
        }
    }
    let mut ctl = PidController::new(&cfg.controller).context("building the controller")?;
    let mut out = ReplayOutcome {
        commands: commands.len() as u64,
        frames: frames.len() as u64,
        ..ReplayOutcome::default()
    };
    let answered: std::collections::HashSet<u64> = commands.iter().map(|c| c.tick).collect();
    for rec in &commands {
        let Some(frame) = frames.get(&rec.tick) else {
            out.missing_frame = Some(rec.tick);
            break;
        };
        let mut cmd = ctl.step(frame);
        cmd.tick = frame.tick;
        out.replayed += 1;
        let d = differing(rec, &cmd);
        if d.is_empty() {
            out.reproduced += 1;
        } else {
            out.first_divergence = Some((rec.tick, d));
            break;
        }
    }
    out.unanswered_frames = out.frames.saturating_sub(answered.len() as u64);
    Ok(out)
}
