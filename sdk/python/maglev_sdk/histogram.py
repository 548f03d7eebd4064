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
entries: a full log is halved by merging neighbours, so a longer run gets longer
intervals (an hour: 16 of 225 s). The total and the log's entries are
preallocated arrays of every bucket's count (`Dense`, 24 745 buckets, 198 KB
each; 18 of them, 3.6 MB per recorder, taken when the recorder is made), so the
runner's memory does not grow with the run: dicts or packed entries grew with
the distinct buckets an entry had seen, and in lockstep, where a second holds ten
times the values, the runner still grew 0.6 MB in the 20 s after a soak's
warm-up. Only at the end are the entries turned into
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


def _index(v: int) -> int:
    """The bucket index of value `v`, ns (1 ≤ v ≤ HIGHEST_NS)."""
    if v < 2048:
        return v if v > 0 else 1
    s = v.bit_length() - _SUB_BITS
    return (s << _HALF_BITS) + (v >> s)


#: Buckets of the histogram: the index of HIGHEST_NS, plus one.
N_BUCKETS = _index(HIGHEST_NS) + 1


class Dense:
    """The count of every bucket in one array made once (8 bytes a bucket), with
    the range of buckets used so far."""

    __slots__ = ("c", "lo", "hi")

    def __init__(self) -> None:
        """Empty, all its memory taken now."""
        self.c = array("Q", bytes(8 * N_BUCKETS))
        self.lo = N_BUCKETS
        self.hi = -1

    def add(self, i: int, c: int) -> None:
        """Adds `c` to bucket `i`."""
        self.c[i] += c
        if i < self.lo:
            self.lo = i
        if i > self.hi:
            self.hi = i

    def items(self) -> Iterable[tuple[int, int]]:
        """(bucket index, count) of the buckets counted, in order."""
        c = self.c
        for i in range(self.lo, self.hi + 1):
            n = c[i]
            if n:
                yield i, n

    def __getitem__(self, i: int) -> int:
        return self.c[i]

    def get(self, i: int, default: int = 0) -> int:
        """The count of bucket `i`."""
        return self.c[i] if 0 <= i < N_BUCKETS else default

    def values(self) -> Iterable[int]:
        """The counts of the buckets counted."""
        return (c for _, c in self.items())

    def __bool__(self) -> bool:
        return self.hi >= self.lo

    def __len__(self) -> int:
        """Buckets with a count (a walk over the range used)."""
        return sum(1 for _ in self.items())

    def absorb(self, other: "Dense") -> Generator[None, None, None]:
        """Generator: adds `other`'s counts and empties it, yielding every
        `MERGE_SLICE` buckets."""
        c, o = self.c, other.c
        n = 0
        for i in range(other.lo, other.hi + 1):
            k = o[i]
            if k:
                c[i] += k
                o[i] = 0
            n += 1
            if n == MERGE_SLICE:
                n = 0
                yield
        if other:
            self.lo = min(self.lo, other.lo)
            self.hi = max(self.hi, other.hi)
        other.lo, other.hi = N_BUCKETS, -1


#: What an interval's counts are: a dict while it is filled, dense in the log.
Counts = Union[dict[int, int], Dense]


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
        i = counts.hi if isinstance(counts, Dense) else max(counts)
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


def _merge(dst: Dense, src: dict[int, int]) -> Generator[None, None, None]:
    """Generator: adds the counts of an ended interval to `dst`, yielding every
    `MERGE_SLICE` buckets."""
    n = 0
    for i, c in src.items():
        dst.add(i, c)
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

    __slots__ = ("counts", "max_ns", "start_ns", "log", "width", "filled", "total", "spare")

    def __init__(self, start_ns: int) -> None:
        """An empty recorder whose first interval starts at `start_ns`; the total
        and every log entry it will use are made now."""
        self.counts: dict[int, int] = {}
        self.max_ns = 0
        self.start_ns = start_ns
        self.log: list[Interval] = []
        self.width = 1  # intervals per log entry
        self.filled = 0  # intervals in the last log entry
        self.total = Dense()
        # The entries not in the log (a halving gives half of them back).
        self.spare = [Dense() for _ in range(MAX_LOG_INTERVALS + 1)]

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
        assert isinstance(iv.counts, dict)  # an ended interval, from rotate
        yield from _merge(self.total, iv.counts)
        if self.log and self.filled < self.width:
            last = self.log[-1]
            last.end_ns = iv.end_ns
            last.max_ns = max(last.max_ns, iv.max_ns)
            self.filled += 1
        else:
            last = Interval(iv.start_ns, iv.end_ns, self.spare.pop(), iv.max_ns)
            self.log.append(last)
            self.filled = 1
        assert isinstance(last.counts, Dense)
        yield from _merge(last.counts, iv.counts)
        if len(self.log) == MAX_LOG_INTERVALS and self.filled == self.width:
            halved = []
            for a, b in zip(self.log[0::2], self.log[1::2]):
                assert isinstance(a.counts, Dense) and isinstance(b.counts, Dense)
                yield from a.counts.absorb(b.counts)
                self.spare.append(b.counts)
                a.end_ns = b.end_ns
                a.max_ns = max(a.max_ns, b.max_ns)
                halved.append(a)
            self.log = halved
            self.width *= 2
            self.filled = self.width


def percentiles(counts: Counts) -> dict[str, int]:
    """`{count, p50, p90, p99, p999, p9999, max, min}` of merged counts (ns), the
    percentile object of the Rust services' stats JSON (all 0 when empty)."""
    keys = ("p50", "p90", "p99", "p999", "p9999")
    out = {"count": 0, **{k: 0 for k in keys}, "max": 0, "min": 0}
    if not counts:
        return out
    order = [i for i, _ in counts.items()] if isinstance(counts, Dense) else sorted(counts)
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
    if counts:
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
        if not iv.counts:
            continue
        h = _hdr(iv.counts)
        start = max(0, iv.start_ns - base_ns) * 1e-9
        length = max(0, iv.end_ns - iv.start_ns) * 1e-9
        encoded = h.encode().decode("ascii")
        lines.append(f"{start:.3f},{length:.3f},{h.get_max_value():.3f},{encoded}\n")
    with open(path, "w", encoding="ascii") as f:
        f.writelines(lines)


def write_hgrm(path: str, counts: Counts) -> None:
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
