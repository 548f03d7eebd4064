//! One recording session: the streams the logger opens, everything its polling
//! loop touches (the recording thread's queues, flight recorder, per-stream
//! counts, histograms, disk budgets, the plant's watch), the loop itself and the
//! final statistics.

use anyhow::{Context, Result};
use maglev_runtime::config::RunSection;
use maglev_runtime::histlog::HistLog;
use maglev_runtime::ipc::{Factory, IpcNode, Pub, Sub};
use maglev_runtime::rt::RtGrant;
use maglev_runtime::stats::{LoggedStreams, LoggerFigures, LoggerStats, RecordingReduced};
use maglev_runtime::watchdog::ProcessWatch;
use maglev_runtime::{PeriodicTimer, Termination, ipc, now_ns, origin, watchdog};
use maglev_types::{Event, LoopStats, Machine, Stamped, Stream, event_kind, service_id};

use crate::writer::Sink;
use crate::{
    BUDGET_CHECK_NS, LoggerConfig, LoggerFile, LoggerOptions, OWN_PUBLISHER, PLANT_GONE_GRACE_NS,
    StreamLog, flight,
};

/// The namespace's streams, which the plant created.
pub(crate) struct Streams<M: Machine> {
    sensor: Factory<M::Sensor>,
    command: Factory<M::Command>,
    /// The command streams of the controllers other than `main`, in order.
    peers: Vec<Factory<M::Command>>,
    /// The align stream of every controller, in the order of `[[controllers]]`.
    aligns: Vec<Factory<M::Command>>,
    truth: Factory<M::Truth>,
    stats: Factory<LoopStats>,
    events: Factory<Event>,
}

/// The logger's ports on them.
pub(crate) struct Subs<M: Machine> {
    stats: Sub<LoopStats>,
    /// Its own statistics go on the stream too, for a live watcher (`maglev soak`).
    stats_pub: Pub<LoopStats>,
    events: Sub<Event>,
    truth: Sub<M::Truth>,
    command: Sub<M::Command>,
    /// On `Streams::peers`, in order.
    peers: Vec<Sub<M::Command>>,
    /// On `Streams::aligns`, in order.
    aligns: Vec<Sub<M::Command>>,
    sensor: Sub<M::Sensor>,
    /// The publishers known when the logger subscribed.
    known: origin::KnownPublishers,
}

impl<M: Machine> Streams<M> {
    /// Waits for every stream of the run's namespace (the plant creates them),
    /// the command streams of the controllers `peers` (other than `main`) too,
    /// and the align streams of `all` the controllers (made before the sensor
    /// stream: there once it is).
    pub(crate) fn open(
        node: &IpcNode,
        run: &RunSection,
        (peers, all): (&[&str], &[&str]),
        term: &Termination,
    ) -> Result<Self> {
        let ns = run.namespace.as_str();
        let deadline = now_ns() + run.connect_timeout_ms.saturating_mul(1_000_000);
        let stop = || term.requested();
        let open_peer = |n: &&str| ipc::open_command_stream(node, ns, n, deadline, &stop);
        Ok(Streams {
            sensor: ipc::open_existing(node, ns, Stream::Sensor, deadline, &stop)?,
            command: ipc::open_existing(node, ns, Stream::Command, deadline, &stop)?,
            peers: peers.iter().map(open_peer).collect::<Result<_, _>>()?,
            truth: ipc::open_existing(node, ns, Stream::Truth, deadline, &stop)?,
            stats: ipc::open_existing(node, ns, Stream::Stats, deadline, &stop)?,
            events: ipc::open_existing(node, ns, Stream::Events, deadline, &stop)?,
            aligns: all
                .iter()
                .map(|n| {
                    ipc::open_align_stream(node, ns, n)?.with_context(|| {
                        format!(
                            "the plant made no align stream `{}`",
                            maglev_types::align_service_name(ns, n)
                        )
                    })
                })
                .collect::<Result<_>>()?,
        })
    }

    /// Notes the publishers of every stream (their pids, for the recording).
    fn learn(&self, known: &mut origin::KnownPublishers) {
        known.learn(&self.sensor);
        known.learn(&self.command);
        for p in self.peers.iter().chain(&self.aligns) {
            known.learn(p);
        }
        known.learn(&self.truth);
        known.learn(&self.stats);
        known.learn(&self.events);
    }

    /// The plant's pid: the owner of the sensor stream's one publisher (waited
    /// for, within the connect timeout: the plant makes it just after the stream).
    pub(crate) fn plant_pid(&self, run: &RunSection, term: &Termination) -> Option<u32> {
        let deadline = now_ns() + run.connect_timeout_ms.saturating_mul(1_000_000);
        loop {
            let pid = ipc::publisher_pid(&self.sensor);
            if pid.is_some() || now_ns() > deadline || term.requested() {
                return pid;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }

    /// The logger's subscribers, the truth's last: the plant starts its clock
    /// once the sensor stream has its subscribers and the truth stream the
    /// logger's, so by then every subscription exists and nothing is missed.
    pub(crate) fn subscribe(&self, ns: &str) -> Result<Subs<M>> {
        // The plant's publishers exist already, and the plant may run its whole
        // (short, lockstep) run and leave before the loop's first pass: their pids
        // are learnt now, before the subscriptions that let it start (the truth's
        // and the sensor's, kept close together: the plant starts on both).
        let mut known = origin::KnownPublishers::with_capacity(64);
        self.learn(&mut known);
        let stats = ipc::subscriber(&self.stats, ns, Stream::Stats)?;
        let stats_pub = ipc::publisher(&self.stats, ns, Stream::Stats, "logger")?;
        let events = ipc::subscriber(&self.events, ns, Stream::Events)?;
        let command = ipc::subscriber(&self.command, ns, Stream::Command)?;
        let peers = self
            .peers
            .iter()
            .map(|p| ipc::subscriber(p, ns, Stream::Command))
            .collect::<Result<_, _>>()?;
        let aligns = self
            .aligns
            .iter()
            .map(|p| ipc::subscriber(p, ns, Stream::Command))
            .collect::<Result<_, _>>()?;
        let sensor = ipc::subscriber(&self.sensor, ns, Stream::Sensor)?;
        // The truth's last: the plant starts its clock once the sensor stream has
        // its subscribers and the truth stream the logger's (a stranger may be a
        // sensor subscriber, none of the run's other processes reads the truth).
        let truth = ipc::subscriber(&self.truth, ns, Stream::Truth)?;
        Ok(Subs {
            known,
            stats,
            stats_pub,
            events,
            truth,
            command,
            peers,
            aligns,
            sensor,
        })
    }
}

/// Everything the logger's loop touches.
pub(crate) struct Session<M: Machine> {
    cfg: LoggerConfig,
    /// The recording thread's queues (`crate::writer`).
    sink: Sink<M>,
    /// Every how many ticks the 10 kHz streams are recorded: 1 full rate, 0 not
    /// at all (the disk budgets).
    every: u64,
    /// Last tick of [sensor, command] recorded at full rate.
    last_full_rate: [u64; 2],
    /// The recording's path (its first part).
    path: std::path::PathBuf,
    flight: Option<flight::Flight<M>>,
    subs: Subs<M>,
    /// The pids of the publishers seen (the channels' metadata).
    known: origin::KnownPublishers,
    /// The command publisher of the plant's last `controller_bound` event.
    bound_command: Option<u128>,
    /// Sensor, command and truth.
    logs: [StreamLog; 3],
    period_ns: u64,
    truth_every: u64,
    jitter: HistLog,
    exec: HistLog,
    passes: u64,
    max_batch: u64,
    send_failures: u64,
    /// (last full-rate tick, decimation, bytes) at each budget step.
    reduced: Vec<(u64, u64, u64)>,
    plant_watch: Option<ProcessWatch>,
    /// The plant's pid and when it was seen to end, ns.
    plant_died: Option<(u32, u64)>,
    next_stats: u64,
    next_budget: u64,
}

impl<M: Machine> Session<M> {
    /// A session recording `subs` into `rec`.
    pub(crate) fn new(
        file: &LoggerFile,
        opts: &LoggerOptions,
        sink: Sink<M>,
        [jitter, exec]: [HistLog; 2],
        streams: &Streams<M>,
    ) -> Result<Self> {
        let cfg = file.logger.clone();
        let period_ns = (1e9 / file.plant.control_rate_hz).round() as u64;
        let flight = flight::Flight::<M>::new(opts.out.join("flight"), &cfg, &file.run, period_ns);
        // The subscriptions last, once everything slow is done (the queues, the
        // flight recorder's rings, the histograms, the RT set-up: mlockall
        // touches every page): the plant starts its clock when the sensor
        // stream has its subscribers, a lockstep plant runs as fast as the host
        // lets it, and a subscriber buffer (4096 samples) that fills before the
        // loop drains it loses the run's first ticks (the clean-clone CI of
        // fe98b52 lost the first 904 of 5000 frames, subscribed before the RT
        // set-up).
        let mut subs = streams.subscribe(&file.run.namespace)?;
        let now = now_ns();
        let known = std::mem::take(&mut subs.known);
        let path = opts.out.join("run.mcap");
        Ok(Session {
            truth_every: cfg.truth_every.max(1),
            cfg,
            sink,
            every: 1,
            last_full_rate: [0; 2],
            path,
            flight,
            subs,
            known,
            bound_command: None,
            logs: Default::default(),
            period_ns,
            jitter,
            exec,
            passes: 0,
            max_batch: 0,
            send_failures: 0,
            reduced: Vec::new(),
            // A dead plant ends the run: recording goes on for PLANT_GONE_GRACE_NS
            // (the controller's last statistics and its stop event), then stops.
            plant_watch: watchdog::watch_publisher(&streams.sensor, "logger"),
            plant_died: None,
            next_stats: now + 1_000_000_000,
            next_budget: now,
        })
    }

    /// Records the logger's start event with what it was granted.
    pub(crate) fn started(&mut self, grant: &RtGrant) -> Result<()> {
        let ev = Event {
            service: service_id::LOGGER,
            kind: event_kind::SERVICE_START,
            publish_time_ns: now_ns(),
            value: f64::from(std::process::id()),
            a: [
                grant.core.map_or(u64::MAX, |c| c as u64),
                u64::from(grant.sched == "fifo"),
                u64::from(grant.priority),
                u64::from(grant.mlocked),
            ],
            ..Event::default()
        };
        self.own_event(ev);
        Ok(())
    }

    /// Polls until SIGINT/SIGTERM, or shortly after the plant's end.
    pub(crate) fn record_until_stopped(
        &mut self,
        term: &Termination,
        timer: &mut PeriodicTimer,
        streams: &Streams<M>,
    ) -> Result<()> {
        while !term.requested() {
            if self.sink.failed() {
                // Its error comes with the close in `finish`.
                break;
            }
            self.watch_plant()?;
            if self
                .plant_died
                .is_some_and(|(_, at)| now_ns() > at + PLANT_GONE_GRACE_NS)
            {
                break;
            }
            let wake = timer.wait();
            self.jitter.record(wake.jitter_ns());
            let n = self.drain(streams)?;
            if let Some(f) = self.flight.as_mut() {
                f.advance(self.logs[0].last.unwrap_or(0))?;
            }
            let now = now_ns();
            self.exec.record(now - wake.actual_ns);
            self.max_batch = self.max_batch.max(n);
            self.passes += 1;
            self.housekeeping(now, streams)?;
        }
        Ok(())
    }

    /// Queues one of the logger's own events.
    fn own_event(&mut self, ev: Event) {
        let t = [ev.sim_time_ns, ev.publish_time_ns];
        self.sink
            .event(ev, OWN_PUBLISHER, Some(std::process::id()), t);
    }

    /// Records the plant's end once its watch sees it.
    fn watch_plant(&mut self) -> Result<()> {
        if self.plant_died.is_some() {
            return Ok(());
        }
        let Some(w) = self.plant_watch.as_ref() else {
            return Ok(());
        };
        let Some(at) = w.died_at_ns() else {
            return Ok(());
        };
        self.plant_died = Some((w.pid(), at));
        let tick = self.logs[2].last.unwrap_or(0);
        let ev = Event {
            service: service_id::LOGGER,
            kind: event_kind::PLANT_LOST,
            tick,
            sim_time_ns: tick * self.period_ns,
            publish_time_ns: at,
            value: f64::from(w.pid()),
            ..Event::default()
        };
        self.own_event(ev);
        Ok(())
    }

    /// The periodic work: own statistics once a second, the disk budgets, the
    /// flush of the MCAP chunk.
    fn housekeeping(&mut self, now: u64, streams: &Streams<M>) -> Result<()> {
        if now >= self.next_stats {
            self.next_stats = now + 1_000_000_000;
            let s = self.own_stats(0, self.logs[2].last.unwrap_or(0), 0);
            let sim = self.logs[2].last.map_or(0, |t| t * self.period_ns);
            self.sink.stats(
                s,
                OWN_PUBLISHER,
                Some(std::process::id()),
                [sim, s.publish_time_ns],
            );
            if ipc::send(&self.subs.stats_pub, s).is_err() {
                self.send_failures += 1;
            }
            self.jitter.rotate(now);
            self.exec.rotate(now);
            if self.plant_watch.is_none() {
                self.plant_watch = watchdog::watch_publisher(&streams.sensor, "logger");
            }
        }
        let budgeted = self.cfg.max_full_rate_mb > 0 || self.cfg.max_total_mb > 0;
        if budgeted && now >= self.next_budget {
            self.next_budget = now + BUDGET_CHECK_NS;
            self.check_budget(now)?;
        }
        Ok(())
    }

    /// The disk budgets (the file's size on disk; a syscall, every 10 ms).
    fn check_budget(&mut self, now: u64) -> Result<()> {
        let bytes = self.sink.bytes();
        let over = |mb: u64| mb > 0 && bytes >= mb.saturating_mul(1_000_000);
        let every = if over(self.cfg.max_total_mb) {
            0
        } else if over(self.cfg.max_full_rate_mb) {
            self.cfg.decimate_every.max(1)
        } else {
            1
        };
        if every == self.every {
            return Ok(());
        }
        self.every = every;
        let last = self.last_full_rate[0].min(self.last_full_rate[1]);
        self.reduced.push((last, every, bytes));
        let ev = Event {
            service: service_id::LOGGER,
            kind: event_kind::RECORDING_REDUCED,
            tick: last,
            sim_time_ns: last * self.period_ns,
            publish_time_ns: now,
            a: [last, every, bytes, 0],
            ..Event::default()
        };
        self.own_event(ev);
        tracing::warn!(
            "logger: the recording is {bytes} bytes: from tick {last} the 10 kHz streams are {}",
            if every == 0 {
                "no longer recorded".to_string()
            } else {
                format!("recorded every {every} ticks")
            }
        );
        Ok(())
    }

    /// Records everything waiting on the streams, each sample on its publisher's
    /// channel; returns how many samples.
    fn drain(&mut self, st: &Streams<M>) -> Result<u64> {
        let mut n = 0;
        st.learn(&mut self.known);
        let own = ipc::publisher_id(&self.subs.stats_pub);
        while let Some((s, from)) = ipc::receive_with_origin(&self.subs.stats)? {
            // The logger's own statistics are written where they are made.
            if from != own {
                let pid = self.known.pid(&st.stats, from);
                self.sink
                    .stats(s, from, pid, [s.sim_time_ns, s.publish_time_ns]);
                n += 1;
            }
        }
        n += self.drain_events(st)?;
        Ok(n + self.drain_sensor(st)?
            + self.drain_command(st)?
            + self.drain_peers(st)?
            + self.drain_aligns(st)?
            + self.drain_truth(st)?)
    }

    /// Records the events waiting; notes the plant's bindings.
    fn drain_events(&mut self, st: &Streams<M>) -> Result<u64> {
        let mut n = 0;
        while let Some((e, from)) = ipc::receive_with_origin(&self.subs.events)? {
            let pid = self.known.pid(&st.events, from);
            self.sink
                .event(e, from, pid, [e.sim_time_ns, e.publish_time_ns]);
            if let Some(f) = self.flight.as_mut() {
                f.event(&e)?;
            }
            if e.service == service_id::PLANT && e.kind == event_kind::CONTROLLER_BOUND {
                self.bound_command = Some(maglev_types::join_u128([e.a[2], e.a[3]]));
            }
            n += 1;
        }
        Ok(n)
    }

    fn drain_sensor(&mut self, st: &Streams<M>) -> Result<u64> {
        let mut n = 0;
        let every = self.every;
        while let Some((f, from)) = ipc::receive_with_origin(&self.subs.sensor)? {
            let tick = f.tick();
            self.logs[0].see(tick);
            if let Some(fr) = self.flight.as_mut() {
                fr.sensor(&f)?;
            }
            if every == 1 || (every > 1 && tick.is_multiple_of(every)) {
                let pid = self.known.pid(&st.sensor, from);
                self.sink
                    .sensor(f, from, pid, [tick * self.period_ns, f.publish_time_ns()]);
                if every == 1 {
                    self.last_full_rate[0] = tick;
                }
            } else {
                self.logs[0].not_recorded += 1;
            }
            n += 1;
        }
        Ok(n)
    }

    /// Records the commands of the controllers other than `main` (each on its
    /// own topic), decimated as the 10 kHz streams are.
    fn drain_peers(&mut self, st: &Streams<M>) -> Result<u64> {
        let mut n = 0;
        let every = self.every;
        for (i, (sub, f)) in self.subs.peers.iter().zip(&st.peers).enumerate() {
            while let Some((c, from)) = ipc::receive_with_origin(sub)? {
                let tick = c.tick();
                if every == 1 || (every > 1 && tick.is_multiple_of(every)) {
                    let pid = self.known.pid(f, from);
                    let t = [tick * self.period_ns, c.publish_time_ns()];
                    self.sink.peer_command(i, c, from, pid, t);
                }
                n += 1;
            }
        }
        Ok(n)
    }

    /// Records every sample the plant sent on an align stream (a few per run:
    /// never decimated), on the topics after the other controllers' commands.
    fn drain_aligns(&mut self, st: &Streams<M>) -> Result<u64> {
        let mut n = 0;
        let first = self.subs.peers.len();
        for (i, (sub, f)) in self.subs.aligns.iter().zip(&st.aligns).enumerate() {
            while let Some((c, from)) = ipc::receive_with_origin(sub)? {
                let pid = self.known.pid(f, from);
                let t = [c.tick() * self.period_ns, c.publish_time_ns()];
                self.sink.peer_command(first + i, c, from, pid, t);
                n += 1;
            }
        }
        Ok(n)
    }

    fn drain_command(&mut self, st: &Streams<M>) -> Result<u64> {
        let mut n = 0;
        let every = self.every;
        while let Some((c, from)) = ipc::receive_with_origin(&self.subs.command)? {
            // The plant publishes a binding before the frame its controller's first
            // command answers, so the binding is on the events stream by now, but
            // perhaps published after this pass drained it: queued first, so that
            // the file mostly holds a binding before its commands (a 20 s chaos
            // soak had 18 commands of a restarted controller ahead of it; the
            // writer's turns can still reorder, and the reader holds a command
            // until its publisher's binding, `Roster::verdict`).
            if self.bound_command != Some(from) {
                n += self.drain_events(st)?;
            }
            let tick = c.tick();
            self.logs[1].see(tick);
            if let Some(fr) = self.flight.as_mut() {
                fr.command(&c)?;
            }
            if every == 1 || (every > 1 && tick.is_multiple_of(every)) {
                let pid = self.known.pid(&st.command, from);
                self.sink
                    .command(c, from, pid, [tick * self.period_ns, c.publish_time_ns()]);
                if every == 1 {
                    self.last_full_rate[1] = tick;
                }
            } else {
                self.logs[1].not_recorded += 1;
            }
            n += 1;
        }
        Ok(n)
    }

    fn drain_truth(&mut self, st: &Streams<M>) -> Result<u64> {
        let mut n = 0;
        let every = self.every;
        let truth_every = if every == 1 {
            self.truth_every
        } else {
            every.max(self.truth_every)
        };
        while let Some((t, from)) = ipc::receive_with_origin(&self.subs.truth)? {
            let tick = t.tick();
            self.logs[2].see(tick);
            if let Some(fr) = self.flight.as_mut() {
                fr.truth(&t)?;
            }
            if every != 0 && tick.is_multiple_of(truth_every) {
                let pid = self.known.pid(&st.truth, from);
                self.sink
                    .truth(t, from, pid, [tick * self.period_ns, t.publish_time_ns()]);
            } else {
                self.logs[2].not_recorded += 1;
            }
            n += 1;
        }
        Ok(n)
    }

    fn own_stats(&self, is_final: u32, tick: u64, sim: u64) -> LoopStats {
        let mut s = LoopStats {
            received: self.logs.each_ref().map(|s| s.received),
            gaps: self.logs.each_ref().map(|s| s.gaps),
            service: service_id::LOGGER,
            is_final,
            tick,
            sim_time_ns: sim,
            publish_time_ns: now_ns(),
            iterations: self.passes,
            published: self.sink.written(),
            ..LoopStats::default()
        };
        maglev_runtime::telemetry::rusage().fill(&mut s);
        self.jitter.fill_jitter(&mut s);
        self.exec.fill_exec(&mut s);
        s
    }

    /// Drains what the services sent last (the launcher stops the plant first,
    /// then the controller and the logger), finishes the recording and returns the
    /// logger's statistics.
    /// The statistics' percentiles and grant are filled in by the caller, once
    /// the histograms (returned) are finished.
    pub(crate) fn finish(
        mut self,
        overruns: u64,
        streams: &Streams<M>,
    ) -> Result<(LoggerStats, [HistLog; 2])> {
        self.drain(streams)?;
        if let Some(f) = self.flight.as_mut() {
            f.finish()?;
        }
        let tick = self.logs[2].last.unwrap_or(0);
        let sim_end = self.logs[2].last.map_or(0, |t| t * self.period_ns);
        let fin = self.own_stats(1, tick, sim_end);
        self.sink.stats(
            fin,
            OWN_PUBLISHER,
            Some(std::process::id()),
            [sim_end, fin.publish_time_ns],
        );
        if ipc::send(&self.subs.stats_pub, fin).is_err() {
            self.send_failures += 1;
        }
        let stop_ev = Event {
            service: service_id::LOGGER,
            kind: event_kind::SERVICE_STOP,
            tick,
            sim_time_ns: sim_end,
            publish_time_ns: now_ns(),
            a: [self.passes, 0, 0, 0],
            ..Event::default()
        };
        self.own_event(stop_ev);
        let dropped = self.sink.dropped;
        if self.sink.peer_dropped > 0 {
            tracing::warn!(
                "logger: the recording thread fell behind: {} commands of the shadows and the fallback dropped",
                self.sink.peer_dropped
            );
        }
        let mut rec = self.sink.close()?;
        let written = rec.written;
        let part = rec.path.clone();
        rec.w
            .finish()
            .with_context(|| format!("finishing {}", part.display()))?;
        let path = self.path.clone();
        for (log, d) in self.logs.iter_mut().zip(dropped) {
            log.overflowed = d;
        }
        if dropped.iter().any(|d| *d > 0) {
            tracing::warn!(
                "logger: the recording thread fell behind: samples dropped [sensor, command, truth, stats and events] = {dropped:?} (queues of [logger] buffer_s = {} s)",
                self.cfg.buffer_s.0
            );
        }
        if let Some((pid, _)) = self.plant_died {
            tracing::warn!(
                "logger: the plant (pid {pid}) ended (exited or died); stopped recording"
            );
        }
        let [sensor, command, truth] = self.logs;
        let extra = LoggerFigures {
            streams: LoggedStreams {
                sensor,
                command,
                truth,
            },
            stopped_because: self
                .plant_died
                .map(|(pid, _)| format!("the plant (pid {pid}) ended (exited or died)")),
            plant_death_seen_unix_s: self.plant_watch.as_ref().and_then(|w| w.died_at_unix_s()),
            truth_every: self.truth_every,
            messages_written: written,
            send_failures: self.send_failures,
            flight_recorder: self.flight.as_ref().map(|f| f.report().clone()),
            recording_reduced: self
                .reduced
                .iter()
                .map(|&(last_full_rate_tick, every, bytes)| RecordingReduced {
                    last_full_rate_tick,
                    every,
                    bytes,
                })
                .collect(),
            max_samples_per_pass: self.max_batch,
            mcap: path.display().to_string(),
        };
        let stats = LoggerStats {
            service: "logger".into(),
            pid: std::process::id(),
            rt: RtGrant::default(),
            ticks: self.passes,
            deadline_misses: 0,
            overruns,
            period_jitter_ns: Default::default(),
            exec_ns: Default::default(),
            extra,
        };
        Ok((stats, [self.jitter, self.exec]))
    }
}
