"""Waypoint trajectories: interpolation between end-effector poses, settle steps and action noise.

A :class:`Waypoints` is a sequence of absolute end-effector targets (4x4, world, metres) with one gripper command
(0 open .. 1 closed) per control step. The generator builds one per subtask: an interpolation from the last target to
the start of the warped source segment, optional fixed (settle) steps, then the warped segment itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


@dataclass
class Waypoints:
    poses: np.ndarray  # (K,4,4) world
    gripper: np.ndarray  # (K,)

    def __post_init__(self) -> None:
        self.poses = np.asarray(self.poses, float).reshape(-1, 4, 4)
        self.gripper = np.asarray(self.gripper, float).reshape(-1)
        if len(self.poses) != len(self.gripper):
            raise ValueError(f"{len(self.poses)} poses but {len(self.gripper)} gripper commands")

    def __len__(self) -> int:
        return len(self.poses)

    def then(self, other: Waypoints) -> Waypoints:
        return Waypoints(np.concatenate([self.poses, other.poses]), np.concatenate([self.gripper, other.gripper]))

    @staticmethod
    def empty() -> Waypoints:
        return Waypoints(np.zeros((0, 4, 4)), np.zeros(0))


def interpolate_poses(start: np.ndarray, end: np.ndarray, num_steps: int) -> np.ndarray:
    """``num_steps`` poses strictly after ``start`` up to and including ``end``: linear in position, slerp in rotation.

    ``num_steps == 0`` returns an empty (0,4,4) array.
    """
    if num_steps <= 0:
        return np.zeros((0, 4, 4))
    s = np.linspace(1.0 / num_steps, 1.0, num_steps)
    out = np.tile(np.eye(4), (num_steps, 1, 1))
    out[:, :3, 3] = (1 - s)[:, None] * start[:3, 3] + s[:, None] * end[:3, 3]
    rots = Rotation.from_matrix(np.stack([start[:3, :3], end[:3, :3]]))
    out[:, :3, :3] = Slerp([0.0, 1.0], rots)(s).as_matrix()
    return out


def interpolation(start: np.ndarray, end: np.ndarray, gripper: float, num_steps: int) -> Waypoints:
    """Move from ``start`` to ``end`` in ``num_steps`` steps holding the gripper command."""
    poses = interpolate_poses(start, end, num_steps)
    return Waypoints(poses, np.full(len(poses), gripper))


def hold(pose: np.ndarray, gripper: float, num_steps: int) -> Waypoints:
    """Stay at ``pose`` for ``num_steps`` steps."""
    return Waypoints(np.tile(pose, (max(num_steps, 0), 1, 1)), np.full(max(num_steps, 0), gripper))


def add_action_noise(wp: Waypoints, std: float, rng: np.random.Generator) -> Waypoints:
    """Gaussian noise on each waypoint: ``std`` metres on position and ``std`` radians of rotation (axis-angle)."""
    if std <= 0 or len(wp) == 0:
        return wp
    poses = wp.poses.copy()
    poses[:, :3, 3] += rng.normal(0.0, std, size=(len(wp), 3))
    delta = Rotation.from_rotvec(rng.normal(0.0, std, size=(len(wp), 3))).as_matrix()
    poses[:, :3, :3] = delta @ poses[:, :3, :3]
    return Waypoints(poses, wp.gripper.copy())


def pose_distance(a: np.ndarray, b: np.ndarray, rot_weight: float = 0.1) -> float:
    """MimicGen-style pose distance: position distance (m) + ``rot_weight`` x rotation angle (rad)."""
    dp = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    r = a[:3, :3].T @ b[:3, :3]
    angle = float(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)))
    return dp + rot_weight * angle
