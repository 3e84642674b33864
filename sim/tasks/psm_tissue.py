"""``psm_tissue``: a dVRK PSM grasps a soft tissue flap near the middle of its free edge and retracts it upward.

Scene: a 40 x 20 mm tissue flap (:class:`~softmimicgen.sim.objects.tissue.Tissue`, 9 x 5 vertices, 2 g) lying on the
table, pinned along both short ends; the PSM (:func:`~softmimicgen.sim.robots.psm.psm_robot`) with its remote centre
of motion 12 cm above the flap's nominal centre (0.45, 0) m, instrument hanging straight down at home. The forceps
grasp the middle vertex of the free long edge (attach-on-close within 6 mm: the equality grasp of
:mod:`softmimicgen.sim.controllers.attach`; pinching a 2 mm membrane with 10 mm jaws is not reliable in MuJoCo),
lift it 16 mm and hold.

Millimetre-scale settings: timestep 2 ms (25 substeps per 20 Hz control step), ``integrator="discrete"`` (needed by the
flex bending term; it integrates the joint damping and armature implicitly), Newton solver, pyramidal cones; flex
contact ``solref`` 4 ms, ``solimp`` (0.95, 0.99, 0.1 mm), radius 1 mm (2 mm thick tissue); robot geoms ``solref``
4 ms. At the demo's speeds (< 3 cm/s) a vertex moves < 0.06 mm per physics step, far below the 1 mm radius, so nothing
tunnels (deepest tissue-table penetration over the demo: 0.12 mm); the held flap's vertices move < 1 um per
control step over the final hold. IK (``ik_settings``): joint steps clipped to 0.05 rad /
0.05 m per control step, posture weight 1e-4 so the posture task does not bias millimetre targets.

Distributions:

* ``"source"`` (D): flap centre (0.45, 0) +-2 mm, yaw +-3 deg, nominal size, no slack.
* ``"target"`` (D'): centre +-1.5 cm, yaw +-25 deg, length and width scales 0.8-1.2 (independently), slack (rest
  length / pin distance - 1) 0-0.05: the flap starts arched between its pins and sags back during the settle.

Success (held at the final step):

* the grasp region - the free-edge middle vertex - at least ``lift_threshold`` (default 8 mm) above its rest height
  (the 1 mm collision radius), and still held: the attached vertex is within 1.5 grid spacings of it (``not_lifted``,
  ``not_held``);
* the tissue attached at both ends and intact: every edge stretched < 60% (a 16 mm retraction of the nominal flap
  gives ~15-25%), every vertex finite and within 6 cm of the flap centre (``torn_or_exploded``).
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..controllers.waypoints import Segment, down_pose
from ..objects.tissue import Tissue, TissueConfig
from ..registry import register_task
from ..robots.base import RobotDescription
from ..robots.psm import psm_robot
from ..spec import SubtaskSpec, TaskSpec
from ..task import ComposedTaskEnv

TISSUE_CENTER = np.array([0.45, 0.0])
#: remote centre of motion (world, metres): 12 cm above the nominal work site
RCM = (0.45, 0.0, 0.12)
#: close-up camera (world, metres) for pictures and the ``scene`` observation at millimetre scale
CLOSEUP_EYE = (0.50, -0.065, 0.05)
CLOSEUP_TARGET = (0.45, 0.0, 0.004)
PSM_IK_SETTINGS = {"max_joint_step": 0.05, "posture_cost": 1e-4}


def set_closeup_camera(spec: mujoco.MjSpec, eye=CLOSEUP_EYE, target=CLOSEUP_TARGET, fovy: float = 40.0) -> None:
    """Move the scene camera close to the work site (metres, degrees) - the default one frames a 50 cm table."""
    from ..cameras import SCENE_CAMERA, look_at_quat

    cam = spec.camera(SCENE_CAMERA)
    cam.pos = list(eye)
    cam.quat = list(look_at_quat(np.array(eye), np.array(target)))
    cam.fovy = fovy


def stiffen_attach(spec: mujoco.MjSpec, solref: tuple[float, float] = (0.004, 1.0)) -> None:
    """Stiffer attach-on-close equalities for millimetre work (the layer's 10 ms time constant lets a held vertex
    trail the jaws by ~3 mm under the tissue's pull; 4 ms: ~0.5 mm)."""
    for eq in spec.equalities:
        if eq.name.startswith("attach"):
            eq.solref = list(solref)


def grasp_yaw(direction_yaw: float, preferred: float = np.pi / 2) -> float:
    """Tool yaw (radians, for :func:`down_pose`) whose jaws close across a line of heading ``direction_yaw``: the
    jaws open along the tool y axis, at heading ``yaw - pi/2``, so ``yaw = direction_yaw`` modulo pi, picked nearest
    ``preferred`` (the PSM's home yaw) to keep the tool roll small."""
    k = np.round((preferred - direction_yaw) / np.pi)
    return float(direction_yaw + k * np.pi)


@register_task("psm_tissue")
class PsmTissueTask(ComposedTaskEnv):
    """Tissue retraction with one PSM. Objects: ``"tissue"`` (45 nodes, flat grid index ``ix * 5 + iy``)."""

    name = "psm_tissue"
    integrator = "discrete"
    default_grasp_mode = "attach"
    max_episode_steps = 140
    settle_steps = 150
    home_noise = 0.003
    ik_settings = PSM_IK_SETTINGS
    task_spec = TaskSpec(arms={"arm": (
        SubtaskSpec(name="grasp_edge", object_ref="tissue", term_signal="grasped", term_offset_range=(2, 4),
                    num_interpolation_steps=8, action_noise=0.0003, soft=True),
        SubtaskSpec(name="retract_and_hold", object_ref="tissue", term_signal=None, num_interpolation_steps=4,
                    action_noise=0.0003, soft=True),
    )})

    def __init__(self, lift_threshold: float = 0.008, tissue: TissueConfig | None = None,
                 target_translation: float = 0.015, target_yaw_deg: float = 25.0,
                 target_scale_range: tuple[float, float] = (0.8, 1.2), target_slack: tuple[float, float] = (0.0, 0.05),
                 **kwargs) -> None:
        """Args: ``lift_threshold`` (metres above rest), ``tissue`` parameters, D' ranges (metres, degrees, scales,
        slack); other kwargs go to :class:`ComposedTaskEnv` (``attach_radius`` defaults to 6 mm here)."""
        self.lift_threshold = float(lift_threshold)
        self.target_translation = float(target_translation)
        self.target_yaw = np.deg2rad(target_yaw_deg)
        self.target_scale_range = tuple(float(v) for v in target_scale_range)
        self.target_slack = tuple(float(v) for v in target_slack)
        self._tissue_config = tissue or TissueConfig()
        kwargs.setdefault("attach_radius", 0.006)
        super().__init__(**kwargs)
        self.tissue: Tissue = self._objects["tissue"]

    def build_robots(self) -> list[RobotDescription]:
        return [psm_robot(mount_pos=RCM)]

    def build_objects(self) -> list:
        return [Tissue("tissue", self._tissue_config)]

    def customize_spec(self, spec: mujoco.MjSpec) -> None:
        set_closeup_camera(spec)
        stiffen_attach(spec)

    # --- scene distribution -----------------------------------------------------------------------------------------
    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        t = self._objects["tissue"]
        if distribution == "source":
            xy = TISSUE_CENTER + rng.uniform(-0.002, 0.002, 2)
            yaw = rng.uniform(-np.deg2rad(3), np.deg2rad(3))
            sx = sy = 1.0
            slack = 0.0
        else:
            xy = TISSUE_CENTER + rng.uniform(-self.target_translation, self.target_translation, 2)
            yaw = rng.uniform(-self.target_yaw, self.target_yaw)
            sx, sy = rng.uniform(*self.target_scale_range, size=2)
            slack = rng.uniform(*self.target_slack)
        t.set_layout(xy[0], xy[1], yaw, sx, sy, slack)
        t.set_vertices(self.data, t.layout_vertices())

    # --- state: the layout lives in the model, so it travels with the state --------------------------------------

    # --- task -------------------------------------------------------------------------------------------------------
    def _attached_index(self) -> int | None:
        body = self.attached_body()
        if body is None or not body.startswith("tissue_"):
            return None
        return int(body.rsplit("_", 1)[1])

    def _grasped(self) -> bool:
        if self.eefs["arm"].attach is not None:
            return self._attached_index() is not None
        return all(self.finger_flex_contacts(self.tissue.flex_id)) and self.gripper() > 0.5

    def _held_near_edge(self) -> bool:
        if self.eefs["arm"].attach is None:
            return self._grasped()
        k = self._attached_index()
        if k is None:
            return False
        c, g = self.tissue.config, self.tissue.edge_grasp_index
        spacing = max(c.length / (c.nx - 1), c.width / (c.ny - 1)) * max(self.tissue.layout[3:5])
        rest = self.tissue.layout_vertices()
        return bool(np.linalg.norm(rest[k] - rest[g]) <= 1.5 * spacing)

    def lift_height(self) -> float:
        """Height of the grasp region (free-edge middle vertex) above its rest height, metres."""
        g = self.tissue.edge_grasp_index
        return float(self.tissue.nodes(self.data)[g, 2] - self.tissue.config.radius)

    def subtask_signals(self) -> dict[str, bool]:
        return {"grasped": self._grasped(), "retracted": self.lift_height() >= self.lift_threshold}

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def failure_reason(self) -> str | None:
        nodes = self.tissue.nodes(self.data)
        center = self.tissue.root_pose()[:3, 3]
        if (not np.all(np.isfinite(nodes)) or np.linalg.norm(nodes - center, axis=1).max() > 0.06
                or self.tissue.edge_strain(self.data).max() > 0.6):
            return "torn_or_exploded"
        if self.lift_height() < self.lift_threshold:
            return "not_lifted"
        if not self._held_near_edge():
            return "not_held"
        return None

    def metadata(self) -> dict:
        meta = super().metadata()
        c = self.tissue.config
        meta.update({"lift_threshold": self.lift_threshold, "target_translation": self.target_translation,
                     "target_yaw_deg": float(np.rad2deg(self.target_yaw)),
                     "target_scale_range": list(self.target_scale_range), "target_slack": list(self.target_slack),
                     "tissue": {"nx": c.nx, "ny": c.ny, "length": c.length, "width": c.width, "mass": c.mass,
                                "radius": c.radius}})
        return meta

    # --- scripted demonstrator --------------------------------------------------------------------------------------
    def make_demonstrator(self, seed: int = 0):
        """Above the free-edge middle vertex, down to it (tool site 0.5 mm above), close, lift 16 mm, hold."""
        rng = np.random.default_rng(seed)
        p = self.tissue.nodes(self.data)[self.tissue.edge_grasp_index]
        tissue_yaw = self.tissue.layout[2]
        yaw = grasp_yaw(tissue_yaw) + rng.uniform(-0.05, 0.05)
        pose = lambda xyz: down_pose(np.asarray(xyz, float), yaw)  # noqa: E731
        above, grasp, lift = p + [0, 0, 0.012], p + [0, 0, 0.0005], p + [0, 0, 0.0165]
        segs = [Segment(pose(above), 0.0, 22), Segment(pose(grasp), 0.0, 14), Segment(pose(grasp), 1.0, 6),
                Segment(pose(lift), 1.0, 26), Segment(pose(lift), 1.0, 20)]
        return self.waypoint_script(segs)
