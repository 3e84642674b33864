"""Table 1: success of BC-RNN-GMM and Diffusion Policy trained on the source demos vs on the generated dataset.

Example::

    HF_HUB_OFFLINE=1 .venv/bin/python recipes/table1.py --task franka_rope \
        --source outputs/franka_rope_source --generated outputs/franka_rope_generated \
        --profile cpu --output outputs/table1/franka_rope

Every (data, policy) cell is ``recipes/train_eval.py``'s protocol (seeds, all checkpoints on D'). Writes
``table1.json`` and ``table1.md`` (max over seeds as in the paper, and mean ± std) in ``--output``.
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

from softmimicgen.training import make_specs, markdown_table, run_seeds, train_command  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", required=True)
    p.add_argument("--source", required=True, help="source-demo LeRobotDataset root")
    p.add_argument("--generated", default=None, help="generated LeRobotDataset root (omit: source-only)")
    p.add_argument("--policies", nargs="+", default=["bc_rnn_gmm", "diffusion"])
    p.add_argument("--output", required=True)
    add_common_args(p)
    args = p.parse_args(argv)
    data = {"source": args.source, **({"generated": args.generated} if args.generated else {})}
    out = Path(args.output)
    summaries, results = {}, {}
    for data_name, root in data.items():
        for policy in args.policies:
            name = f"{args.task} / {data_name} / {policy}"
            train_spec, eval_spec = make_specs(root, args.task, policy, args.profile, **spec_kwargs(args))
            if args.dry_run:
                print(" ".join(train_command(train_spec, args.seeds[0], out / data_name / policy / "seed0")))
                continue
            res = run_seeds(name, train_spec, eval_spec, out / data_name / policy, seeds=args.seeds)
            summaries[name], results[name] = res["summary"], res
    if not args.dry_run:
        out.mkdir(parents=True, exist_ok=True)
        (out / "table1.json").write_text(json.dumps({"summaries": summaries, "profile": args.profile}, indent=2))
        md = markdown_table(summaries, title=f"Table 1 ({args.task}, profile {args.profile}, seeds {args.seeds})")
        (out / "table1.md").write_text(md)
        print(md)
    return summaries


if __name__ == "__main__":
    main()
