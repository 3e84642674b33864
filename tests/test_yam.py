"""The i2rt YAM robot part: two arms composed by MjSpec attach, names, gripper mapping, masks, grasp site frame."""

import mujoco
import numpy as np
import pytest
from softmimicgen.sim.arena import CONTACT_DEFORMABLE, CONTACT_ROBOT
from softmimicgen.sim.robots.yam import (
    FINGER_OPEN,
    GRIPPER_CTRL_CLOSED,
    GRIPPER_CTRL_OPEN,
    YAM,
    prepare_yam_spec,
    yam_available,
    yam_robot,
)

pytestmark = pytest.mark.skipif(not yam_available(), reason="i2rt_yam model not available (set MENAGERIE_ROOT)")

MOUNTS = {"left": (0.0, 0.34, 0.0), "right": (0.0, -0.34, 0.0)}


def _two_yams(grasp_mode: str = "attach") -> tuple[mujoco.MjModel, dict]:
    spec = mujoco.MjSpec()
    robots = {arm: yam_robot(prefix=f"{arm}/", mount_pos=pos, eef_name=arm) for arm, pos in MOUNTS.items()}
    for robot in robots.values():
        frame = spec.worldbody.add_frame(pos=list(robot.mount_pos), quat=list(robot.mount_quat))
        part = robot.build(grasp_mode)
        part.option.integrator = spec.option.integrator
        spec.attach(part, frame=frame, prefix=robot.prefix)
    return spec.compile(), robots


def test_two_yams_compose_with_prefixes():
    model, robots = _two_yams()
    names = {model.joint(j).name for j in range(model.njnt)}
    assert model.njnt == 16 and model.nu == 14 and model.nq == 16
    for arm, robot in robots.items():
        eef = robot.end_effectors[0]
        assert eef.name == arm and len(eef.arm_joints) == 6 and eef.command.width == 1
        for joint in (*eef.arm_joints, *eef.command.finger_joints):
            assert robot.name_of(joint) in names
        for act in (*eef.arm_actuators, eef.command.actuator):
            assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, robot.name_of(act)) >= 0
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, robot.name_of(eef.site)) >= 0
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, robot.name_of(eef.wrist_camera)) >= 0
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, robot.name_of(robot.base_body)) >= 0
    # the finger coupling (right = -left) exists once per arm; the model's spotlight is gone
    assert model.neq == 2 and np.allclose(model.eq_data[:, 1], -1.0)
    assert model.nlight == 0
    assert np.all(model.body_gravcomp[1:] == 1.0)


def test_gripper_ctrl_opens_and_closes_the_fingers():
    model, robots = _two_yams()
    data = mujoco.MjData(model)
    grip = robots["left"].end_effectors[0].command
    act = model.actuator("left/" + grip.actuator).id
    lf = model.jnt_qposadr[model.joint("left/" + grip.finger_joints[0]).id]
    rf = model.jnt_qposadr[model.joint("left/" + grip.finger_joints[1]).id]
    for ctrl, expected in ((GRIPPER_CTRL_OPEN, FINGER_OPEN), (GRIPPER_CTRL_CLOSED, 0.0)):
        data.ctrl[act] = ctrl
        mujoco.mj_step(model, data, nstep=400)
        assert data.qpos[lf] == pytest.approx(expected, abs=3e-3)
        assert data.qpos[rf] == pytest.approx(-expected, abs=3e-3)
    assert grip.ctrl_open == GRIPPER_CTRL_OPEN and grip.finger_open == (FINGER_OPEN, -FINGER_OPEN)


def test_collision_masks_and_home_pose():
    for mode in ("attach", "pinch"):
        model = prepare_yam_spec(grasp_mode=mode).compile()
        tips = {model.body(b).id for b in YAM.finger_bodies}
        for g in range(model.ngeom):
            if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
                continue
            assert model.geom_contype[g] == CONTACT_ROBOT
            touches_flex = bool(model.geom_conaffinity[g] & CONTACT_DEFORMABLE)
            assert touches_flex == (mode == "pinch" and model.geom_bodyid[g] in tips)
    data = mujoco.MjData(model)
    data.qpos[[model.jnt_qposadr[model.joint(j).id] for j in YAM.arm_joints]] = YAM.home
    mujoco.mj_kinematics(model, data)
    rot = data.site_xmat[model.site(YAM.grasp_site).id].reshape(3, 3)
    pos = data.site_xpos[model.site(YAM.grasp_site).id]
    assert rot[2, 2] < -0.95  # approach (site z) points down at home
    assert 0.15 < pos[0] < 0.3 and abs(pos[1]) < 1e-6 and 0.1 < pos[2] < 0.2
    # gains raised and damped
    kp = model.actuator_gainprm[model.actuator("joint2").id, 0]
    assert kp > 100 and model.actuator_biasprm[model.actuator("joint2").id, 2] < 0


def test_yam_towel_fails_while_a_corner_is_still_held():
    """The fold is judged on the towel and both hands: a folded towel still hanging from a gripper is a failure."""
    from softmimicgen.sim.registry import make_task

    env = make_task("yam_towel", cameras=())
    assert env.arms == ("left", "right") and env.towel.count >= 15
    env.reset(0, "source")
    assert env.failure_reason() == "not_folded"
    demo = env.make_demonstrator(0)
    steps, held = 0, None
    while (action := demo(env)) is not None:
        steps += 1
        targets, commands = env.action_to_target(action)
        if steps == 86:  # the corners are laid down; the left hand now stays closed where it is
            held = targets["left"]
        if held is not None:
            targets["left"], commands["left"] = held, 1.0
            action = env.target_to_action(targets, commands)
        env.step(action)
    assert env.attached_body("left") is not None and env.attached_body("right") is None
    assert env.mirror_distance() < env.fold_threshold
    assert env.failure_reason() == "left_still_grasped"
