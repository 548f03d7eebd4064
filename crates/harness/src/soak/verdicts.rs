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
/// (the tick budget the 10-day maximum) and, under `--chaos`, controller restarts
/// on; the disk budget is applied after, once the output folder is known
/// ([`apply_disk_budget`]).
pub(crate) fn soak_config(a: &SoakArgs, req: &RunRequest) -> Result<ResolvedRun> {
    let mut cfg = crate::launcher::resolve(req)?;
    let mode = cfg.run.mode;
    if a.chaos && mode != Mode::Realtime {
        bail!("--chaos needs --mode realtime: faults make a lockstep run wait, not recover");
    }
    // The wall clock ends the run: the tick budget only has to be large enough.
    cfg.run.ticks = (maglev_runtime::config::MAX_DURATION_S * cfg.control_rate_hz()) as u64;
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

/// The determinism verdict, and the replay behind it in realtime. `wall_s` is
/// the run's wall time.
pub(crate) fn determinism_verdict(
    a: &SoakArgs,
    cfg: &ResolvedRun,
    req: &RunRequest,
    dir: &Path,
    reference: Option<Reference>,
    wall_s: f64,
    out: &mut dyn std::io::Write,
) -> Result<(Verdict, Option<ReplayOutcome>)> {
    let two_passes = super::two_passes(a, cfg);
    let whole = |ticks: u64, equal: bool| {
        if equal {
            Coverage::of(ticks, wall_s, Vec::new())
        } else {
            Coverage::none(ticks)
        }
    };
    let need = Some(PASS_COVERAGE_PCT);
    if let Some(r) = reference {
        let (ticks, digest) = plant_digest(dir)?;
        let (rt, rd) = r.finish(ticks)?;
        let equal = rt == ticks && rd == digest;
        let detail = if equal {
            format!("digest {digest} equal over {ticks} ticks")
        } else {
            format!(
                "the plant's digest {digest} over {ticks} ticks differs from the reference's {rd} over {rt}"
            )
        };
        let method = "lockstep: the plant's trajectory digest against an in-process reference computed on the fly (built-in controller, same seed)";
        return Ok((
            Verdict::new(Some(equal), method, detail, whole(ticks, equal), need, true),
            None,
        ));
    }
    if two_passes {
        let (ticks, digest) = plant_digest(dir)?;
        let (t2, d2) = second_pass(a, cfg, req, dir, ticks, out)?;
        let equal = t2 == ticks && d2 == digest;
        let detail = if equal {
            format!("digest {digest} equal in both passes over {ticks} ticks")
        } else {
            format!("pass 1: {digest} over {ticks} ticks; pass 2: {d2} over {t2} ticks")
        };
        let method = format!(
            "lockstep, controller of the user's: a second lockstep pass of the first pass's {ticks} ticks (the soak's {:.0} s were split into two passes of {:.0} s), digests compared",
            a.duration,
            a.duration / 2.0
        );
        return Ok((
            Verdict::new(Some(equal), method, detail, whole(ticks, equal), need, true),
            None,
        ));
    }
    if !a.quiet && !a.json {
        writeln!(out, "maglev soak: replaying the recording")?;
    }
    let run_ticks = plant_digest(dir).map_or(0, |(t, _)| t);
    let replayed = match super::active_program(a, cfg) {
        (Some(c), name) => crate::replay_process::replay_process_of(dir, Some(&c), &name),
        (None, name) => crate::replay::replay_builtin_of(dir, &name),
    };
    let o = match replayed {
        Ok(o) => o,
        Err(e) => {
            let v = Verdict::new(
                None,
                "realtime: replay of the recording",
                format!("not checked: the recording could not be replayed: {e:#}"),
                Coverage::none(run_ticks),
                need,
                true,
            );
            return Ok((v, None));
        }
    };
    let coverage = Coverage::of(run_ticks, wall_s, replay_gaps(&o, run_ticks));
    let intact = o.first_divergence.is_none() && o.reproduced > 0;
    let mut detail = o.describe().replace('\n', "; ");
    if !coverage.gaps.is_empty() {
        detail += &format!(
            "; checked {} of {} ticks ({:.3} %), not checked by cause: {}",
            coverage.ticks,
            run_ticks,
            coverage.pct,
            coverage.gaps_text()
        );
    }
    let method = format!(
        "realtime: the recording's sensor frames replayed through {}, every command compared bit for bit (one segment per controller process; a hole in the recording ends its segment); PASS needs {PASS_COVERAGE_PCT} % of the run's ticks checked",
        o.controller
    );
    let pass = if o.reproduced == 0 && o.first_divergence.is_none() {
        None
    } else {
        Some(intact)
    };
    Ok((
        Verdict::new(pass, method, detail, coverage, need, true),
        Some(o),
    ))
}

/// The second lockstep pass of `ticks` ticks, into `dir/second-pass`: its ticks
/// and digest.
fn second_pass(
    a: &SoakArgs,
    cfg: &ResolvedRun,
    req: &RunRequest,
    dir: &Path,
    ticks: u64,
    out: &mut dyn std::io::Write,
) -> Result<(u64, String)> {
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
            "maglev soak: second lockstep pass, the first pass's {ticks} ticks again, into {}",
            second.display()
        )?;
    }
    crate::launcher::run_resolved(&req2, &cfg2, &mut crate::launcher::NoSupervisor)?;
    plant_digest(&second)
}

/// The ticks of a run of `run_ticks` a replay did not check, with their causes.
pub(crate) fn replay_gaps(o: &ReplayOutcome, run_ticks: u64) -> Vec<Gap> {
    use crate::replay::SegmentEnd;
    let mut gaps = Vec::new();
    let mut push = |from: u64, to: u64, cause: &str, detail: String| {
        if from <= to && from < run_ticks {
            gaps.push(Gap {
                from_tick: from,
                to_tick: to.min(run_ticks.saturating_sub(1)),
                cause: cause.to_string(),
                detail,
            });
        }
    };
    let mut next = 0u64;
    for (i, s) in o.segments.iter().enumerate() {
        if s.first_tick > next {
            let (cause, why) = if i == 0 {
                (
                    "startup",
                    "before the controller's first answer".to_string(),
                )
            } else {
                (
                    "restart",
                    "between two controller processes: none answered".to_string(),
                )
            };
            push(next, s.first_tick - 1, cause, why);
        }
        let from = s.checked_to.map_or(s.first_tick, |c| c + 1);
        match &s.end {
            SegmentEnd::Complete => {}
            SegmentEnd::MissingFrame { tick, to } => {
                push(
                    from,
                    *to,
                    "recording_gap",
                    format!("the recording lacks frames {tick}-{to}"),
                );
                push(
                    to + 1,
                    s.last_tick,
                    "after_recording_gap",
                    "the controller's history is unknown after a hole in the recording".into(),
                );
            }
            SegmentEnd::Diverged { tick, .. } => push(
                from,
                run_ticks.saturating_sub(1),
                "after_divergence",
                format!("not compared after the divergence at tick {tick}"),
            ),
        }
        next = s.last_tick + 1;
        if matches!(s.end, SegmentEnd::Diverged { .. }) {
            return gaps;
        }
    }
    let (cause, why) = if let Some(t) = o.full_rate_until {
        (
            "decimated",
            format!("recorded decimated after tick {t} (the disk budget)"),
        )
    } else if let Some(t) = o.damaged.as_ref().or(o.truncated.as_ref()) {
        ("recording_end", format!("the recording ends early: {t}"))
    } else {
        (
            "end",
            "after the controller's last recorded answer".to_string(),
        )
    };
    push(next, run_ticks.saturating_sub(1), cause, why);
    gaps
}

/// The Theil–Sen slope of `y` over `x` (per unit of `x`): the median of the
/// slopes between every two points. Unlike a least-squares fit, a point that dips
/// for a moment (memory returned and taken back within a row) does not tilt it,
/// while a growth that goes on moves most pairs; 0 with fewer than two distinct
/// `x`. O(n²) pairs, once at the end (a 24 h soak has 1 440 rows: 10⁶ pairs).
pub(crate) fn slope(points: &[(f64, f64)]) -> f64 {
    let mut slopes: Vec<f64> = points
        .iter()
        .enumerate()
        .flat_map(|(i, a)| points[i + 1..].iter().map(move |b| (a, b)))
        .filter(|(a, b)| b.0 != a.0)
        .map(|(a, b)| (b.1 - a.1) / (b.0 - a.0))
        .collect();
    if slopes.is_empty() {
        return 0.0;
    }
    slopes.sort_by(f64::total_cmp);
    let n = slopes.len();
    if n % 2 == 1 {
        slopes[n / 2]
    } else {
        (slopes[n / 2 - 1] + slopes[n / 2]) / 2.0
    }
}

/// The smallest resident-memory growth over a soak's judged span the verdict
/// calls a trend, MiB.
pub(crate) const RSS_RESOLUTION_MIB: f64 = 0.5;

/// The resident-memory budget of a process of `rss_mib`, MiB per hour: 4 MiB/h or
/// 1 %/h, whichever is larger.
pub(crate) fn rss_budget_mib_per_h(rss_mib: f64) -> f64 {
    (rss_mib * 0.01).max(4.0)
}

/// One service's resources after the warm-up (the rows of its last process):
/// the figures, and the problems.
fn service_resources(name: &str, of_pid: &[&ServiceRow], t: &[f64]) -> (String, Vec<String>) {
    let mib: Vec<(f64, f64)> = t
        .iter()
        .zip(of_pid)
        .map(|(t, s)| (t / 3600.0, s.rss_floor_kib as f64 / 1024.0))
        .collect();
    let fds: Vec<(f64, f64)> = t
        .iter()
        .zip(of_pid)
        .map(|(t, s)| (t / 3600.0, s.open_files as f64))
        .collect();
    let span_h = mib.last().map_or(0.0, |l| l.0) - mib.first().map_or(0.0, |f| f.0);
    let mean = mib.iter().map(|p| p.1).sum::<f64>() / mib.len().max(1) as f64;
    let (rss_slope, fd_slope) = (slope(&mib), slope(&fds));
    let budget = rss_budget_mib_per_h(mean);
    let major: u64 = of_pid.iter().skip(1).map(|s| s.major_faults).sum();
    let (first, last) = (of_pid[0], of_pid[of_pid.len() - 1]);
    let figures = format!(
        "{name} RSS floor {:.1} → {:.1} MiB, trend {rss_slope:+.2} MiB/h (budget {budget:.1}); open files {} → {}, trend {:+.2}/h over {:.0} s; major faults {major}",
        first.rss_floor_kib as f64 / 1024.0,
        last.rss_floor_kib as f64 / 1024.0,
        first.open_files,
        last.open_files,
        fd_slope,
        span_h * 3600.0
    );
    let mut problems = Vec::new();
    // A trend over the budget fails once it amounts to more than half a MiB over
    // the span judged: below that, a short soak cannot tell the allocator's steps
    // (an arena grows by 132 KiB at a time) from a leak.
    if rss_slope > budget && rss_slope * span_h > RSS_RESOLUTION_MIB {
        problems.push(format!(
            "{name}'s resident memory grows {rss_slope:.2} MiB/h, over the budget of {budget:.1} MiB/h"
        ));
    }
    // Open files: budget 0 per hour; less than one descriptor of trend over the
    // span judged is a count that only moved within the rows, not a growth.
    if fd_slope * span_h >= 1.0 {
        problems.push(format!(
            "{name}'s open files grow {fd_slope:.2} per hour ({} → {})",
            first.open_files, last.open_files
        ));
    }
    if major > 0 {
        problems.push(format!(
            "{name} had {major} major page faults after the warm-up"
        ));
    }
    (figures, problems)
}

/// Resources after the warm-up, judged as a trend: per service (its last
/// process), the Theil–Sen slope of resident memory over the rows within
/// [`rss_budget_mib_per_h`], of open files below one descriptor over the span
/// (0 per hour), and no major page faults.
pub(crate) fn resource_verdict(rows: &[Row], warm_up_s: f64) -> Verdict {
    let after = rows_after(rows, warm_up_s);
    let mut problems = Vec::new();
    let mut figures = Vec::new();
    let mut checked = 0;
    for (name, _) in SERVICES {
        let last_pid = after
            .last()
            .and_then(|r| r.services.get(name))
            .map(|s| s.pid);
        let Some(pid) = last_pid else { continue };
        let (t, of_pid): (Vec<f64>, Vec<&ServiceRow>) = after
            .iter()
            .filter_map(|r| r.services.get(name).map(|s| (r.t_s, s)))
            .filter(|(_, s)| s.pid == pid)
            .unzip();
        if of_pid.len() < 2 {
            continue;
        }
        checked += 1;
        let (f, p) = service_resources(name, &of_pid, &t);
        figures.push(f);
        problems.extend(p);
    }
    let method = format!(
        "per process, over the rows after the {warm_up_s:.0} s warm-up: the trend (Theil–Sen: the median slope between every two rows) of each row's floor of resident memory (/proc/<pid>/statm every 100 ms) at most 4 MiB/h or 1 %/h of it, whichever is larger (a trend amounting to less than 0.5 MiB over the span is within the sampling's resolution); of open files (/proc/<pid>/fd) 0 per hour (less than one descriptor over the span); no major page faults (process-wide, from getrusage)"
    );
    let run_ticks = rows.last().map_or(0, |r| r.plant_ticks);
    if checked == 0 || after.len() < 2 {
        let detail = format!(
            "not checked: fewer than two rows after the warm-up ({} rows)",
            after.len()
        );
        return Verdict::new(None, method, detail, Coverage::none(run_ticks), None, true);
    }
    let detail = if problems.is_empty() {
        figures.join("; ")
    } else {
        format!("{}; {}", problems.join("; "), figures.join("; "))
    };
    Verdict::new(
        Some(problems.is_empty()),
        method,
        detail,
        rows_coverage(rows, warm_up_s),
        None,
        true,
    )
}

/// The rows that began after the warm-up (the row before ended at or after it):
/// a row's figures, its floor of resident memory among them, cover the whole
/// row, and a row begun in the warm-up would carry the services' start.
fn rows_after(rows: &[Row], warm_up_s: f64) -> Vec<&Row> {
    rows.iter()
        .enumerate()
        .filter(|(i, _)| *i > 0 && rows[i - 1].t_s >= warm_up_s)
        .map(|(_, r)| r)
        .collect()
}

/// The ticks the rows after the warm-up span: the warm-up is the gap.
fn rows_coverage(rows: &[Row], warm_up_s: f64) -> Coverage {
    let run_ticks = rows.last().map_or(0, |r| r.plant_ticks);
    let wall_s = rows.last().map_or(0.0, |r| r.t_s);
    // The first row after the warm-up is the baseline: its end starts the span.
    let start = rows_after(rows, warm_up_s)
        .first()
        .map_or(run_ticks, |r| r.plant_ticks);
    let gaps = if start > 0 {
        vec![Gap {
            from_tick: 0,
            to_tick: start - 1,
            cause: "warm_up".into(),
            detail: format!(
                "the {warm_up_s:.0} s warm-up and the first row after it (the baseline)"
            ),
        }]
    } else {
        Vec::new()
    };
    Coverage::of(run_ticks, wall_s, gaps)
}

/// The timing verdict and figures; `wall_s` is the run's wall time.
pub(crate) fn timing_verdict(
    a: &SoakArgs,
    cfg: &ResolvedRun,
    dir: &Path,
    (mode, interrupted, wall_s): (Mode, bool, f64),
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
    let whole = Coverage::of(ticks, wall_s, Vec::new());
    if mode == Mode::Lockstep {
        t.cyclictest_skipped = Some("lockstep: no deadlines".into());
        let v = Verdict::new(
            None,
            "controller-caused misses per million ticks",
            "a lockstep run has no deadlines",
            whole,
            None,
            false,
        );
        return Ok((v, t));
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
    let verdict = timing_judgement(a, &t, whole);
    Ok((verdict, t))
}

/// The misses the controller caused (`controller_late`: the frame reached it in
/// time, its answer left late), per million ticks.
fn controller_caused(t: &Timing) -> (u64, f64) {
    let n = t
        .plant_misses_by_cause
        .get(maglev_types::miss_cause::name(
            maglev_types::miss_cause::CONTROLLER_LATE,
        ))
        .copied()
        .unwrap_or(0);
    let pm = if t.ticks > 0 {
        n as f64 * 1e6 / t.ticks as f64
    } else {
        0.0
    };
    (n, pm)
}

/// Judges the controller's misses against `--controller-miss-budget`; the host's
/// (and the transport's) are reported beside, with cyclictest's figure of the
/// host.
fn timing_judgement(a: &SoakArgs, t: &Timing, whole: Coverage) -> Verdict {
    let (n, pm) = controller_caused(t);
    let budget = a.controller_miss_budget;
    let method = format!(
        "the plant's deadline misses the controller caused (the frame reached it in time, its answer left late: miss cause controller_late) per million ticks, against a budget of {budget} per million; the misses of the host and the transport (the plant woke late, the frame or the answer travelled late) and the frames never answered are reported beside, with the host as it was during the soak (the plant's own wake-up jitter on its core, measured every tick, the measurement cyclictest makes) and cyclictest's period-late wake-ups on the plant's core after the soak as the host's yardstick"
    );
    let beside = format!(
        "all misses {:.1} per million ({} of {}; {})",
        t.plant_misses_per_million,
        t.plant_misses,
        t.ticks,
        if t.plant_misses > 0 {
            maglev_report::run_report::causes_text(&t.plant_misses_by_cause)
        } else {
            "none".into()
        }
    );
    let during = t.plant_jitter_ns.as_ref().map_or_else(String::new, |j| {
        format!(
            "; the host during the soak: plant wake-up jitter p99 {:.1} µs, p99.9 {:.1} µs, max {:.0} µs",
            j.p99 as f64 / 1e3,
            j.p999 as f64 / 1e3,
            j.max as f64 / 1e3
        )
    });
    let cyclic = t.cyclictest.as_ref().map_or_else(
        || {
            format!(
                "; cyclictest: {}",
                t.cyclictest_skipped.clone().unwrap_or_default()
            )
        },
        |c| {
            format!(
                "; cyclictest {:.1} period-late wake-ups per million ({} samples, max {:.0} µs)",
                c.late_by_a_period_per_million,
                c.samples,
                c.latency_ns.max as f64 / 1e3
            )
        },
    );
    let host = format!("{during}{cyclic}");
    if a.chaos {
        let detail = format!(
            "the chaos faults cause misses by design; controller-caused {pm:.1} per million; {beside}{host}"
        );
        return Verdict::new(None, method, detail, whole, None, false);
    }
    if t.ticks == 0 {
        return Verdict::new(
            None,
            method,
            "not checked: the plant ran no tick",
            whole,
            None,
            true,
        );
    }
    let detail = format!(
        "controller-caused {pm:.1} misses per million ({n}), budget {budget}; {beside}{host}"
    );
    Verdict::new(Some(pm <= budget), method, detail, whole, None, true)
}
