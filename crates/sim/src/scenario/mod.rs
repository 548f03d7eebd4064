//! Scenario files: a TOML description of one experiment of the thesis's section 5.
//!
//! ```toml
//! name = "step-position"          # shown in reports
//! description = "…"
//! duration_s = 0.4                # simulated length of each run, s (or "400ms", "5min")
//! seed = 1                        # default seed (overridden by --seed)
//!
//! [plant]                         # any PlantConfig field (maglev-plant::config)
//! [controller]                    # any ControllerConfig field (maglev-controller)
//!
//! [analysis]                      # what the metrics look at
//! kind = "step"                   # limits | step | cross-axis | allocation
//! axis = "x"                      # step: the stepped axis
//!
//! [[variant]]                     # optional: several runs, each overriding the base
//! name = "on-1000rpm"
//! duration_s = 0.6               # optional: this run's own duration
//! [variant.controller]
//! gyro_compensation = true
//! ```
//!
//! Every variant's `plant` and `controller` tables are merged key by key over the base
//! tables, then parsed; unknown keys are errors.

pub mod mb;

use std::path::{Path, PathBuf};

use maglev_controller::{Axis, ControllerConfig};
use maglev_model::PlantConfig;
use maglev_runtime::config::{Seconds, check_duration_s};
use maglev_types::MachineKind;
use serde::Deserialize;
use toml::{Table, Value};

/// Errors while loading a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario {path}: {source}")]
    Io {
        /// The path tried.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a valid scenario.
    #[error("invalid scenario {path}: {message}")]
    Invalid {
        /// The path.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// No file of that name.
    #[error("unknown scenario `{name}`; built-in scenarios: {known}")]
    Unknown {
        /// The name asked for.
        name: String,
        /// The names available.
        known: String,
    },
}

/// What the metrics of a scenario look at.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Analysis {
    /// Only the limits (every scenario reports them).
    Limits,
    /// A step response on one axis: overshoot, rise and settling time.
    Step {
        /// The stepped axis (its first reference step is analysed).
        axis: Axis,
    },
    /// Cross-axis motion of an orientation step, compensator off against on.
    CrossAxis {
        /// The axis whose motion is unwanted.
        axis: Axis,
        /// Pairs of variants to compare.
        pairs: Vec<CrossAxisPair>,
    },
    /// Resistive loss of two allocation methods under the same conditions.
    Allocation {
        /// Variant name of the pseudo-inverse run.
        pinv: String,
        /// Variant name of the basic-solution run.
        basic: String,
    },
}

/// Two variants compared by [`Analysis::CrossAxis`].
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrossAxisPair {
    /// Suffix of the metric names, e.g. `1000rpm`.
    pub label: String,
    /// Variant without compensation.
    pub off: String,
    /// Variant with compensation.
    pub on: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    /// Only the cone machine's scenarios are parsed here.
    #[serde(default)]
    #[allow(dead_code)]
    machine: MachineKind,
    name: String,
    #[serde(default)]
    description: String,
    duration_s: Seconds,
    #[serde(default = "default_seed")]
    seed: u64,
    #[serde(default)]
    plant: Table,
    #[serde(default)]
    controller: Table,
    #[serde(default = "default_analysis")]
    analysis: Analysis,
    #[serde(default)]
    variant: Vec<RawVariant>,
}

fn default_seed() -> u64 {
    1
}

fn default_analysis() -> Analysis {
    Analysis::Limits
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVariant {
    name: String,
    #[serde(default)]
    duration_s: Option<Seconds>,
    #[serde(default)]
    plant: Table,
    #[serde(default)]
    controller: Table,
}

/// One run of a scenario: fully resolved configurations.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Variant name (`main` when the scenario has no variants).
    pub name: String,
    /// Plant configuration.
    pub plant: PlantConfig,
    /// Controller configuration.
    pub controller: ControllerConfig,
    /// Simulated duration of this run, s.
    pub duration_s: f64,
}

/// A loaded scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Scenario name.
    pub name: String,
    /// One-line description.
    pub description: String,
    /// Default simulated duration of each run, s (a variant may set its own).
    pub duration_s: f64,
    /// Default seed.
    pub seed: u64,
    /// What the metrics look at.
    pub analysis: Analysis,
    /// The runs, in file order.
    pub runs: Vec<RunSpec>,
    /// Where it was loaded from.
    pub path: PathBuf,
}

/// Merges `over` into `base`, key by key, recursing into tables.
fn merge(base: &mut Table, over: &Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(Value::Table(b)), Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// The folder of the built-in scenarios: `$MAGLEV_SCENARIOS`, else `deploy/scenarios`
/// found from the working directory upwards, else next to the source tree.
pub fn scenario_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("MAGLEV_SCENARIOS") {
        return PathBuf::from(dir);
    }
    if let Ok(cwd) = std::env::current_dir() {
        for dir in cwd.ancestors() {
            let cand = dir.join("deploy").join("scenarios");
            if cand.is_dir() {
                return cand;
            }
        }
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios")
}

/// Names of the built-in scenarios.
pub fn builtin_names() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(scenario_dir())
        .map(|rd| {
            rd.filter_map(Result::ok)
                .filter_map(|e| {
                    let p = e.path();
                    (p.extension()? == "toml").then(|| p.file_stem()?.to_str().map(String::from))?
                })
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

/// The file of a built-in scenario by name, or any scenario file by path.
pub fn scenario_path(name_or_path: &str) -> Result<PathBuf, ScenarioError> {
    let as_path = Path::new(name_or_path);
    if as_path.extension().is_some_and(|e| e == "toml") || as_path.components().count() > 1 {
        return Ok(as_path.to_path_buf());
    }
    let path = scenario_dir().join(format!("{name_or_path}.toml"));
    if path.is_file() {
        Ok(path)
    } else {
        Err(ScenarioError::Unknown {
            name: name_or_path.to_string(),
            known: builtin_names().join(", "),
        })
    }
}

/// The machine a scenario file is for (its `machine` key; the cone machine
/// without it).
pub fn scenario_machine(path: &Path) -> Result<MachineKind, ScenarioError> {
    #[derive(Deserialize, Default)]
    #[serde(default)]
    struct Head {
        machine: MachineKind,
    }
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let head: Head = toml::from_str(&text).map_err(|e| ScenarioError::Invalid {
        path: path.to_path_buf(),
        message: format!(
            "{} (`machine` is one of: {})",
            e.message(),
            MachineKind::known()
        ),
    })?;
    Ok(head.machine)
}

impl Scenario {
    /// Loads a built-in scenario by name, or any scenario file by path.
    pub fn resolve(name_or_path: &str) -> Result<Self, ScenarioError> {
        Self::load(&scenario_path(name_or_path)?)
    }

    /// `[plant]` and `[controller]` of one run of the cone machine's scenario at
    /// `path` (`variant`: its name; default the first run).
    pub fn variant_tables(
        path: &Path,
        variant: Option<&str>,
    ) -> Result<(Table, Table), ScenarioError> {
        let invalid = |message: String| ScenarioError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        let to_table = |v: &dyn erased::Ser| v.table().map_err(|e| invalid(e.to_string()));
        let s = Self::load(path)?;
        let spec = match variant {
            Some(v) => s
                .runs
                .iter()
                .find(|r| r.name == v)
                .ok_or_else(|| invalid(format!("scenario {} has no variant {v}", s.name)))?,
            None => s
                .runs
                .first()
                .ok_or_else(|| invalid("scenario without runs".into()))?,
        };
        Ok((to_table(&spec.plant)?, to_table(&spec.controller)?))
    }

    /// Loads a scenario file of the cone machine (an MB motor scenario is refused,
    /// naming its machine: `crate::scenario::mb::MbScenario::load` reads those).
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let machine = scenario_machine(path)?;
        if machine != MachineKind::Cone {
            return Err(ScenarioError::Invalid {
                path: path.to_path_buf(),
                message: format!(
                    "a scenario of the {} machine, where one of the cone machine is needed",
                    machine.name()
                ),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses scenario text (`path` is only used in messages).
    pub fn parse(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let invalid = |message: String| ScenarioError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        let raw: RawScenario = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        let base_s = check_duration_s("`duration_s`", raw.duration_s.0).map_err(invalid)?;
        let resolve = |name: &str, plant: &Table, controller: &Table, duration: Option<f64>| {
            // A variant names its output files: no path, no surprise.
            let name_ok = !name.is_empty()
                && name.len() <= 64
                && name != "."
                && name != ".."
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.');
            if !name_ok {
                return Err(invalid(format!(
                    "variant name {name:?}: must be 1 to 64 characters of A-Z, a-z, 0-9, '-', '_', '.' (it names output files)"
                )));
            }
            let what = format!("[{name}] `duration_s`");
            let duration_s =
                check_duration_s(&what, duration.unwrap_or(base_s)).map_err(invalid)?;
            let mut p = raw.plant.clone();
            merge(&mut p, plant);
            let mut c = raw.controller.clone();
            merge(&mut c, controller);
            let plant: PlantConfig = Value::Table(p)
                .try_into()
                .map_err(|e| invalid(format!("[{name}] plant: {e}")))?;
            let controller: ControllerConfig = Value::Table(c)
                .try_into()
                .map_err(|e| invalid(format!("[{name}] controller: {e}")))?;
            let mut bad = maglev_runtime::validate::check(&plant, "plant");
            bad.extend(maglev_runtime::validate::check(&controller, "controller"));
            if !bad.is_empty() {
                let lines: Vec<String> = bad.iter().map(ToString::to_string).collect();
                return Err(invalid(format!("[{name}] {}", lines.join("; "))));
            }
            Ok::<_, ScenarioError>(RunSpec {
                name: name.to_string(),
                plant,
                controller,
                duration_s,
            })
        };
        let runs = if raw.variant.is_empty() {
            vec![resolve("main", &Table::new(), &Table::new(), None)?]
        } else {
            raw.variant
                .iter()
                .map(|v| resolve(&v.name, &v.plant, &v.controller, v.duration_s.map(|d| d.0)))
                .collect::<Result<Vec<_>, _>>()?
        };
        let names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
        for (i, n) in names.iter().enumerate() {
            if names[..i].contains(n) {
                return Err(invalid(format!(
                    "two variants are named `{n}`: names must be unique (they name the output files)"
                )));
            }
        }
        let need = |n: &str| {
            if names.contains(&n) {
                Ok(())
            } else {
                Err(invalid(format!(
                    "analysis names variant `{n}`, which does not exist"
                )))
            }
        };
        match &raw.analysis {
            Analysis::CrossAxis { pairs, .. } => {
                for p in pairs {
                    need(&p.off)?;
                    need(&p.on)?;
                }
            }
            Analysis::Allocation { pinv, basic } => {
                need(pinv)?;
                need(basic)?;
            }
            Analysis::Step { axis } => {
                for r in &runs {
                    if !r.controller.reference.steps.iter().any(|s| s.axis == *axis) {
                        return Err(invalid(format!(
                            "step analysis on {axis:?} but run `{}` has no step on it",
                            r.name
                        )));
                    }
                }
            }
            Analysis::Limits => {}
        }
        for r in &runs {
            if (r.plant.control_rate_hz - r.controller.rate_hz).abs() > 1e-9 {
                return Err(invalid(format!(
                    "[{}] plant control_rate_hz {} differs from controller rate_hz {}",
                    r.name, r.plant.control_rate_hz, r.controller.rate_hz
                )));
            }
        }
        Ok(Scenario {
            name: raw.name,
            description: raw.description,
            duration_s: base_s,
            seed: raw.seed,
            analysis: raw.analysis,
            runs,
            path: path.to_path_buf(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variants_override_the_base() {
        let text = r#"
            name = "t"
            duration_s = 0.1
            [controller]
            gyro_compensation = false
            [controller.orientation]
            kp = 1.0
            ki = 2.0
            kd = 3.0
            [[variant]]
            name = "a"
            [[variant]]
            name = "b"
            [variant.controller]
            gyro_compensation = true
            [variant.plant.drive]
            speed_rpm = 100.0
        "#;
        let s = match Scenario::parse(text, Path::new("t.toml")) {
            Ok(s) => s,
            Err(e) => unreachable!("{e}"),
        };
        assert_eq!(s.runs.len(), 2);
        assert!(!s.runs[0].controller.gyro_compensation);
        assert!(s.runs[1].controller.gyro_compensation);
        assert_eq!(s.runs[1].controller.orientation.kd, 3.0);
        assert_eq!(s.runs[1].plant.drive.speed_rpm, 100.0);
        assert_eq!(s.runs[0].plant.drive.speed_rpm, 1000.0);
    }

    #[test]
    fn unknown_keys_and_missing_variants_are_errors() {
        let bad_key = "name = \"t\"\nduration_s = 1.0\n[plant]\nmass = 3.0\n";
        let e = Scenario::parse(bad_key, Path::new("x.toml"));
        assert!(matches!(e, Err(ScenarioError::Invalid { .. })), "{e:?}");
        let bad_ref = "name = \"t\"\nduration_s = 1.0\n[analysis]\nkind = \"allocation\"\npinv = \"p\"\nbasic = \"b\"\n";
        let e = Scenario::parse(bad_ref, Path::new("x.toml"));
        assert!(
            matches!(&e, Err(ScenarioError::Invalid { message, .. }) if message.contains("`p`")),
            "{e:?}"
        );
    }
}

/// Serialising a config into a TOML table, for [`Scenario::variant_tables`].
mod erased {
    /// A config that serialises to a table.
    pub trait Ser {
        /// The table.
        fn table(&self) -> Result<toml::Table, String>;
    }

    impl<T: serde::Serialize> Ser for T {
        fn table(&self) -> Result<toml::Table, String> {
            match toml::Value::try_from(self).map_err(|e| e.to_string())? {
                toml::Value::Table(t) => Ok(t),
                _ => Err("configuration did not serialise to a table".into()),
            }
        }
    }
}
