"""The paper's rope comparison (Sec. V): MimicGen's rigid transform vs SoftMimicGen's non-rigid warp.

One source demo (straight rope -> U) in D; 50 attempts each for ``mimicgen`` and ``soft`` in D' where one half of the
rope stays as in the source scene and the other (grasped) half is bent into a random arc (``variant="paper"``).
The paper reports MimicGen 4/50 vs SoftMimicGen 49/50. Prints a Markdown table and writes ``results.json``.

    python recipes/rope_comparison.py --output=outputs/rope_comparison [--attempts=50] [--workers=2]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from softmimicgen.generator import GenerationConfig  # noqa: E402
from softmimicgen.recording import record_source  # noqa: E402
from softmimicgen.run import GenerationError, RunConfig, generate  # noqa: E402

PAPER = {"mimicgen": "4/50", "soft": "49/50"}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--output", default="outputs/rope_comparison")
    p.add_argument("--attempts", type=int, default=50)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--variant", default="paper")
    p.add_argument("--modes", default="mimicgen,soft")
    args = p.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    source = out / "source"
    if not source.exists():
        record_source("franka_rope", source, num_demos=1, seed=args.seed, cameras=False)
    rows = {}
    for mode in args.modes.split(","):
        gen_out = out / mode
        if gen_out.exists():
            shutil.rmtree(gen_out)
        cfg = GenerationConfig(task="franka_rope", mode=mode, seed=args.seed, cameras=False,
                               task_kwargs={"variant": args.variant})
        run = RunConfig(str(source), str(gen_out), cfg, num_demos=args.attempts, max_attempts=args.attempts,
                        workers=args.workers, overwrite=True)
        try:
            stats = generate(run)
        except GenerationError:
            stats = json.loads((gen_out.with_name(gen_out.name + ".work") / "stats.json").read_text())
        rows[mode] = {k: stats[k] for k in ("num_attempts", "num_success", "success_rate", "failures_by_reason",
                                            "task_failure_details", "attempts_per_minute")}
    (out / "results.json").write_text(json.dumps(rows, indent=2))
    print(f"\nRope comparison (variant={args.variant}, 1 source demo, seed {args.seed})\n")
    print("| mode | success | rate | paper | failures |")
    print("|---|---|---|---|---|")
    for mode, r in rows.items():
        fails = ", ".join(f"{k} {v}" for k, v in r["failures_by_reason"].items()) or "-"
        print(f"| {mode} | {r['num_success']}/{r['num_attempts']} | {100 * r['success_rate']:.0f}% |"
              f" {PAPER.get(mode, '-')} | {fails} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
