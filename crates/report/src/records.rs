//! The one reader of a run's recording (`run.mcap`, and its further parts
//! `run.0001.mcap`, … when `[logger] split_mb` split it: read in order as one
//! stream, the roster and the publishers carried across), for the report and
//! replay: streaming (a chunk at a time, never the whole file in memory), every chunk's
//! CRC checked before any of its messages is used, each message decoded once into
//! this build's typed record, and each kept only if its publisher is the run's
//! own.
//!
//! The logger records each publisher on a channel of its own, whose metadata name
//! the publisher and the pid owning it, and writes the run's roster (the plant's,
//! its own and the launcher's pid) at the start. [`Roster::verdict`] decides per
//! message: the plant's streams only from the plant, commands only from a
//! publisher the plant bound, statistics and events only from the process the
//! service they claim is. A controller's statistics or events before the plant
//! bound its pid wait until it does; what is never bound is foreign. Foreign
//! messages are counted per stream and per publisher ([`Outcome`]) and never
//! reach the caller.

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;

use anyhow::{Context, Result, bail};
use maglev_runtime::origin::Roster;
use maglev_types::desc::Described;
use maglev_types::{Event, LoopStats, Machine, Stream, event_kind, service_id};
use serde::{Deserialize, Serialize};

/// A recorded message, decoded.
#[derive(Debug, Clone, Copy)]
#[expect(
    clippy::large_enum_variant,
    reason = "each item is copied once to the caller; boxing would allocate per message"
)]
pub enum Item<M: Machine> {
    /// A sensor frame.
    Sensor(M::Sensor),
    /// A command.
    Command(M::Command),
    /// A truth sample.
    Truth(M::Truth),
    /// Loop statistics.
    Stats(LoopStats),
    /// An event.
    Event(Event),
}

/// Whether a publisher's messages were taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// The run's own: used.
    Verified,
    /// Not the run's own (or never bound): counted, not used.
    Foreign,
    /// The recording has no roster (made before publishers were recorded): used,
    /// unchecked.
    Unchecked,
}

/// One publisher of the recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PublisherReport {
    /// The stream (`sensor`, `command`, `truth`, `stats`, `events`).
    pub stream: String,
    /// Its iceoryx2 publisher id (32 hex digits), or `logger` for the logger's own.
    pub publisher: String,
    /// The pid owning it, when the logger could see it.
    pub pid: Option<u32>,
    /// Its messages read.
    pub messages: u64,
    /// Its messages not used (foreign).
    pub foreign: u64,
    /// Whether its messages were taken.
    pub verdict: Verdict,
}

/// What reading a recording found besides its messages.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    /// The roster (`None`: a recording without one; nothing was checked).
    pub roster: Option<Roster>,
    /// Every publisher, in the order of their channels.
    pub publishers: Vec<PublisherReport>,
    /// Messages used, per topic (`/maglev/sensor`, …).
    pub used: BTreeMap<String, u64>,
    /// Foreign messages, per stream name.
    pub foreign: BTreeMap<String, u64>,
    /// Messages that did not decode as this build's types.
    pub undecodable: u64,
    /// The file ended before its footer, or a record could not be read: what was
    /// read before is used. Says where and why.
    pub truncated: Option<String>,
    /// A record is damaged (a chunk's checksum, its compression, its parse): the
    /// first one, where and why. Damaged chunks are skipped, the rest is read.
    pub damaged: Option<String>,
    /// Damaged records skipped.
    pub damaged_records: u64,
    /// Every damaged record, in file order (the first [`MAX_DAMAGED`]).
    pub damage: Vec<Damage>,
}

/// Where a damaged record of a recording lies: its bytes, and the ticks of the
/// messages it held.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Damage {
    /// The part of the recording it is in (0: `run.mcap`, n: `run.000n.mcap`; see
    /// `[logger] split_mb`).
    #[serde(default)]
    pub part: u32,
    /// Its bytes in that file, `[start, end)`.
    pub bytes: (u64, u64),
    /// The first and last tick of its messages, from the file's chunk index
    /// (`None`: the record is not an indexed chunk, or the index is unreadable:
    /// a truncated or damaged summary).
    pub ticks: Option<(u64, u64)>,
}

impl Damage {
    /// "bytes A–B (ticks X–Y)".
    pub fn describe(&self) -> String {
        format!(
            "{}bytes {}–{} ({})",
            if self.part == 0 {
                String::new()
            } else {
                format!(
                    "part {} ({}), ",
                    self.part,
                    maglev_logger::part_path(Path::new("run.mcap"), self.part).display()
                )
            },
            self.bytes.0,
            self.bytes.1,
            match self.ticks {
                Some((a, b)) => format!("its messages are of ticks {a}–{b}"),
                None => "its ticks are not known: the file's chunk index does not list it".into(),
            }
        )
    }
}

/// A channel: whose messages on which stream.
#[derive(Debug, Clone, Copy)]
struct Channel {
    stream: Option<Stream>,
    cdr: bool,
    publisher: u128,
    pid: Option<u32>,
    /// Index into [`Outcome::publishers`].
    index: usize,
    /// The align stream read ([`read_aligns`]): the plant's.
    align: bool,
}

/// At most this many messages wait for their publisher's binding; beyond, the
/// oldest is counted as foreign (a stranger's flood cannot push out the few
/// messages a controller sent just before its binding was recorded).
const MAX_PENDING: usize = 4096;

/// The reading state: channels, roster, the messages waiting for a binding.
struct Reader<M: Machine> {
    /// The channels of the part being read.
    channels: BTreeMap<u16, Channel>,
    /// Messages waiting for their publisher's binding, with their channel (a
    /// binding may come in a later part, whose channel ids are its own).
    pending: VecDeque<(Channel, u64, Item<M>)>,
    /// The part being read (0: the first file).
    part: u32,
    /// The log time of the last message read, ns.
    last_log_time: Option<u64>,
    /// The simulated time of one tick, ns: from the run's metadata, else learnt
    /// from the 10 kHz streams (their log time is tick × period).
    period_ns: Option<u64>,
    /// The byte offset where the last record read whole ended.
    record_end: u64,
    /// The topic read as the command stream: the controller `main`'s, or the
    /// one [`read_controller`] names (the other controllers' are not read).
    command_topic: String,
    /// The align topic read ([`read_aligns`]), if one is.
    align_topic: Option<String>,
    out: Outcome,
}

/// How to go on past a damaged chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnDamage {
    /// Skip it and read the rest (the report: counts and maxima of what is there).
    Skip,
    /// Stop there (replay: a controller's state after a gap is not the recorded one).
    Stop,
}

/// Reads the recording whose first file is `path`, and its further parts
/// (`[logger] split_mb`: `run.0001.mcap`, … in order, as one stream), giving each
/// message of the streams in `want` that its publisher is the run's own to
/// `visit` (log time, ns; the pid of its publisher's process, when the logger
/// saw it; the item), in file order.
pub fn read<M: Machine>(
    path: &Path,
    want: &[Stream],
    on_damage: OnDamage,
    visit: impl FnMut(u64, Option<u32>, Item<M>) -> Result<()>,
) -> Result<Outcome> {
    read_controller(path, want, on_damage, maglev_types::MAIN_CONTROLLER, visit)
}

/// [`read`] with the commands of the controller `name` as the command stream
/// (`[[controllers]]`: each one's are recorded on its own topic,
/// `maglev_logger::topics::command_of`).
pub fn read_controller<M: Machine>(
    path: &Path,
    want: &[Stream],
    on_damage: OnDamage,
    name: &str,
    visit: impl FnMut(u64, Option<u32>, Item<M>) -> Result<()>,
) -> Result<Outcome> {
    let command_topic = maglev_logger::topics::command_of(name);
    read_topics(path, want, on_damage, (command_topic, None), visit)
}

/// The samples the plant sent on the align stream of the controller `name`
/// (`maglev_logger::topics::align_of`), in order: the commands it applied last
/// before it made that controller the active one, each stamped with the frame
/// the controller aligned before. Only the plant's; read to the first damage.
pub fn read_aligns<M: Machine>(path: &Path, name: &str) -> Result<(Vec<M::Command>, Outcome)> {
    let mut aligns = Vec::new();
    let topics = (String::new(), Some(maglev_logger::topics::align_of(name)));
    let out = read_topics::<M>(path, &[], OnDamage::Stop, topics, |_, _, item| {
        if let Item::Command(c) = item {
            aligns.push(c);
        }
        Ok(())
    })?;
    Ok((aligns, out))
}

/// [`read`] with `command_topic` read as the command stream and `align_topic`,
/// if given, as an align stream (given to `visit` as commands).
fn read_topics<M: Machine>(
    path: &Path,
    want: &[Stream],
    on_damage: OnDamage,
    (command_topic, align_topic): (String, Option<String>),
    mut visit: impl FnMut(u64, Option<u32>, Item<M>) -> Result<()>,
) -> Result<Outcome> {
    let mut r = Reader::<M> {
        command_topic,
        align_topic,
        channels: BTreeMap::new(),
        pending: VecDeque::new(),
        part: 0,
        last_log_time: None,
        period_ns: None,
        record_end: 0,
        out: Outcome::default(),
    };
    for (n, file) in maglev_logger::parts(path).iter().enumerate() {
        r.part = u32::try_from(n).unwrap_or(u32::MAX);
        r.channels.clear();
        r.record_end = 0;
        read_part(&mut r, file, want, on_damage, &mut visit)?;
        let cut = r.out.truncated.is_some() || r.out.damaged.is_some();
        if (cut && on_damage == OnDamage::Stop) || r.out.damaged_records > MAX_DAMAGED {
            break;
        }
    }
    r.finish();
    Ok(r.out)
}

/// Reads one file of the recording into `r`.
fn read_part<M: Machine>(
    r: &mut Reader<M>,
    path: &Path,
    want: &[Stream],
    on_damage: OnDamage,
    visit: &mut impl FnMut(u64, Option<u32>, Item<M>) -> Result<()>,
) -> Result<()> {
    let mut file =
        std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
    check_magic(&mut file, path)?;
    use std::io::Seek as _;
    file.rewind()
        .with_context(|| format!("reading {}", path.display()))?;
    // A damaged length field is refused, not allocated: no record (a chunk
    // decompressed included) is longer than 100 times the file, between 64 MiB and
    // 2 GiB (the logger's chunks are 1 MiB by default, at most 1 GiB).
    let len = file.metadata().map_or(0, |m| m.len());
    let limit =
        usize::try_from(len.saturating_mul(100).clamp(64 << 20, 2 << 30)).unwrap_or(usize::MAX);
    // Bytes of the file read so far.
    let mut offset = 0;
    let mut reader = linear_reader(true, limit);
    let mut last_stop = None;
    loop {
        let stop = read_until_stopped(&mut reader, &mut file, &mut offset, r, path, want, visit)?;
        let Some((e, at)) = stop else { break };
        // No progress since the last stop: nothing more can be read.
        let stuck = last_stop == Some(at);
        last_stop = Some(at);
        let resumable = r.stopped(path, &e, at) && !stuck;
        // A damaged chunk is skipped: the reading resumes at the next record (the
        // reader asks for exactly a record's bytes, so `offset` is the end of the
        // damaged one). The data section's checksum cannot hold after a skip.
        if !resumable || on_damage == OnDamage::Stop || r.out.damaged_records > MAX_DAMAGED {
            break;
        }
        file.seek(std::io::SeekFrom::Start(offset))
            .with_context(|| format!("reading {}", path.display()))?;
        reader = linear_reader(false, limit);
    }
    let part = r.part;
    if r.out.damage.iter().any(|d| d.part == part)
        && let (Some(period), Some(chunks)) = (r.period_ns, chunk_index(&mut file, len, limit))
    {
        for d in r.out.damage.iter_mut().filter(|d| d.part == part) {
            d.ticks = chunks
                .iter()
                .find(|c| c.chunk_start_offset == d.bytes.0)
                .map(|c| (c.message_start_time / period, c.message_end_time / period));
        }
    }
    Ok(())
}

/// The chunk index of the file's summary section, if it can be read (`None`: no
/// summary, a truncated file, a damaged summary).
fn chunk_index(
    file: &mut std::fs::File,
    len: u64,
    limit: usize,
) -> Option<Vec<mcap::records::ChunkIndex>> {
    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::io::{Read as _, Seek as _};
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(len)
            .with_record_length_limit(limit),
    );
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).ok()?;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => reader.notify_seeked(file.seek(to).ok()?),
        }
    }
    Some(reader.finish()?.chunk_indexes)
}

/// A file that is not MCAP at all.
#[derive(Debug, thiserror::Error)]
#[error("{} is not an MCAP file (it does not start with the MCAP magic bytes)", path.display())]
pub struct NotMcap {
    /// The file.
    pub path: std::path::PathBuf,
}

fn check_magic(file: &mut std::fs::File, path: &Path) -> Result<()> {
    use std::io::Read as _;
    let mut magic = [0u8; 8];
    if file.read_exact(&mut magic).is_err() || magic != mcap::MAGIC {
        return Err(NotMcap {
            path: path.to_path_buf(),
        }
        .into());
    }
    Ok(())
}

/// Damaged records skipped at most before the reading gives up.
pub const MAX_DAMAGED: u64 = 1000;

/// A reader of records from the start of the file (or a resumed position):
/// every chunk's checksum checked before any of its messages is used, and the
/// data section's (which covers the start magic) when reading from the start.
fn linear_reader(from_start: bool, record_limit: usize) -> mcap::sans_io::LinearReader {
    mcap::sans_io::LinearReader::new_with_options(
        mcap::sans_io::LinearReaderOptions::default()
            .with_record_length_limit(record_limit)
            .with_skip_start_magic(!from_start)
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(from_start),
    )
}

/// Feeds `reader` from `file` and hands each record to `r`, until the end (`None`)
/// or an error (`Some`, with the offset it happened at).
fn read_until_stopped<M: Machine>(
    reader: &mut mcap::sans_io::LinearReader,
    file: &mut std::fs::File,
    offset: &mut u64,
    r: &mut Reader<M>,
    path: &Path,
    want: &[Stream],
    visit: &mut impl FnMut(u64, Option<u32>, Item<M>) -> Result<()>,
) -> Result<Option<(mcap::McapError, u64)>> {
    while let Some(event) = reader.next_event() {
        let (opcode, data) = match event {
            Ok(mcap::sans_io::LinearReadEvent::ReadRequest(need)) => {
                use std::io::Read as _;
                let n = file
                    .read(reader.insert(need))
                    .with_context(|| format!("reading {}", path.display()))?;
                reader.notify_read(n);
                *offset += n as u64;
                continue;
            }
            Ok(mcap::sans_io::LinearReadEvent::Record { opcode, data }) => (opcode, data),
            Err(e) => return Ok(Some((e, *offset))),
        };
        match mcap::parse_record(opcode, data) {
            Ok(rec) => {
                r.record(rec, path, want, visit)?;
                r.record_end = *offset;
            }
            Err(e) => return Ok(Some((e, *offset))),
        }
    }
    Ok(None)
}

impl<M: Machine> Reader<M> {
    /// The reader stopped at `e`, `offset` bytes into the file: the file ends
    /// before its footer (truncated), or a record is damaged (a checksum, a
    /// compression stream or a record that does not parse). What was read before
    /// is used; nothing of a damaged chunk is. Returns whether to resume after it.
    fn stopped(&mut self, path: &Path, e: &mcap::McapError, offset: u64) -> bool {
        let after = match self.last_log_time {
            Some(t) => format!("after {:.4} s of simulated time", t as f64 * 1e-9),
            None => "before any message".to_string(),
        };
        match e {
            mcap::McapError::BadDataCrc { .. } => {
                // Implied by a skipped chunk; alone, the damage is outside the chunks.
                if self.out.damaged.is_none() {
                    self.out.damaged = Some(format!(
                        "{}: {e}: every chunk's own checksum passed, so every message was read intact; the damage is in the index records between them",
                        path.display()
                    ));
                }
                false
            }
            mcap::McapError::UnexpectedEof => {
                self.out.truncated.get_or_insert(format!(
                    "{}: it ends in the middle of a record at byte {offset}, {after}",
                    path.display()
                ));
                false
            }
            _ => {
                self.out.damaged_records += 1;
                if self.out.damaged.is_none() {
                    self.out.damaged = Some(format!(
                        "{}: {e}, in the record of bytes {}–{offset}, {after}",
                        path.display(),
                        self.record_end
                    ));
                }
                self.out.damage.push(Damage {
                    part: self.part,
                    bytes: (self.record_end, offset),
                    ticks: None,
                });
                // The reading resumes after this record.
                self.record_end = offset;
                true
            }
        }
    }

    fn record(
        &mut self,
        rec: mcap::records::Record<'_>,
        path: &Path,
        want: &[Stream],
        visit: &mut impl FnMut(u64, Option<u32>, Item<M>) -> Result<()>,
    ) -> Result<()> {
        match rec {
            // Every part repeats the run's metadata; the roster is the first's (the
            // bindings made since are kept).
            mcap::records::Record::Metadata(m) if m.name == "maglev-run" && self.part == 0 => {
                self.out.roster = Roster::from_metadata(&m.metadata);
                let period = m.metadata.get(maglev_logger::PERIOD_KEY);
                if let Some(p) = period.and_then(|p| p.parse().ok()).filter(|&p: &u64| p > 0) {
                    self.period_ns = Some(p);
                }
            }
            mcap::records::Record::Channel(c) => self.channel(&c, path)?,
            mcap::records::Record::Message { header, data } => {
                self.message(header.channel_id, header.log_time, &data, want, visit)?;
            }
            _ => {}
        }
        Ok(())
    }

    /// A channel: its stream, its publisher; a type of another build is an error
    /// naming both.
    fn channel(&mut self, c: &mcap::records::Channel, path: &Path) -> Result<()> {
        use maglev_logger::topics;
        let align = self.align_topic.as_ref() == Some(&c.topic);
        let stream = if c.topic == self.command_topic || align {
            Some(Stream::Command)
        } else if c.topic.starts_with(topics::COMMAND) {
            // Another controller's commands.
            None
        } else {
            topics::stream(&c.topic).ok()
        };
        if let (Some(s), Some(recorded)) = (stream, c.metadata.get("maglev_type")) {
            let ours = s.payload_for(&M::DESC).type_name;
            if recorded != ours {
                bail!(
                    "{}: not readable by this build: {} was recorded as `{recorded}`, this build reads `{ours}` (a recording of an earlier contract, or of another machine than the config's `{}`)",
                    path.display(),
                    c.topic,
                    M::DESC.name
                );
            }
        }
        let id = c.metadata.get("publisher_id").map(String::as_str);
        let publisher = match id {
            Some("logger") => maglev_logger::OWN_PUBLISHER,
            Some(hex) => u128::from_str_radix(hex, 16).unwrap_or(u128::MAX),
            None => u128::MAX,
        };
        let pid = c.metadata.get("publisher_pid").and_then(|p| p.parse().ok());
        let report = PublisherReport {
            stream: stream.map_or_else(|| c.topic.clone(), |s| s.suffix().to_string()),
            publisher: id.unwrap_or("").to_string(),
            pid,
            messages: 0,
            foreign: 0,
            verdict: Verdict::Unchecked,
        };
        // A publisher of an earlier part is the same one again.
        let index = self
            .out
            .publishers
            .iter()
            .position(|p| {
                (&p.stream, &p.publisher, p.pid) == (&report.stream, &report.publisher, pid)
            })
            .unwrap_or_else(|| {
                self.out.publishers.push(report);
                self.out.publishers.len() - 1
            });
        self.channels.insert(
            c.id,
            Channel {
                stream,
                cdr: c.message_encoding == "cdr",
                publisher,
                pid,
                index,
                align,
            },
        );
        Ok(())
    }

    fn message(
        &mut self,
        channel: u16,
        log_time: u64,
        data: &[u8],
        want: &[Stream],
        visit: &mut impl FnMut(u64, Option<u32>, Item<M>) -> Result<()>,
    ) -> Result<()> {
        let Some(&ch) = self.channels.get(&channel) else {
            return Ok(());
        };
        self.last_log_time = Some(log_time);
        if ch.align {
            return self.align_message(ch, log_time, data, visit);
        }
        // Events are always read: the plant's bindings make the roster.
        let Some(stream) = ch
            .stream
            .filter(|s| want.contains(s) || *s == Stream::Events)
        else {
            return Ok(());
        };
        let Some(item) = ch.cdr.then(|| decode::<M>(stream, data)).flatten() else {
            self.out.undecodable += 1;
            return Ok(());
        };
        let (index, pid, publisher) = (ch.index, ch.pid, ch.publisher);
        self.out.publishers[index].messages += 1;
        let verdict = match &self.out.roster {
            None => Some(true),
            Some(r) => r.verdict(stream, pid, publisher, claimed(&item)),
        };
        match verdict {
            Some(true) => self.take(ch, log_time, item, want, visit)?,
            Some(false) => self.foreign(index, stream),
            None => {
                if self.pending.len() >= MAX_PENDING
                    && let Some((old, _, _)) = self.pending.pop_front()
                {
                    self.foreign(old.index, old.stream.unwrap_or(Stream::Events));
                }
                self.pending.push_back((ch, log_time, item));
            }
        }
        Ok(())
    }

    /// A message of the align stream read: the plant's are given to `visit`
    /// (as commands), any other process's are foreign.
    fn align_message(
        &mut self,
        ch: Channel,
        log_time: u64,
        data: &[u8],
        visit: &mut impl FnMut(u64, Option<u32>, Item<M>) -> Result<()>,
    ) -> Result<()> {
        let Some(cmd) = ch.cdr.then(|| M::Command::read_cdr(data)).flatten() else {
            self.out.undecodable += 1;
            return Ok(());
        };
        self.out.publishers[ch.index].messages += 1;
        let plants = match &self.out.roster {
            None => true,
            Some(r) => r.verdict(Stream::Sensor, ch.pid, ch.publisher, 0) == Some(true),
        };
        if !plants {
            self.foreign(ch.index, Stream::Command);
            return Ok(());
        }
        let topic = self.align_topic.clone().unwrap_or_default();
        *self.out.used.entry(topic).or_insert(0) += 1;
        visit(log_time, ch.pid, Item::Command(cmd))
    }

    /// A message of the run's own: to the caller; a binding of the plant's goes
    /// into the roster and releases what waited for it.
    fn take(
        &mut self,
        ch: Channel,
        log_time: u64,
        item: Item<M>,
        want: &[Stream],
        visit: &mut impl FnMut(u64, Option<u32>, Item<M>) -> Result<()>,
    ) -> Result<()> {
        let stream = ch.stream.unwrap_or(Stream::Events);
        let p = &mut self.out.publishers[ch.index];
        if p.verdict != Verdict::Foreign {
            p.verdict = if self.out.roster.is_some() {
                Verdict::Verified
            } else {
                Verdict::Unchecked
            };
        }
        *self
            .out
            .used
            .entry(maglev_logger::topics::of(stream).to_string())
            .or_insert(0) += 1;
        let binding = match item {
            Item::Event(e)
                if e.service == service_id::PLANT && e.kind == event_kind::CONTROLLER_BOUND =>
            {
                Some((e.value as u32, maglev_types::join_u128([e.a[2], e.a[3]])))
            }
            _ => None,
        };
        if self.period_ns.is_none()
            && let Some(tick) = item.tick().filter(|&t| t > 0)
            && log_time.is_multiple_of(tick)
        {
            self.period_ns = Some(log_time / tick).filter(|&p| p > 0);
        }
        if want.contains(&stream) {
            visit(log_time, ch.pid, item)?;
        }
        if let (Some((pid, publisher)), Some(r)) = (binding, self.out.roster.as_mut()) {
            r.bind(pid, publisher);
            self.release(want, visit)?;
        }
        Ok(())
    }

    /// Gives what waited for a binding that has now come, in order.
    fn release(
        &mut self,
        want: &[Stream],
        visit: &mut impl FnMut(u64, Option<u32>, Item<M>) -> Result<()>,
    ) -> Result<()> {
        let waiting = std::mem::take(&mut self.pending);
        for (ch, log_time, item) in waiting {
            let (stream, pid, publisher) =
                (ch.stream.unwrap_or(Stream::Events), ch.pid, ch.publisher);
            let verdict = self
                .out
                .roster
                .as_ref()
                .and_then(|r| r.verdict(stream, pid, publisher, claimed(&item)));
            match verdict {
                Some(true) => self.take(ch, log_time, item, want, visit)?,
                _ => self.pending.push_back((ch, log_time, item)),
            }
        }
        Ok(())
    }

    fn foreign(&mut self, index: usize, stream: Stream) {
        let p = &mut self.out.publishers[index];
        p.foreign += 1;
        p.verdict = Verdict::Foreign;
        *self
            .out
            .foreign
            .entry(stream.suffix().to_string())
            .or_insert(0) += 1;
    }

    /// What still waits at the end was never bound: foreign.
    fn finish(&mut self) {
        if let (Some(text), Some(first)) = (&mut self.out.damaged, self.out.damage.first()) {
            text.push_str(&match first.ticks {
                Some((a, b)) => format!("; its messages are of ticks {a}–{b}"),
                None => {
                    "; its ticks are not known (the file's chunk index does not list it)".into()
                }
            });
            if let [_, rest @ ..] = self.out.damage.as_slice()
                && !rest.is_empty()
            {
                let more: Vec<String> = rest.iter().take(4).map(Damage::describe).collect();
                text.push_str(&format!(
                    "; {} damaged records in all, the next: {}{}",
                    self.out.damage.len(),
                    more.join("; "),
                    if rest.len() > 4 { "; …" } else { "" }
                ));
            }
        }
        for (ch, _, _) in std::mem::take(&mut self.pending) {
            self.foreign(ch.index, ch.stream.unwrap_or(Stream::Events));
        }
    }
}

impl<M: Machine> Item<M> {
    /// The tick of a sensor frame, a command (the tick it answers) or a truth
    /// sample; `None` for statistics and events.
    pub fn tick(&self) -> Option<u64> {
        use maglev_types::Stamped as _;
        match self {
            Item::Sensor(v) => Some(v.tick()),
            Item::Command(v) => Some(v.tick()),
            Item::Truth(v) => Some(v.tick()),
            Item::Stats(_) | Item::Event(_) => None,
        }
    }
}

/// The service a statistics sample or an event claims to be (0 for the rest).
fn claimed<M: Machine>(item: &Item<M>) -> u32 {
    match item {
        Item::Stats(s) => s.service,
        Item::Event(e) => e.service,
        _ => 0,
    }
}

fn decode<M: Machine>(stream: Stream, data: &[u8]) -> Option<Item<M>> {
    Some(match stream {
        Stream::Sensor => Item::Sensor(M::Sensor::read_cdr(data)?),
        Stream::Command => Item::Command(M::Command::read_cdr(data)?),
        Stream::Truth => Item::Truth(M::Truth::read_cdr(data)?),
        Stream::Stats => Item::Stats(LoopStats::read_cdr(data)?),
        Stream::Events => Item::Event(Event::read_cdr(data)?),
        Stream::Handshake => return None,
    })
}
