"""Reads a maglev run.mcap with the official `mcap` reader and its ROS 2 decoder
(`mcap-ros2-support`) only, no project code: decodes every message (CDR, checked
against the field list of its channel's ros2msg schema) and prints a JSON summary. With --partial the file may be truncated (a killed
logger): messages are read in order until the data runs out.

usage: python3 check_mcap.py FILE [--partial]
"""
import collections
import json
import sys

import math

from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory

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
        factories = [DecoderFactory()]
        reader = (NonSeekingReader(f, decoder_factories=factories) if partial
                  else make_reader(f, decoder_factories=factories))
        # In file order: log-time ordering would load everything first, and a
        # truncated file raises at its unfinished last chunk.
        it = reader.iter_decoded_messages(log_time_order=False)
        while True:
            try:
                schema, channel, message, decoded_msg = next(it)
            except StopIteration:
                break
            except Exception as e:  # truncated file: the reader runs out of data
                if not partial:
                    raise
                stopped_early = f"{type(e).__name__}: {e}"
                break
            counts[channel.topic] += 1
            props = {line.split("#")[0].split()[1]
                     for line in schema.data.decode().splitlines()
                     if line.split("#")[0].strip()}
            msg = {k: getattr(decoded_msg, k) for k in decoded_msg.__slots__}
            if set(msg) != props or schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
                bad.append((channel.topic, sorted(set(msg) ^ props)))
                continue
            decoded[channel.topic] += 1
            if channel.topic == "/maglev/events" and msg["kind"] == EVENT_SERVICE_START:
                services_started.add(SERVICE_NAMES.get(msg["service"], "unknown"))
            if channel.topic == "/maglev/truth":
                truth_safe_state += msg["flags"] & 1
                currents = msg["applied_currents_a"] + [msg["axial_imbalance_a"]]
                max_applied = max([max_applied] + [abs(v) for v in currents if math.isfinite(v)])
            if channel.topic == "/maglev/stats" and msg["is_final"] == 1:
                # JSON-friendly: lists, and non-finite floats as None.
                clean = {k: (list(v) if isinstance(v, (list, tuple, bytes)) else v)
                         for k, v in msg.items()}
                clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                         for k, v in clean.items()}
                final_stats[SERVICE_NAMES.get(msg["service"], "unknown")] = clean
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
