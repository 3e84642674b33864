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
    assert segment_window(last, [3, 0], skip_head=4) == (15, 20)  # skip_head drops frames after the boundary
    assert segment_window(last, [3, 0], skip_head=50) == (19, 20)  # clipped: at least one frame stays
    with pytest.raises(ValueError, match="skip_head must be >= 0"):
        SubtaskSpec("place", "rope", skip_head=-1)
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


# --------------------------------------------------------------------------------------------------------------
# end-effector commands of any width (hand joint targets): carried and replayed unwarped
# --------------------------------------------------------------------------------------------------------------
def test_waypoints_carry_commands_of_any_width():
    from softmimicgen.trajectory import hold, interpolation

    hand = np.array([0.1, 0.5, 0.9])
    wp = interpolation(np.eye(4), np.eye(4), hand, 3).then(hold(np.eye(4), hand * 2, 2))
    assert wp.gripper.shape == (5, 3) and wp.width == 3
    np.testing.assert_array_equal(wp.gripper[:3], np.tile(hand, (3, 1)))
    step = wp.command(4)
    np.testing.assert_array_equal(step, hand * 2)
    step[0] = 7.0
    assert wp.gripper[4, 0] == 0.2  # a copy
    assert Waypoints.empty().then(wp) is wp
    scalar = interpolation(np.eye(4), np.eye(4), 1.0, 2)
    assert scalar.gripper.shape == (2,) and isinstance(scalar.command(0), float)
    assert Waypoints(np.tile(np.eye(4), (2, 1, 1)), np.ones((2, 1))).gripper.shape == (2,)  # (K, 1) -> (K,)
    with pytest.raises(ValueError, match="width 3 and 1"):
        wp.then(scalar)
    noisy = add_action_noise(wp, 0.01, np.random.default_rng(0))
    np.testing.assert_array_equal(noisy.gripper, wp.gripper)  # noise moves poses, never commands


def test_source_commands_keep_their_width():
    from softmimicgen.source import _commands, gripper_changes

    assert _commands(np.ones((5, 1))).shape == (5,)
    assert _commands(np.ones((5, 7))).shape == (5, 7)
    hand = np.zeros((6, 4))
    hand[3:, 0] = 1.0  # first component closes at frame 3
    assert gripper_changes(hand) == [3]


def test_grasp_monitor_asks_the_env_what_closed_means():
    from softmimicgen.generator import GRASP_MISSED, GraspMonitor

    class Hand:
        def command_closure(self, arm, command):
            return float(np.mean(command))  # a hand is closed when its fingers are, on average

        def is_grasping(self, arm):
            return False

    mon = GraspMonitor(("left", "right"), patience=2)
    half_open = {"left": np.array([1.0, 0.0, 0.0]), "right": np.zeros(3)}  # first finger alone does not close
    assert all(mon.update(Hand(), half_open) is None for _ in range(5))
    closed = {"left": np.array([1.0, 0.9, 0.8]), "right": np.zeros(3)}
    results = [mon.update(Hand(), closed) for _ in range(3)]
    assert results == [None, None, (GRASP_MISSED, "left")]


def test_wide_commands_are_replayed_unwarped_in_an_attempt():
    """A one-arm toy with a 3-wide hand command: the generated episode plays the source segment's commands as
    recorded, while the poses are moved by the (rigid) registration."""
    from softmimicgen.sim.tasks.toy_reach import ToyReachTask

    from softmimicgen.generator import run_attempt
    from softmimicgen.source import SourceLibrary

    class HandReach(ToyReachTask):
        sent: list

        def gripper(self, arm):
            return np.zeros(3)

        def target_to_action(self, targets, grippers):
            self.sent.append(np.array(grippers["arm"]))
            return super().target_to_action(targets, {"arm": float(np.max(grippers["arm"]))})

        def command_closure(self, arm, command):
            return float(np.max(command))

    env = HandReach()
    env.sent = []
    env.reset(123, "source")
    src_goal = env.object_pose("goal")
    t = 12
    poses = np.tile(np.eye(4), (t, 1, 1))
    poses[:, :3, 3] = np.linspace(env.eef_pose("arm")[:3, 3], src_goal[:3, 3], t)
    hand = np.linspace(0.0, 1.0, t)[:, None] * np.array([1.0, 0.5, 0.25])
    spec = env.task_spec.subtasks("arm")[0]
    ep = SourceEpisode(0, {"arm": poses}, {"arm": poses}, {"arm": hand}, {"goal": np.repeat(src_goal[None, :3, 3],
                       t, 0)[:, None]}, {"goal": np.tile(src_goal, (t, 1, 1))}, {"reached": np.zeros(t, bool)})
    lib = SourceLibrary("toy_reach", env.task_spec, [ep], {"arm": {0: []}},
                        {("arm", 0): [SourceSegment(ep, "arm", 0, spec, 0, t)]}, None)
    cfg = GenerationConfig(task="toy_reach", cameras=False, offsets=False, settle_steps=0)
    res = run_attempt(env, lib, cfg, 0)
    assert res.subtasks[0].registration == "rigid"  # soft=False subtask in soft mode
    np.testing.assert_array_equal(np.stack(env.sent[-t:]), hand)  # replayed as recorded
    now_goal = env.object_pose("goal")[:3, 3]
    assert np.linalg.norm(now_goal - src_goal[:3, 3]) > 0.01  # a new scene ...
    np.testing.assert_allclose(res.frames[-1]["action"][:3], now_goal, atol=1e-6)  # ... reached through the warp
