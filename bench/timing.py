"""Shared by the benchmarks: median wall time of repeated calls (the machine is shared and noisy)."""

import statistics
import time


def median_seconds(function, repeats: int, warm_up: bool = True) -> float:
    if warm_up:
        function()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)
