"""``toy_reach``: a tiny MuJoCo-free :class:`TaskEnv` (a floating point-gripper reaching a goal) for fast CPU tests.

The "arm" is a kinematic point whose end-effector position follows the commanded absolute target with a first-order
lag (gain 0.5 per step, at most 3 cm per step). The object is a goal point sampled on the table; success is the
end-effector within 2 cm of the goal. It obeys the action/observation contract of ``softmimicgen.sim.base``, so
policies, the gym wrapper and the lerobot plugin can be exercised in seconds. Registered like every other task:
``make_task("toy_reach")``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..base import TaskEnv, matrix_from_rot6d, rot6d_from_matrix
from ..registry import register_task
from ..spec import SubtaskSpec, TaskSpec


@register_task("toy_reach")
class ToyReachTask(TaskEnv):
    """Reach a goal point with a kinematic point gripper (no physics engine).

    Features: ``observation.state`` (4: eef position (m, world), gripper), ``observation.environment_state``
    (3: goal position, m), optionally ``observation.images.top`` (top-down RGB, ``image_size`` px), ``action`` (10).
    """

    name = "toy_reach"
    fps = 10
    arms = ("arm",)
    objects = ("goal",)
    max_episode_steps = 30
    task_spec = TaskSpec(arms={"arm": (SubtaskSpec(name="reach", object_ref="goal", soft=False),)})

    def __init__(self, cameras: tuple[str, ...] = (), image_size: int | tuple[int, int] = 32,
                 success_radius: float = 0.02):
        """``image_size``: square image side in pixels (an ``(h, w)`` pair, as ``record_source`` passes, uses h)."""
        self.cameras = tuple(cameras)
        self.image_size = int(image_size[0] if isinstance(image_size, tuple | list) else image_size)
        self.success_radius = float(success_radius)
        self._eef = np.zeros(3)
        self._goal = np.zeros(3)
        self._grip = 0.0

    # --- episode ---------------------------------------------------------------------------------------------
    def reset(self, seed: int, distribution: str = "source") -> dict[str, np.ndarray]:
        rng = np.random.default_rng(seed)
        half = 0.05 if distribution == "source" else 0.15  # D is narrow, D' wide (m)
        self._goal = np.array([0.5 + rng.uniform(-half, half), rng.uniform(-half, half), 0.02])
        self._eef = np.array([0.4, 0.0, 0.2]) + rng.uniform(-0.01, 0.01, 3)
        self._grip = 0.0
        return self.observation()

    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        target = np.asarray(action, dtype=float)[:3]
        delta = 0.5 * (target - self._eef)
        norm = np.linalg.norm(delta)
        if norm > 0.03:
            delta *= 0.03 / norm
        self._eef = self._eef + delta
        self._grip = float(np.clip(np.asarray(action, dtype=float)[9], 0.0, 1.0))
        return self.observation()

    def observation(self) -> dict[str, np.ndarray]:
        obs = {
            "observation.state": np.concatenate([self._eef, [self._grip]]).astype(np.float32),
            "observation.environment_state": self._goal.astype(np.float32),
        }
        for cam in self.cameras:
            obs[f"observation.images.{cam}"] = self.render(cam, self.image_size, self.image_size)
        return obs

    @property
    def features(self) -> dict[str, dict[str, Any]]:
        feats: dict[str, dict[str, Any]] = {
            "observation.state": {"dtype": "float32", "shape": (4,), "names": ["x", "y", "z", "gripper"]},
            "observation.environment_state": {"dtype": "float32", "shape": (3,), "names": ["gx", "gy", "gz"]},
            "action": {
                "dtype": "float32",
                "shape": (10,),
                "names": ["x", "y", "z", "r0", "r1", "r2", "r3", "r4", "r5", "gripper"],
            },
        }
        for cam in self.cameras:
            feats[f"observation.images.{cam}"] = {
                "dtype": "image",
                "shape": (self.image_size, self.image_size, 3),
                "names": ["height", "width", "channels"],
            }
        return feats

    # --- robot -----------------------------------------------------------------------------------------------
    def eef_pose(self, arm: str) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, 3] = self._eef
        return pose

    def grasp_offset(self, arm: str) -> np.ndarray:
        return np.zeros(3)

    def gripper(self, arm: str) -> float:
        return self._grip

    def target_to_action(self, targets: dict[str, np.ndarray], grippers: dict[str, float]) -> np.ndarray:
        pose = targets["arm"]
        return np.concatenate([pose[:3, 3], rot6d_from_matrix(pose[:3, :3]), [grippers["arm"]]]).astype(np.float32)

    def action_to_target(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        pose = np.eye(4)
        pose[:3, :3] = matrix_from_rot6d(action[3:9])
        pose[:3, 3] = action[:3]
        return {"arm": pose}, {"arm": float(action[9])}

    # --- objects ---------------------------------------------------------------------------------------------
    def object_nodes(self, name: str) -> np.ndarray:
        return self._goal[None].copy()

    def object_pose(self, name: str) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, 3] = self._goal
        return pose

    # --- task ------------------------------------------------------------------------------------------------
    def subtask_signals(self) -> dict[str, bool]:
        return {"reached": self.is_success()}

    def is_success(self) -> bool:
        return bool(np.linalg.norm(self._eef - self._goal) < self.success_radius)

    def make_demonstrator(self, seed: int):
        """Scripted demo: command the goal directly, close the gripper on arrival; ends 3 steps after success."""
        state = {"after": 0}

        def demo(env: ToyReachTask) -> np.ndarray | None:
            if env.is_success():
                state["after"] += 1
                if state["after"] > 3:
                    return None
            pose = np.eye(4)
            pose[:3, 3] = env._goal
            return env.target_to_action({"arm": pose}, {"arm": 1.0 if env.is_success() else 0.0})

        return demo

    # --- state & rendering -----------------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        return np.concatenate([self._eef, self._goal, [self._grip]])

    def set_state(self, state: np.ndarray) -> None:
        self._eef, self._goal, self._grip = state[:3].copy(), state[3:6].copy(), float(state[6])

    def render(self, camera: str | None = None, width: int = 480, height: int = 360) -> np.ndarray:
        """Top-down view of the 0.4 m x 0.4 m workspace centred at (0.5, 0): goal red, gripper green/blue."""
        img = np.full((height, width, 3), 230, dtype=np.uint8)

        def px(p: np.ndarray) -> tuple[int, int]:
            u = int(np.clip((p[1] + 0.2) / 0.4 * (width - 1), 0, width - 1))
            v = int(np.clip((p[0] - 0.3) / 0.4 * (height - 1), 0, height - 1))
            return v, u

        r = max(1, min(width, height) // 16)
        eef_colour = (30, 160, 30) if self._grip < 0.5 else (30, 30, 200)
        for point, colour in ((self._goal, (220, 30, 30)), (self._eef, eef_colour)):
            v, u = px(point)
            img[max(0, v - r) : v + r + 1, max(0, u - r) : u + r + 1] = colour
        return img
