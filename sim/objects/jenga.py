"""A Jenga-like tower of rigid blocks with one pink block.

Frames and units (metres, radians): the tower frame has its origin on the table top (world z = 0) at the tower's
centre, z up, yaw about world z. Layer ``l`` (0 = bottom) holds 3 blocks side by side (slots 0, 1, 2 at tower-frame
``across = -w, 0, +w``); even layers run along the tower x axis (block centre ``(along, across)``), odd layers along
its y axis (centre ``(-across, along)``). Block ``(l, s)`` is body ``<name>_<l>_<s>`` with a free joint, except the
pink block, body ``<name>_pink``, which moves only in the table plane (slide x, slide y, hinge z; slides limited to
+-``pink_range`` around its slot so it always stays on the table). The pink block can be pushed out of its slot
along its length (``protrusion``, tower-frame +x for even layers) so that it sticks out of the tower face.

The footprint of the tower is the square ``[-L/2, L/2]^2`` of the tower frame (``L`` = block length); the tower frame
is measured from the bottom layer (:meth:`JengaTower.tower_frame`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE, CONTACT_RIGID
from .base import SceneObject
from .rigid import body_pose

#: nominal tower placement in the compiled model (world x, y), metres; ``set_pose`` moves it
NOMINAL_XY = (0.6, 0.0)


@dataclass(frozen=True)
class TowerConfig:
    """Tower geometry (SI units).

    Attributes:
        layers: number of layers.
        length, width, height: block size, metres (``3 * width == length``: a square tower).
        mass: block mass, kg.
        friction: block sliding friction.
        pink_layer, pink_slot: the pink block's layer and slot.
        pink_range: travel of the pink block's slide joints, metres (+-).
        pink_friction: friction of every pink-block contact (its geom has contact priority 1, so this value wins).
        pink_damping: viscous damping of the pink block's slide joints, N s/m.
    """

    layers: int = 4
    length: float = 0.10
    width: float = 0.10 / 3
    height: float = 0.02
    mass: float = 0.04
    friction: float = 0.4
    pink_layer: int = 3
    pink_slot: int = 0
    pink_range: float = 0.35
    pink_damping: float = 0.2
    pink_friction: float = 0.15


def yaw_quat(yaw: float) -> np.ndarray:
    """wxyz quaternion of a rotation by ``yaw`` radians about world z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def block_corners_xy(center: np.ndarray, yaw: float, length: float, width: float) -> np.ndarray:
    """(4,2) xy corners of a ``length x width`` rectangle centred at ``center`` (2,) with yaw ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    half = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [0.5 * length, 0.5 * width]
    return np.asarray(center)[:2] + half @ np.array([[c, s], [-s, c]])


def rect_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex quadrilaterals (4,2): True when they overlap."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


class JengaTower(SceneObject):
    """The tower (object ``"tower"``): every block except the pink one.

    ``nodes`` are the centres of the non-pink blocks, bottom layer first (3 * layers - 1, 3), world, metres.
    """

    soft = False
    #: no single geom: camera point clouds of the tower fall back to the base class's node resampling
    geom_id = -2

    def __init__(self, name: str = "tower", config: TowerConfig | None = None) -> None:
        self.name = name
        self.config = config or TowerConfig()
        c = self.config
        self.slots = [(layer, slot) for layer in range(c.layers) for slot in range(3)]
        self.pink_slot = (c.pink_layer, c.pink_slot)
        self.pink_body = f"{name}_pink"

    def block_body(self, layer: int, slot: int) -> str:
        return self.pink_body if (layer, slot) == self.pink_slot else f"{self.name}_{layer}_{slot}"

    def block_bodies(self) -> list[str]:
        """Non-pink block bodies, bottom layer first."""
        return [self.block_body(*ls) for ls in self.slots if ls != self.pink_slot]

    def grasp_targets(self) -> list[str]:
        return self.block_bodies()

    def local_pose(self, layer: int, slot: int, protrusion: float = 0.0) -> tuple[np.ndarray, float]:
        """Block centre (3,) and yaw (rad) in the tower frame; ``protrusion`` shifts the block along its length."""
        c = self.config
        across = (slot - 1) * (c.width + 0.0005)  # 0.5 mm gaps inside a layer: no initial contacts
        z = (layer + 0.5) * c.height
        if layer % 2 == 0:
            return np.array([protrusion, across, z]), 0.0
        return np.array([-across, protrusion, z]), 0.5 * np.pi

    # --- build ------------------------------------------------------------------------------------------------------
    def mjcf(self) -> str:
        """Worldbody fragment: all blocks at the nominal tower pose (``NOMINAL_XY``, yaw 0)."""
        c = self.config
        out = []
        size = f"{0.5 * c.length} {0.5 * c.width} {0.5 * c.height}"
        contact = (f'friction="{c.friction} 0.005 0.0001" condim="3" contype="{CONTACT_RIGID}" '
                   f'conaffinity="{CONTACT_RIGID | CONTACT_DEFORMABLE}"')
        for layer, slot in self.slots:
            local, lyaw = self.local_pose(layer, slot)
            pos = " ".join(f"{v:.6f}" for v in (NOMINAL_XY[0] + local[0], NOMINAL_XY[1] + local[1], local[2]))
            quat = " ".join(f"{v:.8f}" for v in yaw_quat(lyaw))
            name = self.block_body(layer, slot)
            geom_contact = contact
            if (layer, slot) == self.pink_slot:
                geom_contact = contact.replace(f'friction="{c.friction} ', f'priority="1" friction="{c.pink_friction} ')
                r, dmp = c.pink_range, c.pink_damping
                joints = (f'<joint name="{name}_x" type="slide" axis="1 0 0" range="{-r} {r}" damping="{dmp}"/>'
                          f'<joint name="{name}_y" type="slide" axis="0 1 0" range="{-r} {r}" damping="{dmp}"/>'
                          f'<joint name="{name}_yaw" type="hinge" axis="0 0 1" damping="0.0005"/>')
                rgba = "1 0.35 0.7 1"
            else:
                joints = f'<freejoint name="{name}_joint"/>'
                shade = 0.72 + 0.06 * ((layer + slot) % 3)
                rgba = f"{shade:.3f} {0.62 * shade:.3f} {0.38 * shade:.3f} 1"
            out.append(f"""
    <body name="{name}" pos="{pos}" quat="{quat}">
      {joints}
      <geom name="{name}_geom" type="box" size="{size}" mass="{c.mass}" rgba="{rgba}" {geom_contact}/>
    </body>""")
        return "".join(out)

    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve ids in the compiled model."""
        self.model = model
        self.body_ids = {ls: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.block_body(*ls))
                         for ls in self.slots}
        if min(self.body_ids.values()) < 0:
            raise ValueError("tower blocks missing from the model")
        self._free_qadr = {ls: int(model.jnt_qposadr[model.body_jntadr[b]]) for ls, b in self.body_ids.items()
                           if ls != self.pink_slot}
        self._free_dadr = {ls: int(model.jnt_dofadr[model.body_jntadr[b]]) for ls, b in self.body_ids.items()
                           if ls != self.pink_slot}
        pink = self.body_ids[self.pink_slot]
        j0 = model.body_jntadr[pink]
        self._pink_qadr = np.array([model.jnt_qposadr[j0 + k] for k in range(3)])
        self._pink_dadr = np.array([model.jnt_dofadr[j0 + k] for k in range(3)])
        self._pink_rest = model.body_pos[pink].copy()
        self._pink_rest_yaw = self.local_pose(*self.pink_slot)[1]
        self._nonpink = np.array([self.body_ids[ls] for ls in self.slots if ls != self.pink_slot])
        self._layer0 = np.array([self.body_ids[(0, s)] for s in range(3)])

    # --- runtime ----------------------------------------------------------------------------------------------------
    def set_pose(self, data: mujoco.MjData, xy: np.ndarray, yaw: float, protrusion: float) -> None:
        """Build the tower at (x, y) ``xy`` metres with yaw ``yaw`` radians, the pink block pushed out by
        ``protrusion`` metres along its length; everything at rest."""
        c, s = np.cos(yaw), np.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        origin = np.array([xy[0], xy[1], 0.0])
        for ls in self.slots:
            local, lyaw = self.local_pose(*ls, protrusion=protrusion if ls == self.pink_slot else 0.0)
            pos = origin + rot @ local
            if ls == self.pink_slot:
                # slides move along the nominal (world-aligned for even layers, else rotated) body axes
                rest_rot = np.array([[np.cos(lyaw), -np.sin(lyaw)], [np.sin(lyaw), np.cos(lyaw)]])
                data.qpos[self._pink_qadr[:2]] = rest_rot.T @ (pos[:2] - self._pink_rest[:2])
                data.qpos[self._pink_qadr[2]] = yaw
                data.qvel[self._pink_dadr] = 0.0
            else:
                q = self._free_qadr[ls]
                data.qpos[q:q + 3] = pos
                data.qpos[q + 3:q + 7] = yaw_quat(yaw + lyaw)
                data.qvel[self._free_dadr[ls]:self._free_dadr[ls] + 6] = 0.0

    def nodes(self, data: mujoco.MjData) -> np.ndarray:
        return data.xpos[self._nonpink].copy()

    def tower_frame(self, data: mujoco.MjData) -> tuple[np.ndarray, float]:
        """Tower centre (x, y) and yaw (rad) measured from the bottom layer (centroid, middle block's long axis)."""
        xy = data.xpos[self._layer0, :2].mean(axis=0)
        mid = data.xmat[self._layer0[1]].reshape(3, 3)
        return xy, float(np.arctan2(mid[1, 0], mid[0, 0]))

    def pose(self, data: mujoco.MjData) -> np.ndarray:
        """Tower frame (4x4, world)."""
        xy, yaw = self.tower_frame(data)
        pose = np.eye(4)
        c, s = np.cos(yaw), np.sin(yaw)
        pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        pose[:2, 3] = xy
        return pose

    def pink_speed(self, data: mujoco.MjData) -> float:
        """Horizontal speed of the pink block (m/s, world)."""
        return float(np.linalg.norm(data.qvel[self._pink_dadr[:2]]))

    def footprint(self, data: mujoco.MjData, margin: float) -> np.ndarray:
        """(4,2) world xy corners of the footprint square enlarged by ``margin`` metres on every side."""
        xy, yaw = self.tower_frame(data)
        side = self.config.length + 2 * margin
        return block_corners_xy(xy, yaw, side, side)

    def standing(self, data: mujoco.MjData, tol: float = 0.01) -> bool:
        """Every non-pink block within ``tol`` metres of its layer height."""
        h = self.config.height
        z = np.array([data.xpos[self.body_ids[ls]][2] - (ls[0] + 0.5) * h for ls in self.slots if ls != self.pink_slot])
        return bool(np.all(np.abs(z) < tol))


class PinkBlock(SceneObject):
    """The pink block of a :class:`JengaTower` (object ``"pink"``); its mjcf comes with the tower.

    ``nodes`` are its 8 corners followed by its 6 face centres (14,3), world, metres; the body frame is the block
    centre, x along its length.
    """

    soft = False

    def __init__(self, tower: JengaTower, name: str = "pink") -> None:
        self.name = name
        self.tower = tower
        c = tower.config
        half = np.array([0.5 * c.length, 0.5 * c.width, 0.5 * c.height])
        corners = np.array(list(itertools.product((-1, 1), repeat=3)), dtype=float) * half
        faces = np.concatenate([np.diag(half), -np.diag(half)])
        self.local_nodes = np.concatenate([corners, faces])

    def grasp_targets(self) -> list[str]:
        return [self.tower.pink_body]

    def mjcf(self) -> str:
        return ""

    def bind(self, model: mujoco.MjModel) -> None:
        self.body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.tower.pink_body)
        self.geom_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{self.tower.pink_body}_geom")

    def pose(self, data: mujoco.MjData) -> np.ndarray:
        return body_pose(data, self.body_id)

    def segmentation(self) -> tuple[int, int]:
        return int(mujoco.mjtObj.mjOBJ_GEOM), int(self.geom_id)

    def nodes(self, data: mujoco.MjData) -> np.ndarray:
        pose = self.pose(data)
        return self.local_nodes @ pose[:3, :3].T + pose[:3, 3]

    def corners_xy(self, data: mujoco.MjData) -> np.ndarray:
        """(4,2) world xy corners of the block's footprint."""
        c = self.tower.config
        rot = data.xmat[self.body_id].reshape(3, 3)
        return block_corners_xy(data.xpos[self.body_id, :2], float(np.arctan2(rot[1, 0], rot[0, 0])), c.length,
                                c.width)
