"""Unitree G1 with three-finger Dex3 hands (Menagerie ``unitree_g1/g1_with_hands.xml``), upper body at a table.

Prepared with :class:`mujoco.MjSpec`:

* the floating base is removed (the pelvis is fixed at the robot's mount) and the legs are dropped (their bodies,
  joints and actuators), so the whole-body IK sees only the waist, the two 7-joint arms and the hands; the arm joints
  still do not come first in ``qpos`` (the waist does), which the layer handles because it selects joints by name;
* a palm site per hand (``left_palm`` / ``right_palm``) between the thumb and the two fingers: its frame is the
  end-effector frame, z = the palm normal (the approach direction), x = along the fingers;
* gravity compensation on every body; collision bit masks as for the other robots (:mod:`softmimicgen.sim.arena`):
  robot geoms touch the table and rigid objects, and in ``pinch`` mode the hand geoms also touch flexes;
* the keyframes are dropped (they carry the removed base and legs).

End effectors ``left`` and ``right``: 7 arm joints each (shoulder pitch/roll/yaw, elbow, wrist roll/pitch/yaw) and a
:class:`~softmimicgen.sim.robots.base.JointHand` command of width 7 (thumb 0-2, middle 0-1, index 0-1; radians),
``open`` = all zero, ``closed`` = a power grasp. Joint angles radians, lengths metres.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE, CONTACT_RIGID, CONTACT_ROBOT
from .base import EndEffectorSpec, JointHand, RobotDescription
from .panda import MenagerieModelMissing

MENAGERIE_NAME = "unitree_g1"
ENTRY = "g1_with_hands"
ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")
HAND_JOINTS = ("thumb_0", "thumb_1", "thumb_2", "middle_0", "middle_1", "index_0", "index_1")
#: power grasp of the left hand (radians, HAND_JOINTS order); the right hand mirrors the signs of joints 1-6
LEFT_POWER_GRASP = (0.0, 0.8, 1.2, -1.2, -1.2, -1.2, -1.2)
#: palm site in the wrist-yaw link frame (metres): between the thumb base and the finger bases
PALM_POS = (0.10, 0.0, 0.0)
#: arms reaching forward and down to the table in front of the robot (radians, ARM_JOINTS order; left arm)
LEFT_HOME = (-0.6, 0.25, 0.0, 0.9, 0.0, 0.0, 0.0)


def _side_sign(side: str) -> float:
    return 1.0 if side == "left" else -1.0


def load_g1_spec() -> mujoco.MjSpec:
    """The unmodified Menagerie G1 with hands as an MjSpec (raises :class:`MenagerieModelMissing`)."""
    try:
        import mujoco_menagerie

        return mujoco_menagerie.get(MENAGERIE_NAME).spec(ENTRY)
    except Exception as err:  # noqa: BLE001 - any failure here means "model unavailable"
        raise MenagerieModelMissing(f"Unitree G1 model not available ({err}); set MENAGERIE_ROOT to a local "
                                    "MuJoCo Menagerie copy") from err


def prepare_g1_spec(grasp_mode: str = "attach") -> mujoco.MjSpec:
    """The G1 upper body with hands, fixed base, palm sites, gravity compensation and collision masks."""
    if grasp_mode not in ("attach", "pinch"):
        raise ValueError(f"grasp_mode must be 'attach' or 'pinch', got {grasp_mode!r}")
    spec = load_g1_spec()
    for key in list(spec.keys):
        spec.delete(key)
    spec.delete(spec.joint("floating_base_joint"))
    spec.body("pelvis").pos = [0.0, 0.0, 0.0]  # the mount frame places the pelvis
    for side in ("left", "right"):
        spec.delete(spec.body(f"{side}_hip_pitch_link"))  # the leg subtree with its joints and actuators
        sign = _side_sign(side)
        spec.body(f"{side}_wrist_yaw_link").add_site(
            name=f"{side}_palm", pos=list(PALM_POS), quat=[np.cos(np.pi / 4), sign * np.sin(np.pi / 4), 0.0, 0.0],
            size=[0.005, 0.005, 0.005], rgba=[1.0, 0.2, 0.2, 0.0], group=4)
    hand_bodies = {b.name for b in spec.bodies if "_hand_" in b.name}
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    for geom in spec.geoms:
        if geom.contype == 0 and geom.conaffinity == 0:
            continue  # visual geom
        hand = geom.parent.name in hand_bodies if geom.parent is not None else False
        geom.contype = CONTACT_ROBOT
        geom.conaffinity = CONTACT_RIGID | (CONTACT_DEFORMABLE if (hand and grasp_mode == "pinch") else 0)
    return spec


def g1_hand(side: str) -> JointHand:
    """The Dex3 hand of one side as a width-7 command (radians)."""
    sign = _side_sign(side)
    closed = tuple(v if i == 0 else sign * v for i, v in enumerate(LEFT_POWER_GRASP))
    joints = tuple(f"{side}_hand_{j}_joint" for j in HAND_JOINTS)
    bodies = tuple(f"{side}_hand_{j}_link" for j in ("thumb_2", "middle_1", "index_1"))
    return JointHand(joints=joints, actuators=joints, open=(0.0,) * len(joints), closed=closed, finger_bodies=bodies)


def g1_robot(prefix: str = "g1/", mount_pos: tuple[float, float, float] = (-0.25, 0.0, 0.05),
             mount_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)) -> RobotDescription:
    """The G1 upper body as a robot part: end effectors ``left`` and ``right`` (7 arm joints, palm site, Dex3 hand of
    command width 7). ``mount_pos`` is the pelvis position (world, metres): by default 5 cm above the table top,
    25 cm behind the table's front edge, facing +x."""
    eefs = []
    for side in ("left", "right"):
        sign = _side_sign(side)
        home = tuple(v if i in (0, 3, 5) else sign * v for i, v in enumerate(LEFT_HOME))
        joints = tuple(f"{side}_{j}_joint" for j in ARM_JOINTS)
        eefs.append(EndEffectorSpec(name=side, arm_joints=joints, arm_actuators=joints, site=f"{side}_palm",
                                    command=g1_hand(side), home=home, hand_body=f"{side}_wrist_yaw_link"))
    return RobotDescription(name=f"{MENAGERIE_NAME}/{ENTRY}", build=prepare_g1_spec, prefix=prefix,
                            end_effectors=tuple(eefs), mount_pos=mount_pos, mount_quat=mount_quat, base_body="pelvis")
