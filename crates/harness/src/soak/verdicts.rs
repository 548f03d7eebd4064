//! The soak's verdicts: determinism (against the in-process reference, a
//! second pass or a replay), resources and timing.

use super::*;

/// The reference digest thread of a lockstep soak with the built-in controller.
pub(crate) struct Reference {
    pub(crate) target: Arc<AtomicU64>,
    pub(crate) done: Arc<AtomicBool>,
    pub(crate) handle: std::thread::JoinHandle<Result<(u64, String)>>,
}

impl Reference {
    pub(crate) fn start(cfg: &ResolvedRun) -> Result<Self> {
        let mut r = cfg
            .digest_reference()
            .context("building the in-process reference")?;
        let target = Arc::new(AtomicU64::new(0));
        let done = Arc::new(AtomicBool::new(false));
        let (t, d) = (target.clone(), done.clone());
        let handle = std::thread::Builder::new()
            .name("soak-reference".into())
            .spawn(move || {
                loop {
                    // Read `done` before the target: after it is set the target is
                    // final.
                    let finished = d.load(Ordering::Acquire);
                    let goal = t.load(Ordering::Acquire);
                    // In slices, so that a final target is seen soon.
                    while r.ticks() < goal {
                        r.advance_to(goal.min(r.ticks() + 10_000));
                    }
                    if finished {
                        return Ok((r.ticks(), r.digest()));
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
            })
            .context("starting the reference thread")?;
        Ok(Reference {
            target,
            done,
            handle,
        })
    }

    /// The digest after exactly `ticks` (the plant's final count).
    pub(crate) fn finish(self, ticks: u64) -> Result<(u64, String)> {
        self.target.store(ticks, Ordering::Release);
        self.done.store(true, Ordering::Release);
        match self.handle.join() {
            Ok(r) => r,
            Err(_) => bail!("the reference thread panicked"),
        }
    }
}

/// The plant's final tick count and digest from `DIR/plant.json`.
pub(crate) fn plant_digest(dir: &Path) -> Result<(u64, String)> {
    let path = dir.join("plant.json");
    let s: PlantStats =
        ServiceStats::read(&path).with_context(|| format!("reading {}", path.display()))?;
    if s.extra.digest.is_empty() {
        bail!("{} has no digest", path.display());
    }
    Ok((s.ticks, s.extra.digest))
}

pub(crate) fn dir_bytes(dir: &Path) -> u64 {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return 0;
    };
    rd.flatten()
        .map(|e| match e.metadata() {
            Ok(m) if m.is_dir() => dir_bytes(&e.path()),
            Ok(m) => m.len(),
            Err(_) => 0,
        })
        .sum()
}

/// The resolved configuration of a soak: the run's, with the wall clock ending it
/// (the tick budget the 10-day maximum), the disk budget split 70 / 15 / 15 and,
/// under `--chaos`, controller restarts on.
pub(crate) fn soak_config(a: &SoakArgs, req: &RunRequest) -> Result<ResolvedRun> {
    let mut cfg = crate::launcher::resolve(req)?;
    let mode = cfg.run.mode;
    if a.chaos && mode != Mode::Realtime {
        bail!("--chaos needs --mode realtime: faults make a lockstep run wait, not recover");
    }
    // The wall clock ends the run: the tick budget only has to be large enough.
    cfg.run.ticks = (maglev_runtime::config::MAX_DURATION_S * cfg.control_rate_hz()) as u64;
    // The disk budget: 70 % for the full-rate recording, 15 % for the decimated
    // rest, 15 % for the flight recorder (at most four windows per file, about 480
    // bytes per tick).
    cfg.logger.max_full_rate_mb = (a.max_disk as f64 * 0.70 / 1e6).max(1.0) as u64;
    cfg.logger.max_total_mb = (a.max_disk as f64 * 0.85 / 1e6).max(1.0) as u64;
    cfg.logger.flight_recorder_ms = (a.flight_recorder * 1e3).round() as u64;
    let flight_file_bytes = 4.0 * a.flight_recorder * cfg.control_rate_hz() * 480.0;
    cfg.logger.flight_recorder_max =
        ((a.max_disk as f64 * 0.15 / flight_file_bytes.max(1.0)) as u64).clamp(1, 100_000);
    if a.chaos {
        cfg.run.controller_restart = RestartPolicy::OnFailure;
        cfg.run.controller_restart_max = maglev_runtime::config::MAX_CONTROLLER_RESTARTS;
    }
    Ok(cfg)
}

/// Chaos recovery: after each fault, a safe state (if any) must be followed by a
/// re-levitation before the next fault or the end.
pub(crate) fn judge_recovery(watch: &mut Watch) {
    let end_ns = u64::MAX;
    for i in 0..watch.faults.len() {
        let from = watch.fault_at_ns[i];
        let to = watch.fault_at_ns.get(i + 1).copied().unwrap_or(end_ns);
        let safe = watch.safe_state_at_ns.iter().any(|&t| t >= from && t < to);
        watch.faults[i].safe_state = safe;
        if safe {
            let last_safe = watch
                .safe_state_at_ns
                .iter()
                .filter(|&&t| t >= from && t < to)
                .max()
                .copied()
                .unwrap_or(from);
            watch.faults[i].recovered = Some(
                watch
                    .relevitated_at_ns
                    .iter()
                    .any(|&t| t >= last_safe && t < to),
            );
        }
    }
}

/// The determinism verdict, and the replay behind it in realtime.
pub(crate) fn determinism_verdict(
    a: &SoakArgs,
    cfg: &ResolvedRun,
    req: &RunRequest,
    dir: &Path,
    reference: Option<Reference>,
    out: &mut dyn std::io::Write,
) -> Result<(Verdict, Option<ReplayOutcome>)> {
    let two_passes = cfg.run.mode == Mode::Lockstep && a.controller_cmd.is_some();
    let mut replay = None;
    let determinism = if let Some(r) = reference {
        let (ticks, digest) = plant_digest(dir)?;
        let (rt, rd) = r.finish(ticks)?;
        Verdict {
            pass: Some(rt == ticks && rd == digest),
            method: "lockstep: the plant's trajectory digest against an in-process reference computed on the fly (built-in controller, same seed)".into(),
            detail: if rd == digest {
                format!("digest {digest} equal over {ticks} ticks")
            } else {
                format!("the plant's digest {digest} over {ticks} ticks differs from the reference's {rd} over {rt}")
            },
            ticks_covered: if rd == digest { ticks } else { 0 },
            applies: true,
        }
    } else if two_passes {
        let (ticks, digest) = plant_digest(dir)?;
        let second = dir.join("second-pass");
        let mut cfg2 = cfg.clone();
        cfg2.run.ticks = ticks;
        cfg2.run.namespace = format!("{}-2", cfg.run.namespace);
        let req2 = RunRequest {
            out: Some(second.clone()),
            ..req.clone()
        };
        if !a.quiet && !a.json {
            writeln!(
                out,
                "maglev soak: second lockstep pass, {ticks} ticks, into {}",
                second.display()
            )?;
        }
        crate::launcher::run_resolved(&req2, &cfg2, &mut crate::launcher::NoSupervisor)?;
        let (t2, d2) = plant_digest(&second)?;
        Verdict {
            pass: Some(t2 == ticks && d2 == digest),
            method: "lockstep, controller of the user's: two passes of the same number of ticks, digests compared".into(),
            detail: if t2 == ticks && d2 == digest {
                format!("digest {digest} equal in both passes over {ticks} ticks")
            } else {
                format!("pass 1: {digest} over {ticks} ticks; pass 2: {d2} over {t2} ticks")
            },
            ticks_covered: if d2 == digest { ticks } else { 0 },
            applies: true,
        }
    } else {
        if !a.quiet && !a.json {
            writeln!(out, "maglev soak: replaying the recording")?;
        }
        let replayed = match &a.controller_cmd {
            Some(c) => crate::replay_process::replay_process(dir, Some(c)),
            None => crate::replay::replay_builtin(dir),
        };
        match replayed {
            Ok(o) => {
                let v = Verdict {
                    pass: Some(o.first_divergence.is_none() && o.reproduced > 0),
                    method: format!(
                        "realtime: the recording's sensor frames replayed through {}, every command compared bit for bit (one segment per controller process)",
                        o.controller
                    ),
                    detail: o.describe().replace('\n', "; "),
                    ticks_covered: o.ticks_covered,
                    applies: true,
                };
                replay = Some(o);
                v
            }
            Err(e) => Verdict {
                pass: Some(false),
                method: "realtime: replay of the recording".into(),
                detail: format!("the recording could not be replayed: {e:#}"),
                ticks_covered: 0,
                applies: true,
            },
        }
    };

    Ok((determinism, replay))
}

/// Flat resources after the warm-up: per service (the last process of it), resident
/// memory grew by at most 1 % + 512 KiB, open files did not grow, no major faults.
pub(crate) fn resource_verdict(rows: &[Row], warm_up_s: f64) -> Verdict {
    let after: Vec<&Row> = rows.iter().filter(|r| r.t_s > warm_up_s).collect();
    let mut problems = Vec::new();
    let mut figures = Vec::new();
    let mut checked = 0;
    for (name, _) in SERVICES {
        let last_pid = after
            .last()
            .and_then(|r| r.services.get(name))
            .map(|s| s.pid);
        let Some(pid) = last_pid else { continue };
        let of_pid: Vec<&ServiceRow> = after
            .iter()
            .filter_map(|r| r.services.get(name))
            .filter(|s| s.pid == pid)
            .collect();
        let (Some(first), Some(last)) = (of_pid.first(), of_pid.last()) else {
            continue;
        };
        checked += 1;
        let grew = last.rss_kib.saturating_sub(first.rss_kib);
        let allowed = first.rss_kib / 100 + 512;
        let major: u64 = of_pid.iter().skip(1).map(|s| s.major_faults).sum();
        figures.push(format!(
            "{name} RSS {:.1} → {:.1} MiB, open files {} → {}, major faults {major}",
            first.rss_kib as f64 / 1024.0,
            last.rss_kib as f64 / 1024.0,
            first.open_files,
            last.open_files
        ));
        if grew > allowed {
            problems.push(format!("{name}'s resident memory grew by {grew} KiB"));
        }
        if last.open_files > first.open_files {
            problems.push(format!(
                "{name}'s open files grew from {} to {}",
                first.open_files, last.open_files
            ));
        }
        if major > 0 {
            problems.push(format!(
                "{name} had {major} major page faults after the warm-up"
            ));
        }
    }
    let method = format!(
        "per process, from the first row after the {warm_up_s:.0} s warm-up to the last: resident memory (/proc/<pid>/statm) grows by at most 1 % + 512 KiB, open files (/proc/<pid>/fd) do not grow, no major page faults (process-wide, from getrusage)"
    );
    if checked == 0 || after.len() < 2 {
        return Verdict {
            pass: None,
            method,
            detail: format!(
                "not checked: fewer than two rows after the warm-up ({} rows)",
                after.len()
            ),
            ticks_covered: 0,
            applies: true,
        };
    }
    Verdict {
        pass: Some(problems.is_empty()),
        method,
        detail: if problems.is_empty() {
            figures.join("; ")
        } else {
            format!("{}; {}", problems.join("; "), figures.join("; "))
        },
        ticks_covered: 0,
        applies: true,
    }
}

pub(crate) fn timing_verdict(
    a: &SoakArgs,
    cfg: &ResolvedRun,
    dir: &Path,
    mode: Mode,
    interrupted: bool,
    out: &mut dyn std::io::Write,
) -> Result<(Verdict, Timing)> {
    let plant: Option<PlantStats> = ServiceStats::read(&dir.join("plant.json")).ok();
    let ctl: Option<ControllerStats> = ServiceStats::read(&dir.join("controller.json")).ok();
    let ticks = plant.as_ref().map_or(0, |p| p.ticks);
    let misses = plant.as_ref().map_or(0, |p| p.deadline_misses);
    let per_million = |n: u64, of: u64| {
        if of > 0 {
            n as f64 * 1e6 / of as f64
        } else {
            0.0
        }
    };
    let mut t = Timing {
        ticks,
        plant_misses: misses,
        plant_misses_per_million: per_million(misses, ticks),
        plant_misses_by_cause: plant
            .as_ref()
            .map(|p| p.extra.misses_by_cause.clone())
            .unwrap_or_default(),
        controller_misses: ctl.as_ref().map_or(0, |c| c.deadline_misses),
        plant_jitter_ns: plant.as_ref().map(|p| p.period_jitter_ns),
        ..Timing::default()
    };
    if mode == Mode::Lockstep {
        t.cyclictest_skipped = Some("lockstep: no deadlines".into());
        return Ok((
            Verdict {
                pass: None,
                method: "misses per million ticks".into(),
                detail: "a lockstep run has no deadlines".into(),
                ticks_covered: 0,
                applies: false,
            },
            t,
        ));
    }
    let period_us = (1e6 / cfg.control_rate_hz()).round() as u64;
    let secs = a.cyclictest.unwrap_or((a.duration / 10.0).max(60.0));
    let spec = &cfg.rt.plant.spec;
    if secs <= 0.0 {
        t.cyclictest_skipped = Some("skipped (--cyclictest 0)".into());
    } else if interrupted {
        t.cyclictest_skipped = Some("skipped: the soak was interrupted".into());
    } else if !maglev_runtime::cyclictest::installed() {
        t.cyclictest_skipped = Some("cyclictest is not installed (Debian: rt-tests)".into());
    } else {
        if !a.quiet && !a.json {
            writeln!(
                out,
                "maglev soak: cyclictest on core {} for {secs:.0} s",
                spec.core.unwrap_or(0)
            )?;
        }
        match maglev_runtime::cyclictest::run(
            spec.core.unwrap_or(0),
            spec.priority.max(1),
            period_us,
            secs.ceil() as u64,
        ) {
            Ok(c) => {
                let late = c.at_least(period_us);
                t.cyclictest = Some(CyclictestFigures {
                    command: c.command.clone(),
                    samples: c.samples(),
                    late_by_a_period_per_million: per_million(late, c.samples()),
                    latency_ns: c.percentiles(),
                });
            }
            Err(e) => t.cyclictest_skipped = Some(e.to_string()),
        }
    }
    let method = "plant deadline misses per million ticks, next to cyclictest's wake-ups at least one period late per million on the same core; passes when the plant's rate is at most cyclictest's plus 1 per million".to_string();
    let verdict = match &t.cyclictest {
        _ if a.chaos => Verdict {
            pass: None,
            method,
            detail: format!(
                "the chaos faults cause misses by design; plant {:.1} misses per million ticks ({misses} of {ticks}){}",
                t.plant_misses_per_million,
                t.cyclictest.as_ref().map_or(String::new(), |c| format!(
                    "; cyclictest {:.1} period-late wake-ups per million",
                    c.late_by_a_period_per_million
                ))
            ),
            ticks_covered: ticks,
            applies: false,
        },
        Some(c) => Verdict {
            pass: Some(t.plant_misses_per_million <= c.late_by_a_period_per_million + 1.0),
            method,
            detail: format!(
                "plant {:.1} misses per million ticks ({misses} of {ticks}); cyclictest {:.1} period-late wake-ups per million ({} samples, max {:.0} µs)",
                t.plant_misses_per_million,
                c.late_by_a_period_per_million,
                c.samples,
                c.latency_ns.max as f64 / 1e3
            ),
            ticks_covered: ticks,
            applies: true,
        },
        None => Verdict {
            pass: None,
            method,
            detail: format!(
                "plant {:.1} misses per million ticks ({misses} of {ticks}); no yardstick: {}",
                t.plant_misses_per_million,
                t.cyclictest_skipped.clone().unwrap_or_default()
            ),
            ticks_covered: ticks,
            applies: true,
        },
    };
    Ok((verdict, t))
}
