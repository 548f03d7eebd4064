"""Reads an HdrHistogram interval log (.hlog) with the `hdrhistogram` package only,
sums its intervals and prints the percentiles as JSON (values in ns).

Percentiles are taken at rank ceil(q * count), the rule of the Rust hdrhistogram
crate (and of maglev's report.json); `hdrh_native` holds the package's own
get_value_at_percentile, which rounds the rank instead and so may land one sample
away.

usage: python3 check_hlog.py FILE
"""
import json
import math
import sys

from hdrh.histogram import HdrHistogram
from hdrh.log import HistogramLogReader


def main() -> int:
    reference = HdrHistogram(1, 10_000_000_000, 3)
    reader = HistogramLogReader(sys.argv[1], reference)
    total = HdrHistogram(1, 10_000_000_000, 3)
    intervals = 0
    while True:
        h = reader.get_next_interval_histogram()
        if h is None:
            break
        total.add(h)
        intervals += 1
    def at(q: float) -> int:
        target = max(1, math.ceil(q * total.get_total_count()))
        seen = 0
        for index in range(total.counts_len):
            seen += total.get_count_at_index(index)
            if seen >= target:
                return total.get_highest_equivalent_value(total.get_value_from_index(index))
        return 0

    print(json.dumps({
        "intervals": intervals,
        "count": total.get_total_count(),
        "p50": at(0.5),
        "p99": at(0.99),
        "p999": at(0.999),
        "max": total.get_max_value(),
        "hdrh_native": {
            "p50": total.get_value_at_percentile(50),
            "p99": total.get_value_at_percentile(99),
            "p999": total.get_value_at_percentile(99.9),
        },
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
