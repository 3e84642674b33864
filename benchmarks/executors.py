"""Ray executor vs the local process pool on the same work: attempts/min and overhead per shard.

Prints a Markdown table (not a pass/fail test). The same command, seed and source for both executors, so both make
the same dataset (checked). Needs the ``[ray]`` extra::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/executors.py --task=toy_reach --attempts=24 --workers=2

Overhead per shard = (wall time x workers - time inside attempts) / shards: what running a shard costs beyond its
attempts (process start and imports, env construction, dataset finalize, scheduling, for Ray also its task and
actor calls). Ray's own start (``ray.init``) is measured separately.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import argparse
import shutil
import tempfile
import time
from pathlib import Path


def run_once(executor: str, source: Path, out: Path, task: str, attempts: int, workers: int, shard: int) -> dict:
    from softmimicgen.config import GenerationConfig
    from softmimicgen.run import RunConfig, generate

    run = RunConfig(source=str(source), output=str(out), num_demos=attempts, max_attempts=attempts,
                    shard_size=shard, workers=workers, show_progress=False, executor=executor,
                    generation=GenerationConfig(task=task, seed=0, cameras=False))
    t0 = time.perf_counter()
    stats = generate(run)
    wall = time.perf_counter() - t0
    n = stats["num_attempts"]
    inside = stats["attempt_time_s"] * n
    shards = -(-n // shard)
    return {"executor": executor, "attempts": n, "successes": stats["num_success"], "wall_s": wall,
            "attempts_per_min": 60 * n / wall, "attempt_s": stats["attempt_time_s"],
            "overhead_per_shard_s": (wall * workers - inside) / shards}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="toy_reach")
    p.add_argument("--attempts", type=int, default=24)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--shard_size", type=int, default=4)
    p.add_argument("--source_demos", type=int, default=2)
    args = p.parse_args(argv)
    import numpy as np
    import ray

    from softmimicgen.datasets import read_frames
    from softmimicgen.recording import record_source

    tmp = Path(tempfile.mkdtemp(prefix="bench-executors-"))
    try:
        record_source(args.task, tmp / "src", num_demos=args.source_demos, seed=0, cameras=False,
                      show_progress=False)
        source = tmp / "src"
        rows = [run_once("local", source, tmp / "local", args.task, args.attempts, args.workers, args.shard_size)]
        t0 = time.perf_counter()
        ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False, configure_logging=False)
        ray_start = time.perf_counter() - t0
        try:
            rows.append(run_once("ray", source, tmp / "ray", args.task, args.attempts, args.workers, args.shard_size))
        finally:
            ray.shutdown()
        same = all(np.array_equal(a, b) for a, b in zip(read_frames(tmp / "local", ["action"]).values(),
                                                         read_frames(tmp / "ray", ["action"]).values(), strict=True))
        print(f"task {args.task}, {args.attempts} attempts in shards of {args.shard_size}, {args.workers} workers, "
              f"{os.cpu_count()} cores; ray.init {ray_start:.1f} s (not in the Ray row); same dataset: {same}\n")
        print("| executor | attempts | successes | wall (s) | attempts/min | s per attempt | overhead per shard (s) |")
        print("|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['executor']} | {r['attempts']} | {r['successes']} | {r['wall_s']:.1f} | "
                  f"{r['attempts_per_min']:.1f} | {r['attempt_s']:.3f} | {r['overhead_per_shard_s']:.1f} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
