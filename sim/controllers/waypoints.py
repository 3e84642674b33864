"""Waypoint trajectories for scripted demonstrators: smooth (minimum-jerk timed) moves between tool poses.

A :class:`WaypointScript` is a list of segments ``(pose 4x4 world, gripper in [0,1], steps)``; each segment moves
from the previous pose to its pose in ``steps`` control steps (position: straight line; rotation: slerp), with the
gripper command switched at the start of the segment. Calling the script with an env returns the next absolute
action, then ``None`` when it is done.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def min_jerk(t: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling s(t) on [0, 1]."""
    t = np.clip(t, 0.0, 1.0)
    return 10 * t**3 - 15 * t**4 + 6 * t**5


def down_pose(pos: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """Tool pose (4x4, world) at ``pos`` (metres) pointing straight down, rotated by ``yaw`` (radians) about world z.
    The fingers travel along the tool y axis, heading ``yaw - pi/2`` (world y for ``yaw = 0``)."""
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = rz @ np.diag([1.0, -1.0, -1.0])
    pose[:3, 3] = pos
    return pose


@dataclass
class Segment:
    pose: np.ndarray  # 4x4 world target at the end of the segment
    gripper: float  # command during the segment
    steps: int  # control steps


class WaypointScript:
    """Executes segments from the start pose; ``__call__(env) -> action | None``.

    Args:
        start: start tool pose (4x4, world).
        segments: the moves.
        to_action: ``(pose, gripper) -> action`` (e.g. a bound ``env.target_to_action`` wrapper).
        hook: optional ``(env, segment_index) -> None`` called when a segment starts (for closed-loop adjustments).
    """

    def __init__(self, start: np.ndarray, segments: list[Segment],
                 to_action: Callable[[np.ndarray, float], np.ndarray]) -> None:
        self.segments = segments
        self.to_action = to_action
        self._plan: list[tuple[np.ndarray, float]] = []
        prev = np.asarray(start, float)
        for seg in segments:
            rots = Rotation.from_matrix(np.stack([prev[:3, :3], seg.pose[:3, :3]]))
            slerp = Slerp([0.0, 1.0], rots)
            for k in range(1, seg.steps + 1):
                s = float(min_jerk(np.array(k / seg.steps)))
                pose = np.eye(4)
                pose[:3, 3] = (1 - s) * prev[:3, 3] + s * seg.pose[:3, 3]
                pose[:3, :3] = slerp([s]).as_matrix()[0]
                self._plan.append((pose, seg.gripper))
            prev = seg.pose
        self._index = 0

    def __len__(self) -> int:
        return len(self._plan)

    def __call__(self, env=None) -> np.ndarray | None:
        if self._index >= len(self._plan):
            return None
        pose, gripper = self._plan[self._index]
        self._index += 1
        return self.to_action(pose, gripper)


class MultiArmScript:
    """Per-arm waypoint scripts run side by side: ``__call__(env) -> action | None``; an arm whose script is done
    holds its last target until every script is done."""

    def __init__(self, env, segments: dict[str, list[Segment]]) -> None:
        unknown = set(segments) - set(env.arms)
        if unknown:
            raise ValueError(f"unknown arms {sorted(unknown)}; arms are {env.arms}")
        self.env = env
        self._plans = {a: WaypointScript(env.eef_pose(a), segments.get(a, []), lambda p, g: (p, g))
                       for a in env.arms}
        self._last = {a: (env.eef_pose(a), env.gripper(a)) for a in env.arms}
        self.length = max(len(p) for p in self._plans.values())
        self._index = 0

    def __len__(self) -> int:
        return self.length

    def __call__(self, env=None) -> np.ndarray | None:
        if self._index >= self.length:
            return None
        self._index += 1
        for arm, plan in self._plans.items():
            step = plan()
            if step is not None:
                self._last[arm] = step
        return self.env.target_to_action({a: p for a, (p, _) in self._last.items()},
                                         {a: g for a, (_, g) in self._last.items()})
