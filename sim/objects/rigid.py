"""Rigid props with a free joint; their registration nodes are points fixed on the body."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE, CONTACT_RIGID
from .base import SceneObject


def body_pose(data: mujoco.MjData, body_id: int) -> np.ndarray:
    """Pose (4x4, world, metres) of a body from ``data.xpos`` / ``data.xmat``."""
    pose = np.eye(4)
    pose[:3, :3] = data.xmat[body_id].reshape(3, 3)
    pose[:3, 3] = data.xpos[body_id]
    return pose


@dataclass(frozen=True)
class CubeConfig:
    """Cube parameters (SI units)."""

    half_size: float = 0.022  # metres
    mass: float = 0.08  # kg
    friction: float = 1.2
    rgba: tuple[float, float, float, float] = (0.2, 0.4, 0.9, 1.0)


class Cube(SceneObject):
    """A free cube. ``nodes`` are its 8 corners followed by its 6 face centres (14,3), world, metres; the body frame is
    the cube centre, axes along the edges."""

    soft = False

    def __init__(self, name: str, config: CubeConfig | None = None) -> None:
        self.name = name
        self.config = config or CubeConfig()
        h = self.config.half_size
        corners = np.array(list(itertools.product((-h, h), repeat=3)), dtype=float)
        faces = np.concatenate([np.eye(3) * h, -np.eye(3) * h])
        #: node coordinates in the body frame (14,3)
        self.local_nodes = np.concatenate([corners, faces])

    def grasp_targets(self) -> list[str]:
        return [self.name]

    def mjcf(self) -> str:
        c = self.config
        rgba = " ".join(str(v) for v in c.rgba)
        return f"""
    <body name="{self.name}" pos="0.5 0 {c.half_size}">
      <freejoint name="{self.name}_joint"/>
      <geom name="{self.name}_geom" type="box" size="{c.half_size} {c.half_size} {c.half_size}" mass="{c.mass}"
        rgba="{rgba}" friction="{c.friction} 0.01 0.0001" condim="4" contype="{CONTACT_RIGID}"
        conaffinity="{CONTACT_RIGID | CONTACT_DEFORMABLE}" solref="0.004 1"/>
    </body>"""

    def bind(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.name)
        self.geom_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{self.name}_geom")
        jnt = model.body_jntadr[self.body_id]
        self._qadr = int(model.jnt_qposadr[jnt])
        self._dadr = int(model.jnt_dofadr[jnt])

    def pose(self, data: mujoco.MjData) -> np.ndarray:
        """Body pose (4x4, world)."""
        return body_pose(data, self.body_id)

    def segmentation(self) -> tuple[int, int]:
        return int(mujoco.mjtObj.mjOBJ_GEOM), int(self.geom_id)

    def nodes(self, data: mujoco.MjData) -> np.ndarray:
        pose = self.pose(data)
        return self.local_nodes @ pose[:3, :3].T + pose[:3, 3]

    def set_pose(self, data: mujoco.MjData, pos: np.ndarray, yaw: float) -> None:
        """Place the cube at ``pos`` (3, world metres) rotated by ``yaw`` radians about world z, at rest."""
        data.qpos[self._qadr:self._qadr + 3] = pos
        data.qpos[self._qadr + 3:self._qadr + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        data.qvel[self._dadr:self._dadr + 6] = 0.0
