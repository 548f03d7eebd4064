//! A suite: a TOML file of cases, each a run of a scenario (or of one of its
//! variants) with a seed and a duration. The default suite is
//! `deploy/suites/cone.toml`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use maglev_runtime::config::{Seconds, check_duration_s};
use maglev_sim::scenario::{RunSpec, Scenario};
use serde::Deserialize;

/// A suite file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSuite {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    case: Vec<RawCase>,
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

/// One case, resolved: the scenario's run with everything the plant and the
/// built-in controller need.
#[derive(Debug, Clone)]
pub struct Case {
    /// Its id in the suite: `scenario` or `scenario/variant`, or the case's `name`.
    pub id: String,
    /// The scenario as the suite names it (a built-in name or a path).
    pub scenario_ref: String,
    /// The scenario.
    pub scenario: Scenario,
    /// The run of the scenario the case is.
    pub run: RunSpec,
    /// The variant's name, when the scenario has several runs.
    pub variant: Option<String>,
    /// The seed of every random source.
    pub seed: u64,
    /// Simulated length, s.
    pub duration_s: f64,
}

impl Case {
    /// Control ticks of the case.
    pub fn ticks(&self) -> u64 {
        (self.duration_s * self.run.plant.control_rate_hz).round() as u64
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
    /// The cases, in file order.
    pub cases: Vec<Case>,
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
        if raw.case.is_empty() {
            bail!(
                "suite {} has no cases: add at least one [[case]] with a `scenario`",
                path.display()
            );
        }
        let mut cases: Vec<Case> = Vec::with_capacity(raw.case.len());
        for (i, c) in raw.case.iter().enumerate() {
            let case = resolve_case(c, path).with_context(|| {
                format!("suite {}, case {} ({})", path.display(), i + 1, c.scenario)
            })?;
            if let Some(dup) = cases.iter().find(|k| k.id == case.id) {
                bail!(
                    "suite {}: two cases named `{}`: give one a `name`",
                    path.display(),
                    dup.id
                );
            }
            cases.push(case);
        }
        Ok(Suite {
            name: raw.name,
            description: raw.description,
            path: path.to_path_buf(),
            cases,
        })
    }

    /// Only the cases named in `ids` (every case when empty); an unknown id is an
    /// error naming the suite's ids.
    pub fn select(mut self, ids: &[String]) -> Result<Self> {
        if ids.is_empty() {
            return Ok(self);
        }
        for id in ids {
            if !self.cases.iter().any(|c| &c.id == id) {
                let known: Vec<&str> = self.cases.iter().map(|c| c.id.as_str()).collect();
                bail!(
                    "suite {} has no case `{id}`; its cases: {}",
                    self.name,
                    known.join(", ")
                );
            }
        }
        self.cases.retain(|c| ids.contains(&c.id));
        Ok(self)
    }
}

fn resolve_case(c: &RawCase, suite: &Path) -> Result<Case> {
    // A relative scenario path is relative to the suite file.
    let scenario_ref = if c.scenario.ends_with(".toml") && Path::new(&c.scenario).is_relative() {
        suite
            .parent()
            .map(|d| d.join(&c.scenario).display().to_string())
            .unwrap_or_else(|| c.scenario.clone())
    } else {
        c.scenario.clone()
    };
    let scenario = Scenario::resolve(&scenario_ref)?;
    let run = match &c.variant {
        Some(v) => scenario
            .runs
            .iter()
            .find(|r| &r.name == v)
            .cloned()
            .with_context(|| {
                let names: Vec<&str> = scenario.runs.iter().map(|r| r.name.as_str()).collect();
                format!(
                    "scenario {} has no variant `{v}`; its variants: {}",
                    scenario.name,
                    names.join(", ")
                )
            })?,
        None => scenario
            .runs
            .first()
            .cloned()
            .with_context(|| format!("scenario {} has no runs", scenario.name))?,
    };
    let duration_s = match c.duration_s {
        Some(d) => check_duration_s("`duration_s`", d.0).map_err(anyhow::Error::msg)?,
        None => run.duration_s,
    };
    let variant = (scenario.runs.len() > 1).then(|| run.name.clone());
    let id = match (&c.name, &variant) {
        (Some(n), _) => n.clone(),
        (None, Some(v)) => format!("{}/{v}", scenario.name),
        (None, None) => scenario.name.clone(),
    };
    if id.is_empty() || id.len() > 96 || id.contains(char::is_whitespace) || id.contains("..") {
        bail!("case name `{id}`: 1 to 96 characters, no spaces, no `..`");
    }
    Ok(Case {
        id,
        scenario_ref,
        seed: c.seed.unwrap_or(scenario.seed),
        scenario,
        run,
        variant,
        duration_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Suite> {
        Suite::parse(text, Path::new("test-suite.toml"))
    }

    #[test]
    fn the_default_suite_loads_with_an_id_per_case() -> Result<()> {
        let s = Suite::resolve("cone")?;
        let ids: Vec<&str> = s.cases.iter().map(|c| c.id.as_str()).collect();
        assert!(ids.contains(&"step-position"), "{ids:?}");
        assert!(ids.contains(&"gyro-compensation/on-1000rpm"), "{ids:?}");
        let gyro = s
            .cases
            .iter()
            .find(|c| c.id == "gyro-compensation/on-100rpm");
        assert_eq!(
            gyro.map(|c| c.duration_s),
            Some(35.0),
            "the variant's own duration"
        );
        Ok(())
    }

    fn refusal(text: &str) -> String {
        parse(text)
            .err()
            .map(|e| format!("{e:#}"))
            .unwrap_or_default()
    }

    #[test]
    fn bad_suites_are_refused_naming_the_problem() {
        let case = |body: &str| format!("name = \"x\"\n[[case]]\n{body}\n");
        let e = refusal("name = \"x\"\n");
        assert!(e.contains("no cases"), "{e}");
        let e = refusal(&case("scenario = \"no-such\""));
        assert!(e.contains("unknown scenario `no-such`"), "{e}");
        let e = refusal(&case("scenario = \"step-position\"\nspeed = 3"));
        assert!(e.contains("unknown field `speed`"), "{e}");
        let e = refusal(&case(
            "scenario = \"gyro-compensation\"\nvariant = \"on-5rpm\"",
        ));
        assert!(
            e.contains("no variant `on-5rpm`") && e.contains("on-1000rpm"),
            "{e}"
        );
        let e = refusal(&format!(
            "{}[[case]]\nscenario = \"step-position\"\n",
            case("scenario = \"step-position\"")
        ));
        assert!(e.contains("two cases named `step-position`"), "{e}");
    }

    #[test]
    fn a_case_sets_its_seed_and_duration_and_can_be_selected() -> Result<()> {
        let s = parse(
            "name = \"x\"\n[[case]]\nscenario = \"step-position\"\nseed = 7\nduration_s = \"100ms\"\n[[case]]\nscenario = \"step-orientation\"\n",
        )?;
        assert_eq!((s.cases[0].seed, s.cases[0].ticks()), (7, 1000));
        let one = s.clone().select(&["step-orientation".into()])?;
        assert_eq!(one.cases.len(), 1);
        let e = s
            .select(&["nope".into()])
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.contains("no case `nope`") && e.contains("step-position"),
            "{e}"
        );
        Ok(())
    }
}
