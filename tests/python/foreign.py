"""A foreign process on a maglev namespace, for the end-to-end tests of what the
plant refuses. Uses only the iceoryx2 Python binding and the generated contract
mirrors (sdk/python/maglev_sdk/contract.py), never the SDK's runner.

usage:
  python3 foreign.py precreate NS      create maglev/NS/command first, with two
                                       publishers allowed; hold it until killed
  python3 foreign.py intrude NS SECS   wait for a free publisher slot on
                                       maglev/NS/command (after the controller left),
                                       then answer every sensor frame for SECS s with
                                       1e6 A and the built-in's controller id 1
  python3 foreign.py announce NS NAME SIZE
                                       announce a controller that speaks command type
                                       NAME of SIZE bytes (an outdated SDK), then wait
  python3 foreign.py first NS DIR KIND announce before the real controller, with the
                                       nonce read from the plant's environment (the
                                       plant of run folder DIR): KIND thief (its own
                                       command publisher), ghost (a made-up publisher
                                       id), wrong-pid (its own publisher, the plant's
                                       pid); wait for the plant's verdict on it, print
                                       one JSON line, release everything and exit
  python3 foreign.py forge NS          once the plant's newest frame is past tick
                                       1000, publish one forgery of each kind the
                                       report or replay reads (plant:
                                       non_finite_state, controller_lost, a final
                                       LoopStats with 999 000 s of CPU, three times;
                                       launcher: controller_restarted; logger:
                                       recording_reduced); see whether the plant goes
                                       1000 ticks further (its frames not stopping
                                       for 2 s), print how many were sent, the
                                       tick they were sent at and whether the run
                                       went on after them ("run_went_on": false when the
                                       probe came too late: a loaded host, not a
                                       verdict on the run); then stay until the
                                       frames stop (a starved logger connects to
                                       a new publisher late)
  python3 foreign.py hog NS            take every free subscriber slot of
                                       maglev/NS/sensor, print how many (JSON),
                                       hold them until killed
  python3 foreign.py forge NS SECS     the same, then for SECS s a plant LoopStats
                                       (not final) every 5 ms with 10^9 deadline
                                       misses; print how many, exit
"""
import ctypes
import json
import os
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "sdk" / "python"))

import iceoryx2 as iox2  # noqa: E402

from maglev_sdk import contract as c  # noqa: E402
from maglev_sdk import ipc as sdk_ipc  # noqa: E402


def node():
    """A plain node, in the iceoryx2 domain of `MAGLEV_IOX_DOMAIN` if set (a
    probe on a `--via-zenoh` run's controller side)."""
    iox2.set_log_level(iox2.LogLevel.Error)
    config = iox2.config.default()
    d = sdk_ipc.domain()
    if d is not None:
        config.global_cfg.prefix = iox2.FileName.new(f"iox2_{d}_")
    return iox2.NodeBuilder.new().config(config).create(iox2.ServiceType.Ipc)


def open_retry(n, name, payload, secs=10.0):
    end = time.monotonic() + secs
    while True:
        try:
            return n.service_builder(iox2.ServiceName.new(name)).publish_subscribe(payload).open()
        except Exception:
            if time.monotonic() > end:
                raise
            time.sleep(0.005)


def precreate(ns):
    n = node()
    svc = (
        n.service_builder(iox2.ServiceName.new(f"maglev/{ns}/command"))
        .publish_subscribe(c.ActuatorCommand)
        .max_publishers(2)
        .create()
    )
    print("ready", flush=True)
    while True:
        time.sleep(0.1)
    del svc


def intrude(ns, secs):
    n = node()
    sensor = open_retry(n, f"maglev/{ns}/sensor", c.SensorFrame)
    command = open_retry(n, f"maglev/{ns}/command", c.ActuatorCommand)
    sub = sensor.subscriber_builder().create()
    # Wait until the real controller drives the plant (frames flow), then for its
    # publisher slot to become free.
    frame = c.SensorFrame()
    end = time.monotonic() + 30.0
    while frame.tick < 100:
        sample = sub.receive()
        if sample is None:
            if time.monotonic() > end:
                print("no frames", flush=True)
                return 1
            time.sleep(0.0001)
            continue
        ctypes.memmove(ctypes.byref(frame), sample.payload_ptr, ctypes.sizeof(frame))
        sample.delete()
    print("waiting for a free publisher slot", flush=True)
    end = time.monotonic() + 30.0
    while True:
        try:
            pub = command.publisher_builder().create()
            break
        except Exception:
            if time.monotonic() > end:
                print("no free slot", flush=True)
                return 1
            time.sleep(0.001)
    print("publishing", flush=True)
    stop = time.monotonic() + secs
    sent = 0
    while time.monotonic() < stop:
        sample = sub.receive()
        if sample is None:
            time.sleep(0.00005)
            continue
        ctypes.memmove(ctypes.byref(frame), sample.payload_ptr, ctypes.sizeof(frame))
        sample.delete()
        cmd = c.ActuatorCommand()
        cmd.tick = frame.tick
        cmd.frame_publish_time_ns = frame.publish_time_ns
        for i in range(c.LATERAL_CURRENTS):
            cmd.control_currents_a[i] = 1e6
        cmd.axial_imbalance_a = 1e6
        cmd.controller_id = 1
        cmd.publish_time_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        pub.send_copy(cmd)
        sent += 1
    print(f"sent {sent}", flush=True)
    return 0


def announce(ns, name, size):
    n = node()
    hello = open_retry(n, f"maglev/{ns}/handshake", c.Handshake)
    pub = hello.publisher_builder().create()
    h = c.Handshake()
    h.magic = c.HANDSHAKE_MAGIC
    h.contract_version = c.CONTRACT_VERSION
    h.runner = c.RUNNER_OTHER
    h.pid = os.getpid()
    h.nonce = int(os.environ.get("MAGLEV_NONCE", "0"))
    h.sensor_type_size = ctypes.sizeof(c.SensorFrame)
    h.command_type_size = size
    h.sensor_type_name[: len(c.SensorFrame.type_name())] = c.SensorFrame.type_name().encode()
    h.command_type_name[: len(name)] = name.encode()
    pub.send_copy(h)
    for _ in range(2000):
        pub.update_connections()
        time.sleep(0.005)
    return 0


def plant_of(run_dir):
    """The pid of the plant of the run folder `run_dir` (its --config is there)."""
    want = str(pathlib.Path(run_dir) / "config.toml").encode()
    end = time.monotonic() + 20.0
    while time.monotonic() < end:
        for p in pathlib.Path("/proc").iterdir():
            if not p.name.isdigit():
                continue
            try:
                args = (p / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"plant" in args and want in args:
                return int(p.name)
        time.sleep(0.005)
    raise SystemExit("no plant of " + run_dir)


def on_a_command_line(text):
    """Whether any process of the host has `text` in its command line."""
    for p in pathlib.Path("/proc").iterdir():
        try:
            if p.name.isdigit() and text.encode() in (p / "cmdline").read_bytes():
                return True
        except OSError:
            pass
    return False


def first(ns, run_dir, kind):
    plant = plant_of(run_dir)
    env = (pathlib.Path("/proc") / str(plant) / "environ").read_bytes().split(b"\0")
    nonces = [e.split(b"=", 1)[1] for e in env if e.startswith(b"MAGLEV_NONCE=")]
    nonce = int(nonces[0]) if nonces else 0
    n = node()
    hello = open_retry(n, f"maglev/{ns}/handshake", c.Handshake)
    events = open_retry(n, f"maglev/{ns}/events", c.Event)
    ev_sub = events.subscriber_builder().create()
    command = open_retry(n, f"maglev/{ns}/command", c.ActuatorCommand)
    own = None if kind == "ghost" else command.publisher_builder().create()
    pub = hello.publisher_builder().create()
    h = c.Handshake()
    h.magic = c.HANDSHAKE_MAGIC
    h.contract_version = c.CONTRACT_VERSION
    h.runner = c.RUNNER_OTHER
    h.pid = plant if kind == "wrong-pid" else os.getpid()
    h.nonce = nonce
    pid_id = 0x1234_5678_9ABC_DEF0_0FED_CBA9_8765_4321 if own is None else own.id.value
    h.command_publisher_id[0] = pid_id & ((1 << 64) - 1)
    h.command_publisher_id[1] = pid_id >> 64
    h.sensor_type_size = ctypes.sizeof(c.SensorFrame)
    h.command_type_size = ctypes.sizeof(c.ActuatorCommand)
    h.sensor_type_name[: len(c.SensorFrame.type_name())] = c.SensorFrame.type_name().encode()
    h.command_type_name[: len(c.ActuatorCommand.type_name())] = c.ActuatorCommand.type_name().encode()
    pub.send_copy(h)
    verdict = None
    end = time.monotonic() + 10.0
    ev = c.Event()
    while verdict is None and time.monotonic() < end:
        pub.update_connections()
        sample = ev_sub.receive()
        if sample is None:
            time.sleep(0.001)
            continue
        ctypes.memmove(ctypes.byref(ev), sample.payload_ptr, ctypes.sizeof(ev))
        sample.delete()
        if ev.service != c.SERVICE_PLANT or int(ev.value) != h.pid:
            continue
        if ev.kind == c.EVENT_HANDSHAKE_REFUSED:
            verdict = "refused %d" % ev.a[0]
        elif ev.kind == c.EVENT_CONTROLLER_BOUND:
            verdict = "bound"
    out = {
        "verdict": verdict,
        "nonce_found": nonce != 0,
        "nonce_on_a_command_line": nonce != 0 and on_a_command_line(str(nonce)),
    }
    print(json.dumps(out), flush=True)
    del pub, own
    return 0


def newest_tick(sub, frame):
    """Reads every frame waiting and keeps the newest in `frame`: a probe slower
    than the plant must not act on a tick the plant left long ago. Returns whether
    there was one."""
    got = False
    while True:
        sample = sub.receive()
        if sample is None:
            return got
        ctypes.memmove(ctypes.byref(frame), sample.payload_ptr, ctypes.sizeof(frame))
        sample.delete()
        got = True


def wait_for_tick(sub, tick, secs=60.0, quiet_s=None):
    """The newest frame once it is at `tick` or later; `None` if there were no
    frames for `secs` s (or, once frames came, for `quiet_s` s: the run ended)."""
    frame = c.SensorFrame()
    last = time.monotonic()
    seen = False
    while frame.tick < tick:
        if newest_tick(sub, frame):
            last, seen = time.monotonic(), True
            continue
        idle = time.monotonic() - last
        if idle > secs or (seen and quiet_s is not None and idle > quiet_s):
            return None
        time.sleep(0.0002)
    return frame


def forge(ns, flood_s=0.0):
    n = node()
    sensor = open_retry(n, f"maglev/{ns}/sensor", c.SensorFrame, 30.0)
    events = open_retry(n, f"maglev/{ns}/events", c.Event)
    stats = open_retry(n, f"maglev/{ns}/stats", c.LoopStats)
    sub = sensor.subscriber_builder().create()
    ev_pub = events.publisher_builder().create()
    st_pub = stats.publisher_builder().create()
    frame = wait_for_tick(sub, 1000, quiet_s=2.0)
    if frame is None:
        print(json.dumps({"events": 0, "stats": 0, "pid": os.getpid(), "run_went_on": False}), flush=True)
        return 0
    # Connected to every subscriber there now (the logger's), before sending.
    ev_pub.update_connections()
    st_pub.update_connections()
    now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
    forged = [
        (c.SERVICE_PLANT, c.EVENT_NON_FINITE_STATE, [0, 0, 0, 0], 0.0),
        (c.SERVICE_PLANT, c.EVENT_CONTROLLER_LOST, [1, 0, 0, 0], 0.0),
        (c.SERVICE_LAUNCHER, c.EVENT_CONTROLLER_RESTARTED, [1, 0, 9, 0], float(os.getpid())),
        (c.SERVICE_LOGGER, c.EVENT_RECORDING_REDUCED, [frame.tick + 1, 0, 1, 0], 0.0),
    ]
    for service, kind, a, value in forged:
        e = c.Event()
        e.service = service
        e.kind = kind
        e.tick = frame.tick
        e.sim_time_ns = frame.tick * 100_000
        e.publish_time_ns = now
        e.value = value
        for i, x in enumerate(a):
            e.a[i] = x
        ev_pub.send_copy(e)
    s = c.LoopStats()
    s.service = c.SERVICE_PLANT
    s.is_final = 1
    s.tick = frame.tick
    s.sim_time_ns = frame.tick * 100_000
    s.publish_time_ns = now
    s.iterations = frame.tick
    s.cpu_user_ns = 999_000 * 1_000_000_000
    # Three copies, 1 ms apart: one forged statistics sample was seen to miss
    # the logger now and then in realtime (the cause is not known yet).
    for _ in range(3):
        st_pub.send_copy(s)
        time.sleep(0.001)
    sent = 3
    if flood_s > 0.0:
        # Not final, so that a live reader that believed it would keep it as the
        # plant's newest: 10^9 deadline misses and 999 000 s of CPU.
        s.is_final = 0
        s.deadline_misses = 1_000_000_000
        end = time.monotonic() + flood_s
        while time.monotonic() < end:
            s.publish_time_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            st_pub.send_copy(s)
            sent += 1
            time.sleep(0.005)
    went_on = wait_for_tick(sub, frame.tick + 1000, quiet_s=2.0) is not None
    out = {"events": len(forged), "stats": sent, "pid": os.getpid()}
    out.update({"sent_at_tick": frame.tick, "run_went_on": went_on})
    print(json.dumps(out), flush=True)
    # Hold the publishers until the run's frames stop: a logger starved of CPU
    # on a loaded host connects to a new publisher only when it next drains,
    # and what a publisher sent is gone if it leaves before that.
    wait_for_tick(sub, 1 << 62, secs=2.0, quiet_s=2.0)
    return 0


def hog(ns):
    """Takes every free subscriber slot of the sensor stream, says how many, and
    holds them until killed."""
    n = node()
    sensor = open_retry(n, f"maglev/{ns}/sensor", c.SensorFrame, 30.0)
    held = []
    while True:
        try:
            held.append(sensor.subscriber_builder().create())
        except Exception:
            break
    print(json.dumps({"held": len(held), "pid": os.getpid()}), flush=True)
    while True:
        time.sleep(1)


def main():
    what, ns = sys.argv[1], sys.argv[2]
    if what == "precreate":
        return precreate(ns)
    if what == "intrude":
        return intrude(ns, float(sys.argv[3]))
    if what == "announce":
        return announce(ns, sys.argv[3], int(sys.argv[4]))
    if what == "forge":
        return forge(ns, float(sys.argv[3]) if len(sys.argv) > 3 else 0.0)
    if what == "hog":
        return hog(ns)
    if what == "first":
        return first(ns, sys.argv[3], sys.argv[4])
    raise SystemExit(f"unknown action {what}")


if __name__ == "__main__":
    sys.exit(main())
