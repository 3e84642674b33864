"""Co-training with real data, the shape of the paper's Table 3: real-only, sim-only (zero-shot) and co-trained
BC-RNN-GMM policies, all evaluated in the "real" setting.

No real robot is reachable here, so by default the "real" setting is a **stand-in**: the same task through
:class:`softmimicgen.sim.envs.domain_shift.DomainShiftWrapper` (observation noise, control latency; see that module
for what is and is not shifted), with a handful of "real" demos recorded in it by the scripted demonstrator. The
recipe takes a real LeRobotDataset unchanged (``--real=<repo_id>`` with or without ``--real_root``; a
``--real_map`` JSON gives its :class:`~softmimicgen.mixture.FeatureMapping`); evaluation then still runs in the
stand-in env, since the real robot is not here.

    python recipes/cotrain.py --task franka_rope --sim data/rope_gen --record_real 5 --real_root runs/real5 \
        --sim_weight 0.1 --steps 2000 --seeds 0 1 2 --eval_episodes 20 --output runs/cotrain

Training is a plain loop over :class:`~softmimicgen.mixture.MixtureDataset` (lerobot 0.6.1 trains on one dataset
only): the mixture's weighted sampler, BC-RNN-GMM with the mixture's combined normalisation statistics, lerobot's
optimizer preset. Writes ``results.json`` and ``results.md`` (success in the stand-in real env per condition:
max and mean +- std over seeds).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

LOWDIM = ("observation.state", "observation.environment_state")
SHIFT = {"state_noise": 0.005, "env_noise": 0.005, "latency_steps": 1}


def record_real(task: str, root: Path, num_demos: int, seed: int = 10_000, shift: dict[str, Any] | None = None):
    """Record ``num_demos`` successful scripted demos in the stand-in real env (wide distribution D', seeds from
    ``seed``): what the stand-in "teleoperator" would give. Observations carry the shift's noise."""
    from softmimicgen.sim.envs.domain_shift import make_shifted_env

    from softmimicgen.datasets import DatasetWriter

    shift = dict(SHIFT if shift is None else shift)
    env = make_shifted_env(task, distribution="target", **shift)
    task_env = env.unwrapped.task_env
    feats = {k: dict(v, shape=tuple(v["shape"])) for k, v in task_env.features.items()
             if k in (*LOWDIM, "action")}
    sidecar = {"task": task, "kind": "stand-in real", "shift": shift, "config": {"action_space": "eef"}}
    made, s = 0, seed
    with DatasetWriter(root, int(task_env.fps), feats, sidecar=sidecar) as writer:
        while made < num_demos:
            if s - seed > 20 * num_demos + 20:
                raise RuntimeError(f"the scripted demonstrator fails too often in the shifted {task}")
            obs, _ = env.reset(seed=s)
            demo = task_env.make_demonstrator(s)
            s += 1
            frames, success = [], False
            while (action := demo(task_env)) is not None:
                frame = {"observation.state": obs["agent_pos"], "action": np.asarray(action, np.float32)}
                if "observation.environment_state" in feats:
                    frame["observation.environment_state"] = obs["environment_state"]
                frames.append(frame)
                obs, _, terminated, truncated, info = env.step(action)
                success = bool(info["is_success"])
                if terminated or truncated:
                    break
            if success and frames:
                writer.write_episode(frames, task_env.name, {"seed": s - 1})
                made += 1
    env.close()
    return root


def train_policy(sources, steps: int, seed: int, batch_size: int = 16, hidden: int = 64, keys=None):
    """BC-RNN-GMM trained on the mixture of ``sources``; returns (policy, preprocessor, postprocessor, losses)."""
    import torch
    from lerobot.configs import FeatureType, PolicyFeature
    from softmimicgen.policies.bc_rnn_gmm import BCRNNGMMConfig, BCRNNGMMPolicy, make_bc_rnn_gmm_pre_post_processors

    from softmimicgen.mixture import MixtureDataset

    torch.manual_seed(seed)
    probe = MixtureDataset(sources, keys=keys)
    inputs = {k: PolicyFeature(type=FeatureType.STATE if k == "observation.state" else FeatureType.ENV,
                               shape=tuple(probe.features[k]["shape"])) for k in LOWDIM if k in probe.features}
    cfg = BCRNNGMMConfig(input_features=inputs, device="cpu", rnn_hidden_dim=hidden,
                         output_features={"action": PolicyFeature(type=FeatureType.ACTION,
                                                                  shape=tuple(probe.features["action"]["shape"]))})
    fps = probe.fps
    delta = {k: [i / fps for i in cfg.observation_delta_indices] for k in inputs}
    delta["action"] = [i / fps for i in cfg.action_delta_indices]
    mix = MixtureDataset(sources, keys=keys, delta_timestamps=delta)
    stats = {k: {n: torch.as_tensor(v, dtype=torch.float32) for n, v in st.items()} for k, st in mix.stats.items()}
    pre, post = make_bc_rnn_gmm_pre_post_processors(cfg, dataset_stats=stats)
    policy = BCRNNGMMPolicy(cfg)
    opt = cfg.get_optimizer_preset().build(policy.parameters())
    loader = torch.utils.data.DataLoader(mix, batch_size=batch_size, sampler=mix.sampler(steps * batch_size, seed),
                                         num_workers=0)
    losses = []
    policy.train()
    for batch in loader:
        batch = pre({k: v for k, v in batch.items() if k != "mixture_source"})
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
        opt.step()
        losses.append(float(loss.detach()))
    return policy, pre, post, losses


def evaluate(policy, pre, post, task: str, episodes: int, start_seed: int = 100_000,
             shift: dict[str, Any] | None = None) -> list[bool]:
    """Roll the policy out in the stand-in real env (seeds ``start_seed + i``, distribution D'); successes."""
    import torch
    from softmimicgen.sim.envs.domain_shift import make_shifted_env

    env = make_shifted_env(task, distribution="target", **dict(SHIFT if shift is None else shift))
    out = []
    policy.eval()
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=start_seed + i)
            policy.reset()
            success = False
            for _ in range(env.unwrapped._max_episode_steps):
                batch = {"observation.state": torch.as_tensor(obs["agent_pos"])[None]}
                if "environment_state" in obs:
                    batch["observation.environment_state"] = torch.as_tensor(obs["environment_state"])[None]
                with torch.no_grad():
                    action = post(policy.select_action(pre(batch)))
                obs, _, terminated, truncated, info = env.step(action[0].numpy())
                success = bool(info["is_success"])
                if terminated or truncated:
                    break
            out.append(success)
    finally:
        env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="franka_rope")
    p.add_argument("--sim", required=True, help="generated dataset (root on disk)")
    p.add_argument("--sim_repo_id", default="local/sim")
    p.add_argument("--real", default="local/real", help="repo_id of the real dataset (any LeRobotDataset)")
    p.add_argument("--real_root", default=None, help="its root on disk (default: from the Hub cache)")
    p.add_argument("--real_map", default="{}",
                   help='FeatureMapping of the real dataset as JSON, e.g. \'{"rename": {"observation.robot_state": '
                        '"observation.state"}, "select": {"observation.state": [3, 2, 1, 0]}}\'')
    p.add_argument("--record_real", type=int, default=0, help="record N stand-in real demos into --real_root first")
    p.add_argument("--sim_weight", type=float, default=0.1, help="sampling weight of sim in the co-trained mixture")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--batch_size", type=int, default=16)
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--eval_episodes", type=int, default=20)
    p.add_argument("--output", required=True)
    args = p.parse_args(argv)
    from softmimicgen.mixture import FeatureMapping, MixtureSource

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    if args.record_real:
        if not args.real_root:
            p.error("--record_real needs --real_root")
        if not Path(args.real_root).exists():
            record_real(args.task, Path(args.real_root), args.record_real)
            print(f"recorded {args.record_real} stand-in real demos -> {args.real_root}")
    real_map = FeatureMapping(**json.loads(args.real_map))
    keys = [*LOWDIM, "action"]

    def sources(w_sim: float, w_real: float) -> list:
        return [MixtureSource(args.sim_repo_id, args.sim, w_sim, name="sim"),
                MixtureSource(args.real, args.real_root, w_real, real_map, name="real")]

    conditions = {"real-only": (0.0, 1.0), "sim-only (zero-shot)": (1.0, 0.0),
                  f"co-trained ({args.sim_weight:g} sim)": (args.sim_weight, 1.0 - args.sim_weight)}
    results: dict[str, Any] = {}
    for name, (w_sim, w_real) in conditions.items():
        per_seed = []
        for seed in args.seeds:
            policy, pre, post, losses = train_policy(sources(w_sim, w_real), args.steps, seed, args.batch_size,
                                                     args.hidden, keys)
            succ = evaluate(policy, pre, post, args.task, args.eval_episodes)
            per_seed.append({"seed": seed, "success": float(np.mean(succ)), "final_loss": losses[-1]})
            print(f"{name} seed {seed}: success {np.mean(succ):.2f} ({sum(succ)}/{len(succ)}), "
                  f"loss {losses[0]:.2f} -> {losses[-1]:.2f}", flush=True)
        rates = [r["success"] for r in per_seed]
        results[name] = {"seeds": per_seed, "max": max(rates), "mean": float(np.mean(rates)),
                         "std": float(np.std(rates))}
    (out / "results.json").write_text(json.dumps({"args": vars(args), "shift": SHIFT, "results": results}, indent=1))
    lines = ["| condition | max over seeds | mean ± std |", "|---|---|---|"]
    lines += [f"| {k} | {100 * v['max']:.1f} | {100 * v['mean']:.1f} ± {100 * v['std']:.1f} |"
              for k, v in results.items()]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
