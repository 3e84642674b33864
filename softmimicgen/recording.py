"""Record episodes from a task env into frames, and scripted source demonstrations into a LeRobotDataset."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from softmimicgen.datasets import DatasetWriter, datagen_frame, dataset_features, env_sidecar


def make_frame(env, action: np.ndarray, scene_seed: int, with_datagen: bool = True,
               observation: dict[str, Any] | None = None) -> dict[str, Any]:
    """One dataset frame: the observation *before* ``action`` is applied, the action and the datagen features.

    ``observation``: that observation if the caller has it already (what the last ``reset``/``step`` returned, with
    the state unchanged since), so cameras are not rendered twice per step."""
    frame = dict(env.observation() if observation is None else observation)
    frame["action"] = np.asarray(action, np.float32)
    if with_datagen:
        targets, grippers = env.action_to_target(action)
        frame.update(datagen_frame(env, targets, grippers, scene_seed))
    return frame


def task_description(env) -> str:
    """The natural-language task string stored with each frame (LeRobot's ``task``)."""
    return getattr(env, "description", None) or env.name.replace("_", " ")


@dataclass
class RecordResult:
    output: Path
    num_demos: int
    seeds: list[int]
    failed_seeds: list[int]
    wall_s: float


def record_source(
    task: str,
    output: str | Path,
    num_demos: int = 3,
    seed: int = 0,
    cameras: bool = True,
    image_size: int = 84,
    overwrite: bool = False,
    max_tries_factor: int = 3,
    show_progress: bool = True,
    action_space: str = "eef",
    grasp_mode: str | None = None,
    task_kwargs: dict[str, Any] | None = None,
) -> RecordResult:
    """Record ``num_demos`` successful scripted demonstrations in the source distribution D.

    Scene seeds are ``seed, seed + 1, ...``; a demonstration that fails its task is skipped (and reported), up to
    ``max_tries_factor * num_demos`` tries. Writes a LeRobotDataset with datagen features at ``output``.
    ``action_space="joint"`` records the joint-position targets the IK produced as ``action`` (what real robot
    datasets carry) instead of absolute end-effector poses; the datagen features are the same either way.
    ``grasp_mode`` (``"attach"`` | ``"pinch"``; ``None`` = the task's ``default_grasp_mode``) builds the task with that
    grasp; the mode used is stored in the dataset's metadata (``meta/softmimicgen.json``: ``grasp_mode``), and
    ``generate`` refuses to use the source with another mode. ``task_kwargs``: further task-constructor arguments
    (e.g. ``{"settle": "creep"}`` for ``franka_jenga``'s demonstrator), stored in the sidecar as ``task_kwargs``;
    the keys this function sets itself (cameras, image size, action space, grasp mode) are refused.
    """
    from softmimicgen.config import grasp_mode_kwargs
    from softmimicgen.datasets import DatasetError, check_output_location
    from softmimicgen.sim.registry import make_task

    if isinstance(num_demos, bool) or not isinstance(num_demos, int) or num_demos < 1:
        raise ValueError(f"--num_demos must be an integer >= 1, got {num_demos!r}")
    if isinstance(image_size, bool) or not isinstance(image_size, int) or image_size < 1:
        raise ValueError(f"--image_size must be an integer >= 1 (pixels), got {image_size!r}")
    if action_space not in ("eef", "joint"):
        raise ValueError(f"--action_space must be eef or joint, got {action_space!r}")
    output = Path(output)
    check_output_location(output)
    if output.exists() and not overwrite:  # before building the task: refusals are instant
        raise DatasetError(f"output {output} already exists (pass --overwrite to replace it)")
    grasp = grasp_mode_kwargs(task, grasp_mode)  # unknown task / mode: one line before anything is written
    task_kwargs = dict(task_kwargs or {})
    if task_kwargs:
        from softmimicgen.run import check_task_kwargs

        check_task_kwargs(task, task_kwargs)  # unknown or reserved keys: one line (ConfigError is a ValueError)
    extra = {"action_space": action_space} if action_space != "eef" else {}
    try:
        env = make_task(task, **camera_kwargs(cameras, image_size), **extra, **grasp, **task_kwargs)
    except TypeError as e:
        if task_kwargs:
            raise ValueError(f"--task_kwargs rejected by task {task!r}: {e}") from e
        raise ValueError(f"--action_space={action_space}: task {task!r} has no joint action space") from e
    t0 = time.perf_counter()
    seeds: list[int] = []
    failed: list[int] = []
    env.reset(seed, "source")
    sidecar = {**env_sidecar(env), "kind": "source", "recorded_by": "scripted_demonstrator", "base_seed": seed,
               "grasp_mode": env.grasp_mode, **({"task_kwargs": task_kwargs} if task_kwargs else {})}
    writer = DatasetWriter(output, env.fps, dataset_features(env), sidecar=sidecar, overwrite=overwrite)
    with writer, tqdm(total=num_demos, desc=f"record {task}", unit="demo", disable=not show_progress) as bar:
        s = seed
        while len(seeds) < num_demos and s < seed + max_tries_factor * num_demos:
            frames = record_scripted_episode(env, s)
            if frames is not None:
                writer.write_episode(frames, task_description(env), {"seed": s, "kind": "source"})
                seeds.append(s)
                bar.update(1)
            else:
                failed.append(s)
            s += 1
        if len(seeds) < num_demos:
            raise RuntimeError(f"the scripted demonstrator succeeded on only {len(seeds)} of {s - seed} seeds")
    env.close()
    return RecordResult(output, len(seeds), seeds, failed, time.perf_counter() - t0)


def record_scripted_episode(env, seed: int) -> list[dict[str, Any]] | None:
    """Run the task's scripted demonstrator from ``reset(seed, "source")``; frames if it succeeded, else None."""
    env.reset(seed, "source")
    demo = env.make_demonstrator(seed)
    frames = []
    for _ in range(env.max_episode_steps):
        action = demo(env)
        if action is None:
            break
        frames.append(make_frame(env, action, seed))
        env.step(action)
    return frames if frames and env.is_success() else None


def camera_kwargs(cameras: bool, image_size: int) -> dict[str, Any]:
    """Task-constructor arguments for cameras on (scene + wrist at ``image_size``) or off."""
    return {"cameras": ("scene", "wrist") if cameras else (), "image_size": (image_size, image_size)}
