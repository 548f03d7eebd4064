//! The run config as a C controller reads it: the file's tables, with `run` and
//! `controller` replaced by the runner's parsed ones (every key there, each
//! default filled in: one place for the defaults), looked up by dotted key.

use anyhow::{Context, Result};
use maglev_controller::Setup;
use serde::Serialize;

/// What a lookup found, as the C return codes say it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lookup {
    /// No such key (`MAGLEV_ERR_MISSING`).
    Missing,
    /// The key holds another type (`MAGLEV_ERR_TYPE`).
    Type,
}

/// The run config behind `maglev_config`.
#[derive(Debug, Clone, Default)]
pub struct Config {
    root: toml::Table,
}

impl Config {
    /// The config of `setup`: the whole file, `run` and `controller` as parsed.
    pub fn of<CC: Serialize>(setup: &Setup<'_, CC>) -> Result<Config> {
        let mut root = setup.table.clone();
        let run = toml::Value::try_from(setup.run).context("the [run] table as TOML")?;
        let controller =
            toml::Value::try_from(setup.controller).context("the [controller] table as TOML")?;
        root.insert("run".into(), run);
        root.insert("controller".into(), controller);
        Ok(Config { root })
    }

    /// The value at `key` (`a.b.c`, array items by index: `a.b.2`).
    pub fn get(&self, key: &str) -> Option<&toml::Value> {
        let mut parts = key.split('.');
        let mut at = self.root.get(parts.next()?)?;
        for p in parts {
            at = match at {
                toml::Value::Table(t) => t.get(p)?,
                toml::Value::Array(a) => a.get(p.parse::<usize>().ok()?)?,
                _ => return None,
            };
        }
        Some(at)
    }

    /// A number (an integer reads as a double).
    pub fn f64(&self, key: &str) -> Result<f64, Lookup> {
        match self.get(key).ok_or(Lookup::Missing)? {
            toml::Value::Float(v) => Ok(*v),
            toml::Value::Integer(v) => Ok(*v as f64),
            _ => Err(Lookup::Type),
        }
    }

    /// A boolean.
    pub fn bool(&self, key: &str) -> Result<bool, Lookup> {
        match self.get(key).ok_or(Lookup::Missing)? {
            toml::Value::Boolean(v) => Ok(*v),
            _ => Err(Lookup::Type),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maglev_controller::ControllerConfig;
    use maglev_controller::service::ControllerFile;

    fn config(text: &str) -> Config {
        let table: toml::Table = match toml::from_str(text) {
            Ok(t) => t,
            Err(e) => unreachable!("{e}"),
        };
        let file = ControllerFile::<ControllerConfig>::default();
        let controller = ControllerConfig {
            force_limit_n: 100.0,
            ..ControllerConfig::default()
        };
        let setup = Setup {
            run: &file.run,
            controller: &controller,
            table: &table,
            config_path: None,
        };
        match Config::of(&setup) {
            Ok(c) => c,
            Err(e) => unreachable!("{e}"),
        }
    }

    #[test]
    fn the_controller_table_has_every_default_and_the_file_its_own_tables() {
        let c = config("[controller]\nrate_hz = 1.0\n\n[law]\ngain = 3\nname = \"x\"\non = true\n");
        // `controller` is the parsed table (the setup's), not the file's.
        assert_eq!(c.f64("controller.force_limit_n"), Ok(100.0));
        assert_eq!(c.f64("controller.rate_hz"), Ok(10_000.0));
        assert_eq!(c.f64("controller.position.kp"), Ok(160_000.0));
        assert_eq!(c.f64("controller.nominal.rotor.inertia_kg_m2.2"), Ok(1.57));
        assert_eq!(c.bool("controller.gyro_compensation"), Ok(true));
        assert_eq!(c.f64("law.gain"), Ok(3.0));
        assert_eq!(c.bool("law.on"), Ok(true));
        assert_eq!(c.f64("law.name"), Err(Lookup::Type));
        assert_eq!(c.f64("law.missing"), Err(Lookup::Missing));
        assert_eq!(
            c.f64("controller.nominal.rotor.inertia_kg_m2.9"),
            Err(Lookup::Missing)
        );
        assert_eq!(c.f64("law.gain.deeper"), Err(Lookup::Missing));
        assert_eq!(c.f64(""), Err(Lookup::Missing));
        assert!(c.f64("run.seed").is_ok());
    }
}
