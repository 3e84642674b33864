"""Table 2: policy success vs number of generated demos (subsets of the first 50 / 250 / 500 / 750 episodes).

Example::

    HF_HUB_OFFLINE=1 .venv/bin/python recipes/table2.py --task franka_rope \
        --generated outputs/franka_rope_generated --subsets 50 250 500 750 --policy bc_rnn_gmm \
        --profile cpu --output outputs/table2/franka_rope

Subsets larger than the dataset are skipped with a message. Writes ``table2.json`` / ``table2.md`` and one
``success_vs_step.png`` per subset.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_eval import add_common_args, spec_kwargs  # noqa: E402

from softmimicgen.training import dataset_info, make_specs, markdown_table, run_seeds, subset_dataset  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", required=True)
    p.add_argument("--generated", required=True, help="generated LeRobotDataset root")
    p.add_argument("--subsets", type=int, nargs="+", default=[50, 250, 500, 750])
    p.add_argument("--policy", choices=["bc_rnn_gmm", "diffusion"], default="bc_rnn_gmm")
    p.add_argument("--output", required=True)
    add_common_args(p)
    args = p.parse_args(argv)
    out = Path(args.output)
    total = dataset_info(args.generated)["total_episodes"]
    summaries = {}
    for n in args.subsets:
        if n > total:
            print(f"skip subset {n}: {args.generated} has only {total} episodes")
            continue
        root = out / "data" / f"{Path(args.generated).name}_first{n}"
        if not args.dry_run:
            subset_dataset(args.generated, n, root)
        train_spec, eval_spec = make_specs(root if not args.dry_run else args.generated, args.task, args.policy,
                                           args.profile, **spec_kwargs(args))
        name = f"{args.task} / {n} demos / {args.policy}"
        if args.dry_run:
            print(name, train_spec.steps, "steps")
            continue
        summaries[name] = run_seeds(name, train_spec, eval_spec, out / f"n{n}", seeds=args.seeds)["summary"]
    if not args.dry_run:
        (out / "table2.json").write_text(json.dumps({"summaries": summaries, "profile": args.profile}, indent=2))
        md = markdown_table(summaries, title=f"Table 2 ({args.task}, profile {args.profile}, seeds {args.seeds})")
        (out / "table2.md").write_text(md)
        print(md)
    return summaries


if __name__ == "__main__":
    main()
