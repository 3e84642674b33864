"""A rigid banana: a curved chain of capsules in one free body, lying flat on the table.

Banana frame (metres): origin on the centre line at its middle, x along the chord (stem at -x), y towards the inside
of the curve (the tips bend towards +y), z up; the centre line lies in the frame's xy plane at z = 0, so a banana
resting on the table has its origin ``middle radius`` above it. The centre line is a circular arc of radius
``arc_radius`` spanning ``2 * half_angle``; ``segments`` capsules join consecutive arc points, their radii tapering
from ``radius`` in the middle to ``tip_radius`` at the ends; the mass is split by capsule volume.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE, CONTACT_RIGID
from .base import SceneObject
from .rigid import body_pose


@dataclass(frozen=True)
class BananaConfig:
    """Banana shape and mass (SI units): centre-line arc radius (metres) and half angle (radians) - the chord is
    ``2 arc_radius sin(half_angle)`` (0.11 m by default, the tips 1.5 cm off it) -, capsule count, middle and tip
    capsule radii (metres), mass (kg), friction, colour."""

    arc_radius: float = 0.11
    half_angle: float = np.deg2rad(30.0)
    segments: int = 4
    radius: float = 0.014
    tip_radius: float = 0.009
    mass: float = 0.12
    friction: float = 1.0
    rgba: tuple[float, float, float, float] = (0.95, 0.82, 0.2, 1.0)


class Banana(SceneObject):
    """The banana. ``nodes``: 9 points along the centre line (stem to tip) and 2 points on the middle's top and
    bottom surface (11, 3), world, metres; ``pose``: the body frame."""

    soft = False

    def __init__(self, name: str = "banana", config: BananaConfig | None = None) -> None:
        self.name = name
        self.config = config or BananaConfig()
        c = self.config
        self.centre_line = self._arc(np.linspace(-c.half_angle, c.half_angle, c.segments + 1))
        line = self._arc(np.linspace(-c.half_angle, c.half_angle, 9))
        #: node coordinates in the body frame (11, 3)
        self.local_nodes = np.concatenate([line, [[0.0, 0.0, c.radius], [0.0, 0.0, -c.radius]]])

    def _arc(self, t: np.ndarray) -> np.ndarray:
        r = self.config.arc_radius
        return np.stack([r * np.sin(t), r * (1.0 - np.cos(t)), np.zeros_like(t)], axis=1)

    def segment_radii(self) -> np.ndarray:
        """Capsule radius of each segment (metres): ``radius`` in the middle, ``tip_radius`` at the ends."""
        c = self.config
        mid = (np.arange(c.segments) + 0.5) / c.segments * 2.0 - 1.0  # -1 .. 1 along the banana
        return c.radius + (c.tip_radius - c.radius) * np.abs(mid)

    def grasp_targets(self) -> list[str]:
        return [self.name]

    def mjcf(self) -> str:
        c = self.config
        radii = self.segment_radii()
        lengths = np.linalg.norm(np.diff(self.centre_line, axis=0), axis=1)
        volume = np.pi * radii**2 * lengths + 4.0 / 3.0 * np.pi * radii**3
        masses = c.mass * volume / volume.sum()
        rgba = " ".join(str(v) for v in c.rgba)
        geoms = []
        for i in range(c.segments):
            a, b = self.centre_line[i], self.centre_line[i + 1]
            geoms.append(
                f'<geom name="{self.name}_seg{i}" type="capsule" fromto="{a[0]:.6f} {a[1]:.6f} 0 {b[0]:.6f} '
                f'{b[1]:.6f} 0" size="{radii[i]:.5f}" mass="{masses[i]:.6f}" rgba="{rgba}" '
                f'friction="{c.friction} 0.01 0.0001" condim="4" contype="{CONTACT_RIGID}" '
                f'conaffinity="{CONTACT_RIGID | CONTACT_DEFORMABLE}" solref="0.004 1"/>')
        return f"""
    <body name="{self.name}" pos="0.3 0.2 {c.radius}">
      <freejoint name="{self.name}_joint"/>
      {"".join(geoms)}
    </body>"""

    def bind(self, model: mujoco.MjModel) -> None:
        self.body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.name)
        if self.body_id < 0:
            raise ValueError(f"body {self.name!r} not in the model")
        self.geom_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{self.name}_seg{i}")
                                  for i in range(self.config.segments)])
        jnt = model.body_jntadr[self.body_id]
        self._qadr = int(model.jnt_qposadr[jnt])
        self._dadr = int(model.jnt_dofadr[jnt])

    def pose(self, data: mujoco.MjData) -> np.ndarray:
        return body_pose(data, self.body_id)

    def nodes(self, data: mujoco.MjData) -> np.ndarray:
        pose = self.pose(data)
        return self.local_nodes @ pose[:3, :3].T + pose[:3, 3]

    def segmentation(self) -> tuple[int, int]:
        return int(mujoco.mjtObj.mjOBJ_GEOM), int(self.geom_ids[len(self.geom_ids) // 2])

    def centre(self, data: mujoco.MjData) -> np.ndarray:
        """World position of the banana's centre (the mean of its centre-line nodes), metres."""
        return self.nodes(data)[:9].mean(axis=0)

    def footprint(self, data: mujoco.MjData) -> np.ndarray:
        """Centre-line points (9, 2), world xy, metres (for overlap checks)."""
        return self.nodes(data)[:9, :2]

    def set_pose(self, data: mujoco.MjData, xy: np.ndarray, yaw: float) -> None:
        """Lay the banana flat at rest: frame origin over ``xy`` (world metres), chord at heading ``yaw`` radians."""
        data.qpos[self._qadr:self._qadr + 3] = [xy[0], xy[1], float(self.segment_radii().max()) + 0.0005]
        data.qpos[self._qadr + 3:self._qadr + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        data.qvel[self._dadr:self._dadr + 6] = 0.0
