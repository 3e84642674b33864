"""A plush toy (a teddy bear) as a volumetric soft body: one 3-D flex with interpolated (trilinear) degrees of freedom.

Shape: a union of ellipsoids (body, head, ears, arms, legs; :data:`TEDDY_PARTS`) turned into a closed surface by
casting rays from the body centre over a subdivided icosahedron (the exit distance of the farthest part along each
ray, so the surface is star-shaped about the centre: thin necks and limb roots fill in slightly), and into tetrahedra
by joining every surface triangle to the centre: a generated mesh of ``10 * 4**s + 2`` surface vertices and
``20 * 4**s`` tetrahedra for ``s`` subdivisions (``s = 2``: 162 vertices, 320 tetrahedra). The flex is a
``flexcomp type="direct" dim="3"`` with ``dof="trilinear"`` over a ``cellcount`` background grid: its degrees of
freedom are the grid's nodes (bodies ``<name>_<i>_<j>_<k>``, ``i`` along the teddy's length (x: legs -> head), ``j``
across (y), ``k`` up (z), three world-aligned slide joints each, children of an unrotated root body); the vertices
follow by trilinear interpolation, so the cost is set by the node count (``(c_x+1)(c_y+1)(c_z+1)``), not by the
mesh. Elasticity (``young``, ``poisson``, ``damping``) holds the rest shape and needs ``integrator="discrete"``.

Rest pose (the mesh frame): the teddy lies on its back, belly up (+z), head towards +x, centred on its body.
Registration nodes are the surface vertices (flex vertices ``0 .. n-1``; the centre vertex, last, is left out).
Units: metres, kilograms, pascals.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE
from .base import SceneObject

#: (centre, radii) of the teddy's ellipsoids in its rest frame (metres): body, head, two ears, two arms, two legs.
#: About 0.18 m long (legs to head), 0.12 m across the arms, 0.06 m thick.
TEDDY_PARTS: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (
    ((0.0, 0.0, 0.0), (0.045, 0.036, 0.030)),
    ((0.068, 0.0, 0.002), (0.032, 0.032, 0.028)),
    ((0.077, 0.027, 0.012), (0.013, 0.013, 0.011)),
    ((0.077, -0.027, 0.012), (0.013, 0.013, 0.011)),
    ((0.010, 0.045, 0.0), (0.028, 0.014, 0.013)),
    ((0.010, -0.045, 0.0), (0.028, 0.014, 0.013)),
    ((-0.050, 0.022, -0.004), (0.030, 0.016, 0.016)),
    ((-0.050, -0.022, -0.004), (0.030, 0.016, 0.016)),
)


@dataclass(frozen=True)
class PlushConfig:
    """Plush geometry and material.

    Attributes:
        parts: ``(centre, radii)`` ellipsoids of the shape, rest frame, metres.
        subdivisions: icosphere subdivisions of the surface (162 surface vertices at 2).
        mass: total mass, kg (a small stuffed toy: 0.1-0.2 kg).
        young: Young's modulus of the filling, Pa (soft foam/fibre: ~1e3-1e4).
        poisson: Poisson ratio.
        damping: elastic damping (the ``<elasticity damping>`` coefficient, s).
        cellcount: trilinear background grid cells along (x, y, z); ``(3, 2, 1)``: 4 x 3 x 2 = 24 nodes (72 dofs),
            enough for the head and the legs to bend against the body and for a node at the belly top (where the
            hand grasps it).
        radius: flex element radius (collision skin), metres.
        friction: sliding friction.
        contact_solref: flex contact ``solref`` (time constant s, damping ratio).
        rgba: colour.
    """

    parts: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = TEDDY_PARTS
    subdivisions: int = 2
    mass: float = 0.12
    young: float = 4e3
    poisson: float = 0.3
    damping: float = 0.002
    cellcount: tuple[int, int, int] = (3, 2, 1)
    radius: float = 0.002
    friction: float = 1.0
    contact_solref: tuple[float, float] = (0.005, 1.0)
    rgba: tuple[float, float, float, float] = (0.62, 0.42, 0.22, 1.0)


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: vertices (V, 3) and outward-wound triangles (F, 3)."""
    t = (1.0 + 5.0**0.5) / 2.0
    verts = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
             (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
             (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
             (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    pts = [np.asarray(v, float) / np.linalg.norm(v) for v in verts]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def mid(a: int, b: int, cache: dict[tuple[int, int], int] = cache) -> int:
            key = (min(a, b), max(a, b))
            if key not in cache:
                p = pts[a] + pts[b]
                pts.append(p / np.linalg.norm(p))
                cache[key] = len(pts) - 1
            return cache[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    return np.asarray(pts), np.asarray(faces, dtype=np.int64)


def _exit_distance(direction: np.ndarray, centre: np.ndarray, radii: np.ndarray) -> float:
    """Largest ``t >= 0`` with ``t * direction`` on the ellipsoid's surface (0 if the ray misses it)."""
    a = float(np.sum((direction / radii) ** 2))
    b = float(-2.0 * np.sum(direction * centre / radii**2))
    c = float(np.sum((centre / radii) ** 2) - 1.0)
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return 0.0
    return max(0.0, (-b + np.sqrt(disc)) / (2.0 * a))


def star_mesh(parts, subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """A closed tetrahedral mesh of the union of ellipsoids, star-shaped about the origin (see the module doc).

    Returns points (V+1, 3) - the surface vertices, then the centre (origin) - and tetrahedra (F, 4) ``(centre, a, b,
    c)``, metres, rest frame."""
    dirs, faces = icosphere(subdivisions)
    parts = [(np.asarray(c, float), np.asarray(r, float)) for c, r in parts]
    dist = np.array([max(_exit_distance(d, c, r) for c, r in parts) for d in dirs])
    if np.any(dist <= 0.0):
        raise ValueError("the plush parts must contain the origin's rays in every direction (the first part should "
                         "contain the origin)")
    points = np.vstack([dirs * dist[:, None], np.zeros((1, 3))])
    centre = len(points) - 1
    tets = np.column_stack([np.full(len(faces), centre), faces])
    return points, tets


_NODE = re.compile(r"_(\d+)_(\d+)_(\d+)$")


class Plush(SceneObject):
    """A volumetric plush toy. ``nodes`` are the surface vertices (N, 3), world, metres, in mesh order."""

    soft = True

    def __init__(self, name: str = "teddy", config: PlushConfig | None = None) -> None:
        self.name = name
        self.config = config or PlushConfig()
        self.points, self.tets = star_mesh(self.config.parts, self.config.subdivisions)
        #: surface vertices (the registration nodes); the last point is the centre
        self.num_surface = len(self.points) - 1

    # --- build ------------------------------------------------------------------------------------------------------
    def mjcf(self) -> str:
        """Worldbody fragment: the root body (parked at x = 1.5 m, 0.5 m up; the task places the nodes) and the
        flexcomp."""
        c = self.config
        rgba = " ".join(str(v) for v in c.rgba)
        solref = " ".join(str(v) for v in c.contact_solref)
        point = " ".join(f"{v:.6f}" for v in self.points.ravel())
        element = " ".join(str(int(v)) for v in self.tets.ravel())
        cells = " ".join(str(int(v)) for v in c.cellcount)
        return f"""
    <body name="{self.name}_root" pos="1.5 0 0.5">
      <flexcomp name="{self.name}" type="direct" dim="3" dof="trilinear" cellcount="{cells}" mass="{c.mass}"
        radius="{c.radius}" rgba="{rgba}" point="{point}" element="{element}">
        <elasticity young="{c.young}" poisson="{c.poisson}" damping="{c.damping}"/>
        <contact condim="3" friction="{c.friction} 0.005 0.0001" selfcollide="none"
          contype="{CONTACT_DEFORMABLE}" conaffinity="{CONTACT_DEFORMABLE}" solref="{solref}"
          solimp="0.95 0.99 0.0001"/>
      </flexcomp>
    </body>"""

    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve ids; find the interpolation nodes and the vertex weights (vertex = weights @ nodes)."""
        self.model = model
        self.flex_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, self.name)
        if self.flex_id < 0:
            raise ValueError(f"flex {self.name!r} not in model")
        self._vadr = int(model.flex_vertadr[self.flex_id])
        if int(model.flex_vertnum[self.flex_id]) != len(self.points):
            raise ValueError(f"flex {self.name!r} has {model.flex_vertnum[self.flex_id]} vertices, expected "
                             f"{len(self.points)}")
        root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{self.name}_root")
        nodes = []
        for b in range(model.nbody):
            name = model.body(b).name
            match = _NODE.search(name)
            if model.body_parentid[b] == root and name.startswith(self.name + "_") and match:
                nodes.append((tuple(int(g) for g in match.groups()), b))
        nodes.sort()
        if [self.model.body(int(b)).name for _, b in nodes] != self.grasp_targets():
            raise ValueError(f"flex {self.name!r}: unexpected interpolation node bodies")
        self.node_grid = np.array([g for g, _ in nodes], dtype=np.int64)
        self.node_body_ids = np.array([b for _, b in nodes], dtype=np.int64)
        self.node_names = [model.body(int(b)).name for b in self.node_body_ids]
        self._qadr = np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in self.node_body_ids])
        self._dadr = np.array([model.jnt_dofadr[model.body_jntadr[b]] for b in self.node_body_ids])
        self._root_pos = model.body_pos[root].copy()
        self.rest_nodes = self._root_pos + model.body_pos[self.node_body_ids]  # world, at zero slide offsets
        self._weights = self._vertex_weights(model)
        #: rest-frame (mesh-frame) node positions: the teddy's rest shape on its back, centred on its body
        self.rest_nodes_local = self.rest_nodes - self._root_pos

    def _vertex_weights(self, model: mujoco.MjModel) -> np.ndarray:
        """(V, nodes) interpolation weights, measured by moving one node at a time in a scratch MjData."""
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_flex(model, data)
        self._rest_verts = data.flexvert_xpos[self._vadr:self._vadr + len(self.points)].copy()
        base = self._rest_verts[:, 0].copy()
        weights = np.zeros((len(self.points), len(self.node_body_ids)))
        for k, q in enumerate(self._qadr):
            data.qpos[:] = model.qpos0
            data.qpos[q] += 0.01
            mujoco.mj_kinematics(model, data)
            mujoco.mj_flex(model, data)
            weights[:, k] = (data.flexvert_xpos[self._vadr:self._vadr + len(self.points), 0] - base) / 0.01
        return weights

    def grasp_targets(self) -> list[str]:
        """The interpolation node bodies (attach-on-close ties the nearest one to the hand); known before compiling:
        ``<name>_<i>_<j>_<k>`` over ``cellcount + 1`` nodes per axis."""
        cx, cy, cz = (int(v) + 1 for v in self.config.cellcount)
        return [f"{self.name}_{i}_{j}_{k}" for i in range(cx) for j in range(cy) for k in range(cz)]

    # --- runtime ----------------------------------------------------------------------------------------------------
    def segmentation(self) -> tuple[int, int]:
        return int(mujoco.mjtObj.mjOBJ_FLEX), int(self.flex_id)

    def nodes(self, data: mujoco.MjData) -> np.ndarray:
        """Surface vertex positions (N, 3), world, metres (valid after ``mj_forward``)."""
        return data.flexvert_xpos[self._vadr:self._vadr + self.num_surface].copy()

    def centre(self, data: mujoco.MjData) -> np.ndarray:
        """The centre vertex (the body centre in the rest shape), world, metres."""
        return data.flexvert_xpos[self._vadr + self.num_surface].copy()

    def node_positions(self, data: mujoco.MjData) -> np.ndarray:
        """Interpolation node positions (nodes, 3), world, metres (``node_grid`` order)."""
        return data.xpos[self.node_body_ids].copy()

    def vertices_for(self, node_positions: np.ndarray) -> np.ndarray:
        """All flex vertices (V, 3) for given node positions (world, metres)."""
        return self._rest_verts + self._weights @ (np.asarray(node_positions, float) - self.rest_nodes)

    def set_node_positions(self, data: mujoco.MjData, positions: np.ndarray) -> None:
        """Place the interpolation nodes at ``positions`` (nodes, 3; world, metres), at rest."""
        offset = np.asarray(positions, float) - self.rest_nodes
        for k in range(3):
            data.qpos[self._qadr + k] = offset[:, k]
            data.qvel[self._dadr + k] = 0.0

    def pose(self, data: mujoco.MjData) -> np.ndarray:
        """Object frame (4x4, world): origin the centre vertex, x the horizontal direction from the leg-end node layer
        to the head-end layer, z world up."""
        nodes = self.node_positions(data)
        ix = self.node_grid[:, 0]
        axis = nodes[ix == ix.max()].mean(axis=0) - nodes[ix == ix.min()].mean(axis=0)
        x = np.array([axis[0], axis[1], 0.0])
        x /= max(np.linalg.norm(x), 1e-9)
        z = np.array([0.0, 0.0, 1.0])
        pose = np.eye(4)
        pose[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
        pose[:3, 3] = self.centre(data)
        return pose

    def posed_nodes(self, centre_xy: np.ndarray, yaw: float, roll: float = 0.0, head_bend: float = 0.0,
                    leg_bend: float = 0.0, head_tilt: float = 0.0, clearance: float = 0.001) -> np.ndarray:
        """Node positions (nodes, 3; world, metres) of the teddy lying on the table in a posture.

        The rest shape is bent first (in its own frame): the head-end node layer turns by ``head_bend`` radians about
        the vertical axis through the next layer (the neck; positive = towards +y) and tilts by ``head_tilt`` about
        the across (y) axis there (positive = chin down, into the table, which pushes back), the leg-end layer by
        ``leg_bend`` about the vertical through its neighbour layer; then the whole teddy rolls by ``roll`` about
        its length (lying partly on its side), turns by ``yaw`` about world z and moves to ``centre_xy`` (its body
        centre), lowered until its lowest vertex is ``clearance + radius`` above the table."""
        p = self.rest_nodes_local.copy()
        ix = self.node_grid[:, 0]
        xs = sorted({float(v) for v in p[:, 0]})
        top, bottom = ix.max(), ix.min()
        neck, hip = np.array([xs[-2], 0.0, 0.0]), np.array([xs[1], 0.0, 0.0])
        p[ix == top] = (p[ix == top] - neck) @ (_rot_z(head_bend) @ _rot_y(head_tilt)).T + neck
        p[ix == bottom] = (p[ix == bottom] - hip) @ _rot_z(leg_bend).T + hip
        p = p @ (_rot_z(yaw) @ _rot_x(roll)).T
        p[:, :2] += np.asarray(centre_xy, float)
        verts = self.vertices_for(p)
        p[:, 2] += clearance + self.config.radius - verts[:, 2].min()
        return p


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
