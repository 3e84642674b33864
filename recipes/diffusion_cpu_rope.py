"""Diffusion Policy (``diffusion_tiny``, cpu profile) on a Franka task in one command: the Table 1 Diffusion rows.

``--task`` (default ``franka_rope``) picks the task the rollouts run in (its own episode limit
``max_episode_steps`` and success check, as the BC-RNN-GMM rows) and the default data sets / output folder /
picture of that task (``DEFAULTS``); ``--source`` / ``--generated`` / ``--out`` / ``--plot`` replace them.

1. trains ``diffusion_tiny`` (U-Net 32/64, horizon 8, 2 observation steps, 4 action steps, DDPM with 50 training
   timesteps, batch 32, lr 1e-3 cosine) on the generated demos for every ``--seeds`` seed (``softmimicgen``'s
   in-memory fast path, one checkpoint at the last step) and on the single source demo (``--source-steps``),
2. compares the denoising chains of ``--compare`` (default DDPM 50 = the training chain, DDIM 10) on the first
   ``--compare-episodes`` D' seeds with the first training seed's generated-data checkpoint (success and CPU time
   per rollout),
3. evaluates every checkpoint with the preset's evaluation chain (``eval_policy`` in
   ``configs/policy/diffusion_tiny.yaml``) on D' seeds ``100000 + i``: ``--n-episodes`` for the generated-data
   runs, ``--source-episodes`` for the source-only runs (they fail, and failed rollouts run to the task's step
   limit: 240 control steps for the rope, 200 for the cube, Jenga and towel),
4. writes ``table1.md`` / ``table1.json`` / ``compare.json`` into ``--out`` (per seed: success with a 95% Wilson
   interval; max over seeds as the paper's caption, mean ± std) and the bar chart ``--plot``.

Every stage is cached in ``--out`` (a finished checkpoint is not retrained; each rollout's outcome is stored by
its D' seed and re-used: the built-in evaluation re-seeds every RNG with the episode's seed, so an episode's
result does not depend on which other episodes run with it). Usage::

    MENAGERIE_ROOT=... OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python recipes/diffusion_cpu_rope.py \\
        [--task franka_rope] [--source outputs/ropepol/final/rope_source] \\
        [--generated outputs/ropepol/final/rope_gen200] [--out outputs/polspeed/diffusion_rope] \\
        [--seeds 0 1 2] [--steps 12000] [--n-episodes 50] [--source-steps 2000] [--source-episodes 10] \\
        [--source-seeds 0] [--compare-episodes 20] [--plot docs/images/...png] \\
        [--set horizon=16 n_action_steps=8 drop_n_last_frames=7]

``--set KEY=VALUE``: policy config fields replacing the preset's (training, and so the saved checkpoint the
evaluation loads); give each setting its own ``--out``, the cache does not know the settings.

The rope's data sets come from ``recipes/table1_cpu_rope.py``: its defaults are the 2026-12-17 BC-RNN-GMM rope data (1
recorded source demo, 200 generated demos, the [0, pi) wrist-yaw demonstrator); the earlier Diffusion rows used
``outputs/pol/v2/rope_source`` / ``rope_gen100`` (100 demos, the older wrist-yaw wrap). The cube's and Jenga's
are the BC-RNN-GMM Table 1 rows' (``recipes/table1_cpu_tasks.py``: 500 / 100 generated demos), and so are the towel's
(``recipes/table1_cpu_tasks.py --task franka_towel --out outputs/lead/towel``: 100 generated demos, 132 steps each,
the 2x128 / 20k row's data).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from softmimicgen.training import (  # noqa: E402
    EvalRecord,
    evaluate_checkpoint,
    make_specs,
    markdown_table_ci,
    plot_seed_bars,
    summarize,
    train,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_eval import parse_overrides as parse_sets  # noqa: E402  (--set KEY=JSON, the recipes' one parser)

# task -> (source, generated, out, plot): the data sets of that task's BC-RNN-GMM Table 1 rows
DEFAULTS: dict[str, tuple[str | None, str | None, str, str]] = {
    "franka_rope": ("outputs/ropepol/final/rope_source", "outputs/ropepol/final/rope_gen200",
                    "outputs/polspeed/diffusion_rope", "docs/images/table1_rope_diffusion.png"),
    "franka_cube_stack": ("outputs/franka/franka_cube_stack/source", "outputs/franka/franka_cube_stack/gen500",
                          "outputs/diffusion/franka_cube_stack", "docs/images/table1_franka_cube_stack_diffusion.png"),
    "franka_jenga": ("outputs/table1/franka_jenga/source", "outputs/table1/franka_jenga/gen100",
                     "outputs/diffusion/franka_jenga", "docs/images/table1_franka_jenga_diffusion.png"),
    "franka_towel": ("outputs/lead/towel/franka_towel/source", "outputs/lead/towel/franka_towel/gen100",
                     "outputs/diffusion/franka_towel", "docs/images/table1_franka_towel_diffusion.png"),
}


def chain(spec: str) -> dict[str, Any]:
    """``"DDIM:10"`` -> the policy overrides of that denoising chain."""
    kind, _, steps = spec.partition(":")
    if kind not in ("DDPM", "DDIM") or not steps.isdigit():
        raise SystemExit(f"a chain is DDPM:<steps> or DDIM:<steps>, got {spec!r}")
    return {"noise_scheduler_type": kind, "num_inference_steps": int(steps)}


def chain_tag(overrides: dict[str, Any]) -> str:
    return f"{overrides.get('noise_scheduler_type', 'DDPM')}{overrides.get('num_inference_steps', 'x')}"


def checkpoint(run_dir: Path, steps: int) -> Path:
    return run_dir / "checkpoints" / f"{steps:06d}" / "pretrained_model"


def ensure_trained(train_spec: Any, seed: int, run_dir: Path) -> Path:
    """Train one seed unless its final checkpoint exists; returns that checkpoint."""
    ckpt = checkpoint(run_dir, train_spec.steps)
    if not (ckpt / "model.safetensors").exists():
        t0 = time.perf_counter()
        train(train_spec, seed, run_dir)
        print(f"trained {run_dir} in {time.perf_counter() - t0:.0f} s", flush=True)
    return ckpt


def rollouts(ckpt: Path, eval_spec: Any, overrides: dict[str, Any], seeds: list[int], cache: Path) -> dict[str, Any]:
    """Outcomes of the D' ``seeds`` for ``ckpt`` under the chain ``overrides``: the cached ones from ``cache``
    (a JSON {seed: episode}), the missing ones evaluated in contiguous seed ranges and added to it. Returns
    evaluate_checkpoint's dict for ``seeds`` plus ``cpu_s`` / ``wall_s`` spent in this call."""
    from dataclasses import replace

    from softmimicgen.training import reason_counts

    done: dict[str, dict[str, Any]] = json.loads(cache.read_text()) if cache.exists() else {}
    missing = [s for s in seeds if str(s) not in done]
    c0, w0 = time.process_time(), time.perf_counter()
    while missing:
        first, n = missing[0], 1
        while n < min(len(missing), 10) and missing[n] == first + n:  # chunks of 10: the cache grows as it goes
            n += 1
        spec = replace(eval_spec, eval_seed=first, n_episodes=n, policy_overrides=dict(overrides))
        res = evaluate_checkpoint(ckpt, spec)
        for i, s in enumerate(res["seeds"]):
            done[str(s)] = {"success": bool(res["successes"][i]), "steps": res.get("steps", [None] * n)[i],
                            "failure_reason": res.get("failure_reasons", [None] * n)[i]}
        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_text(json.dumps(done, indent=1))
        missing = missing[n:]
    eps = [done[str(s)] for s in seeds]
    successes = [e["success"] for e in eps]
    reasons = [e["failure_reason"] for e in eps]
    return {"success_rate": sum(successes) / len(successes), "successes": successes, "seeds": list(seeds),
            "steps": [e["steps"] for e in eps], "failure_reasons": reasons, "reason_counts": reason_counts(reasons),
            "cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - w0}


def run_cell(name: str, root: str, steps: int, n_episodes: int, seeds: list[int], out: Path,
             args: argparse.Namespace) -> dict[str, Any]:
    """Train + evaluate one Table 1 cell; returns run_seeds-style results (records, episodes, summary)."""
    train_spec, eval_spec = make_specs(root, args.task, "diffusion", "cpu", steps=steps, eval_freq=steps,
                                       n_episodes=n_episodes, task_kwargs={"cameras": []},
                                       eval_batch_size=args.eval_workers, policy_overrides=parse_sets(args.set))
    overrides = dict(eval_spec.policy_overrides)
    records, episodes = [], []
    ckpts = {seed: ensure_trained(train_spec, seed, out / f"seed{seed}") for seed in seeds}  # all seeds, then eval
    for seed, ckpt in ckpts.items():
        d_seeds = [args.eval_seed + i for i in range(n_episodes)]
        cache = out / f"seed{seed}" / f"rollouts_{steps}_{chain_tag(overrides)}.json"
        res = rollouts(ckpt, eval_spec, overrides, d_seeds, cache)
        print(f"{name} seed {seed}: {sum(res['successes'])}/{n_episodes} ({chain_tag(overrides)}, "
              f"{res['cpu_s']:.0f} CPU s)", flush=True)
        records.append(EvalRecord(seed, steps, res["success_rate"]))
        episodes.append({"seed": seed, "step": steps, **res})
    return {"name": name, "records": [r.__dict__ for r in records], "episodes": episodes,
            "summary": summarize(records), "eval_chain": overrides, "steps": steps, "n_episodes": n_episodes}


def compare_chains(args: argparse.Namespace, gen_out: Path) -> dict[str, Any]:
    """Success and CPU time per rollout of each ``--compare`` chain on the first seed's generated checkpoint."""
    train_spec, eval_spec = make_specs(args.generated, args.task, "diffusion", "cpu", steps=args.steps,
                                       eval_freq=args.steps, task_kwargs={"cameras": []},
                                       policy_overrides=parse_sets(args.set))
    seed = args.seeds[0]
    ckpt = ensure_trained(train_spec, seed, gen_out / f"seed{seed}")
    d_seeds = [args.eval_seed + i for i in range(args.compare_episodes)]
    out = {}
    for spec in args.compare:
        ov = chain(spec)
        cache = gen_out / f"seed{seed}" / f"rollouts_{args.steps}_{chain_tag(ov)}.json"
        timing = gen_out / f"seed{seed}" / f"timing_{args.steps}_{chain_tag(ov)}.json"
        res = rollouts(ckpt, eval_spec, ov, d_seeds, cache)
        if res["cpu_s"] > 1 and not timing.exists():  # CPU time of the rollouts that ran here, first time only
            timing.write_text(json.dumps({"cpu_s": res["cpu_s"], "wall_s": res["wall_s"], "episodes": len(d_seeds),
                                          "load": os.getloadavg()}))
        t = json.loads(timing.read_text()) if timing.exists() else {}
        out[spec] = {"wins": sum(res["successes"]), "trials": len(d_seeds), "successes": res["successes"],
                     "cpu_s_per_rollout": t.get("cpu_s", float("nan")) / max(1, t.get("episodes", 1)),
                     "mean_steps": sum(res["steps"]) / len(res["steps"]) if all(res["steps"]) else None}
        print(f"chain {spec}: {out[spec]['wins']}/{len(d_seeds)}, {out[spec]['cpu_s_per_rollout']:.1f} CPU s / "
              "rollout", flush=True)
    return {"seed": seed, "checkpoint": str(ckpt), "d_seeds": [d_seeds[0], d_seeds[-1]], "chains": out}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, with ``--source`` / ``--generated`` / ``--out`` / ``--plot`` filled from ``DEFAULTS``."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", choices=sorted(DEFAULTS), default="franka_rope",
                   help="the task the rollouts run in; picks the defaults of --source/--generated/--out/--plot")
    p.add_argument("--source", default=None, help="source-demo LeRobotDataset (default: the task's, DEFAULTS)")
    p.add_argument("--generated", default=None, help="generated-demo LeRobotDataset (default: the task's)")
    p.add_argument("--out", default=None, help="results and cache folder (default: the task's)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--source-seeds", type=int, nargs="+", default=None,
                   help="training seeds of the source-only row (default: --seeds)")
    p.add_argument("--steps", type=int, default=12_000)
    p.add_argument("--n-episodes", type=int, default=50)
    p.add_argument("--source-steps", type=int, default=2000)
    p.add_argument("--source-episodes", type=int, default=10)
    p.add_argument("--eval-seed", type=int, default=100_000)
    p.add_argument("--eval-workers", type=int, default=1)
    p.add_argument("--compare", nargs="*", default=["DDPM:50", "DDIM:10"], help="chains to compare (KIND:STEPS)")
    p.add_argument("--compare-episodes", type=int, default=20, help="0: skip the chain comparison")
    p.add_argument("--only", choices=["train", "compare"], default=None,
                   help="stop after training the generated-data seeds / after the chain comparison")
    p.add_argument("--skip-source", action="store_true")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="policy fields replacing the preset's, e.g. horizon=16 n_action_steps=8 drop_n_last_frames=7")
    p.add_argument("--plot", default=None, help="bar chart path (default: the task's)")
    args = p.parse_args(argv)
    for name, default in zip(("source", "generated", "out", "plot"), DEFAULTS[args.task], strict=True):
        if getattr(args, name) is None:
            setattr(args, name, default)
    for name in ("generated", *(() if args.skip_source else ("source",))):
        if getattr(args, name) is None:
            raise SystemExit(f"--{name} is needed for {args.task} (no default data set)")
    return args


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    rope = args.task == "franka_rope"
    maker = ("recipes/table1_cpu_rope.py" if rope else  # table1_cpu_tasks writes <out>/<task>/source and gen<demos>
             f"recipes/table1_cpu_tasks.py --task {args.task} --out {Path(args.generated).parent.parent}")
    for root in (args.generated, *(() if args.skip_source else (args.source,))):
        if not Path(root, "meta", "info.json").exists():
            raise SystemExit(f"no LeRobotDataset at {root}: run {maker} first")
    out = Path(args.out)
    gen_out = out / "generated"
    if args.only == "train":
        train_spec, _ = make_specs(args.generated, args.task, "diffusion", "cpu", steps=args.steps,
                                   eval_freq=args.steps, policy_overrides=parse_sets(args.set))
        for seed in args.seeds:
            ensure_trained(train_spec, seed, gen_out / f"seed{seed}")
        return {}
    comparison = compare_chains(args, gen_out) if args.compare_episodes and args.compare else {}
    if comparison:
        out.mkdir(parents=True, exist_ok=True)
        (out / "compare.json").write_text(json.dumps(comparison, indent=2))
    if args.only == "compare":
        return comparison
    task = args.task
    results = {f"{task} / generated ({Path(args.generated).name}) / diffusion":
               run_cell("generated", args.generated, args.steps, args.n_episodes, args.seeds, gen_out, args)}
    if not args.skip_source:
        results[f"{task} / source (1 demo) / diffusion"] = run_cell(
            "source", args.source, args.source_steps, args.source_episodes, args.source_seeds or args.seeds,
            out / "source", args)
    title = f"Table 1 ({task}, cpu profile, diffusion_tiny, seeds {args.seeds})"
    md = markdown_table_ci(results, title=title)
    (out / "table1.md").write_text(md)
    (out / "table1.json").write_text(json.dumps({"results": results, "compare": comparison,
                                                 "argv": sys.argv[1:] if argv is None else argv}, indent=2))
    Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
    plot_seed_bars(results, args.plot, title=title)
    print(md)
    return results


if __name__ == "__main__":
    main()
