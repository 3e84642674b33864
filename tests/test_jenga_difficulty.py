"""``franka_jenga`` at full difficulty: the pink block starts fully inside the tower, the whip's shape and grip vary
in D', the whip is held by friction in pinch mode (welded in attach mode), and success needs the rest of the tower
standing.

Skipped as a whole when the Franka model cannot be found (set MENAGERIE_ROOT to a Menagerie copy).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from softmimicgen.sim.robots.panda import panda_available

if not panda_available():
    pytest.skip("Franka Panda model not found (set MENAGERIE_ROOT)", allow_module_level=True)

from softmimicgen.sim.objects.jenga import rect_overlap  # noqa: E402
from softmimicgen.sim.registry import make_task  # noqa: E402
from softmimicgen.sim.tasks.franka_jenga import WHIP_RANGES  # noqa: E402

_ENVS: dict[str, object] = {}


def _env(mode: str = "pinch"):
    if mode not in _ENVS:
        _ENVS[mode] = make_task("franka_jenga", cameras=(), grasp_mode=mode)
    return _ENVS[mode]


def _hold(env, gripper: float) -> np.ndarray:
    return env.target_to_action({"arm": env.eef_pose()}, {"arm": gripper})


def test_default_is_pinch_and_attach_is_offered():
    assert _env("pinch").grasp_mode == "pinch" and _env("attach").grasp_mode == "attach"


@pytest.mark.parametrize("distribution", ["source", "target"])
def test_pink_starts_fully_inside_the_tower(distribution):
    env = _env()
    for seed in range(3):
        env.reset(seed, distribution)
        inner = env.tower.footprint(env.data, -0.001)  # 1 mm inside the tower's own footprint
        corners = env.pink.corners_xy(env.data)
        assert rect_overlap(corners, inner)
        # every corner lies within the footprint square (tower frame), i.e. nothing sticks out
        xy, yaw = env.tower.tower_frame(env.data)
        c, s = np.cos(yaw), np.sin(yaw)
        rel = corners - xy
        local = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=1)
        assert np.all(np.abs(local) <= 0.5 * env.tower.config.length + 1e-3), local
        assert not env.is_success() and env.failure_reason() == "pink_in_tower"
        assert env.subtask_signals()["tower_standing"]


def test_whip_shape_and_grip_vary_in_target_within_stated_ranges():
    env = _env()
    shapes, grips, hangs = [], [], []
    for seed in range(6):
        env.reset(seed, "target")
        shapes.append(env.whip.model_state())
        grips.append(env._grip.copy())
        hangs.append(env.eef_pose()[2, 3] - env.whip.tip(env.data)[2])
    shapes, grips = np.array(shapes), np.array(grips)
    r = WHIP_RANGES["target"]
    for k, name in enumerate(("length", "stiffness", "tip_mass")):
        assert np.all((shapes[:, k] >= r[name][0]) & (shapes[:, k] <= r[name][1])), name
        assert np.ptp(shapes[:, k]) > 0.2 * (r[name][1] - r[name][0]), name  # it really varies
    assert np.all(np.abs(grips[:, 0]) <= r["grip"][1]) and np.ptp(grips[:, 0]) > 0.002
    assert np.all(np.abs(grips[:, 1]) <= r["tilt"][1]) and np.ptp(grips[:, 1]) > np.deg2rad(3)
    assert np.ptp(hangs) > 0.005  # the tip hangs at different heights below the tool


def test_whip_length_and_stiffness_edit_the_model():
    env = _env()
    env.reset(0, "source")
    whip = env.whip
    base_bend = env.model.flex_bending[whip._bend].copy()
    whip.set_shape(1.05, 2.0, 0.01)
    assert np.allclose(env.model.flexedge_length0[whip._edges], whip._length0 * 1.05)
    changed = whip._bend_mask
    assert changed.any() and not changed.all()
    assert np.allclose(env.model.flex_bending[whip._bend][changed], whip._bending0[changed] * 2.0)
    assert np.array_equal(env.model.flex_bending[whip._bend][~changed], base_bend[~changed])
    tip = env.model.flex_vertbodyid[whip._vadr + whip.num_vertices - 1]
    assert env.model.body_mass[tip] == pytest.approx(whip._tip_mass0 + 0.01)
    whip.set_shape(1.0, 1.0, 0.0)


def test_longer_whip_hangs_lower():
    env = _env()
    drops = []
    for scale in (0.97, 1.03):
        env.reset(0, "source")
        env.whip.set_shape(scale, 1.0, 0.0)
        env.whip.place(env.data, env.whip.handle_pose(env.data))
        mujoco.mj_forward(env.model, env.data)
        for _ in range(15):
            env.step(_hold(env, 1.0))
        drops.append(env.whip.handle_pose(env.data)[2, 3] - env.whip.tip(env.data)[2])
    free = env.whip.config.free_length
    assert drops[1] - drops[0] == pytest.approx(0.06 * free, abs=0.004)


def test_state_restore_carries_the_whip_shape():
    env = _env()
    env.reset(3, "target")
    state = env.get_state()
    shape = env.whip.model_state()
    act = _hold(env, 1.0)
    env.step(act)
    after = env.get_state()
    env.reset(4, "target")
    assert not np.allclose(env.whip.model_state(), shape)
    env.set_state(state)
    assert np.array_equal(env.whip.model_state(), shape)
    env.step(act)
    assert np.array_equal(env.get_state(), after)


def test_pinch_holds_by_friction_only():
    env = _env("pinch")
    env.reset(0, "source")
    m = env.model
    handle = env.whip.handle_id
    ties = [e for e in range(m.neq) if m.eq_type[e] in (mujoco.mjtEq.mjEQ_WELD, mujoco.mjtEq.mjEQ_CONNECT)
            and handle in (m.eq_obj1id[e], m.eq_obj2id[e])]
    assert not ties, "nothing ties the whip to the hand in pinch mode"
    for _ in range(20):
        env.step(_hold(env, 1.0))
    assert env.handle_slip() < 0.003 and env.subtask_signals()["whip_held"]
    for _ in range(12):
        env.step(_hold(env, 0.0))  # open: the whip falls out of the hand
    assert env.handle_slip() > env.drop_distance
    assert not env.is_grasping()


def test_attach_welds_the_handle():
    env = _env("attach")
    env.reset(0, "source")
    assert env.attached_body() == env.whip.handle_body
    for _ in range(20):
        env.step(_hold(env, 1.0))
    assert env.handle_slip() < 1e-3


def test_success_needs_the_rest_standing():
    env = _env()
    env.reset(1, "source")
    d, m = env.data, env.model
    tower = env.tower
    # rebuild the tower where it stands with the pink block pushed 0.2 m along its length: out of footprint + margin
    xy, yaw = tower.tower_frame(d)
    tower.set_pose(d, xy, yaw, 0.2)
    mujoco.mj_forward(m, d)
    assert env.pink_outside()
    assert env.is_success(), env.failure_reason()
    # now knock a top-layer block down by 3 cm: the rest is no longer standing
    q = tower._free_qadr[(3, 1)]  # the middle top block
    d.qpos[q + 2] -= 0.03
    mujoco.mj_forward(m, d)
    assert not env.subtask_signals()["tower_standing"]
    assert not env.is_success() and env.failure_reason() == "tower_toppled"
    assert env.early_failure({"arm": "whip_out_pink"}) == "tower_toppled"  # 3 cm down: certainly fallen


def test_no_early_failure_while_standing():
    env = _env()
    env.reset(2, "target")
    assert env.early_failure({"arm": None}) is None


def test_sleeping_tower_restores_exactly_into_a_fresh_env():
    """``physics="sleep"``: the resting tower falls asleep; a state saved mid-episode (sleep state included) and
    restored into another env continues bit-identically, and the trees asleep at the save are asleep again."""
    env = make_task("franka_jenga", cameras=(), physics="sleep")
    assert env.model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP
    env.reset(0, "target")
    demo = env.make_demonstrator(0)
    actions = [demo(env) for _ in range(14)]
    for a in actions[:8]:
        env.step(a)
    saved, asleep = env.get_state(), env.data.tree_asleep.copy()
    assert (asleep >= 0).sum() >= 10  # the tower blocks sleep while the whip is carried
    for a in actions[8:]:
        env.step(a)
    end = env.get_state()
    other = make_task("franka_jenga", cameras=(), physics="sleep")
    other.reset(5, "target")
    other.set_state(saved)
    np.testing.assert_array_equal(other.data.tree_asleep, asleep)
    for a in actions[8:]:
        other.step(a)
    np.testing.assert_array_equal(other.get_state(), end)
