//! The host's core registry: which cores the runs of this user hold.
//!
//! A run holds a core by an exclusive lock on `core-<N>.lock` in the registry
//! folder (`/dev/shm/maglev-<uid>/cores`, or `$MAGLEV_CORE_REGISTRY`), for as long
//! as its launcher lives; the kernel releases the lock however the launcher ends,
//! so a crashed run never leaves a core taken.
//!
//! - **Pinned** (realtime's default, or a config's explicit `core`): the run pins
//!   where it is told and takes those cores' locks where it can; a core already
//!   held by another run is named in the placement note (its load will disturb
//!   this run's timing), never refused.
//! - **Unpinned** (lockstep's default: `RtSection::settle`): the run's services may
//!   use every core the launcher may use except those pinned runs hold, so that a
//!   batch of lockstep runs keeps off a realtime run's cores; when the pinned
//!   runs hold them all, every core. Unpinned runs take no lock: the kernel
//!   spreads them. Pinning the two sides of a lockstep hand-off to free cores was
//!   measured on the 2-vCPU development machine and gained nothing over the
//!   kernel's placement (bench/README.md, "What limits lockstep"), so a host of C
//!   cores simply runs C / 2 lockstep runs side by side, the default the
//!   evaluation's parallel runs follow.

use std::fs::File;
use std::io::{Read as _, Seek as _, Write as _};
use std::path::PathBuf;

use anyhow::{Context, Result};
use maglev_report::run_report::PlacementRecord;
use maglev_runtime::config::{Mode, RtSection};

/// The cores a run holds, as long as this value lives.
pub(super) struct Held {
    _locks: Vec<File>,
}

/// The registry folder.
fn registry() -> PathBuf {
    if let Some(d) = std::env::var_os("MAGLEV_CORE_REGISTRY") {
        return PathBuf::from(d);
    }
    use std::os::unix::fs::MetadataExt as _;
    let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
    PathBuf::from(format!("/dev/shm/maglev-{uid}/cores"))
}

/// Tries to take core `core`: the lock, or the holder's pid (`None` if it is a
/// launcher starting now, that has not written it yet).
fn take(core: usize) -> Result<std::result::Result<File, Option<u32>>> {
    let dir = registry();
    // `/dev/shm/maglev-<uid>` itself is gone after a reboot.
    if let Some(parent) = dir.parent().filter(|p| !p.exists()) {
        maglev_runtime::files::private_dir(parent)?;
    }
    maglev_runtime::files::private_dir(&dir)?;
    let path = dir.join(format!("core-{core}.lock"));
    let mut f = maglev_runtime::files::lock_file(&path)?;
    match f.try_lock() {
        Ok(()) => {
            let mine = (|| -> std::io::Result<()> {
                f.set_len(0)?;
                f.rewind()?;
                writeln!(f, "{}", std::process::id())
            })();
            mine.with_context(|| format!("writing {}", path.display()))?;
            Ok(Ok(f))
        }
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = f.read_to_string(&mut holder);
            Ok(Err(holder.trim().parse().ok()))
        }
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("locking {}", path.display()))
        }
    }
}

fn holder_text(core: usize, pid: Option<u32>) -> String {
    match pid {
        Some(p) => format!("core {core} (launcher pid {p})"),
        None => format!("core {core} (a launcher starting now)"),
    }
}

/// Whether another run holds core `core` (a shared lock taken and at once
/// released: it fails only against a holder's exclusive one).
fn held_by_another(core: usize) -> Result<Option<String>> {
    let dir = registry();
    // `/dev/shm/maglev-<uid>` itself is gone after a reboot.
    if let Some(parent) = dir.parent().filter(|p| !p.exists()) {
        maglev_runtime::files::private_dir(parent)?;
    }
    maglev_runtime::files::private_dir(&dir)?;
    let path = dir.join(format!("core-{core}.lock"));
    let mut f = maglev_runtime::files::lock_file(&path)?;
    match f.try_lock_shared() {
        Ok(()) => Ok(None),
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = f.read_to_string(&mut holder);
            Ok(Some(holder_text(core, holder.trim().parse().ok())))
        }
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("locking {}", path.display()))
        }
    }
}

/// Places the run: takes the locks of the cores it pins to, and keeps its
/// unpinned services (lockstep's) off the cores pinned runs hold, by narrowing
/// the launcher's CPU affinity, which its children inherit. Returns the held
/// locks and what was done.
pub(super) fn place(rt: &RtSection, mode: Mode) -> Result<(Held, PlacementRecord)> {
    let mut pinned: Vec<usize> = [
        rt.plant.spec.core,
        rt.controller.spec.core,
        rt.logger.spec.core,
    ]
    .into_iter()
    .flatten()
    .collect();
    pinned.sort_unstable();
    pinned.dedup();
    let mut locks = Vec::new();
    let mut shared = Vec::new();
    for &c in &pinned {
        match take(c)? {
            Ok(f) => locks.push(f),
            Err(pid) => shared.push(holder_text(c, pid)),
        }
    }
    let mut notes = Vec::new();
    if !pinned.is_empty() {
        notes.push(if shared.is_empty() {
            format!("pinned to cores {pinned:?} as configured")
        } else {
            format!(
                "pinned to cores {pinned:?} as configured, shared with another maglev run (its load will disturb this run's timing){}",
                held_by(&shared)
            )
        });
    }
    let unpinned = [
        rt.plant.spec.core,
        rt.controller.spec.core,
        rt.logger.spec.core,
    ]
    .iter()
    .any(Option::is_none);
    if unpinned {
        notes.push(spread(mode)?);
    }
    let how = if pinned.is_empty() {
        "unpinned"
    } else {
        "pinned"
    };
    let rec = PlacementRecord {
        how: how.to_string(),
        cores: pinned,
        note: notes.join("; "),
    };
    Ok((Held { _locks: locks }, rec))
}

/// Narrows the launcher's CPU affinity to the cores no pinned run holds (if any
/// are held and some remain); the placement note of the unpinned services.
fn spread(mode: Mode) -> Result<String> {
    let allowed = maglev_runtime::rt::placement_of(std::process::id()).cpus;
    let mut held = Vec::new();
    let mut free = Vec::new();
    for &c in &allowed {
        match held_by_another(c)? {
            Some(h) => held.push(h),
            None => free.push(c),
        }
    }
    let what = if mode == Mode::Lockstep {
        "unpinned (lockstep)"
    } else {
        "the unpinned services"
    };
    if held.is_empty() {
        return Ok(format!("{what} on any of cores {allowed:?}"));
    }
    if free.is_empty() {
        return Ok(format!(
            "{what} on any of cores {allowed:?}, all held by pinned maglev runs{}",
            held_by(&held)
        ));
    }
    maglev_runtime::rt::restrict_to(&free)
        .with_context(|| format!("keeping the run to the free cores {free:?}"))?;
    Ok(format!(
        "{what} on cores {free:?}, off the cores pinned maglev runs hold{}",
        held_by(&held)
    ))
}

fn held_by(shared: &[String]) -> String {
    if shared.is_empty() {
        String::new()
    } else {
        format!("; held: {}", shared.join(", "))
    }
}
