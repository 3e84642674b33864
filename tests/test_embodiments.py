"""The composed-embodiment layer: robots as parts at mounts, joints by name, several end effectors in one IK."""

from __future__ import annotations

import numpy as np
import pytest
from softmimicgen.sim.robots.panda import panda_available

if not panda_available():
    pytest.skip("Franka Panda model not found (set MENAGERIE_ROOT)", allow_module_level=True)

from softmimicgen.sim.controllers.waypoints import Segment, down_pose  # noqa: E402
from softmimicgen.sim.objects.rigid import Cube  # noqa: E402
from softmimicgen.sim.robots.base import yaw_quat  # noqa: E402
from softmimicgen.sim.robots.panda import panda_robot  # noqa: E402
from softmimicgen.sim.spec import SubtaskSpec, TaskSpec  # noqa: E402
from softmimicgen.sim.task import ComposedTaskEnv  # noqa: E402


class TwoPandas(ComposedTaskEnv):
    """Two Pandas facing each other across a cube (a test scene, not a registered task)."""

    name = "two_pandas"
    max_episode_steps = 100
    task_spec = TaskSpec(arms={a: (SubtaskSpec(name="reach", object_ref="cube", soft=False),) for a in ("a", "b")})

    def build_robots(self):
        return [panda_robot(prefix="a/", eef_name="a", mount_pos=(0.0, -0.35, 0.0), mount_quat=yaw_quat(0.0)),
                panda_robot(prefix="b/", eef_name="b", mount_pos=(1.0, 0.35, 0.0), mount_quat=yaw_quat(np.pi))]

    def build_objects(self):
        return [Cube("cube")]

    def reset_objects(self, rng, distribution):
        self._objects["cube"].set_pose(self.data, np.array([0.5, 0.0, 0.025]), 0.0)

    def subtask_signals(self):
        return {}

    def is_success(self):
        return False

    def make_demonstrator(self, seed):
        return self.waypoint_script({"a": [Segment(down_pose(np.array([0.45, -0.1, 0.2])), 1.0, 30)],
                                     "b": [Segment(down_pose(np.array([0.55, 0.1, 0.25]), np.pi), 0.0, 20)]})


@pytest.fixture(scope="module")
def env():
    return TwoPandas(cameras=("scene", "a_wrist", "b_wrist"), image_size=(32, 32))


def test_two_robots_compose_with_prefixes_and_mounts(env):
    assert env.arms == ("a", "b")
    names = {env.model.joint(j).name for j in range(env.model.njnt)}
    assert {"a/joint1", "b/joint1", "a/finger_joint1", "b/finger_joint2"} <= names
    feats = env.features
    assert feats["action"]["shape"] == (20,) and feats["action"]["names"][10] == "b_pos_x"
    assert feats["observation.state"]["shape"] == (30,) and feats["observation.state"]["names"][15] == "b_eef_pos_x"
    obs = env.reset(0)
    assert obs["observation.images.b_wrist"].shape == (32, 32, 3)
    base_b = env.eefs["b"].robot.mount_pose()
    assert np.allclose(base_b[:3, 3], [1.0, 0.35, 0.0]) and np.allclose(base_b[:2, 0], [-1.0, 0.0], atol=1e-9)


def test_wrist_means_every_wrist_camera_with_several_arms():
    env = TwoPandas(cameras=("scene", "wrist"), image_size=(16, 16))
    assert env.cameras == ("scene", "a_wrist", "b_wrist")
    assert env.camera_name("b_wrist") == "b/wrist" and env.reset(0)["observation.images.a_wrist"].shape == (16, 16, 3)


def test_arm_joints_are_found_by_name_not_position(env):
    # the cube's free joint comes first in qpos: neither arm starts at address 0, and the two arms do not overlap
    a, b = env.eefs["a"].arm_qadr, env.eefs["b"].arm_qadr
    assert a.min() >= 7 and len(set(a) | set(b)) == 14
    env.reset(1)
    assert np.allclose(env.data.qpos[a], env.home_qpos("a"), atol=0.021)


def test_one_ik_drives_both_end_effectors_independently(env):
    env.reset(2)
    demo = env.make_demonstrator(0)
    steps = 0
    while (action := demo(env)) is not None:
        env.step(action)
        steps += 1
    assert steps == 30  # the longer of the two scripts; arm b holds after its 20 steps
    for _ in range(15):
        env.step(env.target_to_action({"a": down_pose(np.array([0.45, -0.1, 0.2])),
                                       "b": down_pose(np.array([0.55, 0.1, 0.25]), np.pi)}, {"a": 1.0, "b": 0.0}))
    assert np.linalg.norm(env.eef_pose("a")[:3, 3] - [0.45, -0.1, 0.2]) < 0.005
    assert np.linalg.norm(env.eef_pose("b")[:3, 3] - [0.55, 0.1, 0.25]) < 0.005
    assert env.gripper_closure("a") > 0.9 and env.gripper_closure("b") < 0.1
    assert env.gripper("a") == 1.0 and env.command_closure("b", env.gripper("b")) == 0.0


def test_arm_clearance_keeps_two_arms_apart():
    """With ``arm_clearance`` the IK refuses to bring the two robots' geoms closer than the clearance."""

    class Close(TwoPandas):
        arm_clearance = 0.05

    free, guarded = TwoPandas(cameras=()), Close(cameras=())
    assert len(guarded.ik.limits) == len(free.ik.limits) + 1
    meet = down_pose(np.array([0.5, 0.0, 0.2]))  # both tool sites to the same point
    gaps = []
    for env in (free, guarded):
        env.reset(0)
        for _ in range(40):
            env.step(env.target_to_action({"a": meet, "b": meet}, {"a": 0.0, "b": 0.0}))
        gaps.append(np.linalg.norm(env.eef_pose("a")[:3, 3] - env.eef_pose("b")[:3, 3]))
    assert gaps[0] < 0.03 < gaps[1]


def test_bad_layouts_are_refused():
    class Clash(TwoPandas):
        def build_robots(self):
            return [panda_robot(prefix="p/", eef_name="a"), panda_robot(prefix="p/", eef_name="b")]

    with pytest.raises(ValueError, match="distinct"):
        Clash(cameras=())
    with pytest.raises(ValueError, match="action must have 20 entries"):
        TwoPandas(cameras=()).step(np.zeros(10, np.float32))


class G1Reach(ComposedTaskEnv):
    """The G1 upper body with Dex3 hands at the table (a test scene): a floating-base humanoid, hands of width 7."""

    name = "g1_reach"
    max_episode_steps = 100
    task_spec = TaskSpec(arms={a: (SubtaskSpec(name="reach", object_ref="cube", soft=False),)
                               for a in ("left", "right")})

    def build_robots(self):
        from softmimicgen.sim.robots.g1 import g1_robot

        return [g1_robot()]

    def build_objects(self):
        return [Cube("cube")]

    def reset_objects(self, rng, distribution):
        self._objects["cube"].set_pose(self.data, np.array([0.3, 0.0, 0.025]), 0.0)

    def subtask_signals(self):
        return {}

    def is_success(self):
        return False

    def make_demonstrator(self, seed):
        return None


def test_humanoid_with_hands_fits_the_layer():
    env = G1Reach(cameras=())
    assert env.arms == ("left", "right")
    names = {env.model.joint(j).name for j in range(env.model.njnt)}
    assert "g1/floating_base_joint" not in names and "g1/left_knee_joint" not in names
    # the waist comes first in qpos, then the left arm: arms are found by name
    assert env.eefs["left"].arm_qadr.min() > 7 + 2  # cube free joint (7) + waist (3)
    feats = env.features
    assert feats["action"]["shape"] == (2 * (9 + 7),)
    assert "left_left_hand_thumb_0_joint" in feats["action"]["names"]
    assert "right_right_hand_index_1_joint_pos" in feats["observation.state"]["names"]
    env.reset(0)
    closed = np.array(env.eefs["right"].spec.command.closed)
    targets = {a: env.eef_pose(a) for a in env.arms}
    targets["left"][:3, 3] += [0.03, 0.0, 0.03]
    goal = targets["left"][:3, 3].copy()
    for _ in range(30):
        env.step(env.target_to_action(targets, {"left": np.zeros(7), "right": closed}))
    assert np.linalg.norm(env.eef_pose("left")[:3, 3] - goal) < 0.01
    assert env.gripper_closure("right") > 0.8 and env.gripper_closure("left") < 0.1
    assert env.command_closure("right", env.gripper("right")) == pytest.approx(1.0)
    assert env.gripper("right").shape == (7,)
    saved = env.get_state()
    env.step(env.target_to_action(targets, {"left": closed, "right": closed}))
    after = env.get_state()
    env.set_state(saved)
    env.step(env.target_to_action(targets, {"left": closed, "right": closed}))
    assert np.array_equal(env.get_state(), after)
