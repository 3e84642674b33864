"""Table 1: success of BC-RNN-GMM and Diffusion Policy trained on the source demos vs on the generated dataset.

Example::

    HF_HUB_OFFLINE=1 .venv/bin/python recipes/table1.py --task franka_rope \
        --source outputs/franka_rope_source --generated outputs/franka_rope_generated \
        --profile cpu --output outputs/table1/franka_rope

Every (data, policy) cell is ``recipes/train_eval.py``'s protocol (seeds, all checkpoints on the same D' seeds).
Writes ``table1.json`` (every run's results: every (seed, step, rollout)) and ``table1.md`` (each seed's best
checkpoint with a 95% Wilson interval, the max over seeds as in the paper's caption, mean ± std) in ``--output``,
and a bar chart to ``--plot`` (default ``<output>/table1.png``). ``--source-episodes`` evaluates the source-only
runs on fewer rollouts (they fail, and failed franka rollouts run to the step limit: the expensive ones), and
``--source-steps`` trains them for fewer steps (one demo: thousands of passes over it either way).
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

from softmimicgen.training import (  # noqa: E402
    make_specs,
    markdown_reasons,
    markdown_table_ci,
    plot_seed_bars,
    run_seeds,
    train_command,
)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", required=True)
    p.add_argument("--source", required=True, help="source-demo LeRobotDataset root")
    p.add_argument("--generated", default=None, help="generated LeRobotDataset root (omit: source-only)")
    p.add_argument("--policies", nargs="+", default=["bc_rnn_gmm", "diffusion"])
    p.add_argument("--source-episodes", type=int, default=None,
                   help="rollouts per checkpoint for the source-only runs (default: --n-episodes)")
    p.add_argument("--source-steps", type=int, default=None,
                   help="optimizer steps for the source-only runs (default: --steps); also their only checkpoint")
    p.add_argument("--output", required=True)
    p.add_argument("--plot", default=None, help="bar chart PNG (default <output>/table1.png)")
    add_common_args(p)
    args = p.parse_args(argv)
    data = {"source": args.source, **({"generated": args.generated} if args.generated else {})}
    out = Path(args.output)
    results = {}
    for data_name, root in data.items():
        for policy in args.policies:
            name = f"{args.task} / {data_name} / {policy}"
            kwargs = spec_kwargs(args)
            if data_name == "source" and args.source_episodes:
                kwargs["n_episodes"] = args.source_episodes
            if data_name == "source" and args.source_steps:
                kwargs["steps"] = kwargs["eval_freq"] = args.source_steps
            train_spec, eval_spec = make_specs(root, args.task, policy, args.profile, **kwargs)
            if args.dry_run:
                print(" ".join(train_command(train_spec, args.seeds[0], out / data_name / policy / "seed0")))
                continue
            results[name] = run_seeds(name, train_spec, eval_spec, out / data_name / policy, seeds=args.seeds)
    if args.dry_run:
        return {}
    out.mkdir(parents=True, exist_ok=True)
    (out / "table1.json").write_text(json.dumps({"results": results, "profile": args.profile,
                                                 "argv": sys.argv[1:] if argv is None else argv}, indent=2))
    title = f"Table 1 ({args.task}, profile {args.profile}, seeds {args.seeds})"
    md = markdown_table_ci(results, title=title) + "\n" + markdown_reasons(results)
    (out / "table1.md").write_text(md)
    plot_seed_bars(results, args.plot or out / "table1.png", title=title)
    print(md)
    return {name: res["summary"] for name, res in results.items()}


if __name__ == "__main__":
    main()
