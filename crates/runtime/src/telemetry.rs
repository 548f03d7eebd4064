//! Loop statistics and events of a service, published over iceoryx2 to the logger
//! (which records them in the run's MCAP). Publishing is a `send_copy` into shared
//! memory: allocation-free and non-blocking, so it may be called from the loop.

use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use maglev_types::{Event, LoopStats, Stream, event_kind};

use crate::clock::now_ns;
use crate::ipc::{Factory, IpcError, Pub, open_existing, publisher};
use crate::rt::RtGrant;

/// Resource usage of this process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Usage {
    /// User CPU time, ns.
    pub user_ns: u64,
    /// System CPU time, ns.
    pub sys_ns: u64,
    /// Peak resident set size, KiB.
    pub max_rss_kib: u64,
    /// Minor page faults (no I/O).
    pub minor_faults: u64,
    /// Major page faults (with I/O).
    pub major_faults: u64,
}

impl Usage {
    /// Writes this usage into the resource fields of `s`.
    pub fn fill(&self, s: &mut LoopStats) {
        s.cpu_user_ns = self.user_ns;
        s.cpu_sys_ns = self.sys_ns;
        s.max_rss_kib = self.max_rss_kib;
        s.minor_faults = self.minor_faults;
        s.major_faults = self.major_faults;
    }
}

/// `getrusage(RUSAGE_SELF)`: a short, non-blocking system call.
pub fn rusage() -> Usage {
    // SAFETY: rusage is plain old data; all-zero is a valid value.
    #[allow(unsafe_code)]
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid, writable rusage for the kernel to fill.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    if rc != 0 {
        return Usage::default();
    }
    let ns = |tv: libc::timeval| tv.tv_sec as u64 * 1_000_000_000 + tv.tv_usec as u64 * 1000;
    Usage {
        user_ns: ns(ru.ru_utime),
        sys_ns: ns(ru.ru_stime),
        max_rss_kib: u64::try_from(ru.ru_maxrss).unwrap_or(0),
        minor_faults: u64::try_from(ru.ru_minflt).unwrap_or(0),
        major_faults: u64::try_from(ru.ru_majflt).unwrap_or(0),
    }
}

/// The stats and events publishers of one service.
pub struct Telemetry {
    service: u32,
    stats: Pub<LoopStats>,
    events: Pub<Event>,
    /// Events that could not be sent (iceoryx2 error); reported at exit.
    pub send_failures: u64,
}

impl Telemetry {
    /// Connects both publishers to the subscribers present now (see
    /// [`crate::ipc::update_connections`]).
    pub fn update_connections(&self) -> Result<(), crate::ipc::IpcError> {
        crate::ipc::update_connections(&self.stats)?;
        crate::ipc::update_connections(&self.events)
    }
}

impl std::fmt::Debug for Telemetry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Telemetry")
            .field("service", &self.service)
            .finish_non_exhaustive()
    }
}

impl Telemetry {
    /// Opens the namespace's stats and events streams, which the plant creates, for
    /// `service` (a `maglev_types::service_id`), waiting for them until `deadline_ns`.
    pub fn open(
        node: &Node<ipc::Service>,
        namespace: &str,
        service: u32,
        deadline_ns: u64,
        stop: &dyn Fn() -> bool,
    ) -> Result<Self, IpcError> {
        let s = open_existing::<LoopStats>(node, namespace, Stream::Stats, deadline_ns, stop)?;
        let e = open_existing::<Event>(node, namespace, Stream::Events, deadline_ns, stop)?;
        Self::with(&s, &e, namespace, service)
    }

    /// Publishers on stats and events streams opened (or created) by the caller.
    pub fn with(
        s: &Factory<LoopStats>,
        e: &Factory<Event>,
        namespace: &str,
        service: u32,
    ) -> Result<Self, IpcError> {
        let role = maglev_types::service_id::name(service);
        Ok(Telemetry {
            service,
            stats: publisher(s, namespace, Stream::Stats, role)?,
            events: publisher(e, namespace, Stream::Events, role)?,
            send_failures: 0,
        })
    }

    /// Publishes an event.
    #[inline]
    pub fn event(&mut self, kind: u32, tick: u64, sim_time_ns: u64, value: f64, a: [u64; 4]) {
        let e = Event {
            service: self.service,
            kind,
            tick,
            sim_time_ns,
            publish_time_ns: now_ns(),
            value,
            a,
        };
        if self.events.send_copy(e).is_err() {
            self.send_failures += 1;
        }
    }

    /// Publishes loop statistics (the service, publish time and resource usage are
    /// filled in).
    #[inline]
    pub fn stats(&mut self, mut s: LoopStats) {
        s.service = self.service;
        s.publish_time_ns = now_ns();
        rusage().fill(&mut s);
        if self.stats.send_copy(s).is_err() {
            self.send_failures += 1;
        }
    }

    /// The start event with the real-time grant, and one event per refusal.
    pub fn started(&mut self, grant: &RtGrant) {
        let sched = u64::from(grant.sched == "fifo");
        let core = grant.core.map_or(u64::MAX, |c| c as u64);
        self.event(
            event_kind::SERVICE_START,
            0,
            0,
            f64::from(std::process::id()),
            [
                core,
                sched,
                u64::from(grant.priority),
                u64::from(grant.mlocked),
            ],
        );
        for r in &grant.refused {
            let what = u64::from(r.request);
            self.event(event_kind::RT_REFUSED, 0, 0, 0.0, [what, 0, 0, 0]);
        }
    }
}
