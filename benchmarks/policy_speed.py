"""Policy speed on this machine: training steps/s per preset (model only, synthetic batches of the task's shapes),
lerobot-train steps/s end to end (tiny presets, data loading included) and evaluation rollouts per minute.

    HF_HUB_OFFLINE=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/policy_speed.py [--task franka_rope]
        [--presets bc_rnn_gmm_tiny diffusion_tiny ...] [--skip-cli] [--json out.json]

Prints a Markdown table. Numbers are wall-clock on CPU (torch threads as set by the environment).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torch  # noqa: E402
from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig  # noqa: E402
from softmimicgen.policies.presets import PRESETS, load_preset  # noqa: E402

import softmimicgen.lerobot_plugin  # noqa: E402,F401

IMAGE_PRESETS = {"bc_rnn_gmm_image", "diffusion_paper"}


def task_shapes(task: str) -> dict[str, Any]:
    """(state dim, env-state dim, action dim) of a task; falls back to the toy task."""
    from softmimicgen.sim.envs import make_task_env

    try:
        env = make_task_env(task, cameras=())
    except Exception as exc:  # task not available yet
        print(f"[policy_speed] {task} unavailable ({exc!r}); using toy_reach shapes")
        task, env = "toy_reach", make_task_env("toy_reach")
    f = env.features
    out = {"task": task, "state": f["observation.state"]["shape"][0], "action": f["action"]["shape"][0],
           "env": f.get("observation.environment_state", {"shape": [0]})["shape"][0]}
    env.close()
    return out


def build_config(preset_name: str, shapes: dict[str, Any], images: bool) -> PreTrainedConfig:
    preset = load_preset(preset_name)
    fields = dict(preset.policy)
    cls = PreTrainedConfig.get_choice_class(fields.pop("type"))
    for key in ("crop_shape", "down_dims"):
        if isinstance(fields.get(key), list):
            fields[key] = tuple(fields[key])
    if "normalization_mapping" in fields:
        fields["normalization_mapping"] = {k: NormalizationMode(v) for k, v in fields["normalization_mapping"].items()}
    inputs = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(shapes["state"],))}
    if shapes["env"]:
        inputs["observation.environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(shapes["env"],))
    if images:
        for cam in ("agentview", "wrist"):
            inputs[f"observation.images.{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, 84, 84))
    return cls(input_features=inputs, output_features={"action": PolicyFeature(type=FeatureType.ACTION,
               shape=(shapes["action"],))}, device="cpu", **fields)


def synthetic_batch(cfg: PreTrainedConfig, batch_size: int) -> dict[str, torch.Tensor]:
    t_obs = len(cfg.observation_delta_indices)
    t_act = len(cfg.action_delta_indices)
    batch = {}
    for key, ft in cfg.input_features.items():
        batch[key] = torch.rand(batch_size, t_obs, *ft.shape) * (1 if ft.type is FeatureType.VISUAL else 2) - (
            0 if ft.type is FeatureType.VISUAL else 1)
    batch["action"] = torch.rand(batch_size, t_act, cfg.output_features["action"].shape[0]) * 2 - 1
    batch["action_is_pad"] = torch.zeros(batch_size, t_act, dtype=torch.bool)
    return batch


def model_train_speed(preset_name: str, shapes: dict[str, Any], steps: int) -> dict[str, Any]:
    from lerobot.policies.factory import get_policy_class

    preset = load_preset(preset_name)
    cfg = build_config(preset_name, shapes, images=preset_name in IMAGE_PRESETS)
    torch.manual_seed(0)
    policy = get_policy_class(cfg.type)(cfg)
    policy.train()
    opt = torch.optim.Adam(policy.parameters(), lr=1e-4)
    batch = synthetic_batch(cfg, preset.batch_size)

    def one():
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()

    one()  # warm-up
    t = time.perf_counter()
    for _ in range(steps):
        one()
    dt = (time.perf_counter() - t) / steps
    return {"preset": preset_name, "params_M": sum(p.numel() for p in policy.parameters()) / 1e6,
            "batch_size": preset.batch_size, "steps_per_s": 1.0 / dt, "s_per_step": dt}


def cli_train_speed(preset_name: str, dataset: Path, work: Path) -> dict[str, Any]:
    """lerobot-train steps/s, end to end, from the difference of a 10- and a 60-step run (startup cancels)."""
    from softmimicgen.policies.presets import policy_flags

    from softmimicgen.training import TrainSpec, lowdim_input_features, train

    flags = policy_flags(preset_name, overrides={"input_features": lowdim_input_features(dataset)})
    wall = {}
    for n in (10, 60):
        t = time.perf_counter()
        spec = TrainSpec(str(dataset), flags, steps=n, eval_freq=n, repo_id=f"local/{dataset.name}")
        train(spec, 0, work / f"{preset_name}_{dataset.name}_{n}")
        wall[n] = time.perf_counter() - t
    return {"preset": preset_name, "cli_steps_per_s": 50 / max(wall[60] - wall[10], 1e-9),
            "startup_s": wall[10] - 10 * (wall[60] - wall[10]) / 50, "ckpt": work / f"{preset_name}_{dataset.name}_60"}


def eval_speed(ckpt_run: Path, task: str, n: int, overrides: dict[str, Any]) -> dict[str, Any]:
    from softmimicgen.training import EvalSpec, evaluate_checkpoint, list_checkpoints

    _, ckpt = list_checkpoints(ckpt_run)[-1]
    t = time.perf_counter()
    kwargs = {} if task == "toy_reach" else {"cameras": ()}
    evaluate_checkpoint(ckpt, EvalSpec(task=task, n_episodes=n, cameras="none", policy_overrides=overrides,
                                       task_kwargs=kwargs))
    return {"task": task, "rollouts_per_min": 60 * n / (time.perf_counter() - t)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--task", default="franka_rope")
    p.add_argument("--presets", nargs="+", default=list(PRESETS))
    p.add_argument("--steps", type=int, default=10, help="timed steps for small presets (2 for image presets)")
    p.add_argument("--skip-cli", action="store_true")
    p.add_argument("--eval-episodes", type=int, default=3)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    shapes = task_shapes(args.task)
    print(f"shapes from {shapes['task']}: state {shapes['state']}, env {shapes['env']}, action {shapes['action']}; "
          f"torch threads {torch.get_num_threads()}")
    rows = []
    for name in args.presets:
        steps = 2 if name in IMAGE_PRESETS or name.endswith(("_lowdim", "_paper")) else args.steps
        rows.append(model_train_speed(name, shapes, steps))
        print(f"  {name}: {rows[-1]['steps_per_s']:.2f} steps/s (model only)", flush=True)
    results: dict[str, Any] = {"shapes": shapes, "model": rows, "cli": [], "eval": []}
    if not args.skip_cli:
        from softmimicgen.policies.presets import eval_overrides

        from softmimicgen.training import record_scripted_dataset

        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            datasets = {"toy_reach": record_scripted_dataset("toy_reach", work / "toy", 30, repo_id="local/toy")}
            if shapes["task"] != "toy_reach":
                try:  # a few scripted demos of the real task, state-only, to time its rollouts
                    datasets[shapes["task"]] = record_scripted_dataset(
                        shapes["task"], work / shapes["task"], 2, repo_id="local/real", task_kwargs={"cameras": ()})
                except Exception as exc:
                    print(f"[policy_speed] no scripted demos for {shapes['task']}: {exc!r}")
            for task, dataset in datasets.items():
                for name in ("bc_rnn_gmm_tiny", "diffusion_tiny"):
                    res = cli_train_speed(name, dataset, work)
                    ckpt = res.pop("ckpt")
                    results["cli"].append({**res, "task": task})
                    ev = eval_speed(ckpt, task, args.eval_episodes, eval_overrides(name))
                    results["eval"].append({"preset": name, **ev})
                    print(f"  {name} on {task}: {res['cli_steps_per_s']:.2f} steps/s lerobot-train, "
                          f"{ev['rollouts_per_min']:.1f} rollouts/min", flush=True)
    print("\n| preset | params (M) | batch | train steps/s (model only) |\n|---|---|---|---|")
    for r in rows:
        print(f"| {r['preset']} | {r['params_M']:.2f} | {r['batch_size']} | {r['steps_per_s']:.2f} |")
    if results["cli"]:
        print("\n| preset | data | lerobot-train steps/s (incl. loading) | startup (s) |\n|---|---|---|---|")
        for r in results["cli"]:
            print(f"| {r['preset']} | {r['task']} | {r['cli_steps_per_s']:.2f} | {r['startup_s']:.0f} |")
        print("\n| preset | task | eval rollouts/min |\n|---|---|---|")
        for r in results["eval"]:
            print(f"| {r['preset']} | {r['task']} | {r['rollouts_per_min']:.1f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=str))


if __name__ == "__main__":
    main()
