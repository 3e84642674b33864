"""Timing probes for ``benchmarks/run_overhead.py``, installed into every process of a ``generate`` run.

``run_overhead.py`` puts a ``sitecustomize.py`` that imports this module on ``PYTHONPATH`` (with
``SMG_TRACE_DIR`` set), so the coordinator and every worker process (spawned or forked) wrap the functions below as
soon as their module is imported, without touching the code under test. Each process appends JSON lines
``{"pid", "ppid", "name", "t0", "t1", "cpu", "pcpu"}`` to ``<SMG_TRACE_DIR>/<pid>.jsonl``: ``t0``/``t1`` in
``time.time()`` seconds, ``cpu`` the process's CPU seconds during the call, ``pcpu`` its CPU seconds so far (the
largest per process is its CPU time up to its last event: a fork server's children end with ``os._exit`` and are
never reaped by the coordinator). The first line is the process start (from ``/proc``). Functions that a version of
the code does not have are skipped, so the same probes time the code before and after a change.
"""

from __future__ import annotations

import atexit
import functools
import importlib.abc
import importlib.machinery
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

#: module -> dotted attribute names to time
TARGETS: dict[str, tuple[str, ...]] = {
    "softmimicgen.cli": ("cmd_generate",),
    "softmimicgen.run": ("generate", "validate_run", "_prepare_worker", "prepare_work", "make_executor",
                         "_progress_queue", "finish", "write_outputs", "merge_datasets", "keep_first_episodes",
                         "plot_stats", "run_shard", "_worker_context", "run_attempt", "write_json_atomic"),
    "softmimicgen.datasets": ("DatasetWriter.__init__", "DatasetWriter._dataset", "DatasetWriter.write_episode",
                              "DatasetWriter.close", "DatasetWriter.abort"),
    "softmimicgen.gallery": ("write_generation_gallery",),
    "softmimicgen.stats": ("plot_stats",),
}

_DIR = Path(os.environ.get("SMG_TRACE_DIR", "."))
_lines: list[str] = []


def _proc_start() -> float:
    """Wall-clock start of this process (seconds since the epoch, ~10 ms resolution)."""
    try:
        fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        ticks = int(fields[19])  # starttime, clock ticks after boot
        boot = next(float(line.split()[1]) for line in Path("/proc/stat").read_text().splitlines()
                    if line.startswith("btime"))
        return boot + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, StopIteration):
        return time.time()


def _emit(name: str, t0: float, t1: float, cpu: float = 0.0) -> None:
    _lines.append(json.dumps({"pid": os.getpid(), "ppid": os.getppid(), "name": name, "t0": t0, "t1": t1,
                              "cpu": cpu, "pcpu": time.process_time()}))
    if len(_lines) >= 64:
        _flush()


def _flush() -> None:
    global _lines
    if _lines:
        with open(_DIR / f"{os.getpid()}.jsonl", "a") as f:
            f.write("\n".join(_lines) + "\n")
        _lines = []


def _timed(name: str, fn: Any) -> Any:
    if getattr(fn, "_smg_traced", False):
        return fn

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0, c0 = time.time(), time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            _emit(name, t0, time.time(), time.process_time() - c0)
            if name in ("softmimicgen.run.run_shard", "softmimicgen.run.finish", "softmimicgen.run.write_outputs",
                        "softmimicgen.run._prepare_worker", "softmimicgen.cli.cmd_generate"):
                _flush()  # a worker may be terminated or os._exit at any time after a shard

    wrapper._smg_traced = True  # type: ignore[attr-defined]
    return wrapper


def _patch(module: Any) -> None:
    for dotted in TARGETS.get(module.__name__, ()):
        owner: Any = module
        *parents, attr = dotted.split(".")
        try:
            for p in parents:
                owner = getattr(owner, p)
            fn = getattr(owner, attr)
        except AttributeError:
            continue
        setattr(owner, attr, _timed(f"{module.__name__}.{dotted}", fn))


class _Loader(importlib.abc.Loader):
    def __init__(self, inner: importlib.abc.Loader) -> None:
        self.inner = inner

    def __getattr__(self, name: str) -> Any:  # get_code, get_resource_reader, ... of the real loader
        return getattr(self.inner, name)

    def create_module(self, spec):  # type: ignore[no-untyped-def]
        return self.inner.create_module(spec)

    def exec_module(self, module) -> None:  # type: ignore[no-untyped-def]
        self.inner.exec_module(module)
        _patch(module)


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path, target=None):  # type: ignore[no-untyped-def]
        if fullname not in TARGETS:
            return None
        for finder in sys.meta_path:
            if finder is self:
                continue
            spec = getattr(finder, "find_spec", lambda *a: None)(fullname, path, target)
            if spec is not None:
                if spec.loader is not None:
                    spec.loader = _Loader(spec.loader)
                return spec
        return None


def install() -> None:
    _emit("process_start", _proc_start(), time.time())
    sys.meta_path.insert(0, _Finder())
    for name in TARGETS:  # already imported (a forked child inherits the parent's patched modules)
        if name in sys.modules:
            _patch(sys.modules[name])
    atexit.register(lambda: (_emit("process_exit", time.time(), time.time()), _flush()))
    if hasattr(os, "register_at_fork"):
        os.register_at_fork(after_in_child=lambda: (_lines.clear(), _emit("process_start", time.time(),
                                                                               time.time())))
