"""Rigid (SE(3)) registration: weighted Kabsch, and MimicGen's object-pose transform, behind the warp interface."""

from __future__ import annotations

import numpy as np

from softmimicgen.registration._checks import as_points, as_query, as_weights
from softmimicgen.registration.base import Warp


class RigidWarp(Warp):
    """``f(x) = R x + t`` (metres, world frame); the Jacobian is the constant ``R``.

    Attributes:
        rotation: (3, 3) proper rotation; translation: (3,) in metres; cost: weighted residual (m^2).
    """

    def __init__(self, rotation: np.ndarray, translation: np.ndarray, residual: float = 0.0) -> None:
        self.rotation = np.asarray(rotation, dtype=np.float64)
        self.translation = np.asarray(translation, dtype=np.float64)
        self.cost_terms = {"residual": float(residual), "bending": 0.0, "rotation": 0.0}
        self.cost = float(residual)

    @property
    def matrix(self) -> np.ndarray:
        """The homogeneous (4, 4) transform."""
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = self.rotation, self.translation
        return out

    def __call__(self, points: np.ndarray) -> np.ndarray:
        x, single = as_query(points)
        out = x @ self.rotation.T + self.translation
        return out[0] if single else out

    def jacobian(self, points: np.ndarray) -> np.ndarray:
        x, single = as_query(points)
        jac = np.broadcast_to(self.rotation, (len(x), 3, 3)).copy()
        return jac[0] if single else jac


def fit_rigid(source_points: np.ndarray, target_points: np.ndarray, weights: np.ndarray | None = None) -> RigidWarp:
    """Best rigid motion ``target ~ R source + t`` (Kabsch, known correspondences, weights default 1/N).

    Args:
        source_points, target_points: ``(N, 3)`` in metres, same order, N >= 3.
        weights: optional positive ``(N,)`` residual weights.

    Returns:
        A :class:`RigidWarp` whose ``cost`` is ``sum_i w_i |R a_i + t - b_i|^2``.  For collinear points the
        rotation about the line is not determined; the SVD's choice is returned.
    """
    a = as_points(source_points, "source_points", min_points=3)
    b = as_points(target_points, "target_points")
    if b.shape != a.shape:
        raise ValueError(f"fit_rigid needs matching point counts: source {a.shape} vs target {b.shape}")
    w = as_weights(weights, len(a))
    wn = w / w.sum()
    ca, cb = wn @ a, wn @ b
    h = ((a - ca) * wn[:, None]).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T)) or 1.0])
    rot = vt.T @ fix @ u.T
    trans = cb - rot @ ca
    residual = float(np.sum(w[:, None] * (a @ rot.T + trans - b) ** 2))
    return RigidWarp(rot, trans, residual)


def rigid_from_poses(source_object_pose: np.ndarray, new_object_pose: np.ndarray) -> RigidWarp:
    """MimicGen's object-centric transform ``x -> T_new T_src^-1 x`` as a warp (poses: world-frame (4, 4)).

    Raises ``ValueError`` for non-finite input, wrong shapes or rotations that are not proper (det +1).
    """
    mats = []
    for name, pose in (("source_object_pose", source_object_pose), ("new_object_pose", new_object_pose)):
        arr = np.asarray(pose, dtype=np.float64)
        if arr.shape != (4, 4):
            raise ValueError(f"{name} must have shape (4, 4), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} contains NaN or inf")
        rot = arr[:3, :3]
        if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) <= 0:
            raise ValueError(f"{name} rotation is not a proper rotation matrix")
        mats.append(arr)
    t_src, t_new = mats
    rel = t_new @ np.linalg.inv(t_src)
    return RigidWarp(rel[:3, :3], rel[:3, 3])
