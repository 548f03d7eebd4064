"""The controller's options and run configuration, read as the Rust runner reads them.

Every option is a command-line flag with an environment fallback; `maglev run
--controller-cmd` passes them in the environment:

| flag | environment | meaning |
| --- | --- | --- |
| `--config FILE` | `MAGLEV_CONFIG` | run config TOML (`[run]`, `[controller]`, `[rt.controller]`) |
| `--namespace NS` | `MAGLEV_NAMESPACE` | iceoryx2 namespace (overrides `[run] namespace`) |
| `--mode MODE` | `MAGLEV_MODE` | `realtime` or `lockstep` (overrides `[run] mode`) |
| `--stats PATH` | `MAGLEV_STATS` | stats JSON written at exit |
| `--hist-dir DIR` | `MAGLEV_HIST_DIR` | folder of the `.hlog` / `.hgrm` files |
| `--nonce N` | `MAGLEV_NONCE` | the launcher's nonce for the handshake (decimal u64) |
| `--machine FILE` | `MAGLEV_MACHINE` | machine JSON (`maglev model allocation --json`) |
| | `MAGLEV_RT_PRIORITY` | realtime: the SCHED_FIFO priority instead of `[rt.controller] priority`, 0 SCHED_OTHER (`maglev run` gives the fallback one less than the active controller's, a shadow 0) |
| `--name NAME` | `MAGLEV_CONTROLLER_NAME` | its name in the run's `[[controllers]]` (default `main`): it publishes on that name's command stream |
| `--require-rt` | | any refused real-time request is fatal |

Missing tables and keys take the defaults of the Rust side (`RunSection`,
`ControllerConfig`, `RtSection`): a missing `[rt.controller]` means core 1, SCHED_FIFO
80, a table that is there but lacks a key takes the key's own default (no core,
priority 0), exactly as serde fills them in.
"""

from __future__ import annotations

import argparse
import math
import os
import tomllib
from dataclasses import dataclass

from .rt import RtSpec

MODES = ("realtime", "lockstep")
MAIN_CONTROLLER = "main"
MAX_CONTROLLER_NAME = 24


def _controller_name(text: str) -> str:
    """A controller name: 1 to 24 of a-z, 0-9, `-`, `_`, starting with a letter."""
    ok = (0 < len(text) <= MAX_CONTROLLER_NAME and text[0].isascii() and text[0].islower()
          and all(ch.isascii() and (ch.islower() or ch.isdigit() or ch in "-_") for ch in text))
    if not ok:
        raise argparse.ArgumentTypeError(
            f"controller name {text!r} must have 1 to {MAX_CONTROLLER_NAME} characters of a-z, "
            "0-9, `-` and `_`, and start with a letter")
    return text


@dataclass
class Options:
    """The command line (or `MAGLEV_*` environment) of a controller."""

    config: str | None = None
    namespace: str | None = None
    mode: str | None = None
    stats: str | None = None
    hist_dir: str | None = None
    nonce: int | None = None
    machine: str | None = None
    require_rt: bool = False
    name: str = "main"

    def command_stream(self) -> str:
        """The command stream of this controller's name: `command` for `main`,
        `command/<name>` for any other (as `maglev_types::command_service_name`)."""
        return "command" if self.name == MAIN_CONTROLLER else f"command/{self.name}"

    def align_stream(self) -> str:
        """The align stream of this controller's name: `align/<name>`, for `main` too
        (as `maglev_types::align_service_name`)."""
        return f"align/{self.name}"


def _u64(text: str) -> int:
    """A decimal u64 (for `--nonce`)."""
    try:
        value = int(text, 10)
    except ValueError:
        value = -1
    if not 0 <= value < 2**64:
        raise argparse.ArgumentTypeError(f"{text!r} is not a decimal u64")
    return value


def parse_options(argv: list[str] | None, prog: str | None = None) -> Options:
    """Parses `argv` (default `sys.argv[1:]`), each flag falling back to its
    environment variable (an empty variable counts as unset)."""

    def env(name: str) -> str | None:
        return os.environ.get(name) or None

    p = argparse.ArgumentParser(
        prog=prog,
        description="A maglev-rt controller (maglev_sdk.run): answers each sensor frame with a command.",
    )
    p.add_argument("--config", metavar="FILE", default=env("MAGLEV_CONFIG"),
                   help="run config TOML [env: MAGLEV_CONFIG]")
    p.add_argument("--namespace", metavar="NS", default=env("MAGLEV_NAMESPACE"),
                   help="iceoryx2 namespace, services maglev/<NS>/... [env: MAGLEV_NAMESPACE]")
    p.add_argument("--mode", choices=MODES, default=env("MAGLEV_MODE"),
                   help="realtime or lockstep (how the controller waits) [env: MAGLEV_MODE]")
    p.add_argument("--stats", metavar="PATH", default=env("MAGLEV_STATS"),
                   help="write the stats JSON here at exit [env: MAGLEV_STATS]")
    p.add_argument("--hist-dir", metavar="DIR", default=env("MAGLEV_HIST_DIR"),
                   help="write .hlog and .hgrm files of jitter and execution time into DIR "
                        "[env: MAGLEV_HIST_DIR]")
    p.add_argument("--nonce", metavar="N", type=_u64, default=env("MAGLEV_NONCE"),
                   help="the launcher's nonce, sent in the handshake [env: MAGLEV_NONCE]")
    p.add_argument("--machine", metavar="FILE", default=env("MAGLEV_MACHINE"),
                   help="machine JSON of `maglev model allocation --json` [env: MAGLEV_MACHINE]")
    p.add_argument("--require-rt", action="store_true",
                   help="make any refused real-time request fatal")
    p.add_argument("--name", metavar="NAME", type=_controller_name,
                   default=env("MAGLEV_CONTROLLER_NAME") or MAIN_CONTROLLER,
                   help="its name in the run's [[controllers]]: it publishes on that name's command "
                        "stream [env: MAGLEV_CONTROLLER_NAME] (default: main)")
    a = p.parse_args(argv)
    if a.mode is not None and a.mode not in MODES:
        p.error(f"MAGLEV_MODE must be one of {', '.join(MODES)}, got {a.mode!r}")
    return Options(a.config, a.namespace, a.mode, a.stats, a.hist_dir, a.nonce, a.machine,
                   a.require_rt, a.name)


@dataclass
class Settings:
    """What the runner needs from the options and the run config."""

    table: dict
    """The whole config file (empty without one)."""
    namespace: str
    mode: str
    connect_timeout_ms: int
    require_rt: bool
    rate_hz: float
    period_ns: int
    spin_ns: int
    """Busy-poll window before the next frame is due, ns (`[rt.controller] wait.spin_us`)."""
    rt: RtSpec
    """`[rt.controller]` as requested for this mode (lockstep keeps SCHED_OTHER)."""


def load_table(path: str | None) -> dict:
    """The config file as a dict (`{}` without a file)."""
    if path is None:
        return {}
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as e:
        raise ValueError(f"reading {path}: {e.strerror}") from e
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"parsing {path}: {e}") from e


def _rt_spec(rt: dict | None) -> tuple[RtSpec, int]:
    """`[rt.controller]` and its busy-poll window (µs), with the Rust defaults."""
    if rt is None:
        return RtSpec(), 50
    wait = rt.get("wait", {})
    return (
        RtSpec(
            # "none": unpinned (what a lockstep run's resolved config says).
            core=None if rt.get("core") == "none" else rt.get("core"),
            priority=int(rt.get("priority", 0)),
            lock_memory=bool(rt.get("lock_memory", True)),
            timer_slack_ns=int(rt.get("timer_slack_ns", 1)),
            cpu_dma_latency_us=int(rt.get("cpu_dma_latency_us", 0)),
        ),
        int(wait.get("spin_us", 30)),
    )


def resolve(opts: Options) -> Settings:
    """Reads the config file and applies the options over it."""
    table = load_table(opts.config)
    run = table.get("run", {})
    ctl = table.get("controller", {})
    mode = opts.mode or run.get("mode", "realtime")
    if mode not in MODES:
        raise ValueError(f"[run] mode must be one of {', '.join(MODES)}, got {mode!r}")
    rate = float(ctl.get("rate_hz", 10_000.0))
    if not (rate > 0.0 and rate != float("inf")):
        raise ValueError(f"[controller] rate_hz must be a positive number, got {rate}")
    rt_table = table.get("rt", {}).get("controller")
    spec, spin_us = _rt_spec(rt_table)
    below = os.environ.get("MAGLEV_RT_PRIORITY")
    if below and spec.priority > 0:
        # `maglev run` gives the fallback one priority less than the active
        # controller's and a shadow 0, SCHED_OTHER (as `--rt-priority` of the Rust
        # runner).
        spec.priority = int(below)
    if mode == "lockstep":
        # Lockstep is not timed: SCHED_FIFO would starve the normal-priority logger
        # sharing a core, and a core the config did not name is left free (lockstep
        # runs spread over the host's cores), as the Rust side does.
        spec.priority = 0
        if rt_table is None or "core" not in rt_table:
            spec.core = None
    return Settings(
        table=table,
        namespace=opts.namespace or str(run.get("namespace", "default")),
        mode=mode,
        connect_timeout_ms=int(run.get("connect_timeout_ms", 5000)),
        require_rt=opts.require_rt or bool(run.get("require_rt", False)),
        rate_hz=rate,
        period_ns=math.floor(1e9 / rate + 0.5),
        spin_ns=spin_us * 1000,
        rt=spec,
    )
