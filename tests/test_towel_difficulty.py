"""``franka_towel`` at full difficulty: a physical pinch grasp that folds, honest success after release, failing fast
on a missed pinch, the ``selfcollide`` parameter (layers stay apart) and the solver presets.

Skipped as a whole when the Franka model cannot be found (set MENAGERIE_ROOT to a Menagerie copy).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from softmimicgen.sim.robots.panda import panda_available

if not panda_available():
    pytest.skip("Franka Panda model not found (set MENAGERIE_ROOT)", allow_module_level=True)

from softmimicgen.sim.objects.cloth import TowelConfig  # noqa: E402
from softmimicgen.sim.tasks.franka_towel import FrankaTowelTask  # noqa: E402

_ENVS: dict[tuple, FrankaTowelTask] = {}


def _env(**kwargs) -> FrankaTowelTask:
    key = tuple(sorted(kwargs.items()))
    if key not in _ENVS:
        _ENVS[key] = FrankaTowelTask(cameras=(), **kwargs)
    return _ENVS[key]


def _pad_contacts(env: FrankaTowelTask) -> tuple[int, float]:
    """(pad-towel contacts, deepest penetration in m) this step."""
    m, d = env.model, env.data
    fingers = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in ("panda/left_finger", "panda/right_finger")}
    count, depth = 0, 0.0
    for i in range(d.ncon):
        c = d.contact[i]
        for k in (0, 1):
            if c.flex[k] == env.towel.flex_id and c.geom[1 - k] >= 0 and m.geom_bodyid[c.geom[1 - k]] in fingers:
                count += 1
                depth = max(depth, -float(c.dist))
    return count, depth


def _run_pinch_demo(env: FrankaTowelTask, seed: int) -> list[tuple[int, float, float]]:
    """Run the scripted demo; per grasped step (pad contacts, penetration m, pad clearance m)."""
    env.reset(seed, "source")
    demo = env.make_demonstrator(seed)
    grasped = []
    while (action := demo(env)) is not None:
        env.step(action)
        if env.subtask_signals()["grasped"]:
            count, depth = _pad_contacts(env)
            grasped.append((count, depth, env.pad_clearance()))
    return grasped


def test_pinch_demo_folds_with_a_physical_grasp():
    env = _env(grasp_mode="pinch")
    assert env.attach is None  # no equality: the pads hold the cloth by friction
    grasped = _run_pinch_demo(env, 0)
    assert env.is_success(), env.failure_reason()
    assert len(grasped) >= 40  # held through the carry (the arc is 50 steps)
    counts = np.array([g[0] for g in grasped])
    assert counts.min() >= 2 and counts.mean() >= 4
    # the pad margin keeps the cloth surface out of the pads: no penetration past the towel radius, no vertex inside
    assert max(g[1] for g in grasped) < env.towel.config.radius
    assert min(g[2] for g in grasped) > -env.towel.config.radius
    assert env.pad_clearance() > env.release_clearance  # let go of at the end


def test_cloth_left_on_a_finger_fails():
    env = _env(grasp_mode="pinch")
    _run_pinch_demo(env, 0)
    assert env.failure_reason() is None
    # put one vertex of the folded towel against a pad (the tool is 15 cm up): success must notice
    nodes = env.towel.nodes(env.data)
    pad = env._pad_boxes[0]
    nodes[env.grasp_corner] = env.data.geom_xpos[pad]
    env.towel.set_vertices(env.data, nodes)
    mujoco.mj_forward(env.model, env.data)
    assert env.pad_clearance() < 0
    assert env.failure_reason() == "stuck_to_finger"
    assert not env.is_success()


def test_pinch_in_the_air_reports_a_miss_once_the_fingers_settle():
    env = _env(grasp_mode="pinch")
    env.reset(0, "source")
    above = env.eef_pose()
    seen = []
    for _ in range(20):
        env.step(env.pose_action(above, 1.0))
        seen.append(env.is_grasping())
    assert seen[0] is None  # still closing: the task cannot tell yet
    assert seen[-1] is False  # closed on nothing: the generator's grasp monitor fails the attempt


def test_selfcollide_parameter_and_layers_stay_apart():
    assert TowelConfig().selfcollide == "none"  # the shared cloth default (yam_towel, g1_towel_unfold) is unchanged
    env = _env(grasp_mode="pinch", selfcollide="auto")
    assert env.towel.config.selfcollide == "auto"
    assert env.model.flex_selfcollide[env.towel.flex_id] != 0
    _run_pinch_demo(env, 0)
    assert env.is_success(), env.failure_reason()
    low, median = env.layer_gap()
    r = env.towel.config.radius
    assert low > r and median > 1.5 * r  # the top layer rests on the bottom one, ~2 radii above it
    with pytest.raises(ValueError):
        FrankaTowelTask(cameras=(), physics="bogus")


def test_physics_presets():
    fast, legacy = _env(physics="fast"), _env(physics="legacy")
    assert fast.model.opt.solver == mujoco.mjtSolver.mjSOL_CG and fast.model.opt.tolerance == pytest.approx(1e-5)
    assert legacy.model.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert legacy.model.opt.tolerance == pytest.approx(1e-8)


def test_defaults_by_grasp_mode():
    """attach: 2.5 ms step and frictionless layers (towel condim 1, table contact keeps condim 3); pinch: unchanged."""
    attach, pinch = _env(grasp_mode="attach"), _env(grasp_mode="pinch")
    assert attach.physics == "step25" and attach.model.opt.timestep == pytest.approx(0.0025) and attach.n_substeps == 20
    assert not attach.layer_friction and attach.model.flex_condim[attach.towel.flex_id] == 1
    assert attach.settle_steps == 40  # 0.1 s, as at 2 ms
    assert pinch.physics == "fast" and pinch.model.opt.timestep == pytest.approx(0.002) and pinch.layer_friction
    assert pinch.model.flex_condim[pinch.towel.flex_id] == 3
    assert _env(grasp_mode="attach", layer_friction=True).model.flex_condim[attach.towel.flex_id] == 3


def test_frictionless_layers_fold_and_stay_apart():
    """The attach default folds the scripted demo in D, the top layer resting on the bottom one (not through it)
    and its table contacts still carrying friction (condim 3)."""
    env = _env(grasp_mode="attach")
    env.reset(0, "source")
    demo = env.make_demonstrator(0)
    while (action := demo(env)) is not None:
        env.step(action)
    assert env.is_success(), env.failure_reason()
    low, median = env.layer_gap()
    r = env.towel.config.radius
    assert low > r and median > 1.5 * r
    d = env.data
    dims = {(int(d.contact.dim[i]), int(d.contact.geom[i][0] >= 0 or d.contact.geom[i][1] >= 0)) for i in range(d.ncon)}
    assert (1, 0) in dims and (3, 1) in dims  # towel-towel frictionless, towel-table with friction
