//! One case run by one controller: the in-process plant of `maglev simulate`
//! stepped in lockstep with the controller (the built-in in this process, or any
//! program through [`ProcessController`]), its figures, its digest and its cost.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use maglev_controller::PidController;
use maglev_sim::closed_loop::{RunOutcome, run_closed_loop_with};
use maglev_types::Cone;
use serde::{Deserialize, Serialize};

use super::figures::figures;
use super::suite::Case;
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
}

impl CaseRecord {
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
    let mut record = CaseRecord {
        case: case.id.clone(),
        controller: who.label(),
        scenario: case.scenario.name.clone(),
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
            shell_quote(setup.suite_arg),
            shell_quote(&case.id),
            who.option()
        ),
    };
    let ran = match who {
        ControllerSpec::Builtin => run_builtin(case).map(|r| (r, 0.0)),
        ControllerSpec::BuiltinProcess => run_process(case, None, setup),
        ControllerSpec::Command(c) => run_process(case, Some(c), setup),
    };
    match ran {
        Ok((outcome, child_cpu_s)) => {
            record.figures = figures(case, &outcome);
            record.digest = Some(outcome.digest);
            record.within_limits = Some(outcome.within_limits);
            record.cpu_s = child_cpu_s;
        }
        Err(e) => record.error = Some(format!("{e:#}")),
    }
    let cpu1 = maglev_runtime::clock::thread_cpu_ns();
    record.cpu_s += cpu1.saturating_sub(cpu0) as f64 * 1e-9;
    record.wall_s = start.elapsed().as_secs_f64();
    record
}

fn run_builtin(case: &Case) -> Result<RunOutcome> {
    let mut c = PidController::new(&case.run.controller).context("the built-in controller")?;
    Ok(run_closed_loop_with(
        &case.id,
        &case.run.plant,
        &mut c,
        case.seed,
        case.ticks(),
        0,
    )?)
}

/// The run configuration a controller process of `case` reads (`MAGLEV_CONFIG`):
/// the scenario's run, in lockstep, with the case's seed and duration.
fn case_config(case: &Case, dir: &Path) -> Result<maglev_sim::run::ResolvedRun> {
    let mut t = toml::Table::new();
    t.insert("scenario".into(), case.scenario_ref.clone().into());
    if let Some(v) = &case.variant {
        t.insert("variant".into(), v.clone().into());
    }
    t.insert("duration_s".into(), case.duration_s.into());
    let mut run = toml::Table::new();
    run.insert("mode".into(), "lockstep".into());
    run.insert(
        "seed".into(),
        i64::try_from(case.seed)
            .context("a seed above 2⁶³ cannot be written to TOML")?
            .into(),
    );
    t.insert("run".into(), run.into());
    maglev_runtime::files::dir(dir)?;
    let file = dir.join("case.toml");
    maglev_runtime::files::write(&file, toml::to_string_pretty(&t)?)?;
    maglev_sim::run::resolve(&maglev_sim::run::ConfigRequest {
        file: Some(file),
        ..Default::default()
    })
}

fn run_process(
    case: &Case,
    program: Option<&str>,
    setup: &CaseSetup<'_>,
) -> Result<(RunOutcome, f64)> {
    let cfg = case_config(case, &setup.dir)?;
    let h =
        Harness::<Cone>::with_config(cfg, setup.dir.clone(), program, Some(setup.answer_timeout))?;
    let mut c = ProcessController::start(h).context("starting the controller")?;
    let r = run_closed_loop_with(
        &case.id,
        &case.run.plant,
        &mut c,
        case.seed,
        case.ticks(),
        0,
    );
    let cpu = c.cpu_s();
    c.stop();
    let r = r?;
    if let Some((tick, why)) = c.failed.take() {
        anyhow::bail!("at tick {tick} of {}: {why}", case.ticks());
    }
    Ok((r, cpu))
}
