"""lerobot env plugin: ``--env.type=softmimicgen --env.task=<task name>``.

Register it by importing this module. The lerobot CLIs find it by themselves through the installed
``lerobot_env_softmimicgen`` distribution (``plugins/``, installed by ``make install``); without it, pass
``--env.discover_packages_path=softmimicgen.lerobot_plugin`` (which also registers the BC-RNN-GMM policy).
Features are read from the task itself (``TaskEnv.features``) when not given, so any task built by
``softmimicgen.sim.registry.make_task`` works without a table here. Tasks come from the registry only: a
``"module:Callable"`` task (e.g. in a downloaded ``train_config.json``) is refused, never imported.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from .gym_env import GENERIC_GYM_ID, GYM_IDS, IMAGE_PREFIX, make_task_env, register_gym_envs


def env_features_from_task(
    task_features: dict[str, dict[str, Any]], cameras: list[str] | None, image_size: int
) -> tuple[dict[str, PolicyFeature], dict[str, str]]:
    """lerobot env ``features`` (gym-side keys) and ``features_map`` (gym key -> policy key) from task features."""
    features = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=tuple(task_features["action"]["shape"]))}
    features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
    features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=tuple(task_features[OBS_STATE]["shape"]))
    if OBS_ENV_STATE in task_features:
        features["environment_state"] = PolicyFeature(
            type=FeatureType.ENV, shape=tuple(task_features[OBS_ENV_STATE]["shape"])
        )
        features_map["environment_state"] = OBS_ENV_STATE
    task_cams = [k[len(IMAGE_PREFIX) :] for k in task_features if k.startswith(IMAGE_PREFIX)]
    for cam in task_cams if cameras is None else cameras:
        feat = task_features.get(IMAGE_PREFIX + cam)
        shape = tuple(feat["shape"]) if feat is not None else (image_size, image_size, 3)
        features[f"pixels/{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=shape)
        features_map[f"pixels/{cam}"] = f"{OBS_IMAGES}.{cam}"
    return features, features_map


@EnvConfig.register_subclass("softmimicgen")
@dataclass
class SoftMimicGenEnvConfig(EnvConfig):
    """SoftMimicGen task for ``lerobot-eval`` / ``lerobot-train --env.type=softmimicgen``.

    Attributes:
        task: task registry name (``franka_rope``, ``franka_towel``, ``franka_jenga``, ``franka_cube_stack``,
            ``toy_reach``, or a third-party task registered by import or the ``softmimicgen.tasks`` entry points).
        fps: control rate (Hz); 0 = read from the task.
        episode_length: step limit; 0 = the task's ``max_episode_steps``.
        distribution: ``target`` (D', the evaluation distribution) or ``source`` (D).
        cameras: comma-separated cameras fed as ``pixels``; ``"all"`` = the task's cameras, ``"none"`` = none
            (state-only policies).
        image_size: camera image side (px) when the task has no image feature for a camera.
        task_kwargs: extra constructor arguments for the task.
    """

    task: str | None = "franka_rope"
    fps: int = 0
    episode_length: int = 0
    distribution: str = "target"
    cameras: str = "all"
    image_size: int = 84
    render_size: int = 256
    task_kwargs: dict[str, Any] = field(default_factory=dict)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.features and self.features_map and self.fps:
            return
        task = make_task_env(self.task, **self.task_kwargs)
        try:
            feats, fmap = env_features_from_task(task.features, self._camera_list(), self.image_size)
            self.fps = self.fps or int(task.fps)
            self.episode_length = self.episode_length or int(task.max_episode_steps)
        finally:
            task.close()
        self.features = self.features or feats
        self.features_map = self.features_map or fmap

    def _camera_list(self) -> list[str] | None:
        if self.cameras == "all":
            return None
        if self.cameras.strip().lower() in ("", "none"):
            return []
        return [c.strip() for c in self.cameras.split(",") if c.strip()]

    @property
    def package_name(self) -> str:
        return "softmimicgen.sim.envs"

    @property
    def gym_id(self) -> str:
        return GYM_IDS.get(self.task, GENERIC_GYM_ID)

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "distribution": self.distribution,
            "cameras": self._camera_list(),
            "image_size": self.image_size,
            "episode_length": self.episode_length or None,
            "render_size": (self.render_size, self.render_size),
            "task_kwargs": dict(self.task_kwargs),
        }

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        register_gym_envs()
        return super().create_envs(n_envs=n_envs, use_async_envs=use_async_envs)
