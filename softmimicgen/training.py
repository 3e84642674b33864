"""Seeded training and evaluation of policies on SoftMimicGen datasets, and the success-rate report.

* ``record_scripted_dataset``: a small LeRobotDataset from a task's scripted demonstrator (tests, CPU smoke runs).
* ``train_command`` / ``train``: ``lerobot-train`` (``engine="lerobot"``) or the in-memory fast path
  (``engine="fast"``: ``python -m softmimicgen.fast_train``, same flags, batches, losses and checkpoints) for one
  (policy preset, seed) as a subprocess; checkpoints every ``eval_freq`` steps land in
  ``<output_dir>/checkpoints/<step>/pretrained_model``.
* ``evaluate_checkpoint``: rollouts of one checkpoint in the task env on D' (``distribution="target"``) through the
  lerobot env plugin, with fixed seeds ``eval_seed + i`` (i < n_episodes) - the same episodes for every checkpoint;
  ``EvalSpec.batch_size`` worker processes, every episode seeded by its own seed (the result does not depend on
  the batch size). ``vector_eval``: lerobot-eval's vectorised loop in this process.
* ``summarize`` (pure): per seed the best checkpoint's success, the max over seeds (the SoftMimicGen paper's number)
  and mean +- std over seeds (robomimic / MimicGen / Diffusion Policy convention).
* ``run_seeds``: all of the above for several seeds, writing ``results.json``, ``results.md`` and
  ``success_vs_step.png``.

Success rates are fractions in [0, 1] throughout (the Markdown shows percent).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

LEROBOT_PLUGIN = "softmimicgen.lerobot_plugin"


# --------------------------------------------------------------------------------------------------------------------
# datasets
# --------------------------------------------------------------------------------------------------------------------
def record_scripted_dataset(
    task: str,
    root: str | Path,
    num_episodes: int,
    *,
    repo_id: str = "local/scripted",
    seed: int = 0,
    distribution: str = "source",
    task_kwargs: dict[str, Any] | None = None,
    keep_failures: bool = False,
) -> Path:
    """Roll out ``task``'s scripted demonstrator from seeds ``seed, seed+1, ...`` and write the successful episodes
    (``num_episodes`` of them) as a LeRobotDataset at ``root`` (must not exist). Returns ``root``."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from softmimicgen.sim.envs import make_task_env

    env = make_task_env(task, **(task_kwargs or {}))
    features = {k: dict(v, shape=tuple(v["shape"])) for k, v in env.features.items()}
    ds = LeRobotDataset.create(repo_id, fps=int(env.fps), features=features, root=root, use_videos=False,
                               robot_type=env.name)
    try:
        saved, s = 0, seed
        while saved < num_episodes:
            obs = env.reset(s, distribution)
            demo = env.make_demonstrator(s)
            s += 1
            for _ in range(env.max_episode_steps):
                action = demo(env)
                if action is None:
                    break
                frame = {k: obs[k] for k in features if k != "action"}
                frame["action"] = np.asarray(action, dtype=np.float32)
                frame["task"] = env.name
                ds.add_frame(frame)
                obs = env.step(action)
            if env.is_success() or keep_failures:
                ds.save_episode()
                saved += 1
            else:
                ds.clear_episode_buffer()
            if s - seed > 20 * num_episodes + 20:
                raise RuntimeError(f"demonstrator of {task} fails too often ({saved} of {s - seed} succeeded)")
    finally:
        ds.finalize()
        env.close()
    return Path(root)


# --------------------------------------------------------------------------------------------------------------------
# training
# --------------------------------------------------------------------------------------------------------------------
@dataclass
class TrainSpec:
    """One training job: a policy preset on a dataset. ``policy_flags`` are lerobot-train flags (``--policy.*``,
    ``--batch_size``...), e.g. from ``softmimicgen.policies.presets.policy_flags``."""

    dataset_root: str
    policy_flags: list[str]
    steps: int
    eval_freq: int
    repo_id: str = "local/dataset"
    batch_size: int | None = None
    num_workers: int = 0
    extra_flags: list[str] = field(default_factory=list)
    #: ``lerobot``: lerobot-train; ``fast``: ``python -m softmimicgen.fast_train`` with the same flags (in-memory
    #: data, same batches, losses and checkpoint layout; non-video inputs only)
    engine: str = "lerobot"


def _bin(name: str) -> str:
    cand = Path(sys.executable).parent / name
    return str(cand) if cand.exists() else name


def train_command(spec: TrainSpec, seed: int, output_dir: str | Path) -> list[str]:
    """The lerobot-train command line for one seed (checkpoint every ``eval_freq`` steps, no online eval); with
    ``spec.engine == "fast"`` the same flags run ``python -m softmimicgen.fast_train``."""
    exe = [_bin("lerobot-train")] if spec.engine == "lerobot" else [sys.executable, "-m", "softmimicgen.fast_train"]
    cmd = [
        *exe,
        f"--env.discover_packages_path={LEROBOT_PLUGIN}",
        f"--dataset.repo_id={spec.repo_id}",
        f"--dataset.root={spec.dataset_root}",
        *spec.policy_flags,
        "--policy.push_to_hub=false",
        f"--steps={spec.steps}",
        f"--save_freq={spec.eval_freq}",
        f"--log_freq={max(1, min(spec.eval_freq, 200))}",
        f"--seed={seed}",
        f"--num_workers={spec.num_workers}",
        f"--output_dir={output_dir}",
        "--wandb.enable=false",
    ]
    if spec.batch_size is not None:
        cmd.append(f"--batch_size={spec.batch_size}")
    return cmd + list(spec.extra_flags)


def subprocess_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("HF_HUB_OFFLINE", "1")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("MUJOCO_GL", "egl")
    # one intra-op thread: on a shared 2-core machine torch's default thread pool made the tiny BC-RNN-GMM ~10x slower
    # (0.4 vs 3.6-4 steps/s measured); set OMP_NUM_THREADS yourself for big models on a dedicated machine
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def train(spec: TrainSpec, seed: int, output_dir: str | Path, log_file: str | Path | None = None) -> Path:
    """Run lerobot-train for one seed; returns ``output_dir``. Raises CalledProcessError with the log tail."""
    output_dir = Path(output_dir)
    if output_dir.exists():
        shutil.rmtree(output_dir)  # lerobot-train refuses an existing output_dir without --resume
    output_dir.parent.mkdir(parents=True, exist_ok=True)
    log_path = Path(log_file) if log_file else output_dir.parent / f"{output_dir.name}.log"
    with open(log_path, "w") as log:
        proc = subprocess.run(train_command(spec, seed, output_dir), stdout=log, stderr=subprocess.STDOUT,
                              env=subprocess_env())
    if proc.returncode != 0:
        tail = Path(log_path).read_text()[-3000:]
        raise subprocess.CalledProcessError(proc.returncode, spec.engine, output=tail)
    return output_dir


def list_checkpoints(output_dir: str | Path) -> list[tuple[int, Path]]:
    """(step, pretrained_model dir) of every checkpoint of a lerobot-train run, by step."""
    found = []
    for d in Path(output_dir, "checkpoints").glob("*/pretrained_model"):
        if d.parent.name.isdigit():
            found.append((int(d.parent.name), d))
    return sorted(found)


# --------------------------------------------------------------------------------------------------------------------
# evaluation
# --------------------------------------------------------------------------------------------------------------------
@dataclass
class EvalSpec:
    """Evaluation protocol: ``n_episodes`` rollouts with seeds ``eval_seed + i`` in ``task`` on ``distribution``.

    ``batch_size``: rollouts run at the same time. The built-in evaluation (:func:`evaluate_checkpoint`) runs them
    in that many worker processes, one episode at a time each, with every RNG (python, numpy, torch) re-seeded
    with the episode's seed before the episode - so every episode's result depends on its seed only, never on the
    batch size, the worker count or the order. ``eval_cli_command`` passes it as ``--eval.batch_size`` (a
    vectorised env in lerobot-eval).
    """

    task: str
    n_episodes: int = 50
    eval_seed: int = 100_000
    batch_size: int = 1
    distribution: str = "target"
    cameras: str = "all"
    task_kwargs: dict[str, Any] = field(default_factory=dict)
    policy_overrides: dict[str, Any] = field(default_factory=dict)
    #: step limit of a rollout (control steps); 0 = the task's ``max_episode_steps``
    episode_length: int = 0


def _load_for_eval(checkpoint: str | Path, spec: EvalSpec, device: str) -> tuple[Any, ...]:
    """(env config, policy, env pre/post-processors, policy pre/post-processors) as lerobot-eval builds them."""
    from lerobot.configs import PreTrainedConfig
    from lerobot.envs.factory import make_env_pre_post_processors
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    import softmimicgen.lerobot_plugin  # noqa: F401 - registers env + policy
    from softmimicgen.sim.envs.lerobot_env import SoftMimicGenEnvConfig

    env_cfg = SoftMimicGenEnvConfig(task=spec.task, distribution=spec.distribution, cameras=spec.cameras,
                                    task_kwargs=dict(spec.task_kwargs), episode_length=int(spec.episode_length))
    policy_cfg = PreTrainedConfig.from_pretrained(str(checkpoint))
    policy_cfg.pretrained_path = Path(checkpoint)
    policy_cfg.device = device
    for key, value in spec.policy_overrides.items():
        setattr(policy_cfg, key, value)
    policy = make_policy(policy_cfg, env_cfg=env_cfg)
    policy.eval()
    pre, post = make_pre_post_processors(
        policy_cfg=policy_cfg, pretrained_path=str(checkpoint),
        preprocessor_overrides={"device_processor": {"device": device}},
    )
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    return env_cfg, policy, env_pre, env_post, pre, post


def vector_eval(checkpoint: str | Path, spec: EvalSpec, *, use_async: bool = False, device: str = "cpu",
                return_episode_data: bool = False) -> dict[str, Any]:
    """What ``lerobot-eval`` does, in this process: one vector env of ``spec.batch_size`` envs (gymnasium
    SAME_STEP autoreset, lerobot's default), the global seed set once to ``eval_seed``, ``eval_policy`` over
    ``n_episodes`` seeds ``eval_seed + i``. Returns lerobot's info dict (``per_episode``, ``episodes`` when
    ``return_episode_data``)."""
    import torch
    from lerobot.envs.factory import make_env
    from lerobot.envs.utils import close_envs
    from lerobot.scripts.lerobot_eval import eval_policy
    from lerobot.utils.random_utils import set_seed

    env_cfg, policy, env_pre, env_post, pre, post = _load_for_eval(checkpoint, spec, device)
    envs = make_env(env_cfg, n_envs=spec.batch_size, use_async_envs=use_async)
    try:
        vec_env = next(iter(next(iter(envs.values())).values()))
        set_seed(spec.eval_seed)
        with torch.no_grad():
            return eval_policy(vec_env, policy, env_pre, env_post, pre, post, n_episodes=spec.n_episodes,
                               start_seed=spec.eval_seed, return_episode_data=return_episode_data)
    finally:
        close_envs(envs)


#: failure reason of a failed episode whose task gives none (``TaskEnv.failure_reason`` returned None)
UNKNOWN_FAILURE = "failed"


def _record_outcomes(gym_env: Any) -> dict[str, Any]:
    """Wrap ``gym_env.step`` (an unwrapped :class:`SoftMimicGenGymEnv`) so that the episode's last step records
    ``{"steps", "failure_reason"}`` into the returned dict before the vector env's autoreset can change the
    scene: ``failure_reason`` is None on success, else the task's ``failure_reason()`` at that step (which
    success check failed) or :data:`UNKNOWN_FAILURE`."""
    outcome: dict[str, Any] = {"steps": 0, "failure_reason": None}
    step = gym_env.step

    def recording_step(action):
        obs, reward, terminated, truncated, info = step(action)
        outcome["steps"] += 1
        if terminated or truncated:
            success = bool(info.get("is_success", False))
            reason = None if success else (gym_env.task_env.failure_reason() or UNKNOWN_FAILURE)
            outcome["failure_reason"] = reason
        return obs, reward, terminated, truncated, info

    gym_env.step = recording_step
    return outcome


def _rollout_episodes(checkpoint: str, spec: EvalSpec, seeds: list[int], device: str) -> list[dict[str, Any]]:
    """Run the episodes ``seeds`` one by one (a 1-env vector env) through lerobot's ``eval_policy``; RNGs are
    re-seeded with each episode's seed. Returns ``[{"seed", "success", "steps", "failure_reason"}]``: ``steps``
    the control steps the episode ran (the env terminates on success, truncates at the step limit),
    ``failure_reason`` None on success, else which success check failed at the last step (the task's
    ``failure_reason()``, e.g. franka_rope's ``ends_apart`` / ``rope_off_table`` / ``still_grasped`` /
    ``stuck_to_finger`` / ``gripper_not_away``) or :data:`UNKNOWN_FAILURE`."""
    import torch
    from lerobot.envs.factory import make_env
    from lerobot.envs.utils import close_envs
    from lerobot.scripts.lerobot_eval import eval_policy
    from lerobot.utils.random_utils import set_seed

    env_cfg, policy, env_pre, env_post, pre, post = _load_for_eval(checkpoint, spec, device)
    envs = make_env(env_cfg, n_envs=1)
    out: list[dict[str, Any]] = []
    try:
        vec_env = next(iter(next(iter(envs.values())).values()))
        outcome = _record_outcomes(vec_env.envs[0].unwrapped)
        for seed in seeds:
            set_seed(seed)
            outcome.update(steps=0, failure_reason=None)
            with torch.no_grad():
                info = eval_policy(vec_env, policy, env_pre, env_post, pre, post, n_episodes=1, start_seed=seed,
                                   return_episode_data=False)
            episode = info["per_episode"][0]
            success = bool(episode["success"])
            out.append({"seed": int(seed), "success": success, "steps": int(outcome["steps"]),
                        "failure_reason": None if success else (outcome["failure_reason"] or UNKNOWN_FAILURE)})
    finally:
        close_envs(envs)
    return out


def reason_counts(reasons: Iterable[str | None]) -> dict[str, int]:
    """``{"success": n, <failure reason>: n, ...}`` over episodes (None = success), most frequent first."""
    counts: dict[str, int] = {}
    for r in reasons:
        key = "success" if r is None else str(r)
        counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def _rollout_worker(args: tuple[str, EvalSpec, list[int], str]) -> list[dict[str, Any]]:
    import torch

    torch.set_num_threads(1)
    return _rollout_episodes(*args)


def evaluate_checkpoint(checkpoint: str | Path, spec: EvalSpec, device: str = "cpu") -> dict[str, Any]:
    """Roll out a saved policy (``pretrained_model`` dir) in the task env through the lerobot env plugin.

    Episodes ``eval_seed + i`` (i < n_episodes) run in ``spec.batch_size`` worker processes (in this process when
    1), each episode alone with all RNGs seeded by its seed: the result is the same for every batch size.
    Returns ``{"success_rate": float in [0, 1], "successes": [bool], "seeds": [int], "steps": [int],
    "failure_reasons": [str | None], "reason_counts": {reason: n}}`` in seed order (see
    :func:`_rollout_episodes`; ``reason_counts`` as :func:`reason_counts`).
    """
    seeds = [spec.eval_seed + i for i in range(spec.n_episodes)]
    workers = max(1, min(int(spec.batch_size), len(seeds)))
    if workers == 1:
        episodes = _rollout_episodes(str(checkpoint), spec, seeds, device)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        chunks = [seeds[w::workers] for w in range(workers)]  # interleaved: similar episode mix per worker
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            parts = pool.map(_rollout_worker, [(str(checkpoint), spec, chunk, device) for chunk in chunks])
            episodes = sorted((e for part in parts for e in part), key=lambda e: e["seed"])
    successes = [e["success"] for e in episodes]
    reasons = [e["failure_reason"] for e in episodes]
    return {
        "success_rate": float(np.mean(successes)) if successes else 0.0,
        "successes": successes,
        "seeds": [e["seed"] for e in episodes],
        "steps": [e["steps"] for e in episodes],
        "failure_reasons": reasons,
        "reason_counts": reason_counts(reasons),
    }


def eval_cli_command(checkpoint: str | Path, spec: EvalSpec, output_dir: str | Path) -> list[str]:
    """The equivalent ``lerobot-eval`` command line (writes ``<output_dir>/eval_info.json``)."""
    return [
        _bin("lerobot-eval"),
        f"--env.discover_packages_path={LEROBOT_PLUGIN}",
        "--env.type=softmimicgen",
        f"--env.task={spec.task}",
        f"--env.distribution={spec.distribution}",
        f"--env.cameras={spec.cameras}",
        f"--policy.path={checkpoint}",
        "--policy.device=cpu",
        f"--eval.n_episodes={spec.n_episodes}",
        f"--eval.batch_size={spec.batch_size}",
        *([f"--env.task_kwargs={json.dumps(spec.task_kwargs)}"] if spec.task_kwargs else []),
        *([f"--env.episode_length={spec.episode_length}"] if spec.episode_length else []),
        f"--seed={spec.eval_seed}",
        f"--output_dir={output_dir}",
        *[f"--policy.{k}={v}" for k, v in spec.policy_overrides.items()],
    ]


# --------------------------------------------------------------------------------------------------------------------
# report (pure functions)
# --------------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EvalRecord:
    """Success rate (fraction) of one checkpoint (``step``) of one training ``seed``."""

    seed: int
    step: int
    success: float


def best_per_seed(records: Iterable[EvalRecord]) -> dict[int, EvalRecord]:
    """Each seed's best checkpoint (highest success; the earliest step on ties)."""
    best: dict[int, EvalRecord] = {}
    for r in sorted(records, key=lambda r: (r.seed, r.step)):
        if r.seed not in best or r.success > best[r.seed].success:
            best[r.seed] = r
    return best


def summarize(records: Sequence[EvalRecord]) -> dict[str, Any]:
    """Report over seeds: ``per_seed`` best {seed: {step, success}}, ``max`` (paper), ``mean`` and ``std``
    (population std over seeds, ddof=0, as robomimic), ``last_mean`` (mean of the last checkpoints)."""
    best = best_per_seed(records)
    if not best:
        return {"per_seed": {}, "max": math.nan, "mean": math.nan, "std": math.nan, "last_mean": math.nan,
                "num_seeds": 0}
    values = np.array([b.success for b in best.values()])
    last: dict[int, EvalRecord] = {}
    for r in records:
        if r.seed not in last or r.step > last[r.seed].step:
            last[r.seed] = r
    return {
        "per_seed": {int(s): {"step": b.step, "success": b.success} for s, b in sorted(best.items())},
        "max": float(values.max()),
        "mean": float(values.mean()),
        "std": float(values.std()),
        "last_mean": float(np.mean([r.success for r in last.values()])),
        "num_seeds": len(best),
    }


def markdown_table(rows: dict[str, dict[str, Any]], title: str = "") -> str:
    """Markdown table of several summaries: ``rows[name] = summarize(...)``. Percent, 1 decimal."""
    lines = [f"### {title}", ""] if title else []
    lines += ["| run | max over seeds (paper) | mean ± std over seeds | best per seed (step) |",
              "|---|---|---|---|"]
    for name, s in rows.items():
        per = ", ".join(f"s{seed}: {100 * v['success']:.1f} (@{v['step']})" for seed, v in s["per_seed"].items())
        lines.append(f"| {name} | {100 * s['max']:.1f} | {100 * s['mean']:.1f} ± {100 * s['std']:.1f} | {per} |")
    return "\n".join(lines) + "\n"


def best_checkpoint_counts(results: dict[str, Any]) -> dict[int, dict[str, Any]]:
    """Per training seed, its best checkpoint (as :func:`best_per_seed`) with the rollout counts behind it:
    ``{seed: {"step", "success", "wins", "trials", "ci95": (lo, hi)}}`` (Wilson score interval, fractions)."""
    from softmimicgen.card import wilson_interval

    records = [EvalRecord(e["seed"], e["step"], e["success_rate"]) for e in results["episodes"]]
    best = best_per_seed(records)
    out: dict[int, dict[str, Any]] = {}
    for seed, rec in sorted(best.items()):
        ep = next(e for e in results["episodes"] if e["seed"] == seed and e["step"] == rec.step)
        wins, trials = int(sum(bool(x) for x in ep["successes"])), len(ep["successes"])
        out[seed] = {"step": rec.step, "success": rec.success, "wins": wins, "trials": trials,
                     "ci95": wilson_interval(wins, trials)}
    return out


def markdown_table_ci(results: dict[str, dict[str, Any]], title: str = "") -> str:
    """Markdown table of :func:`run_seeds` results with every seed's best checkpoint as ``pct [lo, hi] @step``
    (95% Wilson interval over its rollouts), the max over seeds (paper) and mean ± std (population, ddof=0)."""
    lines = [f"### {title}", ""] if title else []
    lines += ["| run | rollouts / checkpoint | success per seed, best checkpoint [95% CI] | max over seeds (paper) "
              "| mean ± std over seeds |", "|---|---|---|---|---|"]
    for name, res in results.items():
        per = best_checkpoint_counts(res)
        cells = ", ".join(f"s{seed}: {100 * v['success']:.0f} [{100 * v['ci95'][0]:.0f}, {100 * v['ci95'][1]:.0f}]"
                          f" @{v['step']}" for seed, v in per.items())
        vals = np.array([v["success"] for v in per.values()]) if per else np.array([math.nan])
        trials = sorted({v["trials"] for v in per.values()})
        lines.append(f"| {name} | {', '.join(map(str, trials))} | {cells} | {100 * vals.max():.1f} | "
                     f"{100 * vals.mean():.1f} ± {100 * vals.std():.1f} |")
    return "\n".join(lines) + "\n"


def markdown_reasons(results: dict[str, dict[str, Any]], title: str = "Outcomes per checkpoint") -> str:
    """Markdown table of every evaluated checkpoint's outcome counts (``reason_counts``: successes and which
    success check failed) and the mean episode length in control steps, for :func:`run_seeds` results (runs
    evaluated before failure reasons were recorded show ``-``)."""
    lines = [f"### {title}", "", "| run | seed | step | success | outcomes (count) | mean steps |",
             "|---|---|---|---|---|---|"]
    for name, res in results.items():
        for e in res["episodes"]:
            counts = e.get("reason_counts")
            cells = ", ".join(f"{k} {v}" for k, v in counts.items()) if counts else "-"
            steps = f"{np.mean(e['steps']):.0f}" if e.get("steps") else "-"
            lines.append(f"| {name} | {e['seed']} | {e['step']} | {100 * e['success_rate']:.0f}% | {cells} | "
                         f"{steps} |")
    return "\n".join(lines) + "\n"


def plot_seed_bars(results: dict[str, dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """Bar chart of :func:`run_seeds` results: mean over seeds (bar, ± std), every seed's best checkpoint (dots
    with 95% Wilson intervals) and the max over seeds (the paper's number, a dash). Writes a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, ax = plt.subplots(figsize=(max(4.0, 1.4 * len(names) + 1.5), 4))
    for i, name in enumerate(names):
        per = best_checkpoint_counts(results[name])
        vals = np.array([100 * v["success"] for v in per.values()])
        ax.bar(i, vals.mean(), yerr=vals.std(), color="C0" if "source" not in name else "C7", alpha=0.6,
               capsize=4)
        offsets = np.linspace(-0.2, 0.2, max(1, len(vals)))
        for off, v in zip(offsets, per.values(), strict=True):
            lo, hi = 100 * v["ci95"][0], 100 * v["ci95"][1]
            ax.errorbar(i + off, 100 * v["success"], yerr=[[100 * v["success"] - lo], [hi - 100 * v["success"]]],
                        fmt="o", color="k", ms=3, lw=0.8, capsize=2)
        ax.plot([i - 0.35, i + 0.35], [vals.max()] * 2, color="C3", lw=2)
    ax.set_xticks(range(len(names)), [n.replace(" / ", "\n") for n in names], fontsize=7)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 102)
    ax.set_title(title + "\nbar: mean ± std over seeds, dots: seeds [95% CI], red: max", fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_success(curves: dict[str, Sequence[EvalRecord]], path: str | Path, title: str = "") -> Path:
    """Success (%) vs training step, one line per (run, seed). Writes a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, records in curves.items():
        for seed in sorted({r.seed for r in records}):
            pts = sorted((r.step, r.success) for r in records if r.seed == seed)
            ax.plot([p[0] for p in pts], [100 * p[1] for p in pts], marker="o", label=f"{name} s{seed}")
    ax.set_xlabel("training step")
    ax.set_ylabel("success (%)")
    ax.set_ylim(-2, 102)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


# --------------------------------------------------------------------------------------------------------------------
# seeds
# --------------------------------------------------------------------------------------------------------------------
def run_seeds(
    name: str,
    train_spec: TrainSpec,
    eval_spec: EvalSpec,
    output_dir: str | Path,
    seeds: Sequence[int] = (0, 1, 2),
    skip_training: bool = False,
) -> dict[str, Any]:
    """Train ``train_spec`` for every seed, evaluate every checkpoint with ``eval_spec`` and write
    ``results.json`` / ``results.md`` / ``success_vs_step.png`` to ``output_dir``; returns the results dict."""
    from tqdm import tqdm

    # evaluate_checkpoint reads the device from the spec's train flags (cuda for the paper profile)
    device = next((f.split("=", 1)[1] for f in train_spec.policy_flags if f.startswith("--policy.device=")), "cpu")
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    records: list[EvalRecord] = []
    episodes: list[dict[str, Any]] = []  # per checkpoint: successes and seeds of every rollout
    for seed in seeds:
        run_dir = output_dir / f"seed{seed}"
        if not skip_training:
            train(train_spec, seed, run_dir)
        for step, ckpt in tqdm(list_checkpoints(run_dir), desc=f"{name} seed {seed} eval"):
            res = evaluate_checkpoint(ckpt, eval_spec, device=device)
            records.append(EvalRecord(seed, step, res["success_rate"]))
            episodes.append({"seed": seed, "step": step, **res})
    summary = summarize(records)
    results = {
        "name": name,
        "train": asdict(train_spec),
        "eval": asdict(eval_spec),
        "records": [asdict(r) for r in records],
        "episodes": episodes,
        "summary": summary,
    }
    (output_dir / "results.json").write_text(json.dumps(results, indent=2))
    (output_dir / "results.md").write_text(markdown_table({name: summary}, title=name) + "\n"
                                           + markdown_reasons({name: results}))
    plot_success({name: records}, output_dir / "success_vs_step.png", title=name)
    print(f"{name}: max {100 * summary['max']:.1f}%  mean {100 * summary['mean']:.1f} ± {100 * summary['std']:.1f}%")
    return results


# --------------------------------------------------------------------------------------------------------------------
# profiles
# --------------------------------------------------------------------------------------------------------------------
#: profile -> (policy -> preset name), whether to train on low-dim inputs only, and the device.
#: ``paper``: GPU scale, images (robomimic image BC-RNN-GMM, Diffusion Policy paper); ``paper_lowdim``: GPU scale,
#: state + object nodes; ``cpu``: small nets on state + object nodes (``observation.state`` +
#: ``observation.environment_state``), evaluated without rendering.
PROFILES: dict[str, dict[str, Any]] = {
    "paper": {"bc_rnn_gmm": "bc_rnn_gmm_image", "diffusion": "diffusion_paper", "lowdim": False, "device": "cuda"},
    "paper_lowdim": {"bc_rnn_gmm": "bc_rnn_gmm_lowdim", "diffusion": "diffusion_paper", "lowdim": True,
                     "device": "cuda"},
    "cpu": {"bc_rnn_gmm": "bc_rnn_gmm_tiny", "diffusion": "diffusion_tiny", "lowdim": True, "device": "cpu"},
}


def dataset_info(root: str | Path) -> dict[str, Any]:
    """``meta/info.json`` of a LeRobotDataset."""
    return json.loads(Path(root, "meta", "info.json").read_text())


def lowdim_input_features(root: str | Path) -> dict[str, dict[str, Any]]:
    """``--policy.input_features`` value restricting a policy to ``observation.state`` (+ environment state)."""
    feats = dataset_info(root)["features"]
    out = {"observation.state": {"type": "STATE", "shape": list(feats["observation.state"]["shape"])}}
    if "observation.environment_state" in feats:
        out["observation.environment_state"] = {
            "type": "ENV", "shape": list(feats["observation.environment_state"]["shape"])}
    return out


def image_input_features(root: str | Path) -> dict[str, dict[str, Any]]:
    """``--policy.input_features`` value for an image policy: ``observation.state`` and every camera, no
    ``observation.environment_state`` (simulator object nodes must not reach an image policy - the paper's
    setting). Camera shapes are channels-first, as lerobot's loader returns them."""
    feats = dataset_info(root)["features"]
    out = {"observation.state": {"type": "STATE", "shape": list(feats["observation.state"]["shape"])}}
    for key, ft in feats.items():
        if key.startswith("observation.images.") and ft.get("dtype") in ("image", "video"):
            h, w, c = ft["shape"]
            out[key] = {"type": "VISUAL", "shape": [c, h, w]}
    if len(out) == 1:
        raise ValueError(f"{root} has no camera features (observation.images.*): record with cameras for the "
                         "paper profile, or use a low-dim profile")
    return out


def make_specs(
    dataset_root: str | Path,
    task: str,
    policy: str,
    profile: str = "cpu",
    *,
    steps: int | None = None,
    eval_freq: int | None = None,
    n_episodes: int | None = None,
    eval_seed: int = 100_000,
    batch_size: int | None = None,
    device: str | None = None,
    task_kwargs: dict[str, Any] | None = None,
    engine: str | None = None,
    eval_batch_size: int = 1,
    policy_overrides: dict[str, Any] | None = None,
    episode_length: int = 0,
) -> tuple[TrainSpec, EvalSpec]:
    """Train/eval specs for ``policy`` (``bc_rnn_gmm`` | ``diffusion``) under a profile; None = the preset's value.
    ``task_kwargs`` go to the task constructor at evaluation (e.g. ``{"cameras": []}`` to skip rendering).
    ``engine``: ``fast`` | ``lerobot`` (default: fast for the low-dim profiles). ``eval_batch_size``: parallel
    rollout workers (results do not depend on it). ``policy_overrides``: policy config fields replacing the
    preset's for training (e.g. ``{"optimizer_lr_schedule": "cosine"}``). ``episode_length``: rollout step limit
    at evaluation (control steps; 0 = the task's ``max_episode_steps``)."""
    from softmimicgen.policies.presets import load_preset, policy_flags

    prof = PROFILES[profile]
    preset_name = prof[policy]
    preset = load_preset(preset_name)
    device = device or prof["device"]
    overrides: dict[str, Any] = {}
    if prof["lowdim"]:
        overrides["input_features"] = lowdim_input_features(dataset_root)
    else:
        overrides["input_features"] = image_input_features(dataset_root)
    overrides.update(policy_overrides or {})
    flags = policy_flags(preset_name, device=device, overrides=overrides)
    train_spec = TrainSpec(
        dataset_root=str(dataset_root),
        policy_flags=flags,
        steps=steps or preset.steps,
        eval_freq=eval_freq or preset.eval_freq,
        repo_id=f"local/{Path(dataset_root).name}",
        batch_size=batch_size,
        engine=engine or ("fast" if prof["lowdim"] else "lerobot"),
    )
    eval_spec = EvalSpec(
        task=task,
        n_episodes=n_episodes or preset.eval_episodes,
        eval_seed=eval_seed,
        cameras="none" if prof["lowdim"] else "all",
        batch_size=eval_batch_size,
        policy_overrides=dict(preset.eval_policy),
        task_kwargs=dict(task_kwargs or {}),
        episode_length=int(episode_length or 0),
    )
    return train_spec, eval_spec


def subset_dataset(root: str | Path, keep: int, output: str | Path) -> Path:
    """A copy of the dataset at ``root`` with only its first ``keep`` episodes (Table 2 subsets)."""
    from lerobot.datasets.dataset_tools import delete_episodes
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, output = Path(root), Path(output)
    total = dataset_info(root)["total_episodes"]
    if keep > total:
        raise ValueError(f"{root} has {total} episodes, cannot keep {keep}")
    if output.exists():
        shutil.rmtree(output)
    ds = LeRobotDataset(f"local/{root.name}", root=root)
    delete_episodes(ds, list(range(keep, total)), output_dir=output, repo_id=f"local/{output.name}")
    return output
