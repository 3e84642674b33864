"""A generation run: shards of attempts on an executor, crash-safe resume, merge, statistics.

Layout while running (``<output>.work/``)::

    run.json                 the generation config and its hash (a resume must match it)
    shards/shard-000007/     a complete LeRobotDataset of that shard's successful attempts (may be absent)
    shards/shard-000007.json the shard's attempt records; written last, so it marks the shard complete
    failures/shard-000007/   failed attempts (with --save_failures)

Shard ``k`` holds attempts ``[k * shard_size, (k+1) * shard_size)``; attempt ``a`` has scene seed
``attempt_seed(seed, a)``. The dataset is the first ``num_demos`` successes in attempt order, so the result does not
depend on the number of workers or on interruptions. After a kill -9 or Ctrl-C, complete shards stay; anything else
is discarded on restart and regenerated from its seeds. ``<output>`` appears (by rename) only when complete.
"""

from __future__ import annotations

import json
import math
import os
import queue
import shutil
import time
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from softmimicgen import __version__
from softmimicgen.datasets import (
    DatasetError,
    DatasetWriter,
    dataset_features,
    env_sidecar,
    keep_first_episodes,
    merge_datasets,
    partial_path,
    write_json_atomic,
)
from softmimicgen.executors import make_executor
from softmimicgen.generator import GenerationConfig, Registrar, run_attempt
from softmimicgen.stats import compute_stats, format_summary, plot_stats


class GenerationError(RuntimeError):
    """A run could not produce a dataset (one-line message)."""


@dataclass
class RunConfig:
    """A generation run. ``workers=0`` runs attempts in this process."""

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

    def validate(self) -> None:
        if self.num_demos < 1:
            raise ValueError(f"--num_demos must be >= 1, got {self.num_demos}")
        if self.max_attempts < 1:
            raise ValueError(f"--max_attempts must be >= 1, got {self.max_attempts}")
        if self.workers < 0:
            raise ValueError(f"--workers must be >= 0, got {self.workers}")
        if self.shard_size < 1:
            raise ValueError(f"--shard_size must be >= 1, got {self.shard_size}")
        if self.time_limit_s is not None and self.time_limit_s <= 0:
            raise ValueError(f"--time_limit_s must be > 0, got {self.time_limit_s}")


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
    key = (job.generation.hash(), job.source)
    if _CONTEXT.get("key") != key:
        from softmimicgen.recording import camera_kwargs
        from softmimicgen.sim.registry import make_task
        from softmimicgen.source import load_source

        if "env" in _CONTEXT:
            _CONTEXT["env"].close()
        cfg = job.generation
        env = make_task(cfg.task, **camera_kwargs(cfg.cameras, cfg.image_size), **cfg.task_kwargs)
        library = load_source(job.source, cfg.task, env.task_spec)
        _CONTEXT.update(key=key, env=env, library=library, registrar=Registrar(cfg))
    return _CONTEXT["env"], _CONTEXT["library"], _CONTEXT["registrar"]


def shard_name(index: int) -> str:
    return f"shard-{index:06d}"


def run_shard(job: ShardJob, progress=None) -> dict[str, Any]:
    """Run a shard's attempts; write its successes (and failures) as datasets, then its record file."""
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


def _run_identity(run: RunConfig) -> dict[str, Any]:
    return {"generation": run.generation.to_dict(), "config_hash": run.generation.hash(),
            "source": str(Path(run.source).resolve()), "shard_size": run.shard_size, "version": __version__}


def prepare_work(run: RunConfig):
    """Create or resume the work directory under an exclusive lock; returns it, its complete shards and the lock."""
    output = Path(run.output)
    work = work_dir(output)
    if output.exists():
        if not run.overwrite:
            raise DatasetError(f"output {output} already exists (pass --overwrite to replace it)")
        shutil.rmtree(output)
    if run.overwrite and work.exists():
        shutil.rmtree(work)
    ident = _run_identity(run)
    if work.exists():
        old = json.loads((work / "run.json").read_text()) if (work / "run.json").is_file() else {}
        if {k: old.get(k) for k in ident if k != "version"} != {k: v for k, v in ident.items() if k != "version"}:
            raise DatasetError(f"{work} holds an unfinished run with different settings; rerun that command to "
                               "resume it, or pass --overwrite to start over")
    (work / "shards").mkdir(parents=True, exist_ok=True)
    lock = _lock_work(work)
    write_json_atomic(work / "run.json", ident)
    done: dict[int, dict[str, Any]] = {}
    for kind in ("shards", "failures"):
        for p in (work / kind).glob("*"):
            if p.is_dir() and (p.name.endswith(".partial") or not (work / "shards" / f"{p.name}.json").exists()):
                shutil.rmtree(p)  # unfinished shard: regenerate it from its seeds
    for p in sorted((work / "shards").glob("shard-*.json")):
        try:
            rec = json.loads(p.read_text())
        except json.JSONDecodeError:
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


def generate(run: RunConfig) -> dict[str, Any]:
    """Run (or resume) a generation; returns the stats. Raises GenerationError if nothing succeeded."""
    from softmimicgen.sim.registry import make_task
    from softmimicgen.source import load_source

    run.validate()
    cfg = run.generation
    probe = make_task(cfg.task, cameras=(), **cfg.task_kwargs)  # fail fast on bad task / source
    load_source(run.source, cfg.task, probe.task_spec)
    probe.close()
    work, done, lock = prepare_work(run)
    num_shards = math.ceil(run.max_attempts / run.shard_size)
    for index in [i for i, rec in done.items() if len(rec["attempts"]) != _shard_len(run, i)]:
        _discard_shard(work, index, done)  # cut short by an earlier, smaller --max_attempts: redo it whole
    t0 = time.perf_counter()
    executor = make_executor(run.workers)
    progress_q, manager = _progress_queue(run.workers)
    pending: dict[Future, int] = {}
    attempts_done = sum(len(r["attempts"]) for r in done.values())
    succ_done = sum(r["num_success"] for r in done.values())
    bar = tqdm(total=run.max_attempts, initial=attempts_done, desc=f"generate {cfg.task} [{cfg.mode}]",
               unit="attempt", disable=not run.show_progress)
    bar.set_postfix(success=succ_done)
    next_shard = 0
    interrupted = False
    try:
        while True:
            k, succ = _prefix(done, num_shards)
            if succ >= run.num_demos or k == num_shards:
                break
            timed_out = run.time_limit_s is not None and time.perf_counter() - t0 > run.time_limit_s
            while not timed_out and len(pending) < max(executor.workers, 1) and next_shard < num_shards:
                if next_shard not in done:
                    first = next_shard * run.shard_size
                    job = ShardJob(next_shard, first, min(first + run.shard_size, run.max_attempts), cfg,
                                   str(Path(run.source).resolve()), str(work), run.save_failures)
                    pending[executor.submit(run_shard, job, progress_q)] = next_shard
                next_shard += 1
            if not pending:
                break
            finished, _ = wait(list(pending), timeout=0.5, return_when=FIRST_COMPLETED)
            new_attempts, new_succ = _drain(progress_q, bar)
            succ_done += new_succ
            for fut in finished:
                pending.pop(fut)
                rec = fut.result()
                done[rec["index"]] = rec
            if new_attempts:
                bar.set_postfix(success=succ_done, rate=f"{succ_done / max(bar.n, 1):.0%}")
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        bar.close()
        executor.shutdown(cancel=interrupted or bool(pending))
        if manager is not None:
            manager.shutdown()
    try:
        return finish(run, work, done, num_shards, time.perf_counter() - t0)
    finally:
        lock.close()


def _lock_work(work: Path):
    """An exclusive lock on the work directory for this run (two runs writing one output would mix shards)."""
    import fcntl

    handle = open(work / ".lock", "w")  # noqa: SIM115 - held open for the whole run
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError as e:
        handle.close()
        raise DatasetError(f"another generation run is writing {work}; wait for it or stop it first") from e
    return handle


def _progress_queue(workers: int):
    """A queue the workers report each finished attempt on (a Manager queue crosses spawned processes)."""
    if workers == 0:
        return queue.SimpleQueue(), None
    import multiprocessing as mp
    from multiprocessing.managers import SyncManager

    from softmimicgen.executors import watch_parent

    manager = SyncManager(ctx=mp.get_context("spawn"))
    manager.start(initializer=watch_parent, initargs=(os.getpid(),))
    return manager.Queue(), manager


def _drain(q, bar) -> tuple[int, int]:
    """Count the attempts reported since the last call: (attempts, successes)."""
    n = succ = 0
    while True:
        try:
            _, ok = q.get_nowait()
        except (queue.Empty, EOFError, OSError):
            return n, succ
        bar.update(1)
        n += 1
        succ += bool(ok)


def finish(run: RunConfig, work: Path, done: dict[int, dict[str, Any]], num_shards: int, wall_s: float):
    """Cut the contiguous prefix of shards at ``num_demos`` successes, merge, write stats and pictures."""
    k, _ = _prefix(done, num_shards)
    records: list[dict[str, Any]] = []
    shards: list[Path] = []
    need = run.num_demos
    for i in range(k):
        rec = done[i]
        take = min(rec["num_success"], need)
        if take < rec["num_success"]:  # keep attempts up to the last success we keep
            last = [j for j, a in enumerate(rec["attempts"]) if a["success"]][take - 1]
            records += rec["attempts"][: last + 1]
            if take:
                shards.append(keep_first_episodes(work / "shards" / shard_name(i), take, work / "trim" / shard_name(i)))
        else:
            records += rec["attempts"]
            if rec["has_dataset"]:
                shards.append(work / "shards" / shard_name(i))
        need -= take
        if need == 0:
            break
    output = Path(run.output)
    stats = compute_stats(records, wall_s, run.workers, {
        "task": run.generation.task, "mode": run.generation.mode, "config_hash": run.generation.hash(),
        "num_demos_requested": run.num_demos, "max_attempts": run.max_attempts,
        "complete": need == 0, "generator_version": __version__,
    })
    if not shards:
        write_json_atomic(work / "stats.json", stats)
        raise GenerationError(f"0 of {len(records)} attempts succeeded ({format_summary(stats).splitlines()[-1]}); "
                              f"stats in {work / 'stats.json'}")
    sidecar = {**json.loads((shards[0] / "meta" / "softmimicgen.json").read_text()), "kind": "generated"}

    def add_reports(partial: Path) -> None:
        write_json_atomic(partial / "stats.json", stats)
        plot_stats(records, partial / "stats.png", title=f"{run.generation.task} [{run.generation.mode}]")

    merge_datasets(shards, output, sidecar, before_rename=add_reports)
    if run.save_failures:
        fails = [work / "failures" / shard_name(i) for i in range(k) if (work / "failures" / shard_name(i)).exists()]
        if fails:
            fail_out = output.with_name(output.name + "_failures")
            if fail_out.exists():
                shutil.rmtree(fail_out)
            merge_datasets(fails, fail_out, {**sidecar, "kind": "failed_attempts"})
    if not run.keep_work:
        shutil.rmtree(work, ignore_errors=True)
    if partial_path(output).exists():
        shutil.rmtree(partial_path(output))
    return stats
