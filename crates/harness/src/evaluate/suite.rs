//! A suite: a TOML file of cases, each a run of a scenario (or of one of its
//! variants) with a seed and a duration, and of sweeps, each many cases of one
//! scenario over a grid or random draws of seeds and `[plant]` values. The
//! default suite is `deploy/suites/cone.toml`.
//!
//! Every case is resolved as a run file (`scenario`, `variant`, `duration_s`,
//! `[run]` lockstep with the seed, `[plant]` with the swept values) by
//! [`maglev_sim::run::resolve_text`], with the checks of `maglev run`: the
//! in-process plant and a controller process read the same configuration.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use maglev_controller::ControllerConfig;
use maglev_plant::PlantConfig;
use maglev_runtime::config::{Seconds, check_duration_s};
use maglev_sim::run::ResolvedRun;
use maglev_sim::scenario::mb::MbScenario;
use maglev_sim::scenario::{RunSpec, Scenario};
use maglev_types::MachineKind;
use rand::{Rng, SeedableRng};
use serde::Deserialize;
use toml::{Table, Value};

/// The most cases a suite may make (sweeps included).
pub const MAX_CASES: usize = 100_000;

/// A suite file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSuite {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    case: Vec<RawCase>,
    #[serde(default)]
    sweep: Vec<RawSweep>,
}

/// A `[[sweep]]`: the cases of one scenario over `vary`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSweep {
    /// Prefix of the case ids (`name/0001`, …).
    name: String,
    scenario: String,
    #[serde(default)]
    variant: Option<String>,
    #[serde(default)]
    seed: Option<u64>,
    #[serde(default)]
    duration_s: Option<Seconds>,
    /// 0: every combination of the values (the grid); N: N random draws.
    #[serde(default)]
    draws: usize,
    /// Seed of the random draws.
    #[serde(default = "one")]
    draw_seed: u64,
    /// What varies: `seed` or a `plant.` key (quoted, `"plant.a.b" = …`, or as
    /// dotted keys), each a list of values or a range `{ min, max, steps }`
    /// (`steps` values from min to max on the grid; drawn uniformly in [min,
    /// max]).
    #[serde(default)]
    vary: Table,
}

fn one() -> u64 {
    1
}

/// The values of one swept key.
#[derive(Debug, Clone)]
enum Vary {
    /// These values.
    List(Vec<Value>),
    /// A range.
    Range {
        min: f64,
        max: f64,
        steps: Option<usize>,
    },
}

/// A range of `vary`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRange {
    min: f64,
    max: f64,
    #[serde(default)]
    steps: Option<usize>,
}

/// `vary` flattened to its swept keys (`plant.a.b`), each a list or a range.
fn flatten_vary(prefix: &str, t: &Table, out: &mut Vec<(String, Vary)>) -> Result<()> {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            Value::Array(a) => out.push((key, Vary::List(a.clone()))),
            Value::Table(r) if r.contains_key("min") || r.contains_key("max") => {
                let RawRange { min, max, steps } = Value::Table(r.clone())
                    .try_into()
                    .with_context(|| format!("`vary.{key}`: a range is {{ min, max, steps }}"))?;
                out.push((key, Vary::Range { min, max, steps }));
            }
            Value::Table(inner) => flatten_vary(&key, inner, out)?,
            other => bail!(
                "`vary.{key}` = {other}: a list of values ([1, 2]) or a range ({{ min = 1.0, max = 2.0, steps = 3 }})"
            ),
        }
    }
    Ok(())
}

/// A `[[case]]` of a suite file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCase {
    scenario: String,
    #[serde(default)]
    variant: Option<String>,
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    seed: Option<u64>,
    #[serde(default)]
    duration_s: Option<Seconds>,
}

/// What a case runs, by machine: the scenario, with the case's configuration.
#[derive(Debug, Clone)]
pub enum CaseKind {
    /// A scenario of the cone machine and the run of it the case is.
    Cone {
        /// The scenario.
        scenario: Box<Scenario>,
        /// The run (variant), with the case's plant and controller configuration.
        run: Box<RunSpec>,
    },
    /// A scenario of the MB motor, with the case's plant and controller
    /// configuration.
    Mb {
        /// The scenario.
        scenario: Box<MbScenario>,
    },
}

/// One case, resolved: the scenario's run with everything the plant and the
/// built-in controller need.
#[derive(Debug, Clone)]
pub struct Case {
    /// Its id in the suite: `scenario` or `scenario/variant`, or the case's `name`.
    pub id: String,
    /// The scenario as the suite names it (a built-in name or a path).
    pub scenario_ref: String,
    /// The scenario's name.
    pub scenario_name: String,
    /// The scenario and run, by machine.
    pub kind: CaseKind,
    /// The variant's name, when the scenario has several runs.
    pub variant: Option<String>,
    /// The seed of every random source.
    pub seed: u64,
    /// Simulated length, s.
    pub duration_s: f64,
    /// The sweep it belongs to, if any.
    pub sweep: Option<String>,
    /// The swept values of this case (`seed`, `plant.…`), numbers.
    pub params: BTreeMap<String, f64>,
    /// The case as a run file (what a controller process reads, resolved).
    pub text: String,
    /// The resolved run configuration.
    pub resolved: ResolvedRun,
}

impl Case {
    /// Control ticks of the case.
    pub fn ticks(&self) -> u64 {
        let rate = match &self.kind {
            CaseKind::Cone { run, .. } => run.plant.control_rate_hz,
            CaseKind::Mb { scenario } => scenario.plant.control_rate_hz,
        };
        (self.duration_s * rate).round() as u64
    }
}

/// A loaded suite.
#[derive(Debug, Clone)]
pub struct Suite {
    /// Its name.
    pub name: String,
    /// One line on it.
    pub description: String,
    /// Where it was read from.
    pub path: PathBuf,
    /// The cases, in file order: the `[[case]]`s, then each sweep's.
    pub cases: Vec<Case>,
    /// The sweeps' names and swept keys, in file order.
    pub sweeps: Vec<(String, Vec<String>)>,
}

/// The folder of the built-in suites: `deploy/suites` beside the scenarios'.
pub fn suite_dir() -> PathBuf {
    let scenarios = maglev_sim::scenario::scenario_dir();
    scenarios
        .parent()
        .map(|d| d.join("suites"))
        .unwrap_or_else(|| PathBuf::from("deploy/suites"))
}

/// The file of a built-in suite by name, or any suite file by path.
pub fn suite_path(name_or_path: &str) -> Result<PathBuf> {
    let p = Path::new(name_or_path);
    if p.extension().is_some_and(|e| e == "toml") || p.components().count() > 1 {
        return Ok(p.to_path_buf());
    }
    let path = suite_dir().join(format!("{name_or_path}.toml"));
    if path.is_file() {
        return Ok(path);
    }
    let mut known: Vec<String> = std::fs::read_dir(suite_dir())
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            (p.extension()? == "toml").then(|| p.file_stem()?.to_str().map(String::from))?
        })
        .collect();
    known.sort();
    bail!(
        "unknown suite `{name_or_path}`; built-in suites: {} (or give a path to a suite file)",
        if known.is_empty() {
            "none found".to_string()
        } else {
            known.join(", ")
        }
    )
}

impl Suite {
    /// Loads a built-in suite by name or a suite file by path.
    pub fn resolve(name_or_path: &str) -> Result<Self> {
        let path = suite_path(name_or_path)?;
        let text = maglev_runtime::validate::read_config(&path)
            .with_context(|| format!("reading suite {}", path.display()))?;
        Self::parse(&text, &path)
    }

    /// Parses suite text (`path` for messages and relative scenario paths).
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let raw: RawSuite =
            toml::from_str(text).with_context(|| format!("invalid suite {}", path.display()))?;
        if raw.case.is_empty() && raw.sweep.is_empty() {
            bail!(
                "suite {} has no cases: add at least one [[case]] with a `scenario`, or a [[sweep]]",
                path.display()
            );
        }
        let mut cases: Vec<Case> = Vec::with_capacity(raw.case.len());
        for (i, c) in raw.case.iter().enumerate() {
            let case = resolve_case(c, path, None, BTreeMap::new()).with_context(|| {
                format!("suite {}, case {} ({})", path.display(), i + 1, c.scenario)
            })?;
            push_case(&mut cases, case, path)?;
        }
        let mut sweeps = Vec::new();
        for sw in &raw.sweep {
            let (made, keys) = sweep_cases(sw, path)
                .with_context(|| format!("suite {}, sweep {}", path.display(), sw.name))?;
            for case in made {
                push_case(&mut cases, case, path)?;
            }
            sweeps.push((sw.name.clone(), keys));
        }
        Ok(Suite {
            name: raw.name,
            description: raw.description,
            path: path.to_path_buf(),
            cases,
            sweeps,
        })
    }

    /// Only the cases named in `ids` (a case's id, or a sweep's name for all its
    /// cases; every case when empty); an unknown id is an error naming the
    /// suite's ids.
    pub fn select(mut self, ids: &[String]) -> Result<Self> {
        if ids.is_empty() {
            return Ok(self);
        }
        let chosen = |c: &Case, id: &String| &c.id == id || c.sweep.as_ref() == Some(id);
        for id in ids {
            if !self.cases.iter().any(|c| chosen(c, id)) {
                let mut known: Vec<&str> = self
                    .cases
                    .iter()
                    .filter(|c| c.sweep.is_none())
                    .map(|c| c.id.as_str())
                    .collect();
                known.extend(self.sweeps.iter().map(|(n, _)| n.as_str()));
                bail!(
                    "suite {} has no case `{id}`; its cases: {} (a sweep's case: NAME/0001, …)",
                    self.name,
                    known.join(", ")
                );
            }
        }
        self.cases.retain(|c| ids.iter().any(|id| chosen(c, id)));
        Ok(self)
    }
}

fn push_case(cases: &mut Vec<Case>, case: Case, path: &Path) -> Result<()> {
    if cases.iter().any(|k| k.id == case.id) {
        bail!(
            "suite {}: two cases named `{}`: give one a `name`",
            path.display(),
            case.id
        );
    }
    if cases.len() >= MAX_CASES {
        bail!("suite {}: more than {MAX_CASES} cases", path.display());
    }
    cases.push(case);
    Ok(())
}

/// A relative scenario path is relative to the suite file.
fn scenario_ref(scenario: &str, suite: &Path) -> String {
    if scenario.ends_with(".toml") && Path::new(scenario).is_relative() {
        suite
            .parent()
            .map(|d| d.join(scenario).display().to_string())
            .unwrap_or_else(|| scenario.to_string())
    } else {
        scenario.to_string()
    }
}

fn resolve_case(
    c: &RawCase,
    suite: &Path,
    sweep: Option<&str>,
    vary: BTreeMap<String, Value>,
) -> Result<Case> {
    let scenario_ref = scenario_ref(&c.scenario, suite);
    let path = maglev_sim::scenario::scenario_path(&scenario_ref)?;
    let (mut kind, name, default_seed, default_s, variant) =
        match maglev_sim::scenario::scenario_machine(&path)? {
            MachineKind::Cone => {
                let scenario = Scenario::load(&path)?;
                let run = pick_run(&scenario, c.variant.as_deref())?;
                let variant = (scenario.runs.len() > 1).then(|| run.name.clone());
                let (name, seed, d) = (scenario.name.clone(), scenario.seed, run.duration_s);
                let kind = CaseKind::Cone {
                    scenario: Box::new(scenario),
                    run: Box::new(run),
                };
                (kind, name, seed, d, variant)
            }
            MachineKind::MbMotor => {
                let scenario = MbScenario::load(&path)?;
                if let Some(v) = &c.variant {
                    bail!(
                        "scenario {} (mb-motor) has no variants (asked for `{v}`)",
                        scenario.name
                    );
                }
                let (name, seed, d) = (scenario.name.clone(), scenario.seed, scenario.duration_s);
                let kind = CaseKind::Mb {
                    scenario: Box::new(scenario),
                };
                (kind, name, seed, d, None)
            }
        };
    let duration_s = match c.duration_s {
        Some(d) => check_duration_s("`duration_s`", d.0).map_err(anyhow::Error::msg)?,
        None => default_s,
    };
    let id = match (&c.name, &variant) {
        (Some(n), _) => n.clone(),
        (None, Some(v)) => format!("{name}/{v}"),
        (None, None) => name.clone(),
    };
    if id.is_empty() || id.len() > 96 || id.contains(char::is_whitespace) || id.contains("..") {
        bail!("case name `{id}`: 1 to 96 characters, no spaces, no `..`");
    }
    let mut seed = c.seed.unwrap_or(default_seed);
    let mut plant = Table::new();
    let mut params = BTreeMap::new();
    for (key, v) in &vary {
        params.insert(key.clone(), number(key, v)?);
        if key == "seed" {
            seed = v
                .as_integer()
                .and_then(|s| u64::try_from(s).ok())
                .with_context(|| format!("`seed` = {v}: a whole number, 0 or more"))?;
        } else if let Some(path) = key.strip_prefix("plant.") {
            set_path(&mut plant, path, v.clone());
        }
    }
    let text = case_text(&scenario_ref, variant.as_deref(), duration_s, seed, plant)?;
    let origin = PathBuf::from(format!("{}#{id}", suite.display()));
    let resolved =
        maglev_sim::run::resolve_text(&text, &origin, &maglev_sim::run::ConfigRequest::default())?;
    match &mut kind {
        CaseKind::Cone { run, .. } => {
            run.plant = resolved.plant_config::<PlantConfig>()?;
            run.controller = resolved.controller_config::<ControllerConfig>()?;
        }
        CaseKind::Mb { scenario } => {
            scenario.plant = resolved.plant_config()?;
            scenario.controller = resolved.controller_config()?;
        }
    }
    Ok(Case {
        id,
        scenario_ref,
        scenario_name: name,
        seed,
        kind,
        variant,
        duration_s,
        sweep: sweep.map(str::to_string),
        params,
        text,
        resolved,
    })
}

/// The run of `scenario` named `variant` (default: its first).
fn pick_run(scenario: &Scenario, variant: Option<&str>) -> Result<RunSpec> {
    match variant {
        Some(v) => scenario
            .runs
            .iter()
            .find(|r| r.name == v)
            .cloned()
            .with_context(|| {
                let names: Vec<&str> = scenario.runs.iter().map(|r| r.name.as_str()).collect();
                format!(
                    "scenario {} has no variant `{v}`; its variants: {}",
                    scenario.name,
                    names.join(", ")
                )
            }),
        None => scenario
            .runs
            .first()
            .cloned()
            .with_context(|| format!("scenario {} has no runs", scenario.name)),
    }
}

/// A swept value as a number, for the records and the plots.
fn number(key: &str, v: &Value) -> Result<f64> {
    match v {
        Value::Integer(i) => Ok(*i as f64),
        Value::Float(f) => Ok(*f),
        Value::Boolean(b) => Ok(f64::from(u8::from(*b))),
        other => bail!("`{key}` = {other}: a swept value is a number or a boolean"),
    }
}

/// Sets `path` (`a.b.c`) in `t` to `v`, making the tables on the way.
fn set_path(t: &mut Table, path: &str, v: Value) {
    match path.split_once('.') {
        None => {
            t.insert(path.to_string(), v);
        }
        Some((head, rest)) => {
            let entry = t
                .entry(head.to_string())
                .or_insert_with(|| Value::Table(Table::new()));
            if !entry.is_table() {
                *entry = Value::Table(Table::new());
            }
            if let Value::Table(inner) = entry {
                set_path(inner, rest, v);
            }
        }
    }
}

/// The run file of a case.
fn case_text(
    scenario: &str,
    variant: Option<&str>,
    duration_s: f64,
    seed: u64,
    plant: Table,
) -> Result<String> {
    let mut t = Table::new();
    t.insert("scenario".into(), scenario.into());
    if let Some(v) = variant {
        t.insert("variant".into(), v.into());
    }
    t.insert("duration_s".into(), duration_s.into());
    let mut run = Table::new();
    run.insert("mode".into(), "lockstep".into());
    let seed = i64::try_from(seed).context("a seed above 2⁶³ cannot be written to a run file")?;
    run.insert("seed".into(), seed.into());
    t.insert("run".into(), run.into());
    if !plant.is_empty() {
        t.insert("plant".into(), plant.into());
    }
    Ok(toml::to_string_pretty(&t)?)
}

/// The values of each key of a sweep, checked.
fn sweep_values(sw: &RawSweep) -> Result<Vec<(String, Vary)>> {
    let mut flat = Vec::new();
    flatten_vary("", &sw.vary, &mut flat)?;
    if flat.is_empty() {
        bail!("`vary` is empty: name at least one key (`seed` or a `plant.` key)");
    }
    let mut out = Vec::new();
    for (k, v) in &flat {
        if k != "seed" && !k.starts_with("plant.") {
            bail!("`vary.{k}`: only `seed` and `plant.` keys can be swept");
        }
        match v {
            Vary::List(l) if l.is_empty() => bail!("`vary.{k}` has no values"),
            Vary::Range { min, max, .. } if !(min.is_finite() && max.is_finite() && min <= max) => {
                bail!("`vary.{k}`: min {min} and max {max} must be finite, min ≤ max")
            }
            Vary::Range { steps: Some(0), .. } => bail!("`vary.{k}`: steps = 0 makes no cases"),
            Vary::Range { steps: None, .. } if sw.draws == 0 => {
                bail!("`vary.{k}`: a range on the grid (draws = 0) needs `steps`")
            }
            _ => {}
        }
        out.push((k.clone(), v.clone()));
    }
    Ok(out)
}

/// The grid values of a key.
fn grid_values(key: &str, v: &Vary) -> Vec<Value> {
    match v {
        Vary::List(l) => l.clone(),
        Vary::Range { min, max, steps } => {
            let n = steps.unwrap_or(1).max(1);
            (0..n)
                .map(|i| {
                    let x = if n == 1 {
                        *min
                    } else {
                        min + (max - min) * i as f64 / (n - 1) as f64
                    };
                    if key == "seed" {
                        Value::Integer(x.round() as i64)
                    } else {
                        Value::Float(x)
                    }
                })
                .collect()
        }
    }
}

/// One random draw of a key.
fn draw_value(key: &str, v: &Vary, rng: &mut rand_chacha::ChaCha8Rng) -> Value {
    match v {
        Vary::List(l) => l[rng.random_range(0..l.len())].clone(),
        Vary::Range { min, max, .. } if key == "seed" => {
            Value::Integer(rng.random_range(min.round() as i64..=max.round() as i64))
        }
        Vary::Range { min, max, .. } => Value::Float(if max > min {
            rng.random_range(*min..=*max)
        } else {
            *min
        }),
    }
}

/// The cases of a sweep: the grid (every combination, in key order) or `draws`
/// random draws seeded by `draw_seed`.
fn sweep_cases(sw: &RawSweep, suite: &Path) -> Result<(Vec<Case>, Vec<String>)> {
    if sw.name.is_empty() || sw.name.len() > 64 || sw.name.contains(['/', ' ', '.']) {
        bail!(
            "sweep name `{}`: 1 to 64 characters, no `/`, `.` or spaces",
            sw.name
        );
    }
    let keys = sweep_values(sw)?;
    let names = keys.iter().map(|(k, _)| k.clone()).collect();
    let combos: Vec<BTreeMap<String, Value>> = if sw.draws > 0 {
        if sw.draws > MAX_CASES {
            bail!("draws = {}: at most {MAX_CASES}", sw.draws);
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(sw.draw_seed);
        (0..sw.draws)
            .map(|_| {
                keys.iter()
                    .map(|(k, v)| (k.clone(), draw_value(k, v, &mut rng)))
                    .collect()
            })
            .collect()
    } else {
        let mut combos = vec![BTreeMap::new()];
        for (k, v) in &keys {
            let values = grid_values(k, v);
            if combos.len().saturating_mul(values.len()) > MAX_CASES {
                bail!("the grid has more than {MAX_CASES} cases");
            }
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    values.iter().map(move |x| {
                        let mut c = c.clone();
                        c.insert(k.clone(), x.clone());
                        c
                    })
                })
                .collect();
        }
        combos
    };
    if combos.is_empty() {
        bail!("the sweep makes no cases");
    }
    let width = combos.len().to_string().len().max(4);
    let cases = combos
        .into_iter()
        .enumerate()
        .map(|(i, vary)| {
            let c = RawCase {
                scenario: sw.scenario.clone(),
                variant: sw.variant.clone(),
                name: Some(format!("{}/{:0width$}", sw.name, i + 1)),
                seed: sw.seed,
                duration_s: sw.duration_s,
            };
            resolve_case(&c, suite, Some(&sw.name), vary).with_context(|| format!("case {}", i + 1))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((cases, names))
}

#[cfg(test)]
#[path = "suite_tests.rs"]
mod tests;
