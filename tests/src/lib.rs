//! # maglev-e2e: support for the end-to-end tests
//!
//! The tests in `e2e/` spawn the real binaries from the workspace's target folder
//! (`tests/run` builds them first), each with a hard
//! timeout so that a hanging binary fails the test instead of hanging CI, and each
//! with a unique name (namespace, output folder) so tests never collide.

pub mod rogue;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// What a finished binary left.
#[derive(Debug)]
pub struct Finished {
    /// Exit status.
    pub status: ExitStatus,
    /// Everything written to stdout.
    pub stdout: String,
    /// Everything written to stderr.
    pub stderr: String,
}

/// Errors of the test support.
#[derive(Debug)]
pub enum E2eError {
    /// The binary is not built.
    MissingBinary(PathBuf),
    /// Spawning or waiting failed.
    Io(std::io::Error),
    /// The Python environment of the tests is missing.
    NoPython(String),
    /// The binary ran past its timeout and was killed.
    Timeout {
        /// The command line.
        command: String,
        /// The timeout.
        after: Duration,
    },
}

impl std::fmt::Display for E2eError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            E2eError::MissingBinary(p) => write!(
                f,
                "{} is not built: run the tests with `tests/run` (it builds the binaries first)",
                p.display()
            ),
            E2eError::Io(e) => write!(f, "{e}"),
            E2eError::NoPython(why) => write!(
                f,
                "{why}: run the tests with `tests/run`, which creates the Python environment they need"
            ),
            E2eError::Timeout { command, after } => {
                write!(f, "`{command}` still running after {after:?}: killed")
            }
        }
    }
}

impl std::error::Error for E2eError {}

impl From<std::io::Error> for E2eError {
    fn from(e: std::io::Error) -> Self {
        E2eError::Io(e)
    }
}

/// The folder holding the workspace's binaries: `$MAGLEV_BIN_DIR`, else the profile
/// folder this test executable was built into (`target/<profile>/deps/..`).
pub fn bin_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("MAGLEV_BIN_DIR") {
        return PathBuf::from(d);
    }
    let exe = std::env::current_exe().unwrap_or_default();
    let deps = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    deps.parent().map(Path::to_path_buf).unwrap_or(deps)
}

/// Path of the workspace binary `name`, if built.
pub fn binary(name: &str) -> Result<PathBuf, E2eError> {
    let p = bin_dir().join(name);
    if p.is_file() {
        Ok(p)
    } else {
        Err(E2eError::MissingBinary(p))
    }
}

/// The Python interpreter of the test environment: `$MAGLEV_PYTHON`, which
/// `tests/run` sets to its virtual environment (with the `mcap`, `hdrhistogram` and
/// `iceoryx2` packages and the project's SDK installed).
pub fn python() -> Result<PathBuf, E2eError> {
    match std::env::var_os("MAGLEV_PYTHON") {
        Some(p) if Path::new(&p).is_file() => Ok(PathBuf::from(p)),
        Some(p) => Err(E2eError::NoPython(format!(
            "MAGLEV_PYTHON={} does not exist",
            Path::new(&p).display()
        ))),
        None => Err(E2eError::NoPython("MAGLEV_PYTHON is not set".to_string())),
    }
}

/// A `--controller-cmd` running the repository's Python `script` with the test
/// environment's interpreter (quoted for `sh`).
pub fn python_cmd(script: &str) -> Result<String, E2eError> {
    Ok(format!(
        "'{}' '{}'",
        python()?.display(),
        repo_root().join(script).display()
    ))
}

/// `tests/python/foreign.py ARGS…`, a same-user process outside the run (the
/// probe of the trust tests), in the iceoryx2 domain `domain` if given; its stdout
/// piped (it prints one JSON line of what it sent), its stderr inherited.
pub fn foreign_probe(args: &[&str], domain: Option<&str>) -> Result<std::process::Child, E2eError> {
    let mut c = std::process::Command::new(python()?);
    c.arg(repo_root().join("tests/python/foreign.py"))
        .args(args)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit());
    if let Some(d) = domain {
        c.env("MAGLEV_IOX_DOMAIN", d);
    }
    Ok(c.spawn()?)
}

/// What a `foreign.py` probe said it sent (its JSON line), once it ended.
pub fn probe_sent(probe: std::process::Child) -> Result<serde_json::Value, E2eError> {
    let out = probe.wait_with_output()?;
    serde_json::from_slice(&out.stdout).map_err(|e| {
        E2eError::Io(std::io::Error::other(format!(
            "the probe printed no JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )))
    })
}

/// What a `foreign.py` probe said it sent (its JSON line), without waiting for it
/// to end (a `forge` probe stays until the run's frames stop).
pub fn probe_said(probe: &mut std::process::Child) -> Result<serde_json::Value, E2eError> {
    use std::io::BufRead;
    let out = probe
        .stdout
        .take()
        .ok_or_else(|| E2eError::Io(std::io::Error::other("the probe's stdout is not piped")))?;
    let mut line = String::new();
    std::io::BufReader::new(out).read_line(&mut line)?;
    serde_json::from_str(&line).map_err(|e| {
        E2eError::Io(std::io::Error::other(format!(
            "the probe printed no JSON ({e}): {line}"
        )))
    })
}

/// Runs `attempt` (a run of the given `--duration`, in seconds, with a
/// `foreign.py forge` probe beside it, returning the run and what the probe sent)
/// until the probe acted while the run went on: at most three times, with runs of
/// 0.5 s, 2 s and 8 s. A probe that comes too late (the run ended first: a loaded
/// host, the probe being a Python process that starts beside the run) says so with
/// `"run_went_on": false`; that is no verdict on the run, so a longer one is tried.
/// An error if in none of the three the forgeries were sent during the run.
pub fn while_forging<R>(
    mut attempt: impl FnMut(&str) -> (R, serde_json::Value),
) -> Result<(R, serde_json::Value), E2eError> {
    let mut late = Vec::new();
    for duration in ["0.5", "2", "8"] {
        let (r, sent) = attempt(duration);
        if sent["run_went_on"] == serde_json::Value::Bool(true) {
            return Ok((r, sent));
        }
        late.push(sent);
    }
    Err(E2eError::Io(std::io::Error::other(format!(
        "the forgeries came after the run's end three times (the host is too loaded for this test): {late:?}"
    ))))
}

/// The repository root (where `deploy/` is).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// A name unique to this test process and call: `<prefix>-<pid>-<n>`.
pub fn unique(prefix: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "{prefix}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A fresh, empty scratch folder under the target folder.
pub fn scratch_dir(prefix: &str) -> Result<PathBuf, E2eError> {
    let d = bin_dir().join("e2e-scratch").join(unique(prefix));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}

/// A config file `dir/run.toml` (the path, as a string): the dynamic-environment
/// scenario with `run_keys` in its `[run]` table (a later table may follow them).
pub fn run_config(dir: &std::path::Path, run_keys: &str) -> Result<String, E2eError> {
    let p = dir.join("run.toml");
    std::fs::write(
        &p,
        format!("scenario = \"dynamic-environment\"\n[run]\n{run_keys}"),
    )?;
    Ok(p.to_string_lossy().into_owned())
}

/// A run config (the path, as a string) whose recording has many small chunks
/// (16 KiB), so that a recording cut anywhere keeps complete, checked chunks
/// before the cut (the report and replay use only those). The logger polls every
/// 50 µs, so that even a lockstep run far faster than real time is recorded with
/// its streams interleaved tick by tick (polled every 1 ms, a short lockstep run
/// can be drained in one pass: all its frames, then all its commands, then the
/// truth, and a cut then holds frames only).
pub fn small_chunks_config() -> Result<String, E2eError> {
    let p = scratch_dir("small-chunks")?.join("small-chunks.toml");
    std::fs::write(
        &p,
        "scenario = \"dynamic-environment\"\n[logger]\nchunk_kib = 16\npoll_us = 50\n",
    )?;
    Ok(p.to_string_lossy().into_owned())
}

/// Runs workspace binary `name` with `args` in the repository root, killing it after
/// `timeout`.
pub fn run(name: &str, args: &[&str], timeout: Duration) -> Result<Finished, E2eError> {
    run_with_env(name, args, &[], timeout)
}

/// [`run`] with extra environment variables for the child (and its children).
pub fn run_with_env(
    name: &str,
    args: &[&str],
    env: &[(&str, &str)],
    timeout: Duration,
) -> Result<Finished, E2eError> {
    run_program(&binary(name)?, args, env, timeout)
}

/// Runs any program (`unshare`, `sh`) like [`run_with_env`], with a hard timeout.
pub fn run_program(
    bin: &Path,
    args: &[&str],
    env: &[(&str, &str)],
    timeout: Duration,
) -> Result<Finished, E2eError> {
    let mut child = Command::new(bin)
        .args(args)
        .envs(env.iter().copied())
        .current_dir(repo_root())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?;
    // Drain the pipes on threads so a chatty child never blocks on a full pipe.
    let mut out = child.stdout.take();
    let mut err = child.stderr.take();
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(o) = out.as_mut() {
            let _ = o.read_to_string(&mut s);
        }
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(e) = err.as_mut() {
            let _ = e.read_to_string(&mut s);
        }
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait()? {
            break st;
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            return Err(E2eError::Timeout {
                command: format!("{} {}", bin.display(), args.join(" ")),
                after: timeout,
            });
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    Ok(Finished {
        status,
        stdout: t_out.join().unwrap_or_default(),
        stderr: t_err.join().unwrap_or_default(),
    })
}

/// `maglev run --json ARGS` in a fresh output folder and iceoryx2 namespace (both
/// named after `prefix`), with a hard timeout: the run's `report.json` with
/// `run_dir` added, and the exit code (-1 if killed by a signal).
pub fn maglev_run(prefix: &str, args: &[&str]) -> Result<(serde_json::Value, i32), E2eError> {
    maglev_run_with_env(prefix, args, &[])
}

/// [`maglev_run`] with extra environment variables for the launcher and its services.
pub fn maglev_run_with_env(
    prefix: &str,
    args: &[&str],
    env: &[(&str, &str)],
) -> Result<(serde_json::Value, i32), E2eError> {
    let dir = scratch_dir(prefix)?;
    let ns = unique(&format!("e2e-{prefix}"));
    let d = dir.to_string_lossy().to_string();
    let mut full = vec!["run", "--json", "--out", &d, "--namespace", &ns];
    full.extend_from_slice(args);
    let out = run_with_env("maglev", &full, env, Duration::from_secs(120))?;
    let text = std::fs::read_to_string(dir.join("report.json")).map_err(|e| {
        E2eError::Io(std::io::Error::other(format!(
            "no report.json ({e}); stderr:\n{}",
            out.stderr
        )))
    })?;
    let mut report: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| E2eError::Io(std::io::Error::other(e)))?;
    report["run_dir"] = serde_json::Value::String(d);
    Ok((report, out.status.code().unwrap_or(-1)))
}

/// A run report with no foreign sample on any stream and no refused
/// announcement: nothing of an intruder reached the run.
pub fn assert_nothing_foreign(r: &serde_json::Value) {
    assert!(
        r["foreign_samples"]
            .as_object()
            .is_some_and(|m| m.values().all(|v| v == 0)),
        "foreign samples: {r:#}"
    );
    assert!(
        r["controller"]["refused"]
            .as_array()
            .is_none_or(|v| v.is_empty()),
        "refused announcements: {r:#}"
    );
}

/// The log of `service` in the folder of a run report (empty if missing).
pub fn run_log(report: &serde_json::Value, service: &str) -> String {
    let dir = Path::new(report["run_dir"].as_str().unwrap_or_default());
    std::fs::read_to_string(dir.join(format!("{service}.log"))).unwrap_or_default()
}

/// The services' logs of a run, for failure messages.
pub fn run_logs(report: &serde_json::Value) -> String {
    ["plant", "controller", "logger"]
        .iter()
        .map(|s| format!("--- {s}.log\n{}", run_log(report, s)))
        .collect()
}

/// Whether no iceoryx2 service of namespace `ns` is left (`maglev ipc list`); the
/// list if some are.
pub fn services_left(ns: &str) -> Result<Option<String>, E2eError> {
    let out = run(
        "maglev",
        &["ipc", "list", "--namespace", ns],
        Duration::from_secs(30),
    )?;
    Ok(if out.status.success() && out.stdout.trim().is_empty() {
        None
    } else {
        Some(out.stdout)
    })
}

/// A C (`.c`) or C++ (`.cpp`) controller of the repository, `source`, compiled
/// against `sdk/c` and the workspace's `libmaglev_c.so` (`tests/run` builds it)
/// into a scratch folder: the executable's path. Compiled as the examples say,
/// with every warning an error and no contraction into fused multiply-adds (so
/// that a port of a Rust law is bit-exact); `defines` are `-D` flags.
pub fn compile_controller(source: &str, defines: &[&str]) -> Result<PathBuf, E2eError> {
    let lib = bin_dir().join("libmaglev_c.so");
    if !lib.is_file() {
        return Err(E2eError::MissingBinary(lib));
    }
    let src = repo_root().join(source);
    let cpp = source.ends_with(".cpp");
    let stem = src
        .file_stem()
        .map_or_else(|| "controller".into(), |s| s.to_string_lossy().into_owned());
    let out = scratch_dir(&format!("cc-{stem}"))?.join(&stem);
    let (compiler, std) = if cpp {
        ("c++", "-std=c++17")
    } else {
        ("cc", "-std=c99")
    };
    let mut args: Vec<String> = [
        std,
        "-O2",
        "-ffp-contract=off",
        "-Wall",
        "-Wextra",
        "-Werror",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(defines.iter().map(|d| format!("-D{d}")));
    args.push(format!("-I{}", repo_root().join("sdk/c").display()));
    args.push(src.display().to_string());
    args.push(format!("-L{}", bin_dir().display()));
    args.push("-lmaglev_c".into());
    args.push(format!("-Wl,-rpath,{}", bin_dir().display()));
    args.extend([
        "-lm".to_string(),
        "-o".to_string(),
        out.display().to_string(),
    ]);
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let done = run_program(Path::new(compiler), &argv, &[], Duration::from_secs(120))?;
    if !done.status.success() {
        return Err(E2eError::Io(std::io::Error::other(format!(
            "{compiler} {}: {}{}",
            args.join(" "),
            done.stdout,
            done.stderr
        ))));
    }
    Ok(out)
}
