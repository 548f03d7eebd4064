"""iceoryx2 plumbing of the Python runner: the node, the plant's streams, the ports.

The plant owns every stream of a namespace (`maglev/<namespace>/<stream>`): it
creates them, and a controller opens them, waiting for them to appear. A stream that
exists with another payload type (another type name or size) is a contract
mismatch, reported as `ContractMismatch` naming the stream and what this side
speaks. The streams' attributes (one publisher on `sensor` and `command`, deep
subscriber buffers with safe overflow, history on `stats`, `events`, `handshake`)
are the plant's; a port opened here takes them as they are.

Samples are copied in and out of shared memory with `ctypes.memmove`, and every
received sample is released at once: holding loans across iterations would end in
`ExceedsMaxBorrows`.
"""

from __future__ import annotations

import os
import ctypes
import time
from typing import Callable

import iceoryx2 as iox2

#: How long to wait between two attempts to open a stream that does not exist yet.
RETRY_S = 0.005

# The plant has not created the stream (yet): try again.
_NOT_THERE = ("DoesNotExist", "IsMarkedForDestruction", "HangsInCreation")


class IpcError(RuntimeError):
    """An iceoryx2 set-up step failed; the message says which and why."""


class ContractMismatch(IpcError):
    """A stream exists with a payload type other than the one this side speaks."""

    def __init__(self, service: str, payload: type) -> None:
        """The mismatch of `service` for this side's `payload` type."""
        self.service = service
        self.payload = payload
        super().__init__(
            f"`{service}`: contract mismatch: this controller speaks `{payload.type_name()}` "
            f"({ctypes.sizeof(payload)} bytes) and the plant's stream carries another payload "
            "(type name or size): the two sides were built against different contract versions"
        )


def quiet() -> None:
    """Keeps iceoryx2 to errors unless `IOX2_LOG_LEVEL` says otherwise."""
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)


def service_name(namespace: str, stream: str) -> str:
    """`maglev/<namespace>/<stream>`."""
    return f"maglev/{namespace}/{stream}"


DOMAIN_ENV = "MAGLEV_IOX_DOMAIN"


def domain():
    """This process's iceoryx2 domain, from `MAGLEV_IOX_DOMAIN` (as the Rust
    services read it): processes of different domains on one host do not see each
    other (`maglev run --via-zenoh` puts the controller in its own). None when
    unset or empty; a name is 1 to 16 characters of a-z, 0-9 and `_`."""
    v = os.environ.get(DOMAIN_ENV, "")
    if not v:
        return None
    if len(v) > 16 or not all(c.islower() and c.isascii() or c.isdigit() or c == "_" for c in v):
        raise IpcError(
            f"{DOMAIN_ENV} = {v!r}: an iceoryx2 domain is 1 to 16 characters of a-z, 0-9 and _"
        )
    return v


def node(name: str):
    """This process's node, configured like the Rust services' nodes: iceoryx2's
    defaults, except that a node does not clean up other, dead nodes when it is
    dropped (the launcher reaps them), and iceoryx2 leaves the signals alone (the
    runner handles SIGINT and SIGTERM itself)."""
    config = iox2.config.default()
    config.global_cfg.node.cleanup_dead_nodes_on_destruction = False
    d = domain()
    if d is not None:
        config.global_cfg.prefix = iox2.FileName.new(f"iox2_{d}_")
    try:
        return (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(name))
            .config(config)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
    except Exception as e:  # iceoryx2 raises its own exception types
        raise IpcError(f"creating the iceoryx2 node `{name}`: {e}") from e


def _builder(node, service: str):
    """The service builder of `service`."""
    try:
        return node.service_builder(iox2.ServiceName.new(service))
    except Exception as e:  # iceoryx2 raises its own exception types
        raise IpcError(f"`{service}` is not a valid iceoryx2 service name: {e}") from e


def open_stream(node, namespace: str, stream: str, payload: type, deadline_ns: int,
                stop: Callable[[], bool]):
    """Opens `stream`, which the plant creates, waiting for it until `deadline_ns`
    (CLOCK_MONOTONIC) or until `stop()` is true; returns its port factory."""
    service = service_name(namespace, stream)
    builder = _builder(node, service)
    while True:
        try:
            return builder.publish_subscribe(payload).open()
        except iox2.PublishSubscribeOpenError as e:
            why = str(e.args[0]) if e.args else str(e)
            if why == "IncompatibleTypes":
                raise ContractMismatch(service, payload) from e
            if why not in _NOT_THERE:
                raise IpcError(f"opening `{service}`: {why}") from e
            if time.monotonic_ns() >= deadline_ns or stop():
                raise IpcError(
                    f"`{service}` was not created in time: is the plant running in this namespace?"
                ) from e
            time.sleep(RETRY_S)


def try_open_stream(node, namespace: str, stream: str, payload: type):
    """Opens `stream` if it exists (looked for once, not waited for); None if not."""
    service = service_name(namespace, stream)
    builder = _builder(node, service)
    try:
        return builder.publish_subscribe(payload).open()
    except iox2.PublishSubscribeOpenError as e:
        why = str(e.args[0]) if e.args else str(e)
        if why == "IncompatibleTypes":
            raise ContractMismatch(service, payload) from e
        if why in _NOT_THERE:
            return None
        raise IpcError(f"opening `{service}`: {why}") from e


def publisher(factory, namespace: str, stream: str, role: str):
    """A publisher on `stream`; the stream's publisher limit reached means that
    another `role` is running in the namespace."""
    service = service_name(namespace, stream)
    try:
        return factory.publisher_builder().create()
    except iox2.PublisherCreateError as e:
        if "ExceedsMaxSupportedPublishers" in str(e):
            raise IpcError(
                f"`{service}` already has a publisher: another {role} is running in namespace "
                f"`{namespace}` (only one may publish it at a time)"
            ) from e
        raise IpcError(f"creating a port on `{service}`: {e}") from e


def subscriber(factory, namespace: str, stream: str):
    """A subscriber on `stream` with the deepest buffer the stream allows."""
    try:
        depth = factory.static_config.subscriber_max_buffer_size
        return factory.subscriber_builder().buffer_size(depth).create()
    except Exception as e:  # iceoryx2 raises its own exception types
        raise IpcError(f"creating a port on `{service_name(namespace, stream)}`: {e}") from e


def send(pub, value: ctypes.Structure) -> bool:
    """Copies `value` into a loaned sample and sends it; False if iceoryx2 refused
    (to be counted: the caller must not stop on it)."""
    try:
        sample = pub.loan_uninit()
        ctypes.memmove(sample.payload_ptr, ctypes.byref(value), ctypes.sizeof(value))
        sample.assume_init().send()
        return True
    except Exception:  # iceoryx2 raises its own exception types
        return False


def receive(sub, into: ctypes.Structure) -> bool:
    """Copies the next queued sample into `into` and releases it at once; False when
    the queue is empty."""
    sample = sub.receive()
    if sample is None:
        return False
    ctypes.memmove(ctypes.byref(into), sample.payload_ptr, ctypes.sizeof(into))
    sample.delete()
    return True
