"""A surgical thread (a thin discrete elastic rod) and a rigid ring on a post, for threading.

* :class:`Thread` - a :class:`~softmimicgen.sim.objects.rope.Rope` at millimetre scale: ``flexcomp type="grid" dim="1"``
  with bending and twist (``<elasticity>``, needs ``integrator="discrete"``), vertex 0 is the **tip**. Default: 21
  vertices over 40 mm (2 mm spacing), 0.5 mm radius, 0.1 g, Young's modulus 2e5 Pa (bending stiffness
  ``E pi r^4 / 4`` ~ 1e-8 N m^2: a 6 mm free lead droops < 0.1 mm, while table friction (0.8) keeps most of a
  bend it is laid in - at 1e7 Pa a 40 deg bend straightened fully within 0.2 s).
* :class:`Ring` - a rigid torus built from capsules (a torus mesh would be convexified and lose its hole), on a post
  beside it, held by a **mocap** body so that its pose is part of the simulation state (``mocap_pos``/``mocap_quat``)
  and never moves. Ring frame: origin at the ring centre, **x = the ring axis** (the passing direction), z up. Default:
  inner radius 4 mm (an 8 mm hole), tube radius 0.6 mm, 16 capsules, centre 7 mm above the table. Nodes: the 16
  capsule joints on the tube centre line + the centre + two points on the axis (19 points, ring frame fixed).

Units: metres, radians, kilograms. Collision masks as :mod:`softmimicgen.sim.arena` (the ring is a rigid object: it
touches the thread, the table and the robot).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE, CONTACT_RIGID
from .base import SceneObject
from .rope import Rope, RopeConfig

THREAD_CONFIG = RopeConfig(num_vertices=21, length=0.04, radius=0.0005, mass=1e-4, young=2e5, poisson=0.3,
                           damping=0.002, friction=0.8, condim=3, rgba=(0.15, 0.35, 0.85, 1.0))


class Thread(Rope):
    """The thread: a millimetre-scale rope; vertex 0 is the tip. ``nodes`` (21,3), world, metres."""

    def __init__(self, name: str = "thread", config: RopeConfig | None = None) -> None:
        super().__init__(name, config or THREAD_CONFIG)

    def mjcf(self) -> str:
        """The rope's fragment with millimetre contact settings: impedance 0.95-0.99 over 0.1 mm (the default 1 mm
        width lets the 0.5 mm thread sink ~0.4 mm into the table while it is dragged; now < 0.15 mm)."""
        return super().mjcf().replace('selfcollide="none"', 'selfcollide="none" solimp="0.95 0.99 0.0001"')

    def tangent(self, data: mujoco.MjData, index: int) -> np.ndarray:
        """Unit direction (3,) of the thread at vertex ``index``, pointing towards the tip (vertex 0)."""
        p = self.nodes(data)
        a, b = p[min(index + 1, len(p) - 1)], p[max(index - 1, 0)]
        d = b - a
        return d / max(np.linalg.norm(d), 1e-12)


@dataclass(frozen=True)
class RingConfig:
    """Ring parameters (metres)."""

    inner_radius: float = 0.004
    tube_radius: float = 0.0006
    segments: int = 16
    height: float = 0.007  # ring centre above the table
    post_radius: float = 0.0008
    rgba: tuple[float, float, float, float] = (0.85, 0.7, 0.2, 1.0)


class Ring(SceneObject):
    """A rigid ring on a post, on a mocap body (pose in the simulation state). See the module doc for its frame."""

    soft = False

    def __init__(self, name: str = "ring", config: RingConfig | None = None) -> None:
        self.name = name
        self.config = config or RingConfig()
        c = self.config
        rc = c.inner_radius + c.tube_radius  # tube centre-line radius
        ang = 2 * np.pi * np.arange(c.segments) / c.segments
        #: tube centre-line points in the ring frame (the ring lies in the local y-z plane)
        self.circle = np.stack([np.zeros_like(ang), rc * np.cos(ang), rc * np.sin(ang)], axis=1)
        self.local_nodes = np.concatenate([self.circle, [[0.0, 0.0, 0.0], [0.005, 0.0, 0.0], [-0.005, 0.0, 0.0]]])

    def mjcf(self) -> str:
        c = self.config
        rgba = " ".join(str(v) for v in c.rgba)
        geoms = []
        n = len(self.circle)
        for i in range(n):
            a, b = self.circle[i], self.circle[(i + 1) % n]
            geoms.append(f'<geom name="{self.name}_seg{i}" type="capsule" fromto="{a[0]} {a[1]:.6f} {a[2]:.6f} '
                         f'{b[0]} {b[1]:.6f} {b[2]:.6f}" size="{c.tube_radius}" rgba="{rgba}" '
                         f'contype="{CONTACT_RIGID}" conaffinity="{CONTACT_RIGID | CONTACT_DEFORMABLE}" condim="3" '
                         f'friction="0.3 0.005 0.0001" solref="0.004 1"/>')
        rc = c.inner_radius + c.tube_radius
        post_y = -(rc + c.tube_radius + c.post_radius)
        geoms.append(f'<geom name="{self.name}_post" type="capsule" fromto="0 {post_y} {-c.height} 0 {post_y} 0" '
                     f'size="{c.post_radius}" rgba="0.5 0.5 0.55 1" contype="{CONTACT_RIGID}" '
                     f'conaffinity="{CONTACT_RIGID | CONTACT_DEFORMABLE}" condim="3"/>')
        geoms.append(f'<geom name="{self.name}_arm" type="capsule" fromto="0 {post_y} 0 0 {-rc} 0" '
                     f'size="{c.post_radius * 0.8}" rgba="0.5 0.5 0.55 1" contype="0" conaffinity="0" group="1"/>')
        return f"""
    <body name="{self.name}" mocap="true" pos="0.45 0.012 {c.height}">
      {"".join(geoms)}
    </body>"""

    def bind(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.name)
        self.mocap_id = int(model.body_mocapid[self.body_id])
        self.geom_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{self.name}_seg{i}")
                         for i in range(len(self.circle))]

    def set_pose(self, data: mujoco.MjData, xy: np.ndarray, axis_yaw: float) -> None:
        """Place the ring centre above table point ``xy`` (metres) with its axis (local x) at heading ``axis_yaw``
        radians (world)."""
        data.mocap_pos[self.mocap_id] = [xy[0], xy[1], self.config.height]
        data.mocap_quat[self.mocap_id] = [np.cos(axis_yaw / 2), 0.0, 0.0, np.sin(axis_yaw / 2)]

    def pose(self, data: mujoco.MjData) -> np.ndarray:
        """Ring frame (4x4, world): from the mocap pose (valid before ``mj_forward`` too)."""
        pose = np.eye(4)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, data.mocap_quat[self.mocap_id])
        pose[:3, :3] = rot.reshape(3, 3)
        pose[:3, 3] = data.mocap_pos[self.mocap_id]
        return pose

    def nodes(self, data: mujoco.MjData) -> np.ndarray:
        pose = self.pose(data)
        return self.local_nodes @ pose[:3, :3].T + pose[:3, 3]

    def segmentation(self) -> tuple[int, int]:
        return int(mujoco.mjtObj.mjOBJ_GEOM), int(self.geom_ids[0])

    def crossing(self, data: mujoco.MjData, points: np.ndarray) -> tuple[float | None, float]:
        """Where a polyline ``points`` (N,3, world; point 0 = the tip) crosses the ring's plane, walking from the
        tip: ``(radial distance of the first crossing from the ring axis, metres, or None if it never crosses,
        signed distance of point 0 past the plane along the ring axis, metres)``."""
        pose = self.pose(data)
        local = (np.asarray(points, float) - pose[:3, 3]) @ pose[:3, :3]
        u = local[:, 0]
        tip_past = float(u[0])
        for i in range(len(u) - 1):
            if (u[i] > 0.0) != (u[i + 1] > 0.0):
                s = u[i] / (u[i] - u[i + 1])
                p = local[i] + s * (local[i + 1] - local[i])
                return float(np.hypot(p[1], p[2])), tip_past
        return None, tip_past
