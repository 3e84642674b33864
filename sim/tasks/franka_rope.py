"""``franka_rope``: shape a rope lying on the table into a U (bring its two ends together).

Scene: a 0.48 m rope (25 vertices, radius 8 mm) lying roughly along world y in front of the Panda. The arm grasps end
vertex 0 (attach-on-close by default), lifts it a few centimetres, swings it around the rope's middle towards the
robot and puts it down next to the other end (vertex 24), releases and retracts.

Distributions:

* ``"source"`` (D): straight rope, centre noise +-1 cm, yaw noise +-3 deg.
* ``"target"`` (D'): the paper's protocol - one half of the rope as in the source scene, the other half bent into a
  random arc (``variant="bend_free_half"``: the grasped half, default; ``"bend_fixed_half"``: the other half;
  ``"bend_both"``; ``"straight"``: pose only), plus centre noise +-5 cm and yaw noise +-20 deg.
  ``variant="paper"`` is the paper's comparison exactly: the fixed half placed as in D (source noise only), the
  grasped half bent into a random arc of ``bend_deg`` (30-90 deg).

Success (checked at the final step, in this order; the first failed check is the ``failure_reason``):

* ``ends_apart``: the two ends within ``end_distance`` (5 cm) of each other horizontally and 2 cm vertically;
* ``rope_off_table``: the rope lies on the table: every vertex centre at most ``table_tolerance`` (5 mm) above its
  resting height (the rope radius, 8 mm), inside the table top, and every vertex slower than ``rest_speed``
  (5 cm/s). At the end of the scripted demos (D, 20 seeds, both grasp modes) the highest vertex is 0.1 mm below
  the radius and the fastest moves at 5 mm/s; the rope has no self-collision, so it never rests on itself;
* ``still_grasped``: released (attach: no vertex tied to the hand; pinch: not both fingers touching the rope with the
  gripper closed);
* ``stuck_to_finger``: no vertex still at a finger: the gap between every vertex's surface (centre minus the rope
  radius) and the nearest finger pad box is at least ``finger_clearance`` (1 cm; ~10 cm at the end of the scripted
  demos, after the retreat);
* ``gripper_not_away``: the tool at least 3 cm above the highest vertex.

Grasp modes: ``"attach"`` (default) ties end vertex 0 to the hand on close (the robot never touches the rope);
``"pinch"`` is a physical friction grasp of inner vertex 1 (the end vertex always slipped out). Pinch contact
settings: rope ``condim=4`` (torsional friction keeps the pinched rod from rolling out of the pads), sliding
friction 1.0 on rope and pads, zero contact margin and gap, the rope's contact ``solref`` 0.004 s and the Menagerie
pads' 0.02 s (MuJoCo mixes them per contact), gripper servo kp 1000 N/m (``robots/panda.py``). Measured while the
gripper is closed on the scripted demo (``tests/test_tasks_rope_cube.py`` checks the bounds): 4-30 pad-rope
contacts (median ~20; MuJoCo makes a few per pad box and rope capsule pair, far below any cap), the deepest
penetrates ~1.4 mm of the 8 mm radius (up to 2.7 mm on D' scenes) and no vertex centre comes closer than ~6.9 mm
to a pad's surface (no tunnelling); the grasped vertex moves < 6 mm in the tool frame from closing to release (no
slip out).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from ..controllers.waypoints import Segment, down_pose
from ..franka_task import FrankaTaskEnv
from ..objects.rope import Rope, RopeConfig
from ..registry import register_task
from ..spec import SubtaskSpec, TaskSpec

VARIANTS = ("bend_free_half", "bend_fixed_half", "bend_both", "straight", "paper")
ROPE_CENTER = np.array([0.55, 0.0])
ROPE_YAW = np.pi / 2
# The demonstrator's tool yaw (radians, world z; ``down_pose``) is taken within +-pi/2 of this centre. The parallel
# gripper grasps at yaw and yaw + pi alike; the home tool yaw is ~0, equally far from both for a rope along world y,
# so a fixed half-turn decides. Centred on pi/2 it holds D's rope (gripper yaw 90 +- 3 deg) and D' (+-20 deg, plus up
# to ~45 deg of bend) far from the wrap, so all sources share one wrist family (per-subtask source mixing then never
# asks for a ~180 deg wrist turn), and it is the family that keeps joint 7 far from its limit (-59..46 deg over the
# seed-1 demo; the other family reached 153 of the joint's 166 deg).
GRASP_YAW_CENTER = np.pi / 2


@register_task("franka_rope")
class FrankaRopeTask(FrankaTaskEnv):
    """Rope U-shaping with one Panda. Objects: ``"rope"`` (25 nodes, vertex order end 0 -> end 24)."""

    name = "franka_rope"
    integrator = "discrete"
    max_episode_steps = 240
    task_spec = TaskSpec(arms={"arm": (
        SubtaskSpec(name="grasp_end", object_ref="rope", term_signal="grasped", term_offset_range=(2, 5),
                    num_interpolation_steps=8, action_noise=0.005, soft=True),
        SubtaskSpec(name="fold_and_release", object_ref="rope", term_signal=None, num_interpolation_steps=8,
                    action_noise=0.005, soft=True),
    )})

    def __init__(self, variant: str = "bend_free_half", end_distance: float = 0.05,
                 rope: RopeConfig | None = None, target_translation: float = 0.05, target_yaw_deg: float = 20.0,
                 bend_deg: tuple[float, float] = (30.0, 90.0), table_tolerance: float = 0.005,
                 rest_speed: float = 0.05, finger_clearance: float = 0.01, **kwargs) -> None:
        """Args: ``variant`` (see module doc); ``end_distance`` success threshold, metres; ``rope`` parameters;
        D' ranges: ``target_translation`` (+- metres on the centre), ``target_yaw_deg`` (+- degrees), ``bend_deg``
        (total turn of a bent half, degrees, random sign); success thresholds (module doc): ``table_tolerance``
        (metres above the resting height), ``rest_speed`` (m/s), ``finger_clearance`` (metres, vertex surface to
        pad); other kwargs go to :class:`FrankaTaskEnv`."""
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        self.variant = variant
        self.table_tolerance = table_tolerance
        self.rest_speed = rest_speed
        self.finger_clearance = finger_clearance
        self.target_translation = target_translation
        self.target_yaw = np.deg2rad(target_yaw_deg)
        self.bend_range = tuple(np.deg2rad(bend_deg))
        self.end_distance = end_distance
        self._rope_config = rope or RopeConfig()
        super().__init__(**kwargs)
        self.rope: Rope = self._objects["rope"]
        n = self.rope.num_vertices
        #: nodes flattened into observation.environment_state: every other vertex, both ends included
        self.env_node_indices = np.arange(0, n, 2) if n % 2 else np.r_[np.arange(0, n, 2), n - 1]
        m = self.model
        fingers = set(self.eefs[self.arms[0]].finger_bodies.tolist())
        #: the finger pad boxes (collision boxes of the finger bodies), for the stuck-to-finger check
        self.pad_geoms = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] in fingers and m.geom_contype[g]
                                   and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX], dtype=int)
        top = m.geom(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table_top"))
        #: table top extent in the world (x_min, x_max, y_min, y_max), metres
        self.table_bounds = np.r_[top.pos[0] - top.size[0], top.pos[0] + top.size[0], top.pos[1] - top.size[1],
                                  top.pos[1] + top.size[1]]

    def build_objects(self) -> list:
        config = self._rope_config
        if self.grasp_mode == "pinch" and config.condim == 3:
            config = dataclasses.replace(config, condim=4)  # torsional friction: 2/10 -> 12/20 demo success
        return [Rope("rope", config)]

    # --- scene distribution -----------------------------------------------------------------------------------------
    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        rope = self._objects["rope"]
        n, m = rope.num_vertices, (rope.num_vertices - 1) // 2
        if distribution == "source" or self.variant == "paper":
            center = ROPE_CENTER + rng.uniform(-0.01, 0.01, size=2)
            yaw = ROPE_YAW + rng.uniform(-np.deg2rad(3), np.deg2rad(3))
            turns = (0.0, 0.0)
            if distribution == "target":  # "paper": bend the grasped half only
                turns = (rng.choice([-1, 1]) * rng.uniform(*self.bend_range), 0.0)
        else:
            center = ROPE_CENTER + rng.uniform(-self.target_translation, self.target_translation, size=2)
            yaw = ROPE_YAW + rng.uniform(-self.target_yaw, self.target_yaw)
            bend = {"bend_free_half": (True, False), "bend_fixed_half": (False, True), "bend_both": (True, True),
                    "straight": (False, False)}[self.variant]
            turns = tuple(rng.choice([-1, 1]) * rng.uniform(*self.bend_range) if b else 0.0 for b in bend)
        # walk outwards from the middle vertex along each half, turning gradually by the half's total turn
        d_out = [yaw + np.pi, yaw]  # heading from the middle towards vertex 0 / towards vertex n-1
        half = [np.arange(m - 1, -1, -1), np.arange(m + 1, n)]
        pts = np.zeros((n, 3))
        pts[m, :2] = center
        for side in range(2):
            prev = pts[m, :2].copy()
            k = len(half[side])
            for j, idx in enumerate(half[side]):
                heading = d_out[side] + turns[side] * (j + 0.5) / k * (1 if side else -1)
                prev = prev + rope.spacing * np.array([np.cos(heading), np.sin(heading)])
                pts[idx, :2] = prev
        pts[:, 2] = rope.config.radius
        rope.set_vertices(self.data, pts)

    # --- task -------------------------------------------------------------------------------------------------------
    def environment_nodes(self) -> np.ndarray:
        return self.rope.nodes(self.data)[self.env_node_indices]

    def _grasped(self) -> bool:
        if self.attach is not None:
            body = self.attached_body()
            return body is not None and body.startswith("rope_")
        return all(self.finger_flex_contacts(self.rope.flex_id)) and self.gripper() > 0.5

    def subtask_signals(self) -> dict[str, bool]:
        nodes = self.rope.nodes(self.data)
        return {"grasped": self._grasped(),
                "ends_close": bool(np.linalg.norm(nodes[0] - nodes[-1]) < self.end_distance)}

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def pad_clearance(self) -> float:
        """Smallest gap between a rope vertex's surface and a finger pad box (metres; negative = overlap)."""
        nodes = self.rope.nodes(self.data)
        gaps = [_box_distance(nodes, self.data.geom_xpos[g], self.data.geom_xmat[g].reshape(3, 3),
                              self.model.geom_size[g]).min() for g in self.pad_geoms]
        return float(min(gaps)) - self.rope.config.radius

    def on_table(self) -> bool:
        """Every vertex rests on the table top: within ``table_tolerance`` above the resting height (the radius),
        inside the table top, slower than ``rest_speed``."""
        nodes = self.rope.nodes(self.data)
        x0, x1, y0, y1 = self.table_bounds
        inside = np.all((nodes[:, 0] > x0) & (nodes[:, 0] < x1) & (nodes[:, 1] > y0) & (nodes[:, 1] < y1))
        low = nodes[:, 2].max() <= self.rope.config.radius + self.table_tolerance
        return bool(inside and low and self.rope.vertex_speeds(self.data).max() < self.rest_speed)

    def failure_reason(self) -> str | None:
        nodes = self.rope.nodes(self.data)
        if np.linalg.norm(nodes[0, :2] - nodes[-1, :2]) >= self.end_distance or abs(nodes[0, 2] - nodes[-1, 2]) > 0.02:
            return "ends_apart"
        if not self.on_table():
            return "rope_off_table"
        if self._grasped():
            return "still_grasped"
        if self.pad_clearance() < self.finger_clearance:
            return "stuck_to_finger"
        if self.eef_pose()[2, 3] < nodes[:, 2].max() + 0.03:
            return "gripper_not_away"
        return None

    def metadata(self) -> dict:
        meta = super().metadata()
        c = self.rope.config
        meta.update({"variant": self.variant, "end_distance": self.end_distance,
                     "table_tolerance": self.table_tolerance, "rest_speed": self.rest_speed,
                     "finger_clearance": self.finger_clearance,
                     "target_translation": self.target_translation,
                     "target_yaw_deg": float(np.rad2deg(self.target_yaw)),
                     "bend_deg": [float(v) for v in np.rad2deg(self.bend_range)],
                     "rope": {"num_vertices": c.num_vertices, "length": c.length, "radius": c.radius,
                              "mass": c.mass, "young": c.young},
                     "env_node_indices": self.env_node_indices.tolist()})
        return meta

    # --- scripted demonstrator --------------------------------------------------------------------------------------
    def make_demonstrator(self, seed: int = 0):
        """Grasp end 0, lift 4 cm, swing it around the middle towards the robot, put it 3.5 cm beside end 24,
        release, retract. Open loop from the current scene (works for D and mild D' shapes)."""
        rng = np.random.default_rng(seed)
        nodes = self.rope.nodes(self.data)
        n = len(nodes)
        grasp_idx = 0 if self.grasp_mode == "attach" else 1  # pinching needs an inner vertex
        a, b, mid = nodes[grasp_idx], nodes[-1], nodes[(n - 1) // 2]
        u = (a[:2] - mid[:2]) / np.linalg.norm(a[:2] - mid[:2])
        v = np.array([-u[1], u[0]])
        if v @ (-mid[:2]) < 0:  # swing on the robot's side of the rope
            v = -v
        final = b[:2] + 0.035 * v
        if grasp_idx > 0:  # the free end trails radially outwards of the grasped vertex
            out = final - mid[:2]
            final = mid[:2] + out * (1 - grasp_idx * self.rope.spacing / np.linalg.norm(out))
        phi_end = np.arctan2((final - mid[:2]) @ v, (final - mid[:2]) @ u)
        r0, r1 = np.linalg.norm(a[:2] - mid[:2]), np.linalg.norm(final - mid[:2])
        rope_yaw = np.arctan2(u[1], u[0])
        # fingers travel along the tool y axis, at heading yaw - pi/2: across the rope for yaw = rope_yaw (mod pi).
        # Of the two symmetric yaws, take the one in [GRASP_YAW_CENTER - pi/2, GRASP_YAW_CENTER + pi/2) (see there).
        yaw = (rope_yaw - GRASP_YAW_CENTER + np.pi / 2) % np.pi + GRASP_YAW_CENTER - np.pi / 2
        yaw += rng.uniform(-0.05, 0.05)
        z_grasp = self.rope.config.radius + (0.004 if self.grasp_mode == "attach" else 0.0)
        z_lift = 0.045
        point = lambda xy, z: down_pose(np.array([xy[0], xy[1], z]), yaw)  # noqa: E731

        segs = [Segment(point(a[:2], z_grasp + 0.08), 0.0, 26), Segment(point(a[:2], z_grasp), 0.0, 16),
                Segment(point(a[:2], z_grasp), 1.0, 4 if self.grasp_mode == "attach" else 12),
                Segment(point(a[:2], z_lift), 1.0, 12)]
        n_arc = 14
        for k in range(1, n_arc + 1):
            s = k / n_arc
            phi = s * phi_end
            r = ((1 - s) * r0 + s * r1) * (1 - 0.12 * np.sin(np.pi * s))
            xy = mid[:2] + r * (np.cos(phi) * u + np.sin(phi) * v)
            segs.append(Segment(point(xy, z_lift), 1.0, 5))
        segs += [Segment(point(final, z_grasp + 0.006), 1.0, 10), Segment(point(final, z_grasp + 0.006), 0.0, 6),
                 Segment(point(final, 0.12), 0.0, 14), Segment(point(final, 0.12), 0.0, 10)]
        return self.waypoint_script(segs)


def _box_distance(points: np.ndarray, pos: np.ndarray, rot: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Distance (M,) from points (M,3) to a box (centre ``pos``, rotation ``rot`` box -> world, half sizes
    ``half``), metres; negative inside (minus the depth to the nearest face). World frame."""
    local = (np.asarray(points) - pos) @ rot
    out = np.abs(local) - half
    return np.linalg.norm(np.maximum(out, 0.0), axis=1) + np.minimum(out.max(axis=1), 0.0)
