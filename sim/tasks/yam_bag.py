"""``yam_bag``: two i2rt YAM arms load a banana into a soft bag (the paper's bimanual YAM bag-loading task).

Scene (world frame, metres, table top at z = 0): two YAMs side by side at the near edge of the table, mounted at
``(0, +-MOUNT_Y, 0)`` facing +x (end effectors ``"left"`` at +y, ``"right"`` at -y). Between them stands a soft bag
(:class:`~softmimicgen.sim.objects.bag.Bag`: a 0.18 x 0.11 m rigid base plate and 10 cm walls of a 80-vertex flex
shell, 53 of them free; see that module for how it is built) with its long side along x; its *near* wall faces the
right arm, its far wall (reinforced rim) the left arm. The near wall leans inwards, so the opening is partly or fully
collapsed. A rigid banana (:class:`~softmimicgen.sim.objects.banana.Banana`: 4 capsules on an arc, 11 cm chord,
0.12 kg) lies flat in front of the left arm.

The right arm grasps the near wall's middle rim vertex (attach-on-close), swings it up and out about the wall's
bottom edge until the wall stands just past upright (the bag open) and holds it. Only then does the left arm, which
has meanwhile grasped the banana at its middle and lifted it, carry it over the opening (chord along the bag's long
side), lower it, and release it into the bag; the right arm then lets go of the rim and both arms retract upwards.

Subtasks (per arm) and constraints:

* right: ``grasp_rim`` (bag, non-rigid; ends at ``right_grasped``), ``open_bag`` (bag, non-rigid; ends at
  ``bag_open``), ``hold_open`` (the hand keeps the rim where it is until ``banana_in_bag``), ``release_rim`` (last).
  The open pose is fixed in the bag (base) frame, so the last two register rigidly on the bag frame in every mode
  (``registration="rigid"``): a TPS warp of the pulled-open bag is ill-conditioned right at the held rim (Jacobian
  condition numbers above the generator's limit of 10 rejected some warps);
* left: ``grasp_banana`` (banana, rigid frame; grasp, lift and, in the source, hold until the bag is open: ends at
  ``left_ready``), ``place_banana`` (bag, non-rigid; ends at ``banana_in_bag``), ``retract`` (bag, last). Cutting the
  placing segment only once the source's bag is open makes its registration source the opened bag, as it is when
  the segment is planned in generation (a collapsed-to-open TPS warp flings the carry about);
* ``Sequential(right/open_bag -> left/place_banana)``: the left arm's placing is planned only once the right arm's
  opening has ended (so it registers on the opened bag); ``Sequential(left/place_banana -> right/release_rim)``: the
  right arm lets go only once the banana is in. (``hold_open`` is its own subtask so that the release segment is cut
  after the source's holding: otherwise every generated episode would replay the source's whole wait after the
  generated one.)

Signals: ``right_grasped`` / ``left_grasped`` (a bag rim vertex / the banana attached to that hand); ``left_ready``
(``left_grasped`` and ``bag_open``); ``bag_open``
(mouth width, far minus near middle rim vertex across the bag, >= ``OPEN_WIDTH`` x the bag width, the near rim at
least ``OPEN_HEIGHT`` x the wall height above the floor, and that rim vertex slower than 3 cm/s relative to the base:
pulled open and held); ``banana_in_bag`` (the banana released, its centre over the floor 5 mm inside the outline and
below the rim line of the upright bag).

Distributions:

* ``"source"`` (D): bag centre ``BAG_CENTER`` +- 1 cm, yaw +- 3 deg, near wall leaning ``LEAN_SOURCE`` +- 2 deg;
  banana at ``BANANA_XY`` +- 1 cm, yaw +- 5 deg.
* ``"target"`` (D'): bag centre +- 5 cm in x and y, yaw +- 30 deg, near wall leaning in one of the ``LEAN_TARGET``
  bands (the opening half closed, or the wall folded flat into the bag); banana +- 8 cm in x and y, yaw +- 20 deg.
  Scenes where the banana would lie within 3 cm of the bag's footprint are resampled from the same seed stream.
  In the half-closed band the banana can fall through the 6 cm mouth even without opening; in the folded band and in
  D it lands on the folded wall (outside the bag) unless the bag is opened.

Success (held at the final step):

* the banana's centre over the bag floor (5 mm inside the outline) and below the upright rim line, at rest
  (slower than 5 cm/s);
* the bag upright on the table (base tilted less than ``MAX_TILT`` = 20 deg, base lower than 1 cm);
* both grippers open (command <= 0.3, measured closure < 0.5), nothing attached, no finger touching the banana;
* both arms retracted: each grasp site at least ``RETRACT_CLEARANCE`` (4 cm) above the upright rim line.

Failure reasons (``failure_reason``) tell opening from placing: ``bag_tipped``, ``bag_not_opened`` (the banana is not
in the bag and the bag was never open during the episode), ``banana_not_in_bag`` (it was open), then the gripper and
retract checks. Whether the bag was ever open is latched in the task state (``get_state``).

Physics (as ``yam_towel``): discrete integrator (bending elasticity), 2.5 ms, CG solver at tolerance 1e-5.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..cameras import aim_camera
from ..controllers.waypoints import Segment, down_pose
from ..objects.bag import Bag, BagConfig
from ..objects.banana import Banana, BananaConfig
from ..objects.base import SceneObject
from ..registry import register_task
from ..robots.base import RobotDescription
from ..robots.yam import yam_pair
from ..spec import Sequential, SubtaskSpec, TaskSpec
from ..task import ComposedTaskEnv

ARMS = ("left", "right")
#: lateral mount offset of the arms (left at +y, right at -y), metres
MOUNT_Y = 0.26
#: nominal bag centre (x, y), world, metres, and its yaw (radians; 0: long side along x, near wall facing -y)
BAG_CENTER = np.array([0.25, -0.03])
BAG_YAW = 0.0
#: initial near-wall lean (radians) in D, and the two D' bands (sampled uniformly over their union): 25-35 deg settles
#: half closed (mouth ~6.4 cm of 11, rim 8.7 cm high), 60-80 deg folds the wall flat into the bag (mouth 3-6 cm, rim
#: 1.5-4 cm high). Leans of 40-55 deg are left out: there the wall's fall is chaotic (it may tip outwards and open the
#: bag, or keep sliding for over 1.5 s).
LEAN_SOURCE = np.deg2rad(62.0)
LEAN_TARGET = ((np.deg2rad(25.0), np.deg2rad(35.0)), (np.deg2rad(60.0), np.deg2rad(80.0)))
#: nominal banana position (x, y), world, metres, and chord heading (radians)
BANANA_XY = np.array([0.2, 0.15])
BANANA_YAW = 0.0
#: base yaw ``joint1`` of each arm at home (radians)
HOME_YAW = {"left": -0.6, "right": 0.6}
#: ``bag_open``: mouth width / bag width and near rim height / wall height
OPEN_WIDTH, OPEN_HEIGHT = 0.85, 0.8
#: largest base tilt of an upright bag, radians
MAX_TILT = np.deg2rad(20.0)
#: the grasp sites must end at least this high above the upright rim line (metres)
RETRACT_CLEARANCE = 0.04
#: scene camera (world, metres)
SCENE_EYE = (0.8, -0.05, 0.75)
SCENE_TARGET = (0.2, 0.0, 0.05)


def _sample_bands(rng: np.random.Generator, bands: tuple[tuple[float, float], ...]) -> float:
    """A value drawn uniformly over the union of disjoint intervals ``bands``."""
    widths = np.array([hi - lo for lo, hi in bands])
    u = rng.uniform(0.0, widths.sum())
    k = int(np.searchsorted(np.cumsum(widths), u, side="right"))
    k = min(k, len(bands) - 1)
    return float(bands[k][0] + u - (np.cumsum(widths)[k] - widths[k]))


def _subtasks() -> dict[str, tuple[SubtaskSpec, ...]]:
    right = (
        SubtaskSpec(name="grasp_rim", object_ref="bag", term_signal="right_grasped", term_offset_range=(2, 4),
                    num_interpolation_steps=10, action_noise=0.002, soft=True),
        SubtaskSpec(name="open_bag", object_ref="bag", term_signal="bag_open", term_offset_range=(0, 2),
                    num_interpolation_steps=4, action_noise=0.002, soft=True),
        SubtaskSpec(name="hold_open", object_ref="bag", term_signal="banana_in_bag", term_offset_range=(0, 2),
                    num_interpolation_steps=2, action_noise=0.001, soft=True, registration="rigid"),
        SubtaskSpec(name="release_rim", object_ref="bag", term_signal=None, num_interpolation_steps=4,
                    action_noise=0.002, soft=True, registration="rigid"),
    )
    left = (
        SubtaskSpec(name="grasp_banana", object_ref="banana", term_signal="left_ready", term_offset_range=(0, 2),
                    num_interpolation_steps=10, action_noise=0.002, soft=False),
        SubtaskSpec(name="place_banana", object_ref="bag", term_signal="banana_in_bag", term_offset_range=(0, 2),
                    num_interpolation_steps=8, action_noise=0.002, soft=True),
        SubtaskSpec(name="retract", object_ref="bag", term_signal=None, num_interpolation_steps=4,
                    action_noise=0.002, soft=True),
    )
    return {"left": left, "right": right}


@register_task("yam_bag")
class YamBagTask(ComposedTaskEnv):
    """Bimanual bag loading with two YAMs. Objects: ``"bag"`` (80 wall-vertex nodes), ``"banana"`` (11 rigid nodes).

    Cameras: ``"scene"``, ``"left_wrist"``, ``"right_wrist"``; ``"wrist"`` in ``cameras`` stands for both."""

    name = "yam_bag"
    integrator = "discrete"
    timestep = 0.0025
    max_episode_steps = 320
    #: 1 s: a leaning wall needs up to 1 s to fall and come to rest (vertices below 1 cm/s)
    settle_steps = 400
    task_spec = TaskSpec(arms=_subtasks(), constraints=(
        Sequential(("right", 1), ("left", 1)),
        Sequential(("left", 1), ("right", 3)),
    ))

    def __init__(self, bag: BagConfig | None = None, banana: BananaConfig | None = None, **kwargs) -> None:
        self._bag_config = bag or BagConfig()
        self._banana_config = banana or BananaConfig()
        super().__init__(**kwargs)
        self.bag: Bag = self._objects["bag"]
        self.banana: Banana = self._objects["banana"]
        self._was_open = False

    # --- parts ------------------------------------------------------------------------------------------------------
    def build_robots(self) -> list[RobotDescription]:
        return yam_pair(MOUNT_Y, HOME_YAW)

    def build_objects(self) -> list[SceneObject]:
        return [Bag("bag", self._bag_config), Banana("banana", self._banana_config)]

    def customize_spec(self, spec: mujoco.MjSpec) -> None:
        spec.option.solver = mujoco.mjtSolver.mjSOL_CG
        spec.option.tolerance = 1e-5
        aim_camera(spec, SCENE_EYE, SCENE_TARGET, fovy=50.0)

    # --- scene distribution -----------------------------------------------------------------------------------------
    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        if distribution == "source":
            center = BAG_CENTER + rng.uniform(-0.01, 0.01, size=2)
            yaw = BAG_YAW + rng.uniform(-np.deg2rad(3), np.deg2rad(3))
            lean = LEAN_SOURCE + rng.uniform(-np.deg2rad(2), np.deg2rad(2))
            xy = BANANA_XY + rng.uniform(-0.01, 0.01, size=2)
            byaw = BANANA_YAW + rng.uniform(-np.deg2rad(5), np.deg2rad(5))
        else:
            for _ in range(100):
                center = BAG_CENTER + rng.uniform(-0.05, 0.05, size=2)
                yaw = BAG_YAW + rng.uniform(-np.deg2rad(30), np.deg2rad(30))
                lean = _sample_bands(rng, LEAN_TARGET)
                xy = BANANA_XY + rng.uniform(-0.08, 0.08, size=2)
                byaw = BANANA_YAW + rng.uniform(-np.deg2rad(20), np.deg2rad(20))
                if not self._overlaps(center, yaw, xy, byaw, margin=0.03):
                    break
        self.bag.set_pose(self.data, center, yaw, lean)
        self.banana.set_pose(self.data, xy, byaw)
        self._was_open = False

    def _overlaps(self, center: np.ndarray, yaw: float, xy: np.ndarray, byaw: float, margin: float) -> bool:
        """Whether the banana's centre line (placed at ``xy``, ``byaw``) comes within ``margin`` metres of the bag's
        footprint (at ``center``, ``yaw``)."""
        c, s = np.cos(byaw), np.sin(byaw)
        line = self.banana.local_nodes[:9, :2] @ np.array([[c, s], [-s, c]]) + xy
        cy, sy = np.cos(yaw), np.sin(yaw)
        local = (line - center) @ np.array([[cy, -sy], [sy, cy]])
        r = float(self.banana.segment_radii().max()) + margin
        cfg = self.bag.config
        return bool(np.any((np.abs(local[:, 0]) <= cfg.length / 2 + r) & (np.abs(local[:, 1]) <= cfg.width / 2 + r)))

    # --- state: the "was the bag ever open" latch travels with saved states -----------------------------------------
    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        obs = super().step(action)
        self._was_open = self._was_open or self._bag_open()
        return obs

    def get_state(self) -> np.ndarray:
        return np.concatenate([super().get_state(), [float(self._was_open)]])

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=float)
        super().set_state(state[:-1])
        self._was_open = bool(state[-1])

    # --- task -------------------------------------------------------------------------------------------------------
    def _bag_open(self) -> bool:
        c = self.bag.config
        return (self.bag.mouth_width(self.data) >= OPEN_WIDTH * c.width
                and self.bag.near_rim_height(self.data) >= OPEN_HEIGHT * c.height
                and self.bag.vertex_speed(self.data, np.array([self.bag.near_rim_mid])) < 0.03)

    def _holds(self, arm: str, prefix: str) -> bool:
        body = self.attached_body(arm)
        return body is not None and body.startswith(prefix)

    def banana_in_bag(self) -> bool:
        """Released, centre over the floor (5 mm inside the outline) and below the upright rim line."""
        return (not self._holds("left", "banana") and not self._holds("right", "banana")
                and self.bag.contains(self.data, centre := self.banana.centre(self.data), margin=0.005)
                and self.bag.inside_near_wall(self.data, centre))

    def subtask_signals(self) -> dict[str, bool]:
        return {"right_grasped": self._holds("right", "bag_"), "bag_open": self._bag_open(),
                "left_grasped": (held := self._holds("left", "banana")), "left_ready": held and self._bag_open(),
                "banana_in_bag": self.banana_in_bag()}

    def _banana_speed(self) -> float:
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self.banana.body_id, vel, 0)
        return float(np.linalg.norm(vel[3:]))

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def failure_reason(self) -> str | None:
        bag_pose = self.bag.pose(self.data)
        if self.bag.tilt(self.data) > MAX_TILT or bag_pose[2, 3] > 0.01:
            return "bag_tipped"
        if not self.banana_in_bag():
            return "banana_not_in_bag" if self._was_open else "bag_not_opened"
        for arm in ARMS:
            if self.attached_body(arm) is not None:
                return f"{arm}_still_grasped"
            if self.gripper(arm) > 0.3 or self.gripper_closure(arm) > 0.5:
                return f"{arm}_gripper_closed"
            if any(any(self.finger_contacts(int(g), arm)) for g in self.banana.geom_ids):
                return f"{arm}_touches_banana"
            if float(self.eef_pose(arm)[2, 3]) < bag_pose[2, 3] + self.bag.config.rim_z + RETRACT_CLEARANCE:
                return f"{arm}_not_retracted"
        if self._banana_speed() > 0.05:
            return "banana_moving"
        return None

    def metadata(self) -> dict:
        meta = super().metadata()
        b, n = self.bag.config, self.banana.config
        meta.update({
            "bag": {"length": b.length, "width": b.width, "height": b.height, "vertices": self.bag.num_vertices,
                    "free_vertices": len(self.bag.free), "young": b.young, "thickness": b.thickness,
                    "wall_mass": b.wall_mass, "base_mass": b.base_mass, "selfcollide": "none"},
            "banana": {"arc_radius": n.arc_radius, "half_angle": n.half_angle, "radius": n.radius, "mass": n.mass},
            "open_width_ratio": OPEN_WIDTH, "open_height_ratio": OPEN_HEIGHT, "max_tilt_rad": float(MAX_TILT),
            "retract_clearance_m": RETRACT_CLEARANCE, "solver": "CG",
            "lean_target_rad": [[float(v) for v in band] for band in LEAN_TARGET]})
        return meta

    # --- scripted demonstrator --------------------------------------------------------------------------------------
    #: grasp-site height above a grasped rim vertex / the banana's frame origin, metres
    rim_grasp_height = 0.008
    banana_grasp_height = 0.008
    #: open rim position in the bag frame: this far outside the near wall's plane, and at this fraction of the wall
    open_out, open_height = 0.015, 0.95
    #: banana release: grasp-site height above the upright rim line, metres; height of the lifted banana's grasp site
    release_height = 0.045
    carry_height = 0.17

    def _natural_yaw(self, arm: str, xy: np.ndarray) -> float:
        """Down-pose yaw (radians) with the tool x axis pointing back at the arm's base (``joint6`` near 0)."""
        robot = next(r for r in self.robots if r.end_effectors[0].name == arm)
        away = np.asarray(xy, float) - np.asarray(robot.mount_pos[:2], float)
        return float(np.arctan2(away[1], away[0])) + np.pi

    def _rim_path(self, grasp_local: np.ndarray, steps: int) -> list[np.ndarray]:
        """Bag-frame positions (metres) of the grasped rim vertex from ``grasp_local`` to the open pose, swung about
        the near wall's bottom edge (angle and radius interpolated on a cosine profile; one step per position)."""
        c = self.bag.config
        pivot = np.array([-c.width / 2, c.floor_z])  # (y, z) of the bottom edge
        d0 = np.array([grasp_local[1], grasp_local[2]]) - pivot
        r0, a0 = float(np.hypot(*d0)), float(np.arctan2(d0[0], d0[1]))  # angle from upright, + inwards
        d1 = np.array([-self.open_out, self.open_height * c.height])
        r1, a1 = float(np.hypot(*d1)), float(np.arctan2(d1[0], d1[1]))
        out = []
        for k in range(1, steps + 1):
            s = 0.5 - 0.5 * np.cos(np.pi * k / steps)
            r, a = (1 - s) * r0 + s * r1, (1 - s) * a0 + s * a1
            x = (1 - s) * grasp_local[0]
            out.append(np.array([x, pivot[0] + r * np.sin(a), pivot[1] + r * np.cos(a)]))
        return out

    def make_demonstrator(self, seed: int = 0):
        """Both arms, open loop from the current scene (timings in control steps at 20 Hz).

        Right: above the near middle rim vertex (24), down (12), close (5), swing it open about the wall's bottom
        edge (30), hold (10 + the left arm's placing), open (5), up to 0.18 m and 4 cm back (16). Left: above the
        banana's middle (24), down (12), close (5), lift to ``carry_height`` (16), hold until the bag is open, carry to
        4 cm over the release point above the bag's centre with the chord along its long side (26), lower (10), open
        (6), wait (6), up to 0.18 m and 3 cm back (16). The gripper points straight down; the yaw at the grasps is the
        arm's natural one (the banana's: the one of its chord heading and its reverse nearer to it).
        """
        rng = np.random.default_rng(seed)
        d = self.data
        bag_pose = self.bag.pose(d)
        rot, origin = bag_pose[:3, :3], bag_pose[:3, 3]
        c = self.bag.config

        def world(local: np.ndarray) -> np.ndarray:
            return rot @ local + origin

        # right arm
        nodes = self.bag.nodes(d)
        g = nodes[self.bag.near_rim_mid] + np.array([0.0, 0.0, self.rim_grasp_height])
        ry = self._natural_yaw("right", g[:2]) + rng.uniform(-0.05, 0.05)
        lift = np.array([0.0, 0.0, self.rim_grasp_height])
        rim_local = self.bag.to_local(d, nodes[self.bag.near_rim_mid])
        right = [Segment(down_pose(g + [0, 0, 0.08], ry), 0.0, 24), Segment(down_pose(g, ry), 0.0, 12),
                 Segment(down_pose(g, ry), 1.0, 5)]
        path = [world(p) + lift for p in self._rim_path(rim_local, 30)]
        right += [Segment(down_pose(p, ry), 1.0, 1) for p in path]
        opened = down_pose(path[-1], ry)
        right.append(Segment(opened, 1.0, 10))
        t_open = sum(s.steps for s in right)

        # left arm
        b_pose = self.banana.pose(d)
        bpos = b_pose[:3, 3] + np.array([0.0, 0.0, self.banana_grasp_height])
        heading = float(np.arctan2(b_pose[1, 0], b_pose[0, 0]))
        nat = self._natural_yaw("left", bpos[:2])
        ly = heading if np.cos(heading - nat) >= 0 else heading + np.pi
        ly += rng.uniform(-0.05, 0.05)
        bag_heading = float(np.arctan2(rot[1, 0], rot[0, 0]))
        turn = (bag_heading - heading + np.pi / 2) % np.pi - np.pi / 2  # chord onto the bag's long side (mod pi)
        lifted = bpos.copy()
        lifted[2] = self.carry_height
        left = [Segment(down_pose(bpos + [0, 0, 0.08], ly), 0.0, 24), Segment(down_pose(bpos, ly), 0.0, 12),
                Segment(down_pose(bpos, ly), 1.0, 5), Segment(down_pose(lifted, ly), 1.0, 16)]
        wait = max(t_open - sum(s.steps for s in left), 0)
        if wait:  # hold the banana up until the bag is open
            left.append(Segment(down_pose(lifted, ly), 1.0, wait))
        # the banana's centre (not its frame origin) over the bag's centre
        offset = (self.banana.centre(d) - b_pose[:3, 3])[:2]
        cz, sz = np.cos(turn), np.sin(turn)
        offset = np.array([[cz, -sz], [sz, cz]]) @ offset
        top = world(np.array([0.0, 0.0, c.rim_z])) + np.array([0.0, 0.0, self.release_height])
        release = top.copy()
        release[:2] -= offset
        over = release + np.array([0.0, 0.0, 0.04])
        left += [Segment(down_pose(over, ly + turn), 1.0, 26), Segment(down_pose(release, ly + turn), 1.0, 10),
                 Segment(down_pose(release, ly + turn), 0.0, 6), Segment(down_pose(release, ly + turn), 0.0, 6)]
        up = release + rot @ np.array([0.0, 0.03, 0.0])  # up and back towards the left arm (far wall side)
        up[2] = self.carry_height + 0.01
        left.append(Segment(down_pose(up, ly + turn), 0.0, 16))
        t_placed = sum(s.steps for s in left[:-1])

        # the right arm holds the bag open until the banana is in, then lets go and retracts
        hold = max(t_placed - t_open + 4, 0)
        if hold:
            right.append(Segment(opened, 1.0, hold))
        back = path[-1] + rot @ np.array([0.0, -0.04, 0.0])
        back[2] = self.carry_height + 0.01
        right += [Segment(opened, 0.0, 5), Segment(down_pose(back, ry), 0.0, 16), Segment(down_pose(back, ry), 0.0, 6)]
        left.append(Segment(down_pose(up, ly + turn), 0.0, 6))
        return self.waypoint_script({"left": left, "right": right})
