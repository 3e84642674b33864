"""Synthetic towels, known smooth deformations and a gripper trajectory, for tests, benchmarks and the demo.

World frame: z up, the table top at ``z = TABLE_Z``; metres and radians.  A deformation is a callable
``phi(points (K, 3)) -> (K, 3)`` with ``phi.jacobian(points) -> (K, 3, 3)``, so it can be passed to
:func:`softmimicgen.warp.warp_poses` to get ground-truth warped poses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

TABLE_Z = 0.02
TOWEL_CENTER = np.array([0.5, 0.0, TABLE_Z])
#: Wrist -> grasp point (fingertip centre) in the eef frame (eef z points out of the fingers), metres.
GRASP_OFFSET = np.array([0.0, 0.0, 0.1])


def towel_nodes(n: int = 15, size: float = 0.3, center: np.ndarray = TOWEL_CENTER) -> np.ndarray:
    """``n x n`` grid of nodes of a flat square towel of side ``size`` (m), row-major, shape ``(n*n, 3)``."""
    s = np.linspace(-size / 2, size / 2, n)
    gx, gy = np.meshgrid(s, s, indexing="xy")
    return np.column_stack([gx.ravel(), gy.ravel(), np.zeros(n * n)]) + center


def towel_surface_samples(count: int, size: float = 0.3, seed: int = 0, center: np.ndarray = TOWEL_CENTER):
    """``count`` uniform random points on the flat towel (a resampled cloud of the same surface), ``(count, 3)``."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-size / 2, size / 2, (count, 2))
    return np.column_stack([xy, np.zeros(count)]) + center


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


@dataclass(frozen=True)
class Affine:
    """``x -> L (x - c) + c + t`` about the pivot ``c`` (m)."""

    linear: np.ndarray
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pivot: np.ndarray = field(default_factory=lambda: TOWEL_CENTER.copy())

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points) - self.pivot) @ self.linear.T + self.pivot + self.translation

    def jacobian(self, points: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.linear, (len(points), 3, 3)).copy()


@dataclass(frozen=True)
class Fold:
    """Roll the part of the towel beyond ``x_start`` (along world x, relative to the pivot) up around a cylinder.

    A point at height ``h`` above the table plane at distance ``s = x - x_start > 0`` goes to angle ``s / radius``
    on a cylinder of radius ``radius - h`` whose axis (parallel to y) is ``radius`` above the table.  It is an
    isometry of the towel (C1 at the fold line) and carries the surface normal along.
    """

    x_start: float = 0.0
    radius: float = 0.3
    pivot: np.ndarray = field(default_factory=lambda: TOWEL_CENTER.copy())

    def _parts(self, points: np.ndarray):
        rel = np.asarray(points, dtype=np.float64) - self.pivot
        s = np.maximum(rel[:, 0] - self.x_start, 0.0)
        theta = s / self.radius
        rho = self.radius - rel[:, 2]
        return rel, s, theta, rho

    def __call__(self, points: np.ndarray) -> np.ndarray:
        rel, s, theta, rho = self._parts(points)
        out = rel.copy()
        bent = s > 0
        out[bent, 0] = self.x_start + rho[bent] * np.sin(theta[bent])
        out[bent, 2] = self.radius - rho[bent] * np.cos(theta[bent])
        return out + self.pivot

    def jacobian(self, points: np.ndarray) -> np.ndarray:
        _, s, theta, rho = self._parts(points)
        jac = np.broadcast_to(np.eye(3), (len(s), 3, 3)).copy()
        bent = s > 0
        c, sn, r = np.cos(theta[bent]), np.sin(theta[bent]), rho[bent]
        # d/dx: theta' = 1/radius ; d/dz: rho' = -1
        jac[bent, 0, 0] = r * c / self.radius
        jac[bent, 0, 2] = -sn
        jac[bent, 2, 0] = r * sn / self.radius
        jac[bent, 2, 2] = c
        return jac


@dataclass(frozen=True)
class Compose:
    """Apply ``steps[0]`` first, then ``steps[1]``, ... (chain rule for the Jacobian)."""

    steps: Sequence

    def __call__(self, points: np.ndarray) -> np.ndarray:
        out = np.asarray(points, dtype=np.float64)
        for step in self.steps:
            out = step(out)
        return out

    def jacobian(self, points: np.ndarray) -> np.ndarray:
        out = np.asarray(points, dtype=np.float64)
        jac = np.broadcast_to(np.eye(3), (len(out), 3, 3)).copy()
        for step in self.steps:
            jac = step.jacobian(out) @ jac
            out = step(out)
        return jac


def yaw_move(angle_deg: float = 25.0, shift: Sequence[float] = (0.05, -0.03, 0.0)) -> Affine:
    """Rigid yaw about the towel centre plus a translation."""
    return Affine(rot_z(np.radians(angle_deg)), np.asarray(shift, dtype=np.float64))


def shear(amount: float = 0.3) -> Affine:
    """In-plane shear ``x += amount * y`` about the towel centre."""
    lin = np.eye(3)
    lin[0, 1] = amount
    return Affine(lin)


def planar_scale(factor: float = 0.7) -> Affine:
    """Scale the towel in the table plane about its centre (a smaller towel; heights unchanged)."""
    return Affine(np.diag([factor, factor, 1.0]))


def demo_deformation() -> Compose:
    """The demo's new scene: fold the far side, shear, then yaw and move the towel."""
    return Compose((Fold(), shear(0.2), yaw_move(25.0)))


def _pose(rot: np.ndarray, grasp_point: np.ndarray, offset: np.ndarray = GRASP_OFFSET) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = grasp_point - rot @ offset
    return out


def corner_fold_trajectory(nodes: np.ndarray, steps_per_phase: int = 8) -> np.ndarray:
    """Source gripper trajectory ``(T, 4, 4)`` (world <- eef): approach, grasp a corner, lift and fold it over.

    The grasp point (wrist + R GRASP_OFFSET) goes from 6 cm above the corner node with the largest x + y, down
    onto it, up 6 cm, across towards the towel centre on a 3 cm arc while tilting 30 degrees, ending 2 cm above it.
    """
    corner = nodes[np.argmax(nodes[:, 0] + nodes[:, 1])]
    opposite = nodes[np.argmin(nodes[:, 0] + nodes[:, 1])]
    down = rot_x(np.pi) @ rot_z(np.pi / 4)  # eef z points down, fingers across the diagonal
    up = np.array([0.0, 0.0, 1.0])
    lerp = np.linspace(0.0, 1.0, steps_per_phase, endpoint=False)
    poses = []
    for s in lerp:  # approach
        poses.append(_pose(down, corner + up * (0.06 * (1 - s))))
    for s in lerp:  # lift
        poses.append(_pose(down, corner + up * (0.06 * s)))
    mid_top = corner + up * 0.06
    fold_end = 0.5 * (corner + opposite) + up * 0.02
    for s in np.linspace(0.0, 1.0, 2 * steps_per_phase):  # carry over and tilt
        rot = rot_y(np.radians(30.0) * s) @ down
        arc = np.sin(np.pi * s) * 0.03
        poses.append(_pose(rot, (1 - s) * mid_top + s * fold_end + up * arc))
    return np.stack(poses)


def pose_errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pose position error (mm) and rotation angle error (degrees) between ``(T, 4, 4)`` pose stacks."""
    pos = 1000.0 * np.linalg.norm(estimate[:, :3, 3] - truth[:, :3, 3], axis=1)
    rel = np.swapaxes(estimate[:, :3, :3], 1, 2) @ truth[:, :3, :3]
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return pos, np.degrees(np.arccos(cos))
