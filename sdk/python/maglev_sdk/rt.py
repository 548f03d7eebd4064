"""Real-time set-up of the controller process, as the Rust services make it.

`apply` pins the process to the `[rt.controller]` core, sets its scheduler (SCHED_FIFO
at the configured priority, or SCHED_OTHER), locks its memory (`mlockall`), sets the
timer slack to the configured value (1 ns by default) and holds a CPU wake-up latency
request open on `/dev/cpu_dma_latency`. `maglev run` has already given a
`--controller-cmd` program its core and scheduler before it started; doing it again
is harmless and makes a controller started by hand behave the same. Every request is
attempted; what was granted is read back from the kernel, every refusal is kept with
the OS's reason and printed to stderr, and with `require` any refusal is fatal.

The garbage collector is part of the set-up too: `freeze_gc` collects once and moves
every object that exists to the permanent generation, so that no collection ever
scans them; the runner disables the collector while its loop runs.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import os
import struct
import sys
from dataclasses import dataclass, field

_PR_SET_TIMERSLACK = 29
_PR_GET_TIMERSLACK = 30
_MCL_CURRENT = 1
_MCL_FUTURE = 2

_libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
_libc.prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
_libc.prctl.restype = ctypes.c_int
_libc.mlockall.argtypes = [ctypes.c_int]
_libc.mlockall.restype = ctypes.c_int

#: The open `/dev/cpu_dma_latency` and the value written to it: the request lasts
#: while the file is open, i.e. for the life of the process.
_cpu_dma_latency: tuple[object, int] | None = None


@dataclass
class RtSpec:
    """What the controller asks for (`[rt.controller]` of the run config)."""

    core: int | None = 1
    """CPU core to pin the process to; None leaves it unpinned."""
    priority: int = 80
    """SCHED_FIFO priority 1-99; 0 keeps SCHED_OTHER."""
    lock_memory: bool = True
    """Lock all current and future memory (mlockall)."""
    timer_slack_ns: int = 1
    """Timer slack, ns (prctl PR_SET_TIMERSLACK)."""
    cpu_dma_latency_us: int = 0
    """Largest CPU wake-up latency to allow, µs (negative: make no request)."""


@dataclass
class RtGrant:
    """What the OS granted: the `rt` block of the stats JSON."""

    core: int | None = None
    sched: str = "other"
    priority: int = 0
    mlocked: bool = False
    timer_slack_ns: int = 0
    cpu_dma_latency_us: int | None = None
    refused: list[str] = field(default_factory=list)
    cpus: list[int] = field(default_factory=list)
    """CPUs the process may run on, as read back (not in the JSON `rt` block)."""

    def to_json(self) -> dict:
        """The `rt` object of a service's stats JSON, as the Rust services write it."""
        return {
            "core": self.core,
            "sched": self.sched,
            "priority": self.priority,
            "mlocked": self.mlocked,
            "timer_slack_ns": self.timer_slack_ns,
            "cpu_dma_latency_us": self.cpu_dma_latency_us,
            "refused": list(self.refused),
        }

    def refusal_kinds(self) -> list[int]:
        """The kind of each refusal for the `rt_refused` event: 1 pinning, 2
        SCHED_FIFO, 3 mlockall, 4 anything else (the Rust services' numbering)."""
        kinds = []
        for r in self.refused:
            if r.startswith("pin"):
                kinds.append(1)
            elif r.startswith("SCHED_FIFO"):
                kinds.append(2)
            elif r.startswith("mlockall"):
                kinds.append(3)
            else:
                kinds.append(4)
        return kinds


class RtRefused(RuntimeError):
    """A real-time request was refused and refusals are fatal (`--require-rt`)."""


def _errno_text(code: int) -> str:
    """`EPERM Operation not permitted` and the like."""
    name = errno.errorcode.get(code, "")
    if code == errno.ENOMEM:
        name = "ENOMEM (RLIMIT_MEMLOCK too small?)"
    return f"{name} {os.strerror(code)}".strip()


def _configured_cpus() -> int:
    """CPUs the kernel was configured with (not the caller's affinity mask)."""
    try:
        return max(1, int(os.sysconf("SC_NPROCESSORS_CONF")))
    except (ValueError, OSError):
        return os.cpu_count() or 1


def _hold_cpu_dma_latency(us: int) -> int:
    """Requests a CPU wake-up latency of at most `us` µs for the life of the process;
    returns the value in force (the first request of the process wins)."""
    global _cpu_dma_latency
    if _cpu_dma_latency is not None:
        return _cpu_dma_latency[1]
    f = open("/dev/cpu_dma_latency", "wb", buffering=0)  # noqa: SIM115 (held open on purpose)
    try:
        f.write(struct.pack("=i", min(us, 2**31 - 1)))
    except OSError:
        f.close()
        raise
    _cpu_dma_latency = (f, us)
    return us


def freeze_gc() -> int:
    """Collects garbage once and freezes every surviving object (they are never
    scanned again); returns how many objects were frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def apply(spec: RtSpec, who: str, require: bool = False) -> RtGrant:
    """Applies `spec` to this process and reports what was granted on stderr.

    Raises `RtRefused` if `require` and anything was refused.
    """
    g = RtGrant()
    if spec.core is not None:
        configured = _configured_cpus()
        if spec.core >= configured or spec.core < 0:
            g.refused.append(f"pin to core {spec.core}: no such core (the machine has {configured})")
        else:
            try:
                os.sched_setaffinity(0, {spec.core})
            except OSError as e:
                g.refused.append(
                    f"pin to core {spec.core}: sched_setaffinity failed: {_errno_text(e.errno or 0)}"
                )
    g.cpus = sorted(os.sched_getaffinity(0))
    if spec.core is not None and g.cpus == [spec.core]:
        g.core = spec.core
    if spec.lock_memory:
        if _libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            g.mlocked = True
        else:
            g.refused.append(f"mlockall: {_errno_text(ctypes.get_errno())}")
    if spec.cpu_dma_latency_us >= 0:
        try:
            g.cpu_dma_latency_us = _hold_cpu_dma_latency(spec.cpu_dma_latency_us)
        except OSError as e:
            g.refused.append(f"cpu_dma_latency {spec.cpu_dma_latency_us} µs: {e}")
    if _libc.prctl(_PR_SET_TIMERSLACK, spec.timer_slack_ns, 0, 0, 0) != 0:
        g.refused.append(f"timer slack {spec.timer_slack_ns} ns: {_errno_text(ctypes.get_errno())}")
    g.timer_slack_ns = max(0, _libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0))
    if spec.priority > 0:
        prio = min(spec.priority, 99)
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        except OSError as e:
            g.refused.append(f"SCHED_FIFO {spec.priority}: {_errno_text(e.errno or 0)}")
    else:
        # Make "normal" explicit: a child of a SCHED_FIFO parent inherits its policy.
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError as e:
            g.refused.append(f"SCHED_OTHER: {_errno_text(e.errno or 0)}")
    policy = os.sched_getscheduler(0)
    g.sched = {os.SCHED_FIFO: "fifo", os.SCHED_RR: "rr", os.SCHED_OTHER: "other"}.get(policy, "unknown")
    g.priority = os.sched_getparam(0).sched_priority
    for r in g.refused:
        print(f"{who}: real-time setup REFUSED: {r}", file=sys.stderr)
    # The kernel gives real-time tasks no timer slack: it reads back as 0 under FIFO.
    slack = f"{g.timer_slack_ns} ns"
    if g.sched == "fifo" and not g.timer_slack_ns:
        slack += " (none under SCHED_FIFO)"
    print(
        f"{who}: CPUs {g.cpus} (core {g.core}), sched {g.sched} prio {g.priority}, "
        f"mlocked {str(g.mlocked).lower()}, slack {slack}, cpu_dma_latency {g.cpu_dma_latency_us} µs",
        file=sys.stderr,
    )
    if require and g.refused:
        raise RtRefused("real-time setup refused (--require-rt): " + "; ".join(g.refused))
    return g
