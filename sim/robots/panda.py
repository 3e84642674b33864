"""Franka Emika Panda from MuJoCo Menagerie, prepared for end-effector control.

The model is fetched through the ``mujoco-menagerie`` package (entry point ``panda`` of ``franka_emika_panda``) and
edited with :class:`mujoco.MjSpec`:

* a tool site ``tool`` on the hand, centred between the finger pads (0.1034 m along the hand z axis); its frame is
  the end-effector frame: z along the approach direction, y along the finger travel;
* a stiffer gripper position servo (``GRIPPER_KP``) so closed fingers squeeze thin objects;
* gravity compensation on every robot body (the position actuators then only fight dynamics, not weight);
* collision bit masks (see :mod:`softmimicgen.sim.arena`): no robot self-collision; in ``attach`` grasp mode no
  robot geom touches a deformable, in ``pinch`` mode only the finger pads do;
* an optional wrist camera ``wrist`` on the hand looking along the approach direction.

Joint angles are radians; lengths metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..cameras import view_quat
from .base import (
    EndEffectorSpec,
    MenagerieModelMissing,  # noqa: F401 - re-exported for older imports
    ParallelGripper,
    RobotDescription,
    load_menagerie_spec,
    prepare_robot_contacts,
)

MENAGERIE_NAME = "franka_emika_panda"
#: distance from the hand frame origin to the point between the finger pads (hand z axis), metres
TOOL_OFFSET_Z = 0.1034
#: finger slide joint travel: 0 (closed) .. 0.04 m (open) per finger
FINGER_TRAVEL = 0.04
#: gripper position gain on the finger tendon, N/m (Menagerie: 100, which squeezes a 16 mm rope with < 1 N)
GRIPPER_KP = 1000.0
GRIPPER_KV = 30.0


@dataclass(frozen=True)
class PandaDescription:
    """Names and constants of the prepared Panda (without the attach prefix)."""

    arm_joints: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 8))
    finger_joints: tuple[str, ...] = ("finger_joint1", "finger_joint2")
    arm_actuators: tuple[str, ...] = tuple(f"actuator{i}" for i in range(1, 8))
    gripper_actuator: str = "actuator8"
    #: ``actuator8`` control range: 0 = closed, 255 = open
    gripper_ctrl_open: float = 255.0
    hand_body: str = "hand"
    finger_bodies: tuple[str, ...] = ("left_finger", "right_finger")
    tool_site: str = "tool"
    wrist_camera: str = "wrist"
    #: home arm configuration (radians): tool pointing down, ~0.5 m in front of the base
    home: tuple[float, ...] = (0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.785398)


PANDA = PandaDescription()


def load_panda_spec() -> mujoco.MjSpec:
    """The unmodified Menagerie Panda (``panda.xml``) as an MjSpec (raises :class:`MenagerieModelMissing`)."""
    return load_menagerie_spec(MENAGERIE_NAME, "panda", "Franka Panda")


def panda_available() -> bool:
    """True when the Panda model can be loaded (used by tests to skip cleanly)."""
    try:
        load_panda_spec()
    except MenagerieModelMissing:
        return False
    return True


def prepare_panda_spec(
    spec: mujoco.MjSpec | None = None,
    grasp_mode: str = "attach",
    wrist_camera: bool = True,
    wrist_fovy: float = 75.0,
) -> mujoco.MjSpec:
    """Edit a Panda spec in place (or load one) for end-effector control; returns it.

    Args:
        spec: a spec from :func:`load_panda_spec`; loaded when None.
        grasp_mode: ``"attach"`` (robot never collides with deformables) or ``"pinch"`` (finger pads do).
        wrist_camera: add the ``wrist`` camera on the hand.
        wrist_fovy: vertical field of view of the wrist camera, degrees.
    """
    if grasp_mode not in ("attach", "pinch"):
        raise ValueError(f"grasp_mode must be 'attach' or 'pinch', got {grasp_mode!r}")
    spec = spec if spec is not None else load_panda_spec()
    hand = spec.body(PANDA.hand_body)
    hand.add_site(name=PANDA.tool_site, pos=[0.0, 0.0, TOOL_OFFSET_Z], size=[0.004, 0.004, 0.004],
                  rgba=[1.0, 0.2, 0.2, 0.0], group=4)
    if wrist_camera:
        # behind and above the fingers, looking along the approach axis (camera looks along its -z)
        hand.add_camera(name=PANDA.wrist_camera, pos=[0.06, 0.0, 0.03], quat=_wrist_camera_quat(), fovy=wrist_fovy)
    grip = spec.actuator(PANDA.gripper_actuator)
    grip.gainprm[0] = GRIPPER_KP * FINGER_TRAVEL / PANDA.gripper_ctrl_open
    grip.biasprm[1:3] = [-GRIPPER_KP, -GRIPPER_KV]
    prepare_robot_contacts(spec, grasp_mode, touches_flex=lambda g: g.classname is not None
                           and g.classname.name.startswith("fingertip_pad"))
    return spec


def _wrist_camera_quat() -> np.ndarray:
    """Camera frame in the hand frame: camera -z (view) along hand +z (approach), tilted 20 deg towards the fingers."""
    view = np.array([-np.sin(np.deg2rad(20.0)), 0.0, np.cos(np.deg2rad(20.0))])
    return view_quat(view, up=(1.0, 0.0, 0.0))


def make_panda_ik_model() -> mujoco.MjModel:
    """Robot-only model (Panda + tool site, no scene) for inverse kinematics."""
    return prepare_panda_spec(wrist_camera=False).compile()


def panda_robot(prefix: str = "panda/", mount_pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
                mount_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
                home: tuple[float, ...] | None = None, eef_name: str = "arm") -> RobotDescription:
    """The prepared Panda as a robot part: one end effector ``eef_name`` (7 arm joints, ``tool`` site, a parallel
    gripper of command width 1, wrist camera ``wrist``)."""
    eef = EndEffectorSpec(
        name=eef_name, arm_joints=PANDA.arm_joints, arm_actuators=PANDA.arm_actuators, site=PANDA.tool_site,
        command=ParallelGripper(actuator=PANDA.gripper_actuator, ctrl_open=PANDA.gripper_ctrl_open, ctrl_closed=0.0,
                                finger_joints=PANDA.finger_joints, finger_open=(FINGER_TRAVEL, FINGER_TRAVEL),
                                finger_closed=(0.0, 0.0), finger_bodies=PANDA.finger_bodies),
        home=tuple(home if home is not None else PANDA.home), hand_body=PANDA.hand_body,
        wrist_camera=PANDA.wrist_camera)
    return RobotDescription(name=MENAGERIE_NAME, build=lambda grasp_mode: prepare_panda_spec(grasp_mode=grasp_mode),
                            prefix=prefix, end_effectors=(eef,), mount_pos=mount_pos, mount_quat=mount_quat,
                            base_body="link0")
