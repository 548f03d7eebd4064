//! `maglev new controller NAME --lang python|rust|c [--machine cone|mb-motor]`:
//! a ready-to-run controller project (a law that holds the rotor: a PD law per
//! axis on the cone machine, a velocity damper on the MB motor), its build, and
//! a README with the run, replay, soak and evaluate commands. The templates are
//! in `cli/maglev/templates/`, built into the binary.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Subcommand, ValueEnum};

/// `maglev new …`
#[derive(Debug, Subcommand)]
pub enum NewCommand {
    /// Write a controller project in DIR/NAME: the law (a PD law per axis that
    /// holds the rotor up on the cone machine; velocity feedback to the active
    /// damper on the MB motor), its build (nothing for Python, Cargo.toml for
    /// Rust, a Makefile for C) and a README with the commands that build it and
    /// run it: run, lockstep, replay, soak, evaluate.
    Controller(NewControllerArgs),
}

/// The language of a new controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Lang {
    /// Python, on the SDK of sdk/python (`maglev_sdk.run`).
    Python,
    /// Rust, a crate of its own on `maglev-sdk` (sdk/rust), the checkout's
    /// Cargo.lock copied in so that the versions are the project's.
    Rust,
    /// C, on the C ABI runner (`libmaglev_c.so`, sdk/c/maglev_controller.h).
    C,
}

/// The machine a new controller controls.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MachineArg {
    /// The cone-shaped Lorentz-type flywheel machine (the default).
    Cone,
    /// The passive magnetic-bearing motor.
    MbMotor,
}

/// `maglev new controller`'s arguments.
#[derive(Debug, clap::Args)]
pub struct NewControllerArgs {
    /// The project's name: its folder, and its program's name. 1 to 64 of a-z,
    /// 0-9, `-` and `_`, starting with a letter.
    pub name: String,
    /// Its language.
    #[arg(long, value_enum)]
    pub lang: Lang,
    /// The machine it controls.
    #[arg(long, value_enum, default_value = "cone")]
    pub machine: MachineArg,
    /// The folder to write the project folder NAME in (it must not exist yet).
    #[arg(long, value_name = "DIR", default_value = ".")]
    pub dir: PathBuf,
    /// The maglev-rt checkout the project builds against (its SDKs, headers and
    /// library). Default: the checkout this maglev was built from.
    #[arg(long, value_name = "DIR")]
    pub maglev_root: Option<PathBuf>,
}

/// Runs `maglev new`.
pub fn run(c: NewCommand, out: &mut dyn Write) -> Result<u8> {
    match c {
        NewCommand::Controller(a) => controller(&a, out),
    }
}

const README: &str = include_str!("../../templates/README.md");

/// The files of a project: (path in the project, template).
fn files(lang: Lang, machine: MachineArg) -> Vec<(&'static str, &'static str)> {
    use MachineArg::{Cone, MbMotor};
    let law = match (lang, machine) {
        (Lang::Python, Cone) => (
            "controller.py",
            include_str!("../../templates/python/cone.py"),
        ),
        (Lang::Python, MbMotor) => (
            "controller.py",
            include_str!("../../templates/python/mb-motor.py"),
        ),
        (Lang::Rust, Cone) => ("src/main.rs", include_str!("../../templates/rust/cone.rs")),
        (Lang::Rust, MbMotor) => (
            "src/main.rs",
            include_str!("../../templates/rust/mb-motor.rs"),
        ),
        (Lang::C, Cone) => ("controller.c", include_str!("../../templates/c/cone.c")),
        (Lang::C, MbMotor) => ("controller.c", include_str!("../../templates/c/mb-motor.c")),
    };
    let build = match lang {
        Lang::Python => None,
        Lang::Rust => Some((
            "Cargo.toml",
            include_str!("../../templates/rust/Cargo.toml"),
        )),
        Lang::C => Some(("Makefile", include_str!("../../templates/c/Makefile"))),
    };
    [Some(law), build, Some(("README.md", README))]
        .into_iter()
        .flatten()
        .collect()
}

/// Why `name` is not a project name, if it is not one.
fn name_problem(name: &str) -> Option<&'static str> {
    let ok_chars = name
        .chars()
        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_');
    if name.is_empty() || name.len() > 64 {
        Some("it must be 1 to 64 characters long")
    } else if !name.starts_with(|c: char| c.is_ascii_lowercase()) {
        Some("it must start with a letter a-z")
    } else if !ok_chars {
        Some("it may hold only a-z, 0-9, `-` and `_`")
    } else {
        None
    }
}

/// The maglev-rt checkout: `given`, else the one this binary was built from.
fn checkout(given: Option<&Path>) -> Result<PathBuf> {
    let root = match given {
        Some(p) => p.to_path_buf(),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."),
    };
    let root = root
        .canonicalize()
        .with_context(|| format!("the maglev-rt checkout {}", root.display()))?;
    for f in [
        "sdk/rust/Cargo.toml",
        "sdk/c/maglev_controller.h",
        "sdk/python/maglev_sdk",
    ] {
        if !root.join(f).exists() {
            bail!(
                "{} is not a maglev-rt checkout (it has no {f}): pass --maglev-root",
                root.display()
            );
        }
    }
    Ok(root)
}

/// What the README and the templates say about one project.
struct Words {
    build: String,
    cmd: String,
    config: &'static str,
    suite: &'static str,
    law: &'static str,
    lang: &'static str,
}

fn words(a: &NewControllerArgs, dir: &Path, root: &Path) -> Words {
    let (config, suite, law) = match a.machine {
        MachineArg::Cone => (
            "",
            "cone",
            "a PD law per axis in forces and torques, the rotor's weight added to Fz (no integral action: a constant load leaves an offset of load / KP).",
        ),
        MachineArg::MbMotor => (
            "--config deploy/mb-motor.toml ",
            "mb-motor",
            "velocity feedback from the two probe planes to the active radial damper, within its force limit.",
        ),
    };
    let d = dir.display();
    let (lang, build, cmd) = match a.lang {
        Lang::Python => (
            "Python",
            format!(
                "# nothing to build; the interpreter needs the SDK and its iceoryx2 binding:\npip install {}/sdk/python",
                root.display()
            ),
            format!("python3 {d}/controller.py"),
        ),
        Lang::Rust => (
            "Rust",
            "cargo build --release".to_string(),
            format!("{d}/target/release/{}", a.name),
        ),
        Lang::C => (
            "C",
            format!(
                "(cd {} && cargo build --release -p maglev-c)   # libmaglev_c.so, once\nmake",
                root.display()
            ),
            format!("{d}/{}", a.name),
        ),
    };
    Words {
        build,
        cmd,
        config,
        suite,
        law,
        lang,
    }
}

fn fill(template: &str, a: &NewControllerArgs, w: &Words, dir: &Path, root: &Path) -> String {
    let machine = match a.machine {
        MachineArg::Cone => "cone",
        MachineArg::MbMotor => "mb-motor",
    };
    template
        .replace("@NAME@", &a.name)
        .replace("@ROOT@", &root.display().to_string())
        .replace("@DIR@", &dir.display().to_string())
        .replace("@MACHINE@", machine)
        .replace("@LANG@", w.lang)
        .replace("@LAW@", w.law)
        .replace("@BUILD@", &w.build)
        .replace("@CMD@", &w.cmd)
        .replace("@CONFIG@", w.config)
        .replace("@SUITE@", w.suite)
}

fn controller(a: &NewControllerArgs, out: &mut dyn Write) -> Result<u8> {
    if let Some(p) = name_problem(&a.name) {
        bail!("`{}` is not a project name: {p}", a.name);
    }
    let root = checkout(a.maglev_root.as_deref())?;
    let parent = a
        .dir
        .canonicalize()
        .with_context(|| format!("--dir {}", a.dir.display()))?;
    for p in [&root, &parent] {
        if p.to_str().is_none_or(|s| s.contains(['"', '\\', '\n'])) {
            bail!(
                "{}: the templates cannot quote this path (not UTF-8, or a quote, backslash or newline in it)",
                p.display()
            );
        }
    }
    let dir = parent.join(&a.name);
    if dir.exists() {
        bail!(
            "{} exists already: choose another name, or remove it",
            dir.display()
        );
    }
    let w = words(a, &dir, &root);
    for (path, template) in files(a.lang, a.machine) {
        let p = dir.join(path);
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        std::fs::write(&p, fill(template, a, &w, &dir, &root))
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if a.lang == Lang::Rust {
        // The project's versions: cargo keeps the entries it needs.
        let lock = root.join("Cargo.lock");
        std::fs::copy(&lock, dir.join("Cargo.lock"))
            .with_context(|| format!("copying {}", lock.display()))?;
    }
    writeln!(out, "wrote {} ({}). Build it:", dir.display(), w.lang)?;
    writeln!(out, "  cd {}", dir.display())?;
    for line in w.build.lines() {
        writeln!(out, "  {line}")?;
    }
    writeln!(out, "Run it:")?;
    writeln!(
        out,
        "  cd {} && maglev run {}--controller-cmd \"{}\"",
        root.display(),
        w.config,
        w.cmd
    )?;
    writeln!(
        out,
        "More (lockstep, replay, soak, evaluate): {}/README.md",
        dir.display()
    )?;
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_names_are_checked() {
        assert_eq!(name_problem("my-law_2"), None);
        assert!(name_problem("").is_some());
        assert!(name_problem("2law").is_some());
        assert!(name_problem("My").is_some());
        assert!(name_problem("a b").is_some());
        assert!(name_problem("../x").is_some());
        assert!(name_problem(&"a".repeat(65)).is_some());
    }

    /// Whether `text` holds an `@WORD@` (a Makefile's `$@` is no placeholder).
    fn placeholder_left(text: &str) -> bool {
        let parts: Vec<&str> = text.split('@').collect();
        parts.len() > 2
            && parts[1..parts.len() - 1]
                .iter()
                .any(|p| !p.is_empty() && p.chars().all(|c| c.is_ascii_uppercase() || c == '_'))
    }

    #[test]
    fn every_placeholder_of_every_template_is_filled() {
        let root = Path::new("/r");
        for lang in [Lang::Python, Lang::Rust, Lang::C] {
            for machine in [MachineArg::Cone, MachineArg::MbMotor] {
                let a = NewControllerArgs {
                    name: "x".into(),
                    lang,
                    machine,
                    dir: ".".into(),
                    maglev_root: None,
                };
                let w = words(&a, Path::new("/d/x"), root);
                for (path, t) in files(lang, machine) {
                    let text = fill(t, &a, &w, Path::new("/d/x"), root);
                    assert!(
                        !placeholder_left(&text),
                        "{lang:?} {machine:?} {path}: {text}"
                    );
                }
            }
        }
    }
}
