"""A generation run: shards of attempts on an executor, crash-safe resume, merge, statistics.

Layout while running (``<output>.work/``)::

    .lock                    flock held by the live run (its pid inside); taken before anything is deleted
    run.json                 the generation config and its hash (a resume must match it)
    clock.json               wall time of earlier invocations (stats report the whole run's time)
    shards/shard-000007/     a complete LeRobotDataset of that shard's successful attempts (may be absent)
    shards/shard-000007.json the shard's attempt records; written last, so it marks the shard complete
    failures/shard-000007/   failed attempts (with --save_failures)

Shard ``k`` holds attempts ``[k * shard_size, (k+1) * shard_size)``; attempt ``a`` has scene seed
``attempt_seed(seed, a)``. The dataset is the first ``num_demos`` successes in attempt order, so the result does not
depend on the number of workers or on interruptions. After a kill -9 or Ctrl-C, complete shards stay; anything else
is discarded on restart and regenerated from its seeds. ``<output>`` appears (by rename) only when complete.

Nothing a run writes or deletes may overlap its inputs (``--source``, ``--config``), checked before anything is
touched; ``--overwrite`` takes the lock first, so it never removes a live run's files.
"""

from __future__ import annotations

import errno
import inspect
import json
import math
import os
import queue
import shutil
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from softmimicgen import __version__
from softmimicgen.config import ConfigError, GenerationConfig
from softmimicgen.datasets import (
    DatasetError,
    DatasetWriter,
    check_dataset,
    check_no_overlap,
    check_output_location,
    dataset_features,
    env_sidecar,
    keep_first_episodes,
    merge_datasets,
    partial_path,
    read_sidecar,
    write_json_atomic,
)
from softmimicgen.executors import InlineExecutor, LocalProcessExecutor, make_executor
from softmimicgen.generator import Registrar, run_attempt
from softmimicgen.stats import compute_stats, format_summary, plot_stats


class GenerationError(RuntimeError):
    """A run started but could not produce a dataset (one-line message; the CLI exits with status 1)."""


class AlreadyComplete(Exception):
    """The output already holds the dataset this exact command makes; ``stats`` are its statistics."""

    def __init__(self, output: Path, stats: dict[str, Any]) -> None:
        super().__init__(f"{output} is already complete")
        self.output = output
        self.stats = stats


@dataclass
class RunConfig:
    """A generation run. ``workers=0`` runs attempts in this process.

    ``inputs`` are further paths the run reads (e.g. its ``--config`` file): like ``source``, nothing the run writes
    or deletes may be, contain or lie inside one of them.
    """

    source: str
    output: str
    generation: GenerationConfig = field(default_factory=GenerationConfig)
    num_demos: int = 10
    max_attempts: int = 30
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)
    shard_size: int = 4
    time_limit_s: float | None = None
    save_failures: bool = False
    overwrite: bool = False
    show_progress: bool = True
    keep_work: bool = False
    inputs: tuple[str, ...] = ()
    executor: str = "local"  # "local" (process pool / inline) or "ray" (Ray tasks; softmimicgen.executors)
    ray_address: str | None = None  # an existing Ray cluster (None: a private local Ray instance)

    def validate(self) -> None:
        for name, low in (("num_demos", 1), ("max_attempts", 1), ("workers", 0), ("shard_size", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"--{name} must be an integer >= {low}, got {value!r}")
        if self.time_limit_s is not None and not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise ValueError(f"--time_limit_s must be > 0, got {self.time_limit_s}")
        from softmimicgen.executors import EXECUTORS

        if self.executor not in EXECUTORS:
            raise ValueError(f"--executor must be one of {', '.join(EXECUTORS)}, got {self.executor!r}")
        if self.executor == "ray":
            import importlib.util

            if importlib.util.find_spec("ray") is None:
                raise ValueError("--executor=ray needs Ray: pip install 'softmimicgen[ray]' (or pip install ray)")
        elif self.ray_address:
            raise ValueError("--ray_address needs --executor=ray")

    @property
    def num_shards(self) -> int:
        return math.ceil(self.max_attempts / self.shard_size)

    def outputs(self) -> dict[str, Path]:
        """Every path this run may create, write or delete, named for messages."""
        out = Path(self.output)
        fail = failures_dir(out)
        return {"--output": out, "--output's work directory": work_dir(out), "--output's .partial": partial_path(out),
                "--output's failures dataset": fail, "--output's failures .partial": partial_path(fail)}


@dataclass(frozen=True)
class ShardJob:
    index: int
    first_attempt: int
    last_attempt: int  # exclusive
    generation: GenerationConfig
    source: str
    work: str
    save_failures: bool


# --------------------------------------------------------------------------------------------------------------
# worker side
# --------------------------------------------------------------------------------------------------------------
_CONTEXT: dict[str, Any] = {}


def _worker_context(job: ShardJob):
    """The env, source library and registrar of this process, built once per (config, source)."""
    return prepare_context(job.generation, job.source)


def prepare_context(cfg: GenerationConfig, source: str):
    """Build (once per config and source, in this process) the run's env, source library and registrar, checking
    them as :func:`validate_run` does (one-line ``ValueError`` subclasses). ``source``: its resolved path.

    The run validates its task and source here, in the worker that will run its first shard (or in this process
    for ``workers=0``), so the scene is compiled once per process instead of once more for a probe.
    """
    key = (cfg.hash(), source)
    if _CONTEXT.get("key") != key:
        from softmimicgen.recording import camera_kwargs

        old = _CONTEXT.pop("env", None)
        _CONTEXT.clear()
        if old is not None:
            old.close()
        env, library = _probe(cfg, source, camera_kwargs(cfg.cameras, cfg.image_size))
        try:
            check_source_values(library)
        except BaseException:
            env.close()
            raise
        _CONTEXT.update(key=key, env=env, library=library, registrar=Registrar(cfg))
    return _CONTEXT["env"], _CONTEXT["library"], _CONTEXT["registrar"]


def _prepare_worker(cfg: GenerationConfig, source: str) -> None:
    """:func:`prepare_context` as a job for a worker process (the env stays there; nothing comes back)."""
    prepare_context(cfg, source)


def _probe(cfg: GenerationConfig, source: str, cameras: dict[str, Any]):
    """The task env of ``cfg`` (camera arguments ``cameras``) and the source library read against its task spec;
    one-line errors naming the flag when the task rejects its settings."""
    from softmimicgen.sim.registry import make_task
    from softmimicgen.source import load_source

    try:
        env = make_task(cfg.task, **cameras, **cfg.env_kwargs())
    except TypeError as e:
        try:  # which flag: --task_kwargs, or a setting the task has no counterpart for
            make_task(cfg.task, cameras=(), **cfg.task_kwargs).close()
        except TypeError as e2:
            raise ConfigError(f"--task_kwargs rejected by task {cfg.task!r}: {e2}") from e2
        if cfg.action_space != "eef":
            raise ConfigError(f"--action_space={cfg.action_space}: task {cfg.task!r} has no joint action space") from e
        raise ConfigError(f"task {cfg.task!r} rejected its settings: {e}") from e
    try:
        library = load_source(source, cfg.task, env.task_spec)
    except BaseException:
        env.close()
        raise
    return env, library


def shard_name(index: int) -> str:
    return f"shard-{index:06d}"


class ShardCancelled(Exception):  # noqa: N818 - an outcome
    """The coordinator no longer needs this shard (enough successes): it stops after the current attempt."""


def run_shard(job: ShardJob, progress=None, stop=None) -> dict[str, Any]:
    """Run a shard's attempts; write its successes (and failures) as datasets, then its record file.

    ``stop`` (an event) set by the coordinator makes the shard end after its current attempt, unfinished: nothing of
    it stays on disk and the worker process exits normally (terminating it would leak its semaphores).
    """
    from softmimicgen.recording import task_description

    env, library, registrar = _worker_context(job)
    work = Path(job.work)
    name = shard_name(job.index)
    env.reset(0, job.generation.distribution)
    features = dataset_features(env)
    sidecar = {**env_sidecar(env), "kind": "generated", "config": job.generation.to_dict()}
    ok = DatasetWriter(work / "shards" / name, env.fps, features, sidecar=sidecar, overwrite=True)
    bad = DatasetWriter(work / "failures" / name, env.fps, features, sidecar=sidecar, overwrite=True) \
        if job.save_failures else None
    records = []
    try:
        for a in range(job.first_attempt, job.last_attempt):
            if stop is not None and stop.is_set():
                raise ShardCancelled(job.index)
            res = run_attempt(env, library, job.generation, a, registrar, record=True)
            prov = res.provenance(job.generation, __version__)
            if res.success:
                ok.write_episode(res.frames, task_description(env), prov)
            elif bad is not None and res.frames:
                bad.write_episode(res.frames, task_description(env), {**prov, "failure": res.failure_reason})
            records.append(res.summary())
            if progress is not None:
                progress.put((job.index, res.success))
        ok.close()
        if bad is not None:
            bad.close()
    except BaseException:
        ok.abort()
        if bad is not None:
            bad.abort()
        raise
    result = {"index": job.index, "attempts": records, "num_success": sum(r["success"] for r in records),
              "has_dataset": (work / "shards" / name).exists()}
    write_json_atomic(work / "shards" / f"{name}.json", result)
    return result


# --------------------------------------------------------------------------------------------------------------
# coordinator side
# --------------------------------------------------------------------------------------------------------------
def work_dir(output: Path) -> Path:
    return output.with_name(output.name + ".work")


def failures_dir(output: Path) -> Path:
    return output.with_name(output.name + "_failures")


def _run_identity(run: RunConfig) -> dict[str, Any]:
    """What a resumed run must share with the run that made the work directory (as stored in JSON: tuples are
    lists)."""
    ident = {"generation": run.generation.to_dict(), "config_hash": run.generation.hash(),
             "source": str(Path(run.source).resolve()), "shard_size": run.shard_size, "version": __version__}
    return json.loads(json.dumps(ident, default=str))


def _command_identity(run: RunConfig) -> dict[str, Any]:
    """What makes two ``generate`` commands produce the same dataset (stored in the output's sidecar)."""
    return {"config_hash": run.generation.hash(), "source": str(Path(run.source).resolve()),
            "shard_size": run.shard_size, "num_demos": run.num_demos, "max_attempts": run.max_attempts}


def _completed_stats(run: RunConfig) -> dict[str, Any] | None:
    """The stats of ``run.output`` if it is a complete dataset made by this same command, else None."""
    output = Path(run.output)
    try:
        check_dataset(output)
        sidecar = read_sidecar(output)
        stats = json.loads((output / "stats.json").read_text())
    except (DatasetError, OSError, ValueError):
        return None
    return stats if sidecar.get("command") == _command_identity(run) else None


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def prepare_work(run: RunConfig):
    """Create or resume the work directory under an exclusive lock; returns it, its complete shards and the lock.

    The lock is taken before anything is deleted (``--overwrite`` included), so a live run's files are never
    touched; refusals leave the file system as they found it.
    """
    output = Path(run.output)
    work = work_dir(output)
    created = not work.exists()
    lock = _lock_work(work)
    try:
        if output.exists() and not run.overwrite:
            stats = _completed_stats(run)
            if stats is not None:
                raise AlreadyComplete(output, stats)
            raise DatasetError(f"output {output} already exists (pass --overwrite to replace it)")
        ident = _run_identity(run)
        if run.overwrite:
            for path in (output, partial_path(output), failures_dir(output), partial_path(failures_dir(output))):
                _remove(path)
            for child in work.iterdir():
                if child.name != LOCK_NAME:
                    _remove(child)
        elif not created:
            try:
                old = json.loads((work / "run.json").read_text())
            except (OSError, json.JSONDecodeError, UnicodeDecodeError):
                old = None  # killed before its run.json was written: nothing in it can be trusted
            if not isinstance(old, dict):
                for child in work.iterdir():
                    if child.name != LOCK_NAME:
                        _remove(child)
            elif {k: old.get(k) for k in ident if k != "version"} != {k: v for k, v in ident.items()
                                                                       if k != "version"}:
                raise DatasetError(f"{work} holds an unfinished run with different settings (no run is live on it); "
                                   "rerun that command to resume it, or pass --overwrite to discard it")
    except BaseException as e:
        if created or isinstance(e, AlreadyComplete):  # nothing of ours to keep / the leftover of a finished run
            shutil.rmtree(work, ignore_errors=True)
        lock.close()
        raise
    (work / "shards").mkdir(parents=True, exist_ok=True)
    write_json_atomic(work / "run.json", ident)
    done: dict[int, dict[str, Any]] = {}
    for kind in ("shards", "failures"):
        for p in (work / kind).glob("*"):
            if p.is_dir() and (p.name.endswith(".partial") or not (work / "shards" / f"{p.name}.json").exists()):
                shutil.rmtree(p)  # unfinished shard: regenerate it from its seeds
    for p in sorted((work / "shards").glob("shard-*.json")):
        try:
            rec = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            p.unlink()
            continue
        done[rec["index"]] = rec
    return work, done, lock


def _shard_len(run: RunConfig, index: int) -> int:
    first = index * run.shard_size
    return max(0, min(first + run.shard_size, run.max_attempts) - first)


def _discard_shard(work: Path, index: int, done: dict[int, dict[str, Any]]) -> None:
    for kind in ("shards", "failures"):
        shutil.rmtree(work / kind / shard_name(index), ignore_errors=True)
    (work / "shards" / f"{shard_name(index)}.json").unlink(missing_ok=True)
    done.pop(index, None)


def _prefix(done: dict[int, dict[str, Any]], num_shards: int) -> tuple[int, int]:
    """(number of contiguous complete shards from 0, successes in them)."""
    k = succ = 0
    while k < num_shards and k in done:
        succ += done[k]["num_success"]
        k += 1
    return k, succ


def check_source_values(library) -> None:
    """Refuse a source whose datagen columns hold NaN or inf (every attempt would fail as ``sim_error``)."""
    columns = (("target_poses", "target_pose"), ("eef_poses", "eef_pose"), ("gripper", "gripper_command"),
               ("nodes", "nodes"), ("object_poses", "object_pose"))
    for ep in library.episodes:
        for attr, column in columns:
            for name, values in getattr(ep, attr).items():
                if not np.isfinite(values).all():
                    raise DatasetError(f"--source {library.root}: column datagen.{column}.{name} of episode "
                                       f"{ep.episode_index} holds NaN or inf values; re-record or repair the source")


def check_task_kwargs(task: str, kwargs: dict[str, Any]) -> None:
    """Refuse ``--task_kwargs`` keys the task's constructor does not take (and those ``generate`` sets itself)."""
    from softmimicgen.sim.registry import task_class

    own = {"cameras": "--cameras", "image_size": "--image_size", "action_space": "--action_space",
           "grasp_mode": "--grasp_mode"}
    for key, flag in own.items():
        if key in kwargs:
            raise ConfigError(f"--task_kwargs: {key!r} is set by {flag}, not by --task_kwargs")
    try:
        params = inspect.signature(task_class(task)).parameters.values()
    except (TypeError, ValueError):
        return
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return
    accepted = sorted(p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
                      and p.name not in own and p.name != "self")
    unknown = sorted(set(kwargs) - set(accepted))
    if unknown:
        raise ConfigError(f"--task_kwargs: task {task!r} has no parameter {', '.join(map(repr, unknown))} "
                          f"(it takes: {', '.join(accepted) or 'none'})")


def usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def effective_workers(run: RunConfig, shards_left: int) -> tuple[int, str | None]:
    """``--workers`` capped at the usable cores and the shards left to run; a note when capped."""
    if run.workers == 0:
        return 0, None
    cores = usable_cores()
    if run.executor == "ray" and run.ray_address:  # a cluster: --workers is the cluster-wide concurrency
        cores = max(cores, run.workers)
    cap = max(1, min(cores, shards_left))
    if run.workers <= cap:
        return run.workers, None
    return cap, (f"note: --workers={run.workers} capped at {cap} ({cores} usable cores, {shards_left} shards of "
                 f"{run.shard_size} attempts to run)")


def validate_run(run: RunConfig) -> None:
    """Everything that can be checked before a file is touched or a worker started (one-line errors): the
    settings (:func:`check_run`) and a probe of the task with the source."""
    from softmimicgen.sim.registry import make_task
    from softmimicgen.source import load_source

    check_run(run)
    cfg = run.generation
    try:
        probe = make_task(cfg.task, cameras=(), **cfg.task_kwargs)
    except TypeError as e:
        raise ConfigError(f"--task_kwargs rejected by task {cfg.task!r}: {e}") from e
    if cfg.action_space != "eef":
        probe.close()
        try:
            probe = make_task(cfg.task, cameras=(), **cfg.env_kwargs())
        except TypeError as e:
            raise ConfigError(f"--action_space={cfg.action_space}: task {cfg.task!r} has no joint action space") from e
    try:
        library = load_source(run.source, cfg.task, probe.task_spec)
    finally:
        probe.close()
    check_source_values(library)


def check_run(run: RunConfig) -> None:
    """The checks of :func:`validate_run` that need no task env: flags, paths, ``--task_kwargs`` names."""
    run.validate()
    cfg = run.generation
    cfg.validate()
    outputs = run.outputs()
    check_no_overlap({"--source": run.source, **{f"input {p}": p for p in run.inputs}}, outputs)
    for name in ("--output", "--output's work directory"):
        check_output_location(outputs[name], flag=name)
    check_task_kwargs(cfg.task, cfg.task_kwargs)


def resolve_source_grasp_mode(run: RunConfig) -> GenerationConfig:
    """``run.generation`` with the grasp mode the source was recorded with (one-line refusal for another mode)."""
    from softmimicgen.config import resolve_grasp_mode
    from softmimicgen.source import source_grasp_mode

    sidecar = read_sidecar(run.source)
    if sidecar.get("task") != run.generation.task:  # a source of another task: load_source refuses it (one line)
        return run.generation
    return resolve_grasp_mode(run.generation, source_grasp_mode(sidecar), f"--source {run.source}")


def generate(run: RunConfig) -> dict[str, Any]:
    """Run (or resume) a generation; returns the stats (``stats["complete"]``: all ``num_demos`` were made).

    Raises ``ValueError`` subclasses for bad input (before anything is written), :class:`AlreadyComplete` when the
    output already holds this command's dataset, :class:`GenerationError` for a run that started but could not
    produce a dataset (nothing succeeded, disk full, ...).

    Order (what keeps a run's fixed cost low): the settings are checked here; then the executor starts and the
    task env + source are built and checked once, where the first shard will run (a local worker, or this process
    for ``workers=0`` and for runs that can only use one worker); only then is the work directory touched. With
    the local pool, merging the shards and writing the reports also run in a worker, which has the dataset
    libraries loaded already (this process never imports torch).
    """
    check_run(run)
    run = replace(run, generation=resolve_source_grasp_mode(run))  # the source's grasp mode; another is refused
    cfg = run.generation
    source = str(Path(run.source).resolve())
    output = Path(run.output)
    if output.exists() and not run.overwrite:  # answered before any worker starts (prepare_work checks again)
        if _completed_stats(run) is None:
            raise DatasetError(f"output {output} already exists (pass --overwrite to replace it)")
        prepare_work(run)[2].close()  # raises AlreadyComplete (removing a finished run's leftover work directory)
    executor = None
    if run.executor != "local":
        validate_run(run)  # Ray: probe here (its workers may be on other machines); started after prepare_work
    else:
        workers, _ = effective_workers(run, run.num_shards)
        if workers == 1:
            workers = 0  # one shard at a time either way: run it here, without a worker process's start-up
        executor = make_executor(workers, run.executor, run.ray_address)
        try:
            if workers == 0:
                prepare_context(cfg, source)
            else:  # every worker builds and checks the env it will use (in parallel, while this one waits)
                for fut in [executor.submit(_prepare_worker, cfg, source) for _ in range(workers)]:
                    fut.result()
        except BaseException:
            executor.shutdown(cancel=True)
            raise
    try:
        work, done, lock = prepare_work(run)
    except BaseException:
        if executor is not None:
            executor.shutdown(cancel=True)
        raise
    try:
        return _generate_locked(run, cfg, work, done, executor)
    finally:
        lock.close()


def _generate_locked(run: RunConfig, cfg: GenerationConfig, work: Path, done: dict[int, dict[str, Any]],
                     executor=None) -> dict[str, Any]:
    """The run under its lock; ``executor`` already started (local) or None (started here: Ray)."""
    num_shards = run.num_shards
    for index in [i for i, rec in done.items() if len(rec["attempts"]) != _shard_len(run, i)]:
        _discard_shard(work, index, done)  # cut short by an earlier, smaller --max_attempts: redo it whole
    workers, note = effective_workers(run, max(1, num_shards - len(done)))
    if note:
        print(note, file=sys.stderr)
    if executor is None:
        executor = make_executor(workers, run.executor, run.ray_address)
    elif isinstance(executor, InlineExecutor):
        workers = min(workers, 1)
    else:
        executor.workers = min(executor.workers, max(workers, 1))  # a resume may have fewer shards left
    clock = _RunClock(work)
    # the local pool and Ray bring their progress queue / stop event; inline runs use a plain queue
    progress_q, stop, manager = executor.channels() if hasattr(executor, "channels") else _progress_queue(0)
    pending: dict[Future, int] = {}
    attempts_done = sum(len(r["attempts"]) for r in done.values())
    succ_done = sum(r["num_success"] for r in done.values())
    # counts successful demos towards --num_demos (what the run is for); attempts and the success rate alongside
    bar = tqdm(total=run.num_demos, initial=min(succ_done, run.num_demos), desc=f"generate {cfg.task} [{cfg.mode}]",
               unit="demo", disable=not run.show_progress)
    bar.set_postfix_str(_attempts_postfix(attempts_done, succ_done, run.max_attempts))
    next_shard = 0
    interrupted = finished_loop = False
    try:
        while True:
            k, succ = _prefix(done, num_shards)
            if succ >= run.num_demos or k == num_shards:
                break
            timed_out = run.time_limit_s is not None and clock.this_run_s() > run.time_limit_s
            while not timed_out and len(pending) < max(executor.workers, 1) and next_shard < num_shards:
                if next_shard not in done:
                    first = next_shard * run.shard_size
                    job = ShardJob(next_shard, first, min(first + run.shard_size, run.max_attempts), cfg,
                                   str(Path(run.source).resolve()), str(work), run.save_failures)
                    pending[executor.submit(run_shard, job, progress_q, stop)] = next_shard
                next_shard += 1
            if not pending:
                break
            finished, _ = wait(list(pending), timeout=0.5, return_when=FIRST_COMPLETED)
            new_attempts, new_succ = _drain(progress_q)
            attempts_done += new_attempts
            succ_done += new_succ
            if new_attempts:  # the postfix first, so the bar's redraw shows both at once
                bar.set_postfix_str(_attempts_postfix(attempts_done, succ_done, run.max_attempts), refresh=False)
                bar.update(min(succ_done, run.num_demos) - bar.n)
            for fut in finished:
                index = pending.pop(fut)
                try:
                    rec = fut.result()
                except OSError as e:
                    raise GenerationError(f"writing shard {index} under {work} failed: {_os_error(e)}; complete "
                                          "shards are kept: fix that and rerun the same command to resume") from e
                done[rec["index"]] = rec
                clock.save()
        finished_loop = True
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        bar.close()
        if pending and not interrupted:
            stop.set()  # enough successes (or a failure): running shards stop after their current attempt
        if not finished_loop:
            _close(executor, manager, cancel=interrupted, drop_queued=bool(pending))
        clock.save()
    try:
        for fut in pending:  # stopped shards: queued ones are dropped, running ones end after their attempt
            fut.cancel()
        wait(list(pending))
        return finish(run, work, done, num_shards, clock, workers, executor=executor)
    except OSError as e:
        for path in (partial_path(Path(run.output)), partial_path(failures_dir(Path(run.output)))):
            shutil.rmtree(path, ignore_errors=True)
        raise GenerationError(f"merging the shards into {run.output} failed: {_os_error(e)}; the shards are kept in "
                              f"{work}: fix that and rerun the same command to finish") from e
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        _close(executor, manager, cancel=interrupted, drop_queued=True)


def _close(executor, manager, cancel: bool, drop_queued: bool) -> None:
    executor.shutdown(cancel=cancel, drop_queued=drop_queued)
    if manager is not None:
        manager.shutdown()


def _os_error(e: OSError) -> str:
    if e.errno == errno.ENOSPC:
        return f"no space left on device ({e.filename or 'while writing'})"
    return f"{e.strerror or e}{f' ({e.filename})' if e.filename else ''}"


class _RunClock:
    """Wall time of the whole run across interruptions: earlier invocations' time is kept in ``work/clock.json``."""

    def __init__(self, work: Path) -> None:
        self.path = work / "clock.json"
        try:
            saved = json.loads(self.path.read_text())
        except (OSError, ValueError):
            saved = {}
        self.earlier_s = float(saved.get("earlier_s", 0.0))
        self.invocations = int(saved.get("invocations", 0)) + 1
        self.t0 = time.perf_counter()

    def this_run_s(self) -> float:
        return time.perf_counter() - self.t0

    def total_s(self) -> float:
        return self.earlier_s + self.this_run_s()

    def save(self) -> None:
        try:
            write_json_atomic(self.path, {"earlier_s": self.total_s(), "invocations": self.invocations})
        except OSError:
            pass  # best effort (a full disk is reported by the shard or merge that hit it)


LOCK_NAME = ".lock"


def _lock_work(work: Path):
    """An exclusive lock on the work directory for this run (two runs writing one output would mix shards).

    Creates the directory if needed. The lock file holds the owner's pid for the message a second run gets. A lock
    file deleted by its finishing owner between our open and our lock is detected (inode check) and retried.
    """
    import fcntl

    for _ in range(20):
        work.mkdir(parents=True, exist_ok=True)
        path = work / LOCK_NAME
        handle = open(path, "a+")  # noqa: SIM115 - held open for the whole run; "a+" keeps the owner's pid
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as e:
            handle.seek(0)
            pid = handle.read().strip()
            handle.close()
            owner = f" (pid {pid})" if pid.isdigit() else ""
            raise DatasetError(f"a generation run{owner} is live on {work}: wait for it or stop it first "
                               "(nothing is deleted or written while it runs, --overwrite included)") from e
        try:
            same = os.stat(path).st_ino == os.fstat(handle.fileno()).st_ino
        except FileNotFoundError:
            same = False
        if same:
            handle.seek(0)
            handle.truncate()
            handle.write(f"{os.getpid()}\n")
            handle.flush()
            return handle
        handle.close()  # the previous owner removed the directory after we opened the file: start again
    raise DatasetError(f"could not lock {work}: it keeps being removed by another run")


def _progress_queue(workers: int):
    """For an executor without channels of its own (inline): a queue the shard reports each finished attempt on,
    a stop event it checks between attempts, and no manager. (The local pool and Ray bring theirs.)"""
    import threading

    del workers
    return queue.SimpleQueue(), threading.Event(), None


def _drain(q) -> tuple[int, int]:
    """Count the attempts reported since the last call: (attempts, successes)."""
    n = succ = 0
    while True:
        try:
            _, ok = q.get_nowait()
        except (queue.Empty, EOFError, OSError):
            return n, succ
        n += 1
        succ += bool(ok)


def _attempts_postfix(attempts: int, successes: int, max_attempts: int) -> str:
    """The bar's postfix: attempts used of ``--max_attempts`` and the success rate so far."""
    return f"attempts={attempts}/{max_attempts}, success rate={successes / max(attempts, 1):.0%}"


def finish(run: RunConfig, work: Path, done: dict[int, dict[str, Any]], num_shards: int, clock: _RunClock,
           workers: int, executor=None) -> dict[str, Any]:
    """Cut the contiguous prefix of shards at ``num_demos`` successes, merge, write stats and pictures.

    The dataset work (:func:`write_outputs`) runs on ``executor`` when it is the local process pool (a worker has
    the dataset libraries loaded), else in this process.
    """
    k, _ = _prefix(done, num_shards)
    records: list[dict[str, Any]] = []
    shards: list[tuple[str, int | None]] = []  # (shard dataset, keep only its first n episodes / None: all)
    need = run.num_demos
    for i in range(k):
        rec = done[i]
        take = min(rec["num_success"], need)
        if take < rec["num_success"]:  # keep attempts up to the last success we keep
            last = [j for j, a in enumerate(rec["attempts"]) if a["success"]][take - 1]
            records += rec["attempts"][: last + 1]
            if take:
                shards.append((str(work / "shards" / shard_name(i)), take))
        else:
            records += rec["attempts"]
            if rec["has_dataset"]:
                shards.append((str(work / "shards" / shard_name(i)), None))
        need -= take
        if need == 0:
            break
    this_s = clock.this_run_s()
    stats = compute_stats(records, clock.earlier_s + this_s, workers, {
        "task": run.generation.task, "mode": run.generation.mode, "config_hash": run.generation.hash(),
        "num_demos_requested": run.num_demos, "max_attempts": run.max_attempts,
        "complete": need == 0, "generator_version": __version__,
        "stop_reason": "complete" if need == 0 else ("time_limit" if k < num_shards else "max_attempts"),
        "invocations": clock.invocations, "this_invocation_s": this_s,
        "workers_requested": run.workers,
    })
    if not shards:
        write_json_atomic(work / "stats.json", stats)
        raise GenerationError(f"0 of {len(records)} attempts succeeded ({format_summary(stats).splitlines()[-1]}); "
                              f"stats in {work / 'stats.json'}")
    fails = [str(work / "failures" / shard_name(i)) for i in range(k) if (work / "failures" / shard_name(i)).exists()] \
        if run.save_failures else None
    plan = OutputPlan(shards=shards, fails=fails, work=str(work), output=run.output,
                      sidecar={**read_sidecar(shards[0][0]), "kind": "generated", "command": _command_identity(run)},
                      stats=stats, records=records, title=f"{run.generation.task} [{run.generation.mode}]",
                      source=run.source)
    if run.show_progress:
        print(f"merging {len(shards)} shards ({run.num_demos - need} demos) into {run.output} ...", file=sys.stderr,
              flush=True)
    if isinstance(executor, LocalProcessExecutor):
        executor.submit(write_outputs, plan).result()
    else:
        write_outputs(plan)
    if not run.keep_work:
        shutil.rmtree(work, ignore_errors=True)
    return stats


@dataclass(frozen=True)
class OutputPlan:
    """What :func:`write_outputs` makes of a finished run's shards (plain data: it may run in a worker)."""

    shards: list[tuple[str, int | None]]  # shard datasets in order, each with the episodes to keep (None: all)
    fails: list[str] | None  # failed-attempt shards to merge (None: --save_failures off)
    work: str
    output: str
    sidecar: dict[str, Any]
    stats: dict[str, Any]
    records: list[dict[str, Any]]
    title: str
    source: str


def write_outputs(plan: OutputPlan) -> None:
    """Trim, merge the shards into ``plan.output`` (failures first: once the output exists the run is complete),
    with ``stats.json``, ``stats.png`` and the gallery added before the output's rename."""
    work, output = Path(plan.work), Path(plan.output)
    shards = [Path(p) if take is None else keep_first_episodes(Path(p), take, work / "trim" / Path(p).name)
              for p, take in plan.shards]

    def add_reports(partial: Path) -> None:
        write_json_atomic(partial / "stats.json", plan.stats)
        plot_stats(plan.records, partial / "stats.png", title=plan.title)
        from softmimicgen.gallery import write_generation_gallery  # gallery.mp4 when the dataset has camera videos

        write_generation_gallery(partial, plan.source)

    if plan.fails is not None:
        fail_out = failures_dir(output)
        _remove(fail_out)
        if plan.fails:
            merge_datasets([Path(p) for p in plan.fails], fail_out, {**plan.sidecar, "kind": "failed_attempts"})
    merge_datasets(shards, output, plan.sidecar, before_rename=add_reports)
