"""``franka_rope`` and ``franka_cube_stack``: scripted demos succeed, nodes are stable, distributions differ.

Skipped as a whole when the Franka model cannot be found (set MENAGERIE_ROOT to a Menagerie copy).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from softmimicgen.sim.robots.panda import panda_available  # noqa: E402

if not panda_available():
    pytest.skip("Franka Panda model not found (set MENAGERIE_ROOT)", allow_module_level=True)

from softmimicgen.sim.registry import make_task  # noqa: E402

_ENVS = {}


def _env(name: str, **kwargs):
    key = (name, tuple(sorted(kwargs.items())))
    if key not in _ENVS:
        _ENVS[key] = make_task(name, cameras=(), **kwargs)
    return _ENVS[key]


def _run_demo(env, seed: int) -> tuple[bool, list[dict[str, bool]]]:
    env.reset(seed, "source")
    assert not env.is_success()
    demo = env.make_demonstrator(seed)
    signals = []
    steps = 0
    while (action := demo(env)) is not None:
        env.step(action)
        signals.append(env.subtask_signals())
        steps += 1
    assert steps <= env.max_episode_steps
    return env.is_success(), signals


@pytest.mark.parametrize("name", ["franka_rope", "franka_cube_stack"])
@pytest.mark.parametrize("seed", [0, 7])
def test_scripted_demo_succeeds(name, seed):
    env = _env(name)
    ok, signals = _run_demo(env, seed)
    assert ok, env.failure_reason()
    grasped = [s["grasped"] for s in signals]
    assert any(grasped) and not grasped[-1]  # grasped on the way, released at the end
    assert env.failure_reason() is None


@pytest.mark.parametrize("mode", ["attach", "pinch"])
def test_rope_sources_share_one_wrist_yaw_family(mode):
    """D's rope lies along world y (90 +- 3 deg): the demonstrator must not pick gripper yaws on both sides of the
    wrap (sources ~175 deg apart in wrist yaw break per-subtask source mixing). D' scenes too, bend included."""
    env = _env("franka_rope", grasp_mode=mode)
    yaws = []
    for seed, dist in [(s, "source") for s in range(12)] + [(s, "target") for s in range(1000, 1012)]:
        env.reset(seed, dist)
        rot = env.make_demonstrator(seed).segments[1].pose[:3, :3]  # the grasp pose
        yaws.append(np.degrees(np.arctan2(rot[1, 0], rot[0, 0])))
    yaws = np.array(yaws)
    assert np.all(np.abs(yaws[:12] - 90.0) < 10.0), yaws[:12]
    assert np.all((yaws[12:] > 0.0) & (yaws[12:] < 180.0)), yaws[12:]


def test_rope_nodes_and_env_state():
    env = _env("franka_rope")
    env.reset(0)
    nodes = env.object_nodes("rope")
    assert nodes.shape == (25, 3)
    assert np.all(np.abs(nodes[:, 2] - 0.008) < 0.003)  # lying on the table
    assert np.allclose(np.linalg.norm(np.diff(nodes, axis=0), axis=1), 0.02, atol=1e-3)
    assert env.env_node_indices.tolist() == list(range(0, 25, 2))
    obs = env.observation()
    assert np.allclose(obs["observation.environment_state"].reshape(-1, 3), nodes[::2], atol=1e-6)
    pose = env.object_pose("rope")
    assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)
    assert env.metadata()["grasp_mode"] == "attach"


def test_rope_target_distribution_bends_one_half():
    env = _env("franka_rope")
    env.reset(5, "target")
    nodes = env.object_nodes("rope")[:, :2]
    first, second = nodes[:13], nodes[12:]

    def bend(points):  # largest distance from the chord of the half
        chord = points[-1] - points[0]
        normal = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
        return np.abs((points - points[0]) @ normal).max()

    assert bend(first) > 0.01 and bend(second) < 0.005  # default variant bends the grasped half only
    env.reset(5, "source")
    assert bend(env.object_nodes("rope")[:, :2]) < 0.005


def test_rope_variants_and_pinch_build():
    env = _env("franka_rope", variant="straight")
    env.reset(2, "target")
    nodes = env.object_nodes("rope")
    assert np.linalg.norm(nodes[-1] - nodes[0]) > 0.47
    paper = _env("franka_rope", variant="paper")
    paper.reset(2, "target")
    nodes = paper.object_nodes("rope")
    assert np.linalg.norm(nodes[12, :2] - [0.55, 0.0]) < 0.02  # fixed half as in D
    assert np.linalg.norm(nodes[-1] - nodes[0]) < 0.47  # grasped half bent
    with pytest.raises(ValueError):
        make_task("franka_rope", cameras=(), variant="spiral")
    pinch = _env("franka_rope", grasp_mode="pinch")
    pinch.reset(0)
    assert pinch.metadata()["grasp_mode"] == "pinch" and pinch.attach is None


def test_cube_nodes_are_body_points():
    env = _env("franka_cube_stack")
    env.reset(1, "target")
    for name in ("cube_a", "cube_b"):
        nodes = env.object_nodes(name)
        pose = env.object_pose(name)
        assert nodes.shape == (14, 3)
        local = (nodes - pose[:3, 3]) @ pose[:3, :3]
        assert np.allclose(local, env._objects[name].local_nodes, atol=1e-9)
    assert env.metadata()["grasp_mode"] == "pinch"
    assert [s.object_ref for s in env.task_spec.subtasks("arm")] == ["cube_a", "cube_b"]


def _pad_rope_contacts(env) -> tuple[list[int], float]:
    """Per finger: contacts between its pad boxes and the rope; the deepest penetration among them (metres, >= 0)."""
    m, d = env.model, env.data
    fingers = env.eefs["arm"].finger_bodies.tolist()
    counts, depth = [0] * len(fingers), 0.0
    for i in range(d.ncon):
        c = d.contact[i]
        for k in (0, 1):
            if c.geom[k] in env.pad_geoms and c.flex[1 - k] == env.rope.flex_id:
                counts[fingers.index(m.geom_bodyid[c.geom[k]])] += 1
                depth = max(depth, -c.dist)
    return counts, depth


def test_rope_with_pinch_grasp_contact_quality():
    """The pads hold the rope with many contacts, shallow penetration, no vertex inside a pad and no slip."""
    from softmimicgen.sim.tasks.franka_rope import _box_distance

    env = _env("franka_rope", grasp_mode="pinch")
    env.reset(1, "source")
    demo = env.make_demonstrator(1)
    counts, depth, centre_gap, local = [], 0.0, np.inf, []
    while (action := demo(env)) is not None:
        env.step(action)
        c, dep = _pad_rope_contacts(env)
        nodes = env.rope.nodes(env.data)
        for g in env.pad_geoms:
            dist = _box_distance(nodes, env.data.geom_xpos[g], env.data.geom_xmat[g].reshape(3, 3),
                                 env.model.geom_size[g])
            centre_gap = min(centre_gap, dist.min())
        if env.subtask_signals()["grasped"]:
            counts.append(c)
            depth = max(depth, dep)
            local.append((np.linalg.inv(env.eef_pose()) @ np.r_[nodes[1], 1.0])[:3])  # grasped vertex, tool frame
    assert env.is_success(), env.failure_reason()
    counts = np.array(counts)
    assert len(counts) > 50  # held through the carry
    assert np.median(counts.sum(axis=1)) >= 10 and np.all(counts.sum(axis=1) >= 3)
    assert np.median(counts.min(axis=1)) >= 4  # both pads in contact, several pairs each
    assert depth < 0.003  # mm-level penetration of the 8 mm rope
    assert centre_gap > 0.005  # no vertex centre gets near, let alone into, a pad (no tunnelling)
    local = np.array(local)
    assert np.linalg.norm(local - local[0], axis=1).max() < 0.01  # the grasped vertex does not slip out
    assert env.pad_clearance() > env.finger_clearance and env.on_table()


def test_rope_success_needs_the_rope_on_the_table_and_off_the_fingers():
    from softmimicgen.sim.tasks.franka_rope import _box_distance

    assert np.allclose(_box_distance(np.array([[0.0, 0, 0], [0.3, 0, 0], [0.3, 0.4, 0]]), np.zeros(3), np.eye(3),
                                     np.array([0.1, 0.2, 0.3])), [-0.1, 0.2, np.hypot(0.2, 0.2)])
    env = _env("franka_rope")
    ok, _ = _run_demo(env, 0)
    assert ok, env.failure_reason()
    nodes = env.rope.nodes(env.data)
    for lift, expected in ((0.004, None), (0.007, "rope_off_table")):  # 5 mm tolerance above the resting height
        moved = nodes.copy()
        moved[5, 2] += lift
        env.rope.set_vertices(env.data, moved)
        mujoco.mj_forward(env.model, env.data)
        assert env.failure_reason() == expected
    gap = env.pad_clearance()
    moved = nodes.copy()
    moved[8] = env.data.geom_xpos[env.pad_geoms[0]]  # a vertex at a pad's centre: overlap
    env.rope.set_vertices(env.data, moved)
    mujoco.mj_forward(env.model, env.data)
    assert env.pad_clearance() < -env.rope.config.radius
    env.rope.set_vertices(env.data, nodes)
    mujoco.mj_forward(env.model, env.data)
    assert env.failure_reason() is None
    env.finger_clearance = gap + 0.001  # the same end state fails when the pads must be farther than they are
    try:
        assert env.failure_reason() == "stuck_to_finger"
    finally:
        env.finger_clearance = 0.01


def test_cube_stack_with_attach_grasp():
    env = _env("franka_cube_stack", grasp_mode="attach")
    ok, signals = _run_demo(env, 3)
    assert ok, env.failure_reason()
    assert any(s["grasped"] for s in signals) and env.attached_body() is None


@pytest.mark.parametrize("close", ["still", "creep"])
@pytest.mark.parametrize("mode", ["pinch", "attach"])
def test_cube_grasp_end_lift_puts_the_boundary_at_the_top_of_the_lift(mode, close):
    """``grasp_end="lift"``: the grasp subtask's end (the ``grasped`` rise + any sampled offset) finds the tool at the
    top of the scripted lift with A held; the default ends it with A still on the table (the dragging demos). The
    same with the demonstrator's creeping close (the source recorded with ``close="creep"``)."""
    default = _env("franka_cube_stack", grasp_mode=mode, close=close)
    lift = _env("franka_cube_stack", grasp_mode=mode, grasp_end="lift", close=close)
    assert default.task_spec.arms["arm"][0].term_offset_range == (2, 5)  # unchanged default
    assert lift.task_spec.arms["arm"][1] == default.task_spec.arms["arm"][1]
    lift.reset(0, "source")
    pb = lift.data.xpos[lift.cube_b.body_id].copy()
    demo = lift.make_demonstrator(0)
    tool, held = [], []
    while (action := demo(lift)) is not None:
        lift.step(action)
        tool.append(lift.eef_pose()[:3, 3].copy())
        held.append(lift.subtask_signals()["grasped"])
    assert lift.is_success(), lift.failure_reason()
    z = [p[2] for p in tool]
    rise = held.index(True)
    for name, env, (lo_z, hi_z) in (("lift", lift, (0.12, 0.14)), ("grasp", default, (0.0, 0.04))):
        lo, hi = env.task_spec.arms["arm"][0].term_offset_range
        for off in range(lo, hi + 1):
            assert held[rise + off], (name, off)
            assert lo_z < z[rise + off] < hi_z, (name, off, z[rise + off])
    with pytest.raises(ValueError, match="grasp_end"):
        make_task("franka_cube_stack", cameras=(), grasp_end="lifted")

    # transit="direct": the place segment starts after the carry, with the tool above B (the rise, the sampled
    # offset and skip_head frames on); the default keeps the whole segment
    direct = _env("franka_cube_stack", grasp_mode=mode, grasp_end="lift", transit="direct", close=close)
    assert default.task_spec.arms["arm"][1].skip_head == lift.task_spec.arms["arm"][1].skip_head == 0
    skip = direct.task_spec.arms["arm"][1].skip_head
    assert skip == direct.CARRY_STEPS
    lo, hi = direct.task_spec.arms["arm"][0].term_offset_range
    for off in range(lo, hi + 1):
        p = tool[rise + off + skip]
        assert np.linalg.norm(p[:2] - pb[:2]) < 0.015 and p[2] > 0.12, (off, p, pb)
    for bad in ({"transit": "direct"}, {"grasp_end": "lift", "transit": "straight"}):
        with pytest.raises(ValueError, match="transit"):
            make_task("franka_cube_stack", cameras=(), **bad)


@pytest.mark.parametrize("mode", ["pinch", "attach"])
def test_cube_close_creep_rises_at_constant_speed_and_keeps_the_lift_top(mode):
    """``close="still"`` (default) holds the target at grasp height through the close; ``"creep"`` raises it
    ``CLOSE_CREEP_STEP`` every close step, and both reach the same lift top at the same step. Rolled out (pinch),
    the tool rises in every close step and A rises with it, held."""
    targets = {}
    for close in ("still", "creep"):
        env = _env("franka_cube_stack", grasp_mode=mode, close=close)
        env.reset(2, "source")
        demo, plan = env.make_demonstrator(2), []
        while (action := demo(env)) is not None:  # the targets only: the demonstrator plans open loop
            plan.append(action[:3])
        targets[close] = np.array(plan)
    still, creep = targets["still"], targets["creep"]
    n = 12 if mode == "pinch" else 4
    assert len(still) == len(creep)
    close = slice(40, 40 + n)  # approach 24 + descent 16 steps, then the close
    np.testing.assert_allclose(still[close, 2], still[39, 2])
    np.testing.assert_allclose(np.diff(creep[39:40 + n, 2]), env.CLOSE_CREEP_STEP, atol=1e-6)  # float32 actions
    np.testing.assert_allclose(creep[:40], still[:40])
    np.testing.assert_allclose(creep[40 + n + 15:], still[40 + n + 15:])  # same lift top (13 cm) and all after
    assert creep[40 + n + 15, 2] == pytest.approx(0.13)
    if mode == "pinch":
        env.reset(2, "source")
        demo = env.make_demonstrator(2)
        tool, cube, held = [], [], []
        for _ in range(40 + n):
            env.step(demo(env))
            tool.append(env.eef_pose()[2, 3])
            cube.append(env.data.xpos[env.cube_a.body_id][2])
            held.append(env.subtask_signals()["grasped"])
        assert np.all(np.diff(tool[40:]) > 0.0003) and all(held[40:]), (tool[40:], held[40:])
        assert cube[-1] - cube[39] > 0.01  # A left the table with the tool during the close
    assert env.close_mode == "creep" and callable(env.close)  # the option does not shadow the env's close()
    for bad in ("creeping", None):
        with pytest.raises(ValueError, match="close must be"):
            make_task("franka_cube_stack", cameras=(), close=bad)
