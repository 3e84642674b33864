"""The thin-plate kernel ``phi(r) = r^2 log r`` evaluated from squared distances (vectorised, safe at r = 0)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist


def sq_dists(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances ``|x_k - y_n|^2`` in m^2, shape ``(K, N)`` (exact, no expansion cancellation)."""
    return cdist(x, y, "sqeuclidean")


def tps_kernel(d2: np.ndarray) -> np.ndarray:
    """``phi = r^2 log r = 0.5 d2 log d2`` from squared distances ``d2`` (m^2); ``phi(0) = 0``."""
    safe = np.where(d2 > 0.0, d2, 1.0)
    return 0.5 * d2 * np.log(safe)


def tps_kernel_grad_factor(d2: np.ndarray) -> np.ndarray:
    """``phi'(r) / r = 2 log r + 1 = log d2 + 1``, so that ``grad_x phi(|x - a|) = factor * (x - a)``.

    At ``r = 0`` the gradient is 0 (``r log r -> 0``); the factor is set to 0 there.
    """
    positive = d2 > 0.0
    return np.where(positive, np.log(np.where(positive, d2, 1.0)) + 1.0, 0.0)
