//! `maglev evaluate --ray ADDRESS`: the cases as Ray tasks, through the SDK's
//! driver (`python -m maglev_sdk.ray_evaluate`), each running `maglev evaluate
//! --case ID --records-only` on a worker. Ray schedules and retries; this module
//! writes the task list, reads back one record per case and turns a task Ray
//! could not run into a failed record.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

use super::case::{CaseRecord, ControllerSpec};
use super::{EvaluateArgs, Suite};

/// The marker of the driver's lines on its standard output.
const RECORD_PREFIX: &str = "maglev-record ";

/// The SDK's folder in this repository, if found (put on `PYTHONPATH`, so the
/// driver runs without installing the SDK).
fn sdk_dir() -> Option<PathBuf> {
    let scenarios = maglev_sim::scenario::scenario_dir();
    let root = scenarios.parent()?.parent()?;
    let dir = root.join("sdk").join("python");
    dir.join("maglev_sdk").is_dir().then_some(dir)
}

/// `maglev evaluate` options that make a worker's `maglev` run the case with
/// `who`.
fn controller_args(who: &ControllerSpec) -> Vec<String> {
    match who {
        ControllerSpec::Builtin => Vec::new(),
        ControllerSpec::BuiltinProcess => vec!["--process".into()],
        ControllerSpec::Command(c) => vec!["--controller-cmd".into(), c.clone()],
    }
}

fn absolute(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

/// The header and the task lines the driver reads.
fn task_lines(
    address: &str,
    suite: &Suite,
    controllers: &[ControllerSpec],
    work: &[(usize, usize)],
    a: &EvaluateArgs,
) -> Result<String> {
    let mut env = serde_json::Map::new();
    env.insert(
        "MAGLEV_SCENARIOS".into(),
        absolute(&maglev_sim::scenario::scenario_dir())
            .display()
            .to_string()
            .into(),
    );
    for name in a
        .ray_env
        .iter()
        .map(String::as_str)
        .chain(["MAGLEV_RAY_TEST_DIE"])
    {
        if let Ok(v) = std::env::var(name) {
            env.insert(name.into(), v.into());
        }
    }
    let head = json!({
        "address": address,
        "maglev": crate::procs::maglev_exe()?.display().to_string(),
        "env": env,
        "cpus_per_case": a.ray_cpus_per_case,
        "timeout_s": a.ray_case_timeout,
    });
    let suite_path = absolute(&suite.path).display().to_string();
    let mut text = format!("{head}\n");
    for (i, &(c, k)) in work.iter().enumerate() {
        let mut args = vec![
            "--suite".to_string(),
            suite_path.clone(),
            "--case".into(),
            suite.cases[c].id.clone(),
            "--answer-timeout".into(),
            format!("{}", a.answer_timeout),
        ];
        args.extend(controller_args(&controllers[k]));
        text += &format!("{}\n", json!({ "index": i, "args": args }));
    }
    Ok(text)
}

/// A record of a case the cluster could not run.
fn failed(suite: &Suite, who: &ControllerSpec, c: usize, why: String) -> CaseRecord {
    let mut r = CaseRecord::new(&suite.cases[c], who, &suite.path.display().to_string());
    r.error = Some(why);
    r
}

/// The cluster as the driver saw it when it joined.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Cluster {
    /// Live nodes.
    pub nodes: u64,
    /// CPUs over all nodes.
    pub cpus: f64,
}

/// Runs `work` on the Ray cluster at `address`; `tick` is called once per case
/// done.
pub fn run_on_ray(
    address: &str,
    suite: &Suite,
    controllers: &[ControllerSpec],
    work: &[(usize, usize)],
    a: &EvaluateArgs,
    tick: &mut dyn FnMut(&CaseRecord),
) -> Result<(Vec<CaseRecord>, Cluster)> {
    let mut cluster = Cluster::default();
    let python = std::env::var("MAGLEV_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut cmd = Command::new(&python);
    cmd.args(["-m", "maglev_sdk.ray_evaluate"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if let Some(dir) = sdk_dir() {
        let old = std::env::var("PYTHONPATH").unwrap_or_default();
        let joined = if old.is_empty() {
            dir.display().to_string()
        } else {
            format!("{}:{old}", dir.display())
        };
        cmd.env("PYTHONPATH", joined);
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting the Ray driver with {python} (MAGLEV_PYTHON)"))?;
    let lines = task_lines(address, suite, controllers, work, a)?;
    if let Some(mut stdin) = child.stdin.take() {
        stdin
            .write_all(lines.as_bytes())
            .context("writing the cases to the Ray driver")?;
    }
    // The driver's messages: progress lines are dropped, the rest kept for errors.
    let stderr = child.stderr.take();
    let said = std::thread::spawn(move || {
        let mut kept = Vec::new();
        if let Some(e) = stderr {
            for line in BufReader::new(e).lines().map_while(Result::ok) {
                if !line.starts_with("done ") {
                    kept.push(line);
                }
            }
        }
        kept
    });
    let mut records: Vec<Option<CaseRecord>> = vec![None; work.len()];
    if let Some(out) = child.stdout.take() {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            // Only the driver's marked lines are records (it sends Ray's own
            // messages to standard error; a marker after other text still counts).
            let Some(json) = line
                .find(RECORD_PREFIX)
                .map(|at| &line[at + RECORD_PREFIX.len()..])
            else {
                tracing::debug!("ray: {line}");
                continue;
            };
            let v: Value = serde_json::from_str(json)
                .with_context(|| format!("the Ray driver printed `{json}`"))?;
            if let Some(c) = v.get("cluster") {
                cluster = Cluster {
                    nodes: c["nodes"].as_u64().unwrap_or(0),
                    cpus: c["cpus"].as_f64().unwrap_or(0.0),
                };
                continue;
            }
            let Some(i) = v["index"]
                .as_u64()
                .map(|i| i as usize)
                .filter(|i| *i < work.len())
            else {
                bail!("the Ray driver printed a record without a valid index: {line}");
            };
            let (c, k) = work[i];
            let r = if v.get("case").is_some() {
                serde_json::from_value::<CaseRecord>(v.clone())
                    .with_context(|| format!("the record of case {} from Ray", suite.cases[c].id))?
            } else {
                let why = v["error"].as_str().unwrap_or("no record").to_string();
                failed(
                    suite,
                    &controllers[k],
                    c,
                    format!("on the Ray cluster: {why}"),
                )
            };
            tick(&r);
            records[i] = Some(r);
        }
    }
    let status = child.wait().context("waiting for the Ray driver")?;
    let said = said.join().unwrap_or_default();
    if !status.success() {
        bail!(
            "the Ray driver failed ({status}): {}",
            said.last().map_or("no message", String::as_str)
        );
    }
    let records = records
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            let (c, k) = work[i];
            r.unwrap_or_else(|| {
                failed(
                    suite,
                    &controllers[k],
                    c,
                    "the Ray driver returned nothing for it".into(),
                )
            })
        })
        .collect();
    Ok((records, cluster))
}
