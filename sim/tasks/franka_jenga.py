"""``franka_jenga``: whip the pink block out of a Jenga-like tower with a rope whip held by the Panda.

Scene: a 4-layer tower of 0.10 x 0.033 x 0.02 m blocks (3 per layer, alternating directions; 11 free blocks) on the
table, and one pink block (layer 2, outer slot 2) that moves only in the table plane (slide x/y + hinge z) and sticks
out of the tower face by ``protrusion`` (7.5 cm of its 10 cm) along its length. The pink block's contacts use friction
0.15 (the other blocks 0.4), so pulling it out does not drag the block above it off the tower. The whip - a 4 cm
handle and a 0.36 m elastic rod (21 vertices, the first 2 pinned to the handle) - is fixed in the Panda's hand from
the start, hanging along the tool axis (the gripper command only closes the fingers on the handle; it never releases
the whip). The tower stands with the pink block protruding towards the robot (tower yaw ~ pi).

The arm starts raised (tool at (0.45, 0, 0.5) m pointing down, so the hanging whip clears the table), moves the whip
beside the tower, lets it settle, then sweeps it sideways across the protruding part of the pink block (tool 0.4 m
above the table, the rod tip ~3.5 cm above it, along the tower-frame line x = L/2 + 2.5 cm, 0.5 m in 1 s), which
knocks the block out sideways (it slides ~0.2-0.35 m), then rises 0.2 m while retreating 0.1 m out of the
block's path.

Distributions (tower frame: centre on the table, yaw; see :mod:`softmimicgen.sim.objects.jenga`):

* ``"source"`` (D): centre (0.62, 0.0) +-1 cm, yaw pi +-3 deg, protrusion 0.075 +-0.003 m.
* ``"target"`` (D'): centre +-5 cm in x and y, yaw pi +-20 deg, protrusion 0.065-0.085 m.

Success (checked at the final step): the pink block's footprint entirely outside the tower footprint (the square of
side ``L = 0.10`` m of the bottom layer's frame) enlarged by ``margin`` (default 0.01 m) on every side, and the pink
block at rest (slower than 5 cm/s). ``tower_standing`` (every other block within 1 cm of its layer height) is reported
as a subtask signal only; it is not part of success.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..controllers.ik import WholeBodyIK
from ..controllers.waypoints import Segment, down_pose
from ..franka_task import ROBOT_PREFIX, FrankaTaskEnv
from ..objects.jenga import JengaTower, PinkBlock, TowerConfig, rect_overlap
from ..objects.whip import Whip, WhipConfig
from ..registry import register_task
from ..robots.panda import PANDA, TOOL_OFFSET_Z
from ..spec import SubtaskSpec, TaskSpec

TOWER_CENTER = np.array([0.62, 0.0])
TOWER_YAW = np.pi
#: raised start pose of the tool (world, metres): the hanging whip clears the table and the tower
START_TOOL_POS = np.array([0.45, 0.0, 0.5])
#: gripper command that closes the fingers on the 2 cm handle
HANDLE_GRIP = 0.75


@register_task("franka_jenga")
class FrankaJengaTask(FrankaTaskEnv):
    """Jenga whip. Objects: ``"pink"`` (14 nodes on the block), ``"tower"`` (11 block centres), ``"whip"`` (21 rod
    vertices, handle end first)."""

    name = "franka_jenga"
    integrator = "discrete"
    max_episode_steps = 200
    settle_steps = 100
    #: nominal pink block protrusion out of the tower face (m)
    protrusion = 0.075
    #: demonstrator: rod tip height during the sweep (m), sweep line beyond the tower face (m), sweep duration (steps)
    strike_tip_z = 0.035
    strike_offset = 0.025
    strike_steps = 20
    #: demonstrator: after the sweep the tool rises by ``lift`` and retreats ``retreat`` along tower-frame +x (m)
    lift = 0.2
    retreat = 0.1
    task_spec = TaskSpec(arms={"arm": (
        SubtaskSpec(name="whip_out_pink", object_ref="pink", term_signal=None, num_interpolation_steps=10,
                    num_fixed_steps=0, action_noise=0.002, soft=False),
    )})

    def __init__(self, margin: float = 0.01, tower: TowerConfig | None = None, whip: WhipConfig | None = None,
                 **kwargs) -> None:
        self.margin = float(margin)
        self._tower_config = tower or TowerConfig()
        self._whip_config = whip or WhipConfig()
        super().__init__(**kwargs)
        self.tower: JengaTower = self._objects["tower"]
        self.pink: PinkBlock = self._objects["pink"]
        self.whip: Whip = self._objects["whip"]
        # a raised home: IK from the Panda home to the start pose, then use it as rest posture and reset pose
        joints = [ROBOT_PREFIX + j for j in PANDA.arm_joints]
        ik = WholeBodyIK(self.ik.model, {"arm": (ROBOT_PREFIX + PANDA.tool_site, joints)},
                         dict(zip(joints, PANDA.home, strict=True)), max_joint_step=0.05)
        ik.reset({"arm": np.array(PANDA.home)})
        for _ in range(120):
            q = ik.solve({"arm": down_pose(START_TOOL_POS, 0.0)})["arm"]
        self.home_q = q
        self.ik = self._make_ik()

    def build_objects(self) -> list:
        tower = JengaTower("tower", self._tower_config)
        return [PinkBlock(tower, "pink"), tower, Whip("whip", self._whip_config)]

    def attach_candidates(self) -> tuple[list[str], list[str]]:
        """The whip is fixed in the hand; attach-on-close is never meant to grab anything. AttachGrasp needs one
        candidate: the pink block (it is never within the attach radius of the tool, 0.36 m above the whip tip)."""
        return [self._objects["tower"].pink_body], ["weld"]

    def customize_spec(self, spec: mujoco.MjSpec) -> None:
        whip = self._objects["whip"]
        hand = ROBOT_PREFIX + PANDA.hand_body
        whip.attach_to(spec, hand, np.array([0.0, 0.0, TOOL_OFFSET_Z - 0.5 * whip.config.handle_length]))
        # coarser sphere/capsule tessellation: the whip is drawn as 20 capsules; halves the 84x84 render cost
        spec.visual.quality.numslices = 10
        spec.visual.quality.numstacks = 6

    # --- episode ----------------------------------------------------------------------------------------------------
    initial_gripper = HANDLE_GRIP  # the fingers rest on the whip handle from the first step

    def home_qpos(self, arm: str) -> np.ndarray:
        """The raised home (tool at ``START_TOOL_POS``, so the hanging whip clears the table), radians."""
        return np.array(self.home_q, dtype=float) if hasattr(self, "home_q") else super().home_qpos(arm)

    def _after_reset(self) -> None:
        if self.attach is not None:
            self.attach.update(self.data, HANDLE_GRIP)  # latch "closed" (nothing in reach, so nothing attaches)

    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        if distribution == "source":
            xy = TOWER_CENTER + rng.uniform(-0.01, 0.01, size=2)
            yaw = TOWER_YAW + rng.uniform(-np.deg2rad(3), np.deg2rad(3))
            protrusion = self.protrusion + rng.uniform(-0.003, 0.003)
        else:
            xy = TOWER_CENTER + rng.uniform(-0.05, 0.05, size=2)
            yaw = TOWER_YAW + rng.uniform(-np.deg2rad(20), np.deg2rad(20))
            protrusion = self.protrusion + rng.uniform(-0.01, 0.01)
        self._objects["tower"].set_pose(self.data, xy, yaw, protrusion)

    # --- task -------------------------------------------------------------------------------------------------------
    def environment_nodes(self) -> np.ndarray:
        """Pink block centre, tower block centres, every other whip vertex (tip included): (1 + 11 + 11, 3)."""
        whip = self.whip.nodes(self.data)
        return np.concatenate([self.data.xpos[self.pink.body_id][None], self.tower.nodes(self.data), whip[::2]])

    def pink_outside(self) -> bool:
        """The pink block's footprint does not overlap the tower footprint enlarged by ``margin``."""
        return not rect_overlap(self.pink.corners_xy(self.data), self.tower.footprint(self.data, self.margin))

    def _pink_offset(self) -> float:
        """Distance of the pink block's centre from its slot line (tower frame, across the block), metres."""
        xy, yaw = self.tower.tower_frame(self.data)
        c, s = np.cos(yaw), np.sin(yaw)
        rel = self.data.xpos[self.pink.body_id, :2] - xy
        across = -s * rel[0] + c * rel[1]
        slot = self.tower.local_pose(*self.tower.pink_slot)[0]
        return float(abs(across - slot[1]))

    def _pink_speed(self) -> float:
        return self.tower.pink_speed(self.data)

    def is_grasping(self, arm: str = "arm") -> bool | None:
        """The whip handle is fixed in the hand for the whole episode: the arm always holds it."""
        self._eef(arm)
        return True

    def subtask_signals(self) -> dict[str, bool]:
        return {"pink_hit": self._pink_offset() > 0.01, "pink_out": self.pink_outside(),
                "tower_standing": self.tower.standing(self.data)}

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def failure_reason(self) -> str | None:
        if not self.pink_outside():
            return "pink_in_tower" if self._pink_offset() < 0.01 else "pink_not_out"
        if self._pink_speed() > 0.05:
            return "pink_moving"
        return None

    def metadata(self) -> dict:
        meta = super().metadata()
        t, w = self.tower.config, self.whip.config
        meta.update({"margin_m": self.margin, "footprint_side_m": t.length,
                     "tower": {"layers": t.layers, "block": [t.length, t.width, t.height], "mass": t.mass,
                               "pink": [t.pink_layer, t.pink_slot]},
                     "whip": {"num_vertices": w.num_vertices, "length": w.length, "radius": w.radius,
                              "young": w.young, "pinned": w.pinned, "held": "fixed in the hand from the start"}})
        return meta

    # --- scripted demonstrator --------------------------------------------------------------------------------------
    def make_demonstrator(self, seed: int = 0):
        """Carry the whip beside the tower (2.5 s), let it settle (0.7 s), sweep it across the protruding part of the
        pink block (tower-frame line ``x = L/2 + strike_offset``, from ``y = -0.25`` to ``+0.25`` m in 1 s, rod tip
        ``strike_tip_z`` above the table), rise by ``lift`` while retreating ``retreat`` along tower-frame +x, out of
        the block's path (0.7 s), and hold (1.3 s). Open loop from the current scene."""
        rng = np.random.default_rng(seed)
        xy, yaw = self.tower.tower_frame(self.data)
        c, s = np.cos(yaw), np.sin(yaw)
        to_world = lambda lx, ly: xy + np.array([c * lx - s * ly, s * lx + c * ly])  # noqa: E731
        t = self.tower.config
        # the line through the protruding part: between the tower face (L/2) and the pink block's end
        line_x = 0.5 * t.length + self.strike_offset + rng.uniform(-0.002, 0.002)
        tip_below_tool = self.whip.config.reach - 0.5 * self.whip.config.handle_length
        z = self.strike_tip_z + tip_below_tool
        start, end = to_world(line_x, -0.25), to_world(line_x, 0.25)
        away = to_world(line_x + self.retreat, 0.25)
        point = lambda p, zz: down_pose(np.array([p[0], p[1], zz]), 0.0)  # noqa: E731
        g = HANDLE_GRIP
        segs = [Segment(point(start, z + 0.02), g, 40), Segment(point(start, z), g, 10),  # carry beside the tower
                Segment(point(start, z), g, 14),  # let the whip settle
                Segment(point(end, z), g, self.strike_steps),  # the sweep
                Segment(point(away, z + self.lift), g, 14),  # up and away from the block's path
                Segment(point(away, z + self.lift), g, 26)]  # hold: the whip and the block come to rest
        return self.waypoint_script(segs)
