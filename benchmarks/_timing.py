"""Wall-clock timing shared by the benchmark scripts (run them from the repository root,
``python benchmarks/bench_<module>.py``: the script's folder is then on ``sys.path``)."""

from __future__ import annotations

import statistics
import time
from typing import Any, NamedTuple

__all__ = ["Timing", "median_time"]


class Timing(NamedTuple):
    """Median and best wall-clock time (s) of the repeats, and the last result."""

    median: float
    best: float
    result: Any


def median_time(func, repeats):
    """Call ``func()`` `repeats` times; return a :class:`Timing`."""
    times = []
    result = None
    for _ in range(repeats):
        start = time.perf_counter()
        result = func()
        times.append(time.perf_counter() - start)
    return Timing(statistics.median(times), min(times), result)
