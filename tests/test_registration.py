"""Behaviour of the registration core: TPS (known correspondences), TPS-RPM (unknown) and rigid."""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator

from softmimicgen.registration import (
    TPSSettings,
    TPSSolver,
    farthest_point_sample,
    fit_rigid,
    fit_tps,
    fit_tps_rpm,
    rigid_from_poses,
)
from softmimicgen.registration import synthetic as syn
from softmimicgen.registration.kernels import sq_dists, tps_kernel


def _cloud(n: int = 80, seed: int = 0) -> np.ndarray:
    """A non-degenerate 3-D cloud in a 30 cm box on the table (metres)."""
    return np.random.default_rng(seed).uniform(0.0, 0.3, (n, 3)) + [0.35, -0.15, 0.02]


def _smooth(points: np.ndarray) -> np.ndarray:
    """A smooth non-affine deformation (up to ~2 cm) plus a translation."""
    return points + 0.02 * np.sin(6.0 * points[:, [1, 2, 0]]) + [0.05, -0.02, 0.01]


def _fd_jacobian(f, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = [(f(x + eps * e) - f(x - eps * e)) / (2 * eps) for e in np.eye(3)]
    return np.stack(cols, axis=-1)


AFFINE = np.array([[1.1, 0.2, -0.05], [-0.15, 0.9, 0.1], [0.05, -0.1, 1.05]])


# ---------------------------------------------------------------- fit_tps: exactness and oracles


def test_affine_is_reproduced_exactly_without_rotation_penalty():
    a = _cloud()
    b = a @ AFFINE.T + [0.1, -0.2, 0.05]
    warp = fit_tps(a, b, rot_coef=0.0, prealign=False)
    q = _cloud(40, seed=1) + 0.1  # also outside the node hull
    np.testing.assert_allclose(warp(q), q @ AFFINE.T + [0.1, -0.2, 0.05], atol=1e-10)
    np.testing.assert_allclose(warp.jacobian(q), np.broadcast_to(AFFINE, (40, 3, 3)), atol=1e-9)
    assert warp.cost == pytest.approx(0.0, abs=1e-20)


def test_affine_with_default_penalty_is_close():
    # Defaults r = (1e-4, 1e-4, 1e-1): the z-axis column is held at e_z, so use an affine map that keeps it (shear,
    # scale and rotation in the table plane, tilt of the image of x and y).  The in-plane penalty 1e-4 against the
    # data stiffness sum_i w_i x_i^2 ~ 0.0075 m^2 per axis pulls A towards I by ~1.3 % of |A - I| ~ 0.25; the kernel
    # part re-creates most of that at the nodes.  Measured: 0.8 mm and 0.035 in J inside the hull; bounds 2 mm / 0.06.
    lin = AFFINE.copy()
    lin[:, 2] = [0.0, 0.0, 1.0]
    a = _cloud()
    b = a @ lin.T + [0.1, -0.2, 0.05]
    warp = fit_tps(a, b)
    q = a.mean(axis=0) + 0.5 * (_cloud(40, seed=1) - a.mean(axis=0))
    assert np.abs(warp(q) - (q @ lin.T + [0.1, -0.2, 0.05])).max() < 2e-3
    assert np.abs(warp.jacobian(q) - lin).max() < 0.06


def test_jacobian_matches_finite_differences_including_at_nodes():
    a = _cloud()
    warp = fit_tps(a, _smooth(a))
    q = np.vstack([_cloud(20, seed=2), a[:5]])  # nodes are where grasp poses sit
    np.testing.assert_allclose(warp.jacobian(q), _fd_jacobian(warp, q), atol=1e-7)


@pytest.mark.parametrize("unit_weights", [True, False])
def test_matches_scipy_rbf_interpolator(unit_weights):
    a = _cloud()
    b = _smooth(a)
    lam = 1e-5
    w = np.ones(len(a)) if unit_weights else np.random.default_rng(3).uniform(0.5, 2.0, len(a)) / len(a)
    warp = fit_tps(a, b, bend_coef=lam, rot_coef=0.0, weights=w, prealign=False)
    # scipy solves (K + s I) W + P c = b: the minimiser of sum |b - f|^2 / s_i-weighted... i.e. s_i = lambda / w_i.
    oracle = RBFInterpolator(a, b, kernel="thin_plate_spline", degree=1, smoothing=lam / w)
    q = _cloud(50, seed=4) + 0.05
    np.testing.assert_allclose(warp(q), oracle(q), atol=1e-10)


def test_matches_brute_force_objective_minimiser():
    """Independent dense solve (lfd-style null-space normal equations) with weights and a rotation penalty."""
    from scipy.linalg import null_space

    a, n = _cloud(50), 50
    b = _smooth(a)
    w = np.random.default_rng(5).uniform(0.5, 2.0, n) / n
    lam, rot = 1e-4, np.array([1e-3, 2e-3, 1e-1])
    x1 = np.hstack([np.ones((n, 1)), a])
    k = tps_kernel(sq_dists(a, a))
    z = null_space(x1.T)
    basis = np.hstack([x1, k @ z])
    hess = basis.T @ (w[:, None] * basis)
    hess[4:, 4:] += lam * z.T @ k @ z
    hess[1:4, 1:4] += np.diag(rot)
    grad = basis.T @ (w[:, None] * b)
    grad[1:4] += np.diag(rot)
    theta = np.linalg.solve(hess, grad)
    expected_cost = (
        np.sum(w[:, None] * (basis @ theta - b) ** 2)
        + lam * np.sum((z @ theta[4:]) * (k @ z @ theta[4:]))
        + np.sum(rot[:, None] * (theta[1:4] - np.eye(3)) ** 2)
    )
    warp = fit_tps(a, b, bend_coef=lam, rot_coef=tuple(rot), weights=w, prealign=False)
    np.testing.assert_allclose(warp.linear, theta[1:4].T, atol=1e-10)
    np.testing.assert_allclose(warp.coeffs, z @ theta[4:], atol=1e-8)
    assert warp.cost == pytest.approx(expected_cost, rel=1e-9)
    assert sum(warp.cost_terms[t] for t in ("residual", "bending", "rotation")) == pytest.approx(warp.cost)


def test_cached_solver_equals_fresh_fit_and_settings_dataclass():
    a = _cloud()
    settings = TPSSettings(bend_coef=1e-4, rot_coef=(1e-3, 1e-3, 1e-1), prealign=True)
    solver = TPSSolver(a, settings)
    for seed in range(3):
        b = _smooth(a) + 0.01 * np.random.default_rng(seed).standard_normal(a.shape)
        cached, fresh = solver.fit(b), fit_tps(a, b, settings)
        q = _cloud(10, seed=9)
        np.testing.assert_allclose(cached(q), fresh(q), atol=1e-12)
        assert cached.cost == pytest.approx(fresh.cost, rel=1e-12)


def test_yaw_prealignment_is_exact_for_yaw_moves():
    nodes = syn.towel_nodes()
    move = syn.yaw_move(40.0)
    warp = fit_tps(nodes, move(nodes))
    q = nodes[::7] + [0.0, 0.0, 0.1]
    np.testing.assert_allclose(warp(q), move(q), atol=1e-9)
    np.testing.assert_allclose(warp.jacobian(q), move.jacobian(q), atol=1e-9)


# ---------------------------------------------------------------- degenerate node sets


def test_coplanar_nodes_work():
    nodes = syn.towel_nodes(10)  # flat towel: scipy's RBFInterpolator raises LinAlgError here
    moved = syn.shear(0.2)(nodes)
    warp = fit_tps(nodes, moved)
    assert np.isfinite(warp.cost)
    assert np.abs(warp(nodes) - moved).max() < 5e-3
    jac = warp.jacobian(nodes)
    assert np.all(np.linalg.det(jac) > 0)
    np.testing.assert_allclose(jac[:, :, 2], np.broadcast_to([0, 0, 1], (100, 3)), atol=1e-3)


def test_collinear_nodes_work():
    rope = np.column_stack([np.linspace(0.3, 0.7, 20), np.zeros(20), np.full(20, 0.02)])
    bent = rope + np.column_stack([np.zeros(20), 0.05 * np.sin(np.linspace(0, np.pi, 20)), np.zeros(20)])
    warp = fit_tps(rope, bent)
    assert TPSSolver(rope).rank == 2
    assert np.isfinite(warp.cost)
    assert np.abs(warp(rope) - bent).max() < 5e-3
    assert np.all(np.isfinite(warp.jacobian(rope + [0, 0.01, 0.05])))


def test_duplicate_nodes_work_with_bending_and_fail_clearly_without():
    nodes = syn.towel_nodes(8)
    nodes = np.vstack([nodes, nodes[:3]])  # e.g. two simulator nodes welded together
    moved = syn.shear(0.2)(nodes)
    warp = fit_tps(nodes, moved)
    assert np.abs(warp(nodes) - moved).max() < 5e-3
    with pytest.raises(ValueError, match="duplicates"):
        fit_tps(nodes, moved, bend_coef=0.0)


def test_missing_rotation_penalty_on_flat_nodes_is_a_clear_error():
    nodes = syn.towel_nodes(6)
    with pytest.raises(ValueError, match="coplanar or collinear"):
        fit_tps(nodes, nodes, rot_coef=0.0)


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("source", "target", "message"),
    [
        (np.full((10, 3), np.nan), np.zeros((10, 3)), "NaN or inf"),
        (np.random.default_rng(0).random((10, 3)), np.full((10, 3), np.inf), "NaN or inf"),
        (np.random.default_rng(0).random((10, 2)), np.zeros((10, 2)), r"shape \(N, 3\)"),
        (np.random.default_rng(0).random((3, 3)), np.zeros((3, 3)), "at least 4 points"),
        (np.ones((10, 3)), np.zeros((10, 3)), "identical"),
        (np.random.default_rng(0).random((10, 3)), np.zeros((9, 3)), "matching point counts"),
    ],
)
def test_fit_tps_bad_input(source, target, message):
    with pytest.raises(ValueError, match=message):
        fit_tps(source, target)


def test_other_bad_input():
    a = _cloud(10)
    with pytest.raises(ValueError, match="weights"):
        fit_tps(a, a, weights=-np.ones(10))
    with pytest.raises(ValueError, match="bend_coef"):
        fit_tps(a, a, bend_coef=-1.0)
    with pytest.raises(ValueError, match="NaN"):
        fit_tps_rpm(a, np.vstack([a, [np.nan, 0, 0]]))
    with pytest.raises(ValueError, match="at least 4"):
        fit_tps_rpm(a, a[:3])
    with pytest.raises(ValueError, match="matching"):
        fit_rigid(a, a[:5])
    with pytest.raises(ValueError, match="shape"):
        fit_tps(a, a)(np.zeros((4, 2)))


# ---------------------------------------------------------------- TPS-RPM


def _rpm_problem():
    """Source: the 15x15 towel nodes.  Target: 260 random points of the same towel (a resampled cloud), sheared,
    yawed and moved, shuffled, 1 mm noise."""
    source = syn.towel_nodes()
    truth = syn.Compose((syn.shear(0.15), syn.yaw_move(20.0)))
    rng = np.random.default_rng(7)
    target = truth(syn.towel_surface_samples(260, seed=3)) + 0.001 * rng.standard_normal((260, 3))
    return source, target[rng.permutation(260)], truth


def test_tps_rpm_recovers_smooth_deformation_from_resampled_shuffled_cloud():
    # Tolerance: the clouds share no points, so sliding along the surface is invisible to geometry (the notes
    # measured 12-33 mm for resampled clouds vs ~3 mm with known correspondences).  Interior nodes must land within
    # 15 mm mean / 35 mm max of the truth (the motion is ~60 mm at the corners) and the cost must be lower than for
    # the unwarped start.
    source, target, truth = _rpm_problem()
    warp = fit_tps_rpm(source, target)
    err = np.linalg.norm(warp(source) - truth(source), axis=1)
    inner = np.abs(source[:, :2] - syn.TOWEL_CENTER[:2]).max(axis=1) < 0.12
    assert err[inner].mean() < 0.015 and err[inner].max() < 0.035
    moved = np.linalg.norm(truth(source) - source, axis=1)
    assert err.mean() < 0.35 * moved.mean()
    assert warp.backward is not None and warp.cost_terms["forward"] > 0 and warp.cost_terms["backward"] > 0


def test_tps_rpm_handles_outliers_and_is_deterministic():
    source, target, truth = _rpm_problem()
    rng = np.random.default_rng(11)
    outliers = syn.TOWEL_CENTER + rng.uniform(-0.3, 0.3, (15, 3)) + [0, 0, 0.3]
    noisy = np.vstack([target, outliers])
    first, second = fit_tps_rpm(source, noisy), fit_tps_rpm(source, noisy)
    np.testing.assert_array_equal(first.coeffs, second.coeffs)
    assert first.cost == second.cost
    inner = np.abs(source[:, :2] - syn.TOWEL_CENTER[:2]).max(axis=1) < 0.12
    assert np.linalg.norm(first(source) - truth(source), axis=1)[inner].mean() < 0.02


def test_tps_rpm_downsamples_large_clouds_deterministically():
    big = syn.towel_surface_samples(900, seed=1) + [0, 0, 0.001]
    idx = farthest_point_sample(big, 300)
    assert len(idx) == 300 and np.array_equal(idx, farthest_point_sample(big, 300))
    warp = fit_tps_rpm(syn.towel_nodes(), big, max_points=150)
    assert len(warp.target_points) == 150 and len(warp.source_points) == 150


# ---------------------------------------------------------------- cost ranks the right source


def test_cost_ranks_true_source_first():
    """Four candidate source towels (different folds/shears/yaws); the new scene is one of them moved rigidly in the
    plane, slightly re-deformed and noisy.  The minimised objective must pick the true candidate in 10/10 trials."""
    nodes = syn.towel_nodes(10)
    rng = np.random.default_rng(21)
    hits = 0
    for _ in range(10):
        candidates = []
        for _ in range(4):
            deform = syn.Compose(
                (
                    syn.Fold(x_start=rng.uniform(-0.05, 0.05), radius=rng.uniform(0.15, 0.4)),
                    syn.shear(rng.uniform(-0.3, 0.3)),
                    syn.yaw_move(rng.uniform(-30, 30), (0, 0, 0)),
                )
            )
            candidates.append(deform(nodes))
        true = int(rng.integers(4))
        scene = syn.Compose(
            (
                syn.shear(rng.uniform(-0.03, 0.03)),
                syn.yaw_move(rng.uniform(-90, 90), rng.uniform(-0.1, 0.1, 3) * [1, 1, 0]),
            )
        )(candidates[true])
        scene = scene + 0.002 * rng.standard_normal(scene.shape)
        costs = [fit_tps(c, scene).cost for c in candidates]
        hits += int(np.argmin(costs) == true)
    assert hits == 10


# ---------------------------------------------------------------- rigid


def test_fit_rigid_recovers_motion_and_matches_pose_form():
    a = _cloud(30)
    rot = syn.rot_z(0.4) @ syn.rot_x(0.3)
    b = a @ rot.T + [0.1, 0.2, -0.05]
    warp = fit_rigid(a, b)
    np.testing.assert_allclose(warp.rotation, rot, atol=1e-12)
    np.testing.assert_allclose(warp(a), b, atol=1e-12)
    assert warp.cost == pytest.approx(0.0, abs=1e-20)
    np.testing.assert_allclose(warp.jacobian(a[:4]), np.broadcast_to(rot, (4, 3, 3)), atol=1e-12)
    t_src, t_new = np.eye(4), np.eye(4)
    t_src[:3, :3], t_src[:3, 3] = syn.rot_y(0.2), [0.3, 0.0, 0.1]
    t_new[:3, :3], t_new[:3, 3] = syn.rot_z(1.0) @ syn.rot_y(0.2), [0.5, 0.2, 0.1]
    pose_warp = rigid_from_poses(t_src, t_new)
    np.testing.assert_allclose(pose_warp.matrix @ t_src, t_new, atol=1e-12)
    with pytest.raises(ValueError, match="proper rotation"):
        rigid_from_poses(np.diag([1.0, 1.0, -1.0, 1.0]), np.eye(4))
