"""Train a policy on a dataset for several seeds and evaluate every checkpoint on D' (the paper's protocol).

Example (CPU, low-dim, small nets)::

    HF_HUB_OFFLINE=1 .venv/bin/python recipes/train_eval.py --dataset outputs/franka_rope_generated \
        --task franka_rope --policy bc_rnn_gmm --profile cpu --seeds 0 1 2 --output outputs/train_eval/rope_bc

Writes ``results.json`` (every (seed, step, success) and per-rollout successes), ``results.md`` (max over seeds =
paper, mean ± std = robomimic) and ``success_vs_step.png`` into ``--output``. ``--dry-run`` prints the
lerobot-train / lerobot-eval commands instead of running them.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from softmimicgen.training import PROFILES, eval_cli_command, make_specs, run_seeds, train_command  # noqa: E402


def add_common_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", choices=sorted(PROFILES), default="cpu")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=None, help="optimizer steps (default: the preset's)")
    p.add_argument("--eval-freq", type=int, default=None, help="checkpoint + evaluate every N steps")
    p.add_argument("--n-episodes", type=int, default=None, help="rollouts per checkpoint")
    p.add_argument("--eval-seed", type=int, default=100_000, help="rollout i uses seed eval_seed + i")
    p.add_argument("--batch-size", type=int, default=None)
    p.add_argument("--device", default=None)
    p.add_argument("--task-kwargs", type=json.loads, default=None,
                   help='JSON task constructor kwargs for evaluation, e.g. \'{"cameras": []}\'')
    p.add_argument("--engine", choices=["fast", "lerobot"], default=None,
                   help="fast: in-memory data path (softmimicgen.fast_train, default for the low-dim profiles); "
                   "lerobot: lerobot-train")
    p.add_argument("--eval-workers", type=int, default=1,
                   help="parallel rollout processes per evaluation (the result does not depend on it)")
    p.add_argument("--set", dest="policy_set", action="append", default=[], metavar="KEY=JSON",
                   help="policy config override for training, e.g. --set optimizer_lr_schedule='\"cosine\"' "
                   "(repeatable; values are JSON, bare words are strings)")
    p.add_argument("--episode-length", type=int, default=0,
                   help="rollout step limit at evaluation (control steps; 0 = the task's max_episode_steps)")
    p.add_argument("--dry-run", action="store_true")


def parse_overrides(items: list[str]) -> dict:
    """``["a=1", "b=cosine"]`` -> ``{"a": 1, "b": "cosine"}`` (JSON values; anything else is a string)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set wants KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def spec_kwargs(args: argparse.Namespace) -> dict:
    return {"steps": args.steps, "eval_freq": args.eval_freq, "n_episodes": args.n_episodes,
            "eval_seed": args.eval_seed, "batch_size": args.batch_size, "device": args.device,
            "task_kwargs": args.task_kwargs, "engine": args.engine, "eval_batch_size": args.eval_workers,
            "policy_overrides": parse_overrides(args.policy_set), "episode_length": args.episode_length}


def main(argv: list[str] | None = None) -> dict | None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", required=True, help="LeRobotDataset root")
    p.add_argument("--task", required=True, help="task for evaluation, e.g. franka_rope")
    p.add_argument("--policy", choices=["bc_rnn_gmm", "diffusion"], default="bc_rnn_gmm")
    p.add_argument("--output", required=True)
    p.add_argument("--name", default=None)
    add_common_args(p)
    args = p.parse_args(argv)
    train_spec, eval_spec = make_specs(args.dataset, args.task, args.policy, args.profile, **spec_kwargs(args))
    if args.dry_run:
        for seed in args.seeds:
            print(shlex.join(train_command(train_spec, seed, Path(args.output) / f"seed{seed}")))
        ckpt = Path(args.output) / f"seed{args.seeds[0]}" / "checkpoints" / "<step>" / "pretrained_model"
        print(shlex.join(eval_cli_command(ckpt, eval_spec, Path(args.output) / "eval")))
        return None
    name = args.name or f"{args.task}/{Path(args.dataset).name}/{args.policy}"
    return run_seeds(name, train_spec, eval_spec, args.output, seeds=args.seeds)


if __name__ == "__main__":
    sys.exit(0 if main() is not None or "--dry-run" in sys.argv else 1)
