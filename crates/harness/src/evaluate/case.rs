//! One case run by one controller: the in-process plant of `maglev simulate`
//! stepped in lockstep with the controller (the built-in in this process, or any
//! program through [`ProcessController`]), its figures, its digest and its cost.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use maglev_controller::mb::MbVelocityFeedback;
use maglev_controller::{Controller, PidController};
use maglev_sim::closed_loop::{RunOutcome, run_closed_loop_with};
use maglev_sim::scenario::mb::{MbAnalysis, MbOutcome};
use maglev_types::{Cone, Machine, MbMotorMachine};
use serde::{Deserialize, Serialize};

use super::figures::{figures, mb_figures};
use super::suite::{Case, CaseKind};
use crate::replay_process::{Harness, ProcessController};

/// Who is evaluated.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ControllerSpec {
    /// The machine's built-in controller, in this process.
    Builtin,
    /// The built-in controller as a `maglev controller` process (what `maglev
    /// run` starts): equal to [`ControllerSpec::Builtin`] bit for bit.
    BuiltinProcess,
    /// Any program that speaks the contract, as a shell command.
    Command(String),
}

impl ControllerSpec {
    /// `builtin`, `builtin-process`, or a command.
    pub fn parse(text: &str) -> Self {
        match text.trim() {
            "builtin" => ControllerSpec::Builtin,
            "builtin-process" => ControllerSpec::BuiltinProcess,
            c => ControllerSpec::Command(c.to_string()),
        }
    }

    /// How the scorecard names it.
    pub fn label(&self) -> String {
        match self {
            ControllerSpec::Builtin => "builtin".into(),
            ControllerSpec::BuiltinProcess => "builtin-process".into(),
            ControllerSpec::Command(c) => c.clone(),
        }
    }

    /// The options of `maglev evaluate` that select it.
    pub fn option(&self) -> String {
        match self {
            ControllerSpec::Builtin => String::new(),
            ControllerSpec::BuiltinProcess => " --process".into(),
            ControllerSpec::Command(c) => format!(" --controller-cmd {}", shell_quote(c)),
        }
    }
}

/// `text` quoted for a POSIX shell.
pub fn shell_quote(text: &str) -> String {
    if !text.is_empty()
        && text
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@".contains(c))
    {
        return text.to_string();
    }
    format!("'{}'", text.replace('\'', r"'\''"))
}

/// A case's record: what one controller did in one case (`scorecard.json`
/// `records[]`, and what `maglev evaluate --case-record` prints for one case).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseRecord {
    /// The case's id in the suite.
    pub case: String,
    /// The controller (`builtin`, `builtin-process` or the command).
    pub controller: String,
    /// The scenario.
    pub scenario: String,
    /// The scenario's variant, if it has several.
    pub variant: Option<String>,
    /// The seed.
    pub seed: u64,
    /// Control ticks asked.
    pub ticks: u64,
    /// SHA-256 of the run's truth at every tick, hex: equal for equal controllers
    /// (`null` when the case did not run).
    pub digest: Option<String>,
    /// The rotor stayed within the plant's limits (`[plant]` radial, tilt, axial),
    /// always finite, never on the touchdown bearings (`null`: did not run).
    pub within_limits: Option<bool>,
    /// The figures (SI units, named in the key; `null`: not reached).
    pub figures: BTreeMap<String, Option<f64>>,
    /// Wall time of the case, controller start-up included, s.
    pub wall_s: f64,
    /// CPU time of the case: the plant's thread and the controller process's
    /// tree, s.
    pub cpu_s: f64,
    /// Why the case failed to run to its end (the controller exited or hung, it
    /// could not start); `null` when it ran.
    pub error: Option<String>,
    /// The command line that runs this case again, alone.
    pub replay: String,
    /// The sweep the case belongs to, if any.
    #[serde(default)]
    pub sweep: Option<String>,
    /// The swept values of the case (`seed`, `plant.…`).
    #[serde(default)]
    pub params: BTreeMap<String, f64>,
    /// The pose over the run, at most [`TRACE_POINTS`] points, for the plots
    /// (cases outside sweeps; not written to scorecard.json).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace: Option<Trace>,
}

/// The most points of a case's [`Trace`].
pub const TRACE_POINTS: usize = 1000;

/// A case's response, decimated for the plots: series against one x axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// The x axis, with its unit (`time [s]`, `speed [rpm]`).
    pub x_label: String,
    /// Its values.
    pub x: Vec<f64>,
    /// Each series: its label with unit, and a value per x.
    pub series: Vec<(String, Vec<f64>)>,
}

/// The labels of the cone's pose series `[x, y, z, θx, θy]` in a [`Trace`].
pub const POSE_LABELS: [&str; 5] = ["x [m]", "y [m]", "z [m]", "θx [rad]", "θy [rad]"];

impl Trace {
    fn of(r: &RunOutcome) -> Self {
        let every = r.pose.len().div_ceil(TRACE_POINTS).max(1);
        let kept: Vec<(usize, &[f64; 5])> = r.pose.iter().enumerate().step_by(every).collect();
        Trace {
            x_label: "time [s]".into(),
            x: kept
                .iter()
                .map(|(k, _)| (k + 1) as f64 * r.period_s)
                .collect(),
            series: POSE_LABELS
                .iter()
                .enumerate()
                .map(|(i, l)| (l.to_string(), kept.iter().map(|(_, p)| p[i]).collect()))
                .collect(),
        }
    }

    fn of_mb(o: &MbOutcome, analysis: MbAnalysis) -> Self {
        let every = o.trace.len().div_ceil(TRACE_POINTS).max(1);
        let (x, y) = o.trace.iter().step_by(every).copied().unzip();
        let (x_label, y_label) = match analysis {
            MbAnalysis::Impulse { .. } => ("time [s]", "rotor axis x at the upper bearing [m]"),
            MbAnalysis::Runup => ("speed [rpm]", "run-out [m]"),
        };
        Trace {
            x_label: x_label.into(),
            x,
            series: vec![(y_label.into(), y)],
        }
    }
}

impl CaseRecord {
    /// The record of `case` by `who` before it ran (no figures, no digest), with
    /// the command line that runs it alone from the suite `suite_arg`.
    pub fn new(case: &Case, who: &ControllerSpec, suite_arg: &str) -> Self {
        CaseRecord {
            case: case.id.clone(),
            controller: who.label(),
            scenario: case.scenario_name.clone(),
            variant: case.variant.clone(),
            seed: case.seed,
            ticks: case.ticks(),
            digest: None,
            within_limits: None,
            figures: BTreeMap::new(),
            wall_s: 0.0,
            cpu_s: 0.0,
            error: None,
            replay: format!(
                "maglev evaluate --suite {} --case {}{}",
                shell_quote(suite_arg),
                shell_quote(&case.id),
                who.option()
            ),
            sweep: case.sweep.clone(),
            params: case.params.clone(),
            trace: None,
        }
    }

    /// Passed: ran to its end within the limits.
    pub fn passed(&self) -> bool {
        self.error.is_none() && self.within_limits == Some(true)
    }
}

/// Where a case of a controller keeps its files: `out/cases/<controller #>/<case id>`.
pub fn case_dir(out: &Path, controller_index: usize, case: &Case) -> PathBuf {
    out.join("cases")
        .join(format!("c{controller_index}"))
        .join(case.id.replace('/', "-"))
}

/// What a case run needs besides the case.
#[derive(Debug, Clone)]
pub struct CaseSetup<'a> {
    /// The suite as given on the command line (for the replay line).
    pub suite_arg: &'a str,
    /// The case's folder.
    pub dir: PathBuf,
    /// How long one answer may take before the controller counts as hung.
    pub answer_timeout: Duration,
}

/// Runs `case` with `who`; a failure is a record with its `error`, never an
/// `Err` (the rest of the suite goes on).
pub fn run_case(case: &Case, who: &ControllerSpec, setup: &CaseSetup<'_>) -> CaseRecord {
    let start = Instant::now();
    let cpu0 = maglev_runtime::clock::thread_cpu_ns();
    let mut record = CaseRecord::new(case, who, setup.suite_arg);
    match run_any(case, who, setup) {
        Ok((ran, child_cpu_s)) => {
            record.cpu_s = child_cpu_s;
            let (digest, within, trace) = match ran {
                Ran::Cone(o) => {
                    record.figures = figures(case, &o);
                    (o.digest.clone(), o.within_limits, Trace::of(&o))
                }
                Ran::Mb(o, analysis) => {
                    record.figures = mb_figures(&o.metrics);
                    (
                        o.metrics.digest.clone(),
                        o.metrics.within_limits,
                        Trace::of_mb(&o, analysis),
                    )
                }
            };
            record.digest = Some(digest);
            record.within_limits = Some(within);
            if case.sweep.is_none() {
                record.trace = Some(trace);
            }
        }
        Err(e) => record.error = Some(format!("{e:#}")),
    }
    let cpu1 = maglev_runtime::clock::thread_cpu_ns();
    record.cpu_s += cpu1.saturating_sub(cpu0) as f64 * 1e-9;
    record.wall_s = start.elapsed().as_secs_f64();
    record
}

/// What a case's run gave, by machine.
enum Ran {
    Cone(RunOutcome),
    Mb(MbOutcome, MbAnalysis),
}

/// Runs the case's loop with `who`; also the CPU time of its controller process.
fn run_any(case: &Case, who: &ControllerSpec, setup: &CaseSetup<'_>) -> Result<(Ran, f64)> {
    let ticks = case.ticks();
    match &case.kind {
        CaseKind::Cone { run, .. } => {
            let builtin = || -> Result<Box<dyn Controller<Cone>>> {
                Ok(Box::new(
                    PidController::new(&run.controller).context("the built-in controller")?,
                ))
            };
            let go = |c: &mut dyn Controller<Cone>| -> Result<RunOutcome> {
                Ok(run_closed_loop_with(
                    &case.id, &run.plant, c, case.seed, ticks, 0,
                )?)
            };
            let (o, cpu) = with_controller(case, who, setup, builtin, go)?;
            Ok((Ran::Cone(o), cpu))
        }
        CaseKind::Mb { scenario } => {
            let builtin = || -> Result<Box<dyn Controller<MbMotorMachine>>> {
                Ok(Box::new(
                    MbVelocityFeedback::new(&scenario.controller)
                        .context("the built-in controller")?,
                ))
            };
            let go = |c: &mut dyn Controller<MbMotorMachine>| {
                maglev_sim::scenario::mb::run_with(scenario, case.seed, Some(case.duration_s), c)
            };
            let (o, cpu) = with_controller(case, who, setup, builtin, go)?;
            Ok((Ran::Mb(o, scenario.analysis), cpu))
        }
    }
}

/// Runs `go` with the case's controller: the built-in from `builtin` in this
/// process, or a process started with the case's configuration and driven
/// through [`ProcessController`]; also the process's CPU time.
fn with_controller<M: Machine, T>(
    case: &Case,
    who: &ControllerSpec,
    setup: &CaseSetup<'_>,
    builtin: impl FnOnce() -> Result<Box<dyn Controller<M>>>,
    go: impl FnOnce(&mut dyn Controller<M>) -> Result<T>,
) -> Result<(T, f64)> {
    let program = match who {
        ControllerSpec::Builtin => {
            let mut c = builtin()?;
            return Ok((go(c.as_mut())?, 0.0));
        }
        ControllerSpec::BuiltinProcess => None,
        ControllerSpec::Command(c) => Some(c.as_str()),
    };
    // The case as a run file, for whoever looks into the folder.
    maglev_runtime::files::dir(&setup.dir)?;
    maglev_runtime::files::write(&setup.dir.join("case.toml"), &case.text)?;
    let h = Harness::<M>::with_config(
        case.resolved.clone(),
        setup.dir.clone(),
        program,
        Some(setup.answer_timeout),
    )?;
    let mut c = ProcessController::start(h).context("starting the controller")?;
    let r = go(&mut c);
    let cpu = c.cpu_s();
    c.stop();
    let r = r?;
    if let Some((tick, why)) = c.failed.take() {
        bail!("at tick {tick} of {}: {why}", case.ticks());
    }
    Ok((r, cpu))
}
