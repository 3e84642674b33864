"""The authored dVRK PSM model: forward kinematics against the published modified-DH table, the remote centre of
motion, the forceps, and the PSM tasks' own checks (the task contract suite covers the rest)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from softmimicgen.sim.robots.psm import PSM, PSM_DH, TIP_TO_TOOL, prepare_psm_spec, psm_robot

# The dVRK PSM (large needle driver) modified-DH table, written out again here (not imported) so that a wrong
# row in the model code is caught: (alpha, a, theta offset, d offset, prismatic), radians / metres.
DVRK_TABLE = [
    (np.pi / 2, 0.0, np.pi / 2, 0.0, False),
    (-np.pi / 2, 0.0, -np.pi / 2, 0.0, False),
    (np.pi / 2, 0.0, 0.0, -0.4318, True),
    (0.0, 0.0, 0.0, 0.4162, False),
    (-np.pi / 2, 0.0, -np.pi / 2, 0.0, False),
    (-np.pi / 2, 0.0091, -np.pi / 2, 0.0, False),
]
TIP = (-np.pi / 2, 0.0, 0.0, 0.0102)


def _modified_dh(alpha, a, theta, d):
    """Craig's convention: RotX(alpha) TransX(a) RotZ(theta) TransZ(d)."""
    rx = np.eye(4)
    rx[1:3, 1:3] = [[np.cos(alpha), -np.sin(alpha)], [np.sin(alpha), np.cos(alpha)]]
    tx = np.eye(4)
    tx[0, 3] = a
    rz = np.eye(4)
    rz[:2, :2] = [[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]]
    tz = np.eye(4)
    tz[2, 3] = d
    return rx @ tx @ rz @ tz


def _table_fk(q):
    pose = np.eye(4)
    for qi, (alpha, a, theta0, d0, prismatic) in zip(q, DVRK_TABLE, strict=True):
        link = _modified_dh(alpha, a, theta0, d0 + qi) if prismatic else _modified_dh(alpha, a, theta0 + qi, d0)
        pose = pose @ link
    return pose @ _modified_dh(*TIP)


@pytest.fixture(scope="module")
def psm():
    model = prepare_psm_spec().compile()
    return model, mujoco.MjData(model)


def _set(model, data, q):
    for name, value in zip(PSM.arm_joints, q, strict=True):
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = value
    mujoco.mj_kinematics(model, data)


def test_forward_kinematics_match_the_dh_table(psm):
    model, data = psm
    rng = np.random.default_rng(0)
    site = model.site(PSM.tool_site).id
    for _ in range(200):
        q = np.array([rng.uniform(link.lower, link.upper) for link in PSM_DH[:6]])
        _set(model, data, q)
        tip = _table_fk(q)
        assert np.linalg.norm(data.site_xpos[site] - tip[:3, 3]) < 1e-4  # < 0.1 mm
        tool = tip @ TIP_TO_TOOL
        assert np.allclose(data.site_xmat[site].reshape(3, 3), tool[:3, :3], atol=1e-6)


def test_joint_ranges_and_order_follow_the_dvrk(psm):
    model, _ = psm
    kinds = [model.jnt_type[model.joint(n).id] for n in PSM.arm_joints]
    hinge, slide = mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE
    assert kinds == [hinge, hinge, slide, hinge, hinge, hinge]
    assert np.allclose(model.jnt_range[model.joint("insertion").id], [0.0, 0.24])
    assert model.nu == 7 and all(model.body_gravcomp[1:] == 1.0)
    assert {int(t) for t in model.geom_type[model.geom_contype > 0]} <= {int(mujoco.mjtGeom.mjGEOM_CAPSULE),
                                                                      int(mujoco.mjtGeom.mjGEOM_BOX)}


def test_shaft_passes_through_the_remote_centre(psm):
    """The shaft axis (DH frame 4 z) passes through the RCM (base origin) for any outer yaw / pitch / insertion."""
    model, data = psm
    rng = np.random.default_rng(1)
    shaft = model.body("tool_roll_link").id
    for _ in range(50):
        q = np.array([rng.uniform(link.lower, link.upper) for link in PSM_DH[:6]])
        _set(model, data, q)
        p, z = data.xpos[shaft], data.xmat[shaft].reshape(3, 3)[:, 2]
        distance = np.linalg.norm(p - (p @ z) * z)  # distance of the base origin from the shaft line
        assert distance < 1e-9


def test_jaws_open_and_close_symmetrically():
    from softmimicgen.sim.registry import make_task

    env = make_task("psm_tissue", cameras=())
    env.reset(0, "source")
    e = env.eefs["arm"]
    assert env.gripper_closure() < 0.05
    hold = env.eef_pose()
    for _ in range(10):
        env.step(env.pose_action(hold, 1.0))
    q = env.data.qpos[e.finger_qadr]
    assert env.gripper_closure() > 0.95 and abs(q[0] + q[1]) < 1e-3


def test_second_psm_is_a_second_mount():
    from softmimicgen.sim.scene import compose_robots

    model = compose_robots([psm_robot(prefix="left/", mount_pos=(0.45, 0.1, 0.12)),
                            psm_robot(prefix="right/", mount_pos=(0.45, -0.1, 0.12))])
    assert model.joint("left/insertion").id >= 0 and model.joint("right/insertion").id >= 0


def test_tissue_layout_survives_save_restore():
    from softmimicgen.sim.registry import make_task

    env = make_task("psm_tissue", cameras=())
    env.reset(3, "target")
    state, layout = env.get_state(), env.tissue.layout
    env.reset(4, "target")
    assert env.tissue.layout != layout
    env.set_state(state)
    assert env.tissue.layout == layout and np.array_equal(env.get_state(), state)


def test_tissue_is_not_retracted_without_a_grasp():
    """Lifting the forceps without closing them leaves the tissue down: success needs the tissue itself up."""
    from softmimicgen.sim.registry import make_task

    env = make_task("psm_tissue", cameras=())
    env.reset(0, "source")
    up = env.eef_pose()
    up[2, 3] += 0.01
    for _ in range(20):
        env.step(env.pose_action(up, 0.0))
    assert env.failure_reason() == "not_lifted"


def _run_demo(env, seed: int, distribution: str = "source", stop_at: int | None = None) -> None:
    env.reset(seed, distribution)
    demo = env.make_demonstrator(seed)
    steps = 0
    while (action := demo(env)) is not None and (stop_at is None or steps < stop_at):
        env.step(action)
        steps += 1


def test_forceps_clamp_holds_the_thread_direction_and_releases():
    """The closed forceps hold two neighbouring thread vertices: the held segment keeps its direction in the tool
    frame while the instrument rolls and moves; opening releases both."""
    from softmimicgen.sim.registry import make_task

    env = make_task("psm_threading", cameras=())
    _run_demo(env, 0, stop_at=45)  # grasped and lifting
    assert env.attached_body() == "thread_4" and env._clamp == 3
    def held_direction():
        p = env.thread.nodes(env.data)
        d = p[3] - p[4]
        return env.eef_pose()[:3, :3].T @ (d / np.linalg.norm(d))
    before = held_direction()
    _run_demo(env, 0, stop_at=90)  # rolled onto the ring axis and pulled halfway
    assert np.degrees(np.arccos(np.clip(before @ held_direction(), -1, 1))) < 5.0
    for _ in range(5):
        env.step(env.pose_action(env.eef_pose(), 0.0))
    assert env.attached_body() is None and env._clamp == -1
    assert not env.data.eq_active[env._clamp_eq].any()


def test_threading_fails_when_the_thread_stops_short():
    """Stopping early in the pull (~2 cm before the ring) leaves the tip outside it: ``not_through``."""
    from softmimicgen.sim.registry import make_task

    env = make_task("psm_threading", cameras=())
    _run_demo(env, 0, stop_at=80)
    radial, tip_past = env.threading()
    assert tip_past < env.tip_margin and env.failure_reason() == "not_through"
