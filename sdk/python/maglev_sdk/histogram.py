"""Latency recording for the controller loop, in HdrHistogram's buckets.

Recording must be cheap and must never do I/O in the loop, so a value (ns) is
counted in a plain dict keyed by its HdrHistogram bucket index: the buckets of a
histogram from 1 ns to 10 s at 3 significant digits, the one the Rust services use
(`Histogram::new_with_bounds(1, 10_000_000_000, 3)`: values below 2048 exact, above
that 2048 sub-buckets per power of two). About once a second the loop starts a new
interval (a new dict, O(1)). The rest is done by generators that the runner
advances in slices of ~10 µs while it waits for the next frame: the tail
percentiles of the ended interval for the loop statistics, and the merge of the
interval into the run's total and into the interval log. The log keeps at most 16
entries (reached after 16 s, so that its growth, about 0.2 MB, is over within a
soak's warm-up or a 60 s soak's first rows): a full log is halved by merging
neighbours, so a longer run gets longer intervals (an hour: 16 of 225 s) and memory
stays bounded. An entry once complete is packed into two
arrays (bucket index, count: 8 bytes a bucket instead of a dict's ~65), so that the
log grows five to eight times slower. Only at the end are the entries turned into
HdrHistogram objects (the `hdrhistogram` package), encoded and written: the
interval log (`.hlog`, V2 compressed, what `maglev report` reads) and the
percentile distribution (`.hgrm`, µs).

Percentiles follow the Rust `hdrhistogram` crate: the value at rank
`max(1, ceil(q · count))`, reported as the highest value equivalent to its bucket;
`max` is the highest and `min` the lowest equivalent value of the extreme buckets.
"""

from __future__ import annotations

import math
import time
from array import array
from typing import Generator, Iterable, Union

from hdrh.histogram import HdrHistogram

#: Highest trackable value, ns (10 s): larger values are counted as this.
HIGHEST_NS = 10_000_000_000
#: Significant decimal digits of the buckets.
SIGNIFICANT_DIGITS = 3
#: Most entries of an interval log (an even number); a full log is halved by merging
#: neighbours, and later entries span twice as many intervals.
MAX_LOG_INTERVALS = 16
#: Buckets merged between two yields when an interval is kept (~10 µs of work).
MERGE_SLICE = 128
#: Bucket indices the tail walk looks at between two yields (~10 µs of work).
WALK_SLICE = 128

_SUB_BITS = 11  # 2048 sub-buckets: 3 significant digits from 1 ns
_HALF_BITS = _SUB_BITS - 1


def lowest_value(i: int) -> int:
    """The lowest value counted in bucket `i`."""
    if i < 2048:
        return i
    shift = (i >> _HALF_BITS) - 1
    return ((i & 1023) | 1024) << shift


def highest_value(i: int) -> int:
    """The highest value counted in bucket `i`."""
    if i < 2048:
        return i
    shift = (i >> _HALF_BITS) - 1
    return ((((i & 1023) | 1024) + 1) << shift) - 1


class Packed:
    """Counts of a complete log entry: bucket indices and their counts, each bucket
    once, in two arrays."""

    __slots__ = ("keys", "vals")

    def __init__(self) -> None:
        """Empty."""
        self.keys = array("I")
        # Counts fit 32 bits: a log entry spans at most 1/8 of a run (the log
        # halves at 16 entries, merging two), and a run lasts at most 10 days at
        # 10 kHz: 1.1e9 < 2^32.
        self.vals = array("I")

    def items(self) -> Iterable[tuple[int, int]]:
        """(bucket index, count) pairs."""
        return zip(self.keys, self.vals)

    def __len__(self) -> int:
        return len(self.keys)


#: What an interval's counts are: a dict while it is filled, packed once complete.
Counts = Union[dict[int, int], Packed]


def _pack(d: Counts) -> Generator[None, None, Packed]:
    """Generator: `d` packed, yielding every `MERGE_SLICE` buckets."""
    if isinstance(d, Packed):
        return d
    p = Packed()
    n = 0
    for i, c in d.items():
        p.keys.append(i)
        p.vals.append(c)
        n += 1
        if n == MERGE_SLICE:
            n = 0
            yield
    return p


class Interval:
    """The counts of one interval: bucket index → count, between two stamps."""

    __slots__ = ("start_ns", "end_ns", "counts", "max_ns")

    def __init__(self, start_ns: int, end_ns: int, counts: Counts, max_ns: int) -> None:
        """An interval from `start_ns` to `end_ns` (CLOCK_MONOTONIC) with `counts`."""
        self.start_ns = start_ns
        self.end_ns = end_ns
        self.counts = counts
        self.max_ns = max_ns

    def tail(self, quantiles: Iterable[float]) -> Generator[None, None, list[int]]:
        """Generator: the values at the given quantiles (ns, 0 when empty), found by
        walking the buckets down from the largest; yields after each pass over the
        counts and every `WALK_SLICE` buckets, so that the caller can spread the work
        over its idle time (slices of ~10 µs), and returns the values in the order of
        `quantiles` (for tail quantiles the walk is short)."""
        counts = self.counts
        qs = list(quantiles)
        if not counts:
            return [0] * len(qs)
        total = sum(counts.values())
        yield
        i = max(counts)
        yield
        # Rank r (1-based, ascending) is reached going down once more than total - r
        # values lie at or above the bucket.
        above_limit = [total - max(1, math.ceil(q * total)) for q in qs]
        found: list[int] = [0] * len(qs)
        left = len(qs)
        above = 0
        steps = 0
        while left:
            c = counts.get(i)
            if c:
                above += c
                for k, limit in enumerate(above_limit):
                    if not found[k] and above > limit:
                        found[k] = highest_value(i)
                        left -= 1
            i -= 1
            steps += 1
            if steps == WALK_SLICE:
                steps = 0
                yield
        return found


def _merge(dst: dict[int, int], src: Counts) -> Generator[None, None, None]:
    """Generator: adds the counts of `src` to `dst`, yielding every `MERGE_SLICE` buckets."""
    n = 0
    for i, c in src.items():
        dst[i] = dst.get(i, 0) + c
        n += 1
        if n == MERGE_SLICE:
            n = 0
            yield


class Recorder:
    """One measured quantity of the loop (period jitter or execution time), ns.

    `record` counts into the current interval; `rotate` ends it (O(1)); `keep` then
    adds the ended interval to the whole-run `total` and to the interval `log`, in
    slices. The log holds at most `MAX_LOG_INTERVALS` entries: when it is full, pairs
    of neighbours are merged and every later entry spans twice as many intervals, so
    memory and the work at the end stay bounded however long the run.
    """

    __slots__ = ("counts", "max_ns", "start_ns", "log", "width", "filled", "total")

    def __init__(self, start_ns: int) -> None:
        """An empty recorder whose first interval starts at `start_ns`."""
        self.counts: dict[int, int] = {}
        self.max_ns = 0
        self.start_ns = start_ns
        self.log: list[Interval] = []
        self.width = 1  # intervals per log entry
        self.filled = 0  # intervals in the last log entry
        self.total: dict[int, int] = {}

    def record(self, v: int) -> None:
        """Counts one value, ns (a dict update: no I/O, about 0.5 µs)."""
        if v < 2048:
            i = v if v > 0 else 1
        else:
            if v > HIGHEST_NS:
                v = HIGHEST_NS
            s = v.bit_length() - _SUB_BITS
            i = (s << _HALF_BITS) + (v >> s)
        c = self.counts
        c[i] = c.get(i, 0) + 1
        if v > self.max_ns:
            self.max_ns = v

    def rotate(self, now_ns: int) -> Interval:
        """Ends the current interval at `now_ns` and starts the next (O(1)); returns
        the ended one, to be passed to `keep`."""
        iv = Interval(self.start_ns, now_ns, self.counts, self.max_ns)
        self.counts = {}
        self.max_ns = 0
        self.start_ns = now_ns
        return iv

    def keep(self, iv: Interval) -> Generator[None, None, None]:
        """Generator: adds the ended interval `iv` to the total and to the log,
        yielding every `MERGE_SLICE` buckets (call it once per interval, in order)."""
        yield from _merge(self.total, iv.counts)
        if self.log and self.filled < self.width:
            last = self.log[-1]
            assert isinstance(last.counts, dict)  # the entry being filled
            yield from _merge(last.counts, iv.counts)
            last.end_ns = iv.end_ns
            last.max_ns = max(last.max_ns, iv.max_ns)
            self.filled += 1
        else:
            self.log.append(iv)
            self.filled = 1
        if self.filled == self.width:
            # The last entry is complete.
            last = self.log[-1]
            last.counts = yield from _pack(last.counts)
        if len(self.log) == MAX_LOG_INTERVALS and self.filled == self.width:
            halved = []
            for a, b in zip(self.log[0::2], self.log[1::2]):
                merged: dict[int, int] = {}
                yield from _merge(merged, a.counts)
                yield from _merge(merged, b.counts)
                a.counts = yield from _pack(merged)
                a.end_ns = b.end_ns
                a.max_ns = max(a.max_ns, b.max_ns)
                halved.append(a)
            self.log = halved
            self.width *= 2
            self.filled = self.width


def percentiles(counts: dict[int, int]) -> dict[str, int]:
    """`{count, p50, p90, p99, p999, p9999, max, min}` of merged counts (ns), the
    percentile object of the Rust services' stats JSON (all 0 when empty)."""
    keys = ("p50", "p90", "p99", "p999", "p9999")
    out = {"count": 0, **{k: 0 for k in keys}, "max": 0, "min": 0}
    if not counts:
        return out
    order = sorted(counts)
    total = sum(counts.values())
    out["count"] = total
    ranks = [max(1, math.ceil(q * total)) for q in (0.5, 0.9, 0.99, 0.999, 0.9999)]
    seen = 0
    k = 0
    for i in order:
        seen += counts[i]
        while k < len(ranks) and seen >= ranks[k]:
            out[keys[k]] = highest_value(i)
            k += 1
        if k == len(ranks):
            break
    out["max"] = highest_value(order[-1])
    out["min"] = lowest_value(order[0])
    return out


def _hdr(counts: Counts) -> HdrHistogram:
    """An `hdrh` histogram holding `counts` (its buckets are the same)."""
    h = HdrHistogram(1, HIGHEST_NS, SIGNIFICANT_DIGITS)
    if len(counts):
        lo, hi, total = None, 0, 0
        for i, c in counts.items():
            h.counts[i] = c
            lo = i if lo is None or i < lo else lo
            hi = max(hi, i)
            total += c
        h.set_internal_tacking_values(lo, hi, total)
    return h


def write_hlog(path: str, intervals: list[Interval], base_ns: int, comment: str) -> None:
    """Writes an HdrHistogram interval log: one line per interval (start and length in
    s since `base_ns`, max in ns, the V2 compressed histogram in base64)."""
    wall = time.time() - (time.monotonic_ns() - base_ns) * 1e-9
    lines = [
        f"#{comment}\n",
        f"#[StartTime: {wall:.3f} (seconds since epoch)]\n",
        f"#[BaseTime: {wall:.3f} (seconds since epoch)]\n",
        '"StartTimestamp","Interval_Length","Interval_Max","Interval_Compressed_Histogram"\n',
    ]
    for iv in intervals:
        if not len(iv.counts):
            continue
        h = _hdr(iv.counts)
        start = max(0, iv.start_ns - base_ns) * 1e-9
        length = max(0, iv.end_ns - iv.start_ns) * 1e-9
        encoded = h.encode().decode("ascii")
        lines.append(f"{start:.3f},{length:.3f},{h.get_max_value():.3f},{encoded}\n")
    with open(path, "w", encoding="ascii") as f:
        f.writelines(lines)


def write_hgrm(path: str, counts: dict[int, int]) -> None:
    """Writes the percentile distribution of `counts` in HdrHistogram's `.hgrm` text
    format (5 ticks per half distance), values in µs, as the Rust services do."""
    h = _hdr(counts)
    scale = 1000.0
    lines = [f"{'Value':>12} {'Percentile':>14} {'TotalCount':>10} {'1/(1-Percentile)':>14}\n\n"]
    if counts:
        for it in h.get_percentile_iterator(5):
            q = it.percentile_level_iterated_to / 100.0
            value = it.value_iterated_to / scale
            cumulative = it.total_count_to_this_value
            if q < 1.0:
                lines.append(f"{value:12.3f} {q:2.12f} {cumulative:10d} {1.0 / (1.0 - q):14.2f}\n")
            else:
                lines.append(f"{value:12.3f} {q:2.12f} {cumulative:10d}\n")
    total = h.get_total_count()
    mean = h.get_mean_value() / scale if total else 0.0
    stdev = h.get_stddev() / scale if total else 0.0
    lines.append(f"#[Mean    = {mean:12.3f}, StdDeviation   = {stdev:12.3f}]\n")
    lines.append(f"#[Max     = {h.get_max_value() / scale:12.3f}, Total count    = {total:12d}]\n")
    lines.append(f"#[Buckets = {h.bucket_count:12d}, SubBuckets     = {h.sub_bucket_count:12d}]\n")
    with open(path, "w", encoding="ascii") as f:
        f.writelines(lines)
