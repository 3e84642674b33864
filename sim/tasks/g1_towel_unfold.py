"""``g1_towel_unfold``: the Unitree G1 takes a crumpled towel by two corners with both Dex3 hands, pulls it open and
lays it flat on the table.

Scene (world frame, metres, table top at z = 0): the G1 upper body (:func:`~softmimicgen.sim.robots.g1.g1_robot`,
pelvis at ``(-0.25, 0, -0.05)``, facing +x) at the table; a towel (:class:`~softmimicgen.sim.objects.cloth.Towel`:
``TOWEL`` = 10 x 10 vertices, 0.22 m, 50 g, edge-length equality only, radius 4 mm, no self-collision) in front of it.
Grid axis ``ix`` points away from the robot in the flat reference, so the towel's near edge is ``ix = 0``: the right
hand takes corner ``(0, 0)`` (flat index 0), the left hand corner ``(0, 9)`` (flat index 9).

The crumple (``reset``): the flat towel (centre, yaw) is folded along grid lines (:func:`grid_fold` - each fold
reflects the part of the towel beyond the line over it and lifts it one layer, 9 mm), gets three smooth random bumps
(up to 1 cm in D, 2.5 cm in D') and settles for 0.6 s in a scratch copy of the scene (~0.4 s of wall time per reset
on a loaded 2-core machine; not cached, as it is cheap against a 10 s episode). The
corners the hands take are never folded across the towel's midline (folds run over the far part and the corners), so
the left corner stays left of the right one; no fold moves the near strip (rows 0-2: the far part may land on top of
it or beyond it), which holds the registration nodes (:meth:`G1TowelUnfoldTask.object_nodes`).

The demonstrator: both hands come down over their corners, pinch (the ``pinch`` synergy, ramped over 0.3 s:
attach-on-close on the command closure), lift the corners straight up 0.33 m so the towel hangs open from its near
edge (folds fall out: the towel does not collide with itself; a shake drops a fold balanced upright), hold it over
``LAY_START_X`` and lay it forward - down and away, the free edge touching first and the hands pulling the rest out
flat behind them - to ``LAY_START_X + side``, open (ramped), and retract up and back. The towel ends upside down with
its held edge away from the robot. The unfold subtasks of the two arms come from one source
episode and are replayed in the world frame (``Coordination(..., scheme="replay")``, object ``"table"``: a fixed
frame): where the towel is laid does not depend on how it was crumpled.

Distributions:

* ``"source"`` (D): mild crumples - the far third folded back over (along grid line ix = 6), bumps up to 1 cm;
  centre ``TOWEL_CENTER`` +- 1 cm, yaw +- 3 deg.
* ``"target"`` (D'): stronger crumples - one or two far corners folded in (2-4 vertices), then the far part folded back
  over the near part (along grid line ix = 4, 5 or 6 of 0-9), bumps up to 2.5 cm;
  centre +- 5 cm in x and y, yaw +- 30 deg.

Success (checked at the final step): the towel's covered area (the union of its triangles projected on the table,
rasterised at 4 mm) at least ``coverage_threshold`` (default 0.8) of the flat towel's; flat: every vertex below
``flat_height`` (default 0.03 m) and at least ``flat_fraction`` (default 0.9) of them within ``LOW`` (1 cm) of the
table (an edge-only towel keeps low wrinkles of 2-3 cm near its free edge; a fold left on top fails); both hands
open (command closure <= 0.3) with nothing attached; both palm sites retracted at least ``RETRACT_HEIGHT`` (0.10 m)
above the table and 5 cm above the highest vertex. A crumpled towel covers 36-65 % (D') or ~65 % (D); a laid-out
towel covers 88-99 %.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from ..cameras import aim_camera
from ..controllers.waypoints import Segment
from ..objects.base import SceneObject
from ..objects.cloth import Towel, TowelConfig, grid_index
from ..registry import register_task
from ..robots.base import RobotDescription
from ..robots.g1 import g1_robot, hand_synergy
from ..spec import Coordination, SubtaskSpec, TaskSpec
from ..task import ComposedTaskEnv
from .g1_teddy import _palm_down

ARMS = ("left", "right")
#: the towel: 10 x 10 vertices, 0.22 m side, 50 g, edge-only (fast; folds settle without bending stiffness)
TOWEL = TowelConfig(count=10, size=0.22, mass=0.05, radius=0.004, selfcollide="none", friction=0.8,
                    rgba=(0.25, 0.55, 0.8, 1.0))
#: nominal towel centre (x, y), world, metres
TOWEL_CENTER = np.array([0.10, 0.0])
#: where the hanging towel is held (x, metres; its free edge lands there and the held edge a towel's length further),
#: how high the corners are carried and where the hands open (palm-site heights, metres)
LAY_START_X, LIFT_HEIGHT, RELEASE_HEIGHT = 0.0, 0.33, 0.05
#: attach-on-close: command-closure thresholds (0 open .. 1 closed; the pinch synergy is 0.75) and capture radius (m)
ATTACH_CLOSE, ATTACH_OPEN, ATTACH_RADIUS = 0.5, 0.3, 0.045
#: palm-site height over a corner at the pinch (metres): the pinch point of the fingertips is ~3 cm below the site
PINCH_HEIGHT = 0.028
#: how far the hanging towel is lowered before the lay (its free edge comes to rest on the table), metres
TOUCH_DROP, TOUCH_BACK = 0.06, 0.0
#: the hands hold the corners this fraction of the towel side apart
SPREAD = 1.02
#: amplitude of the shake that drops hanging folds (metres)
SHAKE = 0.04
#: a vertex this close to the table (metres; the flat towel's vertices sit at its 4 mm radius) counts as lying flat
LOW = 0.01
#: the palm sites must end at least this high above the table (metres)
RETRACT_HEIGHT = 0.10
#: grid rows (from the near edge) whose vertices are the towel's registration nodes
REG_ROWS = 3
#: one fold's layer lift (metres): two flex radii plus a millimetre
LAYER = 0.009
#: scene camera (world, metres)
SCENE_EYE, SCENE_TARGET = (0.62, -0.38, 0.55), (0.05, 0.0, 0.06)


class TableFrame(SceneObject):
    """A fixed frame on the table (the world frame at the table top): the object of subtasks replayed in the world.
    ``nodes``: four fixed points (4, 3), metres. Adds nothing to the model."""

    soft = False

    def __init__(self, name: str = "table") -> None:
        self.name = name
        self._nodes = np.array([[0.0, -0.1, 0.0], [0.0, 0.1, 0.0], [0.2, -0.1, 0.0], [0.2, 0.1, 0.0]])

    def bind(self, model: mujoco.MjModel) -> None:
        pass

    def nodes(self, data: mujoco.MjData) -> np.ndarray:
        return self._nodes.copy()

    def pose(self, data: mujoco.MjData) -> np.ndarray:
        return np.eye(4)


def grid_fold(u: np.ndarray, v: np.ndarray, lift: np.ndarray, kind: str, where, cut: float = 1.0,
              count: int = 10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fold a towel given by grid coordinates ``(u, v)`` (vertex units, flat index order) along a line of its grid:
    ``kind="x"`` folds every vertex with ``u > where`` back over the line ``u = where``; ``kind="corner"`` folds the
    corner ``where = (cu, cv)`` (each 0 or ``count - 1``) over the 45-degree line ``cut`` vertices in from it along
    both axes. Every grid edge keeps its length. MuJoCo's triangles are split along ``(u, v)-(u+1, v+1)``: a crease
    along that direction (``kind="x"``, corners ``(n-1, 0)`` and ``(0, n-1)``) keeps every edge's length (an exact
    isometry); a crease across it (corners ``(0, 0)``, ``(n-1, n-1)``) folds the diagonals crossing it onto
    themselves, which the settle opens up again (a rounded crease). Folded vertices are lifted one layer
    (``LAYER`` metres) above the highest vertex."""
    u, v, lift = u.copy(), v.copy(), lift.copy()
    if kind == "x":
        moved = u > where
        u[moved] = 2.0 * where - u[moved]
    else:
        su = 1.0 if where[0] == 0 else -1.0  # direction from the corner inwards
        sv = 1.0 if where[1] == 0 else -1.0
        a, b = su * (u - where[0]), sv * (v - where[1])  # distances in from the corner along both axes
        moved = a + b < cut
        a2, b2 = cut - b[moved], cut - a[moved]
        u[moved], v[moved] = where[0] + su * a2, where[1] + sv * b2
    if moved.any():
        lift[moved] = lift.max() + LAYER
    return u, v, lift


def covered_area(points: np.ndarray, triangles: np.ndarray, cell: float = 0.004) -> float:
    """Area (m^2) of the union of triangles projected on the table, rasterised on a ``cell``-metre grid."""
    xy = np.asarray(points, float)[:, :2]
    lo = xy.min(axis=0) - cell
    shape = np.ceil((xy.max(axis=0) + cell - lo) / cell).astype(int) + 1
    covered = np.zeros(shape, dtype=bool)
    for tri in triangles:
        a, b, c = xy[tri]
        tlo = np.floor((np.minimum(np.minimum(a, b), c) - lo) / cell).astype(int)
        thi = np.ceil((np.maximum(np.maximum(a, b), c) - lo) / cell).astype(int)
        gx, gy = np.meshgrid(np.arange(tlo[0], thi[0] + 1), np.arange(tlo[1], thi[1] + 1), indexing="ij")
        p = np.stack([gx, gy], axis=-1) * cell + lo
        v0, v1, v2 = b - a, c - a, p - a
        den = v0[0] * v1[1] - v1[0] * v0[1]
        if abs(den) < 1e-12:
            continue
        u = (v2[..., 0] * v1[1] - v1[0] * v2[..., 1]) / den
        v = (v0[0] * v2[..., 1] - v2[..., 0] * v0[1]) / den
        inside = (u >= 0) & (v >= 0) & (u + v <= 1)
        covered[gx[inside], gy[inside]] = True
    return float(covered.sum()) * cell * cell


def grid_triangles(count: int) -> np.ndarray:
    """The towel grid's triangles (flat vertex indices), split along the ``(ix, iy)-(ix+1, iy+1)`` diagonals."""
    tris = []
    for ix in range(count - 1):
        for iy in range(count - 1):
            a, b = grid_index(ix, iy, count), grid_index(ix + 1, iy, count)
            c, d = grid_index(ix + 1, iy + 1, count), grid_index(ix, iy + 1, count)
            tris += [(a, b, c), (a, c, d)]
    return np.asarray(tris, dtype=np.int64)


def _subtasks(arm: str) -> tuple[SubtaskSpec, ...]:
    return (
        SubtaskSpec(name="grasp_corner", object_ref="towel", term_signal=f"{arm}_grasped", term_offset_range=(2, 4),
                    num_interpolation_steps=10, action_noise=0.002, soft=True),
        SubtaskSpec(name="unfold_and_lay", object_ref="table", term_signal=None, num_interpolation_steps=8,
                    action_noise=0.002, soft=False),
    )


@register_task("g1_towel_unfold")
class G1TowelUnfoldTask(ComposedTaskEnv):
    """Unfold a crumpled towel with both G1 hands. Objects: ``"towel"`` (registration nodes: the 30 vertices of rows
    ``ix = 0..2``, flat grid index ``ix * 10 + iy``; ``observation.environment_state``: all 100), ``"table"`` (a fixed
    frame)."""

    name = "g1_towel_unfold"
    integrator = "implicitfast"
    timestep = 0.002
    max_episode_steps = 240
    settle_steps = 60
    home_noise = 0.01
    ik_settings: dict[str, Any] = {"uniform_step": True, "lm_damping": 0.3}
    task_spec = TaskSpec(arms={arm: _subtasks(arm) for arm in ARMS},
                         constraints=(Coordination(("left", 1), ("right", 1), scheme="replay"),))

    def __init__(self, cameras: tuple[str, ...] = ("scene", "left_wrist", "right_wrist"),
                 coverage_threshold: float = 0.8, flat_height: float = 0.03, flat_fraction: float = 0.9,
                 **kwargs) -> None:
        # the CLI asks for ("scene", "wrist"): both hands' wrist cameras
        cams: list[str] = []
        for c in cameras:
            cams += ["left_wrist", "right_wrist"] if c == "wrist" else [c]
        self.coverage_threshold = float(coverage_threshold)
        self.flat_height = float(flat_height)
        self.flat_fraction = float(flat_fraction)
        kwargs.setdefault("attach_radius", ATTACH_RADIUS)
        super().__init__(cameras=tuple(cams), **kwargs)
        self.towel: Towel = self._objects["towel"]
        n = self.towel.count
        for e in self.eefs.values():
            if e.attach is not None:
                e.attach.close_threshold, e.attach.open_threshold = ATTACH_CLOSE, ATTACH_OPEN
        #: per arm: the corner it takes (flat index)
        self.corners = {"right": grid_index(0, 0, n), "left": grid_index(0, n - 1, n)}
        self.triangles = grid_triangles(n)
        self.reg_node_indices = np.arange(REG_ROWS * n)
        self.flat_area = covered_area(self.towel.flat(np.zeros(2), 0.0), self.triangles)
        self._scratch = mujoco.MjData(self.model)

    # --- parts ------------------------------------------------------------------------------------------------------
    def build_robots(self) -> list[RobotDescription]:
        return [g1_robot()]

    def build_objects(self) -> list[SceneObject]:
        return [Towel("towel", TOWEL), TableFrame("table")]

    def attach_candidates(self) -> tuple[list[str], list[str]]:
        n = TOWEL.count
        names = [f"towel_{grid_index(0, 0, n)}", f"towel_{grid_index(0, n - 1, n)}"]
        return names, ["connect"] * len(names)

    def customize_spec(self, spec: mujoco.MjSpec) -> None:
        aim_camera(spec, SCENE_EYE, SCENE_TARGET, fovy=50.0)

    # --- scene distribution -----------------------------------------------------------------------------------------
    def crumpled(self, rng: np.random.Generator, distribution: str) -> np.ndarray:
        """Vertex positions (N, 3; world, metres) of a crumpled towel before it settles (see the module doc)."""
        towel = self.towel
        n, sp = towel.count, towel.spacing
        if distribution == "source":
            center = TOWEL_CENTER + rng.uniform(-0.01, 0.01, size=2)
            yaw = rng.uniform(-np.deg2rad(3), np.deg2rad(3))
            far = n - 4
            corners, cuts = [], []
            bump = 0.01
        else:
            center = TOWEL_CENTER + rng.uniform(-0.05, 0.05, size=2)
            yaw = rng.uniform(-np.deg2rad(30), np.deg2rad(30))
            far = int(rng.integers(4, 7))
            keys = [(n - 1, n - 1), (n - 1, 0)]
            corners = [keys[int(k)] for k in rng.choice(2, size=int(rng.integers(1, 3)), replace=False)]
            cuts = [int(rng.integers(2, 5)) for _ in corners]
            bump = 0.025
        ix, iy = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
        u, v, lift = ix.ravel(), iy.ravel(), np.zeros(n * n)
        for corner, cut in zip(corners, cuts, strict=True):  # far corners first, then the far part over them all
            u, v, lift = grid_fold(u, v, lift, "corner", corner, float(cut), count=n)
        if far:
            u, v, lift = grid_fold(u, v, lift, "x", far, 1.0)
        c, s = np.cos(yaw), np.sin(yaw)
        lx, ly = (u - 0.5 * (n - 1)) * sp, (v - 0.5 * (n - 1)) * sp
        pts = np.stack([center[0] + c * lx - s * ly, center[1] + s * lx + c * ly, towel.config.radius + lift], axis=1)
        for _ in range(3):  # smooth bumps: a few Gaussian hills over the towel
            at = pts[int(rng.integers(len(pts))), :2]
            pts[:, 2] += rng.uniform(0.0, bump) * np.exp(-np.sum((pts[:, :2] - at) ** 2, axis=1) / (2 * 0.04**2))
        return pts

    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        pts = self.crumpled(rng, distribution)
        # settle the towel alone (robot frozen at its reset pose in a scratch copy): falls, unbends a little, rests
        scratch, m = self._scratch, self.model
        mujoco.mj_copyData(scratch, m, self.data)
        self.towel.set_vertices(scratch, pts)
        mujoco.mj_step(m, scratch, nstep=300)
        mujoco.mj_forward(m, scratch)
        self.towel.set_vertices(self.data, self.towel.nodes(scratch))

    # --- task -------------------------------------------------------------------------------------------------------
    def object_nodes(self, name: str) -> np.ndarray:
        """Registration nodes. ``"towel"``: the near strip, grid rows ``ix = 0 .. REG_ROWS - 1`` (30 nodes, flat index
        order), the part of the towel the hands grasp. The whole towel is no good for registration: two different
        crumples are not related by any smooth map (a fold turns layers over), so a TPS fitted to all 100 vertices
        has ``det J <= 0`` at the corners in half the scenes and the generator rejects the warp."""
        if name == "towel":
            return self.towel.nodes(self.data)[self.reg_node_indices]
        return super().object_nodes(name)

    def environment_nodes(self) -> np.ndarray:
        """All 100 towel vertices (the policy sees the whole towel)."""
        return self.towel.nodes(self.data)

    def coverage(self) -> float:
        """Covered area of the towel over the flat towel's covered area (both rasterised at 4 mm)."""
        return covered_area(self.towel.nodes(self.data), self.triangles) / self.flat_area

    def _grasped(self, arm: str) -> bool:
        e = self._eef(arm)
        if e.attach is not None:
            return e.attach.attached_body() == f"towel_{self.corners[arm]}"
        return sum(self.finger_flex_contacts(self.towel.flex_id, arm)) >= 2 and \
            self.command_closure(arm, self.gripper(arm)) >= ATTACH_CLOSE

    def is_flat(self) -> bool:
        """Every vertex below ``flat_height`` and at least ``flat_fraction`` of them within ``LOW`` of the table."""
        z = self.towel.nodes(self.data)[:, 2]
        return bool(z.max() <= self.flat_height and np.mean(z <= LOW) >= self.flat_fraction)

    def subtask_signals(self) -> dict[str, bool]:
        signals = {f"{arm}_grasped": self._grasped(arm) for arm in ARMS}
        signals["laid_flat"] = self.is_flat() and self.coverage() >= self.coverage_threshold
        return signals

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def failure_reason(self) -> str | None:
        nodes = self.towel.nodes(self.data)
        top = float(nodes[:, 2].max())
        if self.coverage() < self.coverage_threshold:
            return "not_spread"
        if not self.is_flat():
            return "not_flat"
        for arm in ARMS:
            if self.attached_body(arm) is not None:
                return f"{arm}_still_grasped"
            if self.command_closure(arm, self.gripper(arm)) > ATTACH_OPEN:
                return f"{arm}_hand_closed"
            z = float(self.eef_pose(arm)[2, 3])
            if z < RETRACT_HEIGHT or z < top + 0.05:
                return f"{arm}_not_retracted"
        return None

    def metadata(self) -> dict:
        meta = super().metadata()
        c = self.towel.config
        meta.update({
            "towel": {"count": c.count, "size": c.size, "mass": c.mass, "radius": c.radius,
                      "selfcollide": c.selfcollide, "bending": c.bending},
            "coverage_threshold": self.coverage_threshold, "flat_height_m": self.flat_height,
            "flat_fraction": self.flat_fraction, "low_height_m": LOW,
            "retract_height_m": RETRACT_HEIGHT, "corners": self.corners,
            "grasp": {"mode": self.grasp_mode, "driven_by": "hand command closure (0 open .. 1 power grasp)",
                      "synergy": "pinch (closure 0.75)", "close_threshold": ATTACH_CLOSE,
                      "open_threshold": ATTACH_OPEN, "attach_radius_m": ATTACH_RADIUS,
                      "candidates": "towel corners (0,0) and (0,9)"},
        })
        return meta

    # --- scripted demonstrator --------------------------------------------------------------------------------------
    def make_demonstrator(self, seed: int = 0):
        """Both hands at once (module doc): over the corner (8 cm up), down to ``PINCH_HEIGHT``, pinch ramped over
        6 steps, lift straight up to ``LIFT_HEIGHT`` (the towel comes off the table and hangs from its corners),
        move over ``LAY_START_X`` with the corners a towel's width apart, shake twice (``SHAKE``), then lay the towel
        forward: down and away to ``LAY_START_X + side`` at ``RELEASE_HEIGHT`` (the hanging edge touches first and
        the hands pull the rest out flat over it), open ramped over 6 steps, retract 5 cm back and up to 0.17 m,
        hold. Open loop."""
        rng = np.random.default_rng(seed)
        nodes = self.towel.nodes(self.data)
        side = self.towel.config.size
        half = 0.5 * side * SPREAD  # the held edge (nearly) taut
        segments = {}
        for arm in ARMS:
            corner = nodes[self.corners[arm]]
            y = half if arm == "left" else -half
            yaw = rng.uniform(-0.05, 0.05)
            g = corner + [0.0, 0.0, PINCH_HEIGHT]
            open_ = hand_synergy(arm, "open")
            pinch = hand_synergy(arm, "pinch")
            hang = np.array([LAY_START_X, y, LIFT_HEIGHT])
            down = np.array([LAY_START_X + side, y, RELEASE_HEIGHT])
            segs = [Segment(_palm_down(g + [0, 0, 0.08], yaw), open_, 24), Segment(_palm_down(g, yaw), open_, 14)]
            segs += [Segment(_palm_down(g, yaw), hand_synergy(arm, "pinch", (k + 1) / 6), 1) for k in range(6)]
            segs += [Segment(_palm_down(g, yaw), pinch, 4),
                     Segment(_palm_down(np.array([g[0], g[1], LIFT_HEIGHT]), 0.0), pinch, 24),
                     Segment(_palm_down(hang, 0.0), pinch, 16)]
            for _ in range(2):  # shake: a fold hanging straight up from its crease is balanced; a flick drops it
                segs += [Segment(_palm_down(hang + [SHAKE, 0, -SHAKE], 0.0), pinch, 3),
                         Segment(_palm_down(hang, 0.0), pinch, 3)]
            touch = hang - [TOUCH_BACK, 0.0, TOUCH_DROP]  # the free edge settles on the table, the lay pulls it out
            segs += [Segment(_palm_down(hang, 0.0), pinch, 12), Segment(_palm_down(touch, 0.0), pinch, 10),
                     Segment(_palm_down(down, 0.0), pinch, 40)]
            segs += [Segment(_palm_down(down, 0.0), hand_synergy(arm, "pinch", 1.0 - (k + 1) / 6), 1)
                     for k in range(6)]
            segs += [Segment(_palm_down(down, 0.0), open_, 4),
                     Segment(_palm_down(down + [-0.05, 0, 0.17 - RELEASE_HEIGHT], 0.0), open_, 16),
                     Segment(_palm_down(down + [-0.05, 0, 0.17 - RELEASE_HEIGHT], 0.0), open_, 12)]
            segments[arm] = segs
        return self.waypoint_script(segments)
