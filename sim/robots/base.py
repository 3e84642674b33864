"""Robot descriptions: which model, where it is mounted, and its named end effectors.

A robot is a *part* (dm_control's idiom): a :class:`RobotDescription` says how to build its MjSpec, where the scene
composer (:mod:`softmimicgen.sim.scene`) mounts it and under which name prefix, and which end effectors it has. An
:class:`EndEffectorSpec` names everything the generic task env (:mod:`softmimicgen.sim.task`) needs, **by name**
(never by position in ``qpos``): the arm joints the whole-body IK drives and the position actuators that follow them,
the tool/grasp site whose frame is the end-effector frame, and an end-effector *command* of a declared width:

* :class:`ParallelGripper` - width 1, ``0`` open .. ``1`` closed (Panda, YAM, PSM jaws);
* :class:`JointHand` - width ``k``, the position targets of ``k`` finger joints in radians (a dexterous hand).

Names in a description are the robot model's own (no prefix); the composer adds ``prefix`` when it attaches the
robot, and :meth:`RobotDescription.name_of` gives the scene name. Frames: mount pose in the world frame (metres,
quaternion ``wxyz``); joint angles in radians, prismatic joints in metres.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE, CONTACT_RIGID, CONTACT_ROBOT


class MenagerieModelMissing(RuntimeError):
    """The robot model could not be found or downloaded."""


def load_menagerie_spec(name: str, entry: str, label: str) -> mujoco.MjSpec:
    """An unmodified MuJoCo Menagerie model (``<name>/<entry>.xml``) as an MjSpec, through the ``mujoco-menagerie``
    package (which reads ``MENAGERIE_ROOT`` on offline machines), else straight from ``$MENAGERIE_ROOT``.

    Raises:
        MenagerieModelMissing: one line naming the model and how to make it available.
    """
    try:
        import mujoco_menagerie

        return mujoco_menagerie.get(name).spec(entry)
    except Exception as err:  # noqa: BLE001 - any failure here means "model unavailable"
        root = os.environ.get("MENAGERIE_ROOT")
        path = os.path.join(root, name, f"{entry}.xml") if root else None
        if path and os.path.exists(path):
            return mujoco.MjSpec.from_file(path)
        where = f"MENAGERIE_ROOT={root!r} (no {name}/{entry}.xml there?)" if root else "MENAGERIE_ROOT unset"
        raise MenagerieModelMissing(
            f"{label} model not available ({where}): {err}. Set MENAGERIE_ROOT to a local MuJoCo Menagerie checkout "
            "(e.g. export MENAGERIE_ROOT=/path/to/mujoco_menagerie) or give this machine internet access so that the "
            "mujoco-menagerie package can download it."
        ) from err


def prepare_robot_contacts(spec: mujoco.MjSpec, grasp_mode: str, touches_flex: Callable[[mujoco.MjsGeom], bool],
                           keeps_collision: Callable[[mujoco.MjsGeom], bool] | None = None) -> None:
    """Gravity compensation on every robot body and the arena's collision bit masks on every collision geom
    (:mod:`softmimicgen.sim.arena`): robot geoms touch the table and rigid objects, never each other; in ``"pinch"``
    mode the geoms ``touches_flex`` selects (finger pads) also touch flexes. Geoms ``keeps_collision`` rejects lose
    their collision (e.g. a humanoid's body, which only gets in the way). Visual geoms stay as they are."""
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    for geom in spec.geoms:
        if geom.contype == 0 and geom.conaffinity == 0:
            continue  # visual geom
        if keeps_collision is not None and not keeps_collision(geom):
            geom.contype = geom.conaffinity = 0
            continue
        geom.contype = CONTACT_ROBOT
        geom.conaffinity = CONTACT_RIGID | (CONTACT_DEFORMABLE if (grasp_mode == "pinch" and touches_flex(geom)) else 0)


@dataclass(frozen=True)
class ParallelGripper:
    """A gripper driven by one position actuator; command width 1 (``0`` open .. ``1`` closed).

    Attributes:
        actuator: the gripper actuator.
        ctrl_open, ctrl_closed: actuator controls for command 0 and 1 (linear in between).
        finger_joints: the finger joints (measured closure is read from them).
        finger_open, finger_closed: each finger joint's position when fully open / closed (m or rad).
        finger_bodies: the finger (pad) bodies, for contact checks.
    """

    actuator: str
    ctrl_open: float
    ctrl_closed: float
    finger_joints: tuple[str, ...]
    finger_open: tuple[float, ...]
    finger_closed: tuple[float, ...]
    finger_bodies: tuple[str, ...] = ()

    @property
    def width(self) -> int:
        return 1

    @property
    def names(self) -> tuple[str, ...]:
        return ("gripper",)


@dataclass(frozen=True)
class JointHand:
    """A dexterous hand: one position actuator per finger joint; command width ``len(joints)`` (radians).

    Attributes:
        joints: finger joints, in command order.
        actuators: their position actuators, same order.
        open, closed: joint targets of the open hand and of a power grasp (radians); ``closure`` of a command is its
            mean normalised position between the two.
        finger_bodies: the finger bodies, for contact checks.
    """

    joints: tuple[str, ...]
    actuators: tuple[str, ...]
    open: tuple[float, ...]
    closed: tuple[float, ...]
    finger_bodies: tuple[str, ...] = ()

    @property
    def width(self) -> int:
        return len(self.joints)

    @property
    def names(self) -> tuple[str, ...]:
        return self.joints


EefCommand = ParallelGripper | JointHand


@dataclass(frozen=True)
class EndEffectorSpec:
    """One end effector of a robot.

    Attributes:
        name: the end-effector name used in actions, states and datagen features (``"arm"``, ``"left"``).
        arm_joints: joints the whole-body IK drives for this end effector (robot model names).
        arm_actuators: position actuators of those joints, same order.
        site: tool/grasp site; its frame is the end-effector frame (z = approach direction).
        command: the end-effector command (gripper or hand).
        home: arm joint positions at reset and as the IK posture (radians / metres), ``arm_joints`` order.
        grasp_offset: wrist (site) -> grasp point, end-effector frame, metres.
        hand_body: the body attach-on-close grasps tie objects to.
        wrist_camera: a camera on the hand (robot model name), or None.
    """

    name: str
    arm_joints: tuple[str, ...]
    arm_actuators: tuple[str, ...]
    site: str
    command: EefCommand
    home: tuple[float, ...]
    grasp_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hand_body: str = ""
    wrist_camera: str | None = None

    def __post_init__(self) -> None:
        if len(self.arm_joints) != len(self.arm_actuators) or len(self.arm_joints) != len(self.home):
            raise ValueError(f"end effector {self.name!r}: arm_joints, arm_actuators and home differ in length")


@dataclass(frozen=True)
class RobotDescription:
    """A robot part: its model, mount and end effectors.

    Attributes:
        name: model name for metadata (e.g. ``"franka_emika_panda"``).
        build: ``build(grasp_mode) -> MjSpec``: the prepared robot model (tool sites, gains, collision masks for
            ``"attach"`` / ``"pinch"``), unprefixed; called once per scene.
        prefix: name prefix the composer gives every element (``"panda/"``, ``"left/"``).
        end_effectors: the robot's end effectors.
        mount_pos: robot base position, world frame, metres.
        mount_quat: robot base orientation, world frame, ``wxyz``.
        base_body: the robot's root body (model name), for the base pose.
    """

    name: str
    build: Callable[[str], mujoco.MjSpec]
    prefix: str
    end_effectors: tuple[EndEffectorSpec, ...]
    mount_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    base_body: str = ""
    extra: dict = field(default_factory=dict, compare=False, hash=False)

    def name_of(self, element: str) -> str:
        """The scene name of one of this robot's elements."""
        return self.prefix + element

    def mount_pose(self) -> np.ndarray:
        """The mount as a 4x4 pose (world)."""
        pose = np.eye(4)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, np.asarray(self.mount_quat, float))
        pose[:3, :3], pose[:3, 3] = rot.reshape(3, 3), self.mount_pos
        return pose


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """A ``wxyz`` quaternion of a rotation by ``yaw`` radians about world z."""
    return (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))
