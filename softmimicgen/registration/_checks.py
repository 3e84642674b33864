"""Input validation shared by the registration fitters (clear ``ValueError`` messages, no silent broadcasting)."""

from __future__ import annotations

import numpy as np

#: Point sets whose extent is below this many metres are treated as "all points identical".
MIN_EXTENT_M = 1e-9


def as_points(points: object, name: str, min_points: int = 1) -> np.ndarray:
    """Return ``points`` as a float64 ``(N, 3)`` array, or raise ``ValueError`` naming the problem.

    Checks the shape, finiteness (no NaN/inf), the number of points and (for ``min_points > 1``) that the points
    are not all identical.
    """
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric (N, 3) array: {exc}") from exc
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    if len(arr) < min_points:
        raise ValueError(f"{name} needs at least {min_points} points, got {len(arr)}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr).all(axis=1)))
        raise ValueError(f"{name} contains NaN or inf ({bad} of {len(arr)} points)")
    if min_points > 1 and np.ptp(arr, axis=0).max() <= MIN_EXTENT_M:
        raise ValueError(f"{name}: all {len(arr)} points are identical (extent <= {MIN_EXTENT_M} m)")
    return arr


def as_query(points: object, name: str = "points") -> tuple[np.ndarray, bool]:
    """Return query points as ``(K, 3)`` float64 plus whether the input was a single ``(3,)`` point."""
    arr = np.asarray(points, dtype=np.float64)
    single = arr.shape == (3,)
    if single:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (K, 3) or (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr, single


def as_weights(weights: object, n: int, name: str = "weights") -> np.ndarray:
    """Return per-point weights as a positive finite ``(n,)`` float64 array (``None`` -> uniform ``1/n``)."""
    if weights is None:
        return np.full(n, 1.0 / n)
    arr = np.asarray(weights, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be finite and > 0")
    return arr


def as_axis_coefs(value: float | tuple[float, float, float] | np.ndarray, name: str) -> np.ndarray:
    """Return a per-axis coefficient (scalar or three values) as a non-negative ``(3,)`` array."""
    arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (3,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return arr
