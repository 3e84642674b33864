"""End effectors bound to a compiled scene: ids and ``qpos`` addresses resolved by name, command <-> actuators.

Commands: a :class:`~softmimicgen.sim.robots.base.ParallelGripper` takes one number, 0 open .. 1 closed (linear in
the actuator control); a :class:`~softmimicgen.sim.robots.base.JointHand` takes its finger joint targets (radians).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..controllers.attach import AttachGrasp
from ..controllers.ik import joint_qpos_addresses
from .base import EndEffectorSpec, JointHand, ParallelGripper, RobotDescription


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise ValueError(f"{kind.name.removeprefix('mjOBJ_').lower()} {name!r} not in the scene model")
    return i


@dataclass
class EndEffector:
    """An end effector bound to the compiled scene: ids and addresses resolved by name."""

    spec: EndEffectorSpec
    robot: RobotDescription
    arm_qadr: np.ndarray
    arm_act: np.ndarray
    site: int
    hand_body: int
    cmd_act: np.ndarray
    finger_qadr: np.ndarray
    finger_bodies: np.ndarray
    attach: AttachGrasp | None = None

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def width(self) -> int:
        return self.spec.command.width

    def scene_name(self, element: str) -> str:
        return self.robot.name_of(element)

    def command_ctrl(self, command: np.ndarray) -> np.ndarray:
        """Actuator controls of a command (gripper: 0 open .. 1 closed, linear; hand: the joint targets)."""
        c = self.spec.command
        if isinstance(c, ParallelGripper):
            g = float(np.clip(command[0], 0.0, 1.0))
            return np.array([c.ctrl_open * (1.0 - g) + c.ctrl_closed * g])
        return np.asarray(command, float)

    def finger_qpos(self, command: np.ndarray) -> np.ndarray:
        """Finger joint positions that match a command at rest (for resets)."""
        c = self.spec.command
        if isinstance(c, ParallelGripper):
            g = float(np.clip(command[0], 0.0, 1.0))
            return np.asarray(c.finger_open) * (1.0 - g) + np.asarray(c.finger_closed) * g
        return np.asarray(command, float)

    def closure(self, data: mujoco.MjData) -> float:
        """Measured closure in [0, 1] (0 fully open, 1 closed), mean over the fingers."""
        c = self.spec.command
        q = data.qpos[self.finger_qadr]
        if isinstance(c, ParallelGripper):
            return _between(q, c.finger_open, c.finger_closed)
        return _between(q, c.open, c.closed)

    def command_closure(self, command) -> float:
        """How closed a command is, 0 open .. 1 closed (a hand: mean normalised position between open and closed)."""
        c = self.spec.command
        cmd = np.atleast_1d(np.asarray(command, float))
        if isinstance(c, ParallelGripper):
            return float(cmd[0])
        return _between(cmd, c.open, c.closed)


def _between(q: np.ndarray, lo, hi) -> float:
    """Mean normalised position of ``q`` between ``lo`` (0) and ``hi`` (1) over the joints that move between the two
    (a joint with ``lo == hi`` says nothing about closure), clipped to [0, 1]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    moving = np.abs(hi - lo) > 1e-9
    if not moving.any():
        return 0.0
    return float(np.clip(np.mean((np.asarray(q, float)[moving] - lo[moving]) / (hi - lo)[moving]), 0.0, 1.0))


def bind_end_effector(model: mujoco.MjModel, robot: RobotDescription, eef: EndEffectorSpec,
                      attach: AttachGrasp | None = None) -> EndEffector:
    """Resolve an end effector's joints, actuators, site and bodies in the compiled scene, by name."""
    m = model
    n = robot.name_of
    c = eef.command
    if isinstance(c, ParallelGripper):
        cmd_act = [_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n(c.actuator))]
        fingers = c.finger_joints
    elif isinstance(c, JointHand):
        cmd_act = [_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n(a)) for a in c.actuators]
        fingers = c.joints
    else:
        raise TypeError(f"unknown end-effector command {type(c).__name__}")
    bound = EndEffector(
        spec=eef, robot=robot,
        arm_qadr=joint_qpos_addresses(m, [n(j) for j in eef.arm_joints]),
        arm_act=np.array([_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n(a)) for a in eef.arm_actuators]),
        site=_id(m, mujoco.mjtObj.mjOBJ_SITE, n(eef.site)),
        hand_body=_id(m, mujoco.mjtObj.mjOBJ_BODY, n(eef.hand_body)) if eef.hand_body else -1,
        cmd_act=np.array(cmd_act), finger_qadr=joint_qpos_addresses(m, [n(j) for j in fingers]),
        finger_bodies=np.array([_id(m, mujoco.mjtObj.mjOBJ_BODY, n(b)) for b in c.finger_bodies], dtype=int),
        attach=attach,
    )
    if attach is not None:
        attach.bind(m, n(eef.hand_body), n(eef.site))
    return bound
