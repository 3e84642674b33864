"""``franka_jenga``: whip the pink block out of a Jenga-like tower with a whip held in the Panda's hand.

Scene: a 4-layer tower of 0.10 x 0.033 x 0.02 m blocks (3 per layer, alternating directions; 11 free blocks) on the
table, and one pink block (top layer 3, outer slot 0: the side nearer the robot) that moves only in the table plane
(slide x/y + hinge z, slide damping 0.2 N s/m). The pink block starts **fully inside** the tower (no protrusion): its
two end faces are flush with the tower's faces. Its contacts use friction 0.15 (the other blocks 0.4). The whip
(:mod:`softmimicgen.sim.objects.whip`) is a 6 cm square handle (a free body) and an elastic rod (21 vertices,
0.342 m from the handle end to the tip, 50 g). The hand holds the handle across its width:

* ``grasp_mode="pinch"`` (default): by friction only - the finger pads squeeze the handle (gripper command 1.0,
  servo 1000 N/m, handle friction 1.0, condim 4); nothing ties the whip to the hand.
* ``grasp_mode="attach"``: attach-on-close welds the handle to the hand at reset (the only grasp target); the
  fingers close on it as in pinch mode.

The arm starts raised (tool at (0.45, 0, 0.5) m pointing down, so the hanging whip clears the table), carries the
whip in front of the pink block's end face (1.5 s), lets it settle (0.5 s), then sweeps it along the pink block's
length (tower-frame line ``x`` = the block's centre line, from ``y = +0.16`` to ``-0.12`` m in 0.8 s, rod tip
``strike_tip_z`` = 4.5 cm above the table, level with layer 2: the tip rides along layer 2's side face while the rod
above it pushes the pink block out of its slot through the tower's far face); then it rises 8 cm, out of the block's
path, and holds (0.5 s). In D the tip height at rest may lie anywhere in about 1.5 .. 7 cm (measured on seeds 0-1):
that tolerance is what lets one source demo cover the whip's spread in D'.

Distributions (tower frame: centre on the table, yaw; see :mod:`softmimicgen.sim.objects.jenga`; whip shape: see
:meth:`softmimicgen.sim.objects.whip.Whip.set_shape`; grip: the handle centre's offset from the tool point along the
tool axis, + = further out, so the whip hangs lower; tilt: the handle's rotation in the hand about the finger-travel
axis):

==================== ======================== ==================================
quantity             ``"source"`` (D)          ``"target"`` (D')
==================== ======================== ==================================
tower centre         (0.62, 0.0) +-1 cm       (0.62, 0.0) +-5 cm in x and y
tower yaw            pi +-3 deg               pi +-20 deg
pink protrusion      0 (fully inside)         0 (fully inside)
whip length scale    1 +-0.005                0.97 .. 1.03 (rod 0.332 .. 0.352 m)
whip stiffness scale 1 +-5 %                  0.5 .. 2 (log-uniform; Young 2.5e6 .. 1e7 Pa)
whip tip mass        0 .. 1 g                 0 .. 10 g
grip offset          0 +-1 mm                 +-5 mm
handle tilt          0 +-1 deg                +-8 deg
==================== ======================== ==================================

Success (checked at the final step): the pink block's footprint entirely outside the tower footprint (the square of
side ``L = 0.10`` m of the bottom layer's frame) enlarged by ``margin`` (default 0.01 m) on every side, the pink
block at rest (slower than 5 cm/s), **and the rest of the tower standing** (every other block within 1 cm of its
layer height: ``tower_standing``). Failure reasons: ``pink_in_tower`` (never moved 1 cm), ``pink_not_out``,
``pink_moving``, ``tower_toppled``, ``whip_dropped`` (the handle left the hand, pinch mode).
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
from ..robots.panda import PANDA
from ..spec import SubtaskSpec, TaskSpec

TOWER_CENTER = np.array([0.62, 0.0])
TOWER_YAW = np.pi
#: raised start pose of the tool (world, metres): the hanging whip clears the table and the tower
START_TOOL_POS = np.array([0.45, 0.0, 0.5])
#: gripper command while holding the handle (fully closed: the pads squeeze the 2 cm handle)
HANDLE_GRIP = 1.0

#: physics settings: name -> (timestep s, reset settle steps, island sleeping)
PHYSICS = {"fast": (0.005, 40, False), "reference": (0.002, 100, False), "sleep": (0.005, 40, True)}

#: (low, high) per whip / grip quantity and distribution (see the module doc)
WHIP_RANGES = {
    "source": {"length": (0.995, 1.005), "stiffness": (0.95, 1.05), "tip_mass": (0.0, 0.001),
               "grip": (-0.001, 0.001), "tilt": (-np.deg2rad(1), np.deg2rad(1))},
    "target": {"length": (0.97, 1.03), "stiffness": (0.5, 2.0), "tip_mass": (0.0, 0.01),
               "grip": (-0.005, 0.005), "tilt": (-np.deg2rad(8), np.deg2rad(8))},
}


@register_task("franka_jenga")
class FrankaJengaTask(FrankaTaskEnv):
    """Jenga whip. Objects: ``"pink"`` (14 nodes on the block), ``"tower"`` (11 block centres), ``"whip"`` (21 rod
    vertices, handle end first)."""

    name = "franka_jenga"
    integrator = "discrete"
    default_grasp_mode = "pinch"
    max_episode_steps = 200
    #: physics step (s): 5 ms, 10 substeps per 50 ms control step (2 ms / 25 substeps before: the same success,
    #: ~1.8x the cost; at 10 ms the pads lose the handle); see ``PHYSICS``
    timestep = PHYSICS["fast"][0]
    settle_steps = PHYSICS["fast"][1]  # 0.2 s
    #: nominal pink block protrusion out of the tower face (m); 0 = fully inside
    protrusion = 0.0
    #: demonstrator: rod tip height during the sweep (m), sweep start / end along the block (tower-frame y, m),
    #: sweep duration (steps)
    strike_tip_z = 0.045
    sweep_from = 0.16
    sweep_to = -0.12
    strike_steps = 16
    #: demonstrator: carry, whip settle and final hold durations (control steps)
    carry_steps = 26
    settle_whip_steps = 10
    hold_steps = 10
    #: demonstrator, ``settle="creep"``: the settle moves the tool this far along the sweep line (m), at constant speed
    creep = 0.03
    #: demonstrator: after the sweep the tool rises by ``lift`` (m)
    lift = 0.08
    #: the whip counts as dropped when the handle centre is farther than this from its place in the hand (m)
    drop_distance = 0.03
    task_spec = TaskSpec(arms={"arm": (
        SubtaskSpec(name="whip_out_pink", object_ref="pink", term_signal=None, num_interpolation_steps=10,
                    num_fixed_steps=0, action_noise=0.002, soft=False),
    )})

    def __init__(self, margin: float = 0.01, tower: TowerConfig | None = None, whip: WhipConfig | None = None,
                 physics: str = "sleep", settle: str = "still", **kwargs) -> None:
        """``physics``: ``"sleep"`` (default: ``"fast"`` + MuJoCo island sleeping - the resting tower blocks drop
        out of collision and the solve until the rod reaches them; generation on D', 30 attempts, 1 source, the
        same attempts: pinch 27/30 either way at 0.70 instead of 0.84 CPU s per attempt, attach 23/30 vs 24/30 at
        0.75 vs 0.90; saved states carry the sleep state, so ``set_state`` stays exact), ``"fast"`` (5 ms step,
        10 substeps, reset settle 0.2 s) or ``"reference"`` (the settings
        before the speed work: 2 ms, 25 substeps, reset settle 100 steps = 0.2 s) for same-scene comparisons
        (``benchmarks/jenga_physics.py``).

        ``settle`` (scripted demonstrator only): ``"still"`` (default) holds the whip motionless at the sweep start for
        ``settle_whip_steps``; ``"creep"`` spends those steps moving the tool ``creep`` (3 cm) along the sweep line at
        constant speed, ending where ``"still"`` starts the sweep (the carry ends ``creep`` further back), so the demo
        never stands still before the sweep (a policy trained on it cannot stall at a pause it has to time)."""
        if physics not in PHYSICS:
            raise ValueError(f"physics must be one of {', '.join(PHYSICS)}, got {physics!r}")
        if settle not in ("still", "creep"):
            raise ValueError(f"settle must be 'still' or 'creep', got {settle!r}")
        self.settle = settle
        self.physics = physics
        self.timestep, self.settle_steps, self.sleep = PHYSICS[physics]
        self.margin = float(margin)
        self._tower_config = tower or TowerConfig()
        self._whip_config = whip or WhipConfig()
        self._grip = np.zeros(2)  # (grip offset m, tilt rad) of the current episode
        self._handle_in_hand = np.eye(4)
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
        """Attach mode welds the whip handle to the hand (nothing else is ever grasped)."""
        return [self._objects["whip"].handle_body], ["weld"]

    def customize_spec(self, spec: mujoco.MjSpec) -> None:
        # stiffer friction (impedance ratio 10): the pads hold the handle with < 1 mm creep in 3 s (1: 6 mm)
        spec.option.impratio = 10.0
        # coarser sphere/capsule tessellation: the whip is drawn as 20 capsules; halves the 84x84 render cost
        spec.visual.quality.numslices = 10
        spec.visual.quality.numstacks = 6

    # --- episode ----------------------------------------------------------------------------------------------------
    initial_gripper = HANDLE_GRIP  # the fingers hold the whip handle from the first step

    def home_qpos(self, arm: str) -> np.ndarray:
        """The raised home (tool at ``START_TOOL_POS``, so the hanging whip clears the table), radians."""
        return np.array(self.home_q, dtype=float) if hasattr(self, "home_q") else super().home_qpos(arm)

    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        m, d = self.model, self.data
        if distribution == "source":
            xy = TOWER_CENTER + rng.uniform(-0.01, 0.01, size=2)
            yaw = TOWER_YAW + rng.uniform(-np.deg2rad(3), np.deg2rad(3))
        else:
            xy = TOWER_CENTER + rng.uniform(-0.05, 0.05, size=2)
            yaw = TOWER_YAW + rng.uniform(-np.deg2rad(20), np.deg2rad(20))
        self.tower.set_pose(d, xy, yaw, self.protrusion)
        r = WHIP_RANGES[distribution]
        length, tip_mass = rng.uniform(*r["length"]), rng.uniform(*r["tip_mass"])
        stiffness = float(np.exp(rng.uniform(*np.log(r["stiffness"]))))
        grip, tilt = rng.uniform(*r["grip"]), rng.uniform(*r["tilt"])
        self.whip.set_shape(length, stiffness, tip_mass)
        self._grip = np.array([grip, tilt])
        # the handle in the hand: centre ``grip`` out along the tool axis, tilted about the finger axis (tool y)
        c, s = np.cos(tilt), np.sin(tilt)
        in_tool = np.eye(4)
        in_tool[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
        in_tool[2, 3] = grip
        mujoco.mj_kinematics(m, d)
        self.whip.place(d, self.eef_pose() @ in_tool)
        e = self.eefs["arm"]
        d.qpos[e.finger_qadr] = 0.5 * self.whip.config.handle_width  # pads on the handle faces
        mujoco.mj_kinematics(m, d)
        self._handle_in_hand = np.linalg.inv(self.eef_pose()) @ self.whip.handle_pose(d)
        if self.attach is not None:
            self.attach.update(d, HANDLE_GRIP)  # weld the handle where it is

    # --- task -------------------------------------------------------------------------------------------------------
    def environment_nodes(self) -> np.ndarray:
        """Pink block centre, tower block centres, every other whip vertex (tip included): (1 + 11 + 11, 3)."""
        whip = self.whip.nodes(self.data)
        return np.concatenate([self.data.xpos[self.pink.body_id][None], self.tower.nodes(self.data), whip[::2]])

    def pink_outside(self) -> bool:
        """The pink block's footprint does not overlap the tower footprint enlarged by ``margin``."""
        return not rect_overlap(self.pink.corners_xy(self.data), self.tower.footprint(self.data, self.margin))

    def _pink_travel(self) -> float:
        """Distance of the pink block's centre from its start in its slot (tower frame, horizontal), metres."""
        xy, yaw = self.tower.tower_frame(self.data)
        c, s = np.cos(yaw), np.sin(yaw)
        rel = self.data.xpos[self.pink.body_id, :2] - xy
        local = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]])
        slot = self.tower.local_pose(*self.tower.pink_slot, protrusion=self.protrusion)[0][:2]
        return float(np.linalg.norm(local - slot))

    def _pink_speed(self) -> float:
        return self.tower.pink_speed(self.data)

    def handle_slip(self) -> float:
        """Distance of the handle centre from where the hand took it at reset (tool frame), metres."""
        now = np.linalg.inv(self.eef_pose()) @ self.whip.handle_pose(self.data)
        return float(np.linalg.norm(now[:3, 3] - self._handle_in_hand[:3, 3]))

    def is_grasping(self, arm: str = "arm") -> bool | None:
        """The handle is still in the hand (within ``drop_distance`` of where it was taken)."""
        self._eef(arm)
        return self.handle_slip() < self.drop_distance

    def subtask_signals(self) -> dict[str, bool]:
        return {"pink_hit": self._pink_travel() > 0.01, "pink_out": self.pink_outside(),
                "tower_standing": self.tower.standing(self.data), "whip_held": self.handle_slip() < self.drop_distance}

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def early_failure(self, current: dict[str, str | None]) -> str | None:
        """Fail fast once a tower block has fallen 2 cm off its layer height (blocks do not climb back)."""
        return None if self.tower.standing(self.data, tol=0.02) else "tower_toppled"

    def failure_reason(self) -> str | None:
        if not self.pink_outside():
            if self.handle_slip() >= self.drop_distance:
                return "whip_dropped"
            return "pink_in_tower" if self._pink_travel() < 0.01 else "pink_not_out"
        if self._pink_speed() > 0.05:
            return "pink_moving"
        if not self.tower.standing(self.data):
            return "tower_toppled"
        return None

    def metadata(self) -> dict:
        meta = super().metadata()
        t, w = self.tower.config, self.whip.config
        meta.update({"physics": self.physics, "margin_m": self.margin, "footprint_side_m": t.length,
                     "protrusion_m": self.protrusion,
                     "success": "pink fully out of the footprint + margin, at rest, rest of the tower standing",
                     "tower": {"layers": t.layers, "block": [t.length, t.width, t.height], "mass": t.mass,
                               "pink": [t.pink_layer, t.pink_slot]},
                     "whip": {"num_vertices": w.num_vertices, "length": w.length, "radius": w.radius,
                              "young": w.young, "pinned": w.pinned, "handle": [w.handle_width, w.handle_length],
                              "held": "friction grasp" if self.grasp_mode == "pinch" else "welded on close",
                              "ranges": {k: {q: list(map(float, v)) for q, v in r.items()}
                                         for k, r in WHIP_RANGES.items()}}})
        return meta

    # --- scripted demonstrator --------------------------------------------------------------------------------------
    def make_demonstrator(self, seed: int = 0):
        """Carry the whip to the pink block's end face (1 s), let it settle (0.7 s), sweep it along the block (tower-
        frame line through the block's centre, ``y`` from ``sweep_from`` to ``sweep_to`` in ``strike_steps``, rod tip
        ``strike_tip_z`` above the table: the tool height and line are corrected by the whip's measured hang), rise by
        ``lift`` (0.5 s) and hold (1 s). Open loop from the current scene. ``settle="creep"``: the carry ends
        ``creep`` further back along the line and the settle creeps to the sweep start at constant speed (one-step
        segments: each control step's target moves ``creep / settle_whip_steps``)."""
        rng = np.random.default_rng(seed)
        xy, yaw = self.tower.tower_frame(self.data)
        c, s = np.cos(yaw), np.sin(yaw)
        to_world = lambda lx, ly: xy + np.array([c * lx - s * ly, s * lx + c * ly])  # noqa: E731
        slot = self.tower.local_pose(*self.tower.pink_slot)[0]
        line_x = slot[0] + rng.uniform(-0.002, 0.002)
        hang = self.whip.tip(self.data) - self.eef_pose()[:3, 3]  # tip relative to the tool, world (at rest)
        z = self.strike_tip_z - hang[2]
        on_line = lambda ly: to_world(line_x, ly) - hang[:2]  # noqa: E731  (tool xy for tip at line y = ly)
        start, end = on_line(self.sweep_from), on_line(self.sweep_to)
        point = lambda p, zz: down_pose(np.array([p[0], p[1], zz]), 0.0)  # noqa: E731
        g = HANDLE_GRIP
        if self.settle == "creep":  # constant-speed creep to the sweep start while the whip settles
            back = self.sweep_from + self.creep * np.sign(self.sweep_from - self.sweep_to)
            n = self.settle_whip_steps
            arrive = on_line(back)
            settle = [Segment(point(on_line(back + (self.sweep_from - back) * k / n), z), g, 1)
                      for k in range(1, n + 1)]
        else:  # hold still while the whip settles
            arrive, settle = start, [Segment(point(start, z), g, self.settle_whip_steps)]
        segs = [Segment(point(arrive, z + 0.02), g, self.carry_steps), Segment(point(arrive, z), g, 4),  # carry
                *settle,
                Segment(point(end, z), g, self.strike_steps),  # the sweep
                Segment(point(end, z + self.lift), g, 8),  # up, out of the block's path
                Segment(point(end, z + self.lift), g, self.hold_steps)]  # hold: the whip and the block come to rest
        return self.waypoint_script(segs)
