"""Small dense linear-algebra helpers for the spline solvers (LAPACK/BLAS on symmetric matrices, no extra copies)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas, lapack
from scipy.spatial.distance import pdist, squareform

from softmimicgen.registration.kernels import tps_kernel


def kernel_matrix(points: np.ndarray) -> np.ndarray:
    """Symmetric ``K[i, j] = phi(|a_i - a_j|)`` (N, N) for ``phi = r^2 log r``; the log is taken once per pair."""
    return squareform(tps_kernel(pdist(points, "sqeuclidean")))


def projected_spd(mat: np.ndarray, q1: np.ndarray, shift: float) -> np.ndarray:
    """Lower triangle (Fortran order) of ``Pi mat Pi + shift Q1 Q1^T`` with ``Pi = I - Q1 Q1^T``; ``mat`` is consumed.

    ``mat`` must be symmetric.  Uses one rank-2r update ``mat - Q1 V^T - V Q1^T`` with
    ``V = mat Q1 - Q1 (Q1^T mat Q1 + shift I) / 2``.
    """
    u = mat @ q1
    v = u - q1 @ (0.5 * (q1.T @ u) + 0.5 * shift * np.eye(q1.shape[1]))
    return blas.dsyr2k(-1.0, q1, v, beta=1.0, c=mat.T, trans=0, lower=1, overwrite_c=1)


def cholesky_lower(mat_f: np.ndarray) -> np.ndarray | None:
    """In-place Cholesky of the lower triangle of a Fortran-ordered SPD matrix; ``None`` if not positive definite."""
    factor, info = lapack.dpotrf(mat_f, lower=1, overwrite_a=1, clean=0)
    return factor if info == 0 else None


def cholesky_solve(factor: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve ``L L^T x = rhs`` for a factor from :func:`cholesky_lower` (rhs: (N,) or (N, k))."""
    x, info = lapack.dpotrs(factor, rhs, lower=1)
    if info != 0:
        raise ValueError(f"cholesky solve failed (LAPACK info {info})")
    return x
