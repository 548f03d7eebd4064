//! The lockstep hand-off's wake-up call: a waiting side sleeps, the other side
//! rings after it publishes.
//!
//! In lockstep the plant waits for the answer to each frame and the controller
//! waits for each frame. Spinning for them (as both did) costs nothing on an idle
//! host, but on a loaded one every hand-off then waits for a scheduler slice
//! behind every other runnable task. So a waiting side spins for [`SPIN_NS`]
//! (longer than an unloaded hand-off takes: the plant's integration of one period
//! or the controller's answer), then *arms* its word of the bell, polls once more
//! and sleeps on the word (a futex) until the peer rings it, at most
//! [`SLEEP_NS`] at a time. A side that publishes rings its peer's word: one
//! fence and one load when the peer is not asleep, a `futex` wake-up when it is.
//!
//! The bell is a small file of this user's in shared memory,
//! `/dev/shm/maglev-<uid>/<domain>.<namespace>.bell` (mode 0600; `@` for the
//! default domain), opened by whichever side comes first and removed by the
//! plant at its end. Everything here only decides *when* a side looks for its
//! sample, never what it does with it: a peer that never rings (a controller in
//! a language whose SDK does not) costs at most [`SLEEP_NS`] per hand-off, and a
//! stray write to the file by a process of the same user causes an early or a
//! late look, nothing else.
//!
//! Protocol (Dekker's, with sequentially consistent fences on both sides): the
//! waiter stores 1 into its word, then polls its queue, then sleeps while the
//! word is still 1; the ringer publishes, then loads the word and, when it is 1,
//! swaps in 0 and wakes the sleeper. Either the waiter's poll sees the sample or
//! the ringer sees the 1: no wake-up is lost.

use std::fs::File;
use std::os::fd::AsRawFd as _;
use std::os::unix::fs::MetadataExt as _;
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, Ordering, fence};

/// How long a waiting side spins before it sleeps, ns: well over an unloaded
/// hand-off (a few µs on this project's reference machine), so that an idle
/// host never sleeps.
pub const SPIN_NS: u64 = 50_000;
/// The longest single sleep, ns: what a hand-off costs at most when the peer
/// does not ring.
pub const SLEEP_NS: u64 = 1_000_000;
/// The bell's size: one word per [`Side`], with room for more.
const LEN: usize = 64;

/// Who waits on a word of the bell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
pub enum Side {
    /// The plant, for a command (rung by the controller, or the bridge that
    /// publishes commands).
    Plant = 0,
    /// The controller, for a sensor frame (rung by the plant, or the bridge that
    /// publishes frames).
    Controller = 1,
}

/// The bell could not be opened.
#[derive(Debug, thiserror::Error)]
#[error("the lockstep doorbell {}: {message}", path.display())]
pub struct DoorbellError {
    /// The file.
    pub path: PathBuf,
    /// Why.
    pub message: String,
}

/// An open bell (see the module documentation).
#[derive(Debug)]
pub struct Doorbell {
    words: NonNull<AtomicU32>,
    path: PathBuf,
    _file: File,
}

#[allow(unsafe_code)]
// SAFETY: `words` points into a MAP_SHARED mapping owned by this value and
// touched only through `AtomicU32`, which is Sync.
unsafe impl Send for Doorbell {}
#[allow(unsafe_code)]
// SAFETY: as for Send: every access is atomic.
unsafe impl Sync for Doorbell {}

/// The bell's path for `namespace` in the iceoryx2 `domain` (None: the default).
pub fn path(domain: Option<&str>, namespace: &str) -> PathBuf {
    let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
    Path::new("/dev/shm")
        .join(format!("maglev-{uid}"))
        .join(format!("{}.{namespace}.bell", domain.unwrap_or("@")))
}

impl Doorbell {
    /// Opens (creating it if absent) the bell of `namespace` in this process's
    /// iceoryx2 domain. A file that is a symbolic link, not this user's, open to
    /// others or of another size is refused.
    pub fn open(namespace: &str) -> Result<Self, DoorbellError> {
        let domain = crate::ipc::domain().ok().flatten();
        Self::open_at(&path(domain.as_deref(), namespace))
    }

    /// [`Doorbell::open`] at `path`.
    pub fn open_at(path: &Path) -> Result<Self, DoorbellError> {
        let err = |message: String| DoorbellError {
            path: path.to_path_buf(),
            message,
        };
        if let Some(dir) = path.parent() {
            crate::files::private_dir(dir).map_err(|e| err(e.to_string()))?;
        }
        // Read-write, created 0600, never truncated, a link refused.
        let file = crate::files::lock_file(path).map_err(|e| err(e.to_string()))?;
        let m = file.metadata().map_err(|e| err(e.to_string()))?;
        let me = std::fs::metadata("/proc/self").map_or(u32::MAX, |m| m.uid());
        if !m.is_file() || m.uid() != me || m.mode() & 0o077 != 0 {
            return Err(err(format!(
                "a regular file of this user's alone was expected (uid {}, mode {:o})",
                m.uid(),
                m.mode() & 0o777
            )));
        }
        // Two sides creating it at once both set the same length.
        if m.len() != LEN as u64 {
            if m.len() != 0 {
                return Err(err(format!("{} bytes, {LEN} expected", m.len())));
            }
            file.set_len(LEN as u64).map_err(|e| err(e.to_string()))?;
        }
        // SAFETY: maps LEN bytes of a file of LEN bytes, shared, read-write; the
        // kernel picks the address. The result is checked before use.
        #[allow(unsafe_code)]
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                LEN,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(err(std::io::Error::last_os_error().to_string()));
        }
        let words =
            NonNull::new(p.cast::<AtomicU32>()).ok_or_else(|| err("mmap gave null".into()))?;
        Ok(Doorbell {
            words,
            path: path.to_path_buf(),
            _file: file,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn word(&self, side: Side) -> &AtomicU32 {
        // SAFETY: the mapping holds LEN / 4 page-aligned words, of which `side`
        // indexes one of the first two; it lives as long as `self`.
        #[allow(unsafe_code)]
        unsafe {
            self.words.add(side as usize).as_ref()
        }
    }

    /// Says that `side` is about to sleep: call, poll once more, then
    /// [`Doorbell::sleep`] if the poll found nothing (or [`Doorbell::disarm`]).
    #[inline]
    pub fn arm(&self, side: Side) {
        self.word(side).store(1, Ordering::SeqCst);
        fence(Ordering::SeqCst);
    }

    /// Not sleeping after all (the poll after [`Doorbell::arm`] found the sample).
    #[inline]
    pub fn disarm(&self, side: Side) {
        self.word(side).store(0, Ordering::Relaxed);
    }

    /// Sleeps while `side`'s word is armed, at most `max_ns` (a ring, a signal or
    /// the time ends it), then disarms.
    pub fn sleep(&self, side: Side, max_ns: u64) {
        let w = self.word(side);
        let ts = libc::timespec {
            tv_sec: (max_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (max_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: FUTEX_WAIT on a word of a live shared mapping, with a relative
        // timeout on the stack; it returns at once if the word is no longer 1.
        #[allow(unsafe_code)]
        unsafe {
            libc::syscall(
                libc::SYS_futex,
                w.as_ptr(),
                libc::FUTEX_WAIT,
                1u32,
                &raw const ts,
            );
        }
        w.store(0, Ordering::Relaxed);
    }

    /// Wakes `side` if it sleeps: call after publishing what it waits for. One
    /// fence and one load when it does not.
    #[inline]
    pub fn ring(&self, side: Side) {
        fence(Ordering::SeqCst);
        let w = self.word(side);
        if w.load(Ordering::Relaxed) == 1 && w.swap(0, Ordering::SeqCst) == 1 {
            // SAFETY: FUTEX_WAKE on a word of a live shared mapping.
            #[allow(unsafe_code)]
            unsafe {
                libc::syscall(libc::SYS_futex, w.as_ptr(), libc::FUTEX_WAKE, i32::MAX);
            }
        }
    }

    /// Removes the file (the plant, at its end); the mapping stays valid.
    pub fn remove(&self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

impl Drop for Doorbell {
    fn drop(&mut self) {
        // SAFETY: unmaps the LEN bytes mapped in `open_at`; no reference into
        // them outlives `self`.
        #[allow(unsafe_code)]
        unsafe {
            libc::munmap(self.words.as_ptr().cast(), LEN);
        }
    }
}

/// Removes the bells of `domain` (a domain made for one run, once its processes
/// have ended: on a remote side no plant removes them); returns how many.
pub fn remove_domain(domain: &str) -> usize {
    let bell = path(Some(domain), "x");
    bell.parent().map_or(0, |dir| {
        crate::files::remove_matching(dir, &format!("{domain}."), ".bell")
    })
}

/// One side's waits for its peer's samples: spin, then sleep on the bell.
///
/// A wait loop polls; after a poll that found nothing it asks [`Waiter::spin`]
/// (spin on within [`SPIN_NS`] of the wait's start), else it calls
/// [`Waiter::arm`], polls once more, and [`Waiter::disarm`]s if that found the
/// sample or [`Waiter::sleep`]s if not.
#[derive(Debug)]
pub struct Waiter {
    bell: Option<Doorbell>,
    side: Side,
    /// Sleeps taken (a figure: an unloaded run takes none).
    pub sleeps: u64,
}

impl Waiter {
    /// Waits as `side` on `bell` (None: no bell could be opened; the waiter then
    /// naps [`NAP_NS`] instead of sleeping until rung).
    pub fn new(bell: Option<Doorbell>, side: Side) -> Self {
        Waiter {
            bell,
            side,
            sleeps: 0,
        }
    }

    /// `service`'s waiter as `side` for `run`: in lockstep on the namespace's
    /// bell (without one, naps between polls, and says so in the log); in
    /// realtime none (the clock paces the loops).
    pub fn for_run(run: &crate::RunSection, side: Side, service: &str) -> Self {
        let bell = match run.mode {
            crate::Mode::Realtime => None,
            crate::Mode::Lockstep => Doorbell::open(&run.namespace)
                .inspect_err(|e| {
                    tracing::warn!("{service}: {e}; waiting by napping between polls instead");
                })
                .ok(),
        };
        Waiter::new(bell, side)
    }

    /// The bell, if one could be opened.
    pub fn bell(&self) -> Option<&Doorbell> {
        self.bell.as_ref()
    }

    /// Whether a wait that began at `since_ns` is still within its spin (then it
    /// has spun once).
    #[inline]
    pub fn spin(&self, since_ns: u64) -> bool {
        if crate::now_ns().saturating_sub(since_ns) < SPIN_NS {
            std::hint::spin_loop();
            true
        } else {
            false
        }
    }

    /// About to sleep: poll once more after this.
    #[inline]
    pub fn arm(&self) {
        if let Some(b) = &self.bell {
            b.arm(self.side);
        }
    }

    /// The poll after [`Waiter::arm`] found the sample.
    #[inline]
    pub fn disarm(&self) {
        if let Some(b) = &self.bell {
            b.disarm(self.side);
        }
    }

    /// Sleeps until rung, at most [`SLEEP_NS`] (without a bell: [`NAP_NS`]).
    pub fn sleep(&mut self) {
        self.sleeps += 1;
        match &self.bell {
            Some(b) => b.sleep(self.side, SLEEP_NS),
            None => crate::clock::sleep_until_ns(crate::now_ns() + NAP_NS),
        }
    }

    /// Rings the peer `side` (after publishing what it waits for).
    #[inline]
    pub fn ring(&self, side: Side) {
        if let Some(b) = &self.bell {
            b.ring(side);
        }
    }
}

/// Without a bell: the nap between two polls once the spin is over, ns.
pub const NAP_NS: u64 = 20_000;

#[cfg(test)]
mod tests {
    use super::*;

    fn bell_in(dir: &Path) -> Doorbell {
        assert!(std::fs::create_dir_all(dir).is_ok());
        let d = dir.join("bells");
        match Doorbell::open_at(&d.join("t.ns.bell")) {
            Ok(b) => b,
            Err(e) => unreachable!("{e}"),
        }
    }

    #[test]
    fn a_ring_wakes_a_sleeper_at_once_and_a_ring_before_the_sleep_is_not_lost() {
        let tmp = std::env::temp_dir().join(format!("maglev-bell-{}", std::process::id()));
        let bell = std::sync::Arc::new(bell_in(&tmp));
        // A ring between arm and sleep: the sleep returns at once (word no longer 1).
        bell.arm(Side::Plant);
        bell.ring(Side::Plant);
        let t0 = std::time::Instant::now();
        bell.sleep(Side::Plant, 60_000_000_000);
        assert!(t0.elapsed() < std::time::Duration::from_secs(30));
        // A sleeper in another thread is woken by a ring from this one.
        let b2 = std::sync::Arc::clone(&bell);
        let sleeper = std::thread::spawn(move || {
            b2.arm(Side::Controller);
            b2.sleep(Side::Controller, 60_000_000_000);
        });
        while bell.word(Side::Controller).load(Ordering::SeqCst) != 1 {
            std::thread::yield_now();
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
        bell.ring(Side::Controller);
        assert!(sleeper.join().is_ok());
        assert!(t0.elapsed() < std::time::Duration::from_secs(30));
        assert_eq!(bell.word(Side::Controller).load(Ordering::SeqCst), 0);
        bell.remove();
        let _ = std::fs::remove_dir_all(&tmp);
    }

    #[test]
    fn a_link_or_a_file_of_another_size_is_refused() {
        let tmp = std::env::temp_dir().join(format!("maglev-bell-bad-{}", std::process::id()));
        let d = tmp.join("bells");
        assert!(std::fs::create_dir_all(&tmp).is_ok());
        assert!(crate::files::private_dir(&d).is_ok());
        let odd = d.join("odd.bell");
        assert!(std::fs::write(&odd, b"12345").is_ok());
        assert!(
            std::fs::set_permissions(&odd, std::os::unix::fs::PermissionsExt::from_mode(0o600))
                .is_ok()
        );
        let e = Doorbell::open_at(&odd)
            .map(|_| ())
            .err()
            .map(|e| e.to_string());
        assert!(e.as_deref().is_some_and(|e| e.contains("5 bytes")), "{e:?}");
        let link = d.join("link.bell");
        assert!(std::os::unix::fs::symlink(&odd, &link).is_ok());
        assert!(Doorbell::open_at(&link).is_err());
        let _ = std::fs::remove_dir_all(&tmp);
    }
}
