"""Wall-clock timing for benchmarks: median and 95th percentile of repeated calls."""

from __future__ import annotations

import statistics
import time


def timed_ms(function, repeats: int, warmup: int = 1) -> dict:
    """Call ``function`` ``warmup`` times untimed, then ``repeats`` times; figures in milliseconds."""
    for _ in range(warmup):
        function()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        samples.append((time.perf_counter() - start) * 1000)
    samples.sort()
    return {"p50_ms": round(statistics.median(samples), 4),
            "p95_ms": round(samples[int(0.95 * (len(samples) - 1))], 4),
            "mean_ms": round(statistics.fmean(samples), 4), "n": repeats}
