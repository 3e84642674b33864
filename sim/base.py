"""The task interface between the simulation and the generator.

Every task environment subclasses :class:`TaskEnv`. The generator (``softmimicgen.generator``) talks to a task only
through the members below. Conventions:

* Frames: all poses are 4x4 homogeneous matrices in the **world** frame, metres.
* End-effector ("eef") frame: the tool frame of the arm (for the Franka, the frame between the finger pads, z along
  the approach direction). ``grasp_offset(arm)`` is the vector from the wrist frame origin to the grasp point,
  expressed in the eef frame (metres); zero when the eef frame already sits at the grasp point.
* Gripper command: a float in [0, 1]; 0 = open, 1 = closed.
* Action (one vector per control step, float32): for each arm in ``arms`` order,
  ``[position (3, world, m), rotation 6D (first two columns of R, world) (6), gripper (1)]`` - an **absolute**
  end-effector target. ``target_to_action`` / ``action_to_target`` convert.
* Control rate: ``fps`` Hz (integer); each ``step`` advances ``1 / fps`` s of simulated time.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from .spec import TaskSpec

DISTRIBUTIONS = ("source", "target")


def rot6d_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """(3,3) rotation -> (6,) first two columns, column-major ``[c0, c1]``."""
    return np.concatenate([rotation[:, 0], rotation[:, 1]])


def matrix_from_rot6d(rot6d: np.ndarray) -> np.ndarray:
    """(6,) -> (3,3) proper rotation by Gram-Schmidt on the two columns."""
    a, b = np.asarray(rot6d[:3], float), np.asarray(rot6d[3:6], float)
    c0 = a / max(np.linalg.norm(a), 1e-12)
    b = b - c0 * (c0 @ b)
    c1 = b / max(np.linalg.norm(b), 1e-12)
    return np.stack([c0, c1, np.cross(c0, c1)], axis=1)


class TaskEnv(ABC):
    """A MuJoCo task scene with a robot, objects, a controller, cameras and a success predicate."""

    #: registry name, e.g. ``"franka_rope"``
    name: str
    #: control rate in Hz
    fps: int = 20
    #: end-effector names, e.g. ``("arm",)``
    arms: tuple[str, ...]
    #: object names accepted by ``object_nodes`` / ``object_pose``
    objects: tuple[str, ...]
    #: the declarative subtask spec
    task_spec: TaskSpec
    #: episode step limit used by the demonstrator, the gym env and the generator
    max_episode_steps: int
    #: ``"attach"`` (attach-on-close equality) or ``"pinch"`` (physical friction grasp)
    grasp_mode: str = "attach"

    # --- episode -------------------------------------------------------------------------------------------------
    @abstractmethod
    def reset(self, seed: int, distribution: str = "source") -> dict[str, np.ndarray]:
        """Reset deterministically from ``seed`` in ``"source"`` (narrow D) or ``"target"`` (wide D'); returns obs."""

    @abstractmethod
    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """Apply one absolute end-effector action (see module doc) for 1/fps s; returns the observation."""

    @abstractmethod
    def observation(self) -> dict[str, np.ndarray]:
        """Observation dict keyed like the dataset features (``observation.state``, ``observation.environment_state``,
        ``observation.images.<cam>``) with exact dtypes/shapes of ``features``."""

    @property
    @abstractmethod
    def features(self) -> dict[str, dict[str, Any]]:
        """LeRobot feature specs for the observation keys and ``action`` (dtype, shape, names)."""

    # --- robot ---------------------------------------------------------------------------------------------------
    @abstractmethod
    def eef_pose(self, arm: str) -> np.ndarray:
        """Current end-effector pose (4x4, world)."""

    @abstractmethod
    def grasp_offset(self, arm: str) -> np.ndarray:
        """Wrist -> grasp point (3,), eef frame, metres."""

    @abstractmethod
    def gripper(self, arm: str) -> float:
        """Current gripper opening command state in [0, 1] (0 open, 1 closed)."""

    @abstractmethod
    def target_to_action(self, targets: dict[str, np.ndarray], grippers: dict[str, float]) -> np.ndarray:
        """Absolute eef targets (4x4 world per arm) + gripper commands -> action vector."""

    @abstractmethod
    def action_to_target(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        """Inverse of ``target_to_action``."""

    # --- objects -------------------------------------------------------------------------------------------------
    @abstractmethod
    def object_nodes(self, name: str) -> np.ndarray:
        """Registration nodes (N,3), world, metres: a fixed, deterministic subset of flex vertices for deformables,
        points fixed on the body for rigid objects. Same indices at every call and every reset."""

    @abstractmethod
    def object_pose(self, name: str) -> np.ndarray:
        """An object frame (4x4, world) for MimicGen's rigid transform; for deformables a frame fitted to the nodes."""

    def object_point_cloud(self, name: str, rng: np.random.Generator, num_points: int = 200) -> np.ndarray:
        """A correspondence-free point cloud of the object (M,3), world. Default: the nodes resampled along the
        surface with 2 mm noise and shuffled. Tasks with cameras may override with depth + segmentation."""
        from scipy.spatial import cKDTree

        nodes = self.object_nodes(name)
        idx = rng.choice(len(nodes), size=num_points, replace=len(nodes) < num_points)
        pts = nodes[idx]
        if len(nodes) > 1:  # slide each sample part-way towards a neighbouring node: no 1-1 correspondence left
            _, nbr = cKDTree(nodes).query(pts, k=2)
            mix = rng.uniform(0.0, 0.5, size=(num_points, 1))
            pts = (1 - mix) * pts + mix * nodes[nbr[:, 1]]
        return pts + rng.normal(0.0, 0.002, size=pts.shape)

    # --- task ----------------------------------------------------------------------------------------------------
    @abstractmethod
    def subtask_signals(self) -> dict[str, bool]:
        """Named boolean signals used to segment source demos (e.g. ``{"grasped": True}``)."""

    @abstractmethod
    def is_success(self) -> bool:
        """Task success in the current state (the generator checks it at the end of the episode)."""

    def is_grasping(self, arm: str) -> bool | None:
        """Whether ``arm`` holds an object now, or None when the task cannot tell (the generator's grasp monitor
        then checks nothing for it)."""
        return None

    def failure_reason(self) -> str | None:
        """Optional: why the current state is a failure (e.g. ``"object_dropped"``), else None."""
        return None

    def command_closure(self, arm: str, command) -> float:
        """How closed an end-effector command is, 0 (open) .. 1 (closed); the generator's grasp monitor treats
        >= 0.5 as "closed". ``command`` is a float or a (k,) vector of the arm's declared command width. Default:
        its first component (a parallel gripper); tasks with hands override."""
        return float(np.ravel(command)[0])

    @abstractmethod
    def make_demonstrator(self, seed: int):
        """A scripted demonstrator for distribution D: ``demo = env.make_demonstrator(seed)`` after ``reset``;
        ``demo(env)`` returns the next action, or ``None`` once the demonstration is over."""

    # --- state & rendering ---------------------------------------------------------------------------------------
    @abstractmethod
    def get_state(self) -> np.ndarray:
        """Full physics state (``mjSTATE_PHYSICS`` plus controller state) as a flat float64 array."""

    @abstractmethod
    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from ``get_state`` exactly."""

    @abstractmethod
    def render(self, camera: str | None = None, width: int = 480, height: int = 360) -> np.ndarray:
        """RGB uint8 (H, W, 3) from a named camera (default: the scene camera)."""

    def metadata(self) -> dict[str, Any]:
        """Scene facts recorded in dataset metadata (grasp mode, node count, thresholds, ...)."""
        return {"task": self.name, "grasp_mode": self.grasp_mode, "fps": self.fps}

    def close(self) -> None:  # noqa: B027 - optional hook
        """Free renderers."""
