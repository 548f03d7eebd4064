//! The console summary of a run and its exit status, both from the typed
//! [`RunReport`]: what `maglev run` and `maglev report` print, and the one
//! exit-status rule (`maglev_types::exit_status`) that `maglev run` and the soak
//! apply.

use std::fmt::Display;
use std::io::Write;
use std::path::Path;

use anyhow::Result;
use maglev_runtime::Percentiles;
use maglev_types::exit_status;

use crate::run_report::{ControllerReport, RunReport, ServiceReport};

/// Why a run did not end cleanly: what the exit status says, in words.
#[derive(Debug, Clone, PartialEq)]
pub enum Failure {
    /// The run failed before it started.
    Early(String),
    /// The results could not be saved.
    Unsaved(String),
    /// The plant never ran.
    PlantDidNotRun,
    /// A service did not exit cleanly: its name (`controller-<name>` for a
    /// shadow or the fallback) and how it ended.
    Exited(String, String),
    /// `--via-zenoh`, but the plant bound a controller directly.
    BypassedBridge {
        /// The controller's process id.
        pid: Option<u64>,
        /// The iceoryx2 domain it should have used.
        domain: String,
    },
    /// Controller restarts without as many re-levitations.
    NotRecovered {
        /// Restarts.
        restarts: u64,
        /// Re-levitations.
        relevitated: u64,
    },
}

/// The exit status of a run and the failures behind it.
#[derive(Debug, Clone, PartialEq)]
pub struct Judgement {
    /// A code of `maglev_types::exit_status`.
    pub status: u32,
    /// What went wrong, in the order it was found.
    pub failures: Vec<Failure>,
}

impl RunReport {
    /// The exit status of the run (`maglev_types::exit_status`): 0 every service
    /// exited cleanly and the rotor stayed within its limits; 1 the run completed
    /// but the rotor went beyond a limit (NOT STABLE); 2 a service failed (did not
    /// start, could not connect, crashed, exited with an error, or the results
    /// could not be saved), whatever the rotor did; 3 faults occurred and were
    /// recovered (every controller restart followed by a re-levitation, and every
    /// service exited cleanly at the end); 4 a stable run whose recording is
    /// damaged (a chunk's checksum). `no_logger`: the run had no logger.
    pub fn exit_status(&self, no_logger: bool) -> Judgement {
        let mut failures = Vec::new();
        let failed = |failures: Vec<Failure>| Judgement {
            status: exit_status::SERVICE_FAILED,
            failures,
        };
        if let Some(f) = &self.early_failure {
            return failed(vec![Failure::Early(f.clone())]);
        }
        if let Some(e) = &self.write_error {
            failures.push(Failure::Unsaved(e.clone()));
        }
        if self.services.get("plant").is_none_or(Option::is_none) {
            failures.push(Failure::PlantDidNotRun);
            return failed(failures);
        }
        let before = failures.len();
        for n in ["plant", "controller", "logger"] {
            if no_logger && n == "logger" {
                continue;
            }
            match self.exit.get(n) {
                Some(e) if e.success => {}
                Some(e) => failures.push(Failure::Exited(n.into(), e.describe())),
                None => failures.push(Failure::Exited(n.into(), "not started".into())),
            }
        }
        // The shadows and the fallback are services of the run too.
        for (n, e) in &self.exit {
            if n.starts_with("controller-") && !e.success {
                failures.push(Failure::Exited(n.clone(), e.describe()));
            }
        }
        if failures.len() > before || self.write_error.is_some() {
            return failed(failures);
        }
        if let Some(v) = &self.via_zenoh
            && self.controller.bound
            && self.controller.bridged.is_none()
        {
            failures.push(Failure::BypassedBridge {
                pid: self.controller.pid,
                domain: v.domain.clone(),
            });
            return failed(failures);
        }
        let restarts = self.controller.restarts;
        if restarts > 0 {
            let relevitated = self.controller.relevitation_s.len() as u64;
            if relevitated >= restarts && self.stable.is_some() {
                return Judgement {
                    status: exit_status::RECOVERED,
                    failures,
                };
            }
            failures.push(Failure::NotRecovered {
                restarts,
                relevitated,
            });
        }
        let status = if self.stable != Some(true) {
            exit_status::NOT_STABLE
        } else if self.mcap_damaged.is_some() {
            exit_status::DAMAGED_RECORDING
        } else if self.interrupted || self.wall_limit_reached || self.deterministic == Some(false) {
            // STABLE for the part that ran, or not a function of the seed alone: a
            // verdict not fully checked.
            exit_status::RECOVERED
        } else {
            exit_status::CLEAN
        };
        Judgement { status, failures }
    }

    /// Prints the failures of [`RunReport::exit_status`] (with the last lines of a
    /// failed service's log in `dir`) and returns the status as a process exit code.
    pub fn print_exit_status(
        &self,
        dir: &Path,
        no_logger: bool,
        out: &mut dyn Write,
    ) -> Result<u8> {
        let j = self.exit_status(no_logger);
        for f in &j.failures {
            match f {
                Failure::Early(f) => writeln!(out, "FAILED: {f}")?,
                Failure::Unsaved(e) => writeln!(
                    out,
                    "FAILED: the run's results could not be saved ({e}); the summary above is all there is"
                )?,
                Failure::PlantDidNotRun => writeln!(
                    out,
                    "FAILED: the plant did not run; last lines of {}:\n{}",
                    dir.join("plant.log").display(),
                    crate::files::log_tail(&dir.join("plant.log"), 12)
                )?,
                Failure::Exited(n, how) => {
                    let log = dir.join(format!("{n}.log"));
                    writeln!(
                        out,
                        "FAILED: the {n} did not exit cleanly ({how}); last lines of {}:\n{}",
                        log.display(),
                        crate::files::log_tail(&log, 6)
                    )?;
                }
                Failure::BypassedBridge { pid, domain } => writeln!(
                    out,
                    "FAILED: --via-zenoh, but the plant bound the controller (pid {}) directly, not through the bridge: it ignores MAGLEV_IOX_DOMAIN={domain} (docs/controllers.md: create the iceoryx2 node with the prefix iox2_<domain>_)",
                    opt(*pid)
                )?,
                Failure::NotRecovered {
                    restarts,
                    relevitated,
                } => writeln!(
                    out,
                    "NOT RECOVERED: {restarts} controller restart(s), {relevitated} re-levitation(s)"
                )?,
            }
        }
        Ok(u8::try_from(j.status).unwrap_or(u8::MAX))
    }

    /// The excursions against their limits (`with_limits`), one phrase each.
    pub fn excursions_text(&self, with_limits: bool) -> String {
        let parts: Vec<String> = self
            .excursions
            .iter()
            .map(|e| {
                let v = e.max.map_or("null".to_string(), |v| format!("{v:.3e}"));
                if with_limits {
                    format!("{} {v} {} (limit {})", e.label, e.unit, e.limit)
                } else {
                    format!("{} {v} {}", e.label, e.unit)
                }
            })
            .collect();
        if parts.is_empty() {
            "no excursions recorded".into()
        } else {
            parts.join(", ")
        }
    }

    /// Lost samples: the total, or per stream when a count is unknown.
    pub fn lost_text(&self) -> String {
        if let Some(n) = self.lost_samples {
            return n.to_string();
        }
        let l = &self.lost_by_stream;
        let part = |s: &str, n: Option<u64>| match n {
            Some(n) => format!("{s} {n}"),
            None => format!("{s} unknown"),
        };
        format!(
            "{}, {}, {} ({})",
            part("sensor", l.sensor),
            part("command", l.command),
            part("truth", l.truth),
            self.source.losses
        )
    }

    /// The console summary of the run in `dir`.
    pub fn print_summary(&self, dir: &Path, out: &mut dyn Write) -> Result<()> {
        writeln!(
            out,
            "maglev run: {} mode, {} s simulated, namespace {}",
            self.mode,
            // rounded to the µs: ticks × period is not exact in binary
            (self.simulated_s.unwrap_or(0.0) * 1e6).round() / 1e6,
            self.namespace
        )?;
        self.print_services(dir, out)?;
        if let Some(p) = &self.placement {
            writeln!(out, "placement: {}", p.note)?;
        }
        self.print_verdict(out)?;
        self.print_miss_causes(out)?;
        self.print_why(out)?;
        self.print_controller(out)?;
        self.print_peers(out)?;
        if self.stable.is_some() {
            let k = &self.commands;
            writeln!(
                out,
                "commands: {} rejected (not from the bound controller), {} rejected as non-finite, {} clamped to the actuator limit",
                opt(k.rejected),
                opt(k.invalid),
                opt(k.clamped)
            )?;
        }
        if let Some(d) = &self.digest {
            writeln!(out, "digest {d}")?;
        }
        self.print_lockstep(out)?;
        writeln!(out, "files in {}", dir.display())?;
        Ok(())
    }

    fn print_services(&self, dir: &Path, out: &mut dyn Write) -> Result<()> {
        writeln!(
            out,
            "{:<11}{:>7}{:>5}{:>7}{:>5}{:>8}{:>9}{:>8}  jitter µs p50/p99/p99.9/max    exec µs p50/p99/max",
            "service", "pid", "core", "sched", "prio", "mlocked", "ticks", "misses"
        )?;
        for name in ["plant", "controller", "logger"] {
            let Some(Some(s)) = self.services.get(name) else {
                let log = dir.join(format!("{name}.log"));
                if log.is_file() {
                    writeln!(out, "{name:<11} (no report: see {})", log.display())?;
                } else {
                    writeln!(out, "{name:<11} (not run)")?;
                }
                continue;
            };
            service_row(name, s, out)?;
        }
        let cl = &self.closed_loop;
        for (label, l) in [
            (
                "round trip frame → command publish",
                cl.frame_to_command_publish_ns,
            ),
            ("hop back command → plant", cl.command_hop_ns),
            ("frame → plant applies", cl.sensor_to_command_ns),
        ] {
            if let Some(l) = l {
                writeln!(
                    out,
                    "{label:<36} µs: p50 {} p99 {} p99.9 {} max {}",
                    us(l.p50),
                    us(l.p99),
                    us(l.p999),
                    us(l.max)
                )?;
            }
        }
        Ok(())
    }

    /// The plant's misses by cause, when it missed any.
    fn print_miss_causes(&self, out: &mut dyn Write) -> Result<()> {
        if self.misses_by_cause.values().any(|n| *n > 0) {
            writeln!(
                out,
                "plant misses by cause: {}",
                crate::run_report::causes_text(&self.misses_by_cause)
            )?;
        }
        Ok(())
    }

    /// Lockstep: whether the trajectory is the seed's alone, and the waits.
    fn print_lockstep(&self, out: &mut dyn Write) -> Result<()> {
        if let Some(false) = self.deterministic {
            writeln!(out, "deterministic: NO: {}", self.nondeterminism.join("; "))?;
        }
        if let Some(w) = self.longest_wait_s.filter(|w| *w >= 1.0) {
            writeln!(
                out,
                "lockstep: the plant waited up to {w:.1} s for one answer (the trajectory is unchanged by it)"
            )?;
        }
        Ok(())
    }

    fn print_verdict(&self, out: &mut dyn Write) -> Result<()> {
        let ran = self
            .services
            .get("plant")
            .and_then(|p| p.as_ref())
            .and_then(|p| p.ticks);
        let of = format!("{} of {} ticks", opt(ran), self.ticks_requested);
        if self.wall_limit_reached {
            writeln!(
                out,
                "ENDED by the wall-clock limit (run.lockstep_wall_limit_ms) after {of}: the verdict below covers only the ticks done, none of them changed"
            )?;
        }
        if self.interrupted {
            writeln!(
                out,
                "INTERRUPTED by SIGINT/SIGTERM after {of}: the verdict below covers only the part that ran"
            )?;
        }
        match (self.stable, &self.incomplete) {
            (None, Some(why)) => writeln!(
                out,
                "rotor: NO VERDICT: {why}; up to then {}",
                self.excursions_text(false),
            )?,
            (None, None) => writeln!(out, "rotor: NOT SIMULATED (the plant did not run)")?,
            (Some(stable), _) => writeln!(
                out,
                "rotor: {} ({}); stale ticks {}, safe-state ticks {}; lost samples {}",
                if stable { "STABLE" } else { "NOT STABLE" },
                self.excursions_text(false),
                opt(self.stale_ticks),
                opt(self.safe_state_ticks),
                self.lost_text()
            )?,
        }
        if let Some(d) = &self.mcap_damaged {
            writeln!(
                out,
                "recording: run.mcap is DAMAGED ({d}): {}",
                if self.mcap_messages.is_empty() {
                    "nothing of it could be used; the figures above come from the services' statistics files"
                } else {
                    "damaged chunks skipped, the rest read; the lost samples include what they held"
                }
            )?;
        } else if self.mcap_truncated {
            writeln!(
                out,
                "recording: run.mcap is truncated (read up to its last complete chunk): the lost samples include what the damaged file lacks"
            )?;
        }
        if !self.foreign_samples.is_empty() {
            writeln!(out, "foreign samples: {}", self.foreign_text())?;
        }
        Ok(())
    }

    fn print_why(&self, out: &mut dyn Write) -> Result<()> {
        if let Some(t) = self.non_finite_at_tick {
            writeln!(
                out,
                "why: the plant state or a sensor reading became non-finite (NaN or infinite) at tick {t}; nothing after it is physics"
            )?;
        }
        if let Some(n) = self.touchdown.contacts.filter(|n| *n > 0) {
            writeln!(
                out,
                "why: the rotor touched the backup bearings {n} time(s){} (any contact is a limit violation)",
                self.touchdown
                    .on_bearings_s
                    .map_or(String::new(), |s| format!(", {s:.4} s on them in all"))
            )?;
        }
        let service = |n: &str| self.services.get(n).cloned().flatten();
        // A stall of the plant (SIGSTOP, a host stall) is not a death: say how long.
        if let Some(max) = service("plant")
            .and_then(|p| p.period_jitter_ns)
            .map(|j| j.max)
            .filter(|ns| *ns >= 10_000_000)
        {
            writeln!(
                out,
                "plant: its loop stalled for up to {:.1} ms (largest wake-up lateness; a stopped process or a host stall), then went on",
                max as f64 * 1e-6
            )?;
        }
        let ctl = service("controller").unwrap_or_default();
        if let Some(skipped) = ctl.overruns.filter(|n| *n > 0) {
            writeln!(
                out,
                "controller skipped {skipped} frames (it fell behind and answered the newest)"
            )?;
        }
        if self.stable == Some(false)
            && let Some(safe) = self.safe_state_ticks.filter(|n| *n > 1)
        {
            writeln!(
                out,
                "why: for {safe} ticks the plant had no valid command for {} ticks in a row and applied its safe state (zero currents); controller misses {}, frames skipped {} ({})",
                self.safe_state_after_ticks,
                opt(ctl.deadline_misses),
                opt(ctl.overruns),
                self.safe_state_cause(&ctl)
            )?;
        }
        Ok(())
    }

    fn print_controller(&self, out: &mut dyn Write) -> Result<()> {
        let c = &self.controller;
        if c.restarts > 0 {
            let times: Vec<String> = c
                .relevitation_s
                .iter()
                .map(|s| format!("{:.0} ms", s * 1e3))
                .collect();
            writeln!(
                out,
                "faults: the controller failed and was restarted {} time(s); bound {} time(s); re-levitated {} time(s) ({}; from its last command to 50 ms within 0.1 mm)",
                c.restarts,
                c.bindings,
                times.len(),
                if times.is_empty() {
                    "never".to_string()
                } else {
                    times.join(", ")
                }
            )?;
        }
        if c.refused_total > 0 {
            writeln!(out, "announcements refused: {}", c.refused_text())?;
        }
        if !c.bound {
            return Ok(());
        }
        writeln!(
            out,
            "controller: {}, runner {}, contract v{}; {}",
            c.pid_text(),
            c.runner.as_deref().unwrap_or("?"),
            opt(c.contract_version),
            match (c.lost_at_tick, c.restarts) {
                (Some(t), 0) => format!("LOST at tick {t} ({})", self.after_loss()),
                (Some(t), _) => format!("first lost at tick {t}; the last one bound is this one"),
                (None, _) => "connected to the end".to_string(),
            }
        )?;
        if let Some(why) = &c.failure {
            writeln!(out, "controller STOPPED on its own error: {why}")?;
        }
        if let Some(b) = &c.bridged {
            writeln!(out, "controller files (statistics, .hlog): {}", b.files)?;
            if !b.routes.is_empty() {
                let parts: Vec<String> = b.routes.iter().map(route_text).collect();
                writeln!(out, "bridge (plant side): {}", parts.join(", "))?;
            }
            if b.refused_connections > 0 {
                writeln!(
                    out,
                    "bridge (plant side): {} REFUSED at the TLS handshake (no certificate of the bridges' CA, or plain TCP); nothing of theirs crossed",
                    plural(b.refused_connections, "connection attempt")
                )?;
            }
            if b.denied_peers > 0 {
                writeln!(
                    out,
                    "bridge (plant side): {} with a certificate of the CA but not the expected name DENIED every message by access control",
                    plural(b.denied_peers, "peer session")
                )?;
            }
        }
        Ok(())
    }
}

impl RunReport {
    /// The recorded messages of processes that are not the run's own, per
    /// stream, with their pids: `events 3 (pid 123), stats 1 (pid 123); not used`.
    pub fn foreign_text(&self) -> String {
        let per: Vec<String> = self
            .foreign_samples
            .iter()
            .map(|(stream, n)| {
                let mut pids: Vec<String> = self
                    .foreign_publishers
                    .iter()
                    .filter(|p| &p.stream == stream)
                    .map(|p| p.pid.map_or("pid unknown".into(), |p| format!("pid {p}")))
                    .collect();
                pids.dedup();
                format!("{stream} {n} ({})", pids.join(", "))
            })
            .collect();
        format!(
            "{}; from processes that are not the run's own, not used in any figure",
            per.join(", ")
        )
    }
}

impl ControllerReport {
    /// `N (pid P: reason, …)`: the refused announcements.
    pub fn refused_text(&self) -> String {
        let parts: Vec<String> = self
            .refused
            .iter()
            .map(|r| format!("pid {}: {}", r.pid, r.reason))
            .collect();
        let more = self.refused_total.saturating_sub(self.refused.len() as u64);
        format!(
            "{} ({}{})",
            self.refused_total,
            parts.join(", "),
            if more > 0 {
                format!(", {more} more")
            } else {
                String::new()
            }
        )
    }

    /// `pid N`, or for a bridged controller `pid N on its host, through the bridge
    /// (pid M here)`.
    pub fn pid_text(&self) -> String {
        match &self.bridged {
            Some(b) => format!(
                "{} on its host, through the bridge (pid {} here)",
                b.host_pid
                    .map_or("the controller".to_string(), |p| format!("pid {p}")),
                b.bridge_pid
            ),
            None => format!("pid {}", opt(self.pid)),
        }
    }
}

/// One route of the plant-side bridge's counts (`bridge-plant.json`):
/// `route forwarded (dropped)`.
fn route_text(x: &maglev_runtime::stats::RouteReport) -> String {
    let dropped = x.counts.dropped();
    format!(
        "{} {}{}",
        x.route,
        x.counts.forwarded,
        if dropped > 0 {
            format!(" ({dropped} dropped)")
        } else {
            String::new()
        }
    )
}

impl RunReport {
    /// Why the plant held its safe state, from what it and the launcher saw, in
    /// order: the controller was lost (how it ended), it sent non-finite
    /// commands (rejected and held like missed ones), its answers reached the
    /// plant too late as a rule (a controller too far away, such as across a
    /// bridge); else a stall.
    fn safe_state_cause(&self, ctl: &ServiceReport) -> String {
        if let Some(t) = self.controller.lost_at_tick {
            let how = self
                .exit
                .get("controller")
                .map(|e| format!(", {}", e.describe()))
                .unwrap_or_default();
            return format!(
                "the controller ({}{how}) was lost at tick {t}: no command came after it",
                self.controller.pid_text()
            );
        }
        if let Some(n) = self.commands.invalid.filter(|n| *n > 0) {
            return format!(
                "the controller sent {n} commands with non-finite values, rejected and held like missed ones"
            );
        }
        let late = ctl.deadline_misses.unwrap_or(0);
        let answered = ctl.ticks.unwrap_or(0);
        let skipped = ctl.overruns.unwrap_or(0);
        if answered > 0 && (late + skipped) * 2 > answered + skipped {
            format!(
                "of {} frames the controller saw, it skipped {skipped} that came in a bunch and answered {late} a period or more after publication: its frames reach it too late for the plant's deadline",
                answered + skipped
            )
        } else {
            "no other cause was seen (the controller alive, its commands finite and mostly in time): a stall of ~10 ms or more on the controller's side drops the rotor; see the events in report.md".to_string()
        }
    }
}

fn service_row(name: &str, s: &ServiceReport, out: &mut dyn Write) -> Result<()> {
    let pct =
        |p: Option<Percentiles>, f: fn(&Percentiles) -> u64| p.map_or("-".into(), |p| us(f(&p)));
    writeln!(
        out,
        "{:<11}{:>7}{:>5}{:>7}{:>5}{:>8}{:>9}{:>8}  {:>6} {:>6} {:>7} {:>8}   {:>6} {:>6} {:>7}",
        name,
        opt(s.pid),
        s.core.map_or("-".into(), |c| c.to_string()),
        s.sched.as_deref().unwrap_or("?"),
        opt(s.priority),
        opt(s.mlocked),
        opt(s.ticks),
        opt(s.deadline_misses),
        pct(s.period_jitter_ns, |p| p.p50),
        pct(s.period_jitter_ns, |p| p.p99),
        pct(s.period_jitter_ns, |p| p.p999),
        pct(s.period_jitter_ns, |p| p.max),
        pct(s.exec_ns, |p| p.p50),
        pct(s.exec_ns, |p| p.p99),
        pct(s.exec_ns, |p| p.max),
    )?;
    for x in &s.rt_refused {
        writeln!(
            out,
            "  REFUSED: {}",
            x.detail.as_deref().unwrap_or(&x.request)
        )?;
    }
    Ok(())
}

/// ns as µs with one decimal.
fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1000.0)
}

/// A figure, or `?` when unknown.
fn opt<T: Display>(v: Option<T>) -> String {
    v.map_or("?".to_string(), |v| v.to_string())
}

/// `n thing` or `n things`.
fn plural(n: u64, thing: &str) -> String {
    if n == 1 {
        format!("1 {thing}")
    } else {
        format!("{n} {thing}s")
    }
}
