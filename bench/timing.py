"""The one timing helper of the benchmarks: wall-clock seconds of repeated calls."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any


def times_s(fn: Callable[[], Any], repeats: int, warmup: bool = False) -> list[float]:
    """Wall-clock seconds of each of ``repeats`` calls of ``fn`` (after one untimed call if ``warmup``)."""
    if warmup:
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def median_s(fn: Callable[[], Any], repeats: int, warmup: bool = False) -> float:
    """Median seconds of ``repeats`` calls of ``fn`` (see :func:`times_s`)."""
    return statistics.median(times_s(fn, repeats, warmup))


def median_ms(fn: Callable[[], Any], repeats: int, warmup: bool = False, digits: int = 1) -> float:
    """Median milliseconds of ``repeats`` calls of ``fn``, rounded to ``digits``."""
    return round(1000 * median_s(fn, repeats, warmup), digits)
