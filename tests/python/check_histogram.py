"""The Python SDK's interval log (`maglev_sdk.histogram.Recorder`) over 1100
one-second intervals: every count is kept through the log's halvings, each entry
holds each bucket once, complete entries are packed (the one being filled is a
dict), and a packed entry takes at
most a third of the memory of the dict it replaced. Prints "ok" or fails."""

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
    complete = r.log if r.filled == r.width else r.log[:-1]
    for e in r.log:
        keys = [k for k, _ in e.counts.items()]
        assert len(keys) == len(set(keys)), "a bucket twice in one entry"
    for e in complete:
        assert isinstance(e.counts, h.Packed), type(e.counts)
    # Memory per one-second interval of 10 000 values, against a plain dict.
    r = h.Recorder(0)
    run_intervals(r, rng, 0, 10, 10_000)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    run_intervals(r, rng, 10, 70, 10_000)
    packed = (tracemalloc.get_traced_memory()[0] - before) / 60
    buckets = len(r.log[-1].counts)
    as_dict = {i: 1 for i in range(100_000, 100_000 + buckets)}
    dict_bytes = sys.getsizeof(as_dict) + 28 * buckets
    assert packed < dict_bytes / 3, (packed, dict_bytes, buckets)
    print("ok", int(packed), int(dict_bytes), buckets)


if __name__ == "__main__":
    main()
