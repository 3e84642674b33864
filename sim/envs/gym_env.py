"""Gymnasium wrapper around a :class:`~softmimicgen.sim.base.TaskEnv`, shaped the way lerobot's evaluation expects.

Observation dict (keys are what ``lerobot.envs.utils.preprocess_observation`` maps to policy features):

* ``agent_pos``: ``observation.state`` (float32),
* ``environment_state``: ``observation.environment_state`` (float32), when the task has it,
* ``pixels``: ``{camera: (H, W, 3) uint8}`` for the enabled cameras (``observation.images.<camera>``).

Reward is 1.0 on success, else 0.0; the episode terminates on success and is truncated after
``max_episode_steps`` control steps. ``info["is_success"]`` holds the task's success predicate.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..base import DISTRIBUTIONS, TaskEnv
from ..registry import TASKS

IMAGE_PREFIX = "observation.images."

def gym_id(task: str) -> str:
    """The gym id of a registered task: ``"franka_cube_stack"`` -> ``"softmimicgen/FrankaCubeStack-v0"``."""
    return "softmimicgen/" + "".join(part.capitalize() for part in task.split("_")) + "-v0"


#: task registry name -> gym id, one per task module in ``sim/tasks`` (registered at import of
#: ``softmimicgen.sim.envs``)
GYM_IDS: dict[str, str] = {task: gym_id(task) for task in TASKS}
#: generic id: ``gym.make(GENERIC_GYM_ID, task="<registered task name>")``
GENERIC_GYM_ID = "softmimicgen/Task-v0"


def make_task_env(task: str | TaskEnv, **task_kwargs: Any) -> TaskEnv:
    """Resolve ``task`` into a TaskEnv: an instance (returned as is) or a name in the task registry
    (``softmimicgen.sim.registry.make_task``).

    Names only: a ``"module:Callable"`` string is refused (``ValueError``), so an env config (a lerobot
    ``train_config.json``, ``--env.task``) can never import and call code. Third-party tasks register themselves by
    import or through the ``softmimicgen.tasks`` entry-point group (see :mod:`softmimicgen.sim.registry`).
    """
    if isinstance(task, TaskEnv):
        return task
    from ..registry import make_task

    return make_task(task, **task_kwargs)


def _box(feature: dict[str, Any]) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=tuple(feature["shape"]), dtype=np.float32)


def action_space_for(task: TaskEnv) -> spaces.Box:
    """Bounds of the absolute end-effector action (see ``sim/base.py``): per arm position +-2 m (world), rotation
    6D in [-1, 1], gripper in [0, 1]. Tasks with another layout get an unbounded box."""
    dim = int(task.features["action"]["shape"][0])
    n_arms = len(task.arms)
    if dim != 10 * n_arms:
        return spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
    low = np.tile(np.r_[[-2.0] * 3, [-1.0] * 6, [0.0]], n_arms).astype(np.float32)
    high = np.tile(np.r_[[2.0] * 3, [1.0] * 6, [1.0]], n_arms).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


class SoftMimicGenGymEnv(gym.Env):
    """A SoftMimicGen task as a gymnasium env.

    Args:
        task: a TaskEnv or a task registry name (``"franka_rope"``); module paths are refused.
        distribution: initial-state distribution for ``reset``: ``"target"`` (D', evaluation) or ``"source"`` (D).
        cameras: cameras put under ``pixels``; ``None`` = all cameras in the task's features, ``()`` = none.
        image_size: side (px) of rendered camera images when the task's observation has no image for a camera.
        episode_length: episode limit in control steps (default: the task's ``max_episode_steps``).
        render_mode: only ``"rgb_array"``.
        render_camera: camera for ``render()`` (default: the task's scene camera); ``render_size`` is (W, H) px.
        task_kwargs: passed to the task constructor when ``task`` is a name.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task: str | TaskEnv = "franka_rope",
        distribution: str = "target",
        cameras: Sequence[str] | None = None,
        image_size: int = 84,
        episode_length: int | None = None,
        render_mode: str | None = "rgb_array",
        render_camera: str | None = None,
        render_size: tuple[int, int] = (256, 256),
        task_kwargs: dict[str, Any] | None = None,
    ):
        if distribution not in DISTRIBUTIONS:
            raise ValueError(f"distribution must be one of {DISTRIBUTIONS}, got {distribution!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.task_env = make_task_env(task, **(task_kwargs or {}))
        self.distribution = distribution
        self.render_mode = render_mode
        self.render_camera = render_camera
        self.render_size = tuple(render_size)
        self.image_size = int(image_size)
        feats = self.task_env.features
        task_cams = [k[len(IMAGE_PREFIX) :] for k in feats if k.startswith(IMAGE_PREFIX)]
        self.cameras = tuple(task_cams if cameras is None else cameras)
        self._max_episode_steps = int(episode_length or self.task_env.max_episode_steps)
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": int(self.task_env.fps)}

        obs_spaces: dict[str, spaces.Space] = {"agent_pos": _box(feats["observation.state"])}
        if "observation.environment_state" in feats:
            obs_spaces["environment_state"] = _box(feats["observation.environment_state"])
        if self.cameras:
            obs_spaces["pixels"] = spaces.Dict(
                {cam: spaces.Box(0, 255, shape=self._image_shape(cam), dtype=np.uint8) for cam in self.cameras}
            )
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = action_space_for(self.task_env)
        self._steps = 0
        self._last_obs: dict[str, np.ndarray] | None = None

    # --- helpers ---------------------------------------------------------------------------------------------
    def _image_shape(self, cam: str) -> tuple[int, int, int]:
        feat = self.task_env.features.get(IMAGE_PREFIX + cam)
        if feat is not None:
            return tuple(int(s) for s in feat["shape"])  # type: ignore[return-value]
        return (self.image_size, self.image_size, 3)

    def _convert(self, task_obs: dict[str, np.ndarray]) -> dict[str, Any]:
        obs: dict[str, Any] = {"agent_pos": np.asarray(task_obs["observation.state"], dtype=np.float32)}
        if "environment_state" in self.observation_space.spaces:
            obs["environment_state"] = np.asarray(task_obs["observation.environment_state"], dtype=np.float32)
        if self.cameras:
            pixels = {}
            for cam in self.cameras:
                img = task_obs.get(IMAGE_PREFIX + cam)
                if img is None:
                    h, w, _ = self._image_shape(cam)
                    img = self.task_env.render(cam, w, h)
                pixels[cam] = np.ascontiguousarray(img, dtype=np.uint8)
            obs["pixels"] = pixels
        return obs

    @property
    def task(self) -> str:
        """The task's registry name (lerobot's vector-env helpers query ``task`` / ``task_description``)."""
        return str(self.task_env.name)

    @property
    def task_description(self) -> str:
        """Natural-language task string (lerobot passes it to language-conditioned policies)."""
        return str(getattr(self.task_env, "description", None) or self.task_env.name.replace("_", " "))

    # --- gym API ---------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the task from ``seed`` (``TaskEnv.reset(seed, distribution)``); without a seed one is drawn from
        the env's RNG. ``options["distribution"]`` overrides the distribution for this episode."""
        super().reset(seed=seed)
        task_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        distribution = (options or {}).get("distribution", self.distribution)
        self._steps = 0
        self._last_obs = self.task_env.reset(task_seed, distribution)
        return self._convert(self._last_obs), {"is_success": False, "task_seed": task_seed}

    def step(self, action: np.ndarray):
        self._last_obs = self.task_env.step(np.asarray(action, dtype=np.float32))
        self._steps += 1
        success = bool(self.task_env.is_success())
        truncated = self._steps >= self._max_episode_steps and not success
        info = {"is_success": success}
        return self._convert(self._last_obs), float(success), success, truncated, info

    def render(self) -> np.ndarray:
        """RGB uint8 (H, W, 3) of the render camera."""
        w, h = self.render_size
        return self.task_env.render(self.render_camera, w, h)

    def close(self) -> None:
        self.task_env.close()


def register_gym_envs() -> None:
    """Register the SoftMimicGen gym ids (idempotent)."""
    entry = "softmimicgen.sim.envs.gym_env:SoftMimicGenGymEnv"
    for task, gym_id in GYM_IDS.items():
        if gym_id not in gym.registry:
            gym.register(id=gym_id, entry_point=entry, kwargs={"task": task}, disable_env_checker=True)
    if GENERIC_GYM_ID not in gym.registry:
        gym.register(id=GENERIC_GYM_ID, entry_point=entry, disable_env_checker=True)
