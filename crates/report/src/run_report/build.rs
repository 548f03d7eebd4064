//! The run report built from a run folder: every `RunReport` field from the
//! one file that holds its fact.

use super::*;

/// Everything a run folder holds, read once.
#[derive(Debug)]
pub struct RunFolder {
    /// The resolved configuration.
    pub cfg: ResolvedRun,
    /// The recording, if it exists and yielded messages.
    pub mcap: Option<McapSummary>,
    /// Why the recording was not used, if it exists (it is then a damaged
    /// recording: exit 4).
    pub mcap_problem: Option<String>,
    /// Where an unused recording is damaged, if the reader got that far.
    pub mcap_problem_damage: Vec<crate::records::Damage>,
    /// The services' final statistics files.
    pub stats: StatsFiles,
    /// Whole-run histograms `(service, name)`.
    pub hists: BTreeMap<(String, String), Histogram<u64>>,
    /// launcher.json.
    pub launcher: LauncherRecord,
    /// A plant-side bridge's counts (`bridge-plant.json`), if it ran.
    pub bridge: Option<BridgeStats>,
    /// Its pid, from the same file.
    pub bridge_pid: Option<u32>,
}

impl RunFolder {
    /// The histogram `svc-name.hlog`, as percentiles.
    fn pct(&self, svc: &str, name: &str) -> Option<Percentiles> {
        self.hists
            .get(&(svc.to_string(), name.to_string()))
            .map(percentiles)
    }
}

/// The services' final statistics files, each read as its own typed record.
#[derive(Debug, Clone, Default)]
pub struct StatsFiles {
    /// `plant.json`.
    pub plant: Option<PlantStats>,
    /// `controller.json`.
    pub controller: Option<ControllerStats>,
    /// `logger.json`.
    pub logger: Option<LoggerStats>,
}

impl StatsFiles {
    /// Reads the final statistics file of each service in `dir`. A missing one is
    /// missing; one that is not its service's record counts as missing too, and
    /// says so on the console, naming the file and the field.
    pub fn read(dir: &Path) -> StatsFiles {
        StatsFiles {
            plant: read_one(dir, "plant"),
            controller: read_one(dir, "controller"),
            logger: read_one(dir, "logger"),
        }
    }

    /// The common part of the file of service `svc`.
    pub fn common(&self, svc: &str) -> Option<ServiceStats<()>> {
        match svc {
            "plant" => self.plant.as_ref().map(ServiceStats::common),
            "controller" => self.controller.as_ref().map(ServiceStats::common),
            "logger" => self.logger.as_ref().map(ServiceStats::common),
            _ => None,
        }
    }
}

pub(crate) fn read_one<X: serde::de::DeserializeOwned>(
    dir: &Path,
    svc: &str,
) -> Option<ServiceStats<X>> {
    let path = dir.join(format!("{svc}.json"));
    match ServiceStats::read(&path) {
        Ok(s) => Some(s),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => {
            tracing::warn!(
                "{} is not the {svc}'s statistics record ({e}): ignored",
                path.display()
            );
            None
        }
    }
}

pub(crate) fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// A recorded digest in hex; `None` when all zero (not a final sample).
pub(crate) fn digest_of(d: &[u8; 32]) -> Option<String> {
    d.iter()
        .any(|b| *b != 0)
        .then(|| maglev_sim::closed_loop::hex(d))
}

impl RunReport {
    /// The report of a run folder: the one place it is built.
    pub fn build(f: &RunFolder) -> RunReport {
        let empty = McapSummary::default();
        let m = f.mcap.as_ref().unwrap_or(&empty);
        let plant_file = f.stats.plant.as_ref();
        let pf = plant_file.map(|p| &p.extra);
        let plant_rec = m.stats.get("plant");
        let machine = f.cfg.machine.desc();
        let limits = f.cfg.limits();
        let mut r = RunReport {
            model: machine.name.to_string(),
            machine: host_description(),
            mode: f.cfg.run.mode.as_str().to_string(),
            namespace: f.cfg.run.namespace.clone(),
            seed: f.cfg.run.seed,
            ticks_requested: f.cfg.run.ticks,
            interrupted: f.launcher.interrupted
                || (!f.launcher.ended_by_supervisor && pf.is_some_and(|p| p.interrupted)),
            safe_state_after_ticks: f.cfg.run.safe_state_after_ticks,
            limits: machine
                .excursions
                .iter()
                .zip(limits)
                .map(|(e, l)| (e.name.to_string(), l))
                .collect(),
            early_failure: f.launcher.early_failure.clone(),
            via_zenoh: f.launcher.via_zenoh.clone(),
            placement: f.launcher.placement.clone(),
            truth_every: f.cfg.logger.truth_every.max(1),
            mcap_messages: m.counts.clone(),
            mcap_truncated: m.truncated,
            mcap_damaged: m.damaged.clone().or_else(|| f.mcap_problem.clone()),
            mcap_damage: if f.mcap.is_some() {
                m.damage.clone()
            } else {
                f.mcap_problem_damage.clone()
            },
            publishers_checked: m.publishers_checked,
            foreign_samples: m.foreign.clone(),
            foreign_publishers: m
                .publishers
                .iter()
                .filter(|p| p.foreign > 0)
                .cloned()
                .collect(),
            exit: f.launcher.exit.clone(),
            launcher_events: m.events.get("launcher").cloned().unwrap_or_default(),
            dead_nodes_cleaned: f.launcher.dead_nodes_cleaned,
            ..RunReport::default()
        };
        r.source.recording = match (&f.mcap, &f.mcap_problem) {
            (Some(m), _) if m.truncated => format!(
                "run.mcap, truncated (read up to its last complete chunk: {})",
                m.stop_reason.as_deref().unwrap_or("no footer")
            ),
            (Some(_), _) => "run.mcap".into(),
            (None, Some(p)) => format!("run.mcap not used: {p}"),
            (None, None) => "none (no run.mcap)".into(),
        };

        verdict(&mut r, f, m);
        controller_section(&mut r, f, m);
        services_section(&mut r, f, m);
        r.losses(f, m, plant_rec);
        lockstep_section(&mut r, f, m);
        r
    }
}

/// Lockstep: how the run ended, how long the plant waited, and whether the
/// trajectory is the config's, the seed's and the controller's alone (and why not).
pub(crate) fn lockstep_section(r: &mut RunReport, f: &RunFolder, m: &McapSummary) {
    if f.cfg.run.mode != Mode::Lockstep {
        return;
    }
    let pf = f.stats.plant.as_ref().map(|p| &p.extra);
    let plant_event = |k: &str| m.events.get("plant").and_then(|e| e.get(k)).copied();
    r.wall_limit_reached = pf.map_or_else(
        || plant_event("wall_limit").is_some(),
        |p| p.wall_limit_reached,
    );
    r.longest_wait_s = pf.map(|p| p.longest_wait_s);
    r.handoff_sleeps = pf.map(|p| p.handoff_sleeps);
    let mut why = Vec::new();
    if let Some(t) = r.controller.lost_at_tick {
        let after = if r.controller.bindings > 1 {
            "until a successor bound, at a tick the host's timing decided"
        } else {
            "to the end"
        };
        why.push(format!(
            "the controller was lost at tick {t}: {} {after}",
            r.after_loss()
        ));
    }
    let unsent = f
        .stats
        .controller
        .as_ref()
        .map_or(0, |c| c.extra.send_failures);
    if unsent > 0 {
        why.push(format!(
            "the controller could not send {unsent} commands (the plant waited for them)"
        ));
    }
    r.deterministic = r.digest.as_ref().map(|_| why.is_empty());
    r.nondeterminism = why;
}

/// The verdict, the maxima, the simulated time, touchdowns, the plant's counters,
/// the digest and the wall time: the plant's file first, else the recording.
pub(crate) fn verdict(r: &mut RunReport, f: &RunFolder, m: &McapSummary) {
    let pf = f.stats.plant.as_ref().map(|p| &p.extra);
    let plant_file = f.stats.plant.as_ref();
    let plant_rec = m.stats.get("plant");
    let plant_rec_final = plant_rec.is_some_and(|s| s.is_final == 1);
    let period = f.cfg.period_s();
    let machine = f.cfg.machine.desc();
    let limits = f.cfg.limits();
    let n_ex = machine.excursions.len();
    // --- verdict, maxima, simulated time -------------------------------------
    let non_finite = pf
        .and_then(|p| p.non_finite_at_tick)
        .or_else(|| m.first_plant_events.get("non_finite_state").map(|e| e.tick));
    r.non_finite_at_tick = non_finite;
    let (maxima, plant_ticks, finished) = if let Some(p) = plant_file {
        r.source.verdict = "plant.json (the plant's final statistics)".into();
        let mut mx = [0.0; maglev_types::MAX_EXCURSIONS];
        for (v, e) in mx.iter_mut().zip(machine.excursions) {
            *v = p.extra.excursion(e.name);
        }
        (mx, Some(p.ticks), true)
    } else if let Some(s) = plant_rec {
        let mut mx = [0.0; maglev_types::MAX_EXCURSIONS];
        for (i, v) in mx.iter_mut().enumerate().take(n_ex) {
            *v = s.max_excursion[i];
        }
        let ticks = Some(s.iterations);
        if plant_rec_final {
            r.source.verdict = "run.mcap (the plant's final loop statistics)".into();
            (mx, ticks, true)
        } else {
            // Died: the recorded truth may go further than its last statistics.
            for (k, v) in mx.iter_mut().enumerate() {
                *v = maglev_model::worst(*v, m.truth_max[k]);
            }
            r.source.verdict =
                "run.mcap (the plant's last loop statistics and the recorded truth)".into();
            let last = m.last_truth_tick.map(|t| t + 1).max(ticks);
            (mx, last, false)
        }
    } else if m
        .counts
        .get(maglev_logger::topics::TRUTH)
        .copied()
        .unwrap_or(0)
        > 0
    {
        r.source.verdict = "run.mcap (the recorded truth only)".into();
        (m.truth_max, m.last_truth_tick.map(|t| t + 1), false)
    } else {
        r.source.verdict = "none: the plant left no statistics and no truth".into();
        ([f64::NAN; maglev_types::MAX_EXCURSIONS], None, false)
    };
    let simulated = plant_ticks.is_some();
    for (i, e) in machine.excursions.iter().enumerate() {
        r.maxima.insert(e.name.to_string(), finite(maxima[i]));
        r.excursions.push(ExcursionReport {
            name: e.name.to_string(),
            label: e.label.to_string(),
            unit: e.unit.to_string(),
            max: finite(maxima[i]),
            limit: limits[i],
        });
    }
    r.simulated_s = plant_ticks.map(|t| t as f64 * period);

    // --- touchdown ---------------------------------------------------------------
    let contacts = pf.map(|p| p.touchdowns).or_else(|| {
        m.last_plant_events
            .get("touchdown")
            .map(|e| e.a[0])
            .or(simulated.then_some(0).filter(|_| f.mcap.is_some()))
    });
    let contact_ticks = pf.map(|p| p.touchdown_ticks);
    r.touchdown = TouchdownReport {
        contacts,
        contact_ticks,
        on_bearings_s: contact_ticks.map(|t| t as f64 * period),
    };

    // Unused entries of the table are 0 against +∞.
    let mut judged = maxima;
    for v in judged.iter_mut().skip(n_ex) {
        *v = 0.0;
    }
    let within = maglev_model::stable(
        &limits,
        &maglev_model::Maxima { values: judged },
        non_finite.is_some(),
        contacts.unwrap_or(0),
    );
    r.stable = if simulated && (finished || !within) {
        Some(within)
    } else {
        None
    };
    if simulated && !finished {
        r.incomplete = Some(format!(
            "the plant stopped without its final statistics (it died or was killed); the recording ends at tick {}",
            plant_ticks.unwrap_or(0).saturating_sub(1)
        ));
    }
    // The plant's file, else its recorded loop statistics (the same counters).
    let pick = |file: fn(&PlantFigures) -> u64, rec: fn(&LoopStats) -> u64| {
        pf.map(file).or_else(|| plant_rec.map(rec))
    };
    r.stale_ticks = pick(|p| p.stale_ticks, |s| s.stale_ticks);
    r.safe_state_ticks = pick(|p| p.safe_state_ticks, |s| s.safe_state_ticks);
    r.misses_by_cause = pf
        .map(|p| p.misses_by_cause.clone())
        .filter(|m| !m.is_empty())
        .or_else(|| {
            plant_rec.map(|s| {
                s.misses_by_cause
                    .iter()
                    .enumerate()
                    .map(|(i, n)| (maglev_types::miss_cause::name(i as u32).to_string(), *n))
                    .collect()
            })
        })
        .unwrap_or_default();
    r.commands = CommandCounts {
        rejected: pick(|p| p.rejected_commands, |s| s.rejected_commands),
        invalid: pick(|p| p.invalid_commands, |s| s.invalid_commands),
        clamped: pick(|p| p.clamped_commands, |s| s.clamped_commands),
        future_tick: pick(|p| p.future_tick_commands, |s| s.future_tick_commands),
    };
    let digest = pf
        .map(|p| p.digest.clone())
        .filter(|d| !d.is_empty())
        .or_else(|| plant_rec.and_then(|s| digest_of(&s.digest)));
    r.digest = digest.clone().filter(|_| f.cfg.run.mode == Mode::Lockstep);
    r.trajectory_digest = digest;
    r.wall_s = pf
        .map(|p| p.wall_s)
        .or_else(|| {
            let end = plant_rec?.publish_time_ns;
            let start = m.starts.get("plant")?.publish_time_ns;
            (end > start).then(|| (end - start) as f64 * 1e-9)
        })
        .or((f.launcher.wall_s > 0.0).then_some(f.launcher.wall_s));
    r.sim_s_per_wall_s = match (r.simulated_s, r.wall_s) {
        (Some(s), Some(w)) if w > 0.0 => Some(s / w),
        _ => None,
    };
}

/// The bound controller: the plant's file first, else its recorded events.
pub(crate) fn controller_section(r: &mut RunReport, f: &RunFolder, m: &McapSummary) {
    let pf = f.stats.plant.as_ref().map(|p| &p.extra);
    // --- controller ----------------------------------------------------------
    let ctl = pf.map(|p| &p.controller);
    r.peers = pf.map(|p| p.peers.clone()).unwrap_or_default();
    r.switches = pf.map(|p| p.switches.clone()).unwrap_or_default();
    // The process each controller name is: the peers', the active one's at the
    // end (the last switch's `to`).
    let pid_of = |name: &str| {
        r.peers
            .iter()
            .find(|p| p.name == name)
            .map(|p| p.pid)
            .or(ctl.map(|c| c.pid))
    };
    let pids: Vec<Option<u32>> = r.switches.iter().map(|s| pid_of(&s.to)).collect();
    for (s, to) in r.switches.iter_mut().zip(pids) {
        // Said by the process switched to, about the frame it answered first:
        // the switch's tick (lockstep) or the one before (realtime).
        s.aligned = m
            .aligned
            .iter()
            .find(|(e, pid)| e.tick + 1 >= s.tick && e.tick <= s.tick && to.is_some() && *pid == to)
            .map(|(e, _)| e.a[0] == 1);
    }
    let bound_ev = m.last_plant_events.get("controller_bound");
    r.controller = ControllerReport {
        bound: ctl.is_some() || bound_ev.is_some() || f.launcher.controller_bound,
        pid: ctl
            .map(|c| u64::from(c.pid))
            .or_else(|| bound_ev.map(|b| b.value as u64)),
        runner: ctl.map(|c| c.runner.clone()).or_else(|| {
            bound_ev
                .and_then(|b| u32::try_from(b.a[0]).ok())
                .map(|r| maglev_types::runner::name(r).to_string())
        }),
        contract_version: ctl
            .map(|c| u64::from(c.contract_version))
            .or_else(|| bound_ev.map(|b| b.a[1] & u64::from(u32::MAX))),
        lost_at_tick: ctl
            .and_then(|c| c.lost_at_tick)
            .or_else(|| m.first_plant_events.get("controller_lost").map(|l| l.tick)),
        failure: f
            .stats
            .controller
            .as_ref()
            .and_then(|c| c.extra.failure.clone()),
        placement: f.launcher.controller_placement.clone(),
        restarts: f.launcher.restarts.len() as u64,
        bindings: ctl.map(|c| c.bindings).unwrap_or_else(|| {
            m.events
                .get("plant")
                .and_then(|e| e.get("controller_bound"))
                .copied()
                .unwrap_or(0)
        }),
        relevitation_s: pf.map(|p| p.relevitation_s.clone()).unwrap_or_default(),
        bridged: None,
        refused_total: m
            .events
            .get("plant")
            .and_then(|e| e.get("handshake_refused"))
            .copied()
            .unwrap_or(0),
        refused: m
            .refused_announcements
            .iter()
            .map(|e| RefusedAnnouncement {
                pid: e.value as u64,
                reason: maglev_types::refusal::name(u32::try_from(e.a[0]).unwrap_or(0)).to_string(),
                tick: e.tick,
            })
            .collect(),
    };
    // The bound process is a bridge if a bridge said so with this pid (its
    // `controller_bridged` event, with the remote pid), or, with no recording,
    // if it is the plant-side bridge of the run folder.
    let said = m
        .last_bridged
        .as_ref()
        .map(|b| (b.value as u64, Some(b.a[0])));
    let filed = f.bridge_pid.map(|p| (u64::from(p), None));
    if let Some((bridge_pid, host_pid)) = said.or(filed)
        && r.controller.pid.is_none_or(|p| p == bridge_pid)
    {
        let files = match &f.launcher.via_zenoh {
            Some(v) => format!(
                "on its side of the link: {}/ of the run folder (iceoryx2 domain {}, Zenoh {})",
                v.remote_dir, v.domain, v.endpoint
            ),
            None => "on the controller's host (its MAGLEV_STATS and MAGLEV_HIST_DIR there)".into(),
        };
        r.controller.bridged = Some(BridgedController {
            bridge_pid,
            host_pid,
            files,
            routes: f
                .bridge
                .as_ref()
                .map(|b| b.routes.clone())
                .unwrap_or_default(),
            refused_connections: f.bridge.as_ref().map_or(0, |b| b.refused_connections),
            denied_peers: f.bridge.as_ref().map_or(0, |b| b.denied_peers),
        });
    }
}

/// Each service's row and the closed-loop latencies: the statistics files and the
/// interval logs first, else the recording.
pub(crate) fn services_section(r: &mut RunReport, f: &RunFolder, m: &McapSummary) {
    let pf = f.stats.plant.as_ref().map(|p| &p.extra);
    // --- services --------------------------------------------------------------
    let mut from_hlog = 0;
    let mut from_file = 0;
    for svc in SERVICES {
        let common = f.stats.common(svc);
        let file = common.as_ref();
        let rec = m.stats.get(svc);
        let start = m.starts.get(svc);
        if file.is_none() && rec.is_none() && start.is_none() {
            r.services.insert(svc.to_string(), None);
            continue;
        }
        let a = start.map(|s| s.a);
        let mut s = ServiceReport {
            pid: file
                .map(|f| u64::from(f.pid))
                .or_else(|| start.map(|s| s.value as u64)),
            core: file
                .map(|f| f.rt.core.map(|c| c as u64))
                .unwrap_or_else(|| a.map(|a| a[0]).filter(|c| *c != u64::MAX)),
            sched: file
                .map(|f| f.rt.sched.clone())
                .or_else(|| a.map(|a| if a[1] == 1 { "fifo" } else { "other" }.to_string())),
            priority: file
                .map(|f| u64::from(f.rt.priority))
                .or_else(|| a.map(|a| a[2])),
            mlocked: file.map(|f| f.rt.mlocked).or_else(|| a.map(|a| a[3] == 1)),
            timer_slack_ns: file.map(|f| f.rt.timer_slack_ns),
            rt_refused: match file {
                Some(f) => {
                    f.rt.refused
                        .iter()
                        .map(|x| RefusedRequest {
                            request: x.request_name().to_string(),
                            detail: Some(x.detail.clone()),
                        })
                        .collect()
                }
                None => m
                    .refused
                    .get(svc)
                    .map(|codes| {
                        codes
                            .iter()
                            .map(|c| RefusedRequest {
                                request: maglev_types::rt_request::name(*c).to_string(),
                                detail: None,
                            })
                            .collect()
                    })
                    .unwrap_or_default(),
            },
            ticks: file.map(|f| f.ticks).or_else(|| rec.map(|s| s.iterations)),
            deadline_misses: file
                .map(|f| f.deadline_misses)
                .or_else(|| rec.map(|s| s.deadline_misses)),
            overruns: file.map(|f| f.overruns).or_else(|| rec.map(|s| s.overruns)),
            final_stats: file.is_some() || rec.is_some_and(|s| s.is_final == 1),
            events: m.events.get(svc).cloned().unwrap_or_default(),
            cpu_s: rec.map(|s| (s.cpu_user_ns + s.cpu_sys_ns) as f64 * 1e-9),
            max_rss_kib: rec.map(|s| s.max_rss_kib),
            ..ServiceReport::default()
        };
        // Every percentile from the interval log; a missing or unreadable .hlog
        // falls back to the statistics file, else unknown (never zeros).
        for (name, slot) in [("jitter", 0), ("exec", 1)] {
            let v = match f.pct(svc, name) {
                Some(p) => {
                    from_hlog += 1;
                    Some(p)
                }
                None => file.map(|f| {
                    from_file += 1;
                    if slot == 0 {
                        f.period_jitter_ns
                    } else {
                        f.exec_ns
                    }
                }),
            };
            if slot == 0 {
                s.period_jitter_ns = v;
            } else {
                s.exec_ns = v;
            }
        }
        r.services.insert(svc.to_string(), Some(s));
    }
    r.source.percentiles = match (from_hlog, from_file) {
        (0, 0) => "none".into(),
        (_, 0) => "*.hlog".into(),
        (0, _) => "the statistics files (p50/p99/p99.9/max only; no .hlog)".into(),
        _ => "*.hlog, and the statistics files where a .hlog is missing".into(),
    };
    let pl = |n: &str, file: fn(&PlantFigures) -> Percentiles| {
        f.pct("plant", n).or_else(|| pf.map(file))
    };
    r.closed_loop = ClosedLoop {
        sensor_to_command_ns: pl("latency", |p| p.sensor_to_command_ns),
        frame_to_command_publish_ns: pl("response", |p| p.frame_to_command_publish_ns),
        command_hop_ns: pl("hop", |p| p.command_hop_ns),
        controller_compute_ns: f
            .pct("controller", "exec")
            .or_else(|| f.stats.controller.as_ref().map(|c| c.exec_ns)),
    };
}

impl RunReport {
    /// The one count of lost samples, per stream: published by the producer
    /// (plant.json, controller.json; else their last loop statistics) minus
    /// recorded in run.mcap minus what the logger left out on purpose (the truth
    /// decimation, the disk budget: its `not_recorded`, logger.json). Without
    /// logger.json, the truth decimation is taken from the config and a disk
    /// budget's cut counts as lost (the source says so). Without a recording, the
    /// logger's received counts stand in for it.
    fn losses(&mut self, f: &RunFolder, m: &McapSummary, plant_rec: Option<&LoopStats>) {
        let pf = f.stats.plant.as_ref().map(|p| &p.extra);
        let mut published_from = Vec::new();
        let frames = pf
            .map(|p| (p.frames_published, "plant.json"))
            .or_else(|| plant_rec.map(|s| (s.published, "the plant's last loop statistics")));
        let truths = pf
            .map(|p| p.truth_published)
            .or_else(|| plant_rec.map(|s| s.published_aux));
        let commands = f
            .stats
            .controller
            .as_ref()
            .map(|c| (c.ticks, "controller.json"))
            .or_else(|| {
                m.stats
                    .get("controller")
                    .map(|s| s.published)
                    .map(|v| (v, "the controller's loop statistics"))
            });
        for (_, src) in [frames, commands].into_iter().flatten() {
            published_from.push(src);
        }
        let logged = f.stats.logger.as_ref().map(|l| l.extra.streams);
        let pick = |g: fn(&StreamLog) -> u64| {
            logged.map(|s| StreamCounts {
                sensor: Some(g(&s.sensor)),
                command: Some(g(&s.command)),
                truth: Some(g(&s.truth)),
            })
        };
        let (recorded, recorded_from) = if f.mcap.is_some() {
            let cnt = |t: &str| Some(m.counts.get(t).copied().unwrap_or(0));
            let counts = StreamCounts {
                sensor: cnt(maglev_logger::topics::SENSOR),
                command: cnt(maglev_logger::topics::COMMAND),
                truth: cnt(maglev_logger::topics::TRUTH),
            };
            (counts, "messages in run.mcap")
        } else if let Some(received) = pick(|s| s.received.saturating_sub(s.not_recorded)) {
            (
                received,
                "the logger's received counts less those it left out (logger.json)",
            )
        } else {
            (StreamCounts::default(), "nothing recorded")
        };
        let every = self.truth_every;
        let left_out = pick(|s| s.not_recorded).unwrap_or(StreamCounts {
            sensor: Some(0),
            command: Some(0),
            truth: truths.map(|t| t - t / every),
        });
        let lost = |p: Option<u64>, rec: Option<u64>, out: Option<u64>| match (p, rec, out) {
            (Some(p), Some(rc), Some(o)) => Some(p.saturating_sub(rc).saturating_sub(o)),
            _ => None,
        };
        self.lost_by_stream = StreamCounts {
            sensor: lost(frames.map(|x| x.0), recorded.sensor, left_out.sensor),
            command: lost(commands.map(|x| x.0), recorded.command, left_out.command),
            truth: lost(truths, recorded.truth, left_out.truth),
        };
        let l = &self.lost_by_stream;
        self.lost_samples = match (l.sensor, l.command, l.truth) {
            (Some(a), Some(b), Some(t)) => Some(a + b + t),
            _ => None,
        };
        let nothing_recorded = recorded.sensor.is_none();
        self.recorded_by_stream = recorded;
        self.not_recorded_by_stream = left_out;
        let left_out_from = if logged.is_some() {
            "left out on purpose: the logger's count (logger.json)"
        } else {
            "left out on purpose: the truth decimation of the config (no logger.json: a disk budget's cut counts as lost)"
        };
        self.source.losses = if published_from.is_empty() {
            format!("unknown: no producer counts; recorded: {recorded_from}")
        } else if nothing_recorded {
            format!(
                "published: {}; recorded: {recorded_from}",
                published_from.join(", ")
            )
        } else {
            format!(
                "published: {}; recorded: {recorded_from}; {left_out_from}",
                published_from.join(", ")
            )
        };
    }
}
