"""Table 1 / Table 2 data and runs for franka_rope on CPU in one command (the numbers in the policies section of
``docs/benchmarks.md``).

1. ``softmimicgen record-source --task=franka_rope --num_demos=1 --seed=0 --cameras=false`` (the source demo),
2. ``softmimicgen generate --task=franka_rope --num_demos=N --workers=1 --cameras=false --seed=0`` (N generated
   demos; the first n of them are the Table 2 subsets, the same demos whatever N),
3. ``recipes/table1.py``: BC-RNN-GMM (the tiny preset with an LSTM of 2 x ``--hidden``, default 128; batch 32)
   with a cosine learning-rate schedule, ``--steps`` (default 20,000) on the source demo vs on the generated demos,
   3 seeds, every checkpoint on D' seeds 100000 + i (episodes of the task's 240 steps unless
   ``--episode-length``); every rollout's failure reason lands in ``table1.md``.

Steps 1-2 are skipped when their outputs exist. Usage (the defaults are the measured setting)::

    MENAGERIE_ROOT=... OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python recipes/table1_cpu_rope.py \
        [--out outputs/pol] [--demos 200] [--steps 20000] [--eval-freq 20000] [--hidden 128] [--n-episodes 50] \
        [--source-episodes 20] [--source-steps 2000] [--seeds 0 1 2] [--schedule cosine] [--set KEY=JSON ...] \
        [--table2 50 100 500] [--table2-demos 500] [--table2-episodes N] [--resume]

``--table2 50 100`` also runs Table 2 (``recipes/table2.py``) on the first 50 / 100 demos with the same settings
(the ``--demos``-demo cell is the Table 1 run). ``--table2-demos M`` takes the subsets from ``rope_gen{M}`` (generated
with the same flags when missing, ``--max_attempts=3M``) instead of ``rope_gen{--demos}``: attempt ``a`` of a run has
scene seed ``attempt_seed(0, a)`` whatever ``--num_demos``, so the first ``--demos`` episodes of ``rope_gen{M}`` are the
Table 1 demos and the Table 1 run stays the ``--demos`` cell. ``--resume`` reuses every Table 2 cell whose
``table2_rope/n{N}/results.json`` exists (a rerun after an interruption trains only what is missing).

Table 2 as measured (50 / 100 / 200 / 500 demos, 3 seeds)::

    ... recipes/table1_cpu_rope.py --out outputs/table2 --skip-table1 --table2 50 100 500 --table2-demos 500 --resume
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import table1  # noqa: E402
import table2  # noqa: E402


def cli(*args: str) -> None:
    exe = Path(sys.executable).parent / "softmimicgen"
    subprocess.run([str(exe), *args], check=True)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="outputs/pol")
    p.add_argument("--demos", type=int, default=200)
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--eval-freq", type=int, default=20_000)
    p.add_argument("--n-episodes", type=int, default=50)
    p.add_argument("--source-episodes", type=int, default=20)
    p.add_argument("--source-steps", type=int, default=2000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--schedule", choices=["constant", "cosine"], default="cosine")
    p.add_argument("--hidden", type=int, default=128, help="LSTM width (rnn_hidden_dim; the tiny preset: 64)")
    p.add_argument("--set", dest="policy_set", action="append", default=[], metavar="KEY=JSON",
                   help="extra policy override for every run (repeatable), e.g. --set rnn_hidden_dim=128")
    p.add_argument("--episode-length", type=int, default=0,
                   help="evaluation step limit (0 = the task's max_episode_steps, 240)")
    p.add_argument("--table2", type=int, nargs="*", default=[], help="Table 2 subsets besides --demos")
    p.add_argument("--table2-episodes", type=int, default=None,
                   help="rollouts per checkpoint for the Table 2 subsets (default: --n-episodes)")
    p.add_argument("--table2-demos", type=int, default=None,
                   help="generated demos the Table 2 subsets come from (default: --demos)")
    p.add_argument("--resume", action="store_true", help="reuse Table 2 cells whose results.json exists")
    p.add_argument("--skip-table1", action="store_true")
    args = p.parse_args(argv)
    if args.demos < 1 or (args.table2_demos is not None and args.table2_demos < args.demos):
        p.error(f"--table2-demos must be at least --demos ({args.demos}), got {args.table2_demos}")
    if any(n < 1 or n > (args.table2_demos or args.demos) for n in args.table2):
        p.error(f"--table2 subsets must lie in [1, {args.table2_demos or args.demos}], got {args.table2}")
    out = Path(args.out)
    source, generated = out / "rope_source", out / f"rope_gen{args.demos}"
    if not source.exists():
        cli("record-source", "--task=franka_rope", f"--output={source}", "--num_demos=1", "--seed=0",
            "--cameras=false")

    def generate(root: Path, n: int) -> None:
        if not root.exists():
            cli("generate", "--task=franka_rope", f"--source={source}", f"--output={root}", f"--num_demos={n}",
                f"--max_attempts={3 * n}", "--workers=1", "--cameras=false", "--seed=0")

    if not args.skip_table1 or not args.table2_demos:
        generate(generated, args.demos)
    common = ["--profile", "cpu", "--steps", str(args.steps), "--eval-freq",
              str(args.eval_freq), "--n-episodes", str(args.n_episodes), "--task-kwargs", json.dumps({"cameras": []}),
              "--seeds", *map(str, args.seeds), "--set", f"optimizer_lr_schedule={args.schedule}",
              "--episode-length", str(args.episode_length), "--set", f"rnn_hidden_dim={args.hidden}"]
    for item in args.policy_set:
        common += ["--set", item]
    if not args.skip_table1:
        table1.main(["--task", "franka_rope", "--source", str(source), "--generated", str(generated),
                     "--policies", "bc_rnn_gmm", "--source-episodes", str(args.source_episodes),
                     "--source-steps", str(args.source_steps),
                     "--output", str(out / "table1_rope"), "--plot", "docs/images/table1_rope.png", *common])
    if args.table2:
        t2_data = generated
        if args.table2_demos:
            t2_data = out / f"rope_gen{args.table2_demos}"
            generate(t2_data, args.table2_demos)
        t1 = out / "table1_rope" / "generated" / "bc_rnn_gmm"
        include = [f"{args.demos}={t1}"] if (t1 / "results.json").exists() else []
        if args.resume:
            include += [f"{n}={out / 'table2_rope' / f'n{n}'}" for n in args.table2
                        if n != args.demos and (out / "table2_rope" / f"n{n}" / "results.json").exists()]
        table2.main(["--task", "franka_rope", "--generated", str(t2_data), "--subsets", *map(str, args.table2),
                     "--policy", "bc_rnn_gmm", "--output", str(out / "table2_rope"), "--plot",
                     "docs/images/table2_rope.png", "--include", *include, *common,
                     *(["--n-episodes", str(args.table2_episodes)] if args.table2_episodes else [])])


if __name__ == "__main__":
    main()
