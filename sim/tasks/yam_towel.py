"""``yam_towel``: two i2rt YAM arms fold a towel in half, away from themselves (the paper's bimanual YAM towel task).

Scene (world frame, metres, table top at z = 0): two YAMs side by side at the near edge of the table, mounted at
``(0, +-MOUNT_Y, 0)`` facing +x (end effectors ``"left"`` at +y, ``"right"`` at -y). A towel of the measured cloth
material (:data:`~softmimicgen.sim.objects.cloth.REALISTIC_TOWEL`: 15 x 15 vertices, 0.28 m, 50 g, Young 85242 Pa,
Poisson 0.403, thickness 0.5 mm, bending, contact solref 3 ms, radius 4 mm) lies flat between and in front of them,
centred at ``TOWEL_CENTER``. Its grid ``ix`` axis points away from the robots: the near edge is ``ix = 0``, the far
edge ``ix = 14``; the left arm's corner is ``(0, 14)``, the right arm's ``(0, 0)`` (flat index ``ix * 15 + iy``).

Why this layout: pointing straight down, the YAM's grasp site reaches 0.04-0.50 m from its base at table height
(0.07-0.46 m at 10 cm; ``joint4`` hits its limit beyond). With the arms 0.68 m apart and the 0.28 m towel's near edge
level with their bases, every D' corner path (near corner to far corner, 0.24-0.32 m) stays within 0.09-0.48 m of
its arm's base.

Both arms grasp their near corner (attach-on-close by default), carry it on an arc over the towel to just beyond the
far corner on the same side, lay it down, release, and retract upwards. The towel creases along the grid line
``ix = 7``.

Distributions:

* ``"source"`` (D): flat towel, centre ``TOWEL_CENTER`` +- 1 cm, yaw +- 3 deg, scale 1.
* ``"target"`` (D'): centre +- 5 cm in x and y, yaw +- 20 deg, towel scale 0.85-1.15 (side 0.238-0.322 m; the rest
  edge lengths in ``mjModel.flexedge_length0`` are rescaled at reset and the scale is part of ``get_state``).

Success (checked at the final step, after the demonstrator's hold):

* mean distance between mirrored vertex pairs ``(ix, iy)`` / ``(14 - ix, iy)`` (``ix < 7``) below
  ``fold_threshold`` (default 0.02 m; a clean fold gives 0-2 mm (towel self-collision is off, see below), an
  unfolded towel ~0.15 m, a fold that creased one grid line off 2-3.5 cm);
* the towel lying low (every vertex below 3 cm) and at rest (every vertex slower than 5 cm/s);
* both grippers open (command <= 0.3 and measured closure < 0.5) and released (no attachment), no finger touching the
  towel (pinch mode: a towel still hanging on a finger fails);
* both arms retracted: each grasp site at least ``RETRACT_HEIGHT`` (0.10 m) above the table and 5 cm above the
  highest towel vertex.

Physics choices (measured on the scripted fold, one core): integrator ``discrete`` (needed by the bending
elasticity); timestep 2.5 ms (20 substeps at 20 Hz; MuJoCo raises the towel's 3 ms contact time constant to two
timesteps, 5 ms; 2 ms ran 0.85x as fast); the CG solver at tolerance 1e-5 (MuJoCo's default Newton at 1e-8 ran the
fold at about half the speed: it factorises the 700-dof towel's constraint Hessian every step; the mirror distance and
edge strains came out the same); towel self-collision off (on, the folded layers' contacts made the fold ~6x slower,
far below real time; the folded layers then rest in one plane, so a clean fold reads ~1 mm).
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..cameras import aim_camera
from ..controllers.waypoints import Segment, down_pose
from ..objects.base import SceneObject
from ..objects.cloth import REALISTIC_TOWEL, Towel, TowelConfig, grid_index, grid_lines_subset
from ..registry import register_task
from ..robots.base import RobotDescription
from ..robots.yam import yam_pair
from ..spec import Coordination, SubtaskSpec, TaskSpec
from ..task import ComposedTaskEnv

ARMS = ("left", "right")
#: lateral mount offset of the arms (left at +y, right at -y), metres
MOUNT_Y = 0.34
#: nominal towel centre (x, y), world, metres
TOWEL_CENTER = np.array([0.16, 0.0])
#: base yaw ``joint1`` of each arm at home (radians): the grasp site above the near corner region, outside the towel
HOME_YAW = {"left": -0.6, "right": 0.6}
#: the grasp sites must end at least this high above the table (metres)
RETRACT_HEIGHT = 0.10
#: scene camera (world, metres): behind the far edge of the table, looking back at the towel and both arms
SCENE_EYE = (0.85, 0.0, 0.95)
SCENE_TARGET = (0.1, 0.0, 0.1)


def _subtasks(arm: str) -> tuple[SubtaskSpec, ...]:
    return (
        SubtaskSpec(name="grasp_corner", object_ref="towel", term_signal=f"{arm}_grasped", term_offset_range=(2, 4),
                    num_interpolation_steps=10, action_noise=0.002, soft=True),
        SubtaskSpec(name="fold_and_release", object_ref="towel", term_signal=None, num_interpolation_steps=6,
                    action_noise=0.002, soft=True),
    )


@register_task("yam_towel")
class YamTowelTask(ComposedTaskEnv):
    """Bimanual towel fold with two YAMs. Objects: ``"towel"`` (225 nodes, flat grid index ``ix * 15 + iy``).

    Cameras: ``"scene"``, ``"left_wrist"``, ``"right_wrist"``; ``"wrist"`` in ``cameras`` stands for both wrist
    cameras (so callers written for one arm, ``cameras=("scene", "wrist")``, record all three)."""

    name = "yam_towel"
    integrator = "discrete"
    timestep = 0.0025
    max_episode_steps = 240
    settle_steps = 40
    #: both arms' fold segments come from one source episode and move through one warp, started together
    task_spec = TaskSpec(arms={arm: _subtasks(arm) for arm in ARMS},
                         constraints=(Coordination(("left", 1), ("right", 1), scheme="transform"),))

    def __init__(self, fold_threshold: float = 0.02, towel: TowelConfig | None = None,
                 target_scale_range: tuple[float, float] = (0.85, 1.15), **kwargs) -> None:
        self.fold_threshold = float(fold_threshold)
        self.target_scale_range = (float(target_scale_range[0]), float(target_scale_range[1]))
        self._towel_config = towel or REALISTIC_TOWEL
        super().__init__(**kwargs)  # "wrist" in cameras means both wrist cameras (ComposedTaskEnv.wrist_alias)
        self.towel: Towel = self._objects["towel"]
        n = self.towel.count
        half = n // 2
        #: (moving vertex, its mirror) across the crease ix = (n-1)/2: (ix, iy) <-> (n-1-ix, iy), ix < (n-1)/2
        self.mirror_pairs = np.array([(grid_index(ix, iy, n), grid_index(n - 1 - ix, iy, n))
                                      for ix in range(half) for iy in range(n)], dtype=np.int64)
        #: per arm: (grasped near corner, the far corner it is laid onto), flat indices
        self.corners = {"left": (grid_index(0, n - 1, n), grid_index(n - 1, n - 1, n)),
                        "right": (grid_index(0, 0, n), grid_index(n - 1, 0, n))}
        #: nodes flattened into observation.environment_state: every other grid line, borders included (64 nodes)
        self.env_node_indices = grid_lines_subset(n, stride=2)

    # --- parts ------------------------------------------------------------------------------------------------------
    def build_robots(self) -> list[RobotDescription]:
        return yam_pair(MOUNT_Y, HOME_YAW)

    def build_objects(self) -> list[SceneObject]:
        return [Towel("towel", self._towel_config)]

    def customize_spec(self, spec: mujoco.MjSpec) -> None:
        spec.option.solver = mujoco.mjtSolver.mjSOL_CG
        spec.option.tolerance = 1e-5
        aim_camera(spec, SCENE_EYE, SCENE_TARGET, fovy=50.0)

    # --- scene distribution -----------------------------------------------------------------------------------------
    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        towel = self._objects["towel"]
        if distribution == "source":
            center = TOWEL_CENTER + rng.uniform(-0.01, 0.01, size=2)
            yaw = rng.uniform(-np.deg2rad(3), np.deg2rad(3))
            scale = 1.0
        else:
            center = TOWEL_CENTER + rng.uniform(-0.05, 0.05, size=2)
            yaw = rng.uniform(-np.deg2rad(20), np.deg2rad(20))
            scale = rng.uniform(*self.target_scale_range)
        towel.set_scale(scale)
        towel.set_vertices(self.data, towel.flat(center, yaw, scale))


    # --- task -------------------------------------------------------------------------------------------------------
    def environment_nodes(self) -> np.ndarray:
        return self.towel.nodes(self.data)[self.env_node_indices]

    def object_pose(self, name: str) -> np.ndarray:
        """The towel's frame is its grid frame (:meth:`Towel.grid_pose`: centroid, x along the fold direction): the
        default principal-axis frame is degenerate for a square towel (either axis, even flipping between frames),
        which would hand MimicGen's rigid transform (``mimicgen`` mode) a random rotation."""
        if name == "towel":
            return self.towel.grid_pose(self.data)
        return super().object_pose(name)

    def mirror_distance(self) -> float:
        """Mean distance between mirrored vertex pairs across the crease line ``ix = 7``, metres."""
        nodes = self.towel.nodes(self.data)
        return float(np.linalg.norm(nodes[self.mirror_pairs[:, 0]] - nodes[self.mirror_pairs[:, 1]], axis=1).mean())

    def _grasped(self, arm: str) -> bool:
        e = self._eef(arm)
        if e.attach is not None:
            body = e.attach.attached_body()
            return body is not None and body.startswith("towel_")
        return all(self.finger_flex_contacts(self.towel.flex_id, arm)) and self.gripper(arm) > 0.5

    def _vertex_speed(self) -> float:
        vel = np.zeros(6)
        speeds = []
        for b in self.towel.body_ids:
            mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, int(b), vel, 0)
            speeds.append(np.linalg.norm(vel[3:]))
        return float(max(speeds))

    def subtask_signals(self) -> dict[str, bool]:
        signals = {f"{arm}_grasped": self._grasped(arm) for arm in ARMS}
        signals["folded"] = self.mirror_distance() < self.fold_threshold
        return signals

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def failure_reason(self) -> str | None:
        nodes = self.towel.nodes(self.data)
        top = float(nodes[:, 2].max())
        if self.mirror_distance() >= self.fold_threshold:
            return "not_folded"
        if top > 0.03:
            return "towel_not_flat"
        for arm in ARMS:
            if self._grasped(arm) or self.attached_body(arm) is not None:
                return f"{arm}_still_grasped"
            if self.gripper(arm) > 0.3 or self.gripper_closure(arm) > 0.5:
                return f"{arm}_gripper_closed"
            if any(self.finger_flex_contacts(self.towel.flex_id, arm)):
                return f"{arm}_towel_on_finger"
            z = float(self.eef_pose(arm)[2, 3])
            if z < RETRACT_HEIGHT or z < top + 0.05:
                return f"{arm}_not_retracted"
        if self._vertex_speed() > 0.05:
            return "towel_moving"
        return None

    def metadata(self) -> dict:
        meta = super().metadata()
        c = self.towel.config
        meta.update({"fold_threshold_m": self.fold_threshold, "fold": "near edge (ix=0) onto far edge (ix=14)",
                     "target_scale_range": list(self.target_scale_range),
                     "towel": {"count": c.count, "size": c.size, "mass": c.mass, "radius": c.radius,
                               "selfcollide": c.selfcollide, "bending": c.bending, "young": c.young,
                               "poisson": c.poisson, "thickness": c.thickness,
                               "contact_solref": list(c.contact_solref)},
                     "solver": "CG", "env_node_indices": self.env_node_indices.tolist()})
        return meta

    # --- scripted demonstrator --------------------------------------------------------------------------------------
    #: apex of the carry arc above the grasp height, as a fraction of the carry distance
    arc_height_ratio = 0.35
    #: drop point beyond the far corner along the fold direction, metres
    overshoot = 0.02
    #: grasp-site height above the corner vertex at the grasp, metres (the finger plates reach 12 mm past the site)
    grasp_height = 0.01

    def make_demonstrator(self, seed: int = 0):
        """Both arms at once: above the near corner, down, close (attach), carry on an arc (apex ``arc_height_ratio``
        x the carry distance) to ``overshoot`` beyond the far corner on the same side, lower, open, retract 5 cm back
        and up to 0.15 m, hold. Open loop from the current scene.

        The gripper points straight down; its yaw at every waypoint is the arm's natural one there (tool x axis
        pointing back at the arm's base, ``joint6`` near 0): a yaw fixed to the towel would need more than the
        wrist's +-120 deg roll for towels turned 20 deg and shifted towards one arm."""
        rng = np.random.default_rng(seed)
        nodes = self.towel.nodes(self.data)
        segments = {}
        for robot in self.robots:
            arm = robot.end_effectors[0].name
            base = np.asarray(robot.mount_pos[:2], float)
            jitter = rng.uniform(-0.05, 0.05)
            near, far = self.corners[arm]
            a, b = nodes[near], nodes[far]
            u = (b[:2] - a[:2]) / np.linalg.norm(b[:2] - a[:2])
            z0 = a[2] + self.grasp_height
            dest = b[:2] + self.overshoot * u
            dist = float(np.linalg.norm(dest - a[:2]))

            def point(xy, z, base=base, jitter=jitter):
                away = np.asarray(xy, float) - base
                return down_pose(np.array([xy[0], xy[1], z]), float(np.arctan2(away[1], away[0])) + np.pi + jitter)

            segs = [Segment(point(a[:2], z0 + 0.08), 0.0, 20), Segment(point(a[:2], z0), 0.0, 14),
                    Segment(point(a[:2], z0), 1.0, 4)]
            n_arc = 40
            for k in range(1, n_arc + 1):
                s = 0.5 - 0.5 * np.cos(np.pi * k / n_arc)
                xy = (1 - s) * a[:2] + s * dest
                z = z0 + self.arc_height_ratio * dist * np.sin(np.pi * s) + 0.01 * s
                segs.append(Segment(point(xy, z), 1.0, 1))
            back = dest - 0.05 * u
            segs += [Segment(point(dest, z0 + 0.006), 1.0, 8), Segment(point(dest, z0 + 0.006), 0.0, 6),
                     Segment(point(back, 0.15), 0.0, 16), Segment(point(back, 0.15), 0.0, 12)]
            segments[arm] = segs
        return self.waypoint_script(segments)
