"""A soft tissue flap fixed to the table at its two ends: a ``flexcomp type="grid" dim="2"`` with pinned end columns.

Grid ``nx x ny`` vertices (flat index ``k = ix * ny + iy``, MuJoCo's 2D grid order), ``ix`` along the tissue's
length (local x), ``iy`` across it (local y). Both end columns (``ix = 0`` and ``ix = nx - 1``) are ``<pin>``-ned to
the fixed root body ``<name>_root`` (they have no bodies and cannot tear off: "attached at both ends" is checked on the
columns next to them); every other vertex is a body ``<name>_<k>`` with three slide joints in the root frame. The
free long edge ``iy = ny - 1`` (local +y side) is the one the forceps grasp.

Material: edge-length equality constraints with a finite time constant (``solref`` 4 ms) act as a stretchable
membrane (a 12 mm retraction of a 40 x 20 mm flap stretches its free edge ~11% under ~15 mN), plus shell bending
(``elastic2d="bend"``, needs ``integrator="discrete"``). 2 g, 1 mm collision radius (2 mm thick).

Per-episode layout (D'): the root pose (x, y, yaw on the table), the length and width scales and the slack (rest length
/ pin distance, the tissue arches between its pins) are *model* edits (root ``body_pos``/``body_quat``, the pinned
vertices' ``flex_vert``, ``flexedge_length0`` and the clamp geoms): :meth:`Tissue.set_layout`; the layout travels with
saved states as the object's :meth:`Tissue.model_state`. Units: metres, radians, kilograms.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE
from .base import FlexObject


@dataclass(frozen=True)
class TissueConfig:
    """Tissue flap parameters (SI units): ``nx x ny`` vertices over ``length x width`` metres."""

    nx: int = 9
    ny: int = 5
    length: float = 0.04
    width: float = 0.02
    mass: float = 0.002
    radius: float = 0.001
    young: float = 5e4  # Pa, bending term
    thickness: float = 0.0015  # m, bending term
    friction: float = 0.6
    rgba: tuple[float, float, float, float] = (0.86, 0.45, 0.45, 1.0)


class Tissue(FlexObject):
    """Tissue flap object. ``nodes`` are all ``nx * ny`` vertices in flat index order (N,3), world, metres.

    ``layout = (x, y, yaw, length scale, width scale, slack)``: root position on the table (m), yaw (rad), scales of
    the compiled length / width and the slack (rest length / pin distance - 1).
    """

    soft = True

    def __init__(self, name: str = "tissue", config: TissueConfig | None = None) -> None:
        self.name = name
        self.config = config or TissueConfig()
        c = self.config
        self.pinned = np.array([ix * c.ny + iy for ix in (0, c.nx - 1) for iy in range(c.ny)], dtype=int)
        self.free = np.setdiff1d(np.arange(c.nx * c.ny), self.pinned)
        self.layout = (0.45, 0.0, 0.0, 1.0, 1.0, 0.0)

    @property
    def num_vertices(self) -> int:
        return self.config.nx * self.config.ny

    def index(self, ix: int, iy: int) -> int:
        """Flat vertex index of grid vertex ``(ix, iy)``."""
        return ix * self.config.ny + iy

    @property
    def edge_grasp_index(self) -> int:
        """The middle vertex of the free long edge (``ix = (nx-1)/2``, ``iy = ny-1``)."""
        return self.index((self.config.nx - 1) // 2, self.config.ny - 1)

    def grasp_targets(self) -> list[str]:
        return [f"{self.name}_{k}" for k in self.free]

    # --- build ------------------------------------------------------------------------------------------------------
    def mjcf(self) -> str:
        c = self.config
        sx, sy = c.length / (c.nx - 1), c.width / (c.ny - 1)
        rgba = " ".join(str(v) for v in c.rgba)
        pins = " ".join(str(k) for k in self.pinned)
        clamp = 0.5 * c.width + 0.002
        return f"""
    <body name="{self.name}_root" pos="0.45 0 {c.radius}">
      <geom name="{self.name}_clamp0" type="box" pos="{-c.length / 2 - 0.001} 0 0.0005" size="0.002 {clamp} 0.0015"
        rgba="0.35 0.35 0.4 1" contype="0" conaffinity="0" group="1"/>
      <geom name="{self.name}_clamp1" type="box" pos="{c.length / 2 + 0.001} 0 0.0005" size="0.002 {clamp} 0.0015"
        rgba="0.35 0.35 0.4 1" contype="0" conaffinity="0" group="1"/>
      <flexcomp name="{self.name}" type="grid" dim="2" count="{c.nx} {c.ny} 1" spacing="{sx} {sy} {sx}"
        mass="{c.mass}" radius="{c.radius}" rgba="{rgba}">
        <pin id="{pins}"/>
        <edge equality="true" solref="0.004 1"/>
        <elasticity young="{c.young}" poisson="0.3" thickness="{c.thickness}" elastic2d="bend"/>
        <contact condim="3" friction="{c.friction} 0.005 0.0001" contype="{CONTACT_DEFORMABLE}"
          conaffinity="{CONTACT_DEFORMABLE}" selfcollide="none" solref="0.004 1" solimp="0.95 0.99 0.0001"/>
      </flexcomp>
    </body>"""

    def bind(self, model: mujoco.MjModel) -> None:
        self.bind_flex(model)
        self.root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{self.name}_root")
        self.body_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in self.grasp_targets()])
        self._qadr = np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in self.body_ids])
        self._dadr = np.array([model.jnt_dofadr[model.body_jntadr[b]] for b in self.body_ids])
        self._body_local = model.body_pos[self.body_ids].copy()  # free vertices' rest offsets in the root frame
        self._pin_vert0 = model.flex_vert[self._vadr + self.pinned].copy()
        adr, num = int(model.flex_edgeadr[self.flex_id]), int(model.flex_edgenum[self.flex_id])
        self._edges = slice(adr, adr + num)
        ends = model.flex_edge[adr:adr + num]  # vertex index pairs (local to the flex)
        self.edge_vertices = ends.copy()
        rest = self.grid_local(1.0, 1.0, 0.0)
        self._edge_vec0 = rest[ends[:, 1]] - rest[ends[:, 0]]
        self._clamps = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{self.name}_clamp{i}") for i in (0, 1)]
        self._clamp_pos0 = model.geom_pos[self._clamps].copy()
        self._root_z = float(model.body_pos[self.root][2])
        self.set_layout(*self.layout)

    def grid_local(self, sx: float, sy: float, slack: float) -> np.ndarray:
        """Flat rest vertices (N,3) in the root frame for scales ``sx``, ``sy`` with the pins ``slack`` closer."""
        c = self.config
        ix, iy = np.meshgrid(np.arange(c.nx), np.arange(c.ny), indexing="ij")
        x = (ix / (c.nx - 1) - 0.5) * c.length * sx
        y = (iy / (c.ny - 1) - 0.5) * c.width * sy
        pts = np.stack([x, y, np.zeros_like(x)], axis=-1).reshape(-1, 3)
        pts[self.pinned, 0] /= 1.0 + slack
        return pts

    def set_layout(self, x: float, y: float, yaw: float, sx: float = 1.0, sy: float = 1.0, slack: float = 0.0) -> None:
        """Place the root (world x, y in metres, yaw in radians), rescale the rest shape (length ``sx``, width
        ``sy``) and bring the pins ``slack`` closer (rest length / pin distance = 1 + slack). Edits the model."""
        m = self.model
        self.layout = (float(x), float(y), float(yaw), float(sx), float(sy), float(slack))
        m.body_pos[self.root] = [x, y, self._root_z]
        m.body_quat[self.root] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        pins = self._pin_vert0.copy()
        pins[:, 0] *= sx / (1.0 + slack)
        pins[:, 1] *= sy
        m.flex_vert[self._vadr + self.pinned] = pins
        vec = self._edge_vec0 * np.array([sx, sy, 1.0])
        m.flexedge_length0[self._edges] = np.linalg.norm(vec, axis=1)
        clamp = self._clamp_pos0.copy()
        clamp[:, 0] *= sx / (1.0 + slack)
        m.geom_pos[self._clamps] = clamp
        m.geom_size[self._clamps, 1] = 0.5 * self.config.width * sy + 0.002

    def root_pose(self) -> np.ndarray:
        """The root frame (4x4, world): origin at the tissue centre on the table, x along its length."""
        x, y, yaw = self.layout[:3]
        pose = np.eye(4)
        pose[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
        pose[:3, 3] = [x, y, self._root_z]
        return pose

    def model_state(self) -> np.ndarray:
        """The layout (it lives in the model: root pose, rest shape, pins)."""
        return np.array(self.layout, dtype=float)

    def set_model_state(self, state: np.ndarray) -> None:
        self.set_layout(*np.asarray(state, float))

    def layout_vertices(self) -> np.ndarray:
        """Initial vertices (N,3, world) for the current layout: flat, arched along x by the slack (a half-sine
        hump with the rest length, the pins at their places)."""
        _, _, _, sx, sy, slack = self.layout
        c = self.config
        local = self.grid_local(sx, sy, 0.0)
        pin_half = 0.5 * c.length * sx / (1.0 + slack)
        # half-sine hump of the pin distance 2*pin_half whose arc length is the rest length
        amp = 4.0 * pin_half * np.sqrt(max(slack, 0.0)) / np.pi
        u = local[:, 0] / (0.5 * c.length * sx)  # -1 .. 1
        local[:, 0] = u * pin_half
        local[:, 2] = amp * np.cos(0.5 * np.pi * u)
        pose = self.root_pose()
        return local @ pose[:3, :3].T + pose[:3, 3]

    # --- runtime ----------------------------------------------------------------------------------------------------


    def rest_nodes(self) -> np.ndarray:
        """Where the vertices would lie flat (N,3, world) with the current layout (pins and rest lengths)."""
        return self.layout_vertices()

    def set_vertices(self, data: mujoco.MjData, positions: np.ndarray) -> None:
        """Place the free vertices at ``positions[free]`` (N,3 world metres; pinned entries ignored), at rest."""
        positions = np.asarray(positions, dtype=float).reshape(self.num_vertices, 3)
        pose = self.root_pose()
        local = (positions[self.free] - pose[:3, 3]) @ pose[:3, :3]
        offset = local - self._body_local
        for k in range(3):
            data.qpos[self._qadr + k] = offset[:, k]
            data.qvel[self._dadr + k] = 0.0

    def edge_strain(self, data: mujoco.MjData) -> np.ndarray:
        """Per-edge length / rest length - 1."""
        p = self.nodes(data)
        length = np.linalg.norm(p[self.edge_vertices[:, 1]] - p[self.edge_vertices[:, 0]], axis=1)
        return length / self.model.flexedge_length0[self._edges] - 1.0
