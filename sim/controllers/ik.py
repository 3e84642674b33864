"""Differential inverse kinematics with ``mink`` on a robot-only model.

The controller keeps its own IK configuration ``q`` (the last joint target), so it is stateful: include
:meth:`EefIKController.get_state` in saved states. Each call to :meth:`solve` runs a few QP iterations (solver
``daqp``) of a FrameTask on the tool site plus a small PostureTask, under joint limits, from the previous target, and
returns new joint position targets (radians) for the position actuators of the scene model. The per-call joint change
is clipped to ``max_joint_step`` radians so that an unreachable or far target cannot make the arm jump.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np


class EefIKController:
    """Tool-site pose target (4x4, robot base = world frame) -> arm joint targets.

    Args:
        model: robot-only MjModel (e.g. :func:`softmimicgen.sim.robots.make_panda_ik_model`); its first ``n_arm``
            qpos entries are the arm joints.
        site: tool site name in ``model``.
        posture: nominal arm configuration (radians) for the posture task.
        n_arm: number of arm joints driven by the controller.
        iterations: QP iterations per :meth:`solve` call.
        dt: integration step of each iteration, seconds (the QP's velocity unit; 1 iteration with gain 1 reaches a
            reachable target up to linearisation error).
        position_cost, orientation_cost, posture_cost: task weights (1/m, 1/rad, 1/rad).
        max_joint_step: clip of the joint target change per call, radians.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        site: str,
        posture: np.ndarray,
        n_arm: int = 7,
        iterations: int = 3,
        dt: float = 0.05,
        position_cost: float = 1.0,
        orientation_cost: float = 0.5,
        posture_cost: float = 1e-3,
        max_joint_step: float = 0.12,
    ) -> None:
        self.model = model
        self.n_arm = n_arm
        self.iterations = iterations
        self.dt = dt
        self.max_joint_step = max_joint_step
        self.configuration = mink.Configuration(model)
        self.frame_task = mink.FrameTask(site, "site", position_cost=position_cost,
                                         orientation_cost=orientation_cost, lm_damping=1e-3)
        self.posture_task = mink.PostureTask(model, cost=posture_cost)
        self.limits = [mink.ConfigurationLimit(model)]
        self._posture = np.asarray(model.qpos0, dtype=float).copy()
        self._posture[:n_arm] = posture
        self.posture_task.set_target(self._posture)
        self._site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        self.q = self._posture.copy()

    # --- state ------------------------------------------------------------------------------------------------------
    def reset(self, arm_q: np.ndarray) -> None:
        """Start from the measured arm joint angles (radians)."""
        self.q = self._posture.copy()
        self.q[: self.n_arm] = arm_q
        self.configuration.update(self.q)

    def get_state(self) -> np.ndarray:
        return self.q.copy()

    def set_state(self, state: np.ndarray) -> None:
        self.q = np.asarray(state, dtype=float).copy()
        self.configuration.update(self.q)

    @property
    def state_size(self) -> int:
        return self.model.nq

    # --- control ----------------------------------------------------------------------------------------------------
    def solve(self, target: np.ndarray) -> np.ndarray:
        """One control step towards ``target`` (4x4 tool pose, world); returns arm joint targets (n_arm,)."""
        self.configuration.update(self.q)
        self.frame_task.set_target(mink.SE3.from_matrix(np.asarray(target, dtype=float)))
        q = self.q.copy()
        for _ in range(self.iterations):
            try:
                v = mink.solve_ik(self.configuration, [self.frame_task, self.posture_task], self.dt, "daqp",
                                  damping=1e-6, limits=self.limits)
            except mink.NoSolutionFound:
                break
            self.configuration.integrate_inplace(v, self.dt)
        q_new = self.configuration.q.copy()
        step = np.clip(q_new[: self.n_arm] - q[: self.n_arm], -self.max_joint_step, self.max_joint_step)
        q[: self.n_arm] += step
        self.q = q
        self.configuration.update(self.q)
        return self.q[: self.n_arm].copy()

    def forward(self, arm_q: np.ndarray) -> np.ndarray:
        """Tool pose (4x4, world) of the robot-only model at arm joints ``arm_q``."""
        q = self._posture.copy()
        q[: self.n_arm] = arm_q
        self.configuration.update(q)
        pose = np.eye(4)
        pose[:3, :3] = self.configuration.data.site_xmat[self._site_id].reshape(3, 3)
        pose[:3, 3] = self.configuration.data.site_xpos[self._site_id]
        self.configuration.update(self.q)
        return pose
