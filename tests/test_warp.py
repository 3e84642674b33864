"""Behaviour of warping end-effector poses through a registration (softmimicgen.warp)."""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

from softmimicgen.registration import fit_rigid, fit_tps, rigid_from_poses
from softmimicgen.registration import synthetic as syn
from softmimicgen.registration.base import Warp
from softmimicgen.warp import orthonormalize, warp_poses


class _Linear(Warp):
    """``x -> L x`` with a constant Jacobian (for reflecting / ill-conditioned cases)."""

    def __init__(self, linear: np.ndarray) -> None:
        self.linear = linear
        self.cost, self.cost_terms = 0.0, {"residual": 0.0, "bending": 0.0, "rotation": 0.0}

    def __call__(self, points):
        return np.asarray(points) @ self.linear.T

    def jacobian(self, points):
        return np.broadcast_to(self.linear, (len(points), 3, 3)).copy()


def _trajectory() -> np.ndarray:
    return syn.corner_fold_trajectory(syn.towel_nodes())


def _is_rotation(mats: np.ndarray) -> bool:
    eye = np.broadcast_to(np.eye(3), mats.shape)
    return bool(np.allclose(np.swapaxes(mats, -1, -2) @ mats, eye, atol=1e-10) and np.all(np.linalg.det(mats) > 0))


def test_rigid_motion_of_nodes_moves_poses_rigidly():
    # A flat towel moved rigidly on the table (yaw + translation): default TPS (yaw pre-alignment) and Kabsch both
    # move the gripper poses by exactly the same rigid motion.  (Tilting a flat towel is deliberately stiff: r_z.)
    nodes = syn.towel_nodes()
    rot = syn.rot_z(0.5)
    motion = np.eye(4)
    motion[:3, :3], motion[:3, 3] = rot, [0.1, -0.05, 0.03]
    moved = nodes @ rot.T + motion[:3, 3]
    poses = _trajectory()
    expected = motion @ poses
    for warp in (fit_tps(nodes, moved), fit_rigid(nodes, moved)):
        warped, valid = warp_poses(warp, poses, grasp_offset=syn.GRASP_OFFSET)
        assert valid.all()
        np.testing.assert_allclose(warped, expected, atol=1e-9)


def test_tps_any_rigid_motion_exact_without_penalty_on_3d_nodes():
    rng = np.random.default_rng(0)
    nodes = rng.uniform(0, 0.3, (60, 3))
    rot = syn.rot_y(0.7) @ syn.rot_z(-0.4)
    warp = fit_tps(nodes, nodes @ rot.T + [0.2, 0, 0], rot_coef=0.0)
    poses = _trajectory()
    warped, valid = warp_poses(warp, poses, grasp_offset=syn.GRASP_OFFSET)
    expected = poses.copy()
    expected[:, :3, :3] = rot @ poses[:, :3, :3]
    expected[:, :3, 3] = poses[:, :3, 3] @ rot.T + [0.2, 0, 0]
    np.testing.assert_allclose(warped, expected, atol=1e-9)
    assert valid.all()


def test_rotations_are_proper_even_for_reflecting_jacobian():
    reflect = np.diag([1.0, 1.0, -1.0]) @ np.diag([1.2, 0.9, 1.0])
    warped, valid = warp_poses(_Linear(reflect), _trajectory())
    assert _is_rotation(warped[:, :3, :3])
    assert not valid.any()  # det J < 0 is flagged
    np.testing.assert_allclose(warped[:, 3], np.broadcast_to([0, 0, 0, 1.0], (len(warped), 4)))


def test_orthonormalize_returns_nearest_proper_rotation():
    rng = np.random.default_rng(1)
    mats = rng.standard_normal((50, 3, 3))
    rots = orthonormalize(mats)
    assert _is_rotation(rots)
    rot = syn.rot_z(0.3) @ syn.rot_y(0.2)
    np.testing.assert_allclose(orthonormalize(2.0 * rot), rot, atol=1e-12)


def test_condition_threshold_flags_poses():
    stretch = np.diag([20.0, 1.0, 1.0])
    _, valid = warp_poses(_Linear(stretch), _trajectory())
    assert not valid.any()
    _, valid = warp_poses(_Linear(stretch), _trajectory(), max_condition=25.0)
    assert valid.all()


def test_grasp_offset_warps_the_grasp_point_not_the_wrist():
    # A planar 0.7x scale of the towel: the grasp point must land on the scaled corner, the wrist stays offset by d.
    nodes = syn.towel_nodes()
    scale = syn.planar_scale(0.7)
    warp = fit_tps(nodes, scale(nodes), rot_coef=(1e-6, 1e-6, 1e-1))
    poses = _trajectory()
    grasp = poses[:, :3, 3] + poses[:, :3, :3] @ syn.GRASP_OFFSET
    warped, valid = warp_poses(warp, poses, grasp_offset=syn.GRASP_OFFSET)
    new_grasp = warped[:, :3, 3] + warped[:, :3, :3] @ syn.GRASP_OFFSET
    np.testing.assert_allclose(new_grasp, scale(grasp), atol=2e-3)
    wrist_only, _ = warp_poses(warp, poses)
    assert np.abs(wrist_only[:, :3, 3] - warped[:, :3, 3]).max() < 0.02  # same here: z is not scaled
    assert valid.all()


def test_rigid_from_poses_is_mimicgen_transform():
    t_src, t_new = np.eye(4), np.eye(4)
    t_src[:3, 3] = [0.4, 0.1, 0.02]
    t_new[:3, :3], t_new[:3, 3] = syn.rot_z(1.2), [0.6, -0.1, 0.02]
    poses = _trajectory()
    warped, valid = warp_poses(rigid_from_poses(t_src, t_new), poses)
    np.testing.assert_allclose(warped, t_new @ np.linalg.inv(t_src) @ poses, atol=1e-12)
    assert valid.all()


@pytest.mark.parametrize(
    ("poses", "kwargs", "message"),
    [
        (np.zeros((3, 3, 3)), {}, r"shape \(T, 4, 4\)"),
        (np.full((2, 4, 4), np.nan), {}, "NaN"),
        (np.tile(np.diag([1.0, 1.0, -1.0, 1.0]), (2, 1, 1)), {}, "proper rotation"),
        (np.tile(np.eye(4), (2, 1, 1)), {"grasp_offset": np.zeros(2)}, "grasp_offset"),
        (np.tile(np.eye(4), (2, 1, 1)), {"max_condition": 0.5}, "max_condition"),
    ],
)
def test_warp_poses_bad_input(poses, kwargs, message):
    with pytest.raises(ValueError, match=message):
        warp_poses(fit_rigid(np.eye(3) + 0.1, np.eye(3) + 0.1), poses, **kwargs)


def test_registration_demo_writes_image_and_reports_errors(tmp_path):
    from softmimicgen.registration_demo import run_registration_demo

    result = run_registration_demo(tmp_path)
    assert (tmp_path / "registration_demo.png").stat().st_size > 10_000
    assert result["nodes"] == 225 and result["valid_fraction"] == 1.0
    assert result["node_rms_mm"] < 3.0  # the spline passes within a few mm of every target node
    assert 0.0 <= result["position_error_mm"]["mean"] <= result["position_error_mm"]["max"]
