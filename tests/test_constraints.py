"""Constraints between arms' subtasks, end to end on the MuJoCo-free two-arm toy task (seconds).

Spec errors raise at construction; on ``toy_bimanual`` (right arm moves a box off a cloth, then both arms lift the
cloth by two corners) the generator must honour Sequential waits and holds, plan a Coordination pair from one source
episode with one registration, and play the pair's overlap in lockstep in source time.
"""

from dataclasses import replace

import numpy as np
import pytest
from softmimicgen.sim.registry import make_task
from softmimicgen.sim.spec import Coordination, Sequential, SubtaskSpec, TaskSpec

from softmimicgen.config import GenerationConfig
from softmimicgen.datasets import DatasetError, read_provenance
from softmimicgen.generator import Registrar, run_attempt
from softmimicgen.recording import record_source
from softmimicgen.source import annotate, load_source

TASK = "toy_bimanual"


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    root = tmp_path_factory.mktemp("bimanual") / "src"
    record_source(TASK, root, num_demos=3, seed=0, cameras=False, show_progress=False)
    return root


def _setup(source, **spec_changes):
    env = make_task(TASK)
    if spec_changes:
        env.task_spec = replace(env.task_spec, **spec_changes)  # an instance spec overrides the class one
    return env, load_source(source, TASK, env.task_spec)


def _rec(result, arm: str, subtask: int):
    return next(r for r in result.subtasks if r.arm == arm and r.subtask == subtask)


def _actions(result, arm: str) -> np.ndarray:
    k = ("left", "right").index(arm)
    return np.stack([f["action"][10 * k: 10 * k + 3] for f in result.frames])


# --------------------------------------------------------------------------------------------------------------
# spec validation
# --------------------------------------------------------------------------------------------------------------
ARMS = {"left": (SubtaskSpec("a", "o"), SubtaskSpec("b", "o")),
        "right": (SubtaskSpec("c", "o"), SubtaskSpec("d", "o"), SubtaskSpec("e", "o"))}


@pytest.mark.parametrize(("constraints", "message"), [
    (lambda: (Sequential(("right", 1), ("left", 0)), Sequential(("left", 1), ("right", 0))), "cycle"),
    (lambda: (Coordination(("left", 1), ("right", 1)), Sequential(("left", 1), ("right", 0))), "cycle"),
    (lambda: (Coordination(("left", 1), ("right", 1)), Sequential(("right", 2), ("left", 0))), "cycle"),
    (lambda: (Sequential(("right", 5), ("left", 0)),), "arm 'right' has no subtask 5"),
    (lambda: (Sequential(("up", 0), ("left", 0)),), "unknown arm 'up'"),
    (lambda: (Sequential(("right", 0), ("right", 1)),), "both subtasks are on arm 'right'"),
    (lambda: (Coordination(("left", 0), ("right", 0), scheme="warp"),), "unknown scheme 'warp'"),
    (lambda: (Coordination(("left", 0), ("left", 1)),), "cannot be coordinated with itself"),
    (lambda: (Coordination(("left", 0), ("right", 0)), Coordination(("left", 0), ("right", 1))), "already"),
    (lambda: (Coordination(("left", 0), ("right", 0)), Sequential(("right", 1), ("left", 0), min_time_diff=2)),
     "may only wait before it starts"),
    (lambda: (Sequential(("right", 0), ("left", 0), min_time_diff=-2),), "min_time_diff"),
])
def test_bad_constraints_raise_one_line_at_spec_construction(constraints, message):
    with pytest.raises(ValueError, match=message) as err:
        TaskSpec(arms=ARMS, constraints=constraints())
    assert "\n" not in str(err.value)


def test_other_spec_rules():
    with pytest.raises(ValueError, match=r"last subtask of arm 'a'.*term_offset_range \(0, 0\)"):
        TaskSpec(arms={"a": (SubtaskSpec("x", "o", term_offset_range=(1, 2)),)})
    with pytest.raises(ValueError, match="select_source"):
        TaskSpec(arms=ARMS, select_source="per_subtask")
    ok = TaskSpec(arms=ARMS, constraints=(Sequential(["right", 0], ["left", 1], min_time_diff=3),))  # YAML lists
    assert ok.waits_for(("left", 1))[0].first == ("right", 0) and ok.coordination(("left", 1)) is None
    assert make_task(TASK).task_spec.coordination(("right", 2)).partner(("right", 2)) == ("left", 1)


def test_coordinated_segments_must_overlap_in_the_source(source):
    env = make_task(TASK)
    spec = replace(env.task_spec, constraints=(Coordination(("left", 1), ("right", 0)),))  # lift vs. box move
    with pytest.raises(DatasetError, match="do not overlap in time"):
        load_source(source, TASK, spec)
    bad = replace(env.task_spec, arms={**env.task_spec.arms, "left": (
        replace(env.task_spec.arms["left"][0], registration="spline"), env.task_spec.arms["left"][1])})
    with pytest.raises(ValueError, match="unknown registration 'spline'"):
        load_source(source, TASK, bad)


# --------------------------------------------------------------------------------------------------------------
# source side: per-arm segmentation and annotation
# --------------------------------------------------------------------------------------------------------------
def test_segments_per_arm_and_hand_annotation_of_one_arm(source, tmp_path):
    import shutil

    env, lib = _setup(source)
    ep = lib.episodes[0]
    (b_right0, b_right1), (b_left,) = lib.boundaries["right"][0], lib.boundaries["left"][0]
    assert ep.signals["box_placed"][b_right0] and not ep.signals["box_placed"][b_right0 - 1]
    assert ep.signals["right_grasped"][b_right1] and ep.signals["left_grasped"][b_left]
    assert b_left > b_right0, "in the demo the left arm grasps only after the box is off the cloth"
    copy = tmp_path / "annotated"
    shutil.copytree(source, copy)
    annotate(copy, env.task_spec, "left", {0: [b_left - 3]})
    again = load_source(copy, TASK, env.task_spec)
    assert again.boundaries["left"][0] == [b_left - 3]
    assert again.boundaries["right"][0] == [b_right0, b_right1]  # the other arm keeps its automatic boundaries
    with pytest.raises(DatasetError, match="no arm 'middle'"):
        annotate(copy, env.task_spec, "middle", {0: [10]})
    with pytest.raises(DatasetError, match="expected 2 boundaries"):
        annotate(copy, env.task_spec, "right", {0: [10]})


# --------------------------------------------------------------------------------------------------------------
# generation
# --------------------------------------------------------------------------------------------------------------
def test_bimanual_generation_succeeds_and_is_deterministic(source):
    env, lib = _setup(source)
    cfg = GenerationConfig(task=TASK, cameras=False)
    reg = Registrar(cfg)
    results = [run_attempt(env, lib, cfg, a, reg) for a in range(8)]
    assert sum(r.success for r in results) >= 6, [r.failure_reason for r in results]
    again = run_attempt(env, lib, cfg, 3, reg)
    np.testing.assert_array_equal(np.stack([f["action"] for f in again.frames]),
                                  np.stack([f["action"] for f in results[3].frames]))


def test_sequential_wait_starts_only_after_the_other_subtask_ended(source):
    env, lib = _setup(source)
    cfg = GenerationConfig(task=TASK, cameras=False)
    for a in range(5):
        res = run_attempt(env, lib, cfg, a)
        right_done, left = _rec(res, "right", 0), _rec(res, "left", 0)
        assert right_done.end_step > 0
        assert left.start_step >= right_done.end_step  # min_time_diff=-1: not even planned before
        held = _actions(res, "left")[: left.start_step]
        assert np.allclose(held, held[0]), "the waiting arm holds its pose"
    # without the constraint the left arm starts at once
    env, lib = _setup(source, constraints=(Coordination(("left", 1), ("right", 2)),))
    res = run_attempt(env, lib, cfg, 0)
    assert _rec(res, "left", 0).start_step == 0 < _rec(res, "right", 0).end_step


def test_sequential_min_time_diff_holds_before_the_end(source):
    n = 15  # more than the left arm's own lead: without the hold it would end before right/0 ended + n
    env, lib = _setup(source, constraints=(Sequential(("right", 0), ("left", 0), min_time_diff=n),
                                           Coordination(("left", 1), ("right", 2))))
    cfg = GenerationConfig(task=TASK, cameras=False)
    res = run_attempt(env, lib, cfg, 1)
    right_done, left = _rec(res, "right", 0), _rec(res, "left", 0)
    assert left.start_step == 0 < right_done.end_step  # planned at once ...
    assert left.end_step >= right_done.end_step + n  # ... but its last n steps only after the other ended
    acts = _actions(res, "left")
    t = right_done.end_step - 1  # the left arm stood still at its gate until then
    assert np.allclose(acts[t - 2: t + 1], acts[t])
    assert left.end_step - right_done.end_step == n  # it stood at the gate: exactly n steps left when released
    assert res.success, res.failure_reason


def test_coordination_one_episode_one_registration_and_lockstep_in_source_time(source):
    env, lib = _setup(source, constraints=(Sequential(("right", 0), ("left", 0)),
                                           Coordination(("left", 1), ("right", 2), scheme="replay")))
    cfg = GenerationConfig(task=TASK, cameras=False, distribution="source")
    for a in range(3):
        res = run_attempt(env, lib, cfg, a)
        left, right = _rec(res, "left", 1), _rec(res, "right", 2)
        assert left.source_episode == right.source_episode
        assert left.registration == right.registration == "tps" and left.registration_cost == right.registration_cost
        assert left.coordinated_with == "right/lift" and right.coordinated_with == "left/lift"
        assert left.scheme == right.scheme == "replay"
        assert left.start_step == right.start_step  # planned together
        # source-time alignment: the segment that starts later in the source starts later by the same amount
        assert right.segment_step - left.segment_step == right.window[0] - left.window[0] != 0
        ep = lib.episodes[left.source_episode]
        begin, end = max(left.segment_step, right.segment_step), min(left.end_step, right.end_step)
        assert end - begin >= 10
        for t in range(begin, end):
            frame = t - left.segment_step + left.window[0]
            assert frame == t - right.segment_step + right.window[0]
            for arm in ("left", "right"):  # replay: both arms play the same source frame at every step
                np.testing.assert_allclose(res.frames[t]["action"][(0 if arm == "left" else 10):][:3],
                                           ep.target_poses[arm][frame][:3, 3], atol=1e-6)


def test_coordination_transform_and_translate_move_both_arms_by_one_warp(source):
    cfg = GenerationConfig(task=TASK, cameras=False)
    env, lib = _setup(source)
    res = run_attempt(env, lib, cfg, 2)
    assert res.success, res.failure_reason
    left, right = _rec(res, "left", 1), _rec(res, "right", 2)
    assert (left.source_episode, left.registration_cost) == (right.source_episode, right.registration_cost)
    assert left.scheme == "transform" and _rec(res, "right", 0).registration == "rigid"
    env, lib = _setup(source, constraints=(Sequential(("right", 0), ("left", 0)),
                                           Coordination(("left", 1), ("right", 2), scheme="translate")))
    res = run_attempt(env, lib, cfg, 2)
    left, right = _rec(res, "left", 1), _rec(res, "right", 2)
    ep = lib.episodes[left.source_episode]
    shifts = []
    for rec in (left, right):
        steps = np.arange(rec.segment_step, rec.end_step)
        src = ep.target_poses[rec.arm][steps - rec.segment_step + rec.window[0]][:, :3, 3]
        shifts.append(_actions(res, rec.arm)[steps] - src)
    np.testing.assert_allclose(np.concatenate(shifts), np.broadcast_to(shifts[0][0], (sum(map(len, shifts)), 3)),
                               atol=1e-6)  # one translation for every step of both arms
    assert np.linalg.norm(shifts[0][0]) > 0.01  # D': the cloth moved, so did the pair


def test_coordination_without_synchronised_start_shares_the_choice_but_not_the_start(source):
    env, lib = _setup(source, constraints=(Sequential(("right", 0), ("left", 0)),
                                           Coordination(("left", 1), ("right", 2), synchronize_start=False)))
    res = run_attempt(env, lib, GenerationConfig(task=TASK, cameras=False), 0)
    left, right = _rec(res, "left", 1), _rec(res, "right", 2)
    assert (left.source_episode, left.registration_cost) == (right.source_episode, right.registration_cost)
    assert right.registration_s == 0.0 < left.registration_s  # registered once, for the pair's first
    # the right arm grasped its corner long before the left one did: it starts its lift at once, without waiting
    assert right.start_step == _rec(res, "right", 1).end_step < left.start_step
    assert right.segment_step - left.segment_step != right.window[0] - left.window[0]


def test_without_coordination_the_lift_is_out_of_step_and_tears_the_cloth(source):
    env, lib = _setup(source, constraints=(Sequential(("right", 0), ("left", 0)),))
    cfg = GenerationConfig(task=TASK, cameras=False)
    results = [run_attempt(env, lib, cfg, a) for a in range(4)]
    assert any(r.failure_detail == "torn" for r in results)


def test_shared_source_selection(source):
    cfg = GenerationConfig(task=TASK, cameras=False, selection_k=3)
    per_arm = [run_attempt(*_setup(source), cfg, a) for a in range(6)]
    assert any(len({r.source_episode for r in res.subtasks}) > 1 for res in per_arm)
    env, lib = _setup(source, select_source="shared")
    for a in range(6):
        res = run_attempt(env, lib, cfg, a)
        assert len({r.source_episode for r in res.subtasks}) == 1 and len(res.subtasks) == 5


def test_registration_per_subtask_by_mode(source):
    env, lib = _setup(source)
    for mode, expected in (("soft", {"right/0": "rigid", "left/0": "tps", "right/1": "tps"}),
                           ("mimicgen", {"right/0": "rigid", "left/0": "rigid", "right/1": "rigid"}),
                           ("soft-rpm", {"right/0": "rigid", "left/0": "tps_rpm", "right/1": "tps_rpm"})):
        res = run_attempt(env, lib, GenerationConfig(task=TASK, cameras=False, mode=mode), 0, record=False)
        got = {f"{r.arm}/{r.subtask}": r.registration for r in res.subtasks}
        assert {k: got[k] for k in expected} == expected, mode


def test_failures_name_one_arm_and_subtask(source):
    env, lib = _setup(source)
    cfg = GenerationConfig(task=TASK, cameras=False, mode="mimicgen")  # a rigid cloth frame misses corners
    labels = {f"{arm}/{s.name}" for arm in env.arms for s in env.task_spec.subtasks(arm)}
    missed = [r for r in (run_attempt(env, lib, cfg, a, record=False) for a in range(30))
              if r.failure_reason == "grasp_missed"]
    assert missed
    assert all(r.failure_subtask in labels for r in missed), [r.failure_subtask for r in missed]


def test_generate_writes_provenance_per_arm(source, tmp_path):
    from softmimicgen.run import RunConfig, generate

    out = tmp_path / "gen"
    stats = generate(RunConfig(str(source), str(out), GenerationConfig(task=TASK, cameras=False), num_demos=2,
                               max_attempts=4, workers=0, shard_size=2, show_progress=False))
    assert stats["num_success"] == 2
    for prov in read_provenance(out):
        assert prov["arms"] == [s.split("/")[0] for s in prov["subtasks"]]
        assert sorted(zip(prov["arms"], prov["subtask_indices"], strict=True)) == [
            ("left", 0), ("left", 1), ("right", 0), ("right", 1), ("right", 2)]
        assert prov["registrations"][prov["subtasks"].index("right/move_box")] == "rigid"
        lift = prov["subtasks"].index("left/lift")
        assert prov["coordinated_with"][lift] == "right/lift"
        assert prov["source_episodes"][lift] == prov["source_episodes"][prov["subtasks"].index("right/lift")]
    assert set(stats["registration_cost"]) == {"left/grasp_corner", "left/lift", "right/move_box",
                                               "right/grasp_corner", "right/lift"}
