"""Run one function over many jobs in spawned worker processes, results in job order."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

J = TypeVar("J")
R = TypeVar("R")


def map_in_processes(fn: Callable[[J], R], jobs: Iterable[J], workers: int) -> Iterator[R]:
    """``fn(job)`` for each job, in order: here with ``workers <= 1``, else in that many spawned
    processes (``fn`` and the jobs must be picklable; spawn, so no forked OpenMP or MuJoCo state)."""
    if workers <= 1:
        yield from map(fn, jobs)  # one job at a time
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield from pool.map(fn, jobs)
