"""Unitree G1 with three-finger Dex3 hands (Menagerie ``unitree_g1/g1_with_hands.xml``), upper body at a table.

Prepared with :class:`mujoco.MjSpec`:

* the floating base is removed (the pelvis is fixed at the robot's mount) and the legs are dropped (their bodies,
  joints and actuators), so the whole-body IK sees only the waist, the two 7-joint arms and the hands; the arm joints
  still do not come first in ``qpos`` (the waist does), which the layer handles because it selects joints by name;
* a palm (grasp) site per hand (``left_palm`` / ``right_palm``) 3 cm out from the palm between the thumb and the two
  fingers, where a power grasp holds an object: its frame is the end-effector frame, z = the palm normal (the
  approach direction), x = along the fingers;
* a wrist camera per hand (``left_wrist`` / ``right_wrist``, fovy 75 deg) 4.5 cm off the palm side of the wrist,
  looking past the fingers at the grasp zone;
* gravity compensation on every body; collision bit masks as for the other robots (:mod:`softmimicgen.sim.arena`):
  robot geoms touch the table and rigid objects, and in ``pinch`` mode the hand geoms also touch flexes;
* the keyframes are dropped (they carry the removed base and legs);
* ``collision="hands"`` (the default) keeps collision geometry on the hands (palm and finger links) only: the
  pelvis, torso, head and arm links keep their visual and camera geoms but neither touch the table nor anything
  else (at the default mount the pelvis sits below the table top; a table-top task moves nothing with them), which
  removes 18 of 32 collision geoms; ``collision="all"`` keeps Menagerie's.

Hand synergies (:func:`hand_synergy`, what a teleoperator's retargeted hand would send): ``open`` (:data:`LEFT_OPEN`:
fingers straight, thumb opposed), ``power``
(the power grasp :data:`LEFT_POWER_GRASP`: every finger flexed round an object) and ``pinch``
(:data:`LEFT_PINCH`: thumb tip against the index and middle tips, for a towel corner), blended linearly from open by
an amount in [0, 1].

End effectors ``left`` and ``right``: 7 arm joints each (shoulder pitch/roll/yaw, elbow, wrist roll/pitch/yaw) and a
:class:`~softmimicgen.sim.robots.base.JointHand` command of width 7 (thumb 0-2, middle 0-1, index 0-1; radians),
``open`` = :data:`LEFT_OPEN`, ``closed`` = the power grasp. Joint angles radians, lengths metres.
"""

from __future__ import annotations

from functools import partial

import mujoco
import numpy as np

from ..cameras import view_quat
from .base import (
    EndEffectorSpec,
    JointHand,
    RobotDescription,
    load_menagerie_spec,
    prepare_robot_contacts,
)

MENAGERIE_NAME = "unitree_g1"
ENTRY = "g1_with_hands"
ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")
HAND_JOINTS = ("thumb_0", "thumb_1", "thumb_2", "middle_0", "middle_1", "index_0", "index_1")
#: power grasp of the left hand (radians, HAND_JOINTS order); the right hand mirrors the signs of joints 1-6
LEFT_POWER_GRASP = (0.0, 0.8, 1.2, -1.2, -1.2, -1.2, -1.2)
#: tip pinch of the left hand (radians, HAND_JOINTS order): fingers flexed at the base, straighter at the tip, the
#: thumb tip meeting the index and middle tips (3 mm apart, from a search over the joint ranges)
LEFT_PINCH = (0.0, 0.8, 0.5, -1.2, -0.6, -1.2, -0.6)
#: the open hand (radians): fingers straight, the thumb opposed under the palm as in the power grasp. The Dex3 thumb
#: sticks out ~9 cm along the palm normal at zero (it would hit the table before a palm-down hand gets near a
#: plush or a towel corner); opposed it stays within ~6 cm of the palm. Open and power grasp share the thumb, so the
#: hand's closure (0..1) measures the two fingers only.
LEFT_OPEN = (0.0, 0.8, 1.2, 0.0, 0.0, 0.0, 0.0)
SYNERGIES = {"open": LEFT_OPEN, "power": LEFT_POWER_GRASP, "pinch": LEFT_PINCH}
#: palm (grasp) site in the wrist-yaw link frame (metres): 1 cm past the finger bases and 3 cm out along the palm
#: normal, at the centre of the power grasp's envelope (where a grasped object sits); the normal is the link's -y
#: (left) / +y (right)
PALM_POS = (0.11, 0.0, 0.0)
PALM_DEPTH = 0.03
#: the left arm with its palm (grasp) site facing down at (0.04, 0.20, 0.20) m in the world, fingers forward (+x),
#: at the default mount (radians, ARM_JOINTS order; solved with the whole-body IK; the right arm mirrors it)
LEFT_HOME = (-0.247, 0.608, 0.034, -0.696, 1.113, 0.402, -0.87)
#: pelvis position (world, metres) of the default mount: 0.10 m behind the table's front edge (x = -0.15) and 5 cm
#: below the table top (standing at a table at hip height). The palm site then reaches palm-down at the table top
#: (z = 0.03) over x -0.03..0.13 m, y 0.05..0.21 m on its own side, with the palm turned +-45 deg (x 0.13 with a
#: 4 cm error at the far corner turned inwards), and over x -0.1..0.2 higher up
MOUNT_POS = (-0.25, 0.0, -0.05)


def _side_sign(side: str) -> float:
    return 1.0 if side == "left" else -1.0


def load_g1_spec() -> mujoco.MjSpec:
    """The unmodified Menagerie G1 with hands as an MjSpec (raises :class:`MenagerieModelMissing`)."""
    return load_menagerie_spec(MENAGERIE_NAME, ENTRY, "Unitree G1")


def prepare_g1_spec(grasp_mode: str = "attach", collision: str = "hands") -> mujoco.MjSpec:
    """The G1 upper body with hands, fixed base, palm sites, gravity compensation and collision masks
    (``collision``: ``"hands"`` or ``"all"``, see the module doc)."""
    if grasp_mode not in ("attach", "pinch"):
        raise ValueError(f"grasp_mode must be 'attach' or 'pinch', got {grasp_mode!r}")
    if collision not in ("hands", "all"):
        raise ValueError(f"collision must be 'hands' or 'all', got {collision!r}")
    spec = load_g1_spec()
    for key in list(spec.keys):
        spec.delete(key)
    spec.delete(spec.joint("floating_base_joint"))
    spec.body("pelvis").pos = [0.0, 0.0, 0.0]  # the mount frame places the pelvis
    for side in ("left", "right"):
        spec.delete(spec.body(f"{side}_hip_pitch_link"))  # the leg subtree with its joints and actuators
        sign = _side_sign(side)
        spec.body(f"{side}_wrist_yaw_link").add_site(
            name=f"{side}_palm", pos=[PALM_POS[0], -sign * PALM_DEPTH, PALM_POS[2]],
            quat=[np.cos(np.pi / 4), sign * np.sin(np.pi / 4), 0.0, 0.0],
            size=[0.005, 0.005, 0.005], rgba=[1.0, 0.2, 0.2, 0.0], group=4)
        normal = np.array([0.0, -sign, 0.0])  # the palm normal in the wrist-yaw link frame
        eye, target = np.array([0.02, 0.0, 0.0]) + 0.045 * normal, np.array([0.16, 0.0, 0.0]) + 0.06 * normal
        spec.body(f"{side}_wrist_yaw_link").add_camera(
            name=f"{side}_wrist", pos=list(eye), quat=list(view_quat(target - eye, tuple(-normal))), fovy=75.0)
    hand_bodies = {b.name for b in spec.bodies if "_hand_" in b.name or b.name.endswith("_wrist_yaw_link")}
    is_hand = lambda g: g.parent is not None and g.parent.name in hand_bodies  # noqa: E731
    prepare_robot_contacts(spec, grasp_mode, touches_flex=is_hand,
                           keeps_collision=is_hand if collision == "hands" else None)
    return spec


def g1_hand(side: str) -> JointHand:
    """The Dex3 hand of one side as a width-7 command (radians)."""
    sign = _side_sign(side)
    closed = tuple(v if i == 0 else sign * v for i, v in enumerate(LEFT_POWER_GRASP))
    joints = tuple(f"{side}_hand_{j}_joint" for j in HAND_JOINTS)
    bodies = tuple(f"{side}_hand_{j}_link" for j in ("thumb_2", "middle_1", "index_1"))
    opened = tuple(v if i == 0 else sign * v for i, v in enumerate(LEFT_OPEN))
    return JointHand(joints=joints, actuators=joints, open=opened, closed=closed, finger_bodies=bodies)


def hand_synergy(side: str, synergy: str, amount: float = 1.0) -> np.ndarray:
    """The (7,) finger command of a synergy (``"open"``, ``"power"``, ``"pinch"``) of one hand, blended linearly from
    the open hand by ``amount`` in [0, 1] (radians, HAND_JOINTS order)."""
    if synergy not in SYNERGIES:
        raise ValueError(f"unknown synergy {synergy!r}; choose one of {', '.join(SYNERGIES)}")
    sign = _side_sign(side)
    a = float(np.clip(amount, 0.0, 1.0))
    left = (1.0 - a) * np.asarray(LEFT_OPEN, float) + a * np.asarray(SYNERGIES[synergy], float)
    return np.array([v if i == 0 else sign * v for i, v in enumerate(left)])


def mirror_arm(left: tuple[float, ...], side: str) -> tuple[float, ...]:
    """Arm joint positions of ``side`` that mirror the left arm's ``left`` across the sagittal plane (radians)."""
    sign = _side_sign(side)
    return tuple(float(v) if i in (0, 3, 5) else sign * float(v) for i, v in enumerate(left))


def g1_robot(prefix: str = "g1/", mount_pos: tuple[float, float, float] = MOUNT_POS,
             mount_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
             left_home: tuple[float, ...] = LEFT_HOME, collision: str = "hands") -> RobotDescription:
    """The G1 upper body as a robot part: end effectors ``left`` and ``right`` (7 arm joints, palm site, Dex3 hand of
    command width 7). ``mount_pos`` is the pelvis position (world, metres; default :data:`MOUNT_POS`, facing +x);
    ``left_home`` the left arm's home (the right arm mirrors it); ``collision`` which geoms collide (module doc)."""
    eefs = []
    for side in ("left", "right"):
        home = mirror_arm(left_home, side)
        joints = tuple(f"{side}_{j}_joint" for j in ARM_JOINTS)
        eefs.append(EndEffectorSpec(name=side, arm_joints=joints, arm_actuators=joints, site=f"{side}_palm",
                                    command=g1_hand(side), home=home, hand_body=f"{side}_wrist_yaw_link",
                                    wrist_camera=f"{side}_wrist"))
    return RobotDescription(name=f"{MENAGERIE_NAME}/{ENTRY}", build=partial(prepare_g1_spec, collision=collision),
                            prefix=prefix,
                            end_effectors=tuple(eefs), mount_pos=mount_pos, mount_quat=mount_quat, base_body="pelvis")
