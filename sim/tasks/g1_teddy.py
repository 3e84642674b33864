"""``g1_teddy``: the Unitree G1 humanoid picks a plush teddy up with its right Dex3 hand and drops it into a basket.

Scene (world frame, metres, table top at z = 0): the G1 upper body (:func:`~softmimicgen.sim.robots.g1.g1_robot`,
pelvis at ``(-0.25, 0, -0.05)``, 10 cm behind the table's front edge, facing +x; hands-only collision geometry). A teddy
(:class:`~softmimicgen.sim.objects.plush.Plush`, scaled by ``TEDDY_SCALE``: ~0.15 m long, 0.10 m across the arms,
5 cm thick, 0.12 kg, a 3-D flex of 162 surface vertices and 320 tetrahedra over a 4 x 3 x 2 trilinear node grid
(72 dofs), Young 4 kPa, Poisson 0.3) lies on its back to the right of the robot's midline, head towards -y; a rigid
open basket (:class:`~softmimicgen.sim.objects.basket.Basket`: inner 0.15 x 0.15 m, walls 5 cm high) stands on the
left of the right hand's reach. The left arm stays at its home.

The right hand comes down palm first over the teddy's belly, closes with the power-grasp synergy (ramped over 0.4 s),
lifts the teddy, carries it over the basket, lowers it, opens its fingers (ramped) and rises 4 cm.

Grasp: ``"attach"`` (default): attach-on-close driven by the hand's *command closure* (the mean normalised finger
target between open and the power grasp, 0..1): at closure >= ``ATTACH_CLOSE`` (0.5) the teddy's interpolation node
nearest the palm site within ``ATTACH_RADIUS`` (3.5 cm) is tied to the palm with a ``connect`` equality; it is
released at closure <= ``ATTACH_OPEN`` (0.3). Both thresholds are in the dataset metadata (``grasp``). Physical
finger contact (``grasp_mode="pinch"``: the hand geoms collide with the teddy) is available, but with this script the
Dex3 power grasp only squashes the soft teddy against the table and it slips out on the lift (0/2 in D).

Distributions:

* ``"source"`` (D): teddy body centre ``TEDDY_CENTER`` +- 1 cm, yaw ``TEDDY_YAW`` +- 5 deg, rest posture.
* ``"target"`` (D'): centre +- 8 cm in x and y, yaw +- 45 deg, and a posture: head turned +- 0.5 rad and tilted
  +- 0.2 rad at the neck, legs turned +- 0.4 rad at the hips, the whole teddy rolled +- 0.5 rad about its length
  (lying partly on its side); the elastic filling relaxes part of the bend during the settle (0.3 s). Scenes where the
  teddy would overlap the basket (grown by 1 cm) are resampled from the same seed stream.

Success (checked at the final step): the teddy's centre vertex (its body centre) inside the basket's inner walls and
below the rim; the teddy released (no attachment, in pinch mode no finger touching it); the right hand open
(command closure <= 0.3 and measured closure < 0.3); the right palm over the basket's footprint and at least 3 cm above
its rim. Registration uses the teddy's 162 surface vertices (``soft``) or a cloud resampled from them (``soft-rpm``).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from ..cameras import aim_camera
from ..controllers.waypoints import Segment
from ..objects.base import SceneObject
from ..objects.basket import Basket, BasketConfig
from ..objects.plush import TEDDY_PARTS, Plush, PlushConfig
from ..registry import register_task
from ..robots.base import RobotDescription
from ..robots.g1 import g1_robot, hand_synergy
from ..spec import SubtaskSpec, TaskSpec
from ..task import ComposedTaskEnv

#: teddy size relative to :data:`TEDDY_PARTS`
TEDDY_SCALE = 0.8
#: nominal body centre (x, y) of the teddy, world, metres; and its yaw (head direction, radians; -pi/2: head to -y)
TEDDY_CENTER = np.array([0.07, -0.13])
TEDDY_YAW = -np.pi / 2
#: the basket (static): centre, inner size, wall height (metres)
BASKET = BasketConfig(center=(0.04, 0.10), inner=(0.15, 0.15), height=0.05, wall=0.006)
#: attach-on-close thresholds on the right hand's command closure (0 open .. 1 power grasp) and capture radius (m)
ATTACH_CLOSE, ATTACH_OPEN, ATTACH_RADIUS = 0.5, 0.3, 0.035
#: palm height over the basket rim when the fingers open, and the final clearance the palm must keep (metres)
RELEASE_HEIGHT, FINAL_CLEARANCE = 0.075, 0.03
#: scene camera (world, metres): in front of the table, right of the robot, looking at the workspace
SCENE_EYE, SCENE_TARGET = (0.55, -0.42, 0.48), (0.0, -0.01, 0.05)


def _palm_down(pos: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """Palm-site pose (4x4, world): palm normal straight down, fingers along world heading ``yaw`` (radians)."""
    c, s = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
    pose[:3, 3] = pos
    return pose


@register_task("g1_teddy")
class G1TeddyTask(ComposedTaskEnv):
    """Teddy into the basket with the G1's right hand. Objects: ``"teddy"`` (162 surface nodes), ``"basket"``
    (12 fixed corner nodes)."""

    name = "g1_teddy"
    integrator = "discrete"
    timestep = 0.002
    max_episode_steps = 200
    settle_steps = 150
    home_noise = 0.01
    ik_settings: dict[str, Any] = {"uniform_step": True, "lm_damping": 0.3}
    task_spec = TaskSpec(arms={
        "left": (SubtaskSpec(name="hold", object_ref="basket", soft=False),),
        "right": (
            SubtaskSpec(name="grasp_teddy", object_ref="teddy", term_signal="grasped", term_offset_range=(2, 4),
                        num_interpolation_steps=10, action_noise=0.002, soft=True),
            SubtaskSpec(name="place_in_basket", object_ref="basket", term_signal=None, num_interpolation_steps=6,
                        action_noise=0.002, soft=False),
        ),
    })

    def __init__(self, cameras: tuple[str, ...] = ("scene", "right_wrist"), plush: PlushConfig | None = None,
                 **kwargs) -> None:
        # the CLI asks for ("scene", "wrist"); this task's wrist camera is the right hand's
        cameras = tuple("right_wrist" if c == "wrist" else c for c in cameras)
        self._plush_config = plush or PlushConfig(
            parts=tuple((tuple(TEDDY_SCALE * v for v in c), tuple(TEDDY_SCALE * v for v in r))
                        for c, r in TEDDY_PARTS))
        kwargs.setdefault("attach_radius", ATTACH_RADIUS)
        super().__init__(cameras=cameras, **kwargs)
        self.teddy: Plush = self._objects["teddy"]
        self.basket: Basket = self._objects["basket"]
        for e in self.eefs.values():
            if e.attach is not None:
                e.attach.close_threshold, e.attach.open_threshold = ATTACH_CLOSE, ATTACH_OPEN
        self.env_node_indices = np.arange(0, self.teddy.num_surface, 2)

    # --- parts ------------------------------------------------------------------------------------------------------
    def build_robots(self) -> list[RobotDescription]:
        return [g1_robot()]

    def build_objects(self) -> list[SceneObject]:
        return [Plush("teddy", self._plush_config), Basket("basket", BASKET)]

    def attach_candidates(self) -> tuple[list[str], list[str]]:
        return self._objects["teddy"].grasp_targets(), ["connect"] * len(self._objects["teddy"].grasp_targets())

    def customize_spec(self, spec: mujoco.MjSpec) -> None:
        aim_camera(spec, SCENE_EYE, SCENE_TARGET, fovy=50.0)

    # --- scene distribution -----------------------------------------------------------------------------------------
    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        if distribution == "source":
            nodes = self.teddy.posed_nodes(TEDDY_CENTER + rng.uniform(-0.01, 0.01, size=2),
                                           TEDDY_YAW + rng.uniform(-np.deg2rad(5), np.deg2rad(5)))
        else:
            for _ in range(100):
                nodes = self.teddy.posed_nodes(
                    TEDDY_CENTER + rng.uniform(-0.08, 0.08, size=2),
                    TEDDY_YAW + rng.uniform(-np.deg2rad(45), np.deg2rad(45)),
                    roll=rng.uniform(-0.5, 0.5), head_bend=rng.uniform(-0.5, 0.5), leg_bend=rng.uniform(-0.4, 0.4),
                    head_tilt=rng.uniform(-0.2, 0.2))
                if not self.basket.footprint_overlap(self.data, self.teddy.vertices_for(nodes), margin=0.01):
                    break
        self.teddy.set_node_positions(self.data, nodes)

    # --- task -------------------------------------------------------------------------------------------------------
    def environment_nodes(self) -> np.ndarray:
        return self.teddy.nodes(self.data)[self.env_node_indices]

    def _grasped(self) -> bool:
        e = self._eef("right")
        if e.attach is not None:
            body = e.attach.attached_body()
            return body is not None and body.startswith("teddy_")
        return sum(self.finger_flex_contacts(self.teddy.flex_id, "right")) >= 2 and \
            self.command_closure("right", self.gripper("right")) >= ATTACH_CLOSE

    def subtask_signals(self) -> dict[str, bool]:
        return {"grasped": self._grasped(),
                "teddy_in_basket": self.basket.contains(self.data, self.teddy.centre(self.data))}

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def failure_reason(self) -> str | None:
        if not self.basket.contains(self.data, self.teddy.centre(self.data)):
            return "teddy_not_in_basket"
        if self.attached_body("right") is not None or any(self.finger_flex_contacts(self.teddy.flex_id, "right")):
            return "teddy_still_held"
        if self.command_closure("right", self.gripper("right")) > ATTACH_OPEN or self.gripper_closure("right") >= 0.3:
            return "fingers_not_open"
        if not self.basket.above(self.data, self.eef_pose("right")[:3, 3], clearance=FINAL_CLEARANCE):
            return "hand_not_above_basket"
        return None

    def metadata(self) -> dict:
        meta = super().metadata()
        c = self.teddy.config
        meta.update({
            "teddy": {"surface_vertices": self.teddy.num_surface, "tetrahedra": len(self.teddy.tets),
                      "nodes": len(self.teddy.node_names), "dof": "trilinear", "cellcount": list(c.cellcount),
                      "mass": c.mass, "young": c.young, "poisson": c.poisson, "damping": c.damping,
                      "scale": TEDDY_SCALE},
            "basket": {"center": list(BASKET.center), "inner": list(BASKET.inner), "height": BASKET.height},
            "grasp": {"mode": self.grasp_mode, "driven_by": "right hand command closure (0 open .. 1 power grasp)",
                      "close_threshold": ATTACH_CLOSE, "open_threshold": ATTACH_OPEN,
                      "attach_radius_m": ATTACH_RADIUS, "candidates": "teddy trilinear nodes"},
            "success": {"final_palm_clearance_m": FINAL_CLEARANCE, "open_closure_max": ATTACH_OPEN},
            "env_node_indices": self.env_node_indices.tolist(),
        })
        return meta

    # --- scripted demonstrator --------------------------------------------------------------------------------------
    def grasp_point(self) -> np.ndarray:
        """Where the palm site goes to grasp (world, metres): over the top-middle interpolation node nearest the
        body centre, at the teddy's surface there (highest surface vertex within 2.5 cm in xy) less 5 mm."""
        nodes = self.teddy.node_positions(self.data)
        centre = self.teddy.centre(self.data)
        top = nodes[:, 2] >= np.median(nodes[:, 2])
        cand = np.where(top)[0]
        k = cand[np.argmin(np.linalg.norm(nodes[cand, :2] - centre[:2], axis=1))]
        xy = 0.5 * (nodes[k, :2] + centre[:2])
        surf = self.teddy.nodes(self.data)
        near = np.linalg.norm(surf[:, :2] - xy, axis=1) < 0.025
        z = float(surf[near, 2].max()) if near.any() else float(centre[2] + 0.02)
        return np.array([xy[0], xy[1], z - 0.005])

    def make_demonstrator(self, seed: int = 0):
        """Right hand: over the belly (8 cm up), down palm first, power grasp ramped over 8 steps, lift to 0.17 m,
        carry over the basket centre, lower to ``RELEASE_HEIGHT`` over the rim, open ramped over 6 steps, rise 4 cm,
        hold. The fingers run across the teddy's body (palm yaw = teddy heading + 90 deg, folded into +-90 deg).
        The left arm holds its home. Open loop from the current scene."""
        rng = np.random.default_rng(seed)
        grasp = self.grasp_point()
        axis = self.teddy.pose(self.data)[:3, 0]
        heading = float(np.arctan2(axis[1], axis[0]))
        yaw = (heading + np.pi / 2 + np.pi / 2) % np.pi - np.pi / 2 + rng.uniform(-0.05, 0.05)
        basket = np.array([*BASKET.center, 0.0])
        rim = BASKET.height
        lift_z = 0.17
        open_, power = (hand_synergy("right", "open"), hand_synergy("right", "power"))
        ramp = lambda a: hand_synergy("right", "power", a)  # noqa: E731
        segs = [Segment(_palm_down(grasp + [0, 0, 0.08], yaw), open_, 24),
                Segment(_palm_down(grasp, yaw), open_, 14)]
        segs += [Segment(_palm_down(grasp, yaw), ramp((k + 1) / 8), 1) for k in range(8)]
        segs += [Segment(_palm_down(grasp, yaw), power, 4),
                 Segment(_palm_down(np.array([grasp[0], grasp[1], lift_z]), yaw), power, 22),
                 Segment(_palm_down(np.array([basket[0], basket[1], lift_z]), 0.0), power, 28),
                 Segment(_palm_down(basket + [0, 0, rim + RELEASE_HEIGHT], 0.0), power, 12)]
        segs += [Segment(_palm_down(basket + [0, 0, rim + RELEASE_HEIGHT], 0.0), ramp(1.0 - (k + 1) / 6), 1)
                 for k in range(6)]
        segs += [Segment(_palm_down(basket + [0, 0, rim + RELEASE_HEIGHT], 0.0), open_, 10),
                 Segment(_palm_down(basket + [0, 0, rim + RELEASE_HEIGHT + 0.04], 0.0), open_, 12),
                 Segment(_palm_down(basket + [0, 0, rim + RELEASE_HEIGHT + 0.04], 0.0), open_, 16)]
        return self.waypoint_script({"right": segs})
