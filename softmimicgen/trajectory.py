"""Waypoint trajectories: interpolation between end-effector poses, settle steps and action noise.

A :class:`Waypoints` is a sequence of absolute end-effector targets (4x4, world, metres) with one end-effector
command per control step: a scalar gripper command (0 open .. 1 closed), stored ``(K,)``, or a vector of width k
(e.g. the joint targets of a dexterous hand), stored ``(K, k)``. Commands are never warped: a source segment's
commands are replayed as recorded (DexMimicGen). The generator builds one per subtask: an interpolation from the last
target to the start of the warped source segment, optional fixed (settle) steps, then the warped segment itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

#: one control step's end-effector command: a float (parallel gripper) or a (k,) vector (e.g. hand joint targets)
Command = float | np.ndarray


def command_array(command: Command | np.ndarray, num_steps: int | None = None) -> np.ndarray:
    """Commands as ``(K,)`` (width 1) or ``(K, k)``; with ``num_steps`` one command repeated that many times.

    A ``(K, 1)`` array is flattened to ``(K,)`` so scalar grippers keep one layout.
    """
    arr = np.asarray(command, float)
    if num_steps is not None:
        row = arr.reshape(-1)
        return np.full(num_steps, row[0]) if row.size == 1 else np.tile(row, (num_steps, 1))
    if arr.ndim == 2 and arr.shape[1] == 1:
        return arr.reshape(-1)
    if arr.ndim not in (1, 2):
        raise ValueError(f"commands must have shape (K,) or (K, k), got {arr.shape}")
    return arr


@dataclass
class Waypoints:
    """Absolute end-effector targets and commands, one per control step.

    Attributes:
        poses: (K, 4, 4) targets, world frame, metres.
        gripper: (K,) scalar commands (0 open .. 1 closed) or (K, k) command vectors of width k.
    """

    poses: np.ndarray
    gripper: np.ndarray

    def __post_init__(self) -> None:
        self.poses = np.asarray(self.poses, float).reshape(-1, 4, 4)
        self.gripper = command_array(self.gripper)
        if len(self.poses) != len(self.gripper):
            raise ValueError(f"{len(self.poses)} poses but {len(self.gripper)} gripper commands")

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def width(self) -> int:
        """Command width k (1 for a scalar gripper)."""
        return 1 if self.gripper.ndim == 1 else int(self.gripper.shape[1])

    def command(self, i: int) -> Command:
        """Step ``i``'s command: a float for width 1, else a (k,) copy."""
        return float(self.gripper[i]) if self.gripper.ndim == 1 else self.gripper[i].copy()

    def then(self, other: Waypoints) -> Waypoints:
        if len(self) == 0:
            return other
        if len(other) == 0:
            return self
        if self.width != other.width:
            raise ValueError(f"cannot join commands of width {self.width} and {other.width}")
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


def interpolation(start: np.ndarray, end: np.ndarray, gripper: Command, num_steps: int) -> Waypoints:
    """Move from ``start`` to ``end`` in ``num_steps`` steps holding the command ``gripper`` (float or (k,))."""
    poses = interpolate_poses(start, end, num_steps)
    return Waypoints(poses, command_array(gripper, len(poses)))


def hold(pose: np.ndarray, gripper: Command, num_steps: int) -> Waypoints:
    """Stay at ``pose`` for ``num_steps`` steps holding the command ``gripper`` (float or (k,))."""
    n = max(num_steps, 0)
    return Waypoints(np.tile(pose, (n, 1, 1)), command_array(gripper, n))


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
