"""Helpers of the benchmark suite: run one workload in a fresh process, time phases."""

from __future__ import annotations

import contextlib
import multiprocessing
import platform
import resource
import time
from concurrent.futures import ProcessPoolExecutor


class Phases:
    """Wall-clock seconds per named phase: ``with phases("graph"): ...``."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = round(self.seconds.get(name, 0.0) + time.perf_counter() - t0, 4)

    @property
    def total(self) -> float:
        return round(sum(self.seconds.values()), 4)


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far (MiB; Linux reports KiB)."""
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def _child(fn, args):
    record = fn(*args)
    record.setdefault("peak_rss_mib", peak_rss_mib())
    return record


def isolated(fn, *args) -> dict:
    """Run ``fn(*args) -> record`` in a fresh process, so its peak RSS is its own.

    The peak is that of the workload's process (worker processes it starts are not
    counted; threads are).
    """
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
        return pool.submit(_child, fn, args).result()


def machine() -> dict:
    import os

    return {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
            "python": platform.python_version()}
