"""``franka_towel``: fold a square towel in half along its diagonal with one Panda.

Scene: a 0.30 m towel (10 x 10 vertices, edge-length equality only, 80 g, flex radius 4 mm: an 8 mm thick slab) flat on
the table in front of the robot. The arm grasps the corner vertex ``(0, 9)`` (flat index 9), carries it on an arc over
the towel and lays it onto the opposite corner ``(9, 0)`` (flat index 90), releases and retracts. The towel creases
along its grid diagonal ``ix == iy`` (MuJoCo's triangle diagonals run that way, so the crease is sharp).

Grasp modes (``grasp_mode``):

* ``"attach"`` (default): on close, the vertex nearest the tool site (within 2 cm) is tied to the hand by an equality
  ``connect``; the robot never touches the cloth.
* ``"pinch"``: a physical friction grasp - only the finger pads collide with the towel. The tool goes down to the
  corner vertex (``pinch_lift`` 0: the finger meshes rest on the table, the pads reach its surface) and the fingers
  close over ~15 control steps, sliding on the table, until the cloth wedge between them is squeezed (pinching 3 mm or
  more above the table squeezed the corner out: towel not moved, 0/2 demos). Pad-towel contact (``pad_margin``,
  ``pad_solref``, ``pad_solimp``, set on the pad geoms and mixed by MuJoCo with the towel's ``solref 0.005 1``,
  ``solimp 0.95 0.99 0.0001``, equal solmix): margin 2 mm (contacts switch on before the cloth surface reaches a pad),
  solref (0.004 s, 1) (mixed: 4.5 ms, the towel's own stiffness; the Menagerie pads' 20 ms let the cloth sink 4.4 mm,
  more than its radius, and a vertex ended inside a pad), solimp (0.95, 0.99, 0.0001); friction max(pad 1.0, towel
  0.8) = 1.0, condim 3. Measured on the D demo (``benchmarks/towel_physics.py contact``): ~8 pad-towel contacts per
  held step (at least 1 per finger; MuJoCo makes one contact per pad box - towel triangle pair, so the count follows
  the pads' overlap with the corner triangles), no penetration (the margin holds the surface 0-2 mm off the pads),
  no vertex inside a pad box and none crossing behind a pad. Without the margin and with the stiffer solref the grasp
  slipped after ~18 steps (6 contacts).

Self-collision (``selfcollide``, default ``"auto"`` for this task only; the shared
:class:`~softmimicgen.sim.objects.cloth.TowelConfig` keeps ``"none"``): the folded layer rests on the lower one
(:meth:`FrankaTowelTask.layer_gap`: 8.0 mm = 2 x radius, smallest and median, against 0 - one plane - without).
Scripted fold, physics + IK + control, no cameras, simulated seconds per CPU second on a loaded 2-core VM: none 4.0,
auto (= sap for a 2D flex) 1.3, sap 1.2, bvh 1.1; narrow (all pairs) ~1.4 in an earlier run at another load - so on by
default (>= 1x real time on one core). It costs ~3x the physics of an episode after the fold (~2.7x more contacts).

Physics (``physics``, :data:`PHYSICS`): ``"fast"`` = CG solver at tolerance 1e-5, 2 ms step (the scripted demo's
mirror distances agree with Newton to 0.1 mm; 1.35x faster than ``"legacy"`` = Newton at 1e-8, the numbers before
issue 14); ``"step25"`` = the same at a 2.5 ms step (20 substeps); ``"fast_sleep"`` = ``"fast"`` with MuJoCo island
sleeping (the resting towel drops out of the solve before the grasp); ``"coarse"`` = Newton 1e-5 at 5 ms (2.3x
cheaper, but 14/20 instead of 20/20 generated attach attempts: not used). ``layer_friction=False`` gives the towel
``condim`` 1: towel-towel (self) contacts are frictionless, one constraint row instead of four (pyramidal cone),
while table and pad contacts keep condim 3 and their friction (MuJoCo takes the larger condim of a pair); the top
layer then slides on after the release, so the demonstrator drops the corner without overshoot
(``frictionless_overshoot`` 0; with the 3 cm the fold creased one diagonal off). Defaults by grasp mode: **attach
``"step25"`` with frictionless layers** (generation on D', 1 source, the same 20 attempts: 20/20 either way at 3.39
instead of 5.27 CPU s per attempt, 1.55x; frictionless alone 4.10, ``"fast_sleep"`` alone 4.67; layers still 8 mm
apart), **pinch ``"fast"`` with layer friction** (unchanged: a 2.5 ms step, Newton or a 5 ms step each broke the
scripted pinch fold on D seeds 0 / 5, and pinch generation was not remeasured with them).

Distributions (unchanged by issue 14):

* ``"source"`` (D): flat towel, centre (0.52, 0.0) +-1 cm, yaw +-3 deg, scale 1.
* ``"target"`` (D'): centre +-4 cm in x and y, yaw +-25 deg, towel scale 0.85-1.15 (side 0.255-0.345 m: the rest
  edge lengths in ``mjModel.flexedge_length0`` are rescaled at reset and the scale is part of ``get_state``), and an
  initial deformation: a straight ridge across a random grid axis at a random place (apex 0-2 cm high, width 0.1-0.2
  of the side, apex at 0.25-0.75 of the side; an exact isometric bend, so the footprint shrinks by up to ~1 cm) that
  settles for 0.3 s before the episode starts (an edge-only towel keeps a low ridge standing).

Success (checked at the final step), in this order (``failure_reason``): mean distance between mirrored vertex pairs
``(ix, iy)`` / ``(iy, ix)`` below ``fold_threshold`` (default 0.02 m; a clean fold gives ~1 mm without self-collision,
~9 mm with it - the layer thickness; a fold that creased one diagonal off gives >= 3.8 cm): ``not_folded``; the towel
released (attach: no vertex tied; pinch: not both pads on the towel with the gripper closed): ``still_grasped``; no
towel vertex within ``release_clearance`` (default 0.02 m) of a finger pad box, measured from the vertex sphere
surface (:meth:`FrankaTowelTask.pad_clearance`; a released fold leaves ~14 cm): ``stuck_to_finger``; every vertex
below 3 cm: ``towel_not_flat``; the tool at least 5 cm above the highest vertex: ``gripper_not_away``; every vertex
slower than 5 cm/s: ``towel_moving``.

Measured (issue 14, defaults, ``benchmarks/towel_physics.py``; 1 source demo, ``soft``): generation on D' attach
20/20 (first 20 attempts; before: 20/20 of the documented 57/60), pinch 29/30 (1 ``grasp_missed``). Scripted pinch
demos in D: 7/20 - the open-loop demonstrator misses the corner when its yaw noise exceeds ~0.04 rad or lays it one
diagonal too far (crease k = -1); recording keeps only successful demos. CPU per generated attempt (attach): 5.3-5.9 s
with CG at 2 ms and layer friction, 3.4-4.1 s with the attach defaults (2.5 ms, frictionless layers), against
2.4-2.6 s before issue 14 (self-collision ~3x; CG and the shorter demonstrator alone make it 1.9x faster).

Failing fast: :meth:`FrankaTowelTask.is_grasping` reports the grasp to the generator's grasp monitor in both modes
(pinch: None while the fingers still move faster than ``finger_settle_speed``, then whether both pads touch the
towel), so a pinch that closed on nothing or lost the towel ends the attempt at once.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from ..controllers.waypoints import Segment, down_pose
from ..franka_task import FrankaTaskEnv
from ..objects.cloth import Towel, TowelConfig, diagonal_mirror_pairs, fold_corners, grid_lines_subset
from ..registry import register_task
from ..spec import SubtaskSpec, TaskSpec

TOWEL_CENTER = np.array([0.52, 0.0])
FINGER_BODIES = ("panda/left_finger", "panda/right_finger")
FINGER_JOINTS = ("panda/finger_joint1", "panda/finger_joint2")
#: physics settings by ``physics`` name: (solver, tolerance, timestep s, island sleeping)
PHYSICS = {"legacy": (mujoco.mjtSolver.mjSOL_NEWTON, 1e-8, 0.002, False),
           "fast": (mujoco.mjtSolver.mjSOL_CG, 1e-5, 0.002, False),
           "fast_sleep": (mujoco.mjtSolver.mjSOL_CG, 1e-5, 0.002, True),
           "step25": (mujoco.mjtSolver.mjSOL_CG, 1e-5, 0.0025, False),
           "coarse": (mujoco.mjtSolver.mjSOL_NEWTON, 1e-5, 0.005, False)}


@register_task("franka_towel")
class FrankaTowelTask(FrankaTaskEnv):
    """Diagonal towel fold. Objects: ``"towel"`` (100 nodes, flat grid index ``ix * 10 + iy``)."""

    name = "franka_towel"
    integrator = "implicitfast"
    max_episode_steps = 200
    settle_steps = 50
    task_spec = TaskSpec(arms={"arm": (
        SubtaskSpec(name="grasp_corner", object_ref="towel", term_signal="grasped", term_offset_range=(2, 4),
                    num_interpolation_steps=10, action_noise=0.003, soft=True),
        SubtaskSpec(name="fold_and_release", object_ref="towel", term_signal=None, num_interpolation_steps=6,
                    action_noise=0.003, soft=True),
    )})

    #: finger joint speed (m/s) above which a pinch grasp is still closing (``is_grasping`` returns None)
    finger_settle_speed = 0.01

    def __init__(self, fold_threshold: float = 0.02, towel: TowelConfig | None = None,
                 target_scale_range: tuple[float, float] = (0.85, 1.15), selfcollide: str | None = "auto",
                 physics: str | None = None, release_clearance: float = 0.02, layer_friction: bool | None = None,
                 **kwargs) -> None:
        """``physics`` and ``layer_friction`` default by grasp mode (see the module doc): attach ``"step25"`` with
        frictionless layers, pinch ``"fast"`` with friction between the layers."""
        pinch = (kwargs.get("grasp_mode") or self.default_grasp_mode) == "pinch"
        physics = physics or ("fast" if pinch else "step25")
        if physics not in PHYSICS:
            raise ValueError(f"physics must be one of {sorted(PHYSICS)}, got {physics!r}")
        self.layer_friction = pinch if layer_friction is None else bool(layer_friction)
        self.fold_threshold = float(fold_threshold)
        self.target_scale_range = (float(target_scale_range[0]), float(target_scale_range[1]))
        self.physics = physics
        self.timestep, self.sleep = PHYSICS[physics][2:]
        self.settle_steps = int(round(0.1 / self.timestep))  # 0.1 s of settling after every reset
        self.release_clearance = float(release_clearance)
        config = towel or TowelConfig()
        if selfcollide is not None:
            config = dataclasses.replace(config, selfcollide=selfcollide)
        self._towel_config = config
        super().__init__(**kwargs)
        self.towel: Towel = self._objects["towel"]
        n = self.towel.count
        self.mirror_pairs = diagonal_mirror_pairs(n)
        self.grasp_corner, self.target_corner = fold_corners(n)
        #: nodes flattened into observation.environment_state: every other grid line, borders included (36 nodes)
        self.env_node_indices = grid_lines_subset(n, stride=2)
        m = self.model
        fingers = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in FINGER_BODIES}
        self._pad_boxes = [g for g in range(m.ngeom) if m.geom_bodyid[g] in fingers and m.geom_contype[g]
                           and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
        self._finger_dofs = np.array([m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
                                      for j in FINGER_JOINTS])

    def build_objects(self) -> list:
        return [Towel("towel", self._towel_config)]

    #: pinch-mode contact of the finger pads with the towel (see the module doc): margin (m), solref (time constant s,
    #: damping ratio), solimp; MuJoCo mixes them with the towel's own contact settings (equal solmix: the mean)
    pad_margin = 0.002
    pad_solref = (0.004, 1.0)
    pad_solimp = (0.95, 0.99, 0.0001)

    def customize_spec(self, spec: mujoco.MjSpec) -> None:
        solver, tolerance = PHYSICS[self.physics][:2]
        spec.option.solver = solver
        spec.option.tolerance = tolerance
        if not self.layer_friction:
            # towel condim 1: towel-towel (self) contacts frictionless, 1 constraint row instead of 4; MuJoCo takes the
            # larger condim of a pair, so table and pad contacts keep condim 3 and their friction
            spec.flex("towel").condim = 1
        if self.grasp_mode != "pinch":
            return
        for name in FINGER_BODIES:
            for g in spec.body(name).geoms:
                if g.contype or g.conaffinity:
                    g.margin = self.pad_margin
                    g.solref = list(self.pad_solref)
                    g.solimp = [*self.pad_solimp, 0.5, 2.0]

    # --- scene distribution -----------------------------------------------------------------------------------------
    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        towel = self._objects["towel"]
        if distribution == "source":
            center = TOWEL_CENTER + rng.uniform(-0.01, 0.01, size=2)
            yaw = rng.uniform(-np.deg2rad(3), np.deg2rad(3))
            towel.set_scale(1.0)
            towel.set_vertices(self.data, towel.flat(center, yaw))
            return
        center = TOWEL_CENTER + rng.uniform(-0.04, 0.04, size=2)
        yaw = rng.uniform(-np.deg2rad(25), np.deg2rad(25))
        scale = rng.uniform(*self.target_scale_range)
        towel.set_scale(scale)
        pts = towel.tented(center, yaw, height=rng.uniform(0.0, 0.02), position=rng.uniform(0.25, 0.75),
                           width=rng.uniform(0.1, 0.2), axis=int(rng.integers(2)), scale=scale)
        towel.set_vertices(self.data, pts)
        # let the ridge sag for 0.3 s before the base class settles
        mujoco.mj_step(self.model, self.data, nstep=int(round(0.3 / self.timestep)))


    # --- task -------------------------------------------------------------------------------------------------------
    def environment_nodes(self) -> np.ndarray:
        return self.towel.nodes(self.data)[self.env_node_indices]

    def mirror_distance(self) -> float:
        """Mean distance between mirrored vertex pairs across the fold line, metres."""
        nodes = self.towel.nodes(self.data)
        return float(np.linalg.norm(nodes[self.mirror_pairs[:, 0]] - nodes[self.mirror_pairs[:, 1]], axis=1).mean())

    def layer_gap(self) -> tuple[float, float]:
        """(smallest, median) height of the folded top layer above the bottom layer, metres (nan when no top vertex
        lies over the bottom layer).

        Top layer: vertices ``(ix, iy)`` with ``iy >= ix + 2`` (off the crease). Each is located over a
        bottom-layer triangle (grid squares with ``iy + 1 <= ix``, split along MuJoCo's diagonal) in the table plane
        and its height is measured along that triangle's upward normal between vertex centres. Negative = the top
        layer passed through the bottom one; ~0 = the layers lie in one plane (no self-collision); ~``2 * radius``
        = resting on each other."""
        n = self.towel.count
        g = self.towel.nodes(self.data).reshape(n, n, 3)
        tris = []
        for ix in range(n - 1):
            for iy in range(ix):
                a, b, c, e = g[ix, iy], g[ix + 1, iy], g[ix + 1, iy + 1], g[ix, iy + 1]
                tris += [(a, b, c), (a, c, e)]
        tri = np.array(tris)  # (T, 3 corners, 3)
        v0, v1 = tri[:, 1, :2] - tri[:, 0, :2], tri[:, 2, :2] - tri[:, 0, :2]
        den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal *= (np.sign(normal[:, 2]) / np.maximum(np.linalg.norm(normal, axis=1), 1e-12))[:, None]
        heights = []
        for ix in range(n):
            for iy in range(ix + 2, n):
                p = g[ix, iy]
                v2 = p[:2] - tri[:, 0, :2]
                with np.errstate(divide="ignore", invalid="ignore"):
                    u = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
                    w = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
                hit = np.flatnonzero((u >= 0) & (w >= 0) & (u + w <= 1))
                if len(hit):
                    t = hit[0]
                    heights.append(float((p - tri[t, 0]) @ normal[t]))
        if not heights:
            return float("nan"), float("nan")
        return float(min(heights)), float(np.median(heights))

    def pad_clearance(self) -> float:
        """Smallest distance between the towel surface (vertex spheres of the flex ``radius``) and the finger pad
        boxes (the finger geoms that touch the towel in pinch mode), metres; negative when a vertex is inside."""
        d, m = self.data, self.model
        nodes = self.towel.nodes(d)
        best = np.inf
        for g in self._pad_boxes:
            local = (nodes - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)
            excess = np.abs(local) - m.geom_size[g]
            outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1)
            inside = np.minimum(excess.max(axis=1), 0.0)
            best = min(best, float((outside + inside).min()))
        return best - self.towel.config.radius

    def is_grasping(self, arm: str = "arm") -> bool | None:
        """Attach mode: a towel vertex is tied to the hand. Pinch mode: both pads touch the towel while the gripper
        is commanded closed, or None while the fingers are still moving (faster than ``finger_settle_speed``), so
        the generator's grasp monitor fails an attempt only once the fingers have closed on nothing."""
        if self.attach is not None:
            return super().is_grasping(arm)
        if float(np.abs(self.data.qvel[self._finger_dofs]).max()) > self.finger_settle_speed:
            return None
        return self._grasped()

    def _grasped(self) -> bool:
        if self.attach is not None:
            body = self.attached_body()
            return body is not None and body.startswith("towel_")
        return all(self.finger_flex_contacts(self.towel.flex_id)) and self.gripper() > 0.5

    def subtask_signals(self) -> dict[str, bool]:
        nodes = self.towel.nodes(self.data)
        a, b = nodes[self.grasp_corner], nodes[self.target_corner]
        return {"grasped": self._grasped(),
                "corner_on_target": bool(np.linalg.norm(a[:2] - b[:2]) < 0.03 and a[2] < 0.03),
                "folded": self.mirror_distance() < self.fold_threshold}

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def failure_reason(self) -> str | None:
        nodes = self.towel.nodes(self.data)
        if self.mirror_distance() >= self.fold_threshold:
            return "not_folded"
        if self._grasped():
            return "still_grasped"
        if self.pad_clearance() < self.release_clearance:
            return "stuck_to_finger"
        if nodes[:, 2].max() > 0.03:
            return "towel_not_flat"
        if self.eef_pose()[2, 3] < nodes[:, 2].max() + 0.05:
            return "gripper_not_away"
        if self.towel.vertex_speed(self.data) > 0.05:
            return "towel_moving"
        return None

    def metadata(self) -> dict:
        meta = super().metadata()
        c = self.towel.config
        meta.update({"fold_threshold_m": self.fold_threshold, "fold": "diagonal, corner 9 onto corner 90",
                     "target_scale_range": list(self.target_scale_range),
                     "towel": {"count": c.count, "size": c.size, "mass": c.mass, "radius": c.radius,
                               "selfcollide": c.selfcollide, "bending": c.bending},
                     "env_node_indices": self.env_node_indices.tolist(), "physics": self.physics,
                     "release_clearance_m": self.release_clearance,
                     "pad_contact": {"margin": self.pad_margin, "solref": list(self.pad_solref),
                                     "solimp": list(self.pad_solimp)} if self.grasp_mode == "pinch" else None})
        if not self.layer_friction:  # only then: metadata of the default settings stays as before
            meta["layer_friction"] = False
        return meta

    # --- scripted demonstrator --------------------------------------------------------------------------------------
    #: apex of the carry arc above the grasp height, as a fraction of the grasp-corner-to-drop-point distance
    #: (0.4 of ~0.49 m = ~0.19 m for the 0.30 m towel: under the flap's reach, half the diagonal, 0.21 m)
    arc_height_ratio = 0.4
    #: drop point beyond corner 90 along the diagonal, metres (the corner springs back ~2 cm on release)
    overshoot = 0.065
    #: control steps (1/20 s) of the demonstrator's phases: to 8 cm above the corner, down to it, retract 15 cm
    #: after the release, hold
    approach_steps = 16
    descend_steps = 10
    retract_steps = 8
    hold_steps = 4
    #: arc and overshoot when the fold lands on a layer (self-collision) or is pinched
    layered_arc_height_ratio = 0.3
    layered_overshoot = 0.03
    #: overshoot when the layers are frictionless (``layer_friction=False``): the top layer slides on, so the 3 cm
    #: creased one diagonal off (D', seeds 0-1: mirror 50 mm); 0 folds them (8 mm)
    frictionless_overshoot = 0.0
    #: tool height above the grasped corner vertex when pinching, metres
    pinch_lift = 0.0
    pinch_close_steps = 12
    pinch_release_steps = 6

    def make_demonstrator(self, seed: int = 0):
        """Grasp corner 9, carry it on an arc (apex ``arc_height_ratio`` x the carry distance) to ``overshoot``
        beyond corner 90 along the diagonal, lower, release, retract 15 cm and hold. Open loop from the current scene.

        Why these two numbers (they matter for generation, not for D): the towel only creases along the grid
        diagonals ``iy - ix = k``, and where the crease forms is set by where the corner ends after release (the
        crease is the perpendicular bisector of the corner's start and end), so the corner has to land within about
        +-2 cm x scale of corner 90 or the fold snaps one diagonal off (mirror distance >= 4 cm, ``not_folded``).
        A generated demo is this trajectory warped by a TPS fitted to a *flat* towel: it scales the carry in the
        table plane with the D' towel scale (0.85-1.15) but leaves heights unscaled (the registration pins the z
        axis; flat nodes say nothing about it). So the arc has to suit every towel scale at once:

        * too high (the former apex of 0.5 x distance, ~0.23 m, above the 0.18 m reach of a 0.85 towel's flap):
          the small towel's crease corners 0 and 99 are lifted and dragged ~4 cm towards the drop point and the top
          layer lands one diagonal past the far edge (k = -1; every D' towel below scale ~0.96 failed this way);
        * too low (or too little overshoot): the large towel's flap is slack, lands short and creases at k = +1.

        0.4 / 6.5 cm folds both ends of the scale range (96 of 100 generated attempts from four different source
        demos; the misses are towels below scale 0.89). The window is narrow: ratio 0.42-0.45, or 0.4 with an 8 cm
        overshoot, fails small towels; 0.38-0.39, 0.34-0.36 or 0.4 with 5 cm fails large ones. That tuning holds for
        attach without self-collision only. When the top layer lands on the bottom one (self-collision, the default)
        or the pads hold the corner (pinch: the towel is dragged ~8 cm at the apex instead of ~5), the 0.4 / 6.5 cm
        arc creased one diagonal past the far edge (k = -1) in D (attach + self-collision 0/2, pinch 0/2), so those
        folds use ``layered_arc_height_ratio`` 0.3 and ``layered_overshoot`` 3 cm (D: 2/2 each; 0.35 / 5 cm: 0/2 and
        1/2). Pinch closes for ``pinch_close_steps`` (the fingers take ~15 steps) and opens for
        ``pinch_release_steps`` before the retract."""
        rng = np.random.default_rng(seed)
        nodes = self.towel.nodes(self.data)
        a, b = nodes[self.grasp_corner], nodes[self.target_corner]
        diag = (b[:2] - a[:2]) / np.linalg.norm(b[:2] - a[:2])
        yaw = float(np.arctan2(diag[1], diag[0])) + rng.uniform(-0.05, 0.05)  # fingers across the diagonal
        if self.grasp_mode == "pinch":
            lift, close, release = self.pinch_lift, self.pinch_close_steps, self.pinch_release_steps
        else:
            lift, close, release = 0.004, 4, 6
        if self.grasp_mode == "attach" and self.towel.config.selfcollide == "none":
            ratio, overshoot = self.arc_height_ratio, self.overshoot
        else:
            ratio, overshoot = self.layered_arc_height_ratio, self.layered_overshoot
            if not self.layer_friction:
                overshoot = self.frictionless_overshoot
        z0 = a[2] + lift
        dest = b[:2] + overshoot * diag
        dist = float(np.linalg.norm(dest - a[:2]))
        point = lambda xy, z: down_pose(np.array([xy[0], xy[1], z]), yaw)  # noqa: E731

        segs = [Segment(point(a[:2], z0 + 0.08), 0.0, self.approach_steps),
                Segment(point(a[:2], z0), 0.0, self.descend_steps),
                Segment(point(a[:2], z0), 1.0, close)]
        n_arc = 50
        for k in range(1, n_arc + 1):
            u = 0.5 - 0.5 * np.cos(np.pi * k / n_arc)
            xy = (1 - u) * a[:2] + u * dest
            z = z0 + ratio * dist * np.sin(np.pi * u) + 0.015 * u
            segs.append(Segment(point(xy, z), 1.0, 1))
        segs += [Segment(point(dest, z0 + 0.006), 1.0, 8), Segment(point(dest, z0 + 0.006), 0.0, release),
                 Segment(point(dest, 0.16), 0.0, self.retract_steps), Segment(point(dest, 0.16), 0.0, self.hold_steps)]
        return self.waypoint_script(segs)
