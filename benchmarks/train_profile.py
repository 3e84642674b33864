"""Where a training step goes: lerobot-train's data path vs the in-memory fast path vs the model alone.

One process, one torch thread, the same policy / optimizer objects for all three measurements:

* ``lerobot``: lerobot-train's loop body with its objects - a ``DataLoader`` (``num_workers=0``) over the
  ``LeRobotDataset`` with the ``EpisodeAwareSampler`` (timed: ``next(iterator)`` = data loading), the policy
  preprocessor (timed: processors) and the update (forward, backward, grad clip, Adam step: model);
* ``fast``: ``softmimicgen.fast_train`` - a batch gathered from the in-memory, pre-normalised tensors, then the
  same update;
* ``model``: the update alone, on one fixed batch (the lower bound: what robomimic-style in-memory training costs).

The three are interleaved in rounds (``--rounds`` x ``--steps``) so load from other processes hits all of them
alike; medians of per-step times are reported, and the end-to-end / model-only ratio of each path.

    MENAGERIE_ROOT=... HF_HUB_OFFLINE=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/train_profile.py \
        --dataset /tmp/p/gen [--presets bc_rnn_gmm_tiny diffusion_tiny bc_rnn_gmm_lowdim] [--json out.json]

``--compare-update`` times only the fast path end to end for code variants (``--variants``, see :data:`VARIANTS`:
``legacy`` = before the fused optimizer, ``before`` = the GMM loss op by op and per-key gathers, ``fused`` = the
fused GMM head / NLL node and the precomputed batch windows, ``now`` = ``fused`` + the direct clip / Adam step (the
default), ``now_ftz`` = ``now`` with denormals flushed, ``kernels`` = ``now`` with the policy's
``cpu_kernels=True``),
interleaved, wall-clock and CPU time per step.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torch  # noqa: E402

_load_at_start = os.getloadavg()[0]

from softmimicgen.fast_train import make_trainer, parse_train_config, train_flags  # noqa: E402


def lerobot_loader(trainer: Any) -> torch.utils.data.DataLoader:
    """The DataLoader lerobot-train builds (map-style dataset, EpisodeAwareSampler, num_workers=0)."""
    from lerobot.datasets import EpisodeAwareSampler

    ds, cfg = trainer.dataset, trainer.cfg
    sampler = EpisodeAwareSampler(
        ds.meta.episodes["dataset_from_index"], ds.meta.episodes["dataset_to_index"],
        episode_indices_to_use=ds.episodes,
        drop_n_last_frames=getattr(cfg.policy, "drop_n_last_frames", 0), shuffle=True, seed=cfg.seed or 0,
        absolute_to_relative_idx=ds.absolute_to_relative_idx)
    return torch.utils.data.DataLoader(ds, batch_size=cfg.batch_size, sampler=sampler, num_workers=0, drop_last=False)


def cycle(loader: Any):
    while True:
        yield from loader


def profile_preset(preset: str, dataset: Path, rounds: int, steps: int, work: Path) -> dict[str, Any]:
    from softmimicgen.policies.presets import policy_flags

    from softmimicgen.training import lowdim_input_features

    flags = policy_flags(preset, overrides={"input_features": lowdim_input_features(dataset)})
    cfg = parse_train_config(train_flags(dataset, flags, steps=10**6, seed=0, output_dir=work / preset))
    trainer = make_trainer(cfg)
    it = cycle(lerobot_loader(trainer))
    fixed = trainer.next_batch()
    t: dict[str, list[float]] = {k: [] for k in ("lr_data", "lr_proc", "lr_model", "fast_data", "fast_model",
                                                 "model")}

    def timed(fn, *a):
        t0 = time.perf_counter()
        out = fn(*a)
        return out, time.perf_counter() - t0

    cpu: dict[str, list[float]] = {"fast": [], "model": []}
    trainer.update(fixed)  # warm-up
    for _ in range(rounds):
        for _ in range(steps):
            raw, dt = timed(next, it)
            t["lr_data"].append(dt)
            batch, dt = timed(trainer.preprocessor, raw)
            t["lr_proc"].append(dt)
            t["lr_model"].append(timed(trainer.update, batch)[1])
        for _ in range(steps):
            batch, dt = timed(trainer.next_batch)
            t["fast_data"].append(dt)
            t["fast_model"].append(timed(trainer.update, batch)[1])
        for _ in range(steps):
            t["model"].append(timed(trainer.update, fixed)[1])
        c0 = time.process_time()  # CPU time of this process: one core's work, whatever the load
        for _ in range(steps):
            trainer.update(trainer.next_batch())
        cpu["fast"].append((time.process_time() - c0) / steps)
        c0 = time.process_time()
        for _ in range(steps):
            trainer.update(fixed)
        cpu["model"].append((time.process_time() - c0) / steps)
    med = {k: 1e3 * statistics.median(v) for k, v in t.items()}
    lr_step = med["lr_data"] + med["lr_proc"] + med["lr_model"]
    fast_step = med["fast_data"] + med["fast_model"]
    return {
        "preset": preset, "batch_size": cfg.batch_size, "frames": trainer.frames.num_frames,
        "params_M": sum(p.numel() for p in trainer.policy.parameters()) / 1e6, "ms": med,
        "lerobot_step_ms": lr_step, "fast_step_ms": fast_step, "model_step_ms": med["model"],
        "lerobot_steps_per_s": 1e3 / lr_step, "fast_steps_per_s": 1e3 / fast_step,
        "model_steps_per_s": 1e3 / med["model"],
        "lerobot_ratio": lr_step / med["model"], "fast_ratio": fast_step / med["model"],
        "data_share_lerobot": (med["lr_data"] + med["lr_proc"]) / lr_step,
        "data_share_fast": med["fast_data"] / fast_step,
        "cpu_fast_steps_per_s": 1 / statistics.median(cpu["fast"]),
        "cpu_model_steps_per_s": 1 / statistics.median(cpu["model"]), "load": os.getloadavg()[0],
    }


def legacy_update(trainer: Any, batch: dict[str, Any]) -> float:
    """The fast path's update as it was before the optimizer / clip changes (lerobot's ``update_policy`` body):
    ``train()`` every step, the norm over ``policy.parameters()`` tensor by tensor, Adam's per-tensor loop."""
    policy = trainer.policy
    policy.train()
    loss, _ = policy.forward(batch)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(policy.parameters(), trainer.cfg.optimizer.grad_clip_norm, error_if_nonfinite=False)
    trainer.optimizer.step()
    trainer.optimizer.zero_grad()
    if trainer.scheduler is not None:
        trainer.scheduler.step()
    return float(loss.detach())


#: --compare-update variants: name -> (fused Adam, fused GMM loss, planned batch gather, flush denormals,
#: the policy's ``cpu_kernels``, the trainer's direct clip + Adam step)
VARIANTS: dict[str, tuple[bool, bool, bool, bool, bool, bool]] = {
    "legacy": (False, False, False, False, False, False),  # before the fused-optimizer change (legacy_update)
    "before": (True, False, False, False, False, False),  # fused Adam; GMM loss op by op, per-key gathers (8e0c3b7)
    "fused": (True, True, True, False, False, False),  # + fused GMM head / NLL node, precomputed windows + block gather
    "now": (True, True, True, False, False, True),  # + the direct clip + fused Adam step (bit-identical; the default)
    "now_ftz": (True, True, True, True, False, True),  # now + torch.set_flush_denormal(True) during the round
    "kernels": (True, True, True, False, True, True),  # now + cpu_kernels=True (compiled LSTM / GMM-loss kernels)
}


def compare_update(preset: str, dataset: Path, rounds: int, steps: int, work: Path,
                   variants: tuple[str, ...] = ("before", "now"),
                   overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """End-to-end fast-path steps (batch + update) of code variants (:data:`VARIANTS`), interleaved in rounds on
    one trainer per variant with the same seed: wall-clock and process CPU time per step (medians over rounds),
    and each variant's speed-up over the first one (the median over rounds of the per-round time ratio: a paired
    figure, steadier than a ratio of medians when the machine's speed drifts)."""
    from softmimicgen.policies.presets import policy_flags

    from softmimicgen.training import lowdim_input_features

    flags = policy_flags(preset, overrides={"input_features": lowdim_input_features(dataset), **(overrides or {})})
    cfg = parse_train_config(train_flags(dataset, flags, steps=10**6, seed=0, output_dir=work / preset))
    runs: dict[str, tuple[Any, Any, bool]] = {}
    for name in variants:
        fused_adam, fused_loss, planned, ftz, kernels, direct = VARIANTS[name]
        variant_cfg = copy.deepcopy(cfg)  # the policy keeps its config object: one per variant
        if hasattr(variant_cfg.policy, "cpu_kernels"):
            variant_cfg.policy.cpu_kernels = kernels
        tr = make_trainer(variant_cfg, fused=fused_adam)
        tr.direct_step = direct
        if hasattr(tr.policy, "fused_loss"):
            tr.policy.fused_loss = fused_loss

        def fn(tr=tr, fused_adam=fused_adam, planned=planned):
            batch = tr.next_batch() if planned else tr.frames.batch_reference(tr.order.next())
            return tr.update(batch) if fused_adam else legacy_update(tr, batch)

        runs[name] = (tr, fn, ftz)
    wall: dict[str, list[float]] = {k: [] for k in runs}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    for _, fn, _ in runs.values():
        for _ in range(20):  # warm-up
            fn()
    for _ in range(rounds):
        for name, (_, fn, ftz) in runs.items():
            torch.set_flush_denormal(ftz)
            w0, c0 = time.perf_counter(), time.process_time()
            for _ in range(steps):
                fn()
            wall[name].append((time.perf_counter() - w0) / steps)
            cpu[name].append((time.process_time() - c0) / steps)
            torch.set_flush_denormal(False)
    first = next(iter(runs.values()))[0]
    out: dict[str, Any] = {"preset": preset, "overrides": overrides or {}, "frames": first.frames.num_frames,
                           "rounds": rounds, "steps": steps, "variants": list(variants),
                           "load_start": _load_at_start, "load": os.getloadavg()[0]}
    base = next(iter(runs))
    for name in runs:
        out[f"{name}_wall_steps_per_s"] = 1 / statistics.median(wall[name])
        out[f"{name}_cpu_steps_per_s"] = 1 / statistics.median(cpu[name])
        out[f"{name}_best_wall_steps_per_s"] = 1 / min(wall[name])
        out[f"{name}_best_cpu_steps_per_s"] = 1 / min(cpu[name])
        out[f"{name}_paired_speedup_cpu"] = statistics.median(a / b for a, b in zip(cpu[base], cpu[name], strict=True))
        out[f"{name}_rounds_cpu_steps_per_s"] = [1 / x for x in cpu[name]]
        out[f"{name}_cpu_kernels"] = bool(getattr(runs[name][0].policy.config, "cpu_kernels", False))
        out[f"{name}_direct_step"] = bool(runs[name][0]._direct)
    return out


def plot_compare(rows: list[dict[str, Any]], path: Path, goal: float | None = None) -> None:
    """Bar chart of --compare-update rows: median CPU-time steps/s per variant (the rounds as dots), the paired
    speed-up over the first variant on each bar, and an optional goal line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(rows), figsize=(4.2 * len(rows), 3.6), squeeze=False)
    for ax, row in zip(axes[0], rows, strict=True):
        names = row["variants"]
        medians = [row[f"{n}_cpu_steps_per_s"] for n in names]
        ax.bar(range(len(names)), medians, color="#9ecae1", edgecolor="#3182bd")
        for i, n in enumerate(names):
            pts = row[f"{n}_rounds_cpu_steps_per_s"]
            ax.scatter([i + (k / max(1, len(pts) - 1) - 0.5) * 0.5 for k in range(len(pts))], pts, s=5,
                       color="#08519c", zorder=3)
            ax.text(i, medians[i] * 0.5, f"{medians[i]:.0f}/s\nx{row[f'{n}_paired_speedup_cpu']:.2f}",
                    ha="center", va="center", fontsize=8)
        if goal:
            ax.axhline(goal, ls="--", color="#d62728", lw=1)
            ax.text(-0.45, goal, f"goal {goal:.0f}", color="#d62728", ha="left", va="bottom", fontsize=8,
                    bbox={"facecolor": "white", "edgecolor": "none", "pad": 1})
        over = "".join(f", {k}={v}" for k, v in row.get("overrides", {}).items())
        ax.set_title(f"{row['preset']}{over}\nload {row['load_start']:.1f}-{row['load']:.1f}", fontsize=9)
        ax.set_xticks(range(len(names)), names)
        ax.set_ylabel("training steps/s (CPU time, one thread)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(rows: list[dict[str, Any]], dataset: str) -> str:
    lines = [f"Dataset `{dataset}`; medians of wall-clock ms per step (steps/s in brackets); 'CPU-time steps/s' "
             "counts this process's CPU time only (one core's throughput without the other load); load average "
             "at the end of each row.", "",
             "| preset | batch | lerobot: data loading | processors | model | step (steps/s) | fast: data | model "
             "| step (steps/s) | model only (steps/s) | lerobot / model | fast / model | fast, CPU-time steps/s "
             "| load |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        m = r["ms"]
        lines.append(
            f"| {r['preset']} | {r['batch_size']} | {m['lr_data']:.2f} | {m['lr_proc']:.2f} | {m['lr_model']:.2f} | "
            f"{r['lerobot_step_ms']:.2f} ({r['lerobot_steps_per_s']:.1f}) | {m['fast_data']:.2f} | "
            f"{m['fast_model']:.2f} | {r['fast_step_ms']:.2f} ({r['fast_steps_per_s']:.1f}) | "
            f"{r['model_step_ms']:.2f} ({r['model_steps_per_s']:.1f}) | {r['lerobot_ratio']:.2f}x | "
            f"{r['fast_ratio']:.2f}x | {r['cpu_fast_steps_per_s']:.0f} | {r['load']:.1f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", required=True, type=Path)
    p.add_argument("--presets", nargs="+", default=["bc_rnn_gmm_tiny", "diffusion_tiny"])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--steps", type=int, default=20, help="steps per path per round")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", default=None)
    p.add_argument("--compare-update", action="store_true",
                   help="only time the fast path's code variants end to end, interleaved (--variants)")
    p.add_argument("--variants", nargs="+", default=["fused", "now", "kernels"], choices=sorted(VARIANTS),
                   help="--compare-update variants (default: fused now kernels)")
    p.add_argument("--plot", type=Path, default=None, help="--compare-update: bar chart PNG of the variants")
    p.add_argument("--goal", type=float, default=None, help="--plot: a goal line (steps/s)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=JSON",
                   help="--compare-update: a policy config override for every variant (e.g. rnn_hidden_dim=128; "
                        "JSON values, anything else a string)")
    args = p.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recipes"))
    from train_eval import parse_overrides  # the recipes' --set KEY=JSON parser

    overrides = parse_overrides(args.overrides)
    torch.set_num_threads(args.threads)
    rows = []
    if args.compare_update:
        with tempfile.TemporaryDirectory() as tmp:
            for preset in args.presets:
                rows.append(compare_update(preset, args.dataset, args.rounds, args.steps, Path(tmp),
                                           tuple(args.variants), overrides))
                print(json.dumps(rows[-1]), flush=True)
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=2))
        if args.plot:
            plot_compare(rows, args.plot, args.goal)
            print(f"wrote {args.plot}")
        return
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.presets:
            steps = args.steps if "lowdim" not in preset else max(2, args.steps // 4)
            rows.append(profile_preset(preset, args.dataset, args.rounds, steps, Path(tmp)))
            print(json.dumps(rows[-1]), flush=True)
    print(f"\ntorch {torch.__version__}, {torch.get_num_threads()} thread(s)\n")
    print(markdown(rows, str(args.dataset)))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
