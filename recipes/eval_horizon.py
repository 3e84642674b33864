"""Success against the rollout step limit: evaluate checkpoints once with a longer limit, read off every shorter one.

The built-in evaluation re-seeds every RNG with the episode's seed before the episode and the env terminates on
success, so an episode run with a limit of ``L2`` control steps is the same episode as with ``L1 < L2`` up to step
``L1``: it succeeds within ``L1`` steps exactly when the ``L1`` run succeeds. One evaluation at ``--episode-length``
therefore gives the success rate at every limit up to it (``success_within``), the task's own limit
(``max_episode_steps``, the protocol of the Table 1 rows) included - a check against the numbers already reported.

Why: a policy that hesitates (a sampled "open" step, a slower approach) needs more steps than the demos it learned
from. MimicGen registers 400-step evaluation horizons for its Stack / Threading / Square datasets and longer ones
for datasets with longer demos (``mimicgen/__init__.py``'s ``DATASET_REGISTRY``); ``franka_cube_stack``'s 200-step
limit equals its longest generated demo (166-200 steps, median 173, on the 500-demo Table 1 set).

    MENAGERIE_ROOT=... OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python recipes/eval_horizon.py \\
        --task franka_cube_stack --episode-length 400 --out outputs/horizon/cube \\
        --run "BC 2x128:0=outputs/.../seed0/checkpoints/020000/pretrained_model" --run "BC 2x128:1=..." \\
        [--n-episodes 50] [--eval-seed 100000] [--eval-workers 1] [--plot docs/images/horizon_cube.png]

``--run GROUP:SEED=CHECKPOINT`` (repeatable): a ``pretrained_model`` folder; runs of one GROUP are the seeds of one
Table 1 row (max over seeds and mean +- std per group). Writes ``--out``/``horizon.md`` / ``horizon.json`` and, per
run, its evaluation (cached: a finished run is not rolled out again) and the plot (cumulative success vs limit).
Evaluation: D' seeds ``eval_seed + i``, cameras off, the task's ``max_episode_steps`` as the short limit.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from softmimicgen.card import wilson_interval  # noqa: E402
from softmimicgen.datasets import write_json_atomic  # noqa: E402
from softmimicgen.training import EvalRecord, EvalSpec, evaluate_checkpoint, reason_counts, summarize  # noqa: E402

RUN_RE = re.compile(r"^(?P<group>[^=:]+):(?P<seed>\d+)=(?P<path>.+)$")


def success_within(result: dict[str, Any], limit: int) -> list[bool]:
    """Per episode of an :func:`evaluate_checkpoint` result: did it succeed within ``limit`` control steps."""
    return [bool(s) and int(n) <= limit for s, n in zip(result["successes"], result["steps"], strict=True)]


def parse_run(text: str) -> tuple[str, int, Path]:
    """``GROUP:SEED=CHECKPOINT`` -> (group, seed, path); a one-line ``SystemExit`` on a bad value."""
    m = RUN_RE.match(text)
    if not m:
        raise SystemExit(f"--run {text!r}: expected GROUP:SEED=CHECKPOINT, e.g. 'BC:0=outputs/.../pretrained_model'")
    path = Path(m["path"])
    if not (path / "config.json").is_file():
        raise SystemExit(f"--run {text!r}: {path} is not a pretrained_model folder (no config.json)")
    return m["group"].strip(), int(m["seed"]), path


def _slug(group: str, seed: int) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", group).strip("_") + f"_s{seed}"


def rate(flags: list[bool]) -> dict[str, Any]:
    """Success rate with its 95% Wilson interval."""
    k, n = int(sum(flags)), len(flags)
    return {"wins": k, "trials": n, "success": k / n if n else 0.0, "ci95": list(wilson_interval(k, n))}


def summarize_runs(runs: list[dict[str, Any]], limits: list[int]) -> dict[str, dict[str, Any]]:
    """Per group and limit: the seeds' success and :func:`softmimicgen.training.summarize`'s max over seeds and
    mean +- std (population std, as Table 1)."""
    groups: dict[str, dict[str, Any]] = {}
    for run in runs:
        groups.setdefault(run["group"], {"seeds": [], "runs": []})
        groups[run["group"]]["seeds"].append(run["seed"])
        groups[run["group"]]["runs"].append(run)
    for g in groups.values():
        members = g.pop("runs")
        for L in limits:
            summary = summarize([EvalRecord(r["seed"], L, r["at"][str(L)]["success"]) for r in members])
            g[str(L)] = [r["at"][str(L)]["success"] for r in members]
            g[f"max_{L}"], g[f"mean_{L}"], g[f"std_{L}"] = summary["max"], summary["mean"], summary["std"]
    return groups


def markdown(runs: list[dict[str, Any]], groups: dict[str, dict[str, Any]], short: int, long: int, task: str) -> str:
    def pct(r):
        return f"{100 * r['success']:.0f} [{100 * r['ci95'][0]:.0f}, {100 * r['ci95'][1]:.0f}]"

    lines = [f"{task}: success within the task's limit ({short} control steps) and within {long}, from one "
             f"evaluation at {long} (95% Wilson intervals)", "",
             f"| row | seed | trials | within {short} | within {long} | failures at {long} | CPU s |",
             "|---|---|---|---|---|---|---|"]
    for run in runs:
        reasons = ", ".join(f"{k} {v}" for k, v in run["reason_counts"].items() if k != "success") or "-"
        lines.append(f"| {run['group']} | {run['seed']} | {run['at'][str(long)]['trials']} | "
                     f"{pct(run['at'][str(short)])} | {pct(run['at'][str(long)])} | {reasons} | {run['cpu_s']:.0f} |")
    lines += ["", f"| row | seeds | max / mean +- std within {short} | max / mean +- std within {long} |",
              "|---|---|---|---|"]
    for name, g in groups.items():
        cells = [f"{100 * g[f'max_{L}']:.0f} / {100 * g[f'mean_{L}']:.1f} +- {100 * g[f'std_{L}']:.1f}"
                 for L in (short, long)]
        lines.append(f"| {name} | {', '.join(map(str, g['seeds']))} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def plot(runs: list[dict[str, Any]], short: int, long: int, path: Path, title: str) -> Path:
    """Cumulative success (%) against the step limit, one line per run; the task's limit dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    limits = np.arange(0, long + 1)
    colours = {g: f"C{i}" for i, g in enumerate(dict.fromkeys(r["group"] for r in runs))}
    # seeds by line style: eight distinct dash patterns before one repeats
    styles = ["-", "--", ":", "-.", (0, (8, 2)), (0, (1, 4)), (0, (5, 1, 1, 1, 1, 1)), (0, (3, 3))]
    for run in runs:
        steps = np.array([n for s, n in zip(run["successes"], run["steps"], strict=True) if s])
        curve = [100 * np.sum(steps <= L) / len(run["steps"]) for L in limits]
        ax.plot(limits, curve, color=colours[run["group"]], ls=styles[run["seed"] % len(styles)], lw=1.4,
                label=f"{run['group']} s{run['seed']}")
    ax.axvline(short, color="k", ls="--", lw=0.8)
    ax.text(short, 2, f"task limit {short} ", fontsize=7, ha="right")  # left of the line, clear of the legend
    ax.set_xlabel("rollout step limit (control steps)")
    ax.set_ylabel("success within the limit (%)")
    ax.set_ylim(0, 102)
    ax.set_xlim(0, long)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")  # cumulative curves rise late: that corner stays empty
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True, help="task the rollouts run in, e.g. franka_cube_stack")
    p.add_argument("--run", action="append", default=[], required=True, metavar="GROUP:SEED=CHECKPOINT")
    p.add_argument("--episode-length", type=int, required=True, help="the longer rollout limit (control steps)")
    p.add_argument("--n-episodes", type=int, default=50)
    p.add_argument("--eval-seed", type=int, default=100_000)
    p.add_argument("--eval-workers", type=int, default=1)
    p.add_argument("--task-kwargs", type=json.loads, default={"cameras": []}, metavar="JSON")
    p.add_argument("--out", required=True)
    p.add_argument("--plot", default=None, help="PNG path (default: --out/horizon.png)")
    p.add_argument("--title", default=None)
    args = p.parse_args(argv)
    runs_in = [parse_run(r) for r in args.run]

    from softmimicgen.sim.envs import make_task_env

    env = make_task_env(args.task, cameras=())
    short = int(env.max_episode_steps)
    env.close()
    if args.episode_length < short:
        p.error(f"--episode-length {args.episode_length} is below {args.task}'s own limit ({short} control steps)")
    spec = EvalSpec(task=args.task, n_episodes=args.n_episodes, eval_seed=args.eval_seed,
                    batch_size=args.eval_workers, distribution="target", cameras="none",
                    task_kwargs=dict(args.task_kwargs), episode_length=args.episode_length)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    limits = [short, args.episode_length]
    runs = []
    for group, seed, ckpt in runs_in:
        cache = out / f"{_slug(group, seed)}.json"
        key = {"checkpoint": str(ckpt), "spec": spec.__dict__}
        cached = json.loads(cache.read_text()) if cache.is_file() else None
        if cached is not None and cached.get("key") == key:
            res = cached["result"]
        else:
            t0 = time.process_time()
            print(f"[eval_horizon] {group} s{seed}: {args.n_episodes} rollouts at {args.episode_length} steps",
                  flush=True)
            res = evaluate_checkpoint(ckpt, spec)
            res["cpu_s"] = time.process_time() - t0
            write_json_atomic(cache, {"key": key, "result": res})  # a crash never leaves a half-written cache
        at = {str(L): rate(success_within(res, L)) for L in limits}
        reasons = [None if s else r for s, r in zip(res["successes"], res["failure_reasons"], strict=True)]
        runs.append({"group": group, "seed": seed, "checkpoint": str(ckpt), "at": at, "steps": res["steps"],
                     "successes": res["successes"], "reason_counts": reason_counts(reasons),
                     "cpu_s": float(res.get("cpu_s", 0.0))})
        print(f"[eval_horizon] {group} s{seed}: within {short}: {at[str(short)]['wins']}/{args.n_episodes}, "
              f"within {args.episode_length}: {at[str(args.episode_length)]['wins']}/{args.n_episodes}", flush=True)
    groups = summarize_runs(runs, limits)
    md = markdown(runs, groups, short, args.episode_length, args.task)
    (out / "horizon.md").write_text(md)
    summary = {"task": args.task, "limits": limits, "spec": spec.__dict__, "runs": runs, "groups": groups}
    (out / "horizon.json").write_text(json.dumps(summary, indent=1))
    picture = plot(runs, short, args.episode_length, Path(args.plot or out / "horizon.png"),
                   args.title or f"{args.task}: success vs rollout step limit ({args.n_episodes} D' seeds)")
    print(md)
    print(f"[eval_horizon] wrote {out / 'horizon.md'}, {picture}")
    return summary


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
