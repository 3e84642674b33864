"""A rigid open box (a basket) standing on the table: a floor and four walls, one static body.

The basket does not move in a task (it has no joint: nothing to integrate, and it only costs its contacts with what
falls into it), so its pose is fixed when the scene is built. Frames: the basket frame is centred on the floor's
underside (on the table top), x/y along the walls, z up; world, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE, CONTACT_RIGID
from .base import SceneObject


@dataclass(frozen=True)
class BasketConfig:
    """Basket geometry.

    Attributes:
        center: (x, y) of the basket centre on the table, world, metres.
        yaw: rotation about world z, radians.
        inner: inner size (x, y), metres.
        height: wall height above the table, metres.
        wall: wall and floor thickness, metres.
        rgba: colour.
    """

    center: tuple[float, float] = (0.14, 0.07)
    yaw: float = 0.0
    inner: tuple[float, float] = (0.14, 0.14)
    height: float = 0.06
    wall: float = 0.006
    rgba: tuple[float, float, float, float] = (0.75, 0.6, 0.35, 1.0)


class Basket(SceneObject):
    """A static open box. ``nodes``: its 8 outer corners and the 4 inner floor corners (12, 3), world, metres."""

    soft = False

    def __init__(self, name: str = "basket", config: BasketConfig | None = None) -> None:
        self.name = name
        self.config = config or BasketConfig()

    def mjcf(self) -> str:
        c = self.config
        ix, iy = c.inner[0] / 2, c.inner[1] / 2
        t, h = c.wall / 2, c.height / 2
        rgba = " ".join(str(v) for v in c.rgba)
        qw, qz = np.cos(c.yaw / 2), np.sin(c.yaw / 2)
        geoms = [("floor", (0.0, 0.0, t), (ix + c.wall, iy + c.wall, t)),
                 ("wall_px", (ix + t, 0.0, h), (t, iy + c.wall, h)),
                 ("wall_nx", (-ix - t, 0.0, h), (t, iy + c.wall, h)),
                 ("wall_py", (0.0, iy + t, h), (ix, t, h)), ("wall_ny", (0.0, -iy - t, h), (ix, t, h))]
        body = "".join(
            f'<geom name="{self.name}_{n}" type="box" pos="{p[0]} {p[1]} {p[2]}" size="{s[0]} {s[1]} {s[2]}" '
            f'rgba="{rgba}" contype="{CONTACT_RIGID}" conaffinity="{CONTACT_RIGID | CONTACT_DEFORMABLE}" '
            f'condim="3" friction="0.8 0.005 0.0001"/>' for n, p, s in geoms)
        return f"""
    <body name="{self.name}" pos="{c.center[0]} {c.center[1]} 0" quat="{qw} 0 0 {qz}">{body}</body>"""

    def bind(self, model: mujoco.MjModel) -> None:
        self.body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.name)
        if self.body_id < 0:
            raise ValueError(f"body {self.name!r} not in model")
        self.floor_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{self.name}_floor")
        c = self.config
        ox, oy = c.inner[0] / 2 + c.wall, c.inner[1] / 2 + c.wall
        ix, iy = c.inner[0] / 2, c.inner[1] / 2
        corners = [(sx * ox, sy * oy, z) for z in (0.0, c.height) for sx in (-1, 1) for sy in (-1, 1)]
        corners += [(sx * ix, sy * iy, c.wall) for sx in (-1, 1) for sy in (-1, 1)]
        self._local = np.asarray(corners, float)

    def pose(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """The basket frame (4x4, world); static, so it does not depend on ``data``."""
        c = self.config
        cy, sy = np.cos(c.yaw), np.sin(c.yaw)
        pose = np.eye(4)
        pose[:3, :3] = [[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]]
        pose[:3, 3] = [c.center[0], c.center[1], 0.0]
        return pose

    def nodes(self, data: mujoco.MjData) -> np.ndarray:
        pose = self.pose(data)
        return self._local @ pose[:3, :3].T + pose[:3, 3]

    def to_local(self, data: mujoco.MjData, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) in the basket frame (metres)."""
        pose = self.pose(data)
        return (np.asarray(points, float) - pose[:3, 3]) @ pose[:3, :3]

    def contains(self, data: mujoco.MjData, point: np.ndarray, margin: float = 0.0) -> bool:
        """Whether ``point`` (world) lies inside the inner walls (shrunk by ``margin`` metres) and below the rim."""
        p = self.to_local(data, point)
        c = self.config
        return bool(abs(p[0]) <= c.inner[0] / 2 - margin and abs(p[1]) <= c.inner[1] / 2 - margin
                    and 0.0 <= p[2] <= c.height)

    def above(self, data: mujoco.MjData, point: np.ndarray, clearance: float = 0.0) -> bool:
        """Whether ``point`` (world) lies over the basket's footprint (outer walls) and ``clearance`` metres above
        the rim."""
        p = self.to_local(data, point)
        c = self.config
        return bool(abs(p[0]) <= c.inner[0] / 2 + c.wall and abs(p[1]) <= c.inner[1] / 2 + c.wall
                    and p[2] >= c.height + clearance)

    def footprint_overlap(self, data: mujoco.MjData, points: np.ndarray, margin: float = 0.0) -> bool:
        """Whether any of ``points`` (world, (N, 3)) lies over the outer footprint grown by ``margin`` metres."""
        p = self.to_local(data, points)
        c = self.config
        return bool(np.any((np.abs(p[:, 0]) <= c.inner[0] / 2 + c.wall + margin)
                           & (np.abs(p[:, 1]) <= c.inner[1] / 2 + c.wall + margin)))
