"""Thin-plate-spline registration with known correspondences (the rapprentice/lfd ``tps_fit3`` objective).

Model (all points in one world frame, metres)::

    f(x) = A x + t + sum_n W_n phi(|x - a_n|),   phi(r) = r^2 log r,   side condition [1 a]^T W = 0

Objective, minimised over (W, A, t)::

    sum_i w_i |b_i - f(a_i)|^2  +  lambda tr(W^T K W)  +  sum_j r_j |A[:, j] - e_j|^2

``r_j`` penalises how far the image of input axis ``j`` is from ``e_j`` (default: free in the table plane, stiff
for tilting the z axis).  It makes coplanar (flat towel) and collinear (straight rope) node sets well posed.

Solver.  Let ``Q1`` be an orthonormal basis of the span of ``[1 a]`` (rank r <= 4, ``[1 a] = Q1 R1``) and ``Pi`` the
projector onto its complement (where W lives).  The optimality conditions reduce to::

    W = Phat^-1 Pi (b + D^-1 Y beta),      Phat = Pi (K + lambda D^-1) Pi + c Q1 Q1^T   (SPD)
    Y = Q1 - Khat^-1 Pi K Q1,              Khat = Pi K Pi + c Q1 Q1^T                  (SPD, source only)

plus a small ``(4 + r)`` linear system for ``(M = [t; A^T], beta)``.  With no rotation penalty ``beta = 0`` and the
fit is scipy's ``RBFInterpolator`` system with ``smoothing = lambda / w``.  The factorizations of ``Khat`` (source
only) and ``Phat`` (source, weights, lambda) are cached by :class:`TPSSolver`, so a new target costs two triangular
solves with three right-hand sides and a few ``N x 3`` products.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from softmimicgen.registration._checks import as_axis_coefs, as_points, as_query, as_weights
from softmimicgen.registration._linalg import cholesky_lower, cholesky_solve, kernel_matrix, projected_spd
from softmimicgen.registration.base import Warp
from softmimicgen.registration.kernels import sq_dists, tps_kernel, tps_kernel_grad_factor
from softmimicgen.registration.normals import NormalAugmentation

#: Singular values of the centred nodes below this fraction of the largest count as a flat direction
#: (1e-6: a 30 cm towel flat to 0.3 um is treated as exactly planar).
RANK_RTOL = 1e-6


@dataclass(frozen=True)
class TPSSettings:
    """Settings of the TPS objective (metres; one convention for every candidate so costs compare).

    Attributes:
        bend_coef: lambda, weight of the bending energy ``tr(W^T K W)`` (m^2 kernel units); 1e-5 with w = 1/N.
        rot_coef: per-input-axis penalty ``r_j`` on ``|A[:, j] - e_j|^2`` (scalar or (x, y, z)).
        weights: per-node residual weights ``w_i`` (N,), ``None`` = uniform ``1/N``.
        prealign: first fit a yaw (about world z) + translation, then the spline relative to it; the rotation
            penalty then pulls ``A`` towards that yaw instead of the identity (exact for yaw moves; without it
            lambda = 1e-5 lets the kernel part absorb half of a 25 degree yaw).
        normal_offset: if > 0 (metres), add virtual nodes this far along the source and target surface normals
            (see :mod:`softmimicgen.registration.normals`) so the warp also rotates the out-of-surface direction
            (matters for poses above a folded cloth warped from a flat one).  0 = off.
    """

    bend_coef: float = 1e-5
    rot_coef: float | tuple[float, float, float] = (1e-4, 1e-4, 1e-1)
    weights: np.ndarray | None = field(default=None, compare=False)
    prealign: bool = True
    normal_offset: float = 0.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.bend_coef) or self.bend_coef < 0:
            raise ValueError(f"bend_coef must be finite and >= 0, got {self.bend_coef!r}")
        as_axis_coefs(self.rot_coef, "rot_coef")
        if not np.isfinite(self.normal_offset) or self.normal_offset < 0:
            raise ValueError(f"normal_offset must be finite and >= 0, got {self.normal_offset!r}")


def resolve_settings(settings: TPSSettings | None, overrides: dict) -> TPSSettings:
    """``settings`` (default :class:`TPSSettings`) with keyword ``overrides`` applied (``None`` values ignored)."""
    base = settings if settings is not None else TPSSettings()
    given = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(given) - {f.name for f in dataclasses.fields(TPSSettings)}
    if unknown:
        raise TypeError(f"unknown TPS settings: {sorted(unknown)}")
    return dataclasses.replace(base, **given) if given else base


class TPSWarp(Warp):
    """A fitted thin-plate spline ``f(x) = A x + t + sum_n W_n phi(|x - a_n|)`` (metres, world frame).

    Attributes:
        nodes: ``(N, 3)`` source nodes ``a_n``; coeffs: ``(N, 3)`` kernel weights ``W``; linear: ``(3, 3)`` A;
        translation: ``(3,)`` t; cost / cost_terms: the minimised objective and its parts.
    """

    def __init__(
        self,
        nodes: np.ndarray,
        coeffs: np.ndarray,
        linear: np.ndarray,
        translation: np.ndarray,
        cost_terms: dict[str, float] | None = None,
    ) -> None:
        self.nodes = nodes
        self.coeffs = coeffs
        self.linear = linear
        self.translation = translation
        self.cost_terms = dict(cost_terms) if cost_terms else {"residual": 0.0, "bending": 0.0, "rotation": 0.0}
        self.cost = float(sum(self.cost_terms[k] for k in ("residual", "bending", "rotation")))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        x, single = as_query(points)
        out = x @ self.linear.T + self.translation
        if np.any(self.coeffs):
            out += tps_kernel(sq_dists(x, self.nodes)) @ self.coeffs
        return out[0] if single else out

    def jacobian(self, points: np.ndarray) -> np.ndarray:
        x, single = as_query(points)
        jac = np.broadcast_to(self.linear, (len(x), 3, 3)).copy()
        if np.any(self.coeffs):
            g = tps_kernel_grad_factor(sq_dists(x, self.nodes))  # (K, N)
            # sum_n W_n g_kn (x_k - a_n)^T  =  (g W)_k x_k^T - sum_n g_kn W_n a_n^T
            jac += (g @ self.coeffs)[:, :, None] * x[:, None, :]
            wa = (self.coeffs[:, :, None] * self.nodes[:, None, :]).reshape(len(self.nodes), 9)
            jac -= (g @ wa).reshape(len(x), 3, 3)
        return jac[0] if single else jac

    def bending_energy(self) -> float:
        """``tr(W^T K W)`` of this spline (without lambda)."""
        k = tps_kernel(sq_dists(self.nodes, self.nodes))
        return float(np.sum(self.coeffs * (k @ self.coeffs)))


def yaw_prealignment(source: np.ndarray, target: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted best rotation about world z plus 3-D translation with ``target ~ R source + t``: ``(R, t)``."""
    wn = weights / weights.sum()
    ca, cb = wn @ source, wn @ target
    h = ((source[:, :2] - ca[:2]) * wn[:, None]).T @ (target[:, :2] - cb[:2])
    yaw = np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rot, cb - rot @ ca


class _Prepared:
    """Factorizations for one (weights, lambda) pair on a solver's node set."""

    def __init__(self, solver: TPSSolver, weights: np.ndarray, bend: float) -> None:
        q1, dinv = solver._q1, 1.0 / weights
        s = solver._k.copy()
        s[np.diag_indices_from(s)] += bend * dinv
        self.t_mat = q1.T @ s  # Q1^T S, (r, N)
        self.chol = cholesky_lower(projected_spd(s, q1, solver._shift))
        if self.chol is None:
            raise ValueError(
                "TPS system is singular: the nodes contain (near-)duplicates and bend_coef is 0; use bend_coef > 0"
            )
        self.weights, self.bend = weights, bend
        r = q1.shape[1]
        if solver._y is not None:
            dy = dinv[:, None] * solver._y
            self.g = cholesky_solve(self.chol, solver._project(dy))
            c_mat = self.t_mat @ self.g - q1.T @ dy
        else:
            self.g = np.zeros((len(q1), r))
            c_mat = np.zeros((r, r))
        rm = np.diag(np.concatenate([[0.0], solver._rot]))
        small = np.block([[solver._r1, c_mat], [rm, solver._r1.T]])
        scale = np.abs(small).max(axis=1, keepdims=True)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
            self.small_lu = scipy.linalg.lu_factor(small / scale, check_finite=False)
        self.small_scale = scale
        pivots = np.abs(np.diag(self.small_lu[0]))
        if pivots.min() <= 1e-12 * pivots.max():
            raise ValueError(
                "TPS affine part is undetermined: the nodes are coplanar or collinear and the rotation penalty is 0 "
                "for an axis the nodes do not span; use rot_coef > 0"
            )
        self.rhs_rot = rm @ _M0


_M0 = np.vstack([np.zeros((1, 3)), np.eye(3)])  # [t; A^T] of the identity map


class TPSSolver:
    """Thin-plate-spline fitter for one fixed source node set, caching everything that depends only on it.

    ``TPSSolver(source_points, settings).fit(target_points)`` returns a :class:`TPSWarp`.  Registering many scenes
    against the same source segment reuses the factorizations (N=500: well under a millisecond per target).

    Args:
        source_points: ``(N, 3)`` source nodes in metres (N >= 4, finite, not all identical; coplanar and collinear
            sets are fine while the rotation penalty is positive for the missing axes).
        settings: :class:`TPSSettings`; keyword overrides (``bend_coef=...``, ...) replace single fields.
    """

    def __init__(self, source_points: np.ndarray, settings: TPSSettings | None = None, **overrides) -> None:
        self.settings = resolve_settings(settings, overrides)
        a = as_points(source_points, "source_points", min_points=4)
        self.nodes = a
        self._rot = as_axis_coefs(self.settings.rot_coef, "rot_coef")
        self._weights = as_weights(self.settings.weights, len(a), "weights")
        self._augment: NormalAugmentation | None = None
        if self.settings.normal_offset > 0:
            aug = NormalAugmentation(a, self.settings.normal_offset)
            if aug.count:
                self._augment = aug
                a = np.vstack([a, aug.virtual_source])
                self._weights = self._extend_weights(self._weights)
        self._fit_nodes = a
        n = len(a)
        centred = a - a.mean(axis=0)
        evals, evecs = np.linalg.eigh(centred.T @ centred)  # ascending; singular values^2 of the centred nodes
        evals, evecs = evals[::-1], evecs[:, ::-1]
        rank = int(np.count_nonzero(evals > RANK_RTOL**2 * evals[0]))
        basis = centred @ (evecs[:, :rank] / np.sqrt(evals[:rank]))
        self._q1 = np.hstack([np.full((n, 1), 1.0 / np.sqrt(n)), basis])
        self._x1 = np.hstack([np.ones((n, 1)), a])
        self._r1 = self._q1.T @ self._x1  # (r, 4), [1 a] = Q1 R1
        self._k = kernel_matrix(a)
        self._shift = max(float(np.abs(self._k).max()), 1e-12)
        self._y = self._coupling() if np.any(self._rot > 0) else None
        self._prepared: _Prepared | None = None

    def _extend_weights(self, weights: np.ndarray) -> np.ndarray:
        """Real-node weights plus, for the virtual nodes, the weight of the node they were built from."""
        if self._augment is None:
            return weights
        extra = weights[self._augment.mask]
        return np.concatenate([weights, extra, extra])

    @property
    def rank(self) -> int:
        """Dimension of the span of ``[1 a]``: 4 for a 3-D cloud, 3 coplanar, 2 collinear."""
        return self._q1.shape[1]

    def _project(self, x: np.ndarray) -> np.ndarray:
        """``Pi x``: remove the component in the span of ``[1 a]``."""
        return x - self._q1 @ (self._q1.T @ x)

    def _coupling(self) -> np.ndarray:
        """``Y = Q1 - Khat^-1 Pi K Q1`` (N, r): needed only when the rotation penalty is on."""
        q1, k = self._q1, self._k
        kq = k @ q1
        ridge = 0.0
        for _ in range(8):
            khat = k.copy()
            if ridge:
                khat[np.diag_indices_from(khat)] += ridge
            chol = cholesky_lower(projected_spd(khat, q1, self._shift))
            if chol is not None:
                break
            # near-duplicate nodes: K is only semi-definite there; a tiny ridge picks the minimum-norm answer
            ridge = self._shift * 1e-12 if ridge == 0.0 else ridge * 100.0
        else:
            raise ValueError("TPS kernel matrix is singular: remove duplicate source nodes")
        return q1 - cholesky_solve(chol, self._project(kq))

    def _prepare(self, weights: np.ndarray, bend: float) -> _Prepared:
        p = self._prepared
        if p is None or p.bend != bend or not (p.weights is weights or np.array_equal(p.weights, weights)):
            p = _Prepared(self, weights, bend)
            self._prepared = p
        return p

    def fit(
        self, target_points: np.ndarray, weights: np.ndarray | None = None, bend_coef: float | None = None
    ) -> TPSWarp:
        """Fit the spline mapping the source nodes onto ``target_points`` (N, 3), same order (metres).

        ``weights`` / ``bend_coef`` override the settings for this call (TPS-RPM changes them every iteration);
        the factorization for the last (weights, bend_coef) pair is kept.
        """
        n = len(self.nodes)
        b = as_points(target_points, "target_points")
        if b.shape != self.nodes.shape:
            raise ValueError(f"target_points must match source_points: expected ({n}, 3), got {b.shape}")
        w = self._weights if weights is None else self._extend_weights(as_weights(weights, n, "weights"))
        if self._augment is not None:
            b = np.vstack([b, self._augment.virtual_target(b)])
        bend = float(self.settings.bend_coef if bend_coef is None else bend_coef)
        if not np.isfinite(bend) or bend < 0:
            raise ValueError(f"bend_coef must be finite and >= 0, got {bend!r}")
        prep = self._prepare(w, bend)
        if self.settings.prealign:
            pre_rot, pre_t = yaw_prealignment(self._fit_nodes, b, w)
            b_fit = (b - pre_t) @ pre_rot  # R^T (b - t)
        else:
            pre_rot, pre_t, b_fit = None, None, b
        w_b = cholesky_solve(prep.chol, self._project(b_fit))
        h = self._q1.T @ b_fit - prep.t_mat @ w_b
        rhs = np.vstack([h, prep.rhs_rot]) / prep.small_scale
        sol = scipy.linalg.lu_solve(prep.small_lu, rhs, check_finite=False)
        m, beta = sol[:4], sol[4:]
        coeffs = w_b + prep.g @ beta
        kw = self._k @ coeffs
        resid = kw + self._x1 @ m - b_fit
        terms = {
            "residual": float(np.sum(w[:, None] * resid**2)),
            "bending": float(bend * np.sum(coeffs * kw)),
            "rotation": float(np.sum(self._rot[:, None] * (m[1:] - np.eye(3)) ** 2)),
        }
        linear, translation = m[1:].T, m[0]
        if pre_rot is not None:
            linear, translation, coeffs = pre_rot @ linear, pre_rot @ translation + pre_t, coeffs @ pre_rot.T
        return TPSWarp(self._fit_nodes, coeffs, linear, translation, terms)


def fit_tps(
    source_points: np.ndarray,
    target_points: np.ndarray,
    settings: TPSSettings | None = None,
    *,
    bend_coef: float | None = None,
    rot_coef: float | tuple[float, float, float] | None = None,
    weights: np.ndarray | None = None,
    prealign: bool | None = None,
    normal_offset: float | None = None,
) -> TPSWarp:
    """Fit a regularised thin-plate spline with known correspondences ``source_points[i] -> target_points[i]``.

    Args:
        source_points, target_points: ``(N, 3)`` in metres, N >= 4, same order.
        settings: :class:`TPSSettings`; the keyword arguments override single fields (defaults: lambda = 1e-5,
            r = (1e-4, 1e-4, 1e-1), w = 1/N, yaw pre-alignment on).

    Returns:
        A :class:`TPSWarp` with ``cost`` = residual + bending + rotation penalty at the optimum.
    """
    overrides = {
        "bend_coef": bend_coef,
        "rot_coef": rot_coef,
        "weights": weights,
        "prealign": prealign,
        "normal_offset": normal_offset,
    }
    src = as_points(source_points, "source_points", min_points=4)
    tgt = as_points(target_points, "target_points")
    if tgt.shape != src.shape:
        raise ValueError(f"fit_tps needs matching point counts: source {src.shape} vs target {tgt.shape}")
    return TPSSolver(src, settings, **overrides).fit(tgt)
