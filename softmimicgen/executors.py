"""Where attempts run: in this process, on local worker processes, or as Ray tasks (``--executor=ray``).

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


def _proc_stat(pid: int) -> tuple[str, str] | None:
    """(state, start time in clock ticks) of a process from ``/proc`` (Linux), None when it does not exist."""
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()  # noqa: SIM115 - one short read
    except (FileNotFoundError, ProcessLookupError):
        return None
    return fields[0], fields[19]


def process_alive(pid: int, start: str | None = None) -> bool:
    """Whether ``pid`` still runs (not a zombie) and, given its start time from :func:`_proc_stat`, is still the
    same process (pids are reused). Without ``/proc``: whether a signal can be sent to it."""
    if os.path.isdir("/proc/self"):
        stat = _proc_stat(pid)
        return stat is not None and stat[0] not in ("Z", "X") and (start is None or stat[1] == start)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def watch_parent(parent_pid: int, period_s: float = 1.0) -> None:
    """Exit this process as soon as the coordinator ``parent_pid`` is gone (a killed coordinator must not leave
    workers writing).

    Runs a daemon thread that polls: a spawned worker is the coordinator's child (its parent pid changes when the
    coordinator dies); a worker forked by the fork server is the server's child, and the server only exits once
    all its children have, so that worker checks the coordinator itself (:func:`process_alive`). ``os._exit``
    skips cleanup on purpose: whatever the worker was writing stays a ``.partial`` shard that the next run
    discards.
    """
    import threading
    import time

    stat = _proc_stat(parent_pid) if os.path.isdir("/proc/self") else None
    start = stat[1] if stat is not None else None

    def watch() -> None:
        while True:
            time.sleep(period_s)
            if os.getppid() != parent_pid and not process_alive(parent_pid, start):
                os._exit(3)

    threading.Thread(target=watch, name="watch-parent", daemon=True).start()


#: this worker process's progress queue and stop event (set by :func:`_init_worker`)
_CHANNELS: dict[str, Any] = {}


class _Channel:
    """Stands for the pool's progress queue or stop event in a job's arguments: multiprocessing queues and events
    cross into workers only at process start, so the worker substitutes its own copy (:func:`_run_with_channels`)."""

    def __init__(self, name: str) -> None:
        self.name = name


def _init_worker(env: dict[str, str], parent_pid: int, progress: Any = None, stop: Any = None) -> None:
    os.environ.update(env)
    _CHANNELS.update(progress=progress, stop=stop)
    watch_parent(parent_pid)


#: modules the fork server imports once before forking the workers (so no worker pays for torch / LeRobot / MuJoCo
#: imports again); imported in a fresh interpreter that never touches MuJoCo rendering or torch threads
PRELOAD = ("softmimicgen.run", "softmimicgen.sim.task", "mink", "lerobot.datasets.lerobot_dataset",
           "lerobot.datasets.aggregate", "lerobot.datasets.dataset_tools")


def worker_context() -> mp.context.BaseContext:
    """The multiprocessing context of local workers: ``forkserver`` with :data:`PRELOAD` where the platform has
    it (Linux, macOS), else ``spawn``. Both start every worker from a clean interpreter state (no inherited
    MuJoCo/GL state, unlike ``fork``)."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(PRELOAD))
    return ctx


def _run_with_channels(fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    return fn(*(_CHANNELS[a.name] if isinstance(a, _Channel) else a for a in args))


class LocalProcessExecutor:
    """A pool of ``workers`` processes from :func:`worker_context` (a preloading fork server, or spawn).

    :meth:`channels` gives a progress queue and a stop event that reach the workers at their start (no manager
    process); pass them as job arguments like any other.
    """

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        os.environ.update(WORKER_ENV)  # the fork server / spawned children inherit it before importing numpy
        ctx = worker_context()
        self._progress, self._stop = ctx.Queue(), ctx.Event()
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                         initargs=(WORKER_ENV, os.getpid(), self._progress, self._stop))

    def channels(self) -> tuple[Any, Any, None]:
        """(progress queue, stop event, None): workers ``put`` per finished attempt and check the event."""
        return self._progress, self._stop, None

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        marked = tuple(_Channel("progress") if a is self._progress else _Channel("stop") if a is self._stop else a
                       for a in args)
        return self._pool.submit(_run_with_channels, fn, marked)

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
        for q in (self._progress,):
            q.close()
            q.join_thread()


#: executor names for ``generate --executor``
EXECUTORS = ("local", "ray")
#: how often Ray re-runs a shard whose worker process died (killed, OOM, node lost); a shard is a pure function of
#: its seeds and rewrites its ``.partial`` from scratch, so a retry neither duplicates nor loses an episode
RAY_MAX_RETRIES = 3


class RayExecutor:
    """Shards as Ray tasks, on this machine (a private local Ray instance) or on a cluster (``address``).

    * ``workers``: shards in flight at once (the coordinator never queues more), each task asks for 1 CPU.
    * A task whose worker dies is retried by Ray (``max_retries``); exceptions raised by the shard are not retried
      (they are the shard's result, as with the local pool).
    * Progress and the stop event go through a small Ray actor (:class:`RayChannels`), since manager proxies cannot
      cross machines.
    * Workers must see the same files: the source dataset and the ``<output>.work`` directory (a shared
      filesystem on a cluster) and the same installed packages.

    Security: a Ray cluster runs whatever its clients submit. Connect only to clusters on trusted networks
    (``docs/scaling.md``).
    """

    def __init__(self, workers: int, address: str | None = None) -> None:
        try:
            import ray
        except ImportError as e:
            raise ValueError("--executor=ray needs Ray: pip install 'softmimicgen[ray]' (or pip install ray)") from e
        if workers < 1:
            raise ValueError(f"--executor=ray needs --workers >= 1, got {workers}")
        self.workers = workers
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            kwargs: dict[str, Any] = {"address": address} if address else {"num_cpus": workers}
            ray.init(**kwargs, include_dashboard=False, log_to_driver=False, configure_logging=False,
                     runtime_env={"env_vars": dict(WORKER_ENV)})
        self._remote = ray.remote(num_cpus=1, max_retries=RAY_MAX_RETRIES, retry_exceptions=False)(_ray_call)
        self._refs: list[Any] = []

    def channels(self) -> tuple[Any, Any, Any]:
        """(progress queue, stop event, closer) for :func:`softmimicgen.run.run_shard`, backed by one actor."""
        ch = RayChannels(self._ray)
        return ch.queue, ch.stop, ch

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        ref = self._remote.remote(fn, *args)
        self._refs.append(ref)
        return ref.future()

    def shutdown(self, cancel: bool = False, drop_queued: bool = False) -> None:
        """``cancel``: force-cancel running tasks (Ctrl-C); otherwise wait for them (the coordinator sets the stop
        event first, so they end after their current attempt). Shuts down the Ray instance this executor started."""
        ray = self._ray
        try:
            if cancel:
                for ref in self._refs:
                    ray.cancel(ref, force=True)
            else:
                ray.wait(self._refs, num_returns=len(self._refs), timeout=None)
        finally:
            self._refs.clear()
            if self._started:
                ray.shutdown()


def _ray_call(fn: Callable[..., Any], *args: Any) -> Any:
    """Run ``fn(*args)`` in a Ray worker with the worker environment (single-threaded BLAS, offline Hub)."""
    os.environ.update(WORKER_ENV)
    return fn(*args)


class _ChannelActor:
    """Actor state: reported attempts and the stop flag."""

    def __init__(self) -> None:
        self.items: list[Any] = []
        self.stop = False

    def put(self, item: Any) -> None:
        self.items.append(item)

    def drain(self) -> list[Any]:
        items, self.items = self.items, []
        return items

    def set_stop(self) -> None:
        self.stop = True

    def is_set(self) -> bool:
        return self.stop


class _RayQueue:
    """``put`` (fire and forget, from workers) / ``get_nowait`` (coordinator) over the channel actor."""

    def __init__(self, actor: Any, ray: Any) -> None:
        self._actor, self._ray, self._buffer = actor, ray, []

    def __getstate__(self) -> dict[str, Any]:
        return {"actor": self._actor}

    def __setstate__(self, state: dict[str, Any]) -> None:
        import ray

        self._actor, self._ray, self._buffer = state["actor"], ray, []

    def put(self, item: Any) -> None:
        self._actor.put.remote(item)

    def get_nowait(self) -> Any:
        import queue

        if not self._buffer:
            self._buffer = list(self._ray.get(self._actor.drain.remote()))
        if not self._buffer:
            raise queue.Empty
        return self._buffer.pop(0)


class _RayEvent:
    """``set`` / ``is_set`` over the channel actor (an attempt boundary costs one actor call)."""

    def __init__(self, actor: Any, ray: Any) -> None:
        self._actor, self._ray = actor, ray

    def __getstate__(self) -> dict[str, Any]:
        return {"actor": self._actor}

    def __setstate__(self, state: dict[str, Any]) -> None:
        import ray

        self._actor, self._ray = state["actor"], ray

    def set(self) -> None:
        self._ray.get(self._actor.set_stop.remote())

    def is_set(self) -> bool:
        return bool(self._ray.get(self._actor.is_set.remote()))


class RayChannels:
    """The progress queue and stop event of a Ray run; ``shutdown()`` ends the actor."""

    def __init__(self, ray: Any) -> None:
        self._ray = ray
        self._actor = ray.remote(num_cpus=0)(_ChannelActor).remote()
        self.queue = _RayQueue(self._actor, ray)
        self.stop = _RayEvent(self._actor, ray)

    def shutdown(self) -> None:
        if self._ray.is_initialized():
            self._ray.kill(self._actor)


def make_executor(workers: int, kind: str = "local", address: str | None = None) -> Executor:
    """``kind="local"`` (default): inline in this process for ``workers == 0``, else a local process pool of that
    size. ``kind="ray"``: :class:`RayExecutor` (``address``: an existing cluster, e.g. ``ray://head:10001`` or
    ``auto``; default: a private local instance)."""
    if kind == "ray":
        return RayExecutor(max(workers, 1), address)
    if kind != "local":
        raise ValueError(f"--executor must be one of {', '.join(EXECUTORS)}, got {kind!r}")
    return InlineExecutor() if workers == 0 else LocalProcessExecutor(workers)
