"""i2rt YAM arm from MuJoCo Menagerie (``i2rt_yam/yam.xml``), prepared as a robot part for end-effector control.

The model is loaded through the ``mujoco-menagerie`` package (entry ``yam`` of ``i2rt_yam``; offline it reads
``$MENAGERIE_ROOT/i2rt_yam/yam.xml``) and edited with :class:`mujoco.MjSpec`; model files are never copied.

Facts of the Menagerie model this module relies on (checked by ``tests/test_yam.py``):

* 6 revolute arm joints ``joint1`` .. ``joint6`` with position actuators of the same names (``dm4340`` kp 40 /
  ``dm4310`` kp 10-20, force-limited); the base body is ``arm``.
* ``grasp_site`` on ``link_6``, 0.1347 m along its z axis (the point the public SoftMimicGen release warps about):
  its z axis is the approach direction and its y axis the finger travel (as the Panda ``tool`` site), so
  :func:`softmimicgen.sim.controllers.waypoints.down_pose` points it straight down. The finger plates reach 12 mm past
  it along z; the fingertip collision spheres sit ~44 mm off it along its x axis.
* two slide fingers ``left_finger`` (range -0.00205 .. 0.0375 m) and ``right_finger`` coupled by a joint equality
  ``right = -left``; one position actuator ``gripper`` on ``left_finger``, ctrl range 0 .. 0.041 m. Finger position
  0 = closed (pads touching), 0.0375 = fully open (7.5 cm between the pads): **ctrl 0.041 = open, 0 = closed**.

Edits made here:

* position gains of the arm actuators raised by ``ARM_GAIN_SCALE`` (force range widened the same way) and kv set
  for critical damping at the home pose: with the stock gains (kp 10-40 N m/rad) the grasp site lags a 0.3 m/s
  target by ~2.5 cm, with x10 by ~1.5 cm;
* a stiffer gripper servo (``GRIPPER_KP``) so closed fingers squeeze thin cloth;
* gravity compensation on every robot body (Menagerie leaves ``link_1`` and the base without it);
* collision bit masks of :mod:`softmimicgen.sim.arena`: robot ``contype`` ``CONTACT_ROBOT``, ``conaffinity``
  ``CONTACT_RIGID`` (no self-collision, no contact with the other arm's geoms, no flex contact) and, in ``pinch``
  grasp mode, ``CONTACT_DEFORMABLE`` added on the finger-tip geoms (bodies ``lf_down`` / ``rf_down``);
* a wrist camera ``wrist`` on ``link_6`` beside the finger plates, looking along the approach direction at the
  space between the finger tips;
* the model's spotlight (``spotlight``, targeting ``link_6``) is removed: two attached arms would bring two.

Joint angles are radians, finger positions metres, lengths metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..cameras import view_quat
from .base import (
    EndEffectorSpec,
    MenagerieModelMissing,
    ParallelGripper,
    RobotDescription,
    load_menagerie_spec,
    prepare_robot_contacts,
)

MENAGERIE_NAME = "i2rt_yam"
MENAGERIE_ENTRY = "yam"
#: finger slide joint position (m) of the open / closed gripper (left finger; the right one is its negative)
FINGER_OPEN = 0.0375
FINGER_CLOSED = 0.0
#: gripper actuator control (m, target of ``left_finger``) for the open / closed gripper
GRIPPER_CTRL_OPEN = 0.041
GRIPPER_CTRL_CLOSED = 0.0
#: gripper position servo gain (N/m) and damping (N s/m); Menagerie: 100 / 10
GRIPPER_KP = 400.0
GRIPPER_KV = 20.0
#: wrist camera position in the ``link_6`` frame (m): beside the finger plates (they span link_6 y = +-0.05)
WRIST_CAMERA_POS = (0.0, 0.075, 0.04)
#: multiplier on the arm actuators' kp (and force range); kv is set for critical damping of the reflected inertia
ARM_GAIN_SCALE = 10.0


@dataclass(frozen=True)
class YamNames:
    """Names in the Menagerie YAM model (without an attach prefix)."""

    arm_joints: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 7))
    arm_actuators: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 7))
    finger_joints: tuple[str, ...] = ("left_finger", "right_finger")
    gripper_actuator: str = "gripper"
    base_body: str = "arm"
    hand_body: str = "link_6"
    finger_bodies: tuple[str, ...] = ("lf_down", "rf_down")
    grasp_site: str = "grasp_site"
    wrist_camera: str = "wrist"
    #: home (radians): grasp site 0.22 m in front of the base, 0.16 m above it, approach 10 deg from straight down
    #: (tilted forward; straight down puts ``joint4`` within 0.08 rad of its -pi/2 limit here)
    home: tuple[float, ...] = (0.0, 1.22, 1.17, -1.35, 0.0, 0.0)


YAM = YamNames()


def load_yam_spec() -> mujoco.MjSpec:
    """The unmodified Menagerie YAM (``yam.xml``) as an MjSpec (raises :class:`MenagerieModelMissing`)."""
    return load_menagerie_spec(MENAGERIE_NAME, MENAGERIE_ENTRY, "i2rt YAM")


def yam_available() -> bool:
    """True when the YAM model can be loaded (used by tests to skip cleanly)."""
    try:
        load_yam_spec()
    except MenagerieModelMissing:
        return False
    return True


def prepare_yam_spec(
    spec: mujoco.MjSpec | None = None,
    grasp_mode: str = "attach",
    wrist_camera: bool = True,
    wrist_fovy: float = 80.0,
) -> mujoco.MjSpec:
    """Edit a YAM spec in place (or load one) for end-effector control; returns it.

    Args:
        spec: a spec from :func:`load_yam_spec`; loaded when None.
        grasp_mode: ``"attach"`` (robot never collides with deformables) or ``"pinch"`` (finger tips do).
        wrist_camera: add the ``wrist`` camera on ``link_6``.
        wrist_fovy: vertical field of view of the wrist camera, degrees.
    """
    if grasp_mode not in ("attach", "pinch"):
        raise ValueError(f"grasp_mode must be 'attach' or 'pinch', got {grasp_mode!r}")
    spec = spec if spec is not None else load_yam_spec()
    for light in list(spec.lights):
        spec.delete(light)
    hand = spec.body(YAM.hand_body)
    if wrist_camera:
        hand.add_camera(name=YAM.wrist_camera, pos=list(WRIST_CAMERA_POS), quat=_wrist_camera_quat(), fovy=wrist_fovy)
    for name in YAM.arm_actuators:
        act = spec.actuator(name)
        kp = float(act.gainprm[0]) * ARM_GAIN_SCALE
        act.gainprm[0] = kp
        act.biasprm[1] = -kp
        act.forcerange = [v * ARM_GAIN_SCALE for v in act.forcerange]
    grip = spec.actuator(YAM.gripper_actuator)
    grip.gainprm[0] = GRIPPER_KP
    grip.biasprm[1:3] = [-GRIPPER_KP, -GRIPPER_KV]
    tip_bodies = set(YAM.finger_bodies)
    prepare_robot_contacts(spec, grasp_mode, touches_flex=lambda g: g.parent.name in tip_bodies)
    _critical_damping(spec)
    return spec


def _critical_damping(spec: mujoco.MjSpec) -> None:
    """Set each arm actuator's kv to critical damping ``2 sqrt(kp I)``, I = the joint's armature + reflected inertia
    at the home pose (``mj_fullM`` diagonal of the robot alone); edits ``spec`` in place."""
    model = spec.compile()
    data = mujoco.MjData(model)
    for j, q in zip(YAM.arm_joints, YAM.home, strict=True):
        data.qpos[model.jnt_qposadr[model.joint(j).id]] = q
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    for j, a in zip(YAM.arm_joints, YAM.arm_actuators, strict=True):
        dof = model.jnt_dofadr[model.joint(j).id]
        kp = model.actuator_gainprm[model.actuator(a).id, 0]
        spec.actuator(a).biasprm[2] = -2.0 * np.sqrt(kp * full[dof, dof])


def _wrist_camera_quat() -> np.ndarray:
    """Camera frame in the ``link_6`` frame: view (camera -z) along +z (approach) tilted 30 deg towards the ``link_6``
    axis (from ``WRIST_CAMERA_POS``, just outside the finger plates, to the space between the finger tips)."""
    tilt = np.deg2rad(30.0)
    view = np.array([0.0, -np.sin(tilt), np.cos(tilt)])
    return view_quat(view, up=(0.0, 1.0, 0.0))


def make_yam_ik_model() -> mujoco.MjModel:
    """Robot-only model (one YAM, no scene) for inverse kinematics."""
    return prepare_yam_spec(wrist_camera=False).compile()


def yam_robot(prefix: str = "yam/", mount_pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
              mount_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0), eef_name: str = "arm",
              home: tuple[float, ...] | None = None) -> RobotDescription:
    """The prepared YAM as a robot part: one end effector ``eef_name`` (6 arm joints, ``grasp_site``, a parallel
    gripper of command width 1, wrist camera ``wrist``), mounted at ``mount_pos`` / ``mount_quat`` (world, metres,
    ``wxyz``) under the name ``prefix`` (e.g. ``"left/"``)."""
    eef = EndEffectorSpec(
        name=eef_name, arm_joints=YAM.arm_joints, arm_actuators=YAM.arm_actuators, site=YAM.grasp_site,
        command=ParallelGripper(actuator=YAM.gripper_actuator, ctrl_open=GRIPPER_CTRL_OPEN,
                                ctrl_closed=GRIPPER_CTRL_CLOSED, finger_joints=YAM.finger_joints,
                                finger_open=(FINGER_OPEN, -FINGER_OPEN), finger_closed=(FINGER_CLOSED, -FINGER_CLOSED),
                                finger_bodies=YAM.finger_bodies),
        home=tuple(home if home is not None else YAM.home), hand_body=YAM.hand_body, wrist_camera=YAM.wrist_camera)
    return RobotDescription(name=MENAGERIE_NAME,
                            build=lambda grasp_mode: prepare_yam_spec(grasp_mode=grasp_mode),
                            prefix=prefix, end_effectors=(eef,), mount_pos=mount_pos, mount_quat=mount_quat,
                            base_body=YAM.base_body)


def yam_pair(mount_y: float, home_yaw: dict[str, float]) -> list[RobotDescription]:
    """Two YAMs side by side facing +x: ``"left"`` mounted at ``(0, +mount_y, 0)``, ``"right"`` at ``(0, -mount_y, 0)``
    (world, metres), each homed with its base yaw ``home_yaw[arm]`` (radians) and the rest of ``YAM.home``."""
    return [yam_robot(prefix=f"{arm}/", mount_pos=(0.0, side * mount_y, 0.0), eef_name=arm,
                      home=(home_yaw[arm], *YAM.home[1:]))
            for arm, side in (("left", 1.0), ("right", -1.0))]
