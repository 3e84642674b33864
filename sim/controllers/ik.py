"""Whole-body differential inverse kinematics with ``mink``: one configuration, one frame task per end effector.

The IK runs on a *robots-only* model composed exactly like the scene (same robots, mounts and prefixes, so every
joint and site has its scene name) but without the objects: a towel's hundreds of vertex joints would make every QP
hundreds of variables wider for nothing. Joints are always selected **by name** (never by their position in
``qpos``), so a humanoid's floating base or a robot's finger joints can sit anywhere.

Each :meth:`WholeBodyIK.solve` call runs a few QP iterations (solver ``daqp``) of one ``FrameTask`` per end effector
(its tool site), a small ``PostureTask`` towards the home configuration, joint limits and, optionally, collision
avoidance between the geoms of different arms, from the previous joint targets; it returns new joint position targets
(radians, metres for prismatic joints). The per-call change of every driven joint is clipped to ``max_joint_step`` so
that an unreachable or far target cannot make an arm jump. The controller is stateful (its last joint targets): put
:meth:`WholeBodyIK.get_state` into saved states.
"""

from __future__ import annotations

from collections.abc import Sequence

import mink
import mujoco
import numpy as np


def joint_qpos_addresses(model: mujoco.MjModel, joints: Sequence[str]) -> np.ndarray:
    """``qpos`` addresses of named 1-dof joints; a one-line error names a missing joint."""
    out = []
    for name in joints:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ValueError(f"joint {name!r} not in the model")
        out.append(int(model.jnt_qposadr[jid]))
    return np.array(out, dtype=int)


class WholeBodyIK:
    """End-effector pose targets (4x4, world) -> joint targets of every driven joint.

    Args:
        model: the robots-only model (:func:`softmimicgen.sim.scene.compose_robots`).
        effectors: end-effector name -> (tool site name, names of the joints driven for it).
        posture: joint name -> nominal position, for the posture task and the initial state (others: ``qpos0``).
        iterations: QP iterations per :meth:`solve` call.
        dt: integration step of each iteration, seconds (the QP's velocity unit).
        position_cost, orientation_cost, posture_cost: task weights (1/m, 1/rad, 1/rad).
        max_joint_step: clip of each driven joint's target change per call (radians or metres).
        collision_pairs: pairs of geom lists (names or ids) that must not come closer than ``min_distance`` (e.g. the
            left and the right arm's collision geoms); ``None`` or empty for none.
        min_distance: minimum distance of a collision pair, metres.
        uniform_step: scale the whole joint step down when one joint exceeds ``max_joint_step`` (keeps the
            direction of the motion; for arms whose Jacobian is ill-conditioned near their home, e.g. the G1) instead
            of clipping each joint on its own (the default, cheaper to reason about for a well-conditioned arm).
        lm_damping: Levenberg-Marquardt damping of the frame tasks (larger = calmer near singularities).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        effectors: dict[str, tuple[str, Sequence[str]]],
        posture: dict[str, float],
        iterations: int = 3,
        dt: float = 0.05,
        position_cost: float = 1.0,
        orientation_cost: float = 0.5,
        posture_cost: float = 1e-3,
        max_joint_step: float = 0.12,
        collision_pairs: Sequence[tuple[Sequence[str | int], Sequence[str | int]]] | None = None,
        min_distance: float = 0.02,
        uniform_step: bool = False,
        lm_damping: float = 1e-3,
    ) -> None:
        self.model = model
        self.iterations = iterations
        self.dt = dt
        self.max_joint_step = max_joint_step
        self.uniform_step = uniform_step
        self.names = tuple(effectors)
        self.configuration = mink.Configuration(model)
        self.frame_tasks = {
            eef: mink.FrameTask(site, "site", position_cost=position_cost, orientation_cost=orientation_cost,
                                lm_damping=lm_damping)
            for eef, (site, _) in effectors.items()
        }
        self.posture_task = mink.PostureTask(model, cost=posture_cost)
        self.limits: list = [mink.ConfigurationLimit(model)]
        if collision_pairs:
            pairs = [(list(a), list(b)) for a, b in collision_pairs]
            self.limits.append(mink.CollisionAvoidanceLimit(model, pairs, minimum_distance_from_collisions=min_distance,
                                                            collision_detection_distance=min_distance + 0.05))
        self._tasks = [*self.frame_tasks.values(), self.posture_task]
        self._qadr = {eef: joint_qpos_addresses(model, joints) for eef, (_, joints) in effectors.items()}
        frozen = self._coupled_undriven_joints(effectors)
        if frozen:  # e.g. a humanoid's waist when no end effector drives it: the QP must not move it either
            self.limits.append(mink.VelocityLimit(model, dict.fromkeys(frozen, 1e-9)))
        self._site_ids = {eef: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
                          for eef, (site, _) in effectors.items()}
        self._posture = np.asarray(model.qpos0, dtype=float).copy()
        for name, value in posture.items():
            self._posture[joint_qpos_addresses(model, [name])] = value
        self.posture_task.set_target(self._posture)
        self._driven = np.unique(np.concatenate(list(self._qadr.values())))
        self.q = self._posture.copy()

    def _coupled_undriven_joints(self, effectors: dict[str, tuple[str, Sequence[str]]]) -> list[str]:
        """1-dof joints that move some end-effector site but are driven by no end effector (names)."""
        m = self.model
        driven = {j for _, joints in effectors.values() for j in joints}
        ancestors: set[int] = set()
        for site, _ in effectors.values():
            body = int(m.site_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)])
            while body > 0:
                ancestors.add(body)
                body = int(m.body_parentid[body])
        return [m.joint(j).name for j in range(m.njnt)
                if m.jnt_bodyid[j] in ancestors and m.joint(j).name not in driven
                and int(m.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))]

    # --- state ------------------------------------------------------------------------------------------------------
    def reset(self, joints: dict[str, np.ndarray]) -> None:
        """Start from measured joint positions, per end effector (its driven joints, in their order)."""
        self.q = self._posture.copy()
        for eef, q in joints.items():
            self.q[self._qadr[eef]] = q
        self.configuration.update(self.q)

    def get_state(self) -> np.ndarray:
        return self.q.copy()

    def set_state(self, state: np.ndarray) -> None:
        self.q = np.asarray(state, dtype=float).copy()
        self.configuration.update(self.q)

    @property
    def state_size(self) -> int:
        return self.model.nq

    def joints(self, eef: str) -> np.ndarray:
        """The current joint targets of one end effector's driven joints."""
        return self.q[self._qadr[eef]].copy()

    def set_joints(self, eef: str, q: np.ndarray) -> None:
        """Overwrite one end effector's joint targets (joint-space actions)."""
        self.q[self._qadr[eef]] = q
        self.configuration.update(self.q)

    # --- control ----------------------------------------------------------------------------------------------------
    def solve(self, targets: dict[str, np.ndarray], commit: bool = True) -> dict[str, np.ndarray]:
        """One control step towards ``targets`` (eef name -> 4x4 site pose, world); returns each end effector's
        joint targets. ``commit=False`` leaves the controller's state unchanged."""
        self.configuration.update(self.q)
        for eef, task in self.frame_tasks.items():
            task.set_target(mink.SE3.from_matrix(np.asarray(targets[eef], dtype=float)))
        q = self.q.copy()
        for _ in range(self.iterations):
            try:
                v = mink.solve_ik(self.configuration, self._tasks, self.dt, "daqp", damping=1e-6, limits=self.limits)
            except mink.NoSolutionFound:
                break
            self.configuration.integrate_inplace(v, self.dt)
        q_new = self.configuration.q
        d = self._driven
        step = q_new[d] - q[d]
        if self.uniform_step:
            peak = float(np.max(np.abs(step))) if len(step) else 0.0
            q[d] += step * min(1.0, self.max_joint_step / peak) if peak > 0 else step
        else:
            q[d] += np.clip(step, -self.max_joint_step, self.max_joint_step)
        if commit:
            self.q = q
        self.configuration.update(self.q)
        return {eef: q[adr].copy() for eef, adr in self._qadr.items()}

    def forward(self, joints: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Site poses (4x4, world) of the robots-only model at the given joint positions (others: current)."""
        q = self.q.copy()
        for eef, value in joints.items():
            q[self._qadr[eef]] = value
        self.configuration.update(q)
        out = {}
        for eef, sid in self._site_ids.items():
            pose = np.eye(4)
            pose[:3, :3] = self.configuration.data.site_xmat[sid].reshape(3, 3)
            pose[:3, 3] = self.configuration.data.site_xpos[sid]
            out[eef] = pose
        self.configuration.update(self.q)
        return out
