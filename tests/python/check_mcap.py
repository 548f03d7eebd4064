"""Reads a maglev run.mcap with the official `mcap` reader only (no project code):
decodes every message (JSON, checked against its channel's JSON Schema property
list) and prints a JSON summary. With --partial the file may be truncated (a killed
logger): messages are read in order until the data runs out.

usage: python3 check_mcap.py FILE [--partial]
"""
import collections
import json
import sys

from mcap.reader import NonSeekingReader, make_reader

# Codes of the contract (docs/contract.md): service ids and the start event kind.
SERVICE_NAMES = {1: "plant", 2: "controller", 3: "logger"}
EVENT_SERVICE_START = 1


def main() -> int:
    path = sys.argv[1]
    partial = "--partial" in sys.argv[2:]
    counts = collections.Counter()
    decoded = collections.Counter()
    bad = []
    services_started = set()
    final_stats = {}
    truth_safe_state = 0
    max_applied = 0.0
    stopped_early = None
    with open(path, "rb") as f:
        reader = NonSeekingReader(f) if partial else make_reader(f)
        # In file order: log-time ordering would load everything first, and a
        # truncated file raises at its unfinished last chunk.
        it = reader.iter_messages(log_time_order=False)
        while True:
            try:
                schema, channel, message = next(it)
            except StopIteration:
                break
            except Exception as e:  # truncated file: the reader runs out of data
                if not partial:
                    raise
                stopped_early = f"{type(e).__name__}: {e}"
                break
            counts[channel.topic] += 1
            props = set(json.loads(schema.data)["properties"])
            msg = json.loads(message.data)
            if set(msg) != props:
                bad.append((channel.topic, sorted(set(msg) ^ props)))
                continue
            decoded[channel.topic] += 1
            if channel.topic == "/maglev/events" and msg["kind"] == EVENT_SERVICE_START:
                services_started.add(SERVICE_NAMES.get(msg["service"], "unknown"))
            if channel.topic == "/maglev/truth":
                truth_safe_state += msg["flags"] & 1
                currents = msg["applied_currents_a"] + [msg["axial_imbalance_a"]]
                max_applied = max([max_applied] + [abs(v) for v in currents if v is not None])
            if channel.topic == "/maglev/stats" and msg["is_final"] == 1:
                final_stats[SERVICE_NAMES.get(msg["service"], "unknown")] = msg
    print(json.dumps({
        "counts": counts,
        "decoded": decoded,
        "bad": bad[:10],
        "services_started": sorted(services_started),
        "final_stats": final_stats,
        "truth_safe_state_flags": truth_safe_state,
        "max_abs_applied_current_a": max_applied,
        "stopped_early": stopped_early,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
