"""Refining many (UAV, target) pairs at once: their NLPs in worker processes.

Each pair's refinement (:func:`~windgraph.refine.refine_path`) is independent of the
others and single-threaded (IPOPT's linear solver takes a global lock, so threads do not
help), so :func:`~windgraph.refine.refine_pairs` spreads the pairs over forked worker
processes, one task a pair. The workers inherit the problem, the roadmap and the solvers
already built (this process builds some before they fork: :func:`_prepare`). Each
returns its :class:`~windgraph.refine.RefinedPath`, the same to the bit as the one the
calling process would compute (every step of a refinement is deterministic). Worker
processes are used only where ``fork`` is the safe way to start them (Linux); elsewhere,
with one worker, or for one task, the pairs run here in turn.

Refinements in this process run one at a time (:data:`_IN_PROCESS`), and workers fork
only while none is running, so that refining from several threads at once neither
shares a CasADi solver between threads nor copies a held IPOPT lock into a worker. A
worker dies with the process that forked it, and an error a refinement raises in a
worker is raised in the caller.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
import os
import threading
import weakref
from collections.abc import Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..forking import exit_with_parent, processes_available
from ..model.problem import Problem
from ..offline.roadmap import Roadmap
from ..validation import worker_count
from .types import RefinedPath, RefineOptions


class PairTask(NamedTuple):
    """One refinement: UAV ``uav`` to target ``target`` with ``options``, going on from
    ``resume`` (a coarser refinement of the same pair) when given; ``screening``: the
    coarse pass of :func:`~windgraph.refine.refine_pairs` (its chains are not flown);
    ``ceiling``: stop after the first level that costs more (see
    ``ceiling`` of ``windgraph.refine.api._refine_seed``: a pair ruled out)."""

    uav: int
    target: int
    options: RefineOptions
    resume: RefinedPath | None = None
    screening: bool = False
    ceiling: float = math.inf


class _Fleet(NamedTuple):
    problem: Problem
    roadmap: Roadmap
    starts: NDArray[np.float64]
    targets: NDArray[np.float64]


#: What the workers read, by pool (set before they fork; a pool's entry lives as long as
#: the pool, so that concurrent pools in threads do not see each other's fleet).
_FLEETS: dict[int, _Fleet] = {}
_POOL_IDS = itertools.count()


#: Held by every refinement run in this process, and while worker processes fork: the
#: built CasADi solvers are not safe to share between threads, and a fork while another
#: thread is inside IPOPT would copy its held MUMPS lock into the workers, which would
#: then wait on it forever.
_IN_PROCESS = threading.RLock()


def _refine(fleet: _Fleet, task: PairTask) -> RefinedPath:
    from .api import refine_path

    with _IN_PROCESS:
        return refine_path(fleet.problem, fleet.roadmap, fleet.starts[task.uav],
                           fleet.targets[task.target], options=task.options,
                           _resume=task.resume, _screening=task.screening,
                           _ceiling=task.ceiling)


#: ``(legs, pieces, max_iterations)`` of the IPOPT solvers the workers of any pool of
#: this process built for each problem (:func:`~windgraph.refine.collocation.built_sizes`).
_SIZES: weakref.WeakKeyDictionary[Problem, set[tuple[int, int, int]]] = (
    weakref.WeakKeyDictionary())


def _prepare(problem: Problem, options: set[RefineOptions | None]) -> None:
    """Build here, before the workers fork (they inherit them), the solvers of the first
    level of ``options`` (every pair starts there) and those the workers of earlier pools
    built for this problem: a later call builds nothing in its workers. (Building every
    size beforehand would make a first call wait for sizes its pairs may never reach.)
    Also load what every refinement loads once per process
    (:func:`~windgraph.refine.solver.prepare_process`)."""
    from .api import prepare_solvers
    from .solver import prepare_process

    prepare_process(problem)
    seen = frozenset(_SIZES.get(problem, ()))  # a copy: another thread's map may add
    for each in options:
        if each is not None:
            prepare_solvers(problem, each, seen)


def _refine_in_worker(pool_id: int, task: PairTask
                      ) -> tuple[RefinedPath, frozenset[tuple[int, int, int]]]:
    """The task's refinement, and the sizes of the solvers this worker now holds."""
    from .collocation import built_sizes

    fleet = _FLEETS[pool_id]
    return _refine(fleet, task), built_sizes(fleet.problem)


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
        than one task and stops them on exit. A worker that dies (killed for memory, say)
        has its pairs refined here instead; an error a refinement raises is raised here.
    options : RefineOptions, optional
        Of the refinements the pool will run besides the first map's tasks (see
        :func:`_prepare`: some of their IPOPT solvers are built before the workers fork).
    """

    def __init__(self, problem: Problem, roadmap: Roadmap, starts: NDArray[np.float64],
                 targets: NDArray[np.float64], workers: int | None,
                 options: RefineOptions | None = None) -> None:
        self._fleet = _Fleet(problem, roadmap, starts, targets)
        self._workers = workers
        self._options = options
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
        futures = self._submit(tasks, n)
        if futures is None:  # no worker could start: here, in turn
            return [_refine(self._fleet, task) for task in tasks]
        out: list[RefinedPath] = []
        sizes = _SIZES.setdefault(self._fleet.problem, set())
        for task, future in zip(tasks, futures, strict=True):
            try:
                path, built = future.result()
            except BrokenProcessPool:  # its worker died: this pair here instead
                self._workers = 1
                path, built = _refine(self._fleet, task), frozenset()
            out.append(path)
            sizes.update(built)
        return out

    def _submit(self, tasks: Sequence[PairTask], n: int) -> list[Future] | None:
        """The tasks submitted to the workers (started here on the first call: a fork
        pool forks them all at the first submit), or ``None`` if they cannot start."""
        with _IN_PROCESS:  # no refinement of this process is inside IPOPT while we fork
            try:
                if self._executor is None:
                    _FLEETS[self._id] = self._fleet  # before the workers fork: inherited
                    _prepare(self._fleet.problem, {self._options,
                                                   *(task.options for task in tasks)})
                    # the first map is the largest (every pair): never more workers
                    self._executor = ProcessPoolExecutor(
                        max_workers=n, mp_context=multiprocessing.get_context("fork"),
                        initializer=exit_with_parent, initargs=(os.getpid(),))
                return [self._executor.submit(_refine_in_worker, self._id, task)
                        for task in tasks]
            except (OSError, BrokenProcessPool):
                self._workers = 1
                return None
