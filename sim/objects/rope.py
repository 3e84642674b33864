"""A rope lying on the table: a ``flexcomp type="grid" dim="1"`` discrete elastic rod (bending + twist).

Vertices are bodies ``<name>_<i>`` (i = 0 .. n-1, end to end) with three world-aligned slide joints each, children of
a fixed root body; per-edge twist joints are added by MuJoCo. Stiff edge equality constraints (solref 4 ms, solimp
0.99-0.999) keep the length: at most 0.1% stretch while the rope is dragged by one end (8.5% with the default
solref). The rest shape is straight along the world x axis, centred on the root. :meth:`Rope.set_vertices`
places the rope in any shape (world metres); the rod's reference frames are in ``mjData.plastic`` (saved by
``mjSTATE_PHYSICS``). Requires ``integrator="discrete"``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE
from .base import FlexObject


@dataclass(frozen=True)
class RopeConfig:
    """Rope parameters (SI units)."""

    num_vertices: int = 25
    length: float = 0.48  # metres, first to last vertex
    radius: float = 0.008  # metres
    mass: float = 0.08  # kg, total
    young: float = 3e4  # Pa: low bending stiffness, keeps the shape it is laid in
    poisson: float = 0.3
    damping: float = 0.002  # elastic damping, s
    friction: float = 1.0  # sliding friction coefficient
    condim: int = 3  # contact dimensionality; 4 adds torsional friction (keeps a pinched rope from rolling out)
    rgba: tuple[float, float, float, float] = (0.85, 0.25, 0.15, 1.0)


class Rope(FlexObject):
    """Rope object. ``nodes`` are all vertices in index order (N,3), world, metres."""

    soft = True

    def __init__(self, name: str = "rope", config: RopeConfig | None = None) -> None:
        self.name = name
        self.config = config or RopeConfig()

    @property
    def num_vertices(self) -> int:
        return self.config.num_vertices

    @property
    def spacing(self) -> float:
        return self.config.length / (self.config.num_vertices - 1)

    def grasp_targets(self) -> list[str]:
        return [f"{self.name}_{i}" for i in range(self.config.num_vertices)]

    # --- build ------------------------------------------------------------------------------------------------------
    def mjcf(self) -> str:
        """Worldbody fragment."""
        c = self.config
        rgba = " ".join(str(v) for v in c.rgba)
        return f"""
    <body name="{self.name}_root" pos="0.5 0 {c.radius}">
      <flexcomp name="{self.name}" type="grid" dim="1" count="{c.num_vertices} 1 1"
        spacing="{self.spacing} {self.spacing} {self.spacing}" radius="{c.radius}" mass="{c.mass}" rgba="{rgba}">
        <edge equality="true" solref="0.004 1" solimp="0.99 0.999 0.001"/>
        <elasticity young="{c.young}" poisson="{c.poisson}" damping="{c.damping}"/>
        <contact condim="{c.condim}" friction="{c.friction} 0.005 0.0001" contype="{CONTACT_DEFORMABLE}"
          conaffinity="{CONTACT_DEFORMABLE}" selfcollide="none" solref="0.004 1"/>
      </flexcomp>
    </body>"""

    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve ids in the compiled model."""
        self.bind_flex(model)
        self.body_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)
                                  for b in self.grasp_targets()])
        self._qadr = np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in self.body_ids])
        self._vadr_dof = np.array([model.jnt_dofadr[model.body_jntadr[b]] for b in self.body_ids])
        root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{self.name}_root")
        # vertex position at zero slide displacement: root pos + body offset (the root is not rotated)
        self._rest = model.body_pos[root] + model.body_pos[self.body_ids]
        twist = [j for j in range(model.njnt) if model.joint(j).name.startswith(f"{self.name}_twist")]
        self._twist_qadr = np.array([model.jnt_qposadr[j] for j in twist], dtype=int)
        self._twist_dadr = np.array([model.jnt_dofadr[j] for j in twist], dtype=int)

    # --- runtime ----------------------------------------------------------------------------------------------------
    def vertex_speeds(self, data: mujoco.MjData) -> np.ndarray:
        """Speed of every vertex (N,), m/s (world frame, from the slide joints' velocities)."""
        v = np.stack([data.qvel[self._vadr_dof + k] for k in range(3)], axis=1)
        return np.linalg.norm(v, axis=1)

    def set_vertices(self, data: mujoco.MjData, positions: np.ndarray) -> None:
        """Place the vertices at ``positions`` (N,3, world metres), at rest (zero velocity, zero twist)."""
        positions = np.asarray(positions, dtype=float).reshape(self.config.num_vertices, 3)
        offset = positions - self._rest
        for k in range(3):
            data.qpos[self._qadr + k] = offset[:, k]
            data.qvel[self._vadr_dof + k] = 0.0
        data.qpos[self._twist_qadr] = 0.0
        data.qvel[self._twist_dadr] = 0.0

    def straight(self, center: np.ndarray, yaw: float) -> np.ndarray:
        """Vertices (N,3) of a straight rope on the table: centre (x, y) metres, direction ``yaw`` radians."""
        s = (np.arange(self.config.num_vertices) - (self.config.num_vertices - 1) / 2) * self.spacing
        d = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        pts = np.asarray([center[0], center[1], self.config.radius])[None] + s[:, None] * d[None]
        return pts

    def polyline(self, start: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """Vertices (N,3) from ``start`` (x, y) following per-edge ``headings`` ((N-1,) radians) at the edge length."""
        steps = np.stack([np.cos(headings), np.sin(headings)], axis=1) * self.spacing
        xy = np.concatenate([np.asarray(start, float)[None, :2], np.asarray(start, float)[None, :2]
                             + np.cumsum(steps, axis=0)])
        return np.concatenate([xy, np.full((len(xy), 1), self.config.radius)], axis=1)
