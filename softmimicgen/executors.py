"""Where attempts run: in this process, or on local worker processes.

The executor is a seam: anything with ``submit(fn, *args) -> concurrent.futures.Future`` and ``shutdown(cancel)``
can run shards (a cluster engine can replace the local pool without touching the attempt code). Work functions
must be importable top-level functions with picklable arguments.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, Protocol

#: environment every worker process gets: single-threaded BLAS (2 BLAS threads made TPS-RPM 30x slower), offline Hub
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1",
              "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "SVT_LOG": "1"}


class Executor(Protocol):
    workers: int

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future: ...

    def shutdown(self, cancel: bool = False, drop_queued: bool = False) -> None: ...


class InlineExecutor:
    """Runs each job immediately in this process (workers=0: debugging, tests)."""

    workers = 1

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        fut: Future = Future()
        try:
            fut.set_result(fn(*args))
        except BaseException as e:  # noqa: BLE001 - delivered through the future like a process pool would
            if isinstance(e, KeyboardInterrupt):
                raise
            fut.set_exception(e)
        return fut

    def shutdown(self, cancel: bool = False, drop_queued: bool = False) -> None:
        pass


def watch_parent(parent_pid: int, period_s: float = 1.0) -> None:
    """Exit this process as soon as ``parent_pid`` is gone (a killed coordinator must not leave workers writing).

    Runs a daemon thread that polls the parent pid; ``os._exit`` skips cleanup on purpose: whatever the worker was
    writing stays a ``.partial`` shard that the next run discards.
    """
    import threading
    import time

    def watch() -> None:
        while True:
            time.sleep(period_s)
            if os.getppid() != parent_pid:
                os._exit(3)

    threading.Thread(target=watch, name="watch-parent", daemon=True).start()


def _init_worker(env: dict[str, str], parent_pid: int) -> None:
    os.environ.update(env)
    watch_parent(parent_pid)


class LocalProcessExecutor:
    """A pool of ``workers`` spawned processes (spawn: no inherited MuJoCo/GL state, same behaviour on every OS)."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        os.environ.update(WORKER_ENV)  # spawned children inherit it before importing numpy
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                         initializer=_init_worker, initargs=(WORKER_ENV, os.getpid()))

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        return self._pool.submit(fn, *args)

    def shutdown(self, cancel: bool = False, drop_queued: bool = False) -> None:
        """Stop the pool. ``cancel`` drops queued jobs and terminates running ones (Ctrl-C: their shards stay
        unfinished); ``drop_queued`` drops queued jobs and waits for running ones (ask them to stop first).

        Always waits for the processes to exit, so the pool's queues are released here, not at interpreter exit.
        """
        procs = list((getattr(self._pool, "_processes", None) or {}).values())
        if cancel:
            for proc in procs:
                proc.terminate()
        self._pool.shutdown(wait=True, cancel_futures=cancel or drop_queued)
        for proc in procs:
            proc.join(timeout=5)


def make_executor(workers: int) -> Executor:
    """``workers == 0``: inline in this process; otherwise a local process pool of that size."""
    return InlineExecutor() if workers == 0 else LocalProcessExecutor(workers)
