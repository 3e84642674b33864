"""A soft open bag standing on the table: a thin flex shell (the four walls) on a rigid, free base plate.

How it is built (bag frame: origin on the table under the centre of the base plate, x along the long side, y across
it from the *near* wall (``-y``, the side a hand pulls open) to the *far* wall (``+y``), z up; metres):

* **Base**: one free body (``<name>``) carrying a thin box geom, the stiff bag floor (``length x width``, 4 mm,
  ``base_mass``). It collides with the table, rigid objects and robots, not with flexes.
* **Walls**: one ``flexcomp type="direct" dim="2"`` shell generated here at build time (:func:`wall_mesh`): the
  rectangle's perimeter sampled every ~3 cm (``nx`` points per long side, ``ny`` per short side; 20 by default) in
  ``rows`` rows from the floor to the rim (4 rows = 3.3 cm apart for a 10 cm wall), triangulated into
  ``2 * perimeter * (rows - 1)`` triangles (120). Vertex index ``row * perimeter + k``; ``k`` runs counter-clockwise
  seen from above from the near-left corner ``(-length/2, -width/2)``: near wall ``k = 0 .. nx-1``, +x side,
  far wall from ``k = nx + ny``, -x side. The bottom row is pinned to the base (it moves with it) and so are the far
  wall's rim vertices with its two corners (``nx + 1`` vertices: a reinforced back panel, like a gift bag's stiff
  back); the other ``(rows - 1) * perimeter - (nx + 1)`` vertices (53) are free point masses with three slide joints
  each, in the base frame.
* **Elasticity**: edge-length equality constraints (stiff: solref 5 ms) hold the cloth against stretching;
  ``elastic2d="bend"`` adds bending stiffness (Young ``young`` = 0.5 MPa, Poisson 0.3, thickness 1 mm, Rayleigh
  damping 0.1 s; about as stiff as thin paper). Such a wall cannot hold itself up: upright it slowly tips outwards
  (over more than 1 s), leaning in by 25-35 deg it settles half closed (mouth ~6.4 cm of 11, rim 8.7 cm high), by
  60-80 deg it folds flat into the bag (rim 1.5-4 cm high); a wall held by its rim stays where the hand holds it.
  Needs ``integrator="discrete"``.
* **Collision**: flex radius 3 mm, flex contacts with the table and rigid objects (the banana rests on the floor
  plate and against the walls); **no self-collision** (``selfcollide="none"``: on, the bag alone collapsing ran
  1.3-4x slower; a folded wall may then rest inside another wall's plane).

Cost: 53 free vertices = 159 of the ``yam_bag`` scene's 187 dofs; measured with ``benchmarks/yam_bag.py`` (the
scene with and without the bag replaying the same actions; numbers in ``docs/benchmarks.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE, CONTACT_RIGID
from .base import FlexObject
from .rigid import body_pose

#: base plate half thickness (metres); its top is at 2 * BASE_HALF_THICKNESS
BASE_HALF_THICKNESS = 0.002


@dataclass(frozen=True)
class BagConfig:
    """Bag geometry and material (SI units).

    Attributes:
        length, width, height: floor size along x / y and wall height, metres.
        nx, ny: perimeter intervals per long / short side (vertex spacing ``length / nx``, ``width / ny``).
        rows: vertex rows from the floor to the rim (``rows - 1`` intervals over ``height``).
        wall_mass: total mass of the wall shell, kg (spread over its vertices by MuJoCo).
        base_mass: mass of the base plate, kg.
        young, poisson, thickness: bending material of the walls (Pa, -, metres).
        damping: Rayleigh damping of the bending elasticity, seconds (damping = ``damping`` x stiffness).
        radius: flex collision radius, metres.
        friction: wall and base sliding friction.
        rgba, base_rgba: colours.
    """

    length: float = 0.18
    width: float = 0.11
    height: float = 0.10
    nx: int = 6
    ny: int = 4
    rows: int = 4
    wall_mass: float = 0.03
    base_mass: float = 0.10
    young: float = 5.0e5
    damping: float = 0.1
    poisson: float = 0.3
    thickness: float = 0.001
    radius: float = 0.003
    friction: float = 0.8
    rgba: tuple[float, float, float, float] = (0.92, 0.9, 0.82, 1.0)
    base_rgba: tuple[float, float, float, float] = (0.6, 0.48, 0.35, 1.0)

    @property
    def perimeter(self) -> int:
        """Vertices per row."""
        return 2 * (self.nx + self.ny)

    @property
    def floor_z(self) -> float:
        """Height of the bottom vertex row in the bag frame (on the base plate), metres."""
        return 2 * BASE_HALF_THICKNESS + self.radius + 0.001

    @property
    def rim_z(self) -> float:
        """Height of the rim of an upright bag in the bag frame, metres."""
        return self.floor_z + self.height


def perimeter_points(c: BagConfig) -> np.ndarray:
    """(perimeter, 2) xy of one row in the bag frame, counter-clockwise from the near-left corner (metres)."""
    L, W = c.length, c.width
    pts = [(-L / 2 + L * i / c.nx, -W / 2) for i in range(c.nx)]
    pts += [(L / 2, -W / 2 + W * j / c.ny) for j in range(c.ny)]
    pts += [(L / 2 - L * i / c.nx, W / 2) for i in range(c.nx)]
    pts += [(-L / 2, W / 2 - W * j / c.ny) for j in range(c.ny)]
    return np.asarray(pts, float)


def wall_mesh(c: BagConfig) -> tuple[np.ndarray, np.ndarray]:
    """The upright wall shell: vertices (rows * perimeter, 3) in the bag frame (metres) and triangles (T, 3)."""
    ring = perimeter_points(c)
    n = len(ring)
    z = c.floor_z + c.height * np.arange(c.rows) / (c.rows - 1)
    verts = np.array([(x, y, zr) for zr in z for x, y in ring])
    tris = []
    for r in range(c.rows - 1):
        for k in range(n):
            a, b = r * n + k, r * n + (k + 1) % n
            tris += [(a, b, b + n), (a, b + n, a + n)]
    return verts, np.asarray(tris, int)


class Bag(FlexObject):
    """The bag. ``nodes``: all ``rows * perimeter`` wall vertices (80), world, metres, in mesh index order (pinned
    ones included: they move with the base). ``pose``: the base plate's frame (the bag frame above)."""

    soft = True

    def __init__(self, name: str = "bag", config: BagConfig | None = None) -> None:
        self.name = name
        self.config = config or BagConfig()
        c = self.config
        n = c.perimeter
        self.rest_local, self.triangles = wall_mesh(c)
        rim = (c.rows - 1) * n
        #: rim vertex indices (perimeter order)
        self.rim = np.arange(rim, rim + n)
        #: the near wall's middle rim vertex (the one a hand pulls open) and the far wall's middle rim vertex
        self.near_rim_mid = int(rim + c.nx // 2)
        self.far_rim_mid = int(rim + c.nx + c.ny + c.nx // 2)
        far = rim + c.nx + c.ny
        self.pinned = np.concatenate([np.arange(n), np.arange(far, far + c.nx + 1)])
        free = np.setdiff1d(np.arange(len(self.rest_local)), self.pinned)
        #: vertices with their own bodies (slide joints), in index order
        self.free = free

    @property
    def num_vertices(self) -> int:
        return len(self.rest_local)

    def vertex_body(self, v: int) -> str:
        """Body name of free vertex ``v`` (flexcomp names a point's body ``<name>_<index>``)."""
        return f"{self.name}_{int(v)}"

    def grasp_targets(self) -> list[str]:
        """The free rim vertices (a hand may only grab the rim)."""
        pinned = set(self.pinned.tolist())
        return [self.vertex_body(v) for v in self.rim if int(v) not in pinned]

    # --- build ------------------------------------------------------------------------------------------------------
    def mjcf(self) -> str:
        c = self.config
        rgba = " ".join(str(v) for v in c.rgba)
        base_rgba = " ".join(str(v) for v in c.base_rgba)
        point = " ".join(f"{v:.6f}" for v in self.rest_local.ravel())
        element = " ".join(str(int(i)) for i in self.triangles.ravel())
        pin = " ".join(str(int(i)) for i in self.pinned)
        return f"""
    <body name="{self.name}" pos="0.3 0 0">
      <freejoint name="{self.name}_joint"/>
      <geom name="{self.name}_base" type="box" size="{c.length / 2} {c.width / 2} {BASE_HALF_THICKNESS}"
        pos="0 0 {BASE_HALF_THICKNESS}" mass="{c.base_mass}" rgba="{base_rgba}" friction="1.0 0.005 0.0001"
        condim="3" contype="{CONTACT_RIGID}" conaffinity="{CONTACT_RIGID}"/>
      <flexcomp name="{self.name}" type="direct" dim="2" radius="{c.radius}" mass="{c.wall_mass}" rgba="{rgba}"
        point="{point}" element="{element}">
        <edge equality="true" solref="0.005 1"/>
        <elasticity young="{c.young}" poisson="{c.poisson}" thickness="{c.thickness}" damping="{c.damping}"
          elastic2d="bend"/>
        <pin id="{pin}"/>
        <contact selfcollide="none" condim="3" friction="{c.friction} 0.005 0.0001" contype="{CONTACT_DEFORMABLE}"
          conaffinity="{CONTACT_DEFORMABLE}" solref="0.005 1" solimp="0.95 0.99 0.0001"/>
      </flexcomp>
    </body>"""

    def bind(self, model: mujoco.MjModel) -> None:
        self.bind_flex(model)
        self.body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.name)
        self.base_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{self.name}_base")
        jnt = model.body_jntadr[self.body_id]
        self._qadr = int(model.jnt_qposadr[jnt])
        self._dadr = int(model.jnt_dofadr[jnt])
        bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.vertex_body(v)) for v in self.free]
        if min(bodies) < 0:
            raise ValueError(f"bag {self.name!r}: free vertex bodies missing from the model")
        self.vertex_body_ids = np.asarray(bodies)
        self._vq = np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in bodies])
        self._vd = np.array([model.jnt_dofadr[model.body_jntadr[b]] for b in bodies])

    # --- frames -----------------------------------------------------------------------------------------------------
    def pose(self, data: mujoco.MjData) -> np.ndarray:
        """The bag frame (4x4, world): the base plate's body frame."""
        return body_pose(data, self.body_id)

    def to_local(self, data: mujoco.MjData, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) in the bag frame, metres."""
        pose = self.pose(data)
        return (np.asarray(points, float) - pose[:3, 3]) @ pose[:3, :3]

    def local_nodes(self, data: mujoco.MjData) -> np.ndarray:
        """Wall vertices in the bag frame (N, 3), metres."""
        return self.to_local(data, self.nodes(data))

    # --- placing ----------------------------------------------------------------------------------------------------
    def set_pose(self, data: mujoco.MjData, center: np.ndarray, yaw: float, lean: float = 0.0) -> None:
        """Place the bag at rest: base centre at ``center`` (x, y, world metres) turned ``yaw`` radians about world z,
        the near wall leaning ``lean`` radians inwards about its bottom edge (0 = upright; the side walls follow
        linearly towards the far wall, which stays upright). Edge lengths of the side walls are off by a few percent
        at large leans; the equality constraints restore them within a few steps."""
        c = self.config
        data.qpos[self._qadr:self._qadr + 3] = [center[0], center[1], 0.0]
        data.qpos[self._qadr + 3:self._qadr + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        data.qvel[self._dadr:self._dadr + 6] = 0.0
        rest = self.rest_local[self.free]
        h = rest[:, 2] - c.floor_z
        w = (c.width / 2 - rest[:, 1]) / c.width  # 1 at the near wall, 0 at the far wall
        target = rest.copy()
        target[:, 1] += w * h * np.sin(lean)
        target[:, 2] = c.floor_z + h * (1.0 - w * (1.0 - np.cos(lean)))
        offset = target - rest
        for k in range(3):
            data.qpos[self._vq + k] = offset[:, k]
            data.qvel[self._vd + k] = 0.0

    # --- measures ---------------------------------------------------------------------------------------------------
    def mouth_width(self, data: mujoco.MjData) -> float:
        """Horizontal distance across the opening (metres): far minus near middle rim vertex, along the bag's y."""
        local = self.local_nodes(data)
        return float(local[self.far_rim_mid, 1] - local[self.near_rim_mid, 1])

    def near_rim_height(self, data: mujoco.MjData) -> float:
        """Height of the near wall's middle rim vertex above the bag floor (metres, bag frame)."""
        return float(self.local_nodes(data)[self.near_rim_mid, 2] - self.config.floor_z)

    def contains(self, data: mujoco.MjData, point: np.ndarray, margin: float = 0.0) -> bool:
        """Whether ``point`` (world) lies over the floor (shrunk by ``margin`` metres on every side) and below the
        rim line of the upright bag (bag frame)."""
        p = self.to_local(data, point)
        c = self.config
        return bool(abs(p[0]) <= c.length / 2 - margin and abs(p[1]) <= c.width / 2 - margin
                    and 0.0 <= p[2] <= c.rim_z)

    def inside_near_wall(self, data: mujoco.MjData, point: np.ndarray, tolerance: float = 0.005) -> bool:
        """Whether ``point`` (world) lies on the inner side of the near wall: in the bag's (y, z) plane, on the far
        wall's side of the line from the near wall's middle bottom vertex to its middle rim vertex (within
        ``tolerance`` metres). Upright, that is ``y`` beyond the wall; folded inwards over the floor, it is under the
        fold (an object lying *on* a collapsed wall is outside the bag)."""
        local = self.local_nodes(data)
        bottom = local[self.near_rim_mid - (self.config.rows - 1) * self.config.perimeter, 1:]
        rim = local[self.near_rim_mid, 1:]
        d = rim - bottom
        normal = np.array([d[1], -d[0]]) / max(float(np.linalg.norm(d)), 1e-9)  # upright: +y
        p = self.to_local(data, point)[1:]
        return bool((p - bottom) @ normal >= -tolerance)

    def tilt(self, data: mujoco.MjData) -> float:
        """Angle between the base plate's normal and world up, radians."""
        return float(np.arccos(np.clip(self.pose(data)[2, 2], -1.0, 1.0)))

    def vertex_speed(self, data: mujoco.MjData, vertices: np.ndarray | None = None) -> float:
        """Largest speed (m/s) of the free vertices relative to the base (their slide joint velocities); only those
        of ``vertices`` (mesh indices) when given."""
        v = np.stack([data.qvel[self._vd + k] for k in range(3)], axis=1)
        if vertices is not None:
            v = v[np.isin(self.free, vertices)]
        return float(np.linalg.norm(v, axis=1).max()) if len(v) else 0.0
