"""Registration -> end-effector poses: warp a trajectory of world-frame gripper poses through a fitted warp ``f``.

For a pose ``(p, R)`` (wrist position in metres, rotation world <- eef) and a grasp-point offset ``d`` (wrist ->
grasp point, metres, in the eef frame)::

    q = p + R d,    R' = orth(J_f(q) R),    p' = f(q) - R' d

with ``orth(M) = U diag(1, 1, det(U V^T)) V^T`` from the SVD of ``M`` (nearest proper rotation).  Warping the grasp
point rather than the wrist keeps the fingers on the object when the warp scales.
"""

from __future__ import annotations

import numpy as np

from softmimicgen.registration.base import Warp

#: Default largest accepted condition number of ``J_f`` at a pose before it is flagged invalid.
DEFAULT_MAX_CONDITION = 10.0


def orthonormalize(mats: np.ndarray) -> np.ndarray:
    """Nearest proper rotations ``(..., 3, 3)`` to ``mats`` (SVD with the reflection fix; det is always +1)."""
    u, _, vt = np.linalg.svd(mats)
    det = np.linalg.det(u @ vt)
    u = u.copy()
    u[..., :, 2] *= np.where(det < 0, -1.0, 1.0)[..., None]
    return u @ vt


def _check_poses(poses: np.ndarray) -> np.ndarray:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ValueError(f"poses must have shape (T, 4, 4), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("poses contain NaN or inf")
    rot = arr[:, :3, :3]
    err = np.abs(np.swapaxes(rot, 1, 2) @ rot - np.eye(3)).max(initial=0.0)
    if err > 1e-5 or np.any(np.linalg.det(rot) <= 0):
        raise ValueError("poses must have proper rotation matrices (R^T R = I, det R = +1)")
    return arr


def warp_poses(
    warp: Warp,
    poses: np.ndarray,
    grasp_offset: np.ndarray | None = None,
    max_condition: float = DEFAULT_MAX_CONDITION,
) -> tuple[np.ndarray, np.ndarray]:
    """Warp world-frame end-effector poses through ``warp`` (any object with ``__call__`` and ``jacobian``).

    Args:
        warp: the registration result mapping source-scene points to new-scene points.
        poses: ``(T, 4, 4)`` homogeneous world <- eef poses of the source segment (metres).
        grasp_offset: wrist -> grasp point in the eef frame, ``(3,)`` or per pose ``(T, 3)``, metres;
            ``None`` warps the wrist itself.
        max_condition: poses where ``cond(J_f) > max_condition`` are flagged invalid.

    Returns:
        ``(warped, valid)``: ``(T, 4, 4)`` warped poses (rotations always proper) and a bool ``(T,)`` mask that is
        False where ``det J_f <= 0`` (the warp reflects), ``cond(J_f) > max_condition`` or the result is not finite.
    """
    arr = _check_poses(poses)
    if not max_condition >= 1.0:
        raise ValueError(f"max_condition must be >= 1, got {max_condition!r}")
    rot, pos = arr[:, :3, :3], arr[:, :3, 3]
    if grasp_offset is None:
        offset = np.zeros((len(arr), 3))
    else:
        offset = np.asarray(grasp_offset, dtype=np.float64)
        if offset.shape == (3,):
            offset = np.broadcast_to(offset, (len(arr), 3))
        if offset.shape != (len(arr), 3) or not np.all(np.isfinite(offset)):
            raise ValueError(f"grasp_offset must be finite with shape (3,) or ({len(arr)}, 3)")
    grasp = pos + np.einsum("tij,tj->ti", rot, offset)
    jac = np.asarray(warp.jacobian(grasp)).reshape(len(arr), 3, 3)
    mats = jac @ rot
    u, sv, vt = np.linalg.svd(mats)
    det_uv = np.linalg.det(u @ vt)
    u = u.copy()
    u[:, :, 2] *= np.where(det_uv < 0, -1.0, 1.0)[:, None]
    new_rot = u @ vt
    new_grasp = np.asarray(warp(grasp)).reshape(len(arr), 3)
    out = np.zeros_like(arr)
    out[:, :3, :3] = new_rot
    out[:, :3, 3] = new_grasp - np.einsum("tij,tj->ti", new_rot, offset)
    out[:, 3, 3] = 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = sv[:, 0] / sv[:, 2]
    valid = (np.linalg.det(jac) > 0) & (cond <= max_condition) & np.all(np.isfinite(out.reshape(len(arr), -1)), 1)
    return out, valid
