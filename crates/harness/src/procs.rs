//! Child processes of a run: the commands of the services and of a controller
//! (the built-in or the user's, with the controller environment), spawned with
//! their output appended to a log file, and stopped (SIGINT, then SIGKILL after a
//! grace period).

use std::borrow::Cow;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use maglev_report::run_report::ExitRecord;
use maglev_runtime::config::Mode;

/// A command running this very executable with a service subcommand
/// (`maglev plant`, `maglev controller`, `maglev logger`): one binary carries every
/// service, so `cargo run --bin maglev -- run` needs nothing else built.
pub(crate) fn service_command(service: &str) -> Result<Command> {
    let exe = maglev_exe()?;
    let mut cmd = Command::new(exe);
    cmd.arg(service);
    Ok(cmd)
}

/// The `maglev` executable: this one, or, for a program built from this crate
/// under another name (a benchmark), the `maglev` next to it.
pub fn maglev_exe() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the maglev executable")?;
    if exe.file_stem().is_some_and(|n| n == "maglev") {
        return Ok(exe);
    }
    let sibling = exe.with_file_name("maglev");
    Ok(if sibling.is_file() { sibling } else { exe })
}

/// What a controller process is told through its environment
/// (docs/controllers.md).
pub struct ControllerEnv<'a> {
    /// `MAGLEV_CONFIG`: the resolved run config.
    pub config: &'a Path,
    /// `MAGLEV_NAMESPACE`.
    pub namespace: &'a str,
    /// `MAGLEV_STATS`: where it writes its statistics at exit.
    pub stats: PathBuf,
    /// `MAGLEV_MODE`.
    pub mode: Mode,
    /// `MAGLEV_HIST_DIR`: where its interval logs go; `MAGLEV_MACHINE` is
    /// `machine.json` in it.
    pub hist_dir: &'a Path,
    /// `MAGLEV_NONCE`: what its handshake must carry.
    pub nonce: u64,
    /// `MAGLEV_IOX_DOMAIN`, when it runs in another iceoryx2 domain than the
    /// launcher's (`--via-zenoh`).
    pub domain: Option<&'a str>,
    /// `MAGLEV_CONTROLLER_NAME`: its name in `[[controllers]]`, which names its
    /// command stream.
    pub name: &'a str,
}

/// The command of a controller process: the built-in (`maglev controller`) or a
/// shell command of the user's (`exec`ed, so its pid is the controller's), with the
/// controller environment.
pub fn controller_command(program: Option<&str>, env: &ControllerEnv<'_>) -> Result<Command> {
    let mut cmd = match program {
        Some(c) => {
            let mut cmd = Command::new("sh");
            cmd.arg("-c").arg(format!("exec {c}"));
            cmd
        }
        None => service_command("controller")?,
    };
    cmd.env("MAGLEV_CONFIG", env.config)
        .env("MAGLEV_NAMESPACE", env.namespace)
        .env("MAGLEV_STATS", &env.stats)
        .env("MAGLEV_MODE", env.mode.as_str())
        .env("MAGLEV_HIST_DIR", env.hist_dir)
        .env("MAGLEV_MACHINE", env.hist_dir.join("machine.json"))
        .env("MAGLEV_NONCE", env.nonce.to_string())
        .env(maglev_runtime::controllers::CONTROLLER_NAME_ENV, env.name);
    if let Some(d) = env.domain {
        cmd.env(maglev_runtime::ipc::DOMAIN_ENV, d);
    }
    Ok(cmd)
}

/// A random nonce for the handshake (from the kernel's random source; the clock
/// and process id if that cannot be read).
pub fn random_nonce() -> u64 {
    use std::io::Read;
    let mut b = [0u8; 8];
    let from_kernel = File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut b))
        .is_ok();
    let n = u64::from_le_bytes(b);
    if from_kernel && n != 0 {
        n
    } else {
        maglev_runtime::now_ns() ^ (u64::from(std::process::id()) << 32) | 1
    }
}

/// A service process of the launcher (or of a replay).
pub(crate) struct Proc {
    pub(crate) name: Cow<'static, str>,
    pub(crate) child: Child,
    pub(crate) status: Option<ExitStatus>,
    pub(crate) killed: bool,
}

impl Proc {
    pub(crate) fn poll(&mut self) -> Result<bool> {
        if self.status.is_none() {
            self.status = self.child.try_wait()?;
        }
        Ok(self.status.is_some())
    }

    pub(crate) fn signal(&self, sig: i32) {
        if self.status.is_none()
            && let Ok(pid) = i32::try_from(self.child.id())
        {
            // SAFETY: kill(2) with a pid we spawned and still own (not yet reaped).
            #[allow(unsafe_code)]
            unsafe {
                libc::kill(pid, sig);
            }
        }
    }
}

/// How a service process ended, for launcher.json.
pub(crate) fn exit_record(p: &Proc) -> ExitRecord {
    use std::os::unix::process::ExitStatusExt as _;
    ExitRecord {
        code: p.status.and_then(|s| s.code()),
        signal: p.status.and_then(|s| s.signal()),
        killed: p.killed,
        success: p.status.is_some_and(|s| s.success()),
    }
}

/// [`spawn`] of restart number `n`: the log is appended to, after a separator line.
pub(crate) fn spawn_appending(
    name: impl Into<Cow<'static, str>>,
    cmd: Command,
    dir: &Path,
    placement: Option<maglev_runtime::rt::ChildPlacement>,
    n: usize,
) -> Result<Proc> {
    let name = name.into();
    use std::io::Write as _;
    let path = dir.join(format!("{name}.log"));
    let mut log = maglev_runtime::files::append(&path)?;
    writeln!(log, "\n----- maglev run: restart {n} of the {name} -----")?;
    spawn_logging(name, cmd, log, placement)
}

pub(crate) fn spawn(
    name: impl Into<Cow<'static, str>>,
    cmd: Command,
    dir: &Path,
    placement: Option<maglev_runtime::rt::ChildPlacement>,
) -> Result<Proc> {
    let name = name.into();
    let log = maglev_runtime::files::create(&dir.join(format!("{name}.log")))?;
    spawn_logging(name, cmd, log, placement)
}

pub(crate) fn spawn_logging(
    name: impl Into<Cow<'static, str>>,
    mut cmd: Command,
    log: File,
    placement: Option<maglev_runtime::rt::ChildPlacement>,
) -> Result<Proc> {
    // If the launcher dies (even by SIGKILL), the services get SIGTERM and stop
    // cleanly instead of running on as orphans.
    // PR_SET_PDEATHSIG fires when the *thread* that forked the child ends, so every
    // service (and every restarted controller) is spawned from the launcher's main
    // thread, which lives as long as the launcher.
    let name = name.into();
    let parent = libc::pid_t::try_from(std::process::id()).unwrap_or(0);
    // SAFETY: the closure runs in the forked child before exec and only calls
    // prctl(2), getppid(2), sched_setaffinity(2) and sched_setscheduler(2), which
    // are async-signal-safe, on data prepared before the fork.
    #[allow(unsafe_code)]
    unsafe {
        use std::os::unix::process::CommandExt;
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The launcher died between fork and prctl: no signal will come.
            if libc::getppid() != parent {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            // Core and scheduling of a controller program (sched_setaffinity and
            // sched_setscheduler: async-signal-safe system calls).
            if let Some(p) = &placement {
                p.apply_in_child();
            }
            Ok(())
        });
    }
    let child = cmd
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("starting the {name}"))?;
    Ok(Proc {
        name,
        child,
        status: None,
        killed: false,
    })
}

pub(crate) fn stop(procs: &mut [Proc], grace: Duration) -> Result<()> {
    for p in procs.iter() {
        p.signal(libc::SIGINT);
    }
    let start = Instant::now();
    while start.elapsed() < grace {
        let mut all = true;
        for p in procs.iter_mut() {
            all &= p.poll()?;
        }
        if all {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    for p in procs.iter_mut() {
        if !p.poll()? {
            tracing::warn!("{} did not stop within {:?}: SIGKILL", p.name, grace);
            p.signal(libc::SIGKILL);
            p.killed = true;
            p.status = Some(p.child.wait()?);
        }
    }
    Ok(())
}

/// CPU time used so far by process `pid` and its descendants, s (user + system
/// from `/proc/<pid>/stat`, with its reaped children's, then its live children's
/// recursively); 0 for what cannot be read.
pub fn tree_cpu_s(pid: u32) -> f64 {
    // SAFETY: sysconf(3) has no preconditions.
    #[allow(unsafe_code)]
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    let hz = if hz > 0 { hz as f64 } else { 100.0 };
    tree_ticks(pid, 0) as f64 / hz
}

fn tree_ticks(pid: u32, depth: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // The command name may hold spaces: the fields start after its ')'.
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map(|(_, rest)| rest.split_whitespace().collect())
        .unwrap_or_default();
    // utime, stime, cutime, cstime: fields 14-17, i.e. 11-14 after the name.
    let own: u64 = (11..15)
        .filter_map(|i| fields.get(i).and_then(|v| v.parse::<u64>().ok()))
        .sum();
    if depth >= 8 {
        return own;
    }
    let children = std::fs::read_dir(format!("/proc/{pid}/task"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("children")).ok())
        .flat_map(|c| {
            c.split_whitespace()
                .filter_map(|v| v.parse::<u32>().ok())
                .collect::<Vec<_>>()
        })
        .map(|c| tree_ticks(c, depth + 1))
        .sum::<u64>();
    own + children
}
