//! A watchdog on another process: a thread that blocks on the process's pidfd and
//! raises a flag the moment the process exits.
//!
//! Controller and logger watch the plant this way. A pidfd becomes readable when
//! its process terminates (at exit, before it is reaped), so a death is seen within
//! the thread's wake-up latency, with no polling of the iceoryx2 node list and
//! nothing added to the service's loop but one relaxed atomic load. A stopped
//! process (SIGSTOP) is not a dead one: the pidfd stays quiet and the flag down.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use crate::clock::now_ns;

/// How often the watchdog thread checks whether it should end, ms.
const RECHECK_MS: i32 = 100;

#[derive(Debug, Default)]
struct Shared {
    /// `CLOCK_MONOTONIC` ns when the death was seen; 0 while the process lives.
    died_at_ns: AtomicU64,
    /// Set by [`ProcessWatch`]'s drop: the thread ends.
    done: AtomicBool,
}

/// Watches one process from a background thread.
#[derive(Debug)]
pub struct ProcessWatch {
    pid: u32,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

/// Why a process cannot be watched.
#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    /// `pidfd_open` failed (no such process, or a kernel older than 5.3).
    #[error("cannot watch process {pid}: pidfd_open: {source}")]
    Open {
        /// The process.
        pid: u32,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// The thread could not be started.
    #[error("cannot start the watchdog thread: {0}")]
    Thread(std::io::Error),
}

fn pidfd_open(pid: u32) -> std::io::Result<i32> {
    let p =
        libc::pid_t::try_from(pid).map_err(|_| std::io::Error::from_raw_os_error(libc::ESRCH))?;
    // SAFETY: pidfd_open takes a pid and flags, no pointers; it returns a new fd or -1.
    #[allow(unsafe_code)]
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, p, 0) };
    if fd < 0 {
        Err(std::io::Error::last_os_error())
    } else {
        i32::try_from(fd).map_err(|_| std::io::Error::from_raw_os_error(libc::EBADF))
    }
}

/// Makes the calling thread SCHED_OTHER: a thread spawned by a SCHED_FIFO thread
/// inherits its policy, and the watchdog must never compete with the loop.
fn become_normal() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is a valid sched_param; pid 0 means the calling thread.
    #[allow(unsafe_code)]
    let _ = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
}

impl ProcessWatch {
    /// Starts watching process `pid`; `name` names the thread (`watch-plant`).
    pub fn start(pid: u32, name: &str) -> Result<Self, WatchError> {
        let fd = pidfd_open(pid).map_err(|source| WatchError::Open { pid, source })?;
        let shared = Arc::new(Shared::default());
        let s = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || {
                become_normal();
                let mut pfd = libc::pollfd {
                    fd,
                    events: libc::POLLIN,
                    revents: 0,
                };
                while !s.done.load(Ordering::Relaxed) {
                    // SAFETY: `pfd` is one valid pollfd; the count passed is 1.
                    #[allow(unsafe_code)]
                    let rc = unsafe { libc::poll(&mut pfd, 1, RECHECK_MS) };
                    if rc > 0 && pfd.revents != 0 {
                        s.died_at_ns.store(now_ns().max(1), Ordering::Release);
                        break;
                    }
                }
                // SAFETY: `fd` is the pidfd this thread owns; closed once, here.
                #[allow(unsafe_code)]
                let _ = unsafe { libc::close(fd) };
            })
            .map_err(WatchError::Thread)?;
        Ok(ProcessWatch {
            pid,
            shared,
            thread: Some(thread),
        })
    }

    /// The watched process.
    pub fn pid(&self) -> u32 {
        self.pid
    }

    /// `CLOCK_MONOTONIC` ns at which the process was seen to die, if it did.
    #[inline]
    pub fn died_at_ns(&self) -> Option<u64> {
        match self.shared.died_at_ns.load(Ordering::Acquire) {
            0 => None,
            t => Some(t),
        }
    }

    /// When the death was seen, as Unix time in seconds (for comparing with an
    /// outside observer's clock), if it was.
    pub fn died_at_unix_s(&self) -> Option<f64> {
        let at = self.died_at_ns()?;
        let ago_ns = now_ns().saturating_sub(at);
        let unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .ok()?
            .as_secs_f64();
        Some(unix - ago_ns as f64 * 1e-9)
    }

    /// Whether the process has died.
    #[inline]
    pub fn dead(&self) -> bool {
        self.shared.died_at_ns.load(Ordering::Relaxed) != 0
    }
}

impl Drop for ProcessWatch {
    fn drop(&mut self) {
        self.shared.done.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts watching the process that publishes on stream factory `f` (the plant, for
/// the sensor stream); `who` names the watching service in messages. `None` while
/// the stream has no publisher yet, or if the process cannot be watched (said once
/// by the caller's retry policy: a warning here).
pub fn watch_publisher<T: crate::ipc::Payload>(
    f: &crate::ipc::Factory<T>,
    who: &str,
) -> Option<ProcessWatch> {
    let pid = crate::ipc::publisher_pid(f)?;
    match ProcessWatch::start(pid, "watch-plant") {
        Ok(w) => {
            tracing::info!("{who}: watching the plant (pid {pid}) for its death");
            Some(w)
        }
        Err(e) => {
            tracing::warn!("{who}: {e}; a dead plant will only be seen by the launcher");
            None
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

    use super::*;
    use std::time::{Duration, Instant};

    fn wait_for(w: &ProcessWatch, limit: Duration) -> bool {
        let start = Instant::now();
        while start.elapsed() < limit {
            if w.dead() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        w.dead()
    }

    #[test]
    fn a_stopped_process_is_alive_and_a_killed_one_dead() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let w = ProcessWatch::start(child.id(), "watch-test").unwrap();
        assert!(!w.dead());
        let pid = libc::pid_t::try_from(child.id()).unwrap();
        // SAFETY: signalling our own child.
        #[allow(unsafe_code)]
        unsafe {
            libc::kill(pid, libc::SIGSTOP);
        }
        assert!(
            !wait_for(&w, Duration::from_millis(300)),
            "SIGSTOP is not death"
        );
        // SAFETY: signalling our own child.
        #[allow(unsafe_code)]
        unsafe {
            libc::kill(pid, libc::SIGCONT);
            libc::kill(pid, libc::SIGKILL);
        }
        // Seen before the child is reaped (a zombie is dead).
        assert!(wait_for(&w, Duration::from_secs(10)), "SIGKILL not seen");
        assert!(w.died_at_ns().is_some());
        child.wait().unwrap();
    }

    #[test]
    fn a_missing_process_cannot_be_watched() {
        let e = ProcessWatch::start(u32::MAX / 2, "watch-none").unwrap_err();
        assert!(e.to_string().contains("pidfd_open"), "{e}");
    }
}
