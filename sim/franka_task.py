"""``FrankaTaskEnv``: a reusable single-Panda table-top task (scene composition, control, state, observations).

A concrete task subclasses it and provides:

* ``name``, ``task_spec``, ``max_episode_steps`` (class attributes);
* :meth:`build_objects` -> list of scene objects (:mod:`softmimicgen.sim.objects`; anything with ``name``, ``soft``,
  ``bind(model)``, ``nodes(data)``, ``vertex_body_names()`` and either ``mjcf() -> str`` (a worldbody fragment) or
  ``add_to_spec(spec)`` (edits the arena MjSpec, e.g. ``frame.attach_body``); optional ``pose(data)`` (rigid),
  ``flex_id`` / ``geom_id`` (segmentation point clouds);
* :meth:`reset_objects` (place objects from an rng for ``"source"`` / ``"target"``);
* :meth:`subtask_signals`, :meth:`is_success`, :meth:`make_demonstrator`;
* optionally ``integrator`` (``"discrete"`` for flex elasticity), ``default_grasp_mode``, ``settle_steps``,
  ``initial_gripper``, :attr:`home_qpos`, :meth:`environment_nodes`, :meth:`attach_candidates`,
  :meth:`customize_spec`.

Frames and units: world frame, metres, radians. The end-effector frame is the Panda ``tool`` site between the finger
pads (z = approach direction), so ``grasp_offset`` is zero. The action is ``[pos 3, rot6d 6, gripper 1]`` absolute.
Each ``step`` runs the IK once (3 QP iterations), sets joint position targets and the gripper, updates the
attach-on-close grasp, then ``n_substeps`` physics steps (``1/fps`` s) and ``mj_forward`` (so nodes are exact).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from .arena import build_arena_spec
from .base import TaskEnv, matrix_from_rot6d, rot6d_from_matrix
from .cameras import SCENE_CAMERA, CameraRig, add_scene_camera, depth_to_points
from .controllers.attach import AttachGrasp
from .controllers.ik import EefIKController
from .controllers.waypoints import WaypointScript
from .robots.panda import FINGER_TRAVEL, PANDA, make_panda_ik_model, prepare_panda_spec

ROBOT_PREFIX = "panda/"
_STATE_SIG = mujoco.mjtState.mjSTATE_INTEGRATION
STATE_NAMES = (
    [f"eef_pos_{a}" for a in "xyz"] + [f"eef_quat_{a}" for a in "wxyz"] + ["gripper_closure"]
    + [f"joint{i}_pos" for i in range(1, 8)]
)
ACTION_NAMES = [f"pos_{a}" for a in "xyz"] + [f"rot6d_{i}" for i in range(6)] + ["gripper"]


class FrankaTaskEnv(TaskEnv):
    """Base class of the single-Panda tasks.

    Args:
        cameras: camera names rendered into observations (``"scene"``, ``"wrist"``); ``()`` for state-only runs.
        image_size: (height, width) of camera observations, pixels.
        grasp_mode: ``"attach"`` (equality attach-on-close) or ``"pinch"`` (physical friction grasp); ``None`` uses the
            task's ``default_grasp_mode``.
        depth: also return ``observation.depth.<cam>`` (float32 metres, H x W).
        render_geom_groups: geom groups drawn into camera observations. Default (0, 1, 3): the Panda's collision
            meshes (~4x faster to render than its visual meshes, group 2, on a CPU renderer); ``render`` (for people)
            always draws the visual meshes.
        attach_radius: largest pads-to-vertex distance for attach-on-close, metres.
        antialias: 4x multisampling in camera observations (off: ~2.3x cheaper rendering on a CPU).
    """

    arms = ("arm",)
    fps = 20
    timestep = 0.002
    integrator = "implicitfast"
    default_grasp_mode = "attach"
    #: physics steps run after placing the objects in ``reset`` (let them settle), at the initial arm pose
    settle_steps = 100
    #: noise on the home arm joints at reset (radians, uniform +-)
    home_noise = 0.02
    #: gripper command at reset (0 open .. 1 closed); fingers start at the matching opening
    initial_gripper = 0.0

    def __init__(
        self,
        cameras: tuple[str, ...] = ("scene", "wrist"),
        image_size: tuple[int, int] = (84, 84),
        grasp_mode: str | None = None,
        depth: bool = False,
        render_geom_groups: tuple[int, ...] = (0, 1, 3),
        attach_radius: float = 0.02,
        antialias: bool = False,
    ) -> None:
        self.grasp_mode = grasp_mode or self.default_grasp_mode
        if self.grasp_mode not in ("attach", "pinch"):
            raise ValueError(f"grasp_mode must be 'attach' or 'pinch', got {self.grasp_mode!r}")
        self.cameras = tuple(cameras)
        self.image_size = tuple(image_size)
        self.depth = depth
        self.scene_objects = list(self.build_objects())
        self._objects = {o.name: o for o in self.scene_objects}
        self.objects = tuple(self._objects)

        bodies_xml = "".join(o.mjcf() for o in self.scene_objects if hasattr(o, "mjcf"))
        spec = build_arena_spec(bodies_xml=bodies_xml, integrator=self.integrator, timestep=self.timestep)
        for obj in self.scene_objects:
            if not hasattr(obj, "mjcf"):
                obj.add_to_spec(spec)  # objects built as MjSpec pieces attach themselves
        add_scene_camera(spec)
        robot = prepare_panda_spec(grasp_mode=self.grasp_mode)
        robot.option.integrator = spec.option.integrator
        robot.option.timestep = spec.option.timestep
        spec.attach(robot, frame="robot_base", prefix=ROBOT_PREFIX)
        self.attach: AttachGrasp | None = None
        if self.grasp_mode == "attach":
            names, kinds = self.attach_candidates()
            self.attach = AttachGrasp(names, kinds, radius=attach_radius)
            self.attach.add_to_spec(spec, ROBOT_PREFIX + PANDA.hand_body)
        self.customize_spec(spec)
        self.spec = spec
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        for obj in self.scene_objects:
            obj.bind(self.model)
        if self.attach is not None:
            self.attach.bind(self.model, ROBOT_PREFIX + PANDA.hand_body, ROBOT_PREFIX + PANDA.tool_site)
        self._bind_robot()
        self.n_substeps = int(round(1.0 / (self.fps * self.model.opt.timestep)))
        self.ik = EefIKController(make_panda_ik_model(), PANDA.tool_site, self.home_qpos)
        self.rig = CameraRig(self.model, tuple(self.camera_name(c) for c in self.cameras), *self.image_size,
                             geom_groups=render_geom_groups, samples=4 if antialias else 0) if self.cameras else None
        self._render_rig: CameraRig | None = None
        self._gripper_cmd = 0.0
        self._step_count = 0

    @property
    def home_qpos(self) -> np.ndarray:
        """Arm joint angles at reset (7, radians), also the IK posture target. Override to start elsewhere; the
        default puts the tool ~0.19 m above the table at x = 0.55 m, pointing down."""
        return np.array(PANDA.home, dtype=float)

    def camera_name(self, camera: str) -> str:
        """Model camera name of an observation camera (``"wrist"`` -> ``"panda/wrist"``)."""
        return ROBOT_PREFIX + PANDA.wrist_camera if camera == "wrist" else camera

    # --- hooks for subclasses ---------------------------------------------------------------------------------------
    def build_objects(self) -> list[Any]:
        raise NotImplementedError

    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        raise NotImplementedError

    def attach_candidates(self) -> tuple[list[str], list[str]]:
        """Bodies that attach-on-close can grab, and the equality kind for each (``connect`` soft, ``weld`` rigid)."""
        names, kinds = [], []
        for obj in self.scene_objects:
            for body in obj.vertex_body_names():
                names.append(body)
                kinds.append("connect" if obj.soft else "weld")
        return names, kinds

    def customize_spec(self, spec: mujoco.MjSpec) -> None:  # noqa: B027 - optional hook
        """Last edits of the scene spec before compiling."""

    def environment_nodes(self) -> np.ndarray:
        """Nodes flattened into ``observation.environment_state`` (K,3); default: every object's nodes."""
        return np.concatenate([self.object_nodes(n) for n in self.objects])

    # --- robot bookkeeping ------------------------------------------------------------------------------------------
    def _bind_robot(self) -> None:
        m = self.model
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, ROBOT_PREFIX + j) for j in PANDA.arm_joints]
        self._arm_qadr = np.array([m.jnt_qposadr[j] for j in jid])
        self._arm_dadr = np.array([m.jnt_dofadr[j] for j in jid])
        fid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, ROBOT_PREFIX + j) for j in PANDA.finger_joints]
        self._finger_qadr = np.array([m.jnt_qposadr[j] for j in fid])
        self._arm_act = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, ROBOT_PREFIX + a)
                                  for a in PANDA.arm_actuators])
        self._grip_act = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, ROBOT_PREFIX + PANDA.gripper_actuator)
        self._tool = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, ROBOT_PREFIX + PANDA.tool_site)
        robot_bodies = [b for b in range(m.nbody) if m.body(b).name.startswith(ROBOT_PREFIX)]
        self._robot_geoms = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] in robot_bodies])
        self._finger_bodies = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, ROBOT_PREFIX + b)
                                        for b in PANDA.finger_bodies])
        # robot base pose in the world (the IK model's world frame is the base frame)
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, ROBOT_PREFIX + "link0")
        self.base_pose = np.eye(4)
        self.base_pose[:3, :3], self.base_pose[:3, 3] = d.xmat[base].reshape(3, 3), d.xpos[base]
        self._base_inv = np.linalg.inv(self.base_pose)

    def arm_qpos(self) -> np.ndarray:
        return self.data.qpos[self._arm_qadr].copy()

    def gripper_closure(self) -> float:
        """Measured finger closure in [0, 1] (0 = fully open, 1 = fingers touching)."""
        opening = float(np.sum(self.data.qpos[self._finger_qadr]))
        return float(np.clip(1.0 - opening / (2 * FINGER_TRAVEL), 0.0, 1.0))

    def finger_contacts(self, geom_id: int) -> tuple[bool, bool]:
        """Whether the left / right finger touches geom ``geom_id``."""
        left = right = False
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                if b == geom_id:
                    body = self.model.geom_bodyid[a]
                    left |= body == self._finger_bodies[0]
                    right |= body == self._finger_bodies[1]
        return left, right

    def finger_flex_contacts(self, flex_id: int) -> tuple[bool, bool]:
        """Whether the left / right finger touches flex ``flex_id``."""
        left = right = False
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            for k in (0, 1):
                if c.flex[k] == flex_id and c.geom[1 - k] >= 0:
                    body = self.model.geom_bodyid[c.geom[1 - k]]
                    left |= body == self._finger_bodies[0]
                    right |= body == self._finger_bodies[1]
        return left, right

    def is_grasping(self, arm: str = "arm") -> bool | None:
        """Attach mode: a vertex/body is bound to the hand. Pinch mode: both fingers touch something else."""
        self._check_arm(arm)
        if self.attach is not None:
            return self.attached_body() is not None
        return None

    def attached_body(self) -> str | None:
        return self.attach.attached_body() if self.attach is not None else None

    # --- episode ----------------------------------------------------------------------------------------------------
    def reset(self, seed: int, distribution: str = "source") -> dict[str, np.ndarray]:
        if distribution not in ("source", "target"):
            raise ValueError(f"distribution must be 'source' or 'target', got {distribution!r}")
        rng = np.random.default_rng(seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        q = self.home_qpos + rng.uniform(-self.home_noise, self.home_noise, size=7)
        g = float(self.initial_gripper)
        d.qpos[self._arm_qadr] = q
        d.qpos[self._finger_qadr] = FINGER_TRAVEL * (1.0 - g)
        d.ctrl[self._arm_act] = q
        d.ctrl[self._grip_act] = PANDA.gripper_ctrl_open * (1.0 - g)
        self.ik.reset(q)
        self._gripper_cmd = g
        if self.attach is not None:
            self.attach.reset(d)
        self.reset_objects(rng, distribution)
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=self.settle_steps)
        d.time = 0.0
        mujoco.mj_forward(m, d)
        self._step_count = 0
        self._after_reset()
        return self.observation()

    def _after_reset(self) -> None:  # noqa: B027 - optional hook
        """Called at the end of ``reset`` (e.g. to record initial object state)."""

    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        targets, grippers = self.action_to_target(action)
        m, d = self.model, self.data
        d.ctrl[self._arm_act] = self.ik.solve(self._base_inv @ targets["arm"])
        g = float(np.clip(grippers["arm"], 0.0, 1.0))
        self._gripper_cmd = g
        d.ctrl[self._grip_act] = PANDA.gripper_ctrl_open * (1.0 - g)
        if self.attach is not None:
            self.attach.update(d, g)
        mujoco.mj_step(m, d, nstep=self.n_substeps)
        mujoco.mj_forward(m, d)
        self._step_count += 1
        return self.observation()

    @property
    def step_count(self) -> int:
        return self._step_count

    # --- observations -----------------------------------------------------------------------------------------------
    def observation(self) -> dict[str, np.ndarray]:
        d = self.data
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[self._tool])
        state = np.concatenate([d.site_xpos[self._tool], quat, [self.gripper_closure()], self.arm_qpos()])
        obs = {
            "observation.state": state.astype(np.float32),
            "observation.environment_state": self.environment_nodes().ravel().astype(np.float32),
        }
        if self.rig is not None:
            for cam in self.cameras:
                obs[f"observation.images.{cam}"] = self.rig.rgb(d, self.camera_name(cam))
                if self.depth:
                    obs[f"observation.depth.{cam}"] = self.rig.depth(d, self.camera_name(cam))
        return obs

    @property
    def features(self) -> dict[str, dict[str, Any]]:
        env_n = self.environment_nodes().shape[0]
        feats: dict[str, dict[str, Any]] = {
            "observation.state": {"dtype": "float32", "shape": (15,), "names": list(STATE_NAMES)},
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
        feats["action"] = {"dtype": "float32", "shape": (10 * len(self.arms),),
                           "names": [f"{arm}_{n}" for arm in self.arms for n in ACTION_NAMES]}
        return feats

    # --- robot interface --------------------------------------------------------------------------------------------
    def _check_arm(self, arm: str) -> None:
        if arm not in self.arms:
            raise ValueError(f"unknown arm {arm!r}; arms are {self.arms}")

    def eef_pose(self, arm: str = "arm") -> np.ndarray:
        self._check_arm(arm)
        pose = np.eye(4)
        pose[:3, :3] = self.data.site_xmat[self._tool].reshape(3, 3)
        pose[:3, 3] = self.data.site_xpos[self._tool]
        return pose

    def grasp_offset(self, arm: str = "arm") -> np.ndarray:
        self._check_arm(arm)
        return np.zeros(3)

    def gripper(self, arm: str = "arm") -> float:
        self._check_arm(arm)
        return self._gripper_cmd

    def target_to_action(self, targets: dict[str, np.ndarray], grippers: dict[str, float]) -> np.ndarray:
        parts = []
        for arm in self.arms:
            pose = np.asarray(targets[arm], dtype=float)
            parts += [pose[:3, 3], rot6d_from_matrix(pose[:3, :3]), [float(grippers[arm])]]
        return np.concatenate(parts).astype(np.float32)

    def action_to_target(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        action = np.asarray(action, dtype=float).ravel()
        if action.shape[0] != 10 * len(self.arms):
            raise ValueError(f"action must have {10 * len(self.arms)} entries, got {action.shape[0]}")
        targets, grippers = {}, {}
        for k, arm in enumerate(self.arms):
            a = action[10 * k:10 * (k + 1)]
            pose = np.eye(4)
            pose[:3, :3] = matrix_from_rot6d(a[3:9])
            pose[:3, 3] = a[:3]
            targets[arm], grippers[arm] = pose, float(a[9])
        return targets, grippers

    def pose_action(self, pose: np.ndarray, gripper: float) -> np.ndarray:
        """Single-arm shortcut of :meth:`target_to_action`."""
        return self.target_to_action({self.arms[0]: pose}, {self.arms[0]: gripper})

    def waypoint_script(self, segments) -> WaypointScript:
        """A scripted trajectory from the current tool pose (see :mod:`softmimicgen.sim.controllers.waypoints`)."""
        return WaypointScript(self.eef_pose(), segments, self.pose_action)

    # --- objects ----------------------------------------------------------------------------------------------------
    def _object(self, name: str):
        if name not in self._objects:
            raise ValueError(f"unknown object {name!r}; objects are {self.objects}")
        return self._objects[name]

    def object_nodes(self, name: str) -> np.ndarray:
        return self._object(name).nodes(self.data)

    def object_pose(self, name: str) -> np.ndarray:
        obj = self._object(name)
        if hasattr(obj, "pose"):
            return obj.pose(self.data)
        return fit_frame(obj.nodes(self.data))

    def object_point_cloud(self, name: str, rng: np.random.Generator, num_points: int = 200) -> np.ndarray:
        """From the scene camera's depth + segmentation when cameras are on; else the base-class node resampling."""
        if self.rig is None or SCENE_CAMERA not in self.cameras:
            return super().object_point_cloud(name, rng, num_points)
        obj = self._object(name)
        seg = self.rig.segmentation(self.data, SCENE_CAMERA)
        if hasattr(obj, "flex_id"):
            mask = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_FLEX)) & (seg[..., 0] == obj.flex_id)
        else:
            mask = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (seg[..., 0] == obj.geom_id)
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
        extra = [self.ik.get_state(), [self._gripper_cmd, self._step_count]]
        if self.attach is not None:
            extra.append(self.attach.get_state())
        return np.concatenate([phys, *extra])

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=float)
        size = mujoco.mj_stateSize(self.model, _STATE_SIG)
        mujoco.mj_setState(self.model, self.data, state[:size], _STATE_SIG)
        k = size + self.ik.state_size
        self.ik.set_state(state[size:k])
        self._gripper_cmd, self._step_count = float(state[k]), int(state[k + 1])
        if self.attach is not None:
            self.attach.set_state(state[k + 2:k + 2 + self.attach.state_size], self.data)
        mujoco.mj_forward(self.model, self.data)

    def render(self, camera: str | None = None, width: int = 480, height: int = 360) -> np.ndarray:
        if self._render_rig is None:
            self._render_rig = CameraRig(self.model, (), height, width, geom_groups=(0, 1, 2))
        return self._render_rig.rgb(self.data, self.camera_name(camera or SCENE_CAMERA), height, width)

    def metadata(self) -> dict[str, Any]:
        meta = super().metadata()
        meta.update({
            "robot": "franka_emika_panda (mujoco-menagerie)",
            "controller": "mink differential IK (daqp) -> joint position actuators, gravity compensation",
            "timestep": float(self.model.opt.timestep), "substeps": self.n_substeps,
            "integrator": self.integrator, "cameras": list(self.cameras), "image_size": list(self.image_size),
            "objects": {n: {"soft": bool(o.soft), "num_nodes": int(self.object_nodes(n).shape[0])}
                        for n, o in self._objects.items()},
            "attach_radius": self.attach.radius if self.attach is not None else None,
        })
        return meta

    def close(self) -> None:
        for rig in (self.rig, self._render_rig):
            if rig is not None:
                rig.close()


def fit_frame(nodes: np.ndarray) -> np.ndarray:
    """A frame fitted to points (4x4, world): origin = centroid, x = horizontal principal axis oriented from the
    first to the last node, z = world up."""
    nodes = np.asarray(nodes, float)
    center = nodes.mean(axis=0)
    xy = nodes[:, :2] - center[:2]
    if len(nodes) > 1 and np.linalg.norm(xy) > 1e-9:
        _, _, vt = np.linalg.svd(xy, full_matrices=False)
        axis = vt[0]
        if axis @ (nodes[-1, :2] - nodes[0, :2]) < 0:
            axis = -axis
    else:
        axis = np.array([1.0, 0.0])
    x = np.array([axis[0], axis[1], 0.0])
    z = np.array([0.0, 0.0, 1.0])
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    pose[:3, 3] = center
    return pose
