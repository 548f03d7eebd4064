//! # maglev-validate: ranges of the configuration, checked before anything starts
//!
//! Below the runtime and the plant models, so that both check their tables with
//! the same code (the runtime re-exports it as `maglev_runtime::validate`).
//!
//! Every config struct implements [`Validate`]: it names each field that is out of
//! its documented range. The launcher checks the whole resolved configuration with
//! these implementations before it starts any process, and each service checks the
//! tables it reads with the same code ([`load`]). On top of the per-field ranges,
//! [`non_finite`] walks any serialisable config and names every NaN or infinity, so
//! that a field nobody thought of cannot let one through.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

/// One field out of its range.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Violation {
    /// Dotted key, e.g. `rt.plant.priority`.
    pub key: String,
    /// The value found, as written.
    pub value: String,
    /// What is allowed.
    pub range: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`{}` = {}: {}", self.key, self.value, self.range)
    }
}

/// Collects the violations of one configuration, with the key prefix of the table
/// being checked.
#[derive(Debug, Default)]
pub struct Checker {
    prefix: String,
    found: Vec<Violation>,
}

impl Checker {
    /// A checker for the table called `prefix` (empty for the top level).
    pub fn new(prefix: &str) -> Self {
        Checker {
            prefix: prefix.to_string(),
            found: Vec::new(),
        }
    }

    fn key(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }

    /// Checks the sub-table `name` of this table with `f`.
    pub fn table(&mut self, name: &str, f: impl FnOnce(&mut Checker)) {
        let mut sub = Checker::new(&self.key(name));
        f(&mut sub);
        self.found.append(&mut sub.found);
    }

    /// Records a violation of `name` unless `ok`.
    pub fn require(&mut self, ok: bool, name: &str, value: impl fmt::Display, range: &str) {
        if !ok {
            self.found.push(Violation {
                key: self.key(name),
                value: value.to_string(),
                range: range.to_string(),
            });
        }
    }

    /// `lo ≤ v ≤ hi` (integers).
    pub fn int(&mut self, name: &str, v: u64, lo: u64, hi: u64, unit: &str) {
        self.require(
            (lo..=hi).contains(&v),
            name,
            v,
            &format!("must be {lo} to {hi}{unit}"),
        );
    }

    /// A finite `lo ≤ v ≤ hi`.
    pub fn float(&mut self, name: &str, v: f64, lo: f64, hi: f64, unit: &str) {
        self.require(
            v.is_finite() && v >= lo && v <= hi,
            name,
            num(v),
            &format!("must be a number from {lo} to {hi}{unit}"),
        );
    }

    /// A finite `v > 0` up to `hi`.
    pub fn positive(&mut self, name: &str, v: f64, hi: f64, unit: &str) {
        self.require(
            v.is_finite() && v > 0.0 && v <= hi,
            name,
            num(v),
            &format!("must be a number above 0 and at most {hi}{unit}"),
        );
    }

    /// The violations found.
    pub fn finish(self) -> Vec<Violation> {
        self.found
    }
}

/// `v` as written in a file: plain decimals, or the exponent form when that is
/// shorter (`1.7e308`, not 309 digits).
pub fn num(v: f64) -> String {
    let plain = v.to_string();
    if plain.len() > 12 {
        format!("{v:e}")
    } else {
        plain
    }
}

/// A configuration that can say which of its fields are out of range.
pub trait Validate {
    /// Records every field out of range in `c`.
    fn validate(&self, c: &mut Checker);
}

/// Every NaN or infinite number in `value` (any serialisable config), as
/// violations with dotted keys under `prefix` (TOML values keep NaN and infinities,
/// which JSON cannot hold).
pub fn non_finite<T: Serialize>(value: &T, prefix: &str) -> Vec<Violation> {
    let mut out = Vec::new();
    if let Ok(v) = toml::Value::try_from(value) {
        walk(&v, prefix, &mut out);
    }
    out
}

fn walk(t: &toml::Value, key: &str, out: &mut Vec<Violation>) {
    match t {
        toml::Value::Float(f) if !f.is_finite() => out.push(Violation {
            key: key.to_string(),
            value: f.to_string(),
            range: "must be a finite number".to_string(),
        }),
        toml::Value::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                walk(item, &format!("{key}[{i}]"), out);
            }
        }
        toml::Value::Table(fields) => {
            for (k, v) in fields {
                let sub = if key.is_empty() {
                    k.clone()
                } else {
                    format!("{key}.{k}")
                };
                walk(v, &sub, out);
            }
        }
        _ => {}
    }
}

/// A configuration that failed its checks: the file and every violation.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct Invalid {
    /// The file the configuration came from, if any.
    pub file: Option<PathBuf>,
    /// What is wrong.
    pub violations: Vec<Violation>,
}

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let from = self
            .file
            .as_ref()
            .map_or("the configuration".to_string(), |p| p.display().to_string());
        write!(f, "{from}: {} value(s) out of range", self.violations.len())?;
        for v in &self.violations {
            write!(f, "\n  {v}")?;
        }
        Ok(())
    }
}

/// The violations of `cfg`: its own ranges and any non-finite number.
pub fn check<T: Validate + Serialize>(cfg: &T, prefix: &str) -> Vec<Violation> {
    let mut c = Checker::new(prefix);
    cfg.validate(&mut c);
    let mut v = c.finish();
    for n in non_finite(cfg, prefix) {
        if !v.iter().any(|x| x.key == n.key) {
            v.push(n);
        }
    }
    v
}

/// The largest config file read, bytes (1 MiB: a config is a few KiB).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Reads a config file: a regular file of at most [`MAX_CONFIG_BYTES`], UTF-8. A
/// FIFO, a device (`/dev/urandom`) or a directory is refused at once, never
/// waited on or read without bound; the error says which.
pub fn read_config(p: &Path) -> std::io::Result<String> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    // O_NONBLOCK: opening a FIFO without a writer would block.
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_CLOEXEC)
        .open(p)?;
    let m = f.metadata()?;
    if !m.is_file() {
        return Err(std::io::Error::other(
            "not a regular file (a config is a TOML file, not a FIFO, a device or a folder)",
        ));
    }
    let mut text = String::new();
    f.take(MAX_CONFIG_BYTES + 1).read_to_string(&mut text)?;
    if text.len() as u64 > MAX_CONFIG_BYTES {
        return Err(std::io::Error::other(format!(
            "larger than {} KiB: not a config file",
            MAX_CONFIG_BYTES / 1024
        )));
    }
    Ok(text)
}

/// Errors of [`load`].
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file cannot be read.
    #[error("reading {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid TOML for the tables, or has an unknown key.
    #[error("parsing {}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (it names the line and the key).
        message: String,
    },
    /// A value is out of range.
    #[error(transparent)]
    Invalid(#[from] Invalid),
}

/// The one loader every service uses: reads `path` (defaults without one), parses
/// the tables of `T` and checks them.
pub fn load<T>(path: Option<&Path>) -> Result<T, LoadError>
where
    T: DeserializeOwned + Default + Validate + Serialize,
{
    let cfg: T = match path {
        None => T::default(),
        Some(p) => {
            let text = read_config(p).map_err(|source| LoadError::Read {
                path: p.to_path_buf(),
                source,
            })?;
            toml_from_str(&text).map_err(|message| LoadError::Parse {
                path: p.to_path_buf(),
                message,
            })?
        }
    };
    let violations = check(&cfg, "");
    if violations.is_empty() {
        Ok(cfg)
    } else {
        Err(Invalid {
            file: path.map(Path::to_path_buf),
            violations,
        }
        .into())
    }
}

fn toml_from_str<T: DeserializeOwned>(text: &str) -> Result<T, String> {
    toml::from_str(text).map_err(|e: toml::de::Error| e.to_string().trim_end().to_string())
}

/// The `machine` of the run config at `path`: which plant model its `[plant]`
/// table configures (the default machine without a file or without the key). An
/// unknown name is a parse error naming the known ones.
pub fn machine_of(path: Option<&Path>) -> Result<maglev_types::MachineKind, LoadError> {
    #[derive(serde::Deserialize, Default)]
    #[serde(default)]
    struct Head {
        machine: maglev_types::MachineKind,
    }
    let Some(p) = path else {
        return Ok(maglev_types::MachineKind::default());
    };
    let text = read_config(p).map_err(|source| LoadError::Read {
        path: p.to_path_buf(),
        source,
    })?;
    let head: Head = toml_from_str(&text).map_err(|message| LoadError::Parse {
        path: p.to_path_buf(),
        message: format!(
            "{message} (`machine` is one of: {})",
            maglev_types::MachineKind::known()
        ),
    })?;
    Ok(head.machine)
}
