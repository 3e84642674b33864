"""Co-training with real data, the shape of the paper's Table 3: real-only, sim-only (zero-shot) and co-trained
BC-RNN-GMM policies, all evaluated in the "real" setting.

No real robot is reachable here, so by default the "real" setting is a **stand-in**: the same task through
:class:`softmimicgen.sim.envs.domain_shift.DomainShiftWrapper` with the shift of :func:`standin` (for
``franka_rope``: a shorter, stiffer, blue rope, lower friction, more damping, moved camera and light, observation
noise and 100 ms control latency; see that function for the values and units), with a handful of "real" demos
recorded in it by the scripted demonstrator. No generated data comes from it. The recipe takes a real
LeRobotDataset unchanged (``--real=<repo_id>`` with or without ``--real_root``; a ``--real_map`` JSON gives its
:class:`~softmimicgen.mixture.FeatureMapping`); evaluation then still runs in the stand-in env, since the real robot
is not here.

    python recipes/cotrain.py --task franka_rope --sim outputs/cotrain/rope_sim --record_real 5 \\
        --real_root outputs/cotrain/real5 --sim_weight 0.5 --steps 10000 --eval_at 5000 10000 --seeds 0 1 2 \\
        --eval_episodes 20 --output outputs/cotrain/run

Training: the ``bc_rnn_gmm_tiny`` preset (LSTM 2x64, batch 32, lr 1e-3) on ``observation.state`` +
``observation.environment_state``, with the mixture's combined normalisation statistics. lerobot 0.6.1 trains on
one dataset only, so the loop is ours: by default (``--loader memory``) every frame is held in memory
(:class:`~softmimicgen.mixture.InMemoryMixture`, the data path of ``softmimicgen train``) and batches are drawn with
the mixture's weights; ``--loader dataloader`` uses a ``torch.utils.data.DataLoader`` over
:class:`~softmimicgen.mixture.MixtureDataset` with its weighted sampler (needed for video features; much slower).
Every checkpoint (``--eval_at``) of every seed is evaluated on the same D' seeds (``100000 + i``) in the stand-in env.
Writes ``results.json`` (every episode) and ``results.md``.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

LOWDIM = ("observation.state", "observation.environment_state")
EVAL_SEED = 100_000
REAL_SEED = 10_000


def standin(task: str) -> tuple[Any, dict[str, Any]]:
    """The stand-in real domain of ``task``: (DomainShift, task constructor kwargs for build-time shifts).

    ``franka_rope`` (chosen before any policy was measured in it; values are fixed except friction, drawn per
    episode): rope length 0.42 m instead of 0.48 m (-12.5%), Young's modulus 9e4 Pa instead of 3e4 (3x bending
    stiffness), sliding friction x0.5-0.7 (every geom and the rope), rope damping x2, colour blue instead of red,
    key light moved (+0.3, -0.2, 0) m and dimmed to 75%, scene camera moved (+5, +3, +4) cm, tilted 4 deg and 3 deg
    wider; observation noise 2 mm-scale on the robot state and 5 mm on the rope nodes; latency 2 control steps
    (100 ms at 20 Hz). The low-dim policies trained here do not see the camera: the colour, light and camera shifts
    are inert for them. Other tasks: observation noise (5 mm) and 1 step of latency only.
    """
    from softmimicgen.sim.envs.domain_shift import DomainShift

    if task == "franka_rope":
        from softmimicgen.sim.objects.rope import RopeConfig

        shift = DomainShift(state_noise=0.002, env_noise=0.005, latency_steps=2, friction_scale=(0.5, 0.7),
                            damping_scale=2.0, object_rgba=(0.15, 0.35, 0.85, 1.0), light_offset=(0.3, -0.2, 0.0),
                            light_scale=0.75, camera_offset=(0.05, 0.03, 0.04), camera_pitch=4.0, camera_fovy=3.0)
        return shift, {"rope": RopeConfig(length=0.42, young=9e4)}
    return DomainShift(state_noise=0.005, env_noise=0.005, latency_steps=1), {}


def make_standin_env(task: str):
    """The stand-in real env of ``task`` (distribution D', state-only observations)."""
    from softmimicgen.sim.envs.domain_shift import make_shifted_env

    shift, task_kwargs = standin(task)
    return make_shifted_env(task, shift, task_kwargs=task_kwargs, distribution="target")


def record_real(task: str, root: Path, num_demos: int, seed: int = REAL_SEED) -> Path:
    """Record ``num_demos`` successful scripted demos in the stand-in real env (D', seeds from ``seed``, failures
    skipped): what the stand-in "teleoperator" gives. Observations carry the shift's noise; actions are the
    demonstrator's commands (executed with the shift's latency)."""
    from softmimicgen.sim.envs.domain_shift import json_ready

    from softmimicgen.datasets import DatasetWriter

    env = make_standin_env(task)
    task_env = env.unwrapped.task_env
    feats = {k: dict(v, shape=tuple(v["shape"])) for k, v in task_env.features.items() if k in (*LOWDIM, "action")}
    shift, task_kwargs = standin(task)
    sidecar = {"task": task, "kind": "stand-in real", "shift": shift.to_dict(), "task_kwargs": json_ready(task_kwargs),
               "config": {"action_space": "eef"}}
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


def make_policy(features: dict[str, Any], preset: str = "bc_rnn_gmm_tiny", **overrides: Any):
    """A BC-RNN-GMM config + policy on the low-dim inputs among ``features`` (preset fields, then ``overrides``)."""
    from lerobot.configs import FeatureType, PolicyFeature
    from softmimicgen.policies.bc_rnn_gmm import BCRNNGMMConfig, BCRNNGMMPolicy
    from softmimicgen.policies.presets import load_preset

    fields = {k: v for k, v in load_preset(preset).policy.items() if k != "type"}
    inputs = {k: PolicyFeature(type=FeatureType.STATE if k == "observation.state" else FeatureType.ENV,
                               shape=tuple(features[k]["shape"])) for k in LOWDIM if k in features}
    cfg = BCRNNGMMConfig(input_features=inputs, device="cpu", **{**fields, **overrides},
                         output_features={"action": PolicyFeature(type=FeatureType.ACTION,
                                                                  shape=tuple(features["action"]["shape"]))})
    return cfg, BCRNNGMMPolicy(cfg)


def train_policy(sources, steps: int, seed: int, batch_size: int | None = None, keys=None, loader: str = "memory",
                 checkpoints: tuple[int, ...] = (), on_checkpoint=None, preset: str = "bc_rnn_gmm_tiny",
                 **overrides: Any):
    """BC-RNN-GMM trained on the mixture of ``sources`` for ``steps`` steps; at each step in ``checkpoints``
    ``on_checkpoint(step, policy, pre, post)`` is called. Returns (policy, pre, post, losses, steps_per_s)."""
    import torch
    from softmimicgen.policies.bc_rnn_gmm import make_bc_rnn_gmm_pre_post_processors
    from softmimicgen.policies.presets import load_preset

    from softmimicgen.mixture import InMemoryMixture, MixtureDataset

    if loader not in ("memory", "dataloader"):
        raise ValueError(f"loader must be 'memory' or 'dataloader', got {loader!r}")
    batch_size = batch_size or load_preset(preset).batch_size
    torch.manual_seed(seed)
    probe = MixtureDataset(sources, keys=keys)
    cfg, policy = make_policy(probe.features, preset, **overrides)
    fps = probe.fps
    delta = {k: [i / fps for i in cfg.observation_delta_indices] for k in cfg.input_features}
    delta["action"] = [i / fps for i in cfg.action_delta_indices]
    mix = MixtureDataset(sources, keys=keys, delta_timestamps=delta)
    stats = {k: {n: torch.as_tensor(v, dtype=torch.float32) for n, v in st.items()} for k, st in mix.stats.items()}
    pre, post = make_bc_rnn_gmm_pre_post_processors(cfg, dataset_stats=stats)
    opt = cfg.get_optimizer_preset().build(policy.parameters())
    gen = torch.Generator().manual_seed(seed)
    if loader == "memory":
        data = InMemoryMixture(mix, [*cfg.input_features, "action"])
        data.normalize_(pre, [*cfg.input_features, "action"])
        batches = (data.sample(batch_size, gen) for _ in range(steps))
    else:
        dl = torch.utils.data.DataLoader(mix, batch_size=batch_size, sampler=mix.sampler(steps * batch_size, seed),
                                         num_workers=0)
        batches = (pre({k: v for k, v in b.items() if k != "mixture_source"}) for b in dl)
    losses: list[float] = []
    t0 = time.perf_counter()
    train_s = 0.0
    for step, batch in enumerate(batches, start=1):
        policy.train()
        loss, _ = policy.forward({k: v for k, v in batch.items() if k != "mixture_source"})
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.optimizer_grad_clip_norm)
        opt.step()
        losses.append(float(loss.detach()))
        if step in checkpoints and on_checkpoint is not None:
            train_s += time.perf_counter() - t0
            on_checkpoint(step, policy, pre, post)
            t0 = time.perf_counter()
    train_s += time.perf_counter() - t0
    return policy, pre, post, losses, len(losses) / max(train_s, 1e-9)


def evaluate(policy, pre, post, env, episodes: int, start_seed: int = EVAL_SEED) -> list[bool]:
    """Roll the policy out in ``env`` (seeds ``start_seed + i``); successes."""
    import torch

    out = []
    policy.eval()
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
    return out


def summarize(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Per condition: best and last checkpoint per seed, max / mean / std over seeds (fractions), and the Wilson
    95% interval of the last checkpoints' pooled episodes."""
    from softmimicgen.card import wilson_interval

    best = [max(r["checkpoints"].values()) for r in per_seed]
    last = [r["checkpoints"][max(r["checkpoints"], key=int)] for r in per_seed]
    wins = sum(sum(r["episodes"][max(r["episodes"], key=int)]) for r in per_seed)
    trials = sum(len(r["episodes"][max(r["episodes"], key=int)]) for r in per_seed)
    return {"best": best, "last": last, "max": max(best), "mean_best": float(np.mean(best)),
            "std_best": float(np.std(best)), "mean_last": float(np.mean(last)), "std_last": float(np.std(last)),
            "pooled_last": [wins, trials, *wilson_interval(wins, trials)]}


def markdown(results: dict[str, Any]) -> str:
    """The results table (success in %, 95% Wilson intervals)."""
    from softmimicgen.card import wilson_interval

    lines = ["| condition | success per seed and checkpoint [95% Wilson] | max over seeds (best ckpt) | "
             "mean +- std (best ckpt) | mean +- std (last ckpt) | last ckpt, pooled episodes [95%] |",
             "|---|---|---|---|---|---|"]
    for name, res in results.items():
        cells = []
        for r in res["seeds"]:
            parts = []
            for step, eps in r["episodes"].items():
                lo, hi = wilson_interval(sum(eps), len(eps))
                parts.append(f"{100 * np.mean(eps):.0f} [{100 * lo:.0f}, {100 * hi:.0f}] @{step}")
            cells.append(f"seed {r['seed']}: " + ", ".join(parts))
        s = res["summary"]
        w, n, lo, hi = s["pooled_last"]
        lines.append(f"| {name} | {'; '.join(cells)} | {100 * s['max']:.1f} | {100 * s['mean_best']:.1f} +- "
                     f"{100 * s['std_best']:.1f} | {100 * s['mean_last']:.1f} +- {100 * s['std_last']:.1f} | "
                     f"{w}/{n} = {100 * w / max(n, 1):.1f} [{100 * lo:.1f}, {100 * hi:.1f}] |")
    return "\n".join(lines) + "\n"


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
    p.add_argument("--sim_weight", type=float, default=0.5, help="sampling weight of sim in the co-trained mixture")
    p.add_argument("--conditions", nargs="+", default=["real", "sim", "cotrain"], choices=["real", "sim", "cotrain"])
    p.add_argument("--steps", type=int, default=10_000)
    p.add_argument("--eval_at", type=int, nargs="+", default=None, help="checkpoint steps (default: --steps)")
    p.add_argument("--batch_size", type=int, default=None, help="default: the preset's (32)")
    p.add_argument("--preset", default="bc_rnn_gmm_tiny")
    p.add_argument("--overrides", default="{}", help="policy config fields as JSON, e.g. '{\"rnn_hidden_dim\": 8}'")
    p.add_argument("--loader", default="memory", choices=["memory", "dataloader"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--eval_episodes", type=int, default=20)
    p.add_argument("--output", required=True)
    args = p.parse_args(argv)
    import torch
    from softmimicgen.sim.envs.domain_shift import json_ready

    from softmimicgen.mixture import FeatureMapping, MixtureSource

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    if args.record_real:
        if not args.real_root:
            p.error("--record_real needs --real_root")
        if not Path(args.real_root).exists():
            t0 = time.time()
            record_real(args.task, Path(args.real_root), args.record_real)
            print(f"recorded {args.record_real} stand-in real demos -> {args.real_root} ({time.time() - t0:.0f} s)")
    real_map = FeatureMapping(**json.loads(args.real_map))
    keys = [*LOWDIM, "action"]
    checkpoints = tuple(sorted(set(args.eval_at or [args.steps])))
    if checkpoints[-1] > args.steps:
        p.error("--eval_at steps must be <= --steps")

    def sources(w_sim: float, w_real: float) -> list:
        """The datasets sampled (weight > 0: a single-domain condition never sees the other's data or stats)."""
        both = [MixtureSource(args.sim_repo_id, args.sim, w_sim, name="sim"),
                MixtureSource(args.real, args.real_root, w_real, real_map, name="real")]
        return [s for s in both if s.weight > 0]

    names = {"real": ("real-only", (0.0, 1.0)), "sim": ("sim-only (zero-shot)", (1.0, 0.0)),
             "cotrain": (f"co-trained ({args.sim_weight:g} sim)", (args.sim_weight, 1.0 - args.sim_weight))}
    env = make_standin_env(args.task)
    shift, task_kwargs = standin(args.task)
    results: dict[str, Any] = {}
    overrides = json.loads(args.overrides)
    try:
        for seed in args.seeds:  # seeds outside: an interrupted run still has every condition for the first seeds
            for cond in args.conditions:
                name, (w_sim, w_real) = names[cond]
                episodes: dict[str, list[bool]] = {}
                eval_s: list[float] = []

                def on_ckpt(step, policy, pre, post, episodes=episodes, eval_s=eval_s, name=name, seed=seed):
                    t0 = time.time()
                    episodes[str(step)] = evaluate(copy.deepcopy(policy), pre, post, env, args.eval_episodes)
                    eval_s.append(time.time() - t0)
                    print(f"  {name} seed {seed} step {step}: {sum(episodes[str(step)])}/{args.eval_episodes} "
                          f"({eval_s[-1]:.0f} s)", flush=True)

                _, _, _, losses, rate = train_policy(sources(w_sim, w_real), args.steps, seed, args.batch_size, keys,
                                                     args.loader, checkpoints, on_ckpt, args.preset, **overrides)
                rec = {"seed": seed, "checkpoints": {k: float(np.mean(v)) for k, v in episodes.items()},
                       "episodes": episodes, "loss_first": losses[0], "loss_last": losses[-1],
                       "train_steps_per_s": rate, "eval_s": eval_s}
                res = results.setdefault(name, {"seeds": [], "weights": {"sim": w_sim, "real": w_real}})
                res["seeds"].append(rec)
                res["summary"] = summarize(res["seeds"])
                print(f"{name} seed {seed}: success {rec['checkpoints']}, loss {losses[0]:.2f} -> "
                      f"{losses[-1]:.2f}, {rate:.0f} steps/s, eval {sum(eval_s):.0f} s", flush=True)
                (out / "results.json").write_text(json.dumps(
                    {"args": vars(args), "shift": shift.to_dict(), "task_kwargs": json_ready(task_kwargs),
                     "eval_seeds": [EVAL_SEED, EVAL_SEED + args.eval_episodes - 1], "results": results}, indent=1))
                (out / "results.md").write_text(markdown(results))
    finally:
        env.close()
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
