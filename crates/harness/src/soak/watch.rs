//! The soak's supervisor: the services' statistics and processes read every
//! 10 ms, one row per `--row-every`, chaos faults, the progress bar.

use super::*;

/// What `/proc/<pid>` says of a process.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct ProcSample {
    pub(crate) rss_kib: u64,
    pub(crate) open_files: u64,
}

pub(crate) fn proc_sample(pid: u32) -> ProcSample {
    let statm = std::fs::read_to_string(format!("/proc/{pid}/statm")).unwrap_or_default();
    let pages: u64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    // SAFETY: sysconf(3) has no preconditions.
    #[allow(unsafe_code)]
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    let page_kib = u64::try_from(page).unwrap_or(4096) / 1024;
    let open_files = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| d.count() as u64)
        .unwrap_or(0);
    ProcSample {
        rss_kib: pages * page_kib,
        open_files,
    }
}

pub(crate) const SERVICES: [(&str, u32); 3] = [
    ("plant", service_id::PLANT),
    ("controller", service_id::CONTROLLER),
    ("logger", service_id::LOGGER),
];

/// Who may speak as the service `service` on the statistics stream: `Some(Some(pid))`
/// that process only, `Some(None)` any of the run's processes (a controller: a
/// restarted or wrapped one has a pid of its own), `None` nobody (not a service
/// the soak reads, or a logger the run does not have).
pub(crate) fn speaker(service: u32, pids: &Pids) -> Option<Option<u32>> {
    match service {
        service_id::PLANT => Some(Some(pids.plant)),
        service_id::LOGGER => pids.logger.map(Some),
        service_id::CONTROLLER => Some(None),
        _ => None,
    }
}

/// Per service: the newest stats, the stats at the start of the row and the row's
/// largest interval figures.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Track {
    pub(crate) latest: Option<LoopStats>,
    pub(crate) row_start: Option<LoopStats>,
    pub(crate) p99: u64,
    pub(crate) p999: u64,
    pub(crate) max: u64,
    /// The lowest resident memory sampled in the row (every 100 ms), KiB; 0
    /// before the first sample.
    pub(crate) rss_floor_kib: u64,
}

pub(crate) fn delta(now: u64, then: u64) -> u64 {
    // A restarted process starts its counters again.
    if now >= then { now - then } else { now }
}

/// The pending end of a SIGSTOP.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Stopped {
    pub(crate) pid: u32,
    pub(crate) until_ns: u64,
}

pub(crate) struct Chaos {
    pub(crate) rng: rand_chacha::ChaCha8Rng,
    pub(crate) every_s: f64,
    pub(crate) next_at_s: f64,
    pub(crate) stopped: Option<Stopped>,
}

pub(crate) fn signal(pid: u32, sig: i32) {
    if let Ok(p) = i32::try_from(pid)
        && p > 0
    {
        // SAFETY: kill(2) on a pid of a child of the launcher, which has not reaped it
        // while its pid is the current one in `Live::pids`.
        #[allow(unsafe_code)]
        unsafe {
            libc::kill(p, sig);
        }
    }
}

/// The soak's eyes on the run.
pub(crate) struct Watch {
    /// The active controller's index in `[[controllers]]`.
    pub(crate) active_slot: usize,
    /// The processes the plant bound as a shadow or the fallback
    /// (`controller_bound` of another index): their statistics are not the
    /// controller's row.
    pub(crate) peer_pids: Vec<u32>,
    pub(crate) args: SoakArgs,
    pub(crate) mode: Mode,
    pub(crate) node: Option<iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>>,
    pub(crate) stats: Option<(
        maglev_runtime::ipc::Factory<LoopStats>,
        maglev_runtime::ipc::Sub<LoopStats>,
    )>,
    pub(crate) events: Option<(
        maglev_runtime::ipc::Factory<Event>,
        maglev_runtime::ipc::Sub<Event>,
    )>,
    /// Only the run's own processes' statistics and events are watched.
    pub(crate) publishers: maglev_runtime::origin::RunPublishers,
    pub(crate) tracks: [Track; 3],
    pub(crate) rows: Vec<Row>,
    pub(crate) next_row_s: f64,
    pub(crate) row_faults: u32,
    pub(crate) last_row_t: f64,
    pub(crate) chaos: Option<Chaos>,
    pub(crate) faults: Vec<Fault>,
    pub(crate) fault_at_ns: Vec<u64>,
    pub(crate) safe_state_at_ns: Vec<u64>,
    pub(crate) relevitated_at_ns: Vec<u64>,
    pub(crate) reference_target: Option<Arc<AtomicU64>>,
    pub(crate) last_bar_ns: u64,
    /// When resident memory was last sampled for the rows' floors, ns.
    pub(crate) last_rss_ns: u64,
}

impl Watch {
    pub(crate) fn connect(&mut self, ns: &str) {
        let Some(node) = &self.node else { return };
        let now = maglev_runtime::now_ns();
        if self.stats.is_none()
            && let Ok(f) = maglev_runtime::ipc::open_existing::<LoopStats>(
                node,
                ns,
                Stream::Stats,
                now,
                &|| true,
            )
        {
            self.stats = maglev_runtime::ipc::subscriber(&f, ns, Stream::Stats)
                .ok()
                .map(|s| (f, s));
        }
        if self.events.is_none()
            && let Ok(f) =
                maglev_runtime::ipc::open_existing::<Event>(node, ns, Stream::Events, now, &|| true)
        {
            self.events = maglev_runtime::ipc::subscriber(&f, ns, Stream::Events)
                .ok()
                .map(|s| (f, s));
        }
    }

    /// Drains the events, then the statistics, keeping only those whose
    /// publisher is the process the claimed service is (`pids`: the run's
    /// services now); a shadow's or the fallback's statistics are not the
    /// controller's (the plant's bindings name them, before their first).
    pub(crate) fn receive(&mut self, pids: &Pids) {
        if let Some((f, sub)) = &self.events {
            self.publishers.learn(f);
            while let Ok(Some((e, from))) = maglev_runtime::ipc::receive_with_origin(sub) {
                if e.service != service_id::PLANT
                    || !self.publishers.is_own_as(f, from, Some(pids.plant))
                {
                    continue;
                }
                match e.kind {
                    event_kind::SAFE_STATE_ENTER => self.safe_state_at_ns.push(e.publish_time_ns),
                    event_kind::RELEVITATED => self.relevitated_at_ns.push(e.publish_time_ns),
                    event_kind::CONTROLLER_BOUND
                        if (e.a[1] >> 32) as usize != self.active_slot
                            && self.peer_pids.len() < self.peer_pids.capacity() =>
                    {
                        self.peer_pids.push(e.value as u32);
                    }
                    _ => {}
                }
            }
        }
        if let Some((f, sub)) = &self.stats {
            self.publishers.learn(f);
            while let Ok(Some((s, from))) = maglev_runtime::ipc::receive_with_origin(sub) {
                let Some(speaker) = speaker(s.service, pids) else {
                    self.publishers.foreign += 1;
                    continue;
                };
                if !self.publishers.is_own_as(f, from, speaker) {
                    continue;
                }
                if s.service == service_id::CONTROLLER
                    && self
                        .publishers
                        .pid(f, from)
                        .is_some_and(|p| self.peer_pids.contains(&p))
                {
                    continue;
                }
                if let Some(i) = SERVICES.iter().position(|x| x.1 == s.service) {
                    let t = &mut self.tracks[i];
                    t.p99 = t.p99.max(s.interval_p99_jitter_ns);
                    t.p999 = t.p999.max(s.interval_p999_jitter_ns);
                    t.max = t.max.max(s.interval_max_jitter_ns);
                    if t.row_start.is_none() {
                        t.row_start = Some(LoopStats::default());
                    }
                    t.latest = Some(s);
                }
            }
        }
        if let (Some(target), Some(p)) = (&self.reference_target, self.tracks[0].latest) {
            target.fetch_max(p.tick, Ordering::Relaxed);
        }
    }

    /// Lowers each service's row floor of resident memory to what it holds now.
    fn sample_rss(&mut self, pids: &Pids) {
        let pids = [Some(pids.plant), Some(pids.controller), pids.logger];
        for (t, pid) in self.tracks.iter_mut().zip(pids) {
            if let Some(pid) = pid {
                let rss = proc_sample(pid).rss_kib;
                if rss > 0 && (t.rss_floor_kib == 0 || rss < t.rss_floor_kib) {
                    t.rss_floor_kib = rss;
                }
            }
        }
    }

    pub(crate) fn close_row(&mut self, live: &Live<'_>) {
        let t_s = live.elapsed.as_secs_f64();
        let wall = (t_s - self.last_row_t).max(1e-9);
        self.last_row_t = t_s;
        let pids = [
            Some(live.pids.plant),
            Some(live.pids.controller),
            live.pids.logger,
        ];
        let mut row = Row {
            t_s,
            faults: std::mem::take(&mut self.row_faults),
            ..Row::default()
        };
        for (i, (name, _)) in SERVICES.iter().enumerate() {
            let t = &mut self.tracks[i];
            let (Some(now), Some(pid)) = (t.latest, pids[i]) else {
                continue;
            };
            let then = t.row_start.unwrap_or_default();
            let p = proc_sample(pid);
            let floor = match t.rss_floor_kib {
                0 => p.rss_kib,
                f => f.min(p.rss_kib),
            };
            let cpu = delta(
                now.cpu_user_ns + now.cpu_sys_ns,
                then.cpu_user_ns + then.cpu_sys_ns,
            );
            row.services.insert(
                (*name).to_string(),
                ServiceRow {
                    pid,
                    misses: delta(now.deadline_misses, then.deadline_misses),
                    jitter_p99_us: t.p99 as f64 / 1e3,
                    jitter_p999_us: t.p999 as f64 / 1e3,
                    jitter_max_us: t.max as f64 / 1e3,
                    rss_kib: p.rss_kib,
                    rss_floor_kib: floor,
                    open_files: p.open_files,
                    minor_faults: delta(now.minor_faults, then.minor_faults),
                    major_faults: delta(now.major_faults, then.major_faults),
                    cpu_pct: cpu as f64 / 1e9 / wall * 100.0,
                },
            );
            if i == 0 {
                row.plant_misses_by_cause = now
                    .misses_by_cause
                    .iter()
                    .zip(then.misses_by_cause)
                    .enumerate()
                    .map(|(c, (n, t))| {
                        (
                            maglev_types::miss_cause::name(c as u32).to_string(),
                            n.saturating_sub(t),
                        )
                    })
                    .collect();
                row.plant_ticks = now.tick;
                row.ticks = delta(now.tick, then.tick);
                row.safe_state_ticks = delta(now.safe_state_ticks, then.safe_state_ticks);
            }
            if i == 2 {
                // Sensor and truth gaps are samples lost; command gaps are mostly
                // frames a realtime controller skipped, not losses.
                row.gaps = delta(now.gaps[0] + now.gaps[2], then.gaps[0] + then.gaps[2]);
            }
            t.row_start = Some(now);
            t.p99 = 0;
            t.p999 = 0;
            t.max = 0;
            t.rss_floor_kib = 0;
        }
        if !self.args.quiet {
            say(live.bar, row_line(&row));
        }
        self.rows.push(row);
    }

    pub(crate) fn chaos_step(&mut self, live: &Live<'_>) {
        let Some(c) = &mut self.chaos else { return };
        let now = maglev_runtime::now_ns();
        if let Some(s) = c.stopped
            && now >= s.until_ns
        {
            signal(s.pid, libc::SIGCONT);
            c.stopped = None;
        }
        let t = live.elapsed.as_secs_f64();
        if c.stopped.is_some() || t < c.next_at_s {
            return;
        }
        c.next_at_s = t + c.every_s * c.rng.random_range(0.5..1.5);
        let pick: f64 = c.rng.random();
        let (kind, pid, stopped_ms) = if pick < 0.4 {
            (
                "controller_stop",
                live.pids.controller,
                c.rng.random_range(5..=50),
            )
        } else if pick < 0.7 {
            ("controller_kill", live.pids.controller, 0)
        } else if let Some(l) = live.pids.logger {
            ("logger_stop", l, c.rng.random_range(50..=300))
        } else {
            return;
        };
        if stopped_ms > 0 {
            signal(pid, libc::SIGSTOP);
            c.stopped = Some(Stopped {
                pid,
                until_ns: now + stopped_ms * 1_000_000,
            });
        } else {
            signal(pid, libc::SIGKILL);
        }
        self.row_faults += 1;
        self.fault_at_ns.push(now);
        self.faults.push(Fault {
            kind,
            at_s: t,
            stopped_ms,
            pid,
            safe_state: false,
            recovered: None,
        });
        if !self.args.quiet {
            say(
                live.bar,
                format!(
                    "chaos: {kind} (pid {pid}{}) at {t:.1} s",
                    if stopped_ms > 0 {
                        format!(", {stopped_ms} ms")
                    } else {
                        String::new()
                    }
                ),
            );
        }
    }

    /// Ends every pending SIGSTOP (before the services are stopped).
    pub(crate) fn resume_all(&mut self) {
        if let Some(c) = &mut self.chaos
            && let Some(s) = c.stopped.take()
        {
            signal(s.pid, libc::SIGCONT);
        }
    }

    pub(crate) fn bar_message(&self) -> String {
        let l = |i: usize| self.tracks[i].latest;
        let mib = |kib: u64| kib as f64 / 1024.0;
        let misses = l(0).map_or(0, |s| s.deadline_misses);
        let ticks = l(0).map_or(0, |s| s.tick);
        let p99 = l(0).map_or(0.0, |s| s.interval_p99_jitter_ns as f64 / 1e3);
        let gaps: u64 = l(2).map_or(0, |s| s.gaps[0] + s.gaps[2]);
        let rss: Vec<String> = (0..3)
            .map(|i| l(i).map_or("-".into(), |s| format!("{:.0}", mib(s.max_rss_kib))))
            .collect();
        let mut m = format!(
            "ticks {} · misses {misses} · plant p99 {p99:.1} µs · peak RSS {} MiB · gaps {gaps}",
            si(ticks),
            rss.join("/")
        );
        if self.chaos.is_some() {
            m += &format!(" · faults {}", self.faults.len());
        }
        m
    }
}

pub(crate) use crate::launcher::say;

/// 1234567 → "1.23M".
pub(crate) fn si(v: u64) -> String {
    match v {
        0..1_000 => v.to_string(),
        1_000..1_000_000 => format!("{:.1}k", v as f64 / 1e3),
        1_000_000..1_000_000_000 => format!("{:.2}M", v as f64 / 1e6),
        _ => format!("{:.2}G", v as f64 / 1e9),
    }
}

pub(crate) fn row_line(r: &Row) -> String {
    let s = |n: &str| r.services.get(n).cloned().unwrap_or_default();
    let (p, c, l) = (s("plant"), s("controller"), s("logger"));
    format!(
        "{:>7.0} s  ticks {:>9}  misses {:>4}/{:<4}  p99/p99.9/max µs plant {:.1}/{:.1}/{:.0} controller {:.1}/{:.1}/{:.0}  RSS MiB {:.1}/{:.1}/{:.1}  gaps {}{}",
        r.t_s,
        r.ticks,
        p.misses,
        c.misses,
        p.jitter_p99_us,
        p.jitter_p999_us,
        p.jitter_max_us,
        c.jitter_p99_us,
        c.jitter_p999_us,
        c.jitter_max_us,
        p.rss_kib as f64 / 1024.0,
        c.rss_kib as f64 / 1024.0,
        l.rss_kib as f64 / 1024.0,
        r.gaps,
        if r.faults > 0 {
            format!("  faults {}", r.faults)
        } else {
            String::new()
        }
    )
}

impl Supervisor for Watch {
    fn bar(&mut self, _config: &ResolvedRun) -> Option<indicatif::ProgressBar> {
        if self.args.quiet {
            return Some(indicatif::ProgressBar::hidden());
        }
        let b = indicatif::ProgressBar::new((self.args.duration * 1000.0) as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} soak [{bar:25}] {elapsed_precise} / {duration_precise}  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_message(format!("{} soak starting", self.mode.as_str()));
        Some(b)
    }

    fn poll(&mut self, live: &Live<'_>) -> bool {
        self.connect(&live.config.run.namespace);
        self.receive(&live.pids);
        self.chaos_step(live);
        let t = live.elapsed.as_secs_f64();
        if t >= self.next_row_s {
            self.close_row(live);
            self.next_row_s += self.args.row_every_s();
        }
        let now = maglev_runtime::now_ns();
        if now >= self.last_rss_ns + 100_000_000 {
            self.last_rss_ns = now;
            self.sample_rss(&live.pids);
        }
        if now >= self.last_bar_ns + 250_000_000 {
            self.last_bar_ns = now;
            live.bar.set_position((t * 1000.0) as u64);
            live.bar.set_message(self.bar_message());
        }
        if t >= self.args.duration {
            self.receive(&live.pids);
            if t - self.last_row_t > 0.5 * self.args.row_every_s().min(1.0) {
                self.close_row(live);
            }
            self.resume_all();
            return true;
        }
        false
    }

    fn end(&mut self) {
        self.resume_all();
    }
}
