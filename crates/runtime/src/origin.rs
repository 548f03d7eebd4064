//! Who is speaking on a stream: the process behind an iceoryx2 publisher, and
//! whether it is one of the run's own.
//!
//! iceoryx2 lists every port of a service in its dynamic configuration, each
//! with the id of its node, and a node id carries the process id of the node's
//! owner. So the pid behind a sample is the pid of the node owning the
//! publisher named in the sample's header. The run's own processes are the
//! launcher's descendants (`--launcher-pid`): a process can choose many things but
//! not its parent, so a same-user process started elsewhere is not one of them,
//! whatever it read of the run (the nonce included).
//!
//! What this cannot see: the node id is written by the publisher's process into
//! shared memory it may write. A same-user process that writes iceoryx2's
//! management segments directly, not through the iceoryx2 API, can claim another
//! pid (deploy/README.md, the threat model). Another user cannot open the
//! segments at all (they are 0600).
//!
//! Cost: a walk of a stream's publisher table in shared memory (no system call,
//! no allocation), plus one read of `/proc/<pid>/stat` per ancestor for the
//! ancestry; done when a publisher announces itself, never per sample.

use std::io::Read as _;

use maglev_types::{Handshake, Refusal, refusal};

use crate::ipc::{Factory, Payload};

/// The pid of the process owning the publisher `id` of a stream, if that
/// publisher is on it.
pub fn pid_of_publisher<T: Payload>(f: &Factory<T>, id: u128) -> Option<u32> {
    use iceoryx2::prelude::{CallbackProgression, ipc};
    use iceoryx2::service::port_factory::PortFactory as _;
    let mut pid = None;
    f.dynamic_config().list_publishers(|d| {
        if d.publisher_id.value() != id {
            return CallbackProgression::Continue;
        }
        pid = d
            .node_id
            .pid::<ipc::Service>()
            .ok()
            .and_then(|p| u32::try_from(p.value()).ok());
        CallbackProgression::Stop
    });
    pid
}

/// The pids of the publishers of some streams, learnt by walking their
/// publisher tables ([`KnownPublishers::learn`], each pass of a reader's loop), so
/// that a publisher that sent its last sample and left before the sample was read
/// (a controller's final statistics) is still known. Grows by one entry per new
/// publisher (the only allocation), up to [`KnownPublishers::MAX`].
#[derive(Debug, Default)]
pub struct KnownPublishers {
    known: Vec<(u128, Option<u32>)>,
}

impl KnownPublishers {
    /// Publishers remembered at most (the oldest are forgotten beyond).
    pub const MAX: usize = 4096;

    /// Room for `n` publishers before the first allocation.
    pub fn with_capacity(n: usize) -> Self {
        KnownPublishers {
            known: Vec::with_capacity(n),
        }
    }

    /// Notes every publisher of `f` not known yet.
    pub fn learn<T: Payload>(&mut self, f: &Factory<T>) {
        use iceoryx2::prelude::{CallbackProgression, ipc};
        use iceoryx2::service::port_factory::PortFactory as _;
        f.dynamic_config().list_publishers(|d| {
            let id = d.publisher_id.value();
            if !self.known.iter().any(|k| k.0 == id) {
                if self.known.len() >= Self::MAX {
                    self.known.remove(0);
                }
                let pid = d
                    .node_id
                    .pid::<ipc::Service>()
                    .ok()
                    .and_then(|p| u32::try_from(p.value()).ok());
                self.known.push((id, pid));
            }
            CallbackProgression::Continue
        });
    }

    /// The pid of publisher `id`: as learnt, else as it is on `f` now.
    pub fn pid<T: Payload>(&self, f: &Factory<T>, id: u128) -> Option<u32> {
        match self.known.iter().find(|k| k.0 == id) {
            Some(k) => k.1,
            None => pid_of_publisher(f, id),
        }
    }
}

/// For a live reader in the launcher's process (the soak's supervisor, the
/// launcher's watch of the binding): whether a publisher is one of the run's
/// processes, this process or a descendant of it, decided once per publisher.
#[derive(Debug)]
pub struct RunPublishers {
    root: u32,
    known: KnownPublishers,
    verdicts: Vec<(u128, bool)>,
    /// Samples of publishers that are not the run's own, dropped.
    pub foreign: u64,
}

impl RunPublishers {
    /// The publishers of the run whose launcher is this process.
    pub fn of_this_process() -> Self {
        RunPublishers {
            root: std::process::id(),
            known: KnownPublishers::with_capacity(16),
            verdicts: Vec::with_capacity(16),
            foreign: 0,
        }
    }

    /// Notes the publishers now on `f` (call before draining its subscriber).
    pub fn learn<T: Payload>(&mut self, f: &Factory<T>) {
        self.known.learn(f);
    }

    /// Whether the sample of publisher `id` on `f` is the run's own (counted in
    /// [`RunPublishers::foreign`] when not).
    pub fn is_own<T: Payload>(&mut self, f: &Factory<T>, id: u128) -> bool {
        self.is_own_as(f, id, None)
    }

    /// The pid of publisher `id` of `f` (as learnt, else as it is now).
    pub fn pid<T: Payload>(&self, f: &Factory<T>, id: u128) -> Option<u32> {
        self.known.pid(f, id)
    }

    /// Whether the sample of publisher `id` on `f` is the run's own and, when
    /// `speaker` names a pid, published by that process (a sample claiming to be
    /// the plant's from the plant's pid only); counted in
    /// [`RunPublishers::foreign`] when not.
    pub fn is_own_as<T: Payload>(
        &mut self,
        f: &Factory<T>,
        id: u128,
        speaker: Option<u32>,
    ) -> bool {
        let of_run = match self.verdicts.iter().find(|v| v.0 == id) {
            Some(v) => v.1,
            None => {
                let own = self
                    .known
                    .pid(f, id)
                    .is_some_and(|p| descends_from(p, self.root));
                self.verdicts.push((id, own));
                own
            }
        };
        let own = of_run && speaker.is_none_or(|s| self.known.pid(f, id) == Some(s));
        if !own {
            self.foreign += 1;
        }
        own
    }
}

/// The parent of `pid`, from `/proc/<pid>/stat` (no allocation: the path and the
/// line are on the stack).
pub fn parent_of(pid: u32) -> Option<u32> {
    use std::fmt::Write as _;
    let mut path = StackStr::<32>::default();
    write!(path, "/proc/{pid}/stat").ok()?;
    let mut f = std::fs::File::open(path.as_str()).ok()?;
    let mut buf = [0u8; 1024];
    let n = f.read(&mut buf).ok()?;
    // `pid (comm) state ppid …`: comm may hold spaces and parentheses, so the
    // fields start after the last ')'.
    let line = buf.get(..n)?;
    let close = line.iter().rposition(|&b| b == b')')?;
    let rest = std::str::from_utf8(line.get(close + 1..)?).ok()?;
    rest.split_ascii_whitespace().nth(1)?.parse().ok()
}

/// Whether `pid` is `root` or one of its descendants.
pub fn descends_from(pid: u32, root: u32) -> bool {
    let mut p = pid;
    // A process tree deeper than this is not a run's.
    for _ in 0..64 {
        if p == root {
            return true;
        }
        if p <= 1 {
            return false;
        }
        match parent_of(p) {
            Some(parent) => p = parent,
            None => return false,
        }
    }
    false
}

/// Who stands behind an announcement, as the plant sees it on its streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Origin {
    /// The pid of the process that published the announcement (the owner of the
    /// handshake sample's publisher), if its publisher is still there.
    pub sender: Option<u32>,
    /// The pid owning the announced command publisher, if it is on the command
    /// stream.
    pub command_owner: Option<u32>,
    /// The run's root (the launcher), if the run has one: the announcer must
    /// descend from it.
    pub root: Option<u32>,
}

impl Origin {
    /// Who stands behind the announcement `h`, sent by the publisher `sender` of
    /// the handshake stream `hello`, naming a publisher of the command stream
    /// `command`; `root`: the run's root, if it has one.
    pub fn of<C: Payload>(
        hello: &Factory<Handshake>,
        command: &Factory<C>,
        sender: u128,
        h: &Handshake,
        root: Option<u32>,
    ) -> Origin {
        Origin {
            sender: pid_of_publisher(hello, sender),
            command_owner: pid_of_publisher(command, h.publisher_id()),
            root,
        }
    }

    /// The refusal code for `h` from this origin, if any, in the order the checks
    /// run: the pid it claims is its sender's, its command publisher is on the
    /// stream and its own, it is one of the run's processes. No allocation (the
    /// plant's loop calls it when a successor announces itself).
    pub fn refusal(&self, h: &Handshake) -> Option<u32> {
        if self.sender != Some(h.pid) {
            Some(refusal::WRONG_PID)
        } else if self.command_owner != Some(h.pid) {
            Some(refusal::GHOST_PUBLISHER)
        } else if self.root.is_some_and(|r| !descends_from(h.pid, r)) {
            Some(refusal::NOT_OF_THIS_RUN)
        } else {
            None
        }
    }

    /// [`Origin::refusal`] with what was wrong in words.
    pub fn check(&self, h: &Handshake) -> Result<(), Refusal> {
        let Some(reason) = self.refusal(h) else {
            return Ok(());
        };
        let who =
            |p: Option<u32>| p.map_or("no process (gone)".to_string(), |p| format!("pid {p}"));
        let detail = match reason {
            refusal::WRONG_PID => format!(
                "it claims pid {} but was published by {}",
                h.pid,
                who(self.sender)
            ),
            refusal::GHOST_PUBLISHER => format!(
                "its command publisher {:032x} is {}",
                h.publisher_id(),
                match self.command_owner {
                    None => "not on the command stream".to_string(),
                    Some(p) => format!("owned by pid {p}, not by the announcer (pid {})", h.pid),
                }
            ),
            _ => format!(
                "pid {} was not started by this run's launcher (pid {})",
                h.pid,
                self.root.unwrap_or_default()
            ),
        };
        Err(Refusal::new(reason, detail))
    }
}

/// The run's processes whose word is taken on the `stats` and `events` streams
/// and the plant's 10 kHz streams: written by the logger at the start of its
/// recording (its `maglev-run` metadata), read back by the report and replay.
/// The controllers are whoever the plant bound (its `controller_bound` events).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Roster {
    /// The plant: the one publisher of the sensor stream when the logger opened it.
    pub plant: Option<u32>,
    /// The logger.
    pub logger: Option<u32>,
    /// The launcher (`maglev run`, `maglev soak`), when the run has one.
    pub launcher: Option<u32>,
    /// The process ids the plant bound as its controller (a plant-side bridge's,
    /// when bridged), in order.
    pub bound: Vec<u32>,
    /// The command publishers the plant bound, in order.
    pub bound_publishers: Vec<u128>,
}

/// The metadata keys of a [`Roster`].
const ROSTER_KEYS: [&str; 3] = ["plant_pid", "logger_pid", "launcher_pid"];

impl Roster {
    /// Its keys and values for the recording's metadata (empty: not known).
    pub fn to_metadata(&self) -> [(&'static str, String); 3] {
        let v = |p: Option<u32>| p.map_or_else(String::new, |p| p.to_string());
        [
            (ROSTER_KEYS[0], v(self.plant)),
            (ROSTER_KEYS[1], v(self.logger)),
            (ROSTER_KEYS[2], v(self.launcher)),
        ]
    }

    /// The roster in a recording's metadata; `None` for a recording made before
    /// the logger wrote one (its publishers cannot be checked).
    pub fn from_metadata(m: &std::collections::BTreeMap<String, String>) -> Option<Roster> {
        let get = |k: &str| m.get(k).map(|v| v.parse::<u32>().ok());
        Some(Roster {
            plant: get(ROSTER_KEYS[0])?,
            logger: get(ROSTER_KEYS[1])?,
            launcher: get(ROSTER_KEYS[2])?,
            ..Roster::default()
        })
    }

    /// Notes a binding the plant announced (`controller_bound`: the pid and the
    /// command publisher).
    pub fn bind(&mut self, pid: u32, publisher: u128) {
        self.bound.push(pid);
        self.bound_publishers.push(publisher);
    }

    /// Whether a sample of `stream` from the process `pid` (publisher
    /// `publisher`), claiming to be of the service `claimed` (`service_id`; for
    /// stats and events), is the run's own: the plant's streams only from the
    /// plant, commands only from a publisher the plant bound, statistics and
    /// events only from the process the claimed service is. `None`: not known yet
    /// (a controller's or bridge's statistics or events, before the plant bound
    /// its pid).
    pub fn verdict(
        &self,
        stream: maglev_types::Stream,
        pid: Option<u32>,
        publisher: u128,
        claimed: u32,
    ) -> Option<bool> {
        use maglev_types::{Stream, service_id};
        let is = |who: Option<u32>| Some(pid.is_some() && pid == who);
        match stream {
            Stream::Sensor | Stream::Truth => is(self.plant),
            // The plant publishes `controller_bound` before the frame a command
            // answers, but the logger's streams are drained and written in turns,
            // so a controller's first commands may be recorded before its binding:
            // they wait for it (foreign if it never comes).
            Stream::Command => self.bound_publishers.contains(&publisher).then_some(true),
            Stream::Handshake => Some(false),
            Stream::Stats | Stream::Events => match claimed {
                service_id::PLANT => is(self.plant),
                service_id::LOGGER => is(self.logger),
                service_id::LAUNCHER => is(self.launcher),
                service_id::CONTROLLER | service_id::BRIDGE => {
                    pid.is_some_and(|p| self.bound.contains(&p)).then_some(true)
                }
                _ => Some(false),
            },
        }
    }
}

/// A short string on the stack.
struct StackStr<const N: usize> {
    buf: [u8; N],
    len: usize,
}

impl<const N: usize> Default for StackStr<N> {
    fn default() -> Self {
        StackStr {
            buf: [0; N],
            len: 0,
        }
    }
}

impl<const N: usize> StackStr<N> {
    fn as_str(&self) -> &str {
        std::str::from_utf8(self.buf.get(..self.len).unwrap_or_default()).unwrap_or_default()
    }
}

impl<const N: usize> std::fmt::Write for StackStr<N> {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        let end = self.len + s.len();
        let dst = self.buf.get_mut(self.len..end).ok_or(std::fmt::Error)?;
        dst.copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_descends_from_its_parent_and_not_from_a_sibling() {
        let me = std::process::id();
        let parent = parent_of(me).unwrap();
        assert!(descends_from(me, me));
        assert!(descends_from(me, parent));
        assert!(descends_from(me, 1) || parent_of(parent).is_some());
        let child = std::process::Command::new("sleep")
            .arg("5")
            .spawn()
            .unwrap();
        assert!(descends_from(child.id(), me));
        assert!(!descends_from(me, child.id()), "a child is not an ancestor");
        assert_eq!(parent_of(u32::MAX), None);
        let mut child = child;
        let _ = child.kill();
        let _ = child.wait();
    }

    #[test]
    fn the_roster_takes_each_claim_only_from_its_process() {
        use maglev_types::{Stream, service_id};
        let mut r = Roster {
            plant: Some(10),
            logger: Some(11),
            launcher: Some(12),
            ..Roster::default()
        };
        let back = Roster::from_metadata(
            &r.to_metadata()
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
        );
        assert_eq!(back.as_ref(), Some(&r));
        assert_eq!(Roster::from_metadata(&Default::default()), None);
        let ev = |r: &Roster, pid, claim| r.verdict(Stream::Events, Some(pid), 7, claim);
        assert_eq!(ev(&r, 10, service_id::PLANT), Some(true));
        assert_eq!(ev(&r, 99, service_id::PLANT), Some(false));
        assert_eq!(ev(&r, 10, service_id::LOGGER), Some(false));
        assert_eq!(ev(&r, 12, service_id::LAUNCHER), Some(true));
        assert_eq!(ev(&r, 13, service_id::CONTROLLER), None, "not bound yet");
        assert_eq!(ev(&r, 13, 999), Some(false));
        assert_eq!(r.verdict(Stream::Truth, None, 7, 0), Some(false));
        assert_eq!(r.verdict(Stream::Sensor, Some(10), 7, 0), Some(true));
        assert_eq!(
            r.verdict(Stream::Command, Some(13), 7, 0),
            None,
            "a command waits for its publisher's binding"
        );
        r.bind(13, 7);
        assert_eq!(ev(&r, 13, service_id::CONTROLLER), Some(true));
        assert_eq!(ev(&r, 13, service_id::BRIDGE), Some(true));
        assert_eq!(r.verdict(Stream::Command, Some(13), 7, 0), Some(true));
        assert_eq!(r.verdict(Stream::Command, Some(13), 8, 0), None);
    }

    #[test]
    fn an_announcement_is_refused_for_each_wrong_origin() {
        let h = Handshake {
            pid: std::process::id(),
            ..Handshake::default()
        };
        let good = Origin {
            sender: Some(h.pid),
            command_owner: Some(h.pid),
            root: Some(h.pid),
        };
        assert_eq!(good.refusal(&h), None);
        assert!(good.check(&h).is_ok());
        let cases = [
            (
                Origin {
                    sender: Some(1),
                    ..good
                },
                refusal::WRONG_PID,
                "published by pid 1",
            ),
            (
                Origin {
                    sender: None,
                    ..good
                },
                refusal::WRONG_PID,
                "gone",
            ),
            (
                Origin {
                    command_owner: None,
                    ..good
                },
                refusal::GHOST_PUBLISHER,
                "not on the command stream",
            ),
            (
                Origin {
                    command_owner: Some(1),
                    ..good
                },
                refusal::GHOST_PUBLISHER,
                "owned by pid 1",
            ),
            (
                Origin {
                    root: Some(u32::MAX),
                    ..good
                },
                refusal::NOT_OF_THIS_RUN,
                "not started by this run's launcher",
            ),
        ];
        for (o, code, words) in cases {
            let r = o.check(&h).unwrap_err();
            assert_eq!(r.reason, code, "{o:?}");
            assert!(r.detail.contains(words), "{}", r.detail);
        }
    }
}
