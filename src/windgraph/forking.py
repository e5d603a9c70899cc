"""Worker processes by ``fork``: where windgraph starts them, and how they end.

Three parts of windgraph run work in forked processes, which inherit what this one has
built (no pickling, no copy of the arrays): the refinement's pair pool
(:mod:`windgraph.refine.pool`), the command line's graph build
(:mod:`windgraph.offline.background`) and a few targets' searches
(:mod:`windgraph.fields.forked`). ``fork`` is the safe way to start them on Linux
only; elsewhere (macOS, Windows) the work runs in this process.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from collections.abc import Callable

_PR_SET_PDEATHSIG = 1


def processes_available() -> bool:
    """Whether work can run in forked processes here: ``fork`` on Linux, and not from a
    daemonic process (a ``multiprocessing.Pool`` worker may not have children; such a
    worker has :mod:`multiprocessing` loaded, which this does not load: 8 ms of a
    command's start-up)."""
    if not (sys.platform.startswith("linux") and hasattr(os, "fork")):
        return False
    loaded = sys.modules.get("multiprocessing")
    return loaded is None or not loaded.current_process().daemon


def os_threads() -> int | None:
    """The threads this process runs (Linux ``/proc/self/status``: native ones too, such
    as a BLAS library's), or ``None`` where that is not known."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Threads:"):
                    return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return None


def exit_with_parent(parent: int) -> None:
    """In a forked worker: be killed when the process ``parent`` dies (Linux
    ``PR_SET_PDEATHSIG``), so that a killed planner leaves no workers behind."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # pragma: no cover - not glibc: best effort
        return
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)


def address_space_limited() -> bool:
    """Whether this process runs under an address-space limit (``ulimit -v``,
    ``RLIMIT_AS``)."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError, AttributeError):  # pragma: no cover
        return False
    return soft != resource.RLIM_INFINITY


def fork_here() -> bool:
    """Whether a worker can fork from this process now: :func:`processes_available`,
    this process runs no other thread (a fork copies the locks other threads hold, and
    Python 3.12 warns of it), and no address-space limit (``ulimit -v``) holds: the
    workers' shared mappings are made before what the process loads meanwhile, and
    where they leave too little room, OpenBLAS's initialisation in scipy's import
    retries its mmap forever, where the work in this process ends as it always has
    (an out-of-memory error)."""
    return processes_available() and os_threads() == 1 and not address_space_limited()


def fork_worker(work: Callable[[], None]) -> int | None:
    """Fork a worker process that runs ``work()`` and exits: status 0 once it returns,
    1 if it raised or was interrupted (it never returns into the caller's code, and
    runs no exit handler of this process). Returns its pid, or ``None`` when the fork
    failed. The worker dies with this process (:func:`exit_with_parent`); collect it
    with :func:`join_worker`."""
    parent = os.getpid()
    try:
        pid = os.fork()
    except OSError:
        return None
    if pid == 0:  # pragma: no cover - the worker (its coverage is not collected)
        code = 1
        try:
            exit_with_parent(parent)
            work()
            code = 0
        except BaseException:
            pass
        finally:
            os._exit(code)
    return pid


def join_worker(pid: int) -> bool:
    """Wait for the worker ``pid``; whether it exited with status 0. Interrupted, it
    kills the worker before raising."""
    try:
        _, status = os.waitpid(pid, 0)
    except BaseException:
        stop_worker(pid)
        raise
    return os.waitstatus_to_exitcode(status) == 0


def stop_worker(pid: int) -> None:
    """Kill the worker ``pid`` and reap it (nothing if it is gone)."""
    try:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ProcessLookupError, ChildProcessError):
        pass


__all__ = ["address_space_limited", "exit_with_parent", "fork_here", "fork_worker",
           "join_worker", "os_threads", "processes_available", "stop_worker"]
