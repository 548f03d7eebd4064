//! Real-time setup of a service thread: core pinning, SCHED_FIFO, mlockall, stack
//! prefault, timer slack, and a CPU wake-up latency request (PM QoS,
//! `/dev/cpu_dma_latency`, as cyclictest makes). Every step is attempted; what was granted and what was
//! refused (with the OS's reason) is returned and logged loudly, and with
//! `require` any refusal is an error.

use maglev_types::rt_request;
use serde::{Deserialize, Serialize};

/// What a service asks for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RtSpec {
    /// CPU core to pin the service thread to, below the machine's CPU count, or
    /// `"none"` to leave it unpinned. Defaults in realtime: plant 0, controller 1,
    /// logger 0; in lockstep `"none"` unless the config sets it
    /// ([`crate::config::RtSection::settle`]).
    #[serde(with = "core_key")]
    pub core: Option<usize>,
    /// SCHED_FIFO priority 1-99; 0 keeps SCHED_OTHER (normal). Defaults: plant and
    /// controller 80, logger 0.
    pub priority: u8,
    /// Lock all current and future memory (mlockall). Default true.
    pub lock_memory: bool,
    /// Stack to prefault, KiB; 0 to 4096 (the threads' stacks are 8 MiB). Default 256.
    pub prefault_stack_kib: usize,
    /// Timer slack, ns (prctl PR_SET_TIMERSLACK); 1 to 10⁹. Default 1.
    pub timer_slack_ns: u64,
    /// Largest CPU wake-up latency to allow, µs, requested through
    /// `/dev/cpu_dma_latency` and held for the life of the process: idle CPUs then
    /// stay out of deep idle states (on a KVM guest, out of halt), which cuts the
    /// wake-up from a sleep or an event from ~25 µs to ~10 µs here, at the price of
    /// idle cores polling. Machine-wide while held. Negative: make no request.
    /// Default 0.
    pub cpu_dma_latency_us: i32,
}

/// `core`: a number, or `"none"` (unpinned), in both directions: an unpinned
/// service stays unpinned through a config written out and read back.
mod core_key {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub(super) fn serialize<S: Serializer>(core: &Option<usize>, s: S) -> Result<S::Ok, S::Error> {
        match core {
            Some(c) => c.serialize(s),
            None => "none".serialize(s),
        }
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<usize>, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Key {
            Core(usize),
            Word(String),
        }
        match Key::deserialize(d) {
            Ok(Key::Core(c)) => Ok(Some(c)),
            Ok(Key::Word(w)) if w == "none" => Ok(None),
            _ => Err(serde::de::Error::custom(
                "`core` is a CPU number (0, 1, …) or \"none\" (unpinned)",
            )),
        }
    }
}

impl Default for RtSpec {
    fn default() -> Self {
        RtSpec {
            core: None,
            priority: 0,
            lock_memory: true,
            prefault_stack_kib: 256,
            timer_slack_ns: 1,
            cpu_dma_latency_us: 0,
        }
    }
}

/// What the OS granted.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RtGrant {
    /// Core the thread is pinned to, if pinning succeeded.
    pub core: Option<usize>,
    /// `"fifo"` or `"other"`.
    pub sched: String,
    /// SCHED_FIFO priority granted (0 for SCHED_OTHER).
    pub priority: u8,
    /// mlockall succeeded.
    pub mlocked: bool,
    /// Timer slack in effect, ns (as read back).
    pub timer_slack_ns: u64,
    /// CPU wake-up latency held through `/dev/cpu_dma_latency`, µs, if granted.
    pub cpu_dma_latency_us: Option<u32>,
    /// Each refused request with the OS's reason.
    pub refused: Vec<Refusal>,
}

/// One refused real-time request.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Refusal {
    /// Which request: a code of `maglev_types::rt_request` (the `a[0]` of the
    /// `rt_refused` event).
    pub request: u32,
    /// The request as made and the OS's reason, e.g. `SCHED_FIFO 80: EPERM ...`.
    pub detail: String,
}

impl Refusal {
    fn new(request: u32, detail: String) -> Self {
        Refusal { request, detail }
    }

    /// Name of the request (`core affinity`, `SCHED_FIFO`, ...).
    pub fn request_name(&self) -> &'static str {
        maglev_types::rt_request::name(self.request)
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.detail)
    }
}

/// The refusals' details, `; `-separated.
pub fn join(refused: &[Refusal]) -> String {
    let details: Vec<&str> = refused.iter().map(|r| r.detail.as_str()).collect();
    details.join("; ")
}

/// A refused request when refusals are fatal.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("real-time setup refused (--require-rt): {}", join(.0))]
pub struct RtRefused(pub Vec<Refusal>);

fn errno_text() -> String {
    let e = std::io::Error::last_os_error();
    let name = match e.raw_os_error() {
        Some(libc::EPERM) => "EPERM",
        Some(libc::EINVAL) => "EINVAL",
        Some(libc::ENOMEM) => "ENOMEM (RLIMIT_MEMLOCK too small?)",
        Some(libc::EAGAIN) => "EAGAIN",
        _ => "",
    };
    format!("{name} {e}").trim().to_string()
}

/// Whether the process runs as root (effective uid 0).
pub fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions and cannot fail.
    #[allow(unsafe_code)]
    let uid = unsafe { libc::geteuid() };
    uid == 0
}

/// Number of CPUs the kernel was configured with (online or not), at least 1.
pub fn configured_cpus() -> usize {
    // SAFETY: sysconf takes a constant name and has no memory-safety preconditions.
    #[allow(unsafe_code)]
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    usize::try_from(n).unwrap_or(1).max(1)
}

/// Applies `spec` to the calling thread. `who` names the service in messages.
pub fn apply(who: &str, spec: &RtSpec, require: bool) -> Result<RtGrant, RtRefused> {
    let mut g = RtGrant {
        sched: "other".into(),
        ..RtGrant::default()
    };
    if let Some(core) = spec.core {
        // Not `core_affinity::get_core_ids()`: it lists only the cores of the
        // *current* affinity mask, so a process started under a one-core mask (a
        // child of a pinned parent, `taskset -c 0 ...`) could never move to
        // another core. Check against the machine's configured CPUs and let
        // sched_setaffinity say no (e.g. a cpuset that excludes the core).
        let configured = configured_cpus();
        if core >= configured {
            g.refused.push(Refusal::new(
                rt_request::CORE_AFFINITY,
                format!("pin to core {core}: no such core (the machine has {configured})"),
            ));
        } else if core_affinity::set_for_current(core_affinity::CoreId { id: core }) {
            g.core = Some(core);
        } else {
            g.refused.push(Refusal::new(
                rt_request::CORE_AFFINITY,
                format!(
                    "pin to core {core}: sched_setaffinity failed: {}",
                    errno_text()
                ),
            ));
        }
    }
    if spec.lock_memory {
        // SAFETY: mlockall takes flags only and has no memory-safety preconditions.
        #[allow(unsafe_code)]
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            g.mlocked = true;
        } else {
            g.refused.push(Refusal::new(
                rt_request::MLOCKALL,
                format!("mlockall: {}", errno_text()),
            ));
        }
    }
    prefault_stack(spec.prefault_stack_kib);
    if let Ok(us) = u32::try_from(spec.cpu_dma_latency_us) {
        match hold_cpu_dma_latency(us) {
            Ok(held) => g.cpu_dma_latency_us = Some(held),
            Err(e) => g.refused.push(Refusal::new(
                rt_request::CPU_DMA_LATENCY,
                format!("cpu_dma_latency {us} µs: {e}"),
            )),
        }
    }
    // SAFETY: PR_SET_TIMERSLACK takes an integer argument; no pointers involved.
    #[allow(unsafe_code)]
    let rc = unsafe {
        libc::prctl(
            libc::PR_SET_TIMERSLACK,
            spec.timer_slack_ns as libc::c_ulong,
        )
    };
    if rc != 0 {
        g.refused.push(Refusal::new(
            rt_request::TIMER_SLACK,
            format!("timer slack {} ns: {}", spec.timer_slack_ns, errno_text()),
        ));
    }
    // SAFETY: PR_GET_TIMERSLACK takes no pointer argument and returns the slack.
    #[allow(unsafe_code)]
    let slack = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK) };
    g.timer_slack_ns = u64::try_from(slack).unwrap_or(0);
    if spec.priority == 0 {
        // Make "normal" explicit: a process spawned by a SCHED_FIFO parent inherits
        // its policy.
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: `param` is a valid sched_param; pid 0 means the calling thread.
        #[allow(unsafe_code)]
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
        if rc != 0 {
            g.refused.push(Refusal::new(
                rt_request::SCHED_OTHER,
                format!("SCHED_OTHER: {}", errno_text()),
            ));
        }
    }
    if spec.priority > 0 {
        let param = libc::sched_param {
            sched_priority: i32::from(spec.priority.min(99)),
        };
        // SAFETY: `param` is a valid sched_param; pid 0 means the calling thread.
        #[allow(unsafe_code)]
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            g.sched = "fifo".into();
            g.priority = spec.priority.min(99);
        } else {
            g.refused.push(Refusal::new(
                rt_request::SCHED_FIFO,
                format!("SCHED_FIFO {}: {}", spec.priority, errno_text()),
            ));
        }
    }
    for r in &g.refused {
        tracing::warn!("{who}: real-time setup REFUSED: {r}");
    }
    tracing::info!(
        "{who}: core {:?}, sched {} prio {}, mlocked {}, slack {} ns, cpu_dma_latency {:?} µs",
        g.core,
        g.sched,
        g.priority,
        g.mlocked,
        g.timer_slack_ns,
        g.cpu_dma_latency_us
    );
    if require && !g.refused.is_empty() {
        return Err(RtRefused(g.refused.clone()));
    }
    Ok(g)
}

/// The process's open `/dev/cpu_dma_latency` (the request lasts while it is open)
/// and the value written to it.
static CPU_DMA_LATENCY: std::sync::OnceLock<(std::fs::File, u32)> = std::sync::OnceLock::new();

/// Requests a CPU wake-up latency of at most `us` µs for the life of the process;
/// returns the value in force (the first request of the process wins).
fn hold_cpu_dma_latency(us: u32) -> std::io::Result<u32> {
    use std::io::Write as _;
    if let Some((_, held)) = CPU_DMA_LATENCY.get() {
        return Ok(*held);
    }
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")?;
    // The kernel takes a binary s32 (or a hex string).
    let value = i32::try_from(us).unwrap_or(i32::MAX);
    f.write_all(&value.to_ne_bytes())?;
    Ok(CPU_DMA_LATENCY.get_or_init(|| (f, us)).1)
}

/// Touches `kib` KiB of stack so that its pages are resident (and, after mlockall,
/// locked) before the loop starts.
#[inline(never)]
fn prefault_stack(kib: usize) {
    const CHUNK: usize = 16 * 1024;
    fn touch(depth: usize) {
        let buf = [0u8; CHUNK];
        std::hint::black_box(&buf);
        if depth > 1 {
            touch(depth - 1);
        }
    }
    if kib > 0 {
        touch((kib * 1024).div_ceil(CHUNK));
    }
}

/// Makes blocks of 256 KiB and more come from their own mappings, returned to
/// the system when freed. glibc's default raises that threshold to the largest
/// block freed, so that a large buffer freed once (a compressor's state, a
/// file's write buffer) is served from the heap afterwards and stays resident:
/// a step in the service's memory at the first such buffer, which a soak's
/// resource verdict cannot tell from a leak. Called by [`crate::service::serve`]
/// before the service starts any thread; says so when refused.
pub fn fixed_mmap_threshold(who: &str) {
    // SAFETY: mallopt takes two integers and changes only the allocator's
    // parameters; no allocation is in flight on another thread of ours yet.
    #[allow(unsafe_code)]
    let ok = unsafe { libc::mallopt(libc::M_MMAP_THRESHOLD, 256 * 1024) };
    if ok != 1 {
        tracing::warn!(
            "{who}: mallopt(M_MMAP_THRESHOLD) refused; memory may step up at the first large buffer"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn impossible_requests_are_reported_not_hidden() {
        let spec = RtSpec {
            core: Some(100_000),
            priority: 0,
            lock_memory: false,
            prefault_stack_kib: 16,
            timer_slack_ns: 1,
            cpu_dma_latency_us: -1,
        };
        let g = apply("test", &spec, false).unwrap();
        assert_eq!(g.core, None);
        assert!(
            g.refused
                .iter()
                .any(|r| r.request == rt_request::CORE_AFFINITY && r.detail.contains("core 100000")),
            "{g:?}"
        );
        assert_eq!(g.timer_slack_ns, 1);
        assert!(apply("test", &spec, true).is_err());
    }

    #[test]
    fn a_thread_pinned_to_one_core_can_move_to_another() {
        // Regression: pinning used to consult the current affinity mask, so a
        // process that inherited a one-core mask could not move anywhere else.
        if configured_cpus() < 2 {
            eprintln!("one CPU: nothing to move between");
            return;
        }
        std::thread::spawn(|| {
            let spec = |core| RtSpec {
                core: Some(core),
                priority: 0,
                lock_memory: false,
                prefault_stack_kib: 0,
                timer_slack_ns: 1,
                cpu_dma_latency_us: -1,
            };
            let first = apply("test", &spec(0), false).unwrap();
            assert_eq!(first.core, Some(0), "{first:?}");
            let second = apply("test", &spec(1), false).unwrap();
            assert_eq!(second.core, Some(1), "{second:?}");
            // SAFETY: sched_getcpu has no preconditions.
            #[allow(unsafe_code)]
            let cpu = unsafe { libc::sched_getcpu() };
            assert_eq!(cpu, 1);
        })
        .join()
        .unwrap();
    }
}

/// Where a process ended up: its CPU affinity and scheduling, read back from the
/// kernel (what the launcher reports for a controller program it did not write).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Placement {
    /// CPUs the process may run on.
    pub cpus: Vec<usize>,
    /// `"fifo"`, `"rr"`, `"other"` or `"unknown"`.
    pub sched: String,
    /// Real-time priority (0 for SCHED_OTHER).
    pub priority: i32,
}

/// Reads the placement of process `pid`.
pub fn placement_of(pid: u32) -> Placement {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return Placement::default();
    };
    // SAFETY: sched_getscheduler takes a pid only.
    #[allow(unsafe_code)]
    let policy = unsafe { libc::sched_getscheduler(pid) };
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is a valid, writable sched_param for the kernel to fill.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::sched_getparam(pid, &mut param) };
    // SAFETY: cpu_set_t is plain data; all-zero is the empty set.
    #[allow(unsafe_code)]
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `set` is a valid, writable cpu_set_t of the size passed.
    #[allow(unsafe_code)]
    let arc =
        unsafe { libc::sched_getaffinity(pid, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    let cpus = if arc == 0 {
        (0..configured_cpus())
            // SAFETY: CPU_ISSET reads the set within its size (cpu < configured CPUs).
            .filter(|&c| {
                #[allow(unsafe_code)]
                unsafe {
                    libc::CPU_ISSET(c, &set)
                }
            })
            .collect()
    } else {
        Vec::new()
    };
    Placement {
        cpus,
        sched: match policy {
            libc::SCHED_FIFO => "fifo",
            libc::SCHED_RR => "rr",
            libc::SCHED_OTHER => "other",
            _ => "unknown",
        }
        .to_string(),
        priority: if rc == 0 { param.sched_priority } else { 0 },
    }
}

/// What [`child_placer`] prepares: the affinity set and scheduling to set in a
/// forked child before it executes another program.
#[derive(Clone, Copy)]
pub struct ChildPlacement {
    set: Option<libc::cpu_set_t>,
    priority: i32,
}

impl std::fmt::Debug for ChildPlacement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChildPlacement")
            .field("pinned", &self.set.is_some())
            .field("priority", &self.priority)
            .finish()
    }
}

/// Restricts the calling thread to the CPUs `cores` (the threads and child
/// processes it starts afterwards inherit the mask).
pub fn restrict_to(cores: &[usize]) -> std::io::Result<()> {
    // SAFETY: cpu_set_t is plain data; all-zero is the empty set.
    #[allow(unsafe_code)]
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cores.iter().filter(|&&c| c < configured_cpus()) {
        // SAFETY: `c` is below the configured CPU count, inside the set.
        #[allow(unsafe_code)]
        unsafe {
            libc::CPU_SET(c, &mut set)
        };
    }
    // SAFETY: sched_setaffinity on ourselves (pid 0) with a valid set of its size.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Prepares `spec`'s core and scheduling for a child process (no memory locking:
/// that is the program's own job).
pub fn child_placer(spec: &RtSpec) -> ChildPlacement {
    let set = spec.core.filter(|c| *c < configured_cpus()).map(|core| {
        // SAFETY: cpu_set_t is plain data; all-zero is the empty set.
        #[allow(unsafe_code)]
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        // SAFETY: `core` is below the configured CPU count, inside the set.
        #[allow(unsafe_code)]
        unsafe {
            libc::CPU_SET(core, &mut set)
        };
        set
    });
    ChildPlacement {
        set,
        priority: i32::from(spec.priority),
    }
}

impl ChildPlacement {
    /// Applies the placement to the calling (forked, not yet exec'd) process: only
    /// async-signal-safe system calls. A refusal is not fatal here; the launcher
    /// reads back what the program got ([`placement_of`]) and reports it.
    pub fn apply_in_child(&self) {
        if let Some(set) = &self.set {
            // SAFETY: sched_setaffinity on ourselves (pid 0) with a valid set.
            #[allow(unsafe_code)]
            unsafe {
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set);
            }
        }
        let (policy, prio) = if self.priority > 0 {
            (libc::SCHED_FIFO, self.priority)
        } else {
            (libc::SCHED_OTHER, 0)
        };
        let param = libc::sched_param {
            sched_priority: prio,
        };
        // SAFETY: sched_setscheduler on ourselves (pid 0) with a valid param.
        #[allow(unsafe_code)]
        unsafe {
            libc::sched_setscheduler(0, policy, &param);
        }
    }
}

/// Whether process `pid` exists (`kill(pid, 0)`: one system call, no allocation;
/// a process that exists but belongs to another user counts as alive).
pub fn process_alive(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    if pid <= 0 {
        return false;
    }
    // SAFETY: kill with signal 0 only checks for existence and permission.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::kill(pid, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}
