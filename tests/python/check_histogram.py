"""The Python SDK's interval log (`maglev_sdk.histogram.Recorder`) over 1100
one-second intervals: every count is kept through the log's halvings, the total
and every entry are the preallocated dense arrays, and the recorder's memory does
not grow with the run (60 intervals of 10 000 values after the first ten add less
than 64 KiB). Prints "ok" or fails."""

import random
import sys
import tracemalloc

from maglev_sdk import histogram as h


def run_intervals(r: h.Recorder, rng: random.Random, first: int, last: int, per: int) -> int:
    n = 0
    for k in range(first, last):
        for _ in range(per):
            r.record(int(rng.lognormvariate(10.5, 0.3)))
            n += 1
        iv = r.rotate((k + 1) * 10**9)
        for _ in r.keep(iv):
            pass
    return n


def main() -> None:
    rng = random.Random(1)
    r = h.Recorder(0)
    n = run_intervals(r, rng, 0, 1100, 300)
    total = sum(r.total.values())
    logged = sum(c for e in r.log for _, c in e.counts.items())
    assert n == total == logged, (n, total, logged)
    assert len(r.log) <= h.MAX_LOG_INTERVALS and r.width >= 1100 // h.MAX_LOG_INTERVALS, (
        r.width,
        len(r.log),
    )
    for e in r.log:
        assert isinstance(e.counts, h.Dense), type(e.counts)
    assert isinstance(r.total, h.Dense)
    # No growth with the run: the memory a recorder takes is taken when it is made.
    r = h.Recorder(0)
    run_intervals(r, rng, 0, 10, 10_000)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    run_intervals(r, rng, 10, 70, 10_000)
    grown = tracemalloc.get_traced_memory()[0] - before
    assert grown < 64 * 1024, grown
    # The percentiles of the dense total are those of the values' buckets.
    p = h.percentiles(r.total)
    assert p["count"] == 700_000 and p["min"] <= p["p50"] <= p["p99"] <= p["max"], p
    print("ok", grown, len(r.total))


if __name__ == "__main__":
    main()
