//! Termination requests: SIGINT and SIGTERM set a flag that loops poll once per
//! iteration (an atomic load; no allocation, no lock).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set when SIGINT or SIGTERM arrived.
#[derive(Debug, Clone)]
pub struct Termination(Arc<AtomicBool>);

/// Unblocks SIGINT and SIGTERM in the calling thread (and so in the threads and
/// processes it starts from now on). A blocked signal mask is inherited through
/// `exec`: a Ray worker blocks SIGINT, so a `maglev` started by a Ray task, and
/// every process it started, ignored the SIGINT that stops a service, and each
/// case waited out the 2 s grace before its SIGKILL.
pub fn unblock_termination_signals() -> std::io::Result<()> {
    // SAFETY: the set is initialised by sigemptyset before use, the pointers are
    // to locals that outlive the calls, and pthread_sigmask only changes this
    // thread's signal mask (no old mask is asked for: null is allowed).
    #[allow(unsafe_code)]
    let rc = unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, std::ptr::null_mut())
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::from_raw_os_error(rc))
    }
}

impl Termination {
    /// Unblocks the signals ([`unblock_termination_signals`]) and registers the
    /// handlers (installing them again is harmless).
    pub fn install() -> std::io::Result<Self> {
        unblock_termination_signals()?;
        let flag = Arc::new(AtomicBool::new(false));
        signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&flag))?;
        signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&flag))?;
        Ok(Termination(flag))
    }

    /// Whether termination was requested.
    #[inline]
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Requests termination from inside the process.
    pub fn request(&self) {
        self.0.store(true, Ordering::Relaxed);
    }
}
