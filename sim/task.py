"""``ComposedTaskEnv``: the generic task env over end effectors, composed from robot, object and arena parts.

A task module subclasses it and says only what is task-specific (dm_control's ``Lift(arena, arm, hand, prop)``):

* :meth:`build_robots` -> robot descriptions (:mod:`softmimicgen.sim.robots`); :meth:`build_objects` -> scene
  objects (:class:`softmimicgen.sim.objects.base.SceneObject`);
* :meth:`reset_objects` (place the objects for ``"source"`` D / ``"target"`` D'), :meth:`subtask_signals`,
  :meth:`is_success`, :meth:`failure_reason`, :meth:`make_demonstrator`, ``task_spec``, ``max_episode_steps``;
* optionally ``integrator`` (``"discrete"`` for flex elasticity), ``default_grasp_mode``, ``settle_steps``,
  ``initial_gripper``, :meth:`home_qpos`, :meth:`environment_nodes`, :meth:`attach_candidates`,
  :meth:`customize_spec`.

Everything else loops over the end effectors of the robots (``arms``, in robot then end-effector order):

* **Control.** One whole-body IK (:class:`~softmimicgen.sim.controllers.ik.WholeBodyIK`, one frame task per end
  effector, joints by name) turns end-effector pose targets into joint position targets; each end effector's command
  (gripper 0 open .. 1 closed, or a hand's joint targets) drives its actuators; attach-on-close grasps (one per end
  effector) tie the nearest grasp target to the hand in ``"attach"`` mode. Each ``step`` sets the targets, runs
  ``n_substeps`` physics steps (``1/fps`` s) and leaves the position and velocity stages of the new state computed
  (``mj_step1``: nodes, contacts and velocities are exact; the next step finishes it with ``mj_step2``).
* **Actions** (``action_space``): ``"eef"`` (default) - per end effector ``[position 3 (world, m), rotation 6D
  (first two columns of R, world) 6, command k]``, absolute; ``"joint"`` - per end effector ``[arm joint position
  targets n (rad / m), command k]``, the targets the IK produced (what real robot datasets carry). Both replay to the
  same trajectory: :meth:`target_to_action` solves the IK without changing its state, and ``step`` of a joint action
  makes those targets the IK's state.
* **State**: per end effector ``[eef position 3, eef quaternion wxyz 4, command state k (gripper: measured closure
  0..1; hand: finger joint positions), arm joints n]``; names are prefixed with the end-effector name when there
  is more than one.
* **Cameras**: ``"scene"``, and a wrist camera per end effector that has one (``"wrist"`` for a single end effector,
  ``"<eef>_wrist"`` otherwise).

Frames and units: world frame, metres, radians. The end-effector frame is each end effector's tool site (z =
approach); ``grasp_offset`` is the site -> grasp point vector in that frame.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from .arena import CONTACT_ROBOT
from .base import TaskEnv, matrix_from_rot6d, rot6d_from_matrix
from .cameras import SCENE_CAMERA, CameraRig, depth_to_points
from .controllers.attach import AttachGrasp
from .controllers.ik import WholeBodyIK
from .controllers.waypoints import MultiArmScript, Segment, WaypointScript
from .objects.base import SceneObject
from .robots.base import EndEffectorSpec, ParallelGripper, RobotDescription
from .robots.binding import EndEffector, bind_end_effector
from .scene import compose_robots, compose_scene

_STATE_SIG = mujoco.mjtState.mjSTATE_INTEGRATION


def _update_sleep(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """The arrays MuJoCo derives from ``mjData.tree_asleep`` (its ``mj_updateSleep``, not in the Python bindings):
    ``tree_awake``, ``body_awake`` (-1 static, 0 asleep, 1 awake; mocap-rooted static bodies count as awake), the
    awake body / parent / dof index lists and their counts."""
    d.tree_awake[:] = d.tree_asleep < 0
    d.ntree_awake = int(d.tree_awake.sum())
    tree = m.body_treeid
    mocap = m.body_mocapid[m.body_rootid] >= 0
    body = np.where(tree < 0, np.where(mocap, 1, -1), d.tree_awake[np.maximum(tree, 0)])
    d.body_awake[:] = body
    awake = np.flatnonzero(body != 0)
    d.body_awake_ind[:len(awake)] = awake
    d.nbody_awake = len(awake)
    parents = np.flatnonzero((np.arange(m.nbody) > 0) & (body[m.body_parentid] != 0))
    d.parent_awake_ind[:len(parents)] = parents
    d.nparent_awake = len(parents)
    dof_body = m.dof_bodyid
    dofs = np.flatnonzero((tree[dof_body] >= 0) & (body[dof_body] == 1))
    d.dof_awake_ind[:len(dofs)] = dofs
    d.nv_awake = len(dofs)
ACTION_SPACES = ("eef", "joint")


class ComposedTaskEnv(TaskEnv):
    """A table-top task composed from robots, objects and the arena.

    Args:
        cameras: observation cameras (``"scene"``, wrist cameras: see the module doc); ``()`` for state-only runs.
        image_size: (height, width) of camera observations, pixels.
        grasp_mode: ``"attach"`` (equality attach-on-close) or ``"pinch"`` (physical friction grasp); ``None`` uses the
            task's ``default_grasp_mode``.
        depth: also return ``observation.depth.<cam>`` (float32 metres, H x W).
        render_geom_groups: geom groups drawn into camera observations. Default (0, 1, 3): collision meshes (~4x
            cheaper than visual meshes, group 2, on a CPU renderer); ``render`` (for people) draws the visual meshes.
        attach_radius: largest grasp-point-to-target distance for attach-on-close, metres.
        antialias: 4x multisampling in camera observations (off: ~2.3x cheaper rendering on a CPU).
        action_space: ``"eef"`` (absolute end-effector poses) or ``"joint"`` (joint position targets).
    """

    fps = 20
    timestep = 0.002
    integrator = "implicitfast"
    default_grasp_mode = "attach"
    #: physics steps run after placing the objects in ``reset`` (let them settle), at the initial arm pose
    settle_steps = 100
    #: noise on the home arm joints at reset (radians, uniform +-)
    home_noise = 0.02
    #: command of every end effector at reset (gripper: 0 open .. 1 closed); fingers start at the matching opening
    initial_gripper = 0.0
    #: keep the arms' geoms apart in the IK (needs more than one robot); minimum distance, metres (0 = off)
    arm_clearance = 0.0
    #: IK settings passed to :class:`WholeBodyIK`
    ik_settings: dict[str, Any] = {}
    #: on a task with several end effectors, what ``"wrist"`` in ``cameras`` stands for (callers written for one arm,
    #: e.g. ``record-source``, ask for ``("scene", "wrist")``); ``None`` = every end effector's wrist camera
    wrist_alias: tuple[str, ...] | None = None

    def __init__(
        self,
        cameras: tuple[str, ...] = ("scene", "wrist"),
        image_size: tuple[int, int] = (84, 84),
        grasp_mode: str | None = None,
        depth: bool = False,
        render_geom_groups: tuple[int, ...] = (0, 1, 3),
        attach_radius: float = 0.02,
        antialias: bool = False,
        action_space: str = "eef",
    ) -> None:
        self.grasp_mode = grasp_mode or self.default_grasp_mode
        if self.grasp_mode not in ("attach", "pinch"):
            raise ValueError(f"grasp_mode must be 'attach' or 'pinch', got {self.grasp_mode!r}")
        if action_space not in ACTION_SPACES:
            raise ValueError(f"action_space must be 'eef' or 'joint', got {action_space!r}")
        self.action_space = action_space
        self.robots = tuple(self.build_robots())
        self.scene_objects: list[SceneObject] = list(self.build_objects())
        for obj in self.scene_objects:
            if not isinstance(obj, SceneObject):
                raise TypeError(f"{type(obj).__name__} is not a SceneObject")
        self._objects = {o.name: o for o in self.scene_objects}
        self.objects = tuple(self._objects)
        eef_specs = [(r, e) for r in self.robots for e in r.end_effectors]
        self.arms = tuple(e.name for _, e in eef_specs)
        if len(set(self.arms)) != len(self.arms):
            raise ValueError(f"end-effector names must be distinct, got {self.arms}")
        self.cameras = self._expand_wrist(tuple(cameras))
        self.image_size = tuple(image_size)
        self.depth = depth

        spec = compose_scene(self.robots, self.scene_objects, self.grasp_mode, self.integrator, self.timestep)
        attaches: dict[str, AttachGrasp] = {}
        if self.grasp_mode == "attach":
            names, kinds = self.attach_candidates()
            for robot, eef in eef_specs:
                prefix = "attach" if len(eef_specs) == 1 else f"attach_{eef.name}"
                attaches[eef.name] = AttachGrasp(names, kinds, radius=attach_radius, prefix=prefix)
                attaches[eef.name].add_to_spec(spec, robot.name_of(eef.hand_body))
        self.customize_spec(spec)
        if self.sleep:
            spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        self.spec = spec
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        for obj in self.scene_objects:
            obj.bind(self.model)
        self.eefs: dict[str, EndEffector] = {}
        for robot, eef in eef_specs:
            self.eefs[eef.name] = bind_end_effector(self.model, robot, eef, attaches.get(eef.name))
        self._robot_geoms = np.array([g for g in range(self.model.ngeom)
                                      if self.model.body(self.model.geom_bodyid[g]).name.startswith(
                                          tuple(r.prefix for r in self.robots))], dtype=int)
        self.n_substeps = int(round(1.0 / (self.fps * self.model.opt.timestep)))
        self.ik = self._make_ik()
        self.rig = CameraRig(self.model, tuple(self.camera_name(c) for c in self.cameras), *self.image_size,
                             geom_groups=render_geom_groups, samples=4 if antialias else 0) if self.cameras else None
        self._render_rig: CameraRig | None = None
        self._commands = {a: self._initial_command(a) for a in self.arms}
        self._step_count = 0

    # --- hooks for subclasses ---------------------------------------------------------------------------------------
    def build_robots(self) -> list[RobotDescription]:
        raise NotImplementedError

    def build_objects(self) -> list[SceneObject]:
        raise NotImplementedError

    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        raise NotImplementedError

    def home_qpos(self, arm: str) -> np.ndarray:
        """Arm joint positions of ``arm`` at reset, also its IK posture target (radians / metres). Default: the end
        effector's ``home``."""
        return np.array(self._eef_spec(arm).home, float)

    def attach_candidates(self) -> tuple[list[str], list[str]]:
        """Bodies attach-on-close may grab, and the equality kind of each (``connect`` soft, ``weld`` rigid)."""
        names, kinds = [], []
        for obj in self.scene_objects:
            for body in obj.grasp_targets():
                names.append(body)
                kinds.append("connect" if obj.soft else "weld")
        return names, kinds

    def customize_spec(self, spec: mujoco.MjSpec) -> None:  # noqa: B027 - optional hook
        """Last edits of the scene spec before compiling."""

    def environment_nodes(self) -> np.ndarray:
        """Nodes flattened into ``observation.environment_state`` (K,3); default: every object's nodes."""
        return np.concatenate([self.object_nodes(n) for n in self.objects])

    def _after_reset(self) -> None:  # noqa: B027 - optional hook
        """Called at the end of ``reset`` (e.g. to record initial object state)."""

    def early_failure(self, current: dict[str, str | None]) -> str | None:
        """Fail fast: a reason string once the running attempt has *certainly* failed, else None (the default).

        The generator calls it after every control step (settle steps included) with ``current``: arm -> name of
        the subtask that arm is executing (or last executed; None before its first one). A string stops the attempt
        at once as a ``task_failure`` with that string as its detail, so return one only for states
        :meth:`is_success` cannot recover from (the object dropped off the table, the tower toppled). It must only
        observe (no physics change, no random numbers) and be cheap; :attr:`step_count` gives the control step.
        """
        return None

    # --- binding ----------------------------------------------------------------------------------------------------
    def _eef_spec(self, arm: str) -> EndEffectorSpec:
        for robot in self.robots:
            for eef in robot.end_effectors:
                if eef.name == arm:
                    return eef
        raise ValueError(f"unknown arm {arm!r}; arms are {self.arms}")

    def _make_ik(self) -> WholeBodyIK:
        effectors, posture = {}, {}
        for arm, e in self.eefs.items():
            joints = [e.scene_name(j) for j in e.spec.arm_joints]
            effectors[arm] = (e.scene_name(e.spec.site), joints)
            posture.update(zip(joints, self.home_qpos(arm), strict=True))
        model = compose_robots(self.robots, self.grasp_mode)
        pairs = None
        if self.arm_clearance > 0 and len(self.robots) > 1:
            # collision geoms (by id: Menagerie geoms are mostly unnamed) of each robot, every pair of robots
            geoms = [[g for g in range(model.ngeom) if model.geom_contype[g] != 0
                      and model.body(model.geom_bodyid[g]).name.startswith(r.prefix)] for r in self.robots]
            pairs = [(geoms[i], geoms[j]) for i in range(len(geoms)) for j in range(i + 1, len(geoms))
                     if geoms[i] and geoms[j]] or None
            # mink keeps only pairs whose masks would collide; the scene never lets robot geoms touch each other
            # (CONTACT_ROBOT is not in their conaffinity), so open that bit in this kinematics-only model
            for g in (g for group in geoms for g in group):
                model.geom_conaffinity[g] |= CONTACT_ROBOT
        return WholeBodyIK(model, effectors, posture, collision_pairs=pairs, min_distance=self.arm_clearance,
                           **self.ik_settings)

    def _initial_command(self, arm: str) -> np.ndarray:
        c = self._eef_spec(arm).command
        if isinstance(c, ParallelGripper):
            return np.array([float(self.initial_gripper)])
        return np.asarray(c.open, float)

    def _expand_wrist(self, cameras: tuple[str, ...]) -> tuple[str, ...]:
        if len(self.arms) == 1 or "wrist" not in cameras:
            return cameras
        wrists = self.wrist_alias if self.wrist_alias is not None else tuple(
            f"{e.name}_wrist" for r in self.robots for e in r.end_effectors if e.wrist_camera)
        return tuple(dict.fromkeys(c for cam in cameras for c in (wrists if cam == "wrist" else (cam,))))

    def camera_names(self) -> dict[str, str]:
        """Observation camera name -> model camera name: ``"scene"`` and the wrist cameras (``"wrist"`` for a single
        end effector, ``"<eef>_wrist"`` otherwise)."""
        names = {SCENE_CAMERA: SCENE_CAMERA}
        eefs = [(r, e) for r in self.robots for e in r.end_effectors if e.wrist_camera]
        for robot, eef in eefs:
            key = "wrist" if len(self.arms) == 1 else f"{eef.name}_wrist"
            names[key] = robot.name_of(eef.wrist_camera)
        return names

    def camera_name(self, camera: str) -> str:
        """Model camera name of an observation camera (``"wrist"`` -> ``"panda/wrist"``); other names pass through."""
        return self.camera_names().get(camera, camera)

    # --- robot helpers ----------------------------------------------------------------------------------------------
    def _eef(self, arm: str) -> EndEffector:
        if arm not in self.eefs:
            raise ValueError(f"unknown arm {arm!r}; arms are {self.arms}")
        return self.eefs[arm]

    def arm_qpos(self, arm: str | None = None) -> np.ndarray:
        return self.data.qpos[self._eef(arm or self.arms[0]).arm_qadr].copy()

    def gripper_closure(self, arm: str | None = None) -> float:
        """Measured closure of an end effector's fingers in [0, 1] (0 = fully open, 1 = closed)."""
        return self._eef(arm or self.arms[0]).closure(self.data)

    def _finger_touches(self, arm: str | None, hit) -> tuple[bool, ...]:
        e = self._eef(arm or self.arms[0])
        touched = [False] * len(e.finger_bodies)
        d, m = self.data, self.model
        for i in range(d.ncon):
            c = d.contact[i]
            for k in (0, 1):
                g = c.geom[k]
                if g < 0 or not hit(c, k):
                    continue
                body = m.geom_bodyid[g]
                for f, fb in enumerate(e.finger_bodies):
                    touched[f] |= body == fb
        return tuple(touched)

    def finger_contacts(self, geom_id: int, arm: str | None = None) -> tuple[bool, ...]:
        """Per finger of ``arm``: whether it touches geom ``geom_id``."""
        return self._finger_touches(arm, lambda c, k: c.geom[1 - k] == geom_id)

    def finger_flex_contacts(self, flex_id: int, arm: str | None = None) -> tuple[bool, ...]:
        """Per finger of ``arm``: whether it touches flex ``flex_id``."""
        return self._finger_touches(arm, lambda c, k: c.flex[1 - k] == flex_id)

    def is_grasping(self, arm: str = "arm") -> bool | None:
        """Attach mode: a grasp target is bound to the hand. Pinch mode: unknown (None)."""
        e = self._eef(arm)
        return e.attach.attached_body() is not None if e.attach is not None else None

    def attached_body(self, arm: str | None = None) -> str | None:
        e = self._eef(arm or self.arms[0])
        return e.attach.attached_body() if e.attach is not None else None

    # --- episode ----------------------------------------------------------------------------------------------------
    def reset(self, seed: int, distribution: str = "source") -> dict[str, np.ndarray]:
        if distribution not in ("source", "target"):
            raise ValueError(f"distribution must be 'source' or 'target', got {distribution!r}")
        rng = np.random.default_rng(seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        start = {}
        for arm, e in self.eefs.items():
            home = self.home_qpos(arm)
            q = home + rng.uniform(-self.home_noise, self.home_noise, size=len(home))
            cmd = self._initial_command(arm)
            d.qpos[e.arm_qadr] = q
            d.qpos[e.finger_qadr] = e.finger_qpos(cmd)
            d.ctrl[e.arm_act] = q
            d.ctrl[e.cmd_act] = e.command_ctrl(cmd)
            self._commands[arm] = cmd
            start[arm] = q
            if e.attach is not None:
                e.attach.reset(d)
        self.ik.reset(start)
        for obj in self.scene_objects:
            obj.reset(d)
        self.reset_objects(rng, distribution)
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=self.settle_steps)
        d.time = 0.0
        mujoco.mj_forward(m, d)
        self._mark_stage()
        self._step_count = 0
        self._after_reset()
        return self.observation()

    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        m, d = self.model, self.data
        if self.action_space == "joint":
            joints, commands = self._split_joint_action(action)
            for arm, q in joints.items():
                self.ik.set_joints(arm, q)
        else:
            targets, commands = self.action_to_target(action)
            joints = self.ik.solve(targets)
        for arm, e in self.eefs.items():
            d.ctrl[e.arm_act] = joints[arm]
            cmd = np.atleast_1d(np.asarray(commands[arm], float))
            if e.width == 1:
                cmd = np.clip(cmd, 0.0, 1.0)
            self._commands[arm] = cmd
            d.ctrl[e.cmd_act] = e.command_ctrl(cmd)
            if e.attach is not None:
                e.attach.update(d, e.command_closure(cmd))
        n = self.n_substeps
        if self._stage_valid():
            mujoco.mj_step2(m, d)  # the position / velocity stages of this state are already computed
            n -= 1
        if n:
            mujoco.mj_step(m, d, nstep=n)
        mujoco.mj_step1(m, d)
        self._mark_stage()
        self._step_count += 1
        return self.observation()

    # The position and velocity stages of the state an observation is taken in: ``step`` ends with ``mj_step1``
    # (kinematics, flex vertices, contacts, velocities - everything an observation, a signal or a success check
    # reads), and the next ``step`` finishes that first physics step with ``mj_step2`` (actuation, constraint solve,
    # integration) instead of recomputing it in a full ``mj_step``. Same arithmetic as ``mj_step`` x substeps +
    # ``mj_forward``, one forward pass fewer per control step (bit-identical trajectories: tests/test_run_overhead.py).
    # Reused only when nothing but the controls changed since (qpos, qvel, act, eq_active, mocap, applied forces,
    # plastic, the model's eq_data compared); set ``reuse_stages = False`` where a subclass edits other model fields
    # between steps.
    reuse_stages = True
    _STAGE_FIELDS = ("qpos", "qvel", "act", "eq_active", "mocap_pos", "mocap_quat", "qfrc_applied", "xfrc_applied",
                     "plastic", "tree_asleep")

    def _mark_stage(self) -> None:
        d = self.data
        self._stage = (float(d.time), *(getattr(d, f).copy() for f in self._STAGE_FIELDS),
                       self.model.eq_data.copy()) if self.reuse_stages else None

    def _stage_valid(self) -> bool:
        st = getattr(self, "_stage", None)
        if st is None:
            return False
        d = self.data
        if float(d.time) != st[0]:
            return False
        for f, v in zip(self._STAGE_FIELDS, st[1:], strict=False):
            if not np.array_equal(getattr(d, f), v):
                return False
        return np.array_equal(self.model.eq_data, st[-1])

    @property
    def step_count(self) -> int:
        return self._step_count

    # --- observations -----------------------------------------------------------------------------------------------
    def _state_names(self) -> list[str]:
        names = []
        multi = len(self.arms) > 1
        for arm, e in self.eefs.items():
            pre = f"{arm}_" if multi else ""
            cmd = ["gripper_closure"] if e.width == 1 else [f"{j}_pos" for j in e.spec.command.names]
            names += ([f"{pre}eef_pos_{a}" for a in "xyz"] + [f"{pre}eef_quat_{a}" for a in "wxyz"]
                      + [pre + c for c in cmd] + [f"{pre}{j}_pos" for j in e.spec.arm_joints])
        return names

    def observation(self) -> dict[str, np.ndarray]:
        d = self.data
        parts = []
        for e in self.eefs.values():
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, d.site_xmat[e.site])
            cmd_state = [e.closure(d)] if e.width == 1 else d.qpos[e.finger_qadr]
            parts += [d.site_xpos[e.site], quat, cmd_state, d.qpos[e.arm_qadr]]
        obs = {
            "observation.state": np.concatenate(parts).astype(np.float32),
            "observation.environment_state": self.environment_nodes().ravel().astype(np.float32),
        }
        if self.rig is not None:
            for cam in self.cameras:
                obs[f"observation.images.{cam}"] = self.rig.rgb(d, self.camera_name(cam))
                if self.depth:
                    obs[f"observation.depth.{cam}"] = self.rig.depth(d, self.camera_name(cam))
        return obs

    def action_names(self) -> list[str]:
        """Names of the action entries, per end effector (see the module doc)."""
        names = []
        for arm, e in self.eefs.items():
            cmd = list(e.spec.command.names)
            if self.action_space == "joint":
                names += [f"{arm}_{j}" for j in e.spec.arm_joints] + [f"{arm}_{c}" for c in cmd]
            else:
                names += ([f"{arm}_pos_{a}" for a in "xyz"] + [f"{arm}_rot6d_{i}" for i in range(6)]
                          + [f"{arm}_{c}" for c in cmd])
        return names

    @property
    def features(self) -> dict[str, dict[str, Any]]:
        env_n = self.environment_nodes().shape[0]
        state = self._state_names()
        feats: dict[str, dict[str, Any]] = {
            "observation.state": {"dtype": "float32", "shape": (len(state),), "names": state},
            "observation.environment_state": {
                "dtype": "float32", "shape": (3 * env_n,),
                "names": [f"node{i}_{a}" for i in range(env_n) for a in "xyz"],
            },
        }
        h, w = self.image_size
        for cam in self.cameras:
            feats[f"observation.images.{cam}"] = {"dtype": "video", "shape": (h, w, 3),
                                                   "names": ["height", "width", "channels"]}
            if self.depth:
                feats[f"observation.depth.{cam}"] = {"dtype": "float32", "shape": (h, w), "names": ["height", "width"]}
        names = self.action_names()
        feats["action"] = {"dtype": "float32", "shape": (len(names),), "names": names}
        return feats

    # --- robot interface --------------------------------------------------------------------------------------------
    def eef_pose(self, arm: str | None = None) -> np.ndarray:
        e = self._eef(arm or self.arms[0])
        pose = np.eye(4)
        pose[:3, :3] = self.data.site_xmat[e.site].reshape(3, 3)
        pose[:3, 3] = self.data.site_xpos[e.site]
        return pose

    def grasp_offset(self, arm: str | None = None) -> np.ndarray:
        return np.asarray(self._eef(arm or self.arms[0]).spec.grasp_offset, float)

    def gripper(self, arm: str | None = None):
        """The current command: a float for a width-1 gripper (0 open .. 1 closed), else the (k,) joint targets."""
        e = self._eef(arm or self.arms[0])
        cmd = self._commands[e.name]
        return float(cmd[0]) if e.width == 1 else cmd.copy()

    def command_closure(self, arm: str, command) -> float:
        """How closed a command is, 0 open .. 1 closed (a hand: mean normalised position between open and closed)."""
        return self._eef(arm).command_closure(command)

    def _widths(self) -> list[tuple[str, int, int]]:
        """(arm, pose-or-joint width, command width) per end effector, in action order."""
        out = []
        for arm, e in self.eefs.items():
            out.append((arm, len(e.spec.arm_joints) if self.action_space == "joint" else 9, e.width))
        return out

    def _split(self, action: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
        action = np.asarray(action, dtype=float).ravel()
        total = sum(p + c for _, p, c in self._widths())
        if action.shape[0] != total:
            raise ValueError(f"action must have {total} entries, got {action.shape[0]}")
        out, k = [], 0
        for arm, p, c in self._widths():
            out.append((arm, action[k:k + p], action[k + p:k + p + c]))
            k += p + c
        return out

    def _split_joint_action(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        parts = self._split(action)
        return {a: q for a, q, _ in parts}, {a: c for a, _, c in parts}

    def target_to_action(self, targets: dict[str, np.ndarray], grippers: dict[str, Any]) -> np.ndarray:
        """Absolute eef targets (4x4 world per arm) + commands -> action. In ``"joint"`` action space the IK solves
        the targets from its current state without changing it."""
        joints = self.ik.solve(targets, commit=False) if self.action_space == "joint" else None
        parts = []
        for arm in self.arms:
            cmd = np.atleast_1d(np.asarray(grippers[arm], dtype=float))
            if joints is not None:
                parts += [joints[arm], cmd]
            else:
                pose = np.asarray(targets[arm], dtype=float)
                parts += [pose[:3, 3], rot6d_from_matrix(pose[:3, :3]), cmd]
        return np.concatenate(parts).astype(np.float32)

    def action_to_target(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Inverse of :meth:`target_to_action` (joint actions: forward kinematics of the joint targets). Width-1
        commands come back as floats."""
        targets, commands = {}, {}
        parts = self._split(action)
        if self.action_space == "joint":
            targets = self.ik.forward({a: q for a, q, _ in parts})
        for arm, p, c in parts:
            if self.action_space == "eef":
                pose = np.eye(4)
                pose[:3, :3] = matrix_from_rot6d(p[3:9])
                pose[:3, 3] = p[:3]
                targets[arm] = pose
            commands[arm] = float(c[0]) if len(c) == 1 else c.copy()
        return targets, commands

    def pose_action(self, pose: np.ndarray, gripper: float) -> np.ndarray:
        """Single-arm shortcut of :meth:`target_to_action`."""
        return self.target_to_action({self.arms[0]: pose}, {self.arms[0]: gripper})

    def waypoint_script(self, segments: list[Segment] | dict[str, list[Segment]]):
        """A scripted trajectory from the current tool pose(s) (see :mod:`softmimicgen.sim.controllers.waypoints`):
        one segment list for a single end effector, or ``{arm: segments}`` (arms without a list hold their pose)."""
        if not isinstance(segments, dict):
            return WaypointScript(self.eef_pose(), segments, self.pose_action)
        return MultiArmScript(self, segments)

    # --- objects ----------------------------------------------------------------------------------------------------
    def _object(self, name: str) -> SceneObject:
        if name not in self._objects:
            raise ValueError(f"unknown object {name!r}; objects are {self.objects}")
        return self._objects[name]

    def object_nodes(self, name: str) -> np.ndarray:
        return self._object(name).nodes(self.data)

    def object_pose(self, name: str) -> np.ndarray:
        return self._object(name).pose(self.data)

    def object_point_cloud(self, name: str, rng: np.random.Generator, num_points: int = 200) -> np.ndarray:
        """From the scene camera's depth + segmentation when cameras are on; else the base-class node resampling."""
        seg_id = self._object(name).segmentation()
        if self.rig is None or SCENE_CAMERA not in self.cameras or seg_id is None:
            return super().object_point_cloud(name, rng, num_points)
        seg = self.rig.segmentation(self.data, SCENE_CAMERA)
        mask = (seg[..., 1] == seg_id[0]) & (seg[..., 0] == seg_id[1])
        if mask.sum() < 10:
            return super().object_point_cloud(name, rng, num_points)
        pts = depth_to_points(self.model, self.data, SCENE_CAMERA, self.rig.depth(self.data, SCENE_CAMERA), mask)
        idx = rng.choice(len(pts), size=num_points, replace=len(pts) < num_points)
        return pts[idx]

    # --- state & rendering ------------------------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        size = mujoco.mj_stateSize(self.model, _STATE_SIG)
        phys = np.empty(size)
        mujoco.mj_getState(self.model, self.data, phys, _STATE_SIG)
        extra = [self.ik.get_state(), *[self._commands[a] for a in self.arms], [self._step_count]]
        extra += [e.attach.get_state() for e in self.eefs.values() if e.attach is not None]
        if self._sleep_enabled():
            d = self.data
            asleep = d.tree_asleep[self.model.dof_treeid] >= 0  # awake dofs: recomputed by the next step, saved as 0
            extra += [d.tree_asleep.astype(float), np.where(asleep, d.qacc, 0.0), np.where(asleep, d.qacc_smooth, 0.0)]
        extra += [obj.model_state() for obj in self.scene_objects]
        return np.concatenate([phys, *extra])

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=float)
        end = len(state)  # the objects' model states come last: restore them first (they edit the model)
        for obj in reversed(self.scene_objects):
            n = len(obj.model_state())
            obj.set_model_state(state[end - n:end])
            end -= n
        size = mujoco.mj_stateSize(self.model, _STATE_SIG)
        sleep = self._sleep_enabled()
        if sleep:  # wake every tree so the forward pass below computes all of them at the restored qpos
            self.data.tree_asleep[:] = -(1 + mujoco.mjMINAWAKE)
            _update_sleep(self.model, self.data)
        mujoco.mj_setState(self.model, self.data, state[:size], _STATE_SIG)
        k = size + self.ik.state_size
        self.ik.set_state(state[size:k])
        for arm, e in self.eefs.items():
            self._commands[arm] = state[k:k + e.width].copy()
            k += e.width
        self._step_count = int(state[k])
        k += 1
        for e in self.eefs.values():
            if e.attach is not None:
                e.attach.set_state(state[k:k + e.attach.state_size], self.data)
                k += e.attach.state_size
        mujoco.mj_forward(self.model, self.data)
        if sleep:
            self._restore_sleep(state[k:k + self.model.ntree + 2 * self.model.nv])
        self._mark_stage()

    # --- island sleeping ---------------------------------------------------------------------------------------------
    #: put resting kinematic trees to sleep (MuJoCo's ``mjENBL_SLEEP``; a task turns it on where it measured the
    #: gain and the same success). Saved states then also carry the sleep state (``tree_asleep``) and the
    #: accelerations sleeping dofs keep (``qacc``, ``qacc_smooth``; MuJoCo leaves them from the step the tree fell
    #: asleep and they seed the solver once it wakes), so ``set_state`` stays exact.
    sleep = False

    def _sleep_enabled(self) -> bool:
        return bool(self.model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP)

    def _restore_sleep(self, saved: np.ndarray) -> None:
        m, d = self.model, self.data
        d.tree_asleep[:] = saved[:m.ntree].astype(np.int32)
        _update_sleep(m, d)
        mujoco.mj_forward(m, d)  # the sleeping trees keep what the all-awake pass computed at the same qpos
        asleep = d.tree_asleep[m.dof_treeid] >= 0
        d.qacc[asleep] = saved[m.ntree:m.ntree + m.nv][asleep]
        d.qacc_smooth[asleep] = saved[m.ntree + m.nv:][asleep]

    def render(self, camera: str | None = None, width: int = 480, height: int = 360) -> np.ndarray:
        if self._render_rig is None:
            self._render_rig = CameraRig(self.model, (), height, width, geom_groups=(0, 1, 2))
        return self._render_rig.rgb(self.data, self.camera_name(camera or SCENE_CAMERA), height, width)

    def metadata(self) -> dict[str, Any]:
        meta = super().metadata()
        first = next(iter(self.eefs.values()))
        meta.update({
            "robot": ", ".join(f"{r.name} at {r.prefix.rstrip('/')}" for r in self.robots) + " (mujoco-menagerie)",
            "robots": [{"model": r.name, "prefix": r.prefix, "mount_pos": list(r.mount_pos),
                        "mount_quat": list(r.mount_quat), "end_effectors": [e.name for e in r.end_effectors]}
                       for r in self.robots],
            "end_effectors": {a: {"command_width": e.width, "command_names": list(e.spec.command.names),
                                  "arm_joints": list(e.spec.arm_joints), "grasp_offset": list(e.spec.grasp_offset)}
                              for a, e in self.eefs.items()},
            "action_space": self.action_space,
            "controller": "mink whole-body differential IK (daqp) -> joint position actuators, gravity compensation",
            "timestep": float(self.model.opt.timestep), "substeps": self.n_substeps,
            "integrator": self.integrator, "cameras": list(self.cameras), "image_size": list(self.image_size),
            "objects": {n: {"soft": bool(o.soft), "num_nodes": int(self.object_nodes(n).shape[0])}
                        for n, o in self._objects.items()},
            "attach_radius": first.attach.radius if first.attach is not None else None,
        })
        return meta

    def close(self) -> None:
        for rig in (self.rig, self._render_rig):
            if rig is not None:
                rig.close()
