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
"""
import ctypes
import os
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "sdk" / "python"))

import iceoryx2 as iox2  # noqa: E402

from maglev_sdk import contract as c  # noqa: E402


def node():
    iox2.set_log_level(iox2.LogLevel.Error)
    return iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)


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


def main():
    what, ns = sys.argv[1], sys.argv[2]
    if what == "precreate":
        return precreate(ns)
    if what == "intrude":
        return intrude(ns, float(sys.argv[3]))
    if what == "announce":
        return announce(ns, sys.argv[3], int(sys.argv[4]))
    raise SystemExit(f"unknown action {what}")


if __name__ == "__main__":
    sys.exit(main())
