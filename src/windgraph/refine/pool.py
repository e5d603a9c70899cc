"""Refining many (UAV, target) pairs at once: their NLPs in worker processes.

Each pair's refinement (:func:`~windgraph.refine.refine_path`) is independent of the
others and single-threaded (IPOPT's linear solver takes a global lock, so threads do not
help), so :func:`~windgraph.refine.refine_pairs` spreads the pairs over forked worker
processes, one task a pair. The workers inherit the problem, the roadmap and the solvers
already built; each returns its :class:`~windgraph.refine.RefinedPath`, the same to the
bit as the one the calling process would compute (every step of a refinement is
deterministic). Worker processes are used only where ``fork`` is the safe way to start
them (Linux); elsewhere, with one worker, or for one task, the pairs run here in turn.
"""

from __future__ import annotations

import itertools
import multiprocessing
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..model.problem import Problem
from ..offline.roadmap import Roadmap
from ..validation import worker_count
from .types import RefinedPath, RefineOptions


class PairTask(NamedTuple):
    """One refinement: UAV ``uav`` to target ``target`` with ``options``, going on from
    ``resume`` (a coarser refinement of the same pair) when given."""

    uav: int
    target: int
    options: RefineOptions
    resume: RefinedPath | None = None


class _Fleet(NamedTuple):
    problem: Problem
    roadmap: Roadmap
    starts: NDArray[np.float64]
    targets: NDArray[np.float64]


#: What the workers read, by pool (set before they fork; a pool's entry lives as long as
#: the pool, so that concurrent pools in threads do not see each other's fleet).
_FLEETS: dict[int, _Fleet] = {}
_POOL_IDS = itertools.count()


def _refine(fleet: _Fleet, task: PairTask) -> RefinedPath:
    from .api import refine_path

    return refine_path(fleet.problem, fleet.roadmap, fleet.starts[task.uav],
                       fleet.targets[task.target], options=task.options, _resume=task.resume)


def _refine_in_worker(pool_id: int, task: PairTask) -> RefinedPath:
    return _refine(_FLEETS[pool_id], task)


def processes_available() -> bool:
    """Whether pairs can be refined in worker processes here: ``fork`` on Linux, and not
    from a daemonic process (a ``multiprocessing.Pool`` worker may not have children)."""
    return (sys.platform.startswith("linux")
            and "fork" in multiprocessing.get_all_start_methods()
            and not multiprocessing.current_process().daemon)


class PairPool:
    """Refines :class:`PairTask` lists for one fleet; a context manager.

    Parameters
    ----------
    problem, roadmap
        As for :func:`~windgraph.refine.refine_path`.
    starts : ndarray, shape (M, 2)
    targets : ndarray, shape (T, 2)
    workers : int or None
        Processes to use at most (``None``: every CPU this process may run on), and never
        more than the first map has tasks; the pool starts them on its first map of more
        than one task and stops them on exit.
    """

    def __init__(self, problem: Problem, roadmap: Roadmap, starts: NDArray[np.float64],
                 targets: NDArray[np.float64], workers: int | None) -> None:
        self._fleet = _Fleet(problem, roadmap, starts, targets)
        self._workers = workers
        self._id = next(_POOL_IDS)
        self._executor: ProcessPoolExecutor | None = None

    def __enter__(self) -> PairPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._executor is not None:
            self._executor.shutdown(cancel_futures=True)
            self._executor = None
        _FLEETS.pop(self._id, None)

    def map(self, tasks: Sequence[PairTask]) -> list[RefinedPath]:
        """The refinement of each task, in order."""
        n = worker_count(self._workers, len(tasks))
        if n == 1 or not processes_available():
            return [_refine(self._fleet, task) for task in tasks]
        try:
            if self._executor is None:
                _FLEETS[self._id] = self._fleet  # before the workers fork: they inherit it
                # the first map is the largest (every pair); a fork pool starts all of
                # its workers at once, so never more than that map has tasks
                self._executor = ProcessPoolExecutor(
                    max_workers=n, mp_context=multiprocessing.get_context("fork"))
            return list(self._executor.map(_refine_in_worker, itertools.repeat(self._id),
                                           tasks))
        except (OSError, BrokenProcessPool):
            # no worker could start or one died (killed for memory, say): here, in turn
            self._workers = 1
            return [_refine(self._fleet, task) for task in tasks]
