"""Generation benchmark: success rate per task and mode, throughput, registration vs simulation time, scaling.

    python benchmarks/generation.py --tasks=franka_rope,franka_cube_stack --attempts=100 --sources=1 \
        [--modes=soft,soft-rpm,mimicgen] [--camera_attempts=20] [--scaling_attempts=16] [--grasp_mode=pinch]

Prints Markdown tables (paste into docs/benchmarks.md) and writes ``<output>/generation_bench.json``.
Success: attempts on D' with cameras off (cameras do not change the physics). Throughput with cameras: a separate
short run with two 84x84 cameras and video encoding. Scaling: the same attempts with 1 and 2 workers.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from softmimicgen.generator import GenerationConfig  # noqa: E402
from softmimicgen.recording import record_source  # noqa: E402
from softmimicgen.run import GenerationError, RunConfig, generate, work_dir  # noqa: E402


def run_mode(source: Path, out: Path, task: str, mode: str, attempts: int, workers: int, cameras: bool,
             seed: int, grasp_mode: str | None = None) -> dict:
    if out.exists():
        shutil.rmtree(out)
    cfg = GenerationConfig(task=task, mode=mode, seed=seed, cameras=cameras, grasp_mode=grasp_mode)
    run = RunConfig(str(source), str(out), cfg, num_demos=attempts, max_attempts=attempts, workers=workers,
                    overwrite=True, show_progress=False)
    t0 = time.perf_counter()
    try:
        stats = generate(run)
    except GenerationError:
        stats = json.loads((work_dir(out) / "stats.json").read_text())
    stats["wall_including_merge_s"] = time.perf_counter() - t0
    shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(work_dir(out), ignore_errors=True)
    return stats


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="franka_rope,franka_towel,franka_jenga,franka_cube_stack")
    p.add_argument("--modes", default="soft,soft-rpm,mimicgen")
    p.add_argument("--attempts", type=int, default=100)
    p.add_argument("--sources", type=int, default=1)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--camera_attempts", type=int, default=0)
    p.add_argument("--scaling_attempts", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--output", default="outputs/bench_generation")
    p.add_argument("--grasp_mode", choices=("attach", "pinch"), default=None,
                   help="record the sources and generate with this grasp mode (default: each task's own)")
    args = p.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    results: dict = {"settings": vars(args), "tasks": {}}
    for task in args.tasks.split(","):
        grasp = f"_{args.grasp_mode}" if args.grasp_mode else ""
        source = out / f"{task}_source{args.sources}{grasp}"
        if not source.exists():
            record_source(task, source, num_demos=args.sources, seed=args.seed, cameras=args.camera_attempts > 0,
                          show_progress=False, grasp_mode=args.grasp_mode)
        r = results["tasks"][task] = {"modes": {}}
        for mode in args.modes.split(","):
            r["modes"][mode] = run_mode(source, out / f"{task}_{mode}{grasp}", task, mode, args.attempts,
                                        args.workers, False, args.seed, args.grasp_mode)
            s = r["modes"][mode]
            print(f"{task} {mode}: {s['num_success']}/{s['num_attempts']} {s['failures_by_reason']}", flush=True)
        if args.camera_attempts:
            r["cameras"] = run_mode(source, out / f"{task}_cam{grasp}", task, "soft", args.camera_attempts,
                                    args.workers, True, args.seed + 1, args.grasp_mode)
        if args.scaling_attempts:
            r["scaling"] = {w: run_mode(source, out / f"{task}_w{w}{grasp}", task, "soft", args.scaling_attempts, w,
                                        False, args.seed + 2, args.grasp_mode) for w in (1, 2)}
        (out / "generation_bench.json").write_text(json.dumps(results, indent=2, default=str))
    print(format_tables(results))
    return 0


def format_tables(results: dict) -> str:
    lines = ["| task | mode | success | attempts/min | demos/core-h | registration % | simulation % | top failures |",
             "|---|---|---|---|---|---|---|---|"]
    for task, r in results["tasks"].items():
        for mode, s in r["modes"].items():
            fails = ", ".join(f"{k} {v}" for k, v in sorted(s["failures_by_reason"].items(), key=lambda kv: -kv[1]))
            lines.append(
                f"| {task} | {mode} | {s['num_success']}/{s['num_attempts']} ({100 * s['success_rate']:.0f}%) | "
                f"{s['attempts_per_minute'] or 0:.1f} | {s['successes_per_core_hour'] or 0:.0f} | "
                f"{100 * (s['registration_fraction'] or 0):.2f} | {100 * (s['simulation_fraction'] or 0):.0f} | "
                f"{fails or '-'} |")
    cam = [(t, r["cameras"]) for t, r in results["tasks"].items() if "cameras" in r]
    if cam:
        lines += ["", "| task (soft, 2 cameras 84x84 + video) | success | attempts/min | demos/core-h |",
                  "|---|---|---|---|"]
        for t, s in cam:
            lines.append(f"| {t} | {s['num_success']}/{s['num_attempts']} | {s['attempts_per_minute'] or 0:.1f} | "
                         f"{s['successes_per_core_hour'] or 0:.0f} |")
    sc = [(t, r["scaling"]) for t, r in results["tasks"].items() if "scaling" in r]
    if sc:
        lines += ["", "| task | attempts/min, 1 worker | attempts/min, 2 workers | speed-up |", "|---|---|---|---|"]
        for t, s in sc:
            a1, a2 = s[1]["attempts_per_minute"] or 0, s[2]["attempts_per_minute"] or 0
            lines.append(f"| {t} | {a1:.1f} | {a2:.1f} | {a2 / a1 if a1 else 0:.2f}x |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
