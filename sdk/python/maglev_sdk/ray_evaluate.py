"""The cases of ``maglev evaluate --ray ADDRESS`` as Ray tasks.

``maglev evaluate`` starts this module (``python -m maglev_sdk.ray_evaluate``)
with the cases on its standard input, one JSON object per line::

    {"index": 0, "args": ["--suite", "/abs/suite.toml", "--case", "step-position"]}

and a header line first::

    {"address": "127.0.0.1:6379", "maglev": "/abs/maglev", "env": {...},
     "cpus_per_case": 2, "timeout_s": 600}

Each case becomes one Ray task that runs ``maglev evaluate ARGS --records-only``
on a worker (the maglev binary, the suite and the controller must be at the
same paths on every worker: a shared file system, or Ray's runtime environment)
and returns the case record that command prints. Ray schedules, places and
retries the tasks; this module only submits them and collects the records.
A task whose worker dies is retried once by Ray (``max_retries=1``); if it dies
again the case is marked failed with the reason. Progress goes to standard
error (``done N/M``), the records to standard output (one JSON line each, with
its ``index``, after the marker ``maglev-record ``), after a first such line with
the cluster's size (``{"cluster": {"nodes": N, "cpus": C}}``). Nothing else
reaches standard output: before Ray is imported the driver keeps a private copy
of it for the records and points its file descriptor 1 at standard error, where
Ray's own messages then go (its raylet's "a worker died" lines, printed from
another thread, once landed in the middle of a record's line, and the record
was lost).

Why a Python driver and not a Rust client: Ray's task API is Python's (and
Java's/C++'s); the driver is the only piece that needs Ray, so ``maglev`` keeps no
Ray dependency and the cluster needs nothing of maglev's but the binary.

Test hook (documented, off unless set): ``MAGLEV_RAY_TEST_DIE`` in a task's
environment makes its worker process exit before running the case: ``once:PATH``
only on the attempt that finds no file at PATH (it creates it), ``always`` on
every attempt. The end-to-end test uses it to show the retry and the failure.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
from typing import Any

CONNECT_TIMEOUT_S = 30


def _die_for_test(env: dict[str, str]) -> None:
    spec = env.get("MAGLEV_RAY_TEST_DIE", "")
    if spec == "always":
        os._exit(17)
    if spec.startswith("once:"):
        path = spec[len("once:"):]
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return
        os.close(fd)
        os._exit(17)


def run_case(maglev: str, args: list[str], env: dict[str, str], timeout_s: float) -> dict[str, Any]:
    """Runs one case with ``maglev evaluate ARGS --records-only`` here; its record."""
    _die_for_test(env)
    with tempfile.TemporaryDirectory(prefix="maglev-ray-") as out:
        try:
            p = subprocess.run(
                [maglev, "evaluate", *args, "--records-only", "--quiet", "--jobs", "1", "--out", out],
                capture_output=True,
                text=True,
                env={**os.environ, **env},
                timeout=timeout_s,
                check=False,
            )
        except FileNotFoundError:
            return {"error": f"the maglev binary {maglev} is not on this worker ({socket.gethostname()})"}
        except subprocess.TimeoutExpired:
            return {"error": f"the case took longer than {timeout_s:.0f} s on {socket.gethostname()}"}
    if p.returncode not in (0, 1):
        tail = "\n".join(p.stderr.strip().splitlines()[-6:])
        return {"error": f"maglev evaluate exited {p.returncode} on {socket.gethostname()}: {tail}"}
    try:
        records = json.loads(p.stdout)
    except json.JSONDecodeError as e:
        return {"error": f"maglev evaluate printed no records on {socket.gethostname()}: {e}"}
    if len(records) != 1:
        return {"error": f"expected one record, got {len(records)}"}
    return records[0]


def _reachable(address: str) -> None:
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise SystemExit(f"--ray {address}: give the head node as HOST:PORT (ray start --head prints it)")
    try:
        with socket.create_connection((host, int(port)), timeout=5):
            pass
    except OSError as e:
        raise SystemExit(f"cannot reach the Ray cluster at {address}: {e}") from None


def _connect(address: str) -> None:
    import ray  # only the driver needs Ray

    def _late(_sig: int, _frame: Any) -> None:
        raise TimeoutError

    signal.signal(signal.SIGALRM, _late)
    signal.alarm(CONNECT_TIMEOUT_S)
    try:
        ray.init(address=address, logging_level="ERROR", log_to_driver=False)
    except TimeoutError:
        raise SystemExit(f"the Ray cluster at {address} did not accept the driver within {CONNECT_TIMEOUT_S} s") from None
    except Exception as e:  # Ray raises several types for a bad cluster
        raise SystemExit(f"cannot join the Ray cluster at {address}: {e}") from None
    finally:
        signal.alarm(0)


PREFIX = "maglev-record "

# The records' own copy of standard output (see the module doc): set by main.
_RECORDS = None


def _keep_stdout_for_records() -> None:
    """Keeps standard output for the records only; everything else written to
    file descriptor 1 from now on (Ray's messages) goes to standard error."""
    global _RECORDS
    sys.stdout.flush()
    _RECORDS = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)


def _say(obj: dict[str, Any]) -> None:
    """One marked line for maglev on the records' standard output."""
    out = _RECORDS if _RECORDS is not None else sys.stdout
    out.write(PREFIX + json.dumps(obj) + "\n")
    out.flush()


def main() -> int:
    lines = [json.loads(l) for l in sys.stdin if l.strip()]
    if not lines:
        raise SystemExit("ray_evaluate: no header on standard input")
    head, cases = lines[0], lines[1:]
    _keep_stdout_for_records()
    _reachable(head["address"])
    _connect(head["address"])
    import ray

    nodes = [n for n in ray.nodes() if n.get("Alive")]
    cpus = ray.cluster_resources().get("CPU", 0)
    _say({"cluster": {"nodes": len(nodes), "cpus": cpus}})
    task = ray.remote(num_cpus=head.get("cpus_per_case", 2), max_retries=1)(run_case)
    pending = {
        task.remote(head["maglev"], c["args"], {**head.get("env", {}), **c.get("env", {})}, head.get("timeout_s", 600)): c["index"]
        for c in cases
    }
    done = 0
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        ref = ready[0]
        index = pending.pop(ref)
        try:
            record = ray.get(ref)
        except ray.exceptions.WorkerCrashedError:
            record = {"error": "its Ray worker died twice (the case was retried once)"}
        except ray.exceptions.RayError as e:
            record = {"error": f"Ray: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"}
        record["index"] = index
        _say(record)
        done += 1
        print(f"done {done}/{len(cases)}", file=sys.stderr, flush=True)
    ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
