"""A da Vinci Research Kit Patient Side Manipulator (PSM) with forceps, authored here in MJCF from its published
kinematics (no MuJoCo model of the PSM is public).

Kinematics: the dVRK PSM with the Large Needle Driver instrument, **modified (Craig) DH convention**, as published
in the dVRK user guide and the dVRK software's PSM kinematics configuration (jhu-dvrk/sawIntuitiveResearchKit,
``share/kinematic/psm.json`` + the ``LARGE_NEEDLE_DRIVER_400006`` tool definition; Kazanzides et al., "An
open-source research kit for the da Vinci surgical system", ICRA 2014). Per link ``i``: ``T(i-1, i) = RotX(alpha) ·
TransX(a) · RotZ(theta) · TransZ(d)``, with ``theta = q + offset`` for revolute joints and ``d = q + offset`` for the
prismatic one (:data:`PSM_DH`, SI units):

=====  ===============  ===========  ========  ==============  ==========  ====================
link   joint            alpha (rad)  a (m)     offset          type        range (rad, m)
=====  ===============  ===========  ========  ==============  ==========  ====================
1      ``outer_yaw``    +pi/2        0         theta +pi/2     revolute    -1.5708 .. 1.5708
2      ``outer_pitch``  -pi/2        0         theta -pi/2     revolute    -0.9356 .. 0.9425
3      ``insertion``    +pi/2        0         d -0.4318       prismatic   0 .. 0.24
4      ``tool_roll``    0            0         d +0.4162       revolute    -4.4506 .. 4.4506
5      ``wrist_pitch``  -pi/2        0         theta -pi/2     revolute    -1.3963 .. 1.3963
6      ``wrist_yaw``    -pi/2        0.0091    theta -pi/2     revolute    -1.3963 .. 1.3963
tip    (fixed)          -pi/2        0         d +0.0102       -           -
=====  ===============  ===========  ========  ==============  ==========  ====================

Lengths: L_RCC = 0.4318 m (remote centre to the instrument mount), L_tool = 0.4162 m (large needle driver shaft),
L_pitch2yaw = 0.0091 m, L_yaw2tip = 0.0102 m. Joint ranges are approximate PSM limits as used by dVRK
configurations (outer yaw narrowed to +-90 deg, roll +-255 deg, wrist +-80 deg, insertion 0-24 cm); the
simulation does not depend on their exact values. The ``tip`` row is written as one more modified-DH link here
(the dVRK software expresses the jaw tip as a fixed tool-tip offset after link 6).

The first two joints rotate about axes through the **remote centre of motion** (RCM, the origin of DH frames 0-2:
the body ``base``); the insertion joint slides the instrument along its shaft, so the shaft always passes through the
RCM by construction of the chain (no constraint, no IK task needed for it). Each MuJoCo body *is* one DH frame: its
``pos``/``quat`` is the constant part ``RotX(alpha) TransX(a) RotZ(theta_offset) TransZ(d_offset)`` and its joint
moves it about / along its local z axis, so the model's forward kinematics are the DH table's
(``tests/test_psm.py`` checks < 0.1 mm at random configurations). The two forceps jaws ``jaw1`` / ``jaw2`` hinge
about the wrist-yaw axis (z of DH frame 6), as the real instrument's jaws do, coupled by a joint equality
``jaw2 = -jaw1`` and driven by one position actuator ``jaw``.

Frames. DH frame 0 is the robot base at the mount, its origin the RCM. At zero joint positions the shaft points along
base -z; mounted with the identity orientation (the tasks' choice) the instrument hangs straight down from an RCM
above the work site. The tool site ``tool`` is DH frame 7 (the tip, 10.2 mm beyond the wrist-yaw axis, between the
jaws) rotated by +90 deg about its z axis so that, like the Panda's ``tool`` site, **z is the approach direction**
(along the jaws) and **y is the jaw opening direction**: at zero joints it equals
``controllers.waypoints.down_pose(p, yaw=pi/2)``.

Geometry and dynamics: capsules and boxes only (the instrument shaft is 8 mm in diameter, the jaws 10 mm long);
masses from ~2 kg (outer yaw link) to 1 g (each jaw), inertias from the geoms; joint armature stands in for the
motors' reflected inertia (it also keeps the millimetre-scale wrist links integrable at 2 ms); gravity compensation
on every body; position actuators, critically damped for the armature + link inertia (``kp`` 800 N m/rad on the outer
joints as Isaac Lab's PSM, 8000 N/m on the insertion). Collision masks as :mod:`softmimicgen.sim.arena`: robot geoms
touch the table and rigid objects, never themselves, and (``attach`` grasp mode) never a flex; in ``pinch`` mode the
jaws also touch flexes. Units: metres, radians, kilograms.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE, CONTACT_RIGID, CONTACT_ROBOT
from ..cameras import view_quat
from .base import EndEffectorSpec, ParallelGripper, RobotDescription

PI_2 = np.pi / 2
#: remote centre to instrument mount distance (dVRK ``L_RCC``), metres
L_RCC = 0.4318
#: instrument shaft length, mount to wrist-pitch axis (dVRK large needle driver), metres
L_TOOL = 0.4162
#: wrist pitch axis to wrist yaw axis, metres
L_PITCH2YAW = 0.0091
#: wrist yaw axis to the tip (the tool site), metres
L_YAW2TIP = 0.0102


@dataclass(frozen=True)
class DHLink:
    """One modified-DH link: ``RotX(alpha) TransX(a) RotZ(theta) TransZ(d)`` with ``theta = q + theta0`` (revolute)
    or ``d = q + d0`` (prismatic); ``joint`` None for a fixed link. Angles radians, lengths metres."""

    joint: str | None
    alpha: float
    a: float
    theta0: float
    d0: float
    prismatic: bool = False
    lower: float = 0.0
    upper: float = 0.0


#: the dVRK PSM (large needle driver) modified-DH table; the last row is the fixed tip link
PSM_DH: tuple[DHLink, ...] = (
    DHLink("outer_yaw", PI_2, 0.0, PI_2, 0.0, lower=-1.5708, upper=1.5708),
    DHLink("outer_pitch", -PI_2, 0.0, -PI_2, 0.0, lower=-0.9356, upper=0.9425),
    DHLink("insertion", PI_2, 0.0, 0.0, -L_RCC, prismatic=True, lower=0.0, upper=0.24),
    DHLink("tool_roll", 0.0, 0.0, 0.0, L_TOOL, lower=-4.4506, upper=4.4506),
    DHLink("wrist_pitch", -PI_2, 0.0, -PI_2, 0.0, lower=-1.3963, upper=1.3963),
    DHLink("wrist_yaw", -PI_2, L_PITCH2YAW, -PI_2, 0.0, lower=-1.3963, upper=1.3963),
    DHLink(None, -PI_2, 0.0, 0.0, L_YAW2TIP),
)


def dh_transform(alpha: float, a: float, theta: float, d: float) -> np.ndarray:
    """The modified-DH link transform ``RotX(alpha) TransX(a) RotZ(theta) TransZ(d)`` (4x4)."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0.0, a],
                     [st * ca, ct * ca, -sa, -sa * d],
                     [st * sa, ct * sa, ca, ca * d],
                     [0.0, 0.0, 0.0, 1.0]])


def dh_forward(q: np.ndarray, table: tuple[DHLink, ...] = PSM_DH) -> np.ndarray:
    """Tip pose (DH frame 7, 4x4) in the base frame (origin at the RCM) for the six joint positions ``q``
    (radians, metres for the insertion)."""
    pose = np.eye(4)
    k = 0
    for link in table:
        theta, d = link.theta0, link.d0
        if link.joint is not None:
            if link.prismatic:
                d += q[k]
            else:
                theta += q[k]
            k += 1
        pose = pose @ dh_transform(link.alpha, link.a, theta, d)
    return pose


#: tool site = DH tip frame rotated +90 deg about its z (z approach, y jaw opening)
TIP_TO_TOOL = np.array([[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class PsmNames:
    """Names in the PSM model (without the attach prefix)."""

    arm_joints: tuple[str, ...] = ("outer_yaw", "outer_pitch", "insertion", "tool_roll", "wrist_pitch", "wrist_yaw")
    arm_actuators: tuple[str, ...] = ("outer_yaw", "outer_pitch", "insertion", "tool_roll", "wrist_pitch",
                                      "wrist_yaw")
    finger_joints: tuple[str, ...] = ("jaw1", "jaw2")
    finger_bodies: tuple[str, ...] = ("jaw1", "jaw2")
    gripper_actuator: str = "jaw"
    base_body: str = "base"
    hand_body: str = "wrist_yaw_link"
    tool_site: str = "tool"
    wrist_camera: str = "wrist"


PSM = PsmNames()
#: jaw1 hinge angle of the open / closed forceps (radians; jaw2 = -jaw1)
JAW_OPEN = -0.5
JAW_CLOSED = 0.0

#: per joint: (armature, kp) - armature kg m^2 (kg for the insertion), kp N m/rad (N/m); kv = critical damping
_DRIVES = {"outer_yaw": (0.1, 800.0), "outer_pitch": (0.1, 800.0), "insertion": (0.5, 8000.0),
           "tool_roll": (2e-3, 20.0), "wrist_pitch": (1e-3, 5.0), "wrist_yaw": (1e-3, 5.0), "jaw": (5e-4, 2.0)}
#: reflected link inertia (kg m^2, kg) about each joint at the home pose, for the damping (order of magnitude)
_LINK_INERTIA = {"outer_yaw": 0.2, "outer_pitch": 0.15, "insertion": 0.7, "tool_roll": 1e-6, "wrist_pitch": 1e-7,
                 "wrist_yaw": 1e-8, "jaw": 1e-9}


def _pos_quat(t: np.ndarray) -> tuple[str, str]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, t[:3, :3].ravel())
    return " ".join(f"{v:.10g}" for v in t[:3, 3]), " ".join(f"{v:.10g}" for v in quat)


def _fixed_part(link: DHLink) -> np.ndarray:
    return dh_transform(link.alpha, link.a, link.theta0, link.d0)


def _geoms(link: str) -> str:
    """Collision geometry (capsules, boxes) with masses, in the link's own DH frame (group 0: cameras draw them)."""
    c = 'class="psm"'
    return {
        # base (DH frame 0 at the RCM): the outer-yaw housing along the yaw axis (base y), beside the work site
        "base": f'<geom {c} name="yaw_housing" type="capsule" fromto="0 0.16 0 0 0.34 0" size="0.025" mass="4.0"/>'
                '<geom name="rcm_marker" type="sphere" size="0.002" rgba="1 0.8 0 0.6" contype="0" conaffinity="0"'
                ' group="1" mass="0"/>',
        # outer yaw link (frame 1: z = yaw axis = base -y, x = base +z at home): the arm rising from the housing
        "outer_yaw": f'<geom {c} name="yaw_link" type="box" pos="0.25 0 -0.16" size="0.2 0.02 0.015" mass="2.0"/>',
        # outer pitch link (frame 2: z = pitch axis, y = up the shaft): the remote-centre parallelogram and the rail
        "outer_pitch": f'<geom {c} name="parallelogram" type="box" pos="-0.09 0.45 0" size="0.07 0.015 0.012"'
                       ' mass="1.5"/>'
                       f'<geom {c} name="insertion_rail" type="box" pos="-0.03 0.3 0" size="0.008 0.17 0.01"'
                       ' mass="0.5"/>',
        # insertion carriage (frame 3 at the instrument mount, z = along the shaft towards the tip)
        "insertion": f'<geom {c} name="sterile_adapter" type="box" pos="-0.012 0 -0.02" size="0.018 0.03 0.02"'
                     ' mass="0.35"/>',
        # instrument shaft (frame 4 at the wrist-pitch axis, z along the shaft): 8 mm diameter, 416.2 mm long
        "tool_roll": f'<geom {c} name="shaft" type="capsule" fromto="0 0 -0.4162 0 0 -0.003" size="0.004"'
                     ' mass="0.12"/>',
        # wrist pitch clevis (frame 5: x along the shaft, towards the yaw axis 9.1 mm away)
        "wrist_pitch": f'<geom {c} name="wrist_clevis" type="capsule" fromto="0 0 0 0.0085 0 0" size="0.0028"'
                       ' mass="0.004"/>',
        # wrist yaw body (frame 6, z = yaw/jaw axis, y = along the jaws)
        "wrist_yaw": f'<geom {c} name="jaw_pivot" type="capsule" fromto="0 0 -0.0022 0 0 0.0022" size="0.0018"'
                     ' mass="0.002"/>',
        "jaw1": f'<geom {c} name="jaw1_geom" type="box" pos="0.0006 0.0062 0" size="0.0006 0.005 0.0012"'
                ' mass="0.001" rgba="0.75 0.75 0.8 1"/>',
        "jaw2": f'<geom {c} name="jaw2_geom" type="box" pos="-0.0006 0.0062 0" size="0.0006 0.005 0.0012"'
                ' mass="0.001" rgba="0.75 0.75 0.8 1"/>',
    }[link]


def _actuator(name: str, joint: str, ctrlrange: tuple[float, float]) -> str:
    armature, kp = _DRIVES[name]
    kv = 2.0 * np.sqrt(kp * (armature + _LINK_INERTIA[name]))
    return (f'<position name="{name}" joint="{joint}" kp="{kp:.6g}" kv="{kv:.6g}" '
            f'ctrlrange="{ctrlrange[0]:.6g} {ctrlrange[1]:.6g}"/>')


def psm_mjcf(wrist_camera: bool = True) -> str:
    """The PSM's MJCF (one robot, base = DH frame 0 at the world origin; the composer mounts it)."""
    body_open, body_close = [], []
    names = ["outer_yaw", "outer_pitch", "insertion", "tool_roll", "wrist_pitch", "wrist_yaw"]
    for link, name in zip(PSM_DH[:6], names, strict=True):
        pos, quat = _pos_quat(_fixed_part(link))
        kind = "slide" if link.prismatic else "hinge"
        armature = _DRIVES[name][0]
        body = f"{name}_link"
        extra = ""
        if name == "tool_roll" and wrist_camera:
            # endoscope-like view from 22 mm beside the shaft, 6 cm above the wrist, looking at the jaw tips
            cq = " ".join(f"{v:.8g}" for v in view_quat(np.array([-0.022, 0.0, 0.085]), up=(-1.0, 0.0, 0.0)))
            extra = f'<camera name="wrist" pos="0.022 0.0 -0.06" quat="{cq}" fovy="60"/>'
        if name == "wrist_yaw":
            tip = _fixed_part(PSM_DH[6]) @ TIP_TO_TOOL
            tpos, tquat = _pos_quat(tip)
            extra = (f'<site name="tool" pos="{tpos}" quat="{tquat}" size="0.0008" rgba="1 0.2 0.2 0" group="4"/>'
                     f'<body name="jaw1"><joint name="jaw1" type="hinge" axis="0 0 1" range="-0.6 0.05"'
                     f' armature="{_DRIVES["jaw"][0]}" damping="0.002"/>{_geoms("jaw1")}</body>'
                     f'<body name="jaw2"><joint name="jaw2" type="hinge" axis="0 0 1" range="-0.05 0.6"'
                     f' armature="{_DRIVES["jaw"][0]}" damping="0.002"/>{_geoms("jaw2")}</body>')
        body_open.append(
            f'<body name="{body}" pos="{pos}" quat="{quat}">'
            f'<joint name="{name}" type="{kind}" axis="0 0 1" range="{link.lower} {link.upper}"'
            f' armature="{armature}"/>{_geoms(name)}{extra}')
        body_close.append("</body>")
    chain = "".join(body_open) + "".join(body_close)
    acts = "".join(_actuator(n, n, (PSM_DH[i].lower, PSM_DH[i].upper)) for i, n in enumerate(names))
    acts += _actuator("jaw", "jaw1", (JAW_OPEN, JAW_CLOSED))
    return f"""
<mujoco model="dvrk_psm">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="psm">
      <geom group="0" rgba="0.55 0.57 0.62 1" contype="{CONTACT_ROBOT}" conaffinity="{CONTACT_RIGID}" condim="3"
        friction="0.6 0.005 0.0001" solref="0.004 1"/>
    </default>
  </default>
  <worldbody>
    <body name="base">{_geoms("base")}{chain}</body>
  </worldbody>
  <equality>
    <joint name="jaw_coupling" joint1="jaw2" joint2="jaw1" polycoef="0 -1 0 0 0" solref="0.004 1"/>
  </equality>
  <actuator>{acts}</actuator>
</mujoco>"""


def prepare_psm_spec(grasp_mode: str = "attach", wrist_camera: bool = True) -> mujoco.MjSpec:
    """The PSM as an MjSpec: gravity compensation on every body; in ``pinch`` mode the jaws also touch flexes."""
    if grasp_mode not in ("attach", "pinch"):
        raise ValueError(f"grasp_mode must be 'attach' or 'pinch', got {grasp_mode!r}")
    spec = mujoco.MjSpec.from_string(psm_mjcf(wrist_camera=wrist_camera))
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    if grasp_mode == "pinch":
        for geom in spec.geoms:
            if geom.name in ("jaw1_geom", "jaw2_geom"):
                geom.conaffinity = CONTACT_RIGID | CONTACT_DEFORMABLE
    return spec


#: home joints (rad, m): shaft straight down, wrist straight, tip 3 cm above the table for an RCM 12 cm above it
PSM_HOME = (0.0, 0.0, 0.0867, 0.0, 0.0, 0.0)


def psm_robot(prefix: str = "psm/", mount_pos: tuple[float, float, float] = (0.45, 0.0, 0.12),
              mount_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
              home: tuple[float, ...] | None = None, eef_name: str = "arm") -> RobotDescription:
    """The PSM as a robot part: base (the RCM) at ``mount_pos`` / ``mount_quat`` (world, metres, ``wxyz``), one end
    effector ``eef_name`` (six arm joints incl. the prismatic insertion, the ``tool`` site, the forceps as a
    parallel gripper of command width 1, the ``wrist`` camera). A second PSM is a second call with another prefix and
    mount."""
    eef = EndEffectorSpec(
        name=eef_name, arm_joints=PSM.arm_joints, arm_actuators=PSM.arm_actuators, site=PSM.tool_site,
        command=ParallelGripper(actuator=PSM.gripper_actuator, ctrl_open=JAW_OPEN, ctrl_closed=JAW_CLOSED,
                                finger_joints=PSM.finger_joints, finger_open=(JAW_OPEN, -JAW_OPEN),
                                finger_closed=(JAW_CLOSED, -JAW_CLOSED), finger_bodies=PSM.finger_bodies),
        home=tuple(home if home is not None else PSM_HOME), hand_body=PSM.hand_body, wrist_camera=PSM.wrist_camera)
    return RobotDescription(name="dvrk_psm", build=lambda grasp_mode: prepare_psm_spec(grasp_mode=grasp_mode),
                            prefix=prefix, end_effectors=(eef,), mount_pos=mount_pos, mount_quat=mount_quat,
                            base_body=PSM.base_body)
