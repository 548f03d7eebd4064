//! `maglev evaluate`: any controller through a suite of scenarios, side by side
//! with others, in a scorecard.
//!
//! Each case is a run of a scenario (or of one of its variants) by one
//! controller: the plant of `maglev simulate` in this process, stepped in lockstep
//! with the controller, which is the built-in in process, the built-in as a
//! `maglev controller` process, or any program that speaks the contract
//! ([`crate::replay_process::ProcessController`], the plant's part of the
//! contract played by the harness). So every controller runs through the same
//! loop, and equal controllers give equal digests. The figures
//! ([`figures::FIGURES`]) come from the every-tick trajectory; the cases run in
//! parallel on `--jobs` workers; the results land in `scorecard.md`,
//! `scorecard.json` and `plots/`, and each case prints the command that runs it
//! again alone. A suite's sweeps ([`suite`]) report the pass rate and the worst
//! case of each figure per controller.

pub mod case;
pub mod figures;
pub mod plots;
pub mod ray;
pub mod scorecard;
pub mod suite;

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};

pub use case::{CaseRecord, CaseSetup, ControllerSpec, run_case};
pub use scorecard::Scorecard;
pub use suite::{Case, Suite};

/// `maglev evaluate …`
#[derive(Debug, Clone, clap::Args)]
pub struct EvaluateArgs {
    /// The controller under test: a shell command that speaks the contract (see
    /// docs/controllers.md), started afresh for each case with the case's
    /// configuration in MAGLEV_CONFIG. Default: the built-in controller, in
    /// this process.
    #[arg(long, value_name = "CMD")]
    pub controller_cmd: Option<String>,
    /// The built-in controller under test as a `maglev controller` process, as
    /// `maglev run` starts it (its digests equal the in-process built-in's).
    #[arg(long, conflicts_with = "controller_cmd")]
    pub process: bool,
    /// Evaluate this controller too, side by side: `builtin`, `builtin-process` or
    /// a command; repeatable.
    #[arg(long, value_name = "CONTROLLER")]
    pub against: Vec<String>,
    /// The suite: a built-in name (`cone`, deploy/suites/) or a suite file.
    #[arg(long, value_name = "NAME|FILE", default_value = "cone")]
    pub suite: String,
    /// Only this case (its id in the suite, as the scorecard shows it); repeatable.
    #[arg(long = "case", value_name = "ID")]
    pub cases: Vec<String>,
    /// Cases run at once. Default: half the cores, at least 1 (a case with a
    /// controller process keeps two threads busy: the plant and the controller).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// How long one answer of a controller process may take before it counts as
    /// hung and its case fails: seconds, or a number with a unit (500ms, 10s).
    #[arg(long, value_name = "DURATION", default_value = "10s", value_parser = maglev_runtime::config::parse_duration_s)]
    pub answer_timeout: f64,
    /// Output folder (default: runs/<unix-time>-evaluate).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print scorecard.json instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Run the cases as tasks on the Ray cluster whose head is at ADDRESS
    /// (HOST:PORT, as `ray start --head` prints), through the SDK's driver
    /// (`python -m maglev_sdk.ray_evaluate`, with MAGLEV_PYTHON or python3, which
    /// needs `ray`). Every worker needs the maglev binary, the suite and the
    /// controller at the same paths as here (a shared file system, or Ray's runtime
    /// environment). A task whose worker dies is retried once, then its case fails.
    #[arg(long, value_name = "ADDRESS")]
    pub ray: Option<String>,
    /// With --ray: pass this environment variable of this shell to every task
    /// (the controller's PYTHONPATH, say); repeatable.
    #[arg(long, value_name = "NAME", requires = "ray")]
    pub ray_env: Vec<String>,
    /// With --ray: the CPUs Ray reserves for each case (the plant and a
    /// controller process keep two busy).
    #[arg(long, value_name = "N", default_value_t = 2.0, requires = "ray")]
    pub ray_cpus_per_case: f64,
    /// With --ray: the longest a case may take on a worker, seconds or a number
    /// with a unit.
    #[arg(long, value_name = "DURATION", default_value = "10min", requires = "ray", value_parser = maglev_runtime::config::parse_duration_s)]
    pub ray_case_timeout: f64,
    /// Print the case records as one JSON array (with their traces) and write no
    /// scorecard: what a Ray task runs on its worker.
    #[arg(long, hide = true)]
    pub records_only: bool,
}

impl EvaluateArgs {
    /// The controllers, the one under test first.
    pub fn controllers(&self) -> Result<Vec<ControllerSpec>> {
        let first = match (&self.controller_cmd, self.process) {
            (Some(c), _) => ControllerSpec::Command(c.clone()),
            (None, true) => ControllerSpec::BuiltinProcess,
            (None, false) => ControllerSpec::Builtin,
        };
        let mut all = vec![first];
        for a in &self.against {
            if a.trim().is_empty() {
                bail!("--against \"\": give `builtin`, `builtin-process` or a command");
            }
            let c = ControllerSpec::parse(a);
            if all.contains(&c) {
                bail!(
                    "--against {}: that controller is already evaluated",
                    c.label()
                );
            }
            all.push(c);
        }
        Ok(all)
    }
}

/// Half the cores, at least 1.
pub fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| (n.get() / 2).max(1))
}

/// Runs `maglev evaluate`; returns its exit status (0 every case of the
/// controller under test passed, 1 one did not).
pub fn evaluate(a: &EvaluateArgs, out: &mut dyn std::io::Write) -> Result<u8> {
    let controllers = a.controllers()?;
    let suite = Suite::resolve(&a.suite)?.select(&a.cases)?;
    let jobs = match a.jobs {
        Some(0) => bail!("--jobs 0: at least one case must run at a time"),
        Some(n) => n,
        None => default_jobs(),
    };
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| crate::launcher::default_out_dir("evaluate"));
    maglev_runtime::files::dir(&dir)?;
    let work: Vec<(usize, usize)> = (0..suite.cases.len())
        .flat_map(|c| (0..controllers.len()).map(move |k| (c, k)))
        .collect();
    let jobs = jobs.min(work.len()).max(1);
    let start = Instant::now();
    let (records, runner, jobs) = match &a.ray {
        Some(address) => {
            let bar = progress(a, work.len());
            let mut failed = 0;
            let (r, cluster) =
                ray::run_on_ray(address, &suite, &controllers, &work, a, &mut |r| {
                    failed += usize::from(!r.passed());
                    bar.set_message(format!("{failed} failed"));
                    bar.inc(1);
                })?;
            bar.finish_and_clear();
            let slots = ((cluster.cpus / a.ray_cpus_per_case.max(1e-9)).floor() as usize).max(1);
            let runner = format!(
                "the Ray cluster at {address}: {} nodes, {} CPUs, {} CPUs per case",
                cluster.nodes, cluster.cpus, a.ray_cpus_per_case
            );
            (r, runner, slots.min(work.len()))
        }
        None => (
            run_all(&suite, &controllers, &work, jobs, a, &dir),
            "this machine".to_string(),
            jobs,
        ),
    };
    if a.records_only {
        writeln!(out, "{}", serde_json::to_string(&records)?)?;
        return Ok(0);
    }
    let card = Scorecard::new(
        (&suite.name, &suite.path.display().to_string()),
        controllers.iter().map(ControllerSpec::label).collect(),
        suite.cases.iter().map(|c| c.id.clone()).collect(),
        records,
        (jobs, runner),
        start.elapsed().as_secs_f64(),
        &suite.sweeps,
    );
    let plots = plots::write_plots(&dir, &card, &suite.cases)?;
    let mut md = card.markdown();
    if !plots.is_empty() {
        md += "\n## Plots\n\n";
        for p in &plots {
            let name = p.strip_prefix(&dir).unwrap_or(p).display().to_string();
            md += &format!("![{name}]({name})\n\n");
        }
    }
    maglev_runtime::files::write(&dir.join("scorecard.md"), md)?;
    maglev_runtime::files::write(
        &dir.join("scorecard.json"),
        serde_json::to_string_pretty(&card)?,
    )?;
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&card)?)?;
    } else {
        write!(out, "{}", card.summary(&dir.display().to_string()))?;
    }
    Ok(if card.passed() { 0 } else { 1 })
}

/// The progress bar (runs done, failures so far, ETA); hidden when quiet.
fn progress(a: &EvaluateArgs, n: usize) -> indicatif::ProgressBar {
    let bar = if a.quiet || a.json || a.records_only {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(n as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} runs, {msg}, {elapsed} elapsed, ETA {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message("0 failed");
    bar
}

/// Runs every (case, controller) of `work` on `jobs` threads, with a progress
/// bar (cases done, failures so far, ETA) unless quiet.
fn run_all(
    suite: &Suite,
    controllers: &[ControllerSpec],
    work: &[(usize, usize)],
    jobs: usize,
    a: &EvaluateArgs,
    dir: &std::path::Path,
) -> Vec<CaseRecord> {
    let bar = progress(a, work.len());
    let timeout = Duration::from_secs_f64(a.answer_timeout);
    let next = AtomicUsize::new(0);
    let (tx, rx) = std::sync::mpsc::channel::<CaseRecord>();
    let mut records = Vec::with_capacity(work.len());
    std::thread::scope(|s| {
        for _ in 0..jobs {
            let tx = tx.clone();
            let next = &next;
            s.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(c, k)) = work.get(i) else { break };
                    let case = &suite.cases[c];
                    let setup = CaseSetup {
                        suite_arg: &a.suite,
                        dir: case::case_dir(dir, k, case),
                        answer_timeout: timeout,
                    };
                    if tx.send(run_case(case, &controllers[k], &setup)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut failed = 0;
        for r in rx {
            failed += usize::from(!r.passed());
            bar.set_message(format!("{failed} failed"));
            bar.inc(1);
            records.push(r);
        }
    });
    bar.finish_and_clear();
    records
}
