//! Where a replay's inputs come from: a run's recording on disk ([`RunFile`],
//! read twice, streaming: its events, then its frames and commands) or one held
//! in memory ([`Recording`], for tests).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Result;
use maglev_report::records::{self, Damage, Item};
use maglev_types::{Cone, Machine, Stamped, Stream, event_kind};

/// A message a replay streams.
#[derive(Debug, Clone, Copy)]
pub enum Msg<M: Machine> {
    /// A sensor frame.
    Frame(M::Sensor),
    /// A command.
    Command(M::Command),
}

/// What a replay must know before it streams the frames and commands: where
/// controller processes were restarted, where the recording stops being at full
/// rate.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Preamble {
    /// Host publish times of the launcher's `controller_restarted` events, ns,
    /// sorted.
    pub restarts_ns: Vec<u64>,
    /// The last tick recorded at full rate, when a disk budget reduced the
    /// recording (the logger's first `recording_reduced` event).
    pub full_rate_until: Option<u64>,
}

/// How the reading of the frames and commands ended.
#[derive(Debug, Clone, Default)]
pub struct Integrity {
    /// The file ends in the middle of a record (a killed logger, a cut copy): what
    /// was read before was streamed.
    pub truncated: Option<String>,
    /// A chunk's checksum does not match: what was read before it was streamed.
    pub damaged: Option<String>,
    /// The damaged record the reading stopped at (it reads no further).
    pub damage: Vec<Damage>,
    /// Messages of publishers that are not the run's own: not streamed.
    pub foreign: u64,
}

/// A recording a replay reads: its preamble, then its frames and commands in
/// the order they were recorded.
pub trait Source<M: Machine = Cone> {
    /// The restarts and the end of the full-rate span.
    fn preamble(&mut self) -> Result<Preamble>;
    /// Gives every frame and command to `visit`, in the recording's order.
    fn stream(&mut self, visit: &mut dyn FnMut(Msg<M>) -> Result<()>) -> Result<Integrity>;
    /// What the plant sent on the replayed controller's align stream, in order
    /// (each stamped with the frame the controller aligned before). Default:
    /// nothing.
    fn aligns(&mut self) -> Result<Vec<M::Command>> {
        Ok(Vec::new())
    }
}

/// `DIR/run.mcap` (and its splits), through the report's one reader
/// ([`maglev_report::records`]): every chunk's checksum checked, only the run's
/// own publishers, a chunk in memory at a time. A truncated or damaged file gives
/// what was read before, and says so; a file that is not MCAP, or of another
/// contract, is an error naming the file.
#[derive(Debug, Clone)]
pub struct RunFile {
    path: PathBuf,
    /// Whose commands are replayed (`[[controllers]]`; `main` by default).
    controller: String,
}

impl RunFile {
    /// The recording of the run folder `dir`, with the controller `main`'s
    /// commands.
    pub fn new(dir: &Path) -> Self {
        Self::of(dir, maglev_types::MAIN_CONTROLLER)
    }

    /// The recording of the run folder `dir`, with the commands of the
    /// controller `name` (each is recorded on its own topic).
    pub fn of(dir: &Path, name: &str) -> Self {
        RunFile {
            path: dir.join("run.mcap"),
            controller: name.to_string(),
        }
    }
}

impl<M: Machine> Source<M> for RunFile {
    fn preamble(&mut self) -> Result<Preamble> {
        let mut p = Preamble::default();
        // Only the active controller is restarted (`main`, unless the run
        // names another active one: then its restarts cut no segment here).
        let main = self.controller == maglev_types::MAIN_CONTROLLER;
        records::read::<M>(
            &self.path,
            &[Stream::Events],
            records::OnDamage::Stop,
            |_, _, item| {
                if let Item::Event(e) = item {
                    if main && e.kind == event_kind::CONTROLLER_RESTARTED {
                        p.restarts_ns.push(e.publish_time_ns);
                    }
                    if e.kind == event_kind::RECORDING_REDUCED && p.full_rate_until.is_none() {
                        p.full_rate_until = Some(e.a[0]);
                    }
                }
                Ok(())
            },
        )?;
        p.restarts_ns.sort_unstable();
        Ok(p)
    }

    fn aligns(&mut self) -> Result<Vec<M::Command>> {
        Ok(records::read_aligns::<M>(&self.path, &self.controller)?.0)
    }

    fn stream(&mut self, visit: &mut dyn FnMut(Msg<M>) -> Result<()>) -> Result<Integrity> {
        let want = [Stream::Sensor, Stream::Command];
        let out = records::read_controller::<M>(
            &self.path,
            &want,
            records::OnDamage::Stop,
            &self.controller,
            |_, _, item| match item {
                Item::Sensor(f) => visit(Msg::Frame(f)),
                Item::Command(c) => visit(Msg::Command(c)),
                Item::Truth(_) | Item::Stats(_) | Item::Event(_) => Ok(()),
            },
        )?;
        Ok(Integrity {
            truncated: out.truncated,
            damaged: out.damaged,
            damage: out.damage,
            foreign: out.foreign.values().sum(),
        })
    }
}

/// A recording held in memory (tests): its frames by tick, its commands in
/// order. Streamed as a logger records them: before each command, the frames up
/// to its tick; the frames after the last command at the end.
#[derive(Debug, Clone)]
pub struct Recording<M: Machine = Cone> {
    /// Sensor frames by tick.
    pub frames: BTreeMap<u64, M::Sensor>,
    /// Commands in the order they were recorded.
    pub commands: Vec<M::Command>,
    /// Restarts and the full-rate span.
    pub preamble: Preamble,
    /// The align samples of the replayed controller.
    pub aligns: Vec<M::Command>,
    /// How its reading ends.
    pub integrity: Integrity,
}

impl<M: Machine> Default for Recording<M> {
    fn default() -> Self {
        Recording {
            frames: BTreeMap::new(),
            commands: Vec::new(),
            preamble: Preamble::default(),
            aligns: Vec::new(),
            integrity: Integrity::default(),
        }
    }
}

impl<M: Machine> Source<M> for Recording<M> {
    fn preamble(&mut self) -> Result<Preamble> {
        Ok(self.preamble.clone())
    }

    fn aligns(&mut self) -> Result<Vec<M::Command>> {
        Ok(self.aligns.clone())
    }

    fn stream(&mut self, visit: &mut dyn FnMut(Msg<M>) -> Result<()>) -> Result<Integrity> {
        let mut frames = self.frames.values().peekable();
        for c in &self.commands {
            while let Some(f) = frames.next_if(|f| f.tick() <= c.tick()) {
                visit(Msg::Frame(*f))?;
            }
            visit(Msg::Command(*c))?;
        }
        for f in frames {
            visit(Msg::Frame(*f))?;
        }
        Ok(self.integrity.clone())
    }
}
