"""A stand-in "real" domain for co-training experiments: a SoftMimicGen gym env with a domain shift.

No real robot is reachable here, so ``recipes/cotrain.py`` measures co-training against a **stand-in**: the same
task seen through :class:`DomainShiftWrapper`, which no generated data comes from. The shift applied here:

* observation noise: Gaussian, ``state_noise`` on ``agent_pos`` and ``env_noise`` on ``environment_state``
  (metres / the state's own units), drawn from the episode's seed;
* control latency: every action takes effect ``latency_steps`` control steps late (the first ones repeat the
  initial hold action);
* physical / visual parameters only as far as the task's constructor exposes them (``task_kwargs`` of the env,
  e.g. a task's size or threshold arguments). Camera pose, lighting, colours, friction and stiffness shifts need
  scene-level support that the tasks do not expose yet.

It is a stand-in, not a real robot: numbers measured with it say how well co-training bridges *this* shift.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np


class DomainShiftWrapper(gym.Wrapper):
    """Observation noise and control latency around a :class:`~softmimicgen.sim.envs.gym_env.SoftMimicGenGymEnv`."""

    def __init__(self, env: gym.Env, state_noise: float = 0.0, env_noise: float = 0.0, latency_steps: int = 0):
        super().__init__(env)
        if state_noise < 0 or env_noise < 0 or latency_steps < 0:
            raise ValueError("state_noise, env_noise and latency_steps must be >= 0")
        self.state_noise, self.env_noise, self.latency_steps = float(state_noise), float(env_noise), int(latency_steps)
        self._rng = np.random.default_rng(0)
        self._queue: deque[np.ndarray] = deque()

    def _noisy(self, obs: dict[str, Any]) -> dict[str, Any]:
        out = dict(obs)
        if self.state_noise and "agent_pos" in out:
            out["agent_pos"] = (out["agent_pos"] + self._rng.normal(0, self.state_noise, out["agent_pos"].shape)
                                ).astype(np.float32)
        if self.env_noise and "environment_state" in out:
            es = out["environment_state"]
            out["environment_state"] = (es + self._rng.normal(0, self.env_noise, es.shape)).astype(np.float32)
        return out

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._rng = np.random.default_rng(None if seed is None else seed + 7919)
        task = self.env.unwrapped.task_env
        hold = task.target_to_action({a: task.eef_pose(a) for a in task.arms}, {a: task.gripper(a) for a in task.arms})
        self._queue = deque([np.asarray(hold, np.float32)] * self.latency_steps)
        return self._noisy(obs), info

    def step(self, action: np.ndarray):
        self._queue.append(np.asarray(action, np.float32))
        obs, reward, terminated, truncated, info = self.env.step(self._queue.popleft())
        return self._noisy(obs), reward, terminated, truncated, info


def make_shifted_env(task: str, state_noise: float = 0.005, env_noise: float = 0.005, latency_steps: int = 1,
                     **env_kwargs: Any) -> DomainShiftWrapper:
    """The stand-in "real" env of ``task`` (state-only observations unless ``cameras`` is given)."""
    from .gym_env import SoftMimicGenGymEnv

    env_kwargs.setdefault("cameras", ())
    return DomainShiftWrapper(SoftMimicGenGymEnv(task, **env_kwargs), state_noise, env_noise, latency_steps)
