"""Table 2: policy success vs number of generated demos (subsets: the first N episodes of one generated dataset).

Example::

    HF_HUB_OFFLINE=1 .venv/bin/python recipes/table2.py --task franka_rope \
        --generated outputs/franka_rope_generated --subsets 50 250 500 750 --policy bc_rnn_gmm \
        --profile cpu --output outputs/table2/franka_rope

Subsets larger than the dataset are skipped with a message; a subset equal to the whole dataset trains on it
directly. Writes ``table2.json`` (every run's results), ``table2.md`` (each seed's best checkpoint with a 95% Wilson
interval, max over seeds, mean ± std), one ``success_vs_step.png`` per subset and ``--plot`` (default
``<output>/table2.png``: success vs number of demos).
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
    best_checkpoint_counts,
    dataset_info,
    make_specs,
    markdown_reasons,
    markdown_table_ci,
    run_seeds,
    subset_dataset,
)


def plot_vs_demos(results: dict[int, dict], path: Path, title: str) -> Path:
    """Success vs number of demos: every seed's best checkpoint (dots), mean ± std (line) and max (dashes)."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns = sorted(results)
    per = {n: [100 * v["success"] for v in best_checkpoint_counts(results[n]).values()] for n in ns}
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for n in ns:
        ax.scatter([n] * len(per[n]), per[n], color="k", s=10, zorder=3)
    ax.errorbar(ns, [np.mean(per[n]) for n in ns], yerr=[np.std(per[n]) for n in ns], marker="o", capsize=4,
                label="mean ± std over seeds")
    ax.plot(ns, [max(per[n]) for n in ns], "--", color="C3", label="max over seeds (paper)")
    ax.set_xscale("log")
    ax.set_xticks(ns, [str(n) for n in ns])
    ax.minorticks_off()  # no stray log-scale minor labels (e.g. "6x10^1") between the subsets
    ax.set_xlabel("generated demos")
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 102)
    ax.set_title(title, fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", required=True)
    p.add_argument("--generated", required=True, help="generated LeRobotDataset root")
    p.add_argument("--subsets", type=int, nargs="+", default=[50, 250, 500, 750])
    p.add_argument("--policy", choices=["bc_rnn_gmm", "diffusion"], default="bc_rnn_gmm")
    p.add_argument("--output", required=True)
    p.add_argument("--plot", default=None, help="success-vs-demos PNG (default <output>/table2.png)")
    p.add_argument("--include", nargs="*", default=[], metavar="N=DIR",
                   help="cells already run with the same protocol (e.g. the Table 1 generated-data run on all N "
                   "demos): DIR/results.json from recipes/train_eval.py or table1.py")
    add_common_args(p)
    args = p.parse_args(argv)
    out = Path(args.output)
    total = dataset_info(args.generated)["total_episodes"]
    results: dict[int, dict] = {}
    for item in args.include:
        n, _, path = item.partition("=")
        results[int(n)] = json.loads((Path(path) / "results.json").read_text())
    for n in args.subsets:
        if n in results:
            continue
        if n > total:
            print(f"skip subset {n}: {args.generated} has only {total} episodes")
            continue
        root = Path(args.generated) if n == total else out / "data" / f"{Path(args.generated).name}_first{n}"
        if not args.dry_run and n < total:
            subset_dataset(args.generated, n, root)
        train_spec, eval_spec = make_specs(root if not args.dry_run else args.generated, args.task, args.policy,
                                           args.profile, **spec_kwargs(args))
        name = f"{args.task} / {n} demos / {args.policy}"
        if args.dry_run:
            print(name, train_spec.steps, "steps")
            continue
        results[n] = run_seeds(name, train_spec, eval_spec, out / f"n{n}", seeds=args.seeds)
    summaries = {f"{args.task} / {n} demos / {args.policy}": r["summary"] for n, r in results.items()}
    if not args.dry_run:
        (out / "table2.json").write_text(json.dumps({"results": {str(n): r for n, r in results.items()},
                                                     "profile": args.profile}, indent=2))
        title = f"Table 2 ({args.task}, {args.policy}, profile {args.profile}, seeds {args.seeds})"
        ordered = {results[n]["name"]: results[n] for n in sorted(results)}
        md = markdown_table_ci(ordered, title=title) + "\n" + markdown_reasons(ordered)
        (out / "table2.md").write_text(md)
        if results:
            plot_vs_demos(results, Path(args.plot or out / "table2.png"), title)
        print(md)
    return summaries


if __name__ == "__main__":
    main()
