"""The Python controller runner: `maglev_sdk.run(step)` is a complete controller service.

It behaves like the Rust runner (`maglev_controller::serve`,
services/controller/src/service.rs), in order:

1. read the options (`--config` … or the `MAGLEV_*` environment `maglev run
   --controller-cmd` sets) and the run config, load the machine JSON, call the user's
   `setup(ctx)`;
2. apply `[rt.controller]` before any port exists (core, scheduler, `mlockall`,
   timer slack, `/dev/cpu_dma_latency`), collect and freeze the garbage collector's
   objects: the plant starts its clock soon after the controller announces itself,
   so set-up after that would cost ticks;
3. open the plant's streams (waiting up to `[run] connect_timeout_ms` for them),
   subscribe to the sensor frames, create the one command publisher;
4. announce itself on the handshake stream (contract version, the type names and
   sizes it speaks, the runner, the launcher's nonce, the id of its command
   publisher, to which the plant binds it); if the plant's streams carry other
   payload types it still announces what it speaks, so that the plant reports the
   mismatch naming both sides, and fails;
5. answer every frame with one command until SIGINT/SIGTERM, with the garbage
   collector disabled: the newest queued frame is answered, older ones are counted
   as skipped; between frames it sleeps until shortly before the next one is due (the
   plant's stamps are on the same CLOCK_MONOTONIC) and busy-polls the last
   microseconds; in lockstep it spins 50 µs, then sleeps on the namespace's doorbell
   until the plant rings it, and rings the plant after each command (`doorbell`).
   Once a second it publishes its
   loop statistics, their tail percentiles computed in slices while it waits;
6. at the end: final statistics and the stop event, then the HdrHistogram files and
   the stats JSON (written only now: no I/O in the loop).

Exit status 0 after a clean stop, 2 after a failure (set-up, connection, contract
mismatch, an exception in `step`).
"""

from __future__ import annotations

import ctypes
import gc
import json
import os
import platform
import resource
import signal
import sys
import time
import traceback
from typing import Callable, Generator, NoReturn

import iceoryx2 as iox2

from . import contract as c
from . import doorbell, histogram, ipc, rt
from .config import Settings, parse_options, resolve
from .machine import Machine

#: Version of the SDK (also in the handshake's runner name).
VERSION = "0.1.0"
#: Wall-clock interval of the loop statistics and histogram intervals, ns.
HOUSEKEEPING_NS = 1_000_000_000
#: Sleep between polls while no frame has come for a while (start-up, plant gone), s.
IDLE_SLEEP_S = 50e-6
#: Until the first frame: how often the announcement's connections are refreshed, ns.
HELLO_REFRESH_NS = 2_000_000
#: Time that must be left before the busy-poll window to run a housekeeping slice, ns.
SLICE_ROOM_NS = 30_000
#: After a contract mismatch: how long to wait for the plant to refuse the announcement.
REFUSAL_WAIT_NS = 3_000_000_000

_U64_MAX = 2**64 - 1

Step = Callable[[c.SensorFrame], c.ActuatorCommand]
Align = Callable[[c.ActuatorCommand], bool]


class Context:
    """What `setup(ctx)` gets: the run config, the machine, the timing.

    Attributes:
        config: the whole run config file as a dict (`{}` without a file).
        controller: its `[controller]` table (gains, `reference`, `nominal` …; `{}`
            without one).
        rate_hz: control rate, Hz (`[controller] rate_hz`, default 10 000).
        period_s: control period, s.
        mode: `"realtime"` or `"lockstep"`.
        namespace: the iceoryx2 namespace.
        name: the controller's name.
        machine_json: the machine description as JSON (`MAGLEV_MACHINE`; `{}`
            without one): for the MB motor its probe and actuator planes and force
            limit (`machine` is the cone machine's view only).
    """

    def __init__(self, settings: Settings, machine: Machine | None, name: str,
                 machine_json: dict | None = None) -> None:
        """The context of a run with `settings` and `machine` (None: not given)."""
        self.machine_json = machine_json or {}
        self.config = settings.table
        self.controller = settings.table.get("controller", {})
        self.rate_hz = settings.rate_hz
        self.period_s = settings.period_ns * 1e-9
        self.mode = settings.mode
        self.namespace = settings.namespace
        self.name = name
        self._machine = machine

    @property
    def machine(self) -> Machine:
        """The machine the launcher described (`MAGLEV_MACHINE` / `--machine`).

        Raises RuntimeError when the controller was started without one."""
        if self._machine is None:
            raise RuntimeError(
                "no machine description: MAGLEV_MACHINE is not set (run the controller through "
                "`maglev run`, or pass --machine FILE written by `maglev model allocation --json`)"
            )
        return self._machine


class _Stop:
    """Set by SIGINT/SIGTERM; the loop polls it once per iteration."""

    __slots__ = ("requested",)

    def __init__(self) -> None:
        """Installs the handlers."""
        self.requested = False
        signal.signal(signal.SIGINT, self._handle)
        signal.signal(signal.SIGTERM, self._handle)

    def _handle(self, _signum, _frame) -> None:
        """The signal handler: only sets the flag."""
        self.requested = True


def _fixed(field, text: str) -> None:
    """Writes `text` into a NUL-padded byte array field (cut at a character boundary)."""
    raw = text.encode("utf-8")[:len(field)].decode("utf-8", "ignore").encode("utf-8")
    for k in range(len(field)):
        field[k] = raw[k] if k < len(raw) else 0


def _finish(gen: Generator) -> list[int]:
    """Runs a slicing generator to its end and returns its value."""
    while True:
        try:
            next(gen)
        except StopIteration as done:
            return done.value


def _advance(gen: Generator) -> Generator | None:
    """Runs one slice of `gen`; None once it is done."""
    try:
        next(gen)
        return gen
    except StopIteration:
        return None


class _Runner:
    """One run of a controller service: ports, loop state, statistics."""

    def __init__(self, settings: Settings, opts, name: str, step: Step,
                 sensor_type: type, command_type: type, align: Align | None = None) -> None:
        """A runner with its settings; nothing is opened yet."""
        self.s = settings
        self.opts = opts
        self.name = name
        self.step = step
        self.align = align
        self.sensor_type = sensor_type
        self.command_type = command_type
        self.stop = _Stop()
        self.grant = rt.RtGrant()
        self.frame = sensor_type()
        self.start_ns = time.monotonic_ns()
        self.jitter = histogram.Recorder(self.start_ns)
        self.exec = histogram.Recorder(self.start_ns)
        self.frames = 0
        self.skipped = 0
        self.misses = 0
        self.send_failures = 0
        self.telemetry_failures = 0
        self.last_tick = 0
        self.last_sim_ns = 0
        self.publisher_id = 0
        self.gc_frozen = 0
        self.gc_collections = 0
        self.node = None
        self.bell: doorbell.Doorbell | None = None
        self.ports: dict[str, object] = {}
        self.factories: tuple = ()

    # --- set-up -----------------------------------------------------------------

    def log(self, text: str) -> None:
        """A line on stderr, prefixed with the controller's name."""
        print(f"{self.name}: {text}", file=sys.stderr, flush=True)

    def _open(self, stream: str, payload: type, deadline: int):
        """Opens one of the plant's streams."""
        return ipc.open_stream(self.node, self.s.namespace, stream, payload, deadline,
                               lambda: self.stop.requested)

    def _handshake(self, publisher_id: int) -> c.Handshake:
        """The announcement of this controller."""
        h = c.Handshake()
        h.magic = c.HANDSHAKE_MAGIC
        h.contract_version = c.CONTRACT_VERSION
        h.runner = c.RUNNER_PYTHON_SDK
        h.pid = os.getpid()
        h.nonce = self.opts.nonce or 0
        h.command_publisher_id[0] = publisher_id & _U64_MAX
        h.command_publisher_id[1] = publisher_id >> 64
        h.sensor_type_size = ctypes.sizeof(self.sensor_type)
        h.command_type_size = ctypes.sizeof(self.command_type)
        _fixed(h.sensor_type_name, self.sensor_type.type_name())
        _fixed(h.command_type_name, self.command_type.type_name())
        _fixed(h.runner_name, f"python {sys.version_info[0]}.{sys.version_info[1]} maglev_sdk {VERSION}")
        return h

    def connect(self) -> None:
        """Opens the streams, creates the ports, announces the controller."""
        ns = self.s.namespace
        self.node = ipc.node("maglev-python-controller")
        deadline = time.monotonic_ns() + self.s.connect_timeout_ms * 1_000_000
        try:
            sensor_svc = self._open("sensor", self.sensor_type, deadline)
            command_svc = self._open(self.opts.command_stream(), self.command_type, deadline)
        except ipc.ContractMismatch:
            self._announce_mismatch(deadline)
            raise
        hello_svc = self._open("handshake", c.Handshake, deadline)
        self.ports["sensor"] = ipc.subscriber(sensor_svc, ns, "sensor")
        # Created by the plant before the sensor stream; a bridge does not forward it.
        align_svc = ipc.try_open_stream(self.node, ns, self.opts.align_stream(),
                                        self.command_type)
        if align_svc is None:
            self.log(f"no align stream `{ipc.service_name(ns, self.opts.align_stream())}` "
                     "(a bridged plant): no bumpless transfer")
        else:
            self.ports["align"] = ipc.subscriber(align_svc, ns, self.opts.align_stream())
        stats_svc = self._open("stats", c.LoopStats, deadline)
        events_svc = self._open("events", c.Event, deadline)
        self.ports["stats"] = ipc.publisher(stats_svc, ns, "stats", "controller")
        self.ports["events"] = ipc.publisher(events_svc, ns, "events", "controller")
        # A second controller fails here, with the stream's "already has a publisher".
        self.ports["command"] = ipc.publisher(command_svc, ns, self.opts.command_stream(),
                                              "controller")
        self.ports["handshake"] = ipc.publisher(hello_svc, ns, "handshake", "controller")
        # The streams live as long as the runner: released in `close`, after the ports.
        self.factories = (sensor_svc, command_svc, hello_svc, stats_svc, events_svc, align_svc)
        for key in ("command", "handshake", "stats", "events"):
            try:
                self.ports[key].update_connections()
            except Exception as e:  # iceoryx2 raises its own exception types
                self.log(f"{e}; the loop will retry on each send")
        self.publisher_id = self.ports["command"].id.value
        if self.s.mode == "lockstep":
            try:
                self.bell = doorbell.Doorbell(ns, ipc.domain())
            except OSError as e:
                self.log(f"{e}; yielding between polls instead")
        if not ipc.send(self.ports["handshake"], self._handshake(self.publisher_id)):
            raise ipc.IpcError("announcing the controller on the handshake stream failed")
        g = self.grant
        core = g.core if g.core is not None else _U64_MAX
        self._event(c.EVENT_SERVICE_START, 0, 0, float(os.getpid()),
                    (core, int(g.sched == "fifo"), g.priority, int(g.mlocked)))
        for kind in g.refusal_kinds():
            self._event(c.EVENT_RT_REFUSED, 0, 0, 0.0, (kind, 0, 0, 0))

    def _announce_mismatch(self, deadline: int) -> None:
        """Announces what this controller speaks although its payloads do not match
        the plant's streams, and waits until the plant has refused it: the plant then
        reports the mismatch naming both sides (a controller that exited first would
        only be reported as gone)."""
        ns = self.s.namespace
        try:
            hello_svc = self._open("handshake", c.Handshake, deadline)
            events_svc = self._open("events", c.Event, deadline)
            events = ipc.subscriber(events_svc, ns, "events")
            hello = ipc.publisher(hello_svc, ns, "handshake", "controller")
            ipc.send(hello, self._handshake(0))
            e = c.Event()
            pid = os.getpid()
            until = time.monotonic_ns() + REFUSAL_WAIT_NS
            while time.monotonic_ns() < until and not self.stop.requested:
                while ipc.receive(events, e):
                    if (e.service == c.SERVICE_PLANT and e.kind == c.EVENT_HANDSHAKE_REFUSED
                            and int(e.value) == pid):
                        return
                hello.update_connections()
                time.sleep(0.005)
        except Exception as e:  # the mismatch is the error to report, not this
            self.log(f"could not announce the mismatch to the plant: {e}")

    # --- telemetry --------------------------------------------------------------

    def _event(self, kind: int, tick: int, sim_ns: int, value: float, a) -> None:
        """Publishes an event of the controller."""
        e = c.Event()
        e.service = c.SERVICE_CONTROLLER
        e.kind = kind
        e.tick = tick
        e.sim_time_ns = sim_ns
        e.publish_time_ns = time.monotonic_ns()
        e.value = value
        e.a[:] = a
        if not ipc.send(self.ports["events"], e):
            self.telemetry_failures += 1

    def _publish_stats(self, snap: tuple, jitter: tuple, exec_: tuple, final: bool) -> None:
        """Publishes loop statistics: `snap` = (frames, misses, skipped, tick, sim_ns),
        `jitter` = (max, p99, p99.9), `exec_` = (max, p99) of the interval, ns."""
        frames, misses, skipped, tick, sim_ns = snap
        s = c.LoopStats()
        s.service = c.SERVICE_CONTROLLER
        s.is_final = int(final)
        s.tick = tick
        s.sim_time_ns = sim_ns
        s.iterations = frames
        s.deadline_misses = misses
        s.overruns = skipped
        s.published = frames
        s.interval_max_jitter_ns, s.interval_p99_jitter_ns, s.interval_p999_jitter_ns = jitter
        s.interval_max_exec_ns, s.interval_p99_exec_ns = exec_
        ru = resource.getrusage(resource.RUSAGE_SELF)
        s.cpu_user_ns = round(ru.ru_utime * 1e6) * 1000
        s.cpu_sys_ns = round(ru.ru_stime * 1e6) * 1000
        s.max_rss_kib = ru.ru_maxrss
        s.minor_faults = ru.ru_minflt
        s.major_faults = ru.ru_majflt
        s.publish_time_ns = time.monotonic_ns()
        if not ipc.send(self.ports["stats"], s):
            self.telemetry_failures += 1

    def _housekeeping(self, snap: tuple, jit: histogram.Interval,
                      exe: histogram.Interval) -> Generator[None, None, None]:
        """The once-a-second work, in slices: the tail percentiles of the interval
        that just ended, the stats sample, then the interval into the histograms."""
        tj = yield from jit.tail((0.99, 0.999))
        te = yield from exe.tail((0.99,))
        self._publish_stats(snap, (jit.max_ns, tj[0], tj[1]), (exe.max_ns, te[0]), final=False)
        yield
        # Subscribers that came since: met now, not at the next event's send.
        try:
            self.ports["events"].update_connections()
        except Exception:  # iceoryx2's own types; tried again a second later
            pass
        yield from self.jitter.keep(jit)
        yield from self.exec.keep(exe)

    # --- the loop ---------------------------------------------------------------

    def loop(self) -> None:
        """Answers every frame until SIGINT/SIGTERM (see the module documentation).

        Everything the loop touches is bound to a local first; per frame it copies
        the frame out of shared memory, calls `step`, stamps and sends the command,
        and only then counts the jitter and the execution time (see `histogram`)."""
        stop = self.stop
        receive = self.ports["sensor"].receive
        loan = self.ports["command"].loan_uninit
        hello = self.ports["handshake"]
        memmove = ctypes.memmove
        byref = ctypes.byref
        now = time.monotonic_ns
        sleep = time.sleep
        sched_yield = os.sched_yield
        step = self.step
        align = self._take_align if "align" in self.ports else None
        ctype = self.command_type
        frame = self.frame
        frame_addr = ctypes.addressof(frame)
        fsize = ctypes.sizeof(frame)
        csize = ctypes.sizeof(ctype)
        jitter = self.jitter
        exec_ = self.exec
        rec_jitter = jitter.record
        rec_exec = exec_.record
        send_errors = (iox2.LoanError, iox2.SendError)
        period = self.s.period_ns
        spin = self.s.spin_ns
        realtime = self.s.mode == "realtime"
        has_samples = self.ports["sensor"].has_samples
        bell = self.bell
        bell_spin = doorbell.SPIN_NS
        waiting_since = now()
        frames = skipped = misses = failures = 0
        last_pub = last_tick = last_sim = 0
        hk = None
        next_hk = now() + HOUSEKEEPING_NS
        next_hello = 0
        try:
            while not stop.requested:
                got = False
                sample = receive()
                while sample is not None:
                    memmove(frame_addr, sample.payload_ptr, fsize)
                    sample.delete()
                    if got:
                        skipped += 1
                    got = True
                    sample = receive()
                if got:
                    t_recv = now()
                    aligned = align() if align is not None else None
                    cmd = step(frame)
                    if not isinstance(cmd, ctype):
                        raise TypeError(f"step() returned {type(cmd).__name__}, not {ctype.__name__}")
                    fp = frame.publish_time_ns
                    cmd.tick = last_tick = frame.tick
                    cmd.frame_publish_time_ns = fp
                    cmd.receive_time_ns = t_recv
                    try:
                        out = loan()
                        t_pub = now()
                        cmd.publish_time_ns = t_pub
                        memmove(out.payload_ptr, byref(cmd), csize)
                        out.assume_init().send()
                    except send_errors:
                        t_pub = now()
                        failures += 1
                    if bell is not None:
                        bell.ring(doorbell.PLANT)
                        waiting_since = t_pub
                    if aligned is not None:
                        # After the answer: the event is not what the plant waits for.
                        self._event(c.EVENT_CONTROLLER_ALIGNED, frame.tick, frame.sim_time_ns,
                                    0.0, (int(aligned), 0, 0, 0))
                    rec_jitter(t_recv - fp)
                    rec_exec(t_pub - t_recv)
                    # Realtime only: in lockstep nothing waits on the clock.
                    if realtime and t_pub - fp > period:
                        misses += 1
                    last_pub = fp
                    last_sim = frame.sim_time_ns
                    frames += 1
                t = now()
                if t >= next_hk:
                    next_hk = t + HOUSEKEEPING_NS
                    if hk is not None:
                        _finish(hk)
                    hk = self._housekeeping((frames, misses, skipped, last_tick, last_sim),
                                            jitter.rotate(t), exec_.rotate(t))
                if got:
                    continue
                if frames == 0 and t >= next_hello:
                    # Until the first frame: keep the announcement reaching the plant (a
                    # subscriber that appeared after it was sent gets it from the
                    # history when the publisher updates its connections).
                    next_hello = t + HELLO_REFRESH_NS
                    try:
                        hello.update_connections()
                    except Exception:  # iceoryx2's own types; tried again 2 ms later
                        pass
                if not realtime:
                    if hk is not None:
                        hk = _advance(hk)
                    elif bell is None:
                        sched_yield()
                    elif t - waiting_since >= bell_spin:
                        # Spun long enough: sleep until the plant rings.
                        bell.arm(doorbell.CONTROLLER)
                        if has_samples():
                            bell.disarm(doorbell.CONTROLLER)
                        else:
                            bell.sleep(doorbell.CONTROLLER)
                    continue
                expected = last_pub + period
                if last_pub == 0 or t > expected + 2 * period:
                    # No frame for a while (start-up, plant gone): poll gently.
                    if hk is not None:
                        hk = _advance(hk)
                    else:
                        sleep(IDLE_SLEEP_S)
                elif t + spin < expected:
                    if hk is not None and t + spin + SLICE_ROOM_NS < expected:
                        hk = _advance(hk)
                    else:
                        sleep((expected - spin - t) * 1e-9)
        finally:
            self.frames, self.skipped, self.misses = frames, skipped, misses
            self.send_failures = failures
            self.last_tick, self.last_sim_ns = last_tick, last_sim
            if hk is not None:
                _finish(hk)

    def _take_align(self) -> bool | None:
        """Before answering a frame: the plant's command to align with, if it sent one
        (it is about to apply this controller's answers), given to the `align` hook;
        whether it aligned (None: nothing was sent)."""
        aligned = None
        sample = self.ports["align"].receive()
        while sample is not None:
            applied = self.command_type()
            ctypes.memmove(ctypes.addressof(applied), sample.payload_ptr, ctypes.sizeof(applied))
            sample.delete()
            aligned = bool(self.align(applied)) if self.align is not None else False
            sample = self.ports["align"].receive()
        return aligned

    # --- the end ----------------------------------------------------------------

    def final_telemetry(self) -> None:
        """The final statistics (the last interval's figures) and the stop event."""
        end = time.monotonic_ns()
        jit = self.jitter.rotate(end)
        exe = self.exec.rotate(end)
        tj = _finish(jit.tail((0.99, 0.999)))
        te = _finish(exe.tail((0.99,)))
        snap = (self.frames, self.misses, self.skipped, self.last_tick, self.last_sim_ns)
        self._publish_stats(snap, (jit.max_ns, tj[0], tj[1]), (exe.max_ns, te[0]), final=True)
        self._event(c.EVENT_SERVICE_STOP, self.last_tick, self.last_sim_ns, 0.0, (self.frames, 0, 0, 0))
        _finish(self.jitter.keep(jit))
        _finish(self.exec.keep(exe))

    def write_files(self) -> dict:
        """Writes the HdrHistogram files and the stats JSON; returns the stats."""
        if self.opts.hist_dir:
            for what, rec in (("jitter", self.jitter), ("exec", self.exec)):
                base = os.path.join(self.opts.hist_dir, f"controller-{what}")
                histogram.write_hlog(
                    base + ".hlog", rec.log, self.start_ns,
                    f"maglev-rt controller ({self.name}, python-sdk): values in ns; "
                    f"one interval per ~{rec.width} s",
                )
                histogram.write_hgrm(base + ".hgrm", rec.total)
        extra = {
            "command_publisher_id": f"{self.publisher_id:032x}",
            "controller_name": self.name,
            "frames_skipped": self.skipped,
            "gc_collections_in_loop": self.gc_collections,
            "gc_frozen_objects": self.gc_frozen,
            "mode": self.s.mode,
            "python": platform.python_version(),
            "runner": "python-sdk",
            "sdk_version": VERSION,
            "send_failures": self.send_failures,
            "telemetry_send_failures": self.telemetry_failures,
        }
        stats = {
            "service": "controller",
            "pid": os.getpid(),
            "rt": self.grant.to_json(),
            "ticks": self.frames,
            "deadline_misses": self.misses,
            "overruns": self.skipped,
            "period_jitter_ns": histogram.percentiles(self.jitter.total),
            "exec_ns": histogram.percentiles(self.exec.total),
            "extra": extra,
        }
        if self.opts.stats:
            with open(self.opts.stats, "w", encoding="utf-8") as f:
                f.write(json.dumps(stats, indent=2, ensure_ascii=False) + "\n")
        return stats

    def close(self) -> None:
        """Releases the ports, then the streams and the node (their shared memory)."""
        for port in self.ports.values():
            port.delete()
        self.ports.clear()
        self.factories = ()
        self.node = None
        if self.bell is not None:
            self.bell.close()
            self.bell = None


def _collections() -> int:
    """Garbage collections so far, all generations."""
    return sum(g["collections"] for g in gc.get_stats())


def run(step: Step, setup: Callable[[Context], None] | None = None, name: str | None = None, *,
        argv: list[str] | None = None, sensor_type: type = c.SensorFrame,
        command_type: type = c.ActuatorCommand, align: Align | None = None) -> NoReturn:
    """Runs the controller service for `step` until SIGINT/SIGTERM, then exits the
    process: status 0 after a clean stop, 2 after a failure.

    Args:
        step: called once per sensor frame with the `SensorFrame` (an object reused
            for every frame: copy what you keep) and returns an `ActuatorCommand`
            with `control_currents_a`, `axial_imbalance_a`, `controller_id` and
            `status` filled in; the runner fills `tick`, `frame_publish_time_ns`,
            `receive_time_ns` and `publish_time_ns`. Returning the same command
            object every time saves an allocation.
        setup: called once with a `Context` (config, machine, period) before any
            port exists: build gains, filters and state here, not in `step`.
        name: the controller's name in its log lines and stats (default: the script's
            file name).
        argv: the command line to parse (default `sys.argv[1:]`; see
            `maglev_sdk.config` for the flags and their environment variables).
        sensor_type, command_type: the payload types to speak; leave the defaults
            (other types exist to test the contract check).
        align: the bumpless-transfer hook (as the Rust `Controller::align`): called
            with the `ActuatorCommand` the plant applied last, once, just before the
            frame whose answer is the first the plant applies from this controller
            (a switch to it); sets the controller's state (its integrators) so that
            its output continues from that command, and returns whether it did.
            Default none: the switch then jumps by the difference of the commands.
    """
    name = name or os.path.basename(sys.argv[0] or "controller") or "controller"
    code = _serve(step, setup, name, argv, sensor_type, command_type, align)
    # The service has stopped: a stop request now (the launcher sends one when the
    # plant ends the run) would only turn the exit status into "killed by a signal".
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    sys.stdout.flush()
    sys.stderr.flush()
    raise SystemExit(code)


def _machine(path: str | None) -> tuple[Machine | None, dict]:
    """The machine description at `path` (`MAGLEV_MACHINE`): the cone machine's as a
    `Machine` view and its JSON; another machine's (the MB motor's: probe and
    actuator planes, force limit) as JSON only."""
    if not path:
        return None, {}
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a maglev machine description (not a JSON object)")
    if data.get("machine", "cone") != "cone":
        return None, data
    return Machine(data, str(path)), data


def _serve(step: Step, setup, name: str, argv, sensor_type: type, command_type: type,
           align: Align | None) -> int:
    """The whole service; returns the exit status."""
    opts = parse_options(argv, prog=name)
    ipc.quiet()
    try:
        settings = resolve(opts)
        machine, machine_json = _machine(opts.machine)
    except (ValueError, OSError) as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        return 2
    r = _Runner(settings, opts, name, step, sensor_type, command_type, align)
    if setup is not None:
        try:
            setup(Context(settings, machine, name, machine_json))
        except Exception:
            r.log("error: the controller's set-up failed:\n" + traceback.format_exc().rstrip())
            return 2
    try:
        r.grant = rt.apply(settings.rt, name, settings.require_rt)
        r.gc_frozen = rt.freeze_gc()
        r.connect()
    except (ipc.IpcError, rt.RtRefused) as e:
        r.log(f"error: {e}")
        r.close()
        return 2
    except Exception:
        r.log("error: connecting to the plant failed:\n" + traceback.format_exc().rstrip())
        r.close()
        return 2
    code = 0
    before = _collections()
    gc.disable()
    try:
        r.loop()
    except Exception:
        r.log("error: the loop failed:\n" + traceback.format_exc().rstrip())
        code = 2
    finally:
        gc.enable()
        r.gc_collections = _collections() - before
    try:
        r.final_telemetry()
        stats = r.write_files()
    except Exception:
        r.log("error: writing the statistics failed:\n" + traceback.format_exc().rstrip())
        r.close()
        return 2
    r.close()
    r.log(
        f"{stats['ticks']} frames, {stats['deadline_misses']} late, {r.skipped} skipped, "
        f"exec p50 {stats['exec_ns']['p50']} ns p99 {stats['exec_ns']['p99']} ns"
    )
    return code
