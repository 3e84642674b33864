"""A square towel lying on the table: a ``flexcomp type="grid" dim="2"`` with edge-length equality constraints.

Vertices are bodies ``<name>_<k>`` (flat index ``k = ix * n + iy``, MuJoCo's 2D grid order, ``n`` vertices per side)
with three world-aligned slide joints each, children of a fixed, unrotated root body. The rest shape is flat in the
world xy plane, vertex ``(ix, iy)`` at ``root + ((ix - (n-1)/2) * spacing, (iy - (n-1)/2) * spacing, 0)``.
MuJoCo splits every grid square along its ``(ix, iy)-(ix+1, iy+1)`` diagonal, so the towel creases sharply along lines
``iy - ix = const``; the diagonal fold of the towel tasks uses the line ``ix == iy``.

Units: metres, kilograms. Edge-only cloth needs no ``<elasticity>`` and runs under any integrator; ``bending=True``
adds a bending term (``elastic2d="bend"``) and then needs ``integrator="discrete"``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE
from .base import FlexObject


@dataclass(frozen=True)
class TowelConfig:
    """Towel geometry and material.

    Attributes:
        count: vertices per side (the grid is ``count x count``).
        size: side length, metres (vertex spacing ``size / (count - 1)``).
        mass: total mass, kg.
        radius: flex element radius (half the collision thickness), metres.
        selfcollide: ``"none"`` (fast; the folded layer may rest in the plane of the lower one) or ``"auto"`` (layers
            stay apart physically; ~4-6x slower on a folded towel).
        bending: add bending stiffness (needs ``integrator="discrete"``).
        young: Young's modulus of the bending term, Pa.
        thickness: shell thickness of the bending term, metres.
        friction: sliding friction coefficient.
        poisson: Poisson ratio of the bending term.
        contact_solref: flex contact ``solref`` (time constant s, damping ratio); MuJoCo raises a time constant below
            two timesteps to two timesteps (``refsafe``).
        rgba: colour.
        edge_solref, edge_solimp: ``solref`` / ``solimp`` of the edge-length equality constraints; None keeps
            MuJoCo's defaults (``0.02 1`` / ``0.9 0.95 0.001``: a corner pulled by a hand stretches its edges by up
            to ~25%).
    """

    count: int = 10
    size: float = 0.30
    mass: float = 0.08
    radius: float = 0.004
    selfcollide: str = "none"
    bending: bool = False
    young: float = 3e4
    thickness: float = 1e-3
    friction: float = 0.8
    rgba: tuple[float, float, float, float] = (0.2, 0.45, 0.85, 1.0)
    poisson: float = 0.3
    contact_solref: tuple[float, float] = (0.005, 1.0)
    edge_solref: tuple[float, float] | None = None
    edge_solimp: tuple[float, float, float] | None = None

    @property
    def spacing(self) -> float:
        return self.size / (self.count - 1)


#: The measured-cloth material of the YAM towel task (robosuite's MuJoCo YAM towel station, parameters fitted in a
#: sim-to-real cloth benchmark: 15 x 15 flexcomp, Young 85242 Pa, Poisson 0.403, thickness 0.5 mm, bending only
#: (in-plane stretch is held by the edge equalities), contact solref 3 ms, radius 4 mm) on a 0.28 m towel. Mass 50 g
#: (a 0.28 m cotton hand towel at ~600 g/m^2, instead of the station's 1 kg: a heavier one only loads the corner
#: attachments more). Edge equalities stiffened to a 5 ms time constant (two 2.5 ms steps, the least MuJoCo keeps):
#: with the default 20 ms a corner carried by a hand stretched its edges by up to 30 % (mean 2 %), now 4 % (0.3 %).
#: Needs ``integrator="discrete"``.
REALISTIC_TOWEL = TowelConfig(count=15, size=0.28, mass=0.05, radius=0.004, selfcollide="none", bending=True,
                              young=85242.0, poisson=0.403, thickness=0.0005, friction=0.8,
                              contact_solref=(0.003, 1.0), rgba=(0.85, 0.55, 0.2, 1.0), edge_solref=(0.005, 1.0))


def grid_index(ix: int, iy: int, count: int) -> int:
    """Flat flex vertex index of grid vertex ``(ix, iy)``."""
    return ix * count + iy


def diagonal_mirror_pairs(count: int) -> np.ndarray:
    """Vertex pairs ``(k, k')`` mirrored across the crease line ``ix == iy``: ``k = (ix, iy)`` with ``iy > ix`` (the
    moving half, which holds the grasped corner ``(0, count-1)``) and ``k' = (iy, ix)``. Vertices on the line are
    excluded. Shape ``(count * (count - 1) / 2, 2)``, int64."""
    pairs = [(grid_index(ix, iy, count), grid_index(iy, ix, count))
             for ix in range(count) for iy in range(ix + 1, count)]
    return np.asarray(pairs, dtype=np.int64)


def fold_corners(count: int) -> tuple[int, int]:
    """(grasped corner, destination corner) flat indices of the diagonal fold: ``(0, n-1)`` onto ``(n-1, 0)``."""
    return grid_index(0, count - 1, count), grid_index(count - 1, 0, count)


def grid_lines_subset(count: int, stride: int = 2) -> np.ndarray:
    """Flat indices of the vertices on every ``stride``-th grid line in both directions, border lines always
    included (a fixed, deterministic node subset), sorted."""
    lines = sorted(set(range(0, count, stride)) | {count - 1})
    return np.asarray([grid_index(ix, iy, count) for ix in lines for iy in lines], dtype=np.int64)


class Towel(FlexObject):
    """Towel object. ``nodes`` are all ``count**2`` vertices in flat index order (N,3), world, metres."""

    soft = True

    def __init__(self, name: str = "towel", config: TowelConfig | None = None) -> None:
        self.name = name
        self.config = config or TowelConfig()

    @property
    def count(self) -> int:
        return self.config.count

    @property
    def num_vertices(self) -> int:
        return self.config.count**2

    @property
    def spacing(self) -> float:
        return self.config.spacing

    def grasp_targets(self) -> list[str]:
        return [f"{self.name}_{k}" for k in range(self.num_vertices)]

    # --- build ------------------------------------------------------------------------------------------------------
    def mjcf(self) -> str:
        """Worldbody fragment."""
        c = self.config
        sp = c.spacing
        rgba = " ".join(str(v) for v in c.rgba)
        solref = " ".join(str(v) for v in c.contact_solref)
        edge = ""
        if c.edge_solref is not None:
            edge += f' solref="{" ".join(str(v) for v in c.edge_solref)}"'
        if c.edge_solimp is not None:
            edge += f' solimp="{" ".join(str(v) for v in c.edge_solimp)}"'
        elastic = ""
        if c.bending:
            elastic = (f'<elasticity young="{c.young}" poisson="{c.poisson}" thickness="{c.thickness}" '
                       'elastic2d="bend"/>')
        return f"""
    <body name="{self.name}_root" pos="0.5 0 {c.radius}">
      <flexcomp name="{self.name}" type="grid" dim="2" count="{c.count} {c.count} 1" spacing="{sp} {sp} {sp}"
        mass="{c.mass}" radius="{c.radius}" rgba="{rgba}">
        <edge equality="true"{edge}/>
        {elastic}
        <contact selfcollide="{c.selfcollide}" condim="3" friction="{c.friction} 0.005 0.0001"
          contype="{CONTACT_DEFORMABLE}" conaffinity="{CONTACT_DEFORMABLE}" solref="{solref}"
          solimp="0.95 0.99 0.0001"/>
      </flexcomp>
    </body>"""

    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve ids in the compiled model."""
        self.bind_flex(model)
        self.body_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)
                                  for b in self.grasp_targets()])
        self._qadr = np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in self.body_ids])
        self._dadr = np.array([model.jnt_dofadr[model.body_jntadr[b]] for b in self.body_ids])
        root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{self.name}_root")
        self._rest = model.body_pos[root] + model.body_pos[self.body_ids]  # the root is not rotated
        adr, num = int(model.flex_edgeadr[self.flex_id]), int(model.flex_edgenum[self.flex_id])
        self._edges = slice(adr, adr + num)
        self._length0 = model.flexedge_length0[self._edges].copy()
        self.scale = 1.0

    def model_state(self) -> np.ndarray:
        """The rest scale (the model's rest edge lengths are ``scale`` x the built ones)."""
        return np.array([self.scale])

    def set_model_state(self, state: np.ndarray) -> None:
        self.set_scale(float(state[0]))

    def set_scale(self, scale: float) -> None:
        """Rescale the towel's rest edge lengths (``mjModel.flexedge_length0``, the lengths the edge equality
        constraints hold) by ``scale`` relative to the compiled size; place the vertices to match (``flat(...,
        scale)``). This edits the model, so tasks keep ``scale`` in their saved state."""
        self.scale = float(scale)
        self.model.flexedge_length0[self._edges] = self._length0 * self.scale

    # --- runtime ----------------------------------------------------------------------------------------------------


    def grid_pose(self, data: mujoco.MjData) -> np.ndarray:
        """A frame (4x4, world) tied to the grid: origin = centroid, x = the mean ``ix`` direction (row ``ix = n-1``
        minus row ``ix = 0``) made horizontal, z = world up. Unlike :func:`~softmimicgen.sim.objects.base.fit_frame`
        (the principal axis) it is well defined for a square towel, whose two axes have equal spread."""
        nodes = self.nodes(data)
        grid = nodes.reshape(self.count, self.count, 3)
        x = (grid[-1] - grid[0]).mean(axis=0)
        x[2] = 0.0
        x /= max(float(np.linalg.norm(x)), 1e-12)
        z = np.array([0.0, 0.0, 1.0])
        pose = np.eye(4)
        pose[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
        pose[:3, 3] = nodes.mean(axis=0)
        return pose

    def vertex_speed(self, data: mujoco.MjData) -> float:
        """Largest vertex speed (m/s, world) from the vertices' slide joints."""
        v = np.stack([data.qvel[self._dadr + k] for k in range(3)], axis=1)
        return float(np.linalg.norm(v, axis=1).max())

    def set_vertices(self, data: mujoco.MjData, positions: np.ndarray) -> None:
        """Place the vertices at ``positions`` (N,3, world metres), at rest."""
        positions = np.asarray(positions, dtype=float).reshape(self.num_vertices, 3)
        offset = positions - self._rest
        for k in range(3):
            data.qpos[self._qadr + k] = offset[:, k]
            data.qvel[self._dadr + k] = 0.0

    def flat(self, center: np.ndarray, yaw: float, scale: float = 1.0) -> np.ndarray:
        """Vertices (N,3) of the flat towel on the table: centre (x, y) metres, grid ix axis at ``yaw`` radians,
        spacing ``scale * spacing`` (see :meth:`set_scale`)."""
        return self.tented(center, yaw, height=0.0, scale=scale)

    def tented(self, center: np.ndarray, yaw: float, height: float, position: float = 0.5, width: float = 0.3,
               axis: int = 0, scale: float = 1.0) -> np.ndarray:
        """Vertices (N,3) of the towel with one straight ridge (a tent), edge lengths preserved exactly.

        The ridge runs across grid ``axis`` (0: ix varies along the profile, 1: iy), its apex at the fraction
        ``position`` of the side, rising ``height`` metres over a half-width of ``width`` (fraction of the side). The
        footprint shrinks along ``axis`` accordingly (an isometric bend, so the flex starts unstrained). ``scale``
        multiplies the vertex spacing (the towel must have been rescaled with :meth:`set_scale`).
        """
        c = self.config
        n, sp = c.count, c.spacing * scale
        # per-edge headings of the profile: up before the apex, down after it, flat outside the tent
        s_mid = (np.arange(n - 1) + 0.5) / (n - 1)
        half = max(width, 1e-6)
        slope = np.arcsin(np.clip(height / max(half * c.size * scale, 1e-9), 0.0, 0.95))
        theta = np.where(np.abs(s_mid - position) < half, np.where(s_mid < position, slope, -slope), 0.0)
        u = np.concatenate([[0.0], np.cumsum(sp * np.cos(theta))])
        z = np.concatenate([[0.0], np.cumsum(sp * np.sin(theta))])
        z = np.maximum(z, 0.0)
        u -= 0.5 * u[-1]
        v = (np.arange(n) - 0.5 * (n - 1)) * sp
        ix, iy = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        if axis == 0:
            lx, ly, lz = u[ix], v[iy], z[ix]
        else:
            lx, ly, lz = v[ix], u[iy], z[iy]
        cy, sy = np.cos(yaw), np.sin(yaw)
        pts = np.stack([center[0] + cy * lx - sy * ly, center[1] + sy * lx + cy * ly, c.radius + lz], axis=-1)
        return pts.reshape(-1, 3)
