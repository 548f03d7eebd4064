//! The run configuration: a run file (`deploy/default.toml`) and the command
//! line's overrides resolved into the one [`ResolvedRun`] every process of a run
//! reads (`DIR/config.toml`), checked whole before anything starts.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use maglev_model::PlantModel;
use maglev_runtime::config::{Mode, RtSection, RunSection, check_duration_s};
use maglev_runtime::controllers::{ControllerEntry, Controllers, Role};
use maglev_types::MachineKind;
use serde::{Deserialize, Serialize};
use toml::{Table, Value as TomlValue};

/// A run configuration file (`deploy/default.toml`).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct RunFile {
    /// The machine (`cone`, the default): which plant model `[plant]` configures
    /// and which built-in controller `[controller]` does. A scenario names its own.
    machine: Option<MachineKind>,
    /// Scenario whose plant and controller configuration the run starts from.
    scenario: Option<String>,
    /// Variant of that scenario (default: its first run).
    variant: Option<String>,
    /// Length of the run, s, or a string with a unit ("20s", "5min", "1h");
    /// overridden by `--duration` / `--ticks`.
    duration_s: Option<maglev_runtime::config::Seconds>,
    run: Table,
    plant: Table,
    controller: Table,
    logger: Table,
    rt: Table,
    /// Settings of the user's own controller, passed to it unchanged.
    custom: Table,
    /// `[[controllers]]`: the run's controllers and their roles (default: the
    /// built-in as `main`, active).
    controllers: Option<Vec<ControllerEntry>>,
}

/// The fully resolved configuration every child reads (`DIR/config.toml`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ResolvedRun {
    /// The machine: which plant model `[plant]` configures.
    #[serde(default)]
    pub machine: MachineKind,
    /// `[run]`.
    pub run: RunSection,
    /// `[plant]`: the machine's plant model configuration, every field written out
    /// (read it typed with [`ResolvedRun::plant_config`]).
    pub plant: Table,
    /// `[controller]`: the machine's built-in controller settings, every field
    /// written out ([`ResolvedRun::controller_config`]).
    pub controller: Table,
    /// `[logger]`.
    pub logger: maglev_logger::LoggerConfig,
    /// `[rt]`.
    pub rt: RtSection,
    /// `[custom]`: settings of a user's own controller (any keys, for example
    /// `[custom.lqr]`), passed through unchanged; the services ignore it.
    #[serde(default, skip_serializing_if = "Table::is_empty")]
    pub custom: Table,
    /// `[[controllers]]`: every controller of the run, with its role (the
    /// command line's `--controller-cmd`, `--shadow-cmd` and `--fallback` folded
    /// in).
    #[serde(default)]
    pub controllers: Controllers,
}

/// What a run's configuration is resolved from: the run file and the command
/// line's overrides of it.
#[derive(Debug, Clone, Default)]
pub struct ConfigRequest {
    /// Config file; default `deploy/default.toml` if found.
    pub file: Option<PathBuf>,
    /// Run length, s.
    pub duration_s: Option<f64>,
    /// Run length, ticks.
    pub ticks: Option<u64>,
    /// Pacing.
    pub mode: Option<Mode>,
    /// Seed.
    pub seed: Option<u64>,
    /// iceoryx2 namespace; default unique per run.
    pub namespace: Option<String>,
    /// Any refused RT request is fatal.
    pub require_rt: bool,
    /// The active controller's program (`--controller-cmd`; `builtin` or a
    /// command), replacing the run file's.
    pub controller_cmd: Option<String>,
    /// Programs added as shadows (`--shadow-cmd`), named `shadow`, `shadow-2`, …
    pub shadow_cmds: Vec<String>,
    /// A program added as the fallback (`--fallback`), named `fallback`.
    pub fallback: Option<String>,
}

fn merge(base: &mut Table, over: &Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(TomlValue::Table(b)), TomlValue::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

fn to_table<T: Serialize>(v: &T) -> Result<Table> {
    match TomlValue::try_from(v)? {
        TomlValue::Table(t) => Ok(t),
        _ => bail!("configuration did not serialise to a table"),
    }
}

/// `deploy/default.toml` from the working directory upwards, if any.
pub fn default_config_path() -> Option<PathBuf> {
    let cwd = std::env::current_dir().ok()?;
    cwd.ancestors()
        .map(|d| d.join("deploy").join("default.toml"))
        .find(|p| p.is_file())
}

/// Resolves the request into the configuration the children get.
pub fn resolve(req: &ConfigRequest) -> Result<ResolvedRun> {
    let path = req.file.clone().or_else(default_config_path);
    let file: RunFile = match &path {
        Some(p) => {
            let text = maglev_runtime::validate::read_config(p)
                .with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("parsing run config {}", p.display()))?
        }
        None => RunFile {
            scenario: Some("dynamic-environment".into()),
            duration_s: Some(maglev_runtime::config::Seconds(5.0)),
            ..RunFile::default()
        },
    };
    resolve_file(file, path.as_deref(), req)
}

/// [`resolve`] of run-file text made by the program (an evaluation's case), with
/// the same checks; `origin` names it in messages. `req.file` is ignored.
pub fn resolve_text(text: &str, origin: &Path, req: &ConfigRequest) -> Result<ResolvedRun> {
    let file: RunFile =
        toml::from_str(text).with_context(|| format!("parsing run config {}", origin.display()))?;
    resolve_file(file, Some(origin), req)
}

fn resolve_file(file: RunFile, path: Option<&Path>, req: &ConfigRequest) -> Result<ResolvedRun> {
    let (machine, mut plant, mut controller) = match &file.scenario {
        Some(name) => {
            let (machine, plant, controller) =
                crate::machines::scenario_tables(name, file.variant.as_deref())?;
            if let Some(m) = file.machine.filter(|m| *m != machine) {
                bail!(
                    "scenario {name} is a scenario of the {} machine, but `machine` = \"{}\"",
                    machine.name(),
                    m.name()
                );
            }
            (machine, plant, controller)
        }
        None => {
            let machine = file.machine.unwrap_or_default();
            crate::with_run!(machine, R => (
                machine,
                to_table(&<<R as maglev_model::registry::MachineModel>::Model as PlantModel>::Config::default())?,
                to_table(&<R as maglev_controller::BuiltinController>::Settings::default())?,
            ))
        }
    };
    merge(&mut plant, &file.plant);
    merge(&mut controller, &file.controller);
    // Parsed typed (unknown keys and wrong types are errors naming the table),
    // then written out again with every field.
    let (plant, controller, control_rate_hz) = crate::with_run!(machine, R => {
        use crate::machines::MachineRun;
        let p: <<R as maglev_model::registry::MachineModel>::Model as PlantModel>::Config =
            TomlValue::Table(plant).try_into().context("[plant]")?;
        let c: <R as maglev_controller::BuiltinController>::Settings =
            TomlValue::Table(controller).try_into().context("[controller]")?;
        (to_table(&p)?, to_table(&c)?, R::control_rate_hz(&p))
    });
    let mut run: RunSection = TomlValue::Table(file.run.clone())
        .try_into()
        .context("[run]")?;
    let mut rt: RtSection = TomlValue::Table(file.rt.clone())
        .try_into()
        .context("[rt]")?;
    let logger: maglev_logger::LoggerConfig = TomlValue::Table(file.logger.clone())
        .try_into()
        .context("[logger]")?;
    if let Some(m) = req.mode {
        run.mode = m;
    }
    rt.settle(run.mode);
    if let Some(s) = req.seed {
        run.seed = s;
    }
    run.require_rt |= req.require_rt;
    run.ticks = match (req.ticks, req.duration_s, file.duration_s.map(|d| d.0)) {
        (Some(t), _, _) => t,
        (None, Some(d), _) | (None, None, Some(d)) => {
            let d = check_duration_s("the duration", d).map_err(anyhow::Error::msg)?;
            (d * control_rate_hz).round() as u64
        }
        (None, None, None) => run.ticks,
    };
    run.namespace = match &req.namespace {
        Some(n) => n.clone(),
        None if file.run.contains_key("namespace") => run.namespace,
        None => format!("run-{}-{}", std::process::id(), maglev_runtime::now_ns()),
    };
    let length = if req.ticks.is_some() {
        "--ticks".to_string()
    } else {
        format!("--duration (at {control_rate_hz} Hz)")
    };
    run.check_given(&[
        ("--namespace", "run.namespace", req.namespace.is_some()),
        (
            &length,
            "run.ticks",
            req.ticks.is_some() || req.duration_s.is_some(),
        ),
        ("--seed", "run.seed", req.seed.is_some()),
    ])
    .map_err(anyhow::Error::msg)?;
    let resolved = ResolvedRun {
        machine,
        run,
        plant,
        controller,
        logger,
        rt,
        custom: file.custom.clone(),
        controllers: controllers(file.controllers.clone(), req),
    };
    validate(&resolved, path)?;
    Ok(resolved)
}

/// The run's controllers: the run file's `[[controllers]]` (default: the
/// built-in as `main`, active), the active one's program replaced by
/// `--controller-cmd`, then `--shadow-cmd`s and `--fallback` added.
fn controllers(file: Option<Vec<ControllerEntry>>, req: &ConfigRequest) -> Controllers {
    let mut list = file.map_or_else(Controllers::default, Controllers);
    if let Some(cmd) = &req.controller_cmd {
        let i = list.active();
        if let Some(e) = list.0.get_mut(i) {
            e.program = cmd.clone();
        }
    }
    for (i, cmd) in req.shadow_cmds.iter().enumerate() {
        let name = match i {
            0 => "shadow".to_string(),
            n => format!("shadow-{}", n + 1),
        };
        list.0.push(ControllerEntry::new(&name, cmd, Role::Shadow));
    }
    if let Some(cmd) = &req.fallback {
        list.0
            .push(ControllerEntry::new("fallback", cmd, Role::Fallback));
    }
    list
}

/// Checks the whole resolved configuration before any process starts, with the
/// same range checks each service applies to its tables, and builds the plant
/// model and the built-in controller once (what each service will do first).
pub fn validate(r: &ResolvedRun, file: Option<&Path>) -> Result<()> {
    // The iceoryx2 domain every service inherits (MAGLEV_IOX_DOMAIN).
    maglev_runtime::ipc::domain().map_err(|e| match e {
        maglev_runtime::ipc::IpcError::Node { message, .. } => anyhow::anyhow!(message),
        other => other.into(),
    })?;
    crate::with_run!(r.machine, R => validate_as::<R>(r, file))
}

fn validate_as<R: crate::machines::MachineRun>(r: &ResolvedRun, file: Option<&Path>) -> Result<()> {
    use maglev_controller::ControllerSettings;
    use maglev_runtime::validate::{Invalid, check};
    let plant: <R::Model as PlantModel>::Config = r.plant_config()?;
    let controller: R::Settings = r.controller_config()?;
    let mut violations = check(&r.run, "run");
    violations.extend(check(&plant, "plant"));
    violations.extend(check(&controller, "controller"));
    violations.extend(check(&r.logger, "logger"));
    violations.extend(check(&r.rt, "rt"));
    violations.extend(check(&r.controllers, ""));
    // `[custom]` is passed through unread, but a NaN there is refused like
    // anywhere else (a user's controller would read it as a number).
    violations.extend(maglev_runtime::validate::non_finite(&r.custom, "custom"));
    if !violations.is_empty() {
        return Err(Invalid {
            file: file.map(Path::to_path_buf),
            violations,
        }
        .into());
    }
    let from = file.map_or("the defaults".to_string(), |p| p.display().to_string());
    let plant_hz = R::control_rate_hz(&plant);
    if (plant_hz - controller.rate_hz()).abs() > 1e-9 {
        bail!(
            "{from}: `plant.control_rate_hz` = {} differs from `controller.rate_hz` = {}: the two must be equal",
            plant_hz,
            controller.rate_hz()
        );
    }
    R::Model::new(&plant, r.run.seed)
        .with_context(|| format!("{from}: [plant] does not make a plant model"))?;
    R::builtin(&controller)
        .with_context(|| format!("{from}: [controller] does not make a controller"))?;
    Ok(())
}

impl ResolvedRun {
    /// `[plant]` as the machine's typed configuration.
    pub fn plant_config<C: serde::de::DeserializeOwned>(&self) -> Result<C> {
        TomlValue::Table(self.plant.clone())
            .try_into()
            .with_context(|| format!("[plant] of the {} machine", self.machine.name()))
    }

    /// `[controller]` as the machine's typed built-in controller settings.
    pub fn controller_config<C: serde::de::DeserializeOwned>(&self) -> Result<C> {
        TomlValue::Table(self.controller.clone())
            .try_into()
            .with_context(|| format!("[controller] of the {} machine", self.machine.name()))
    }

    /// The plant's control rate, Hz (every machine's `[plant] control_rate_hz`).
    pub fn control_rate_hz(&self) -> f64 {
        self.plant
            .get("control_rate_hz")
            .and_then(TomlValue::as_float)
            .unwrap_or(f64::NAN)
    }

    /// The control period, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.control_rate_hz()
    }

    /// The limits of the machine's excursions (NaN when `[plant]` does not parse).
    pub fn limits(&self) -> [f64; maglev_types::MAX_EXCURSIONS] {
        crate::with_run!(self.machine, R => {
            self.plant_config::<<<R as maglev_model::registry::MachineModel>::Model as PlantModel>::Config>()
                .map(|c| <R as maglev_model::registry::MachineModel>::Model::limits_of(&c))
                .unwrap_or([f64::NAN; maglev_types::MAX_EXCURSIONS])
        })
    }

    /// The in-process digest reference of this run's machine
    /// ([`crate::closed_loop::DigestReference`]).
    pub fn digest_reference(&self) -> Result<Box<dyn crate::closed_loop::Digesting>> {
        crate::with_run!(self.machine, R => {
            let p: <<R as maglev_model::registry::MachineModel>::Model as PlantModel>::Config = self.plant_config()?;
            let c: <R as maglev_controller::BuiltinController>::Settings = self.controller_config()?;
            let safe_after = self.run.safe_state_after_ticks;
            let r = crate::closed_loop::DigestReference::<R>::new(&p, &c, self.run.seed, safe_after)?;
            Ok(Box::new(r) as Box<dyn crate::closed_loop::Digesting>)
        })
    }

    /// One line on the plant's set-up, for the report.
    pub fn describe_plant(&self) -> String {
        crate::with_run!(self.machine, R => {
            use crate::machines::MachineRun;
            self.plant_config::<<<R as maglev_model::registry::MachineModel>::Model as PlantModel>::Config>()
                .map(|c| R::describe(&c))
                .unwrap_or_else(|e| format!("{e:#}"))
        })
    }
}

/// Writes `DIR/machine.json`: the machine as the controller's nominal model sees it,
/// for controllers in other languages (`MAGLEV_MACHINE`; the same as `maglev model
/// allocation --json`).
pub fn write_machine(dir: &Path, resolved: &ResolvedRun) -> Result<()> {
    let view = crate::with_run!(resolved.machine, R => {
        use crate::machines::MachineRun;
        R::machine_view(&resolved.controller_config::<<R as maglev_controller::BuiltinController>::Settings>()?)?
    });
    let path = dir.join("machine.json");
    maglev_runtime::files::write(&path, serde_json::to_string_pretty(&view)? + "\n")
        .map_err(anyhow::Error::from)
}

/// The resolved configuration of the run in `dir` (its `config.toml`).
pub fn read_config(dir: &Path) -> Result<ResolvedRun> {
    let cfg_path = dir.join("config.toml");
    let text = std::fs::read_to_string(&cfg_path).with_context(|| {
        format!(
            "reading {} (is {} a maglev run folder?)",
            cfg_path.display(),
            dir.display()
        )
    })?;
    toml::from_str(&text).with_context(|| format!("parsing {}", cfg_path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom_tables_pass_through_and_unknown_tables_are_refused() {
        let dir = std::env::temp_dir().join(format!("maglev-custom-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_default();
        let good = dir.join("good.toml");
        std::fs::write(
            &good,
            "scenario = \"dynamic-environment\"\n[custom.lqr]\nrotor_speed_rpm = 999.0\n",
        )
        .unwrap_or_default();
        let r = resolve(&ConfigRequest {
            file: Some(good),
            ..ConfigRequest::default()
        });
        let Ok(r) = r else { unreachable!("{r:?}") };
        let text = toml::to_string_pretty(&r).unwrap_or_default();
        assert!(
            text.contains("[custom.lqr]") && text.contains("rotor_speed_rpm = 999.0"),
            "{text}"
        );
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "[lqr]\nrotor_speed_rpm = 999.0\n").unwrap_or_default();
        let e = resolve(&ConfigRequest {
            file: Some(bad),
            ..ConfigRequest::default()
        });
        assert!(e.is_err(), "an unknown top-level table is an error");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
