"""Segmentation, selection and trajectory pieces of the generator on hand-made data."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from softmimicgen.sim.spec import SubtaskSpec

from softmimicgen.datasets import DatasetError
from softmimicgen.generator import GenerationConfig, attempt_seed, sample_offsets, segment_window
from softmimicgen.selection import Candidate, select
from softmimicgen.source import (
    SourceEpisode,
    SourceSegment,
    auto_boundaries,
    first_rise,
    parse_boundaries,
    validate_boundaries,
)
from softmimicgen.trajectory import Waypoints, add_action_noise, interpolate_poses, pose_distance

SPEC = (SubtaskSpec("grasp", "rope", term_signal="grasped", term_offset_range=(-2, 3)),
        SubtaskSpec("place", "rope"))


def _episode(signal, gripper):
    t = len(signal)
    eye = np.tile(np.eye(4), (t, 1, 1))
    return SourceEpisode(0, {"arm": eye}, {"arm": eye}, {"arm": np.asarray(gripper, float)},
                         {"rope": np.zeros((t, 4, 3))}, {"rope": eye}, {"grasped": np.asarray(signal, bool)})


def test_first_rise_and_auto_boundaries_from_signal_and_gripper():
    sig = [0, 0, 1, 1, 0, 1, 1]
    assert first_rise(np.array(sig), 0) == 2
    assert first_rise(np.array(sig), 2) == 5
    assert first_rise(np.array([1, 1, 1]), 0) is None  # already 1 at the start: no 0->1 transition
    assert auto_boundaries(_episode(sig, np.zeros(7)), "arm", SPEC) == [2]
    # signal never rises: fall back to the first gripper change
    assert auto_boundaries(_episode(np.zeros(7), [0, 0, 0, 1, 1, 1, 0]), "arm", SPEC) == [3]
    with pytest.raises(DatasetError, match="cannot find the end of subtask 0"):
        auto_boundaries(_episode(np.zeros(7), np.zeros(7)), "arm", SPEC)


def test_hand_boundaries_parse_and_validate():
    assert parse_boundaries("0:40,90;1:35,80") == {0: [40, 90], 1: [35, 80]}
    with pytest.raises(ValueError, match="EPISODE:B1"):
        parse_boundaries("40,90")
    validate_boundaries([40, 90], 100, 3, "ep")
    with pytest.raises(DatasetError, match="out of range"):
        validate_boundaries([40, 100], 100, 3, "ep")
    with pytest.raises(DatasetError, match="not strictly increasing"):
        validate_boundaries([60, 50], 100, 3, "ep")
    with pytest.raises(DatasetError, match="expected 2 boundaries"):
        validate_boundaries([60], 100, 3, "ep")


def test_offsets_shift_boundaries_but_never_the_last_end():
    rng = np.random.default_rng(0)
    offs = [sample_offsets(SPEC, rng, True) for _ in range(200)]
    assert {o[0] for o in offs} == set(range(-2, 4))  # inclusive range, every value reachable
    assert all(o[1] == 0 for o in offs)
    ep = _episode(np.zeros(20), np.zeros(20))
    first, last = SourceSegment(ep, "arm", 0, SPEC[0], 0, 8), SourceSegment(ep, "arm", 1, SPEC[1], 8, 20)
    assert segment_window(first, [3, 0]) == (0, 11)
    assert segment_window(last, [3, 0]) == (11, 20)  # the next subtask starts where the shifted one ended
    assert sample_offsets(SPEC, rng, False) == [0, 0]


def test_selection_strategies():
    cands = [Candidate(0, 5.0, 0.1), Candidate(1, 1.0, 0.9), Candidate(2, 3.0, 0.5)]
    rng = np.random.default_rng(0)
    assert select("registration_cost", cands, 1, rng) == 1  # lowest cost with k=1
    assert select("nearest_object", cands, 1, rng) == 0
    picks = {select("registration_cost", cands, 2, rng) for _ in range(100)}
    assert picks == {1, 2}  # top-2 uniformly, never the worst
    assert {select("random", cands, 1, rng) for _ in range(100)} == {0, 1, 2}
    with pytest.raises(ValueError, match="unknown selection strategy"):
        select("best", cands, 1, rng)


def test_interpolation_ends_exactly_and_stays_proper():
    a = np.eye(4)
    b = np.eye(4)
    b[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix()
    b[:3, 3] = [0.1, 0.2, -0.3]
    poses = interpolate_poses(a, b, 5)
    assert poses.shape == (5, 4, 4)
    np.testing.assert_allclose(poses[-1], b, atol=1e-12)
    np.testing.assert_allclose(poses[0, :3, 3], 0.2 * b[:3, 3])
    assert np.allclose(np.linalg.det(poses[:, :3, :3]), 1.0)
    assert interpolate_poses(a, b, 0).shape == (0, 4, 4)
    assert pose_distance(a, b, rot_weight=0.0) == pytest.approx(np.linalg.norm(b[:3, 3]))


def test_action_noise_scale():
    wp = Waypoints(np.tile(np.eye(4), (4000, 1, 1)), np.zeros(4000))
    noisy = add_action_noise(wp, 0.01, np.random.default_rng(1))
    assert np.std(noisy.poses[:, :3, 3]) == pytest.approx(0.01, rel=0.05)
    assert np.allclose(np.linalg.det(noisy.poses[:, :3, :3]), 1.0)
    assert add_action_noise(wp, 0.0, np.random.default_rng(1)) is wp


def test_config_hash_and_seeds():
    a, b = GenerationConfig(), GenerationConfig(action_noise=0.01)
    assert a.hash() == GenerationConfig().hash() != b.hash()
    assert attempt_seed(0, 5) == attempt_seed(0, 5) != attempt_seed(1, 5)
    with pytest.raises(ValueError, match="unknown mode"):
        GenerationConfig(mode="rigid")
    mg = GenerationConfig(mode="mimicgen")
    assert mg.subtask(SPEC[0]).selection_strategy == "nearest_object"
    assert GenerationConfig(selection_k=1).subtask(SPEC[0]).selection_k == 1


def test_interpolation_steps_respect_speed_limits():
    from softmimicgen.generator import interpolation_steps

    a, b = np.eye(4), np.eye(4)
    b[:3, 3] = [0.4, 0.0, 0.0]  # 0.4 m at 0.4 m/s and 20 Hz -> 20 steps
    assert interpolation_steps(a, b, 5, 20, 0.4, 1.6) == 20
    assert interpolation_steps(a, a, 5, 20, 0.4, 1.6) == 5  # never fewer than the spec's steps
    c = np.eye(4)
    c[:3, :3] = Rotation.from_euler("z", 1.6).as_matrix()  # 1.6 rad at 1.6 rad/s -> 20 steps
    assert interpolation_steps(a, c, 5, 20, 0.4, 1.6) == 20
