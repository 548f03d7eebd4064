//! Termination requests: SIGINT and SIGTERM set a flag that loops poll once per
//! iteration (an atomic load; no allocation, no lock).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set when SIGINT or SIGTERM arrived.
#[derive(Debug, Clone)]
pub struct Termination(Arc<AtomicBool>);

impl Termination {
    /// Registers the handlers (installing them again is harmless).
    pub fn install() -> std::io::Result<Self> {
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
