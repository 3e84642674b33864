"""Bidirectional TPS-RPM: thin-plate-spline registration with unknown correspondences (lfd ``tps_rpm_bij`` style).

Deterministic annealing over ``n_iter`` steps: the correspondence variance ``sigma^2`` and the bending coefficient
``lambda`` both decrease geometrically.  Each step

1. warps the source cloud forward with ``f`` and the target cloud backward with ``g``,
2. builds soft correspondences ``exp(-(|f(x_i) - y_j|^2 + |x_i - g(y_j)|^2) / (4 sigma^2))`` with an outlier row and
   column and balances them by Sinkhorn iterations (rows sum to 1, columns to n/m, outlier bins take the rest),
3. refits ``f`` on the soft targets ``sum_j P_ij y_j / sum_j P_ij`` (weights = row mass) and ``g`` likewise.

The returned warp is ``f`` (source -> target, metres, world frame); ``warp.backward`` is ``g`` and the cost is the
symmetric sum of both objectives at the final step.  Clouds larger than ``max_points`` are first reduced by
farthest-point sampling (deterministic), so the result is a pure function of the input.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from softmimicgen.registration._checks import as_axis_coefs, as_points
from softmimicgen.registration.kernels import sq_dists
from softmimicgen.registration.tps import TPSSolver, TPSWarp


@dataclass(frozen=True)
class TPSRPMSettings:
    """Annealing schedule and robustness settings (metres; weights are normalised so each cloud sums to ~1).

    Attributes:
        n_iter: annealing steps (each fits f and g once).
        bend_init, bend_final: lambda at the first / last step (geometric in between; weights sum to ~1 per
            cloud).  A stiff start (nearly affine) avoids locking into a one-row slide under large yaws.
        var_init: correspondence variance sigma^2 at the first step (m^2).
        var_final: sigma^2 at the last step; ``None`` = 0.1 x the squared median nearest-neighbour spacing of the
            (downsampled) target cloud, clipped to [1e-6, var_init] (a full spacing^2 blurs neighbours together and
            left a 25 degree yaw ~2 cm off in the synthetic towel tests).
        rot_coef: per-axis rotation penalty of both splines.
        outlier_prior: affinity of every point to the outlier bin (compared with exp(-d^2 / 4 sigma^2)).
        outlier_frac: mass of the outlier bins as a fraction of the cloud sizes.
        sinkhorn_iters: balancing sweeps per step.
        max_points: larger clouds are reduced to this many points by farthest-point sampling.
        prealign: yaw pre-alignment inside each spline fit (see :class:`TPSSettings`).
    """

    n_iter: int = 20
    bend_init: float = 1.0
    bend_final: float = 1e-4
    var_init: float = 1e-2
    var_final: float | None = None
    rot_coef: float | tuple[float, float, float] = (1e-4, 1e-4, 1e-1)
    outlier_prior: float = 0.1
    outlier_frac: float = 1e-2
    sinkhorn_iters: int = 10
    max_points: int = 300
    prealign: bool = True

    def __post_init__(self) -> None:
        if self.n_iter < 1 or self.sinkhorn_iters < 1 or self.max_points < 4:
            raise ValueError("n_iter and sinkhorn_iters must be >= 1 and max_points >= 4")
        for name in ("bend_init", "bend_final", "var_init"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")
        if self.var_final is not None and not self.var_final > 0:
            raise ValueError("var_final must be > 0 or None")
        if not (self.outlier_prior > 0 and self.outlier_frac > 0):
            raise ValueError("outlier_prior and outlier_frac must be > 0")
        as_axis_coefs(self.rot_coef, "rot_coef")


class TPSRPMWarp(TPSWarp):
    """The forward spline ``f`` of a TPS-RPM fit, plus the backward spline and the final soft correspondences.

    Attributes:
        backward: :class:`TPSWarp` ``g`` (target -> source).
        source_points, target_points: the (downsampled) clouds that were registered.
        correspondence: ``(n, m)`` soft correspondence matrix of the last step (without outlier bins).
    """

    def __init__(self, forward: TPSWarp, backward: TPSWarp, source: np.ndarray, target: np.ndarray, corr: np.ndarray):
        terms = {k: forward.cost_terms[k] + backward.cost_terms[k] for k in ("residual", "bending", "rotation")}
        super().__init__(forward.nodes, forward.coeffs, forward.linear, forward.translation, terms)
        self.cost_terms["forward"] = forward.cost
        self.cost_terms["backward"] = backward.cost
        self.backward = backward
        self.source_points = source
        self.target_points = target
        self.correspondence = corr


def farthest_point_sample(points: np.ndarray, count: int) -> np.ndarray:
    """Indices of ``count`` points chosen by farthest-point sampling, starting at the point nearest the centroid.

    Deterministic for a given input (ties go to the lowest index).  Returns all indices if ``count >= N``.
    """
    n = len(points)
    if count >= n:
        return np.arange(n)
    chosen = np.empty(count, dtype=np.int64)
    chosen[0] = int(np.argmin(np.sum((points - points.mean(axis=0)) ** 2, axis=1)))
    dist = np.sum((points - points[chosen[0]]) ** 2, axis=1)
    for k in range(1, count):
        chosen[k] = int(np.argmax(dist))
        np.minimum(dist, np.sum((points - points[chosen[k]]) ** 2, axis=1), out=dist)
    return np.sort(chosen)


def sinkhorn_with_outliers(affinity: np.ndarray, outlier_prior: float, outlier_frac: float, iters: int) -> np.ndarray:
    """Balance an ``(n, m)`` affinity matrix with an outlier row and column; returns the ``(n, m)`` inlier part.

    Target marginals: each source row 1, each target column ``n/m``, outlier row and column ``outlier_frac * n``
    (so both sides carry ``n (1 + outlier_frac)``).  The outlier/outlier entry is ``outlier_prior * sqrt(n m)``.
    """
    n, m = affinity.shape
    full = np.empty((n + 1, m + 1))
    full[:n, :m] = affinity
    full[:n, m] = outlier_prior
    full[n, :m] = outlier_prior
    full[n, m] = outlier_prior * np.sqrt(n * m)
    row_target = np.ones(n + 1)
    row_target[n] = outlier_frac * n
    col_target = np.full(m + 1, n / m)
    col_target[m] = outlier_frac * n
    row_scale = np.ones(n + 1)
    for _ in range(iters):
        col_scale = col_target / (row_scale @ full)
        row_scale = row_target / (full @ col_scale)
    return full[:n, :m] * row_scale[:n, None] * col_scale[None, :m]


def _initial_affine(x: np.ndarray, y: np.ndarray) -> tuple[TPSWarp, TPSWarp]:
    """Forward/backward start: match centroids and the RMS radius (isotropic scale)."""
    cx, cy = x.mean(axis=0), y.mean(axis=0)
    scale = np.sqrt(np.mean(np.sum((y - cy) ** 2, 1)) / max(np.mean(np.sum((x - cx) ** 2, 1)), 1e-18))
    zeros_x, zeros_y = np.zeros_like(x), np.zeros_like(y)
    fwd = TPSWarp(x, zeros_x, scale * np.eye(3), cy - scale * cx)
    bwd = TPSWarp(y, zeros_y, np.eye(3) / scale, cx - cy / scale)
    return fwd, bwd


def _spacing_sq(points: np.ndarray) -> float:
    """Squared median nearest-neighbour distance (m^2)."""
    d2 = sq_dists(points, points)
    np.fill_diagonal(d2, np.inf)
    return float(np.median(d2.min(axis=1)))


def fit_tps_rpm(
    source_points: np.ndarray,
    target_points: np.ndarray,
    settings: TPSRPMSettings | None = None,
    **overrides,
) -> TPSRPMWarp:
    """Register two point clouds without known correspondences (bidirectional TPS-RPM).

    Args:
        source_points: ``(N, 3)`` source cloud in metres (N >= 4).
        target_points: ``(M, 3)`` target cloud in metres (M >= 4, M may differ from N).
        settings: :class:`TPSRPMSettings`; keyword overrides replace single fields.

    Returns:
        A :class:`TPSRPMWarp` (the forward spline f: source -> target) whose ``cost`` is the sum of the forward and
        backward objectives at the final annealing step.
    """
    cfg = settings if settings is not None else TPSRPMSettings()
    if overrides:
        cfg = dataclasses.replace(cfg, **overrides)
    x_all = as_points(source_points, "source_points", min_points=4)
    y_all = as_points(target_points, "target_points", min_points=4)
    x = x_all[farthest_point_sample(x_all, cfg.max_points)]
    y = y_all[farthest_point_sample(y_all, cfg.max_points)]
    n, m = len(x), len(y)
    var_final = cfg.var_final if cfg.var_final is not None else float(np.clip(0.1 * _spacing_sq(y), 1e-6, cfg.var_init))
    bends = np.geomspace(cfg.bend_init, cfg.bend_final, cfg.n_iter)
    variances = np.geomspace(cfg.var_init, var_final, cfg.n_iter)
    solver_f = TPSSolver(x, rot_coef=cfg.rot_coef, prealign=cfg.prealign)
    solver_g = TPSSolver(y, rot_coef=cfg.rot_coef, prealign=cfg.prealign)
    fwd, bwd = _initial_affine(x, y)
    corr = np.zeros((n, m))
    for bend, var in zip(bends, variances, strict=True):
        d2 = sq_dists(fwd(x), y)
        d2 += sq_dists(x, bwd(y))
        affinity = np.exp(d2 * (-0.25 / var))
        corr = sinkhorn_with_outliers(affinity, cfg.outlier_prior, cfg.outlier_frac, cfg.sinkhorn_iters) + 1e-9
        row_mass, col_mass = corr.sum(axis=1), corr.sum(axis=0)
        fwd = solver_f.fit((corr @ y) / row_mass[:, None], weights=row_mass / n, bend_coef=bend)
        bwd = solver_g.fit((corr.T @ x) / col_mass[:, None], weights=col_mass / n, bend_coef=bend)
    return TPSRPMWarp(fwd, bwd, x, y, corr)
