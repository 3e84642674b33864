"""A whip: a rigid handle (a free body) plus a discrete elastic rod (``flexcomp type="grid" dim="1"``).

Names get the prefix ``<name>/``: body ``<name>/handle`` (free joint ``<name>/handle_joint``), flex ``<name>/rod``,
free vertex bodies ``<name>/rod_<k>``. :meth:`Whip.add_to_spec` puts the handle into the world as a free body; the
task places it in the hand at reset (:meth:`Whip.place`) and holds it there either by friction between the finger
pads (``pinch``) or with an attach-on-close weld (``attach``).

Frames (metres): the handle frame has its origin at the handle's centre and +z along the handle towards the rod.
The handle is a ``handle_width`` square box of ``handle_length`` along z (a collision geom: rigid contact bits, so the
finger pads and the table touch it, the rod does not); the rod continues along +z, vertex ``k`` at ``z =
handle_length / 2 + (k - pinned + 1) * spacing``. The first ``pinned`` vertices are pinned to the handle (carried
rigidly), so the rod leaves the handle tangentially; the others have three slide joints in the handle frame. The rod's
reference frames live in ``mjData.plastic`` (``mjSTATE_INTEGRATION`` includes them). The edge constraints use a stiff
solref/solimp: with the defaults a hanging rod stretches by ~25 %. Needs ``integrator="discrete"``.

Per-episode shape (:meth:`Whip.set_shape`, kept in ``mjModel`` and carried by :meth:`Whip.model_state`): the free
part of the rod (from the handle end to the tip) is ``length_scale`` x its built length (rest edge lengths
``flexedge_length0``; mass unchanged), its bending stiffness is ``stiffness_scale`` x the built one (the bending
coefficients in ``flex_bending`` are linear in Young's modulus), and ``tip_mass`` kg is added to the tip vertex.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE, CONTACT_RIGID
from .base import FlexObject


@dataclass(frozen=True)
class WhipConfig:
    """Whip geometry and material as built (SI units); per-episode changes go through :meth:`Whip.set_shape`.

    Attributes:
        num_vertices: rod vertices, including the pinned ones.
        length: rod length from vertex 0 to the tip, metres (vertex 0 lies ``spacing`` inside the handle).
        radius: rod radius, metres.
        mass: rod mass, kg.
        young: Young's modulus, Pa (bending stiffness ``young * pi r^4 / 4``); ~5e6 gives a springy whip that hangs
            almost straight at rest and trails behind a fast swing.
        damping: elasticity damping, s.
        pinned: vertices pinned to the handle (2 fixes the tangent at the handle).
        handle_length: handle length along its axis, metres.
        handle_width: side of the handle's square cross-section, metres (the fingers close across it).
        handle_mass: handle mass, kg.
        handle_friction: sliding friction of the handle (the finger pads hold it by friction in ``pinch`` mode).
        friction: rod sliding friction.
        drag: viscous damping of every free vertex's slide joints (relative to the handle), N s/m: damps the
            pendulum swing after a carry (a stand-in for air drag).
    """

    num_vertices: int = 21
    length: float = 0.36
    radius: float = 0.006
    mass: float = 0.05
    young: float = 5e6
    damping: float = 0.002
    pinned: int = 2
    handle_length: float = 0.06
    handle_width: float = 0.02
    handle_mass: float = 0.02
    handle_friction: float = 1.0
    friction: float = 0.3
    drag: float = 0.01
    rgba: tuple[float, float, float, float] = (0.45, 0.25, 0.1, 1.0)

    @property
    def spacing(self) -> float:
        return self.length / (self.num_vertices - 1)

    @property
    def free_length(self) -> float:
        """Built rod length from the handle end to the tip, metres."""
        return (self.num_vertices - self.pinned) * self.spacing

    @property
    def reach(self) -> float:
        """Distance from the handle centre to the rod tip when straight and unscaled, metres."""
        return 0.5 * self.handle_length + self.free_length


class Whip(FlexObject):
    """Whip object. ``nodes`` are all rod vertices, handle end (0) to tip (N-1), world, metres."""

    soft = True

    @property
    def flex_name(self) -> str:
        return f"{self.name}/rod"

    def __init__(self, name: str = "whip", config: WhipConfig | None = None) -> None:
        self.name = name
        self.config = config or WhipConfig()
        self.length_scale, self.stiffness_scale, self.tip_mass = 1.0, 1.0, 0.0

    @property
    def num_vertices(self) -> int:
        return self.config.num_vertices

    @property
    def handle_body(self) -> str:
        return f"{self.name}/handle"

    def grasp_targets(self) -> list[str]:
        """The handle (attach mode welds it to the hand)."""
        return [self.handle_body]

    def mjcf(self) -> str:
        """Nothing goes into the world body as XML (see :meth:`add_to_spec`)."""
        return ""

    def child_xml(self, young: float | None = None) -> str:
        """A stand-alone MJCF whose free body ``handle`` holds the handle geom and the pinned rod."""
        c = self.config
        sp = c.spacing
        # grid is centred on pos and laid along its local x; euler "0 -90 0" turns local x into the handle's +z
        centre = 0.5 * c.handle_length + (0.5 * (c.num_vertices - 1) - c.pinned + 1) * sp
        pins = " ".join(str(i) for i in range(c.pinned))
        rgba = " ".join(str(v) for v in c.rgba)
        hw, hl = 0.5 * c.handle_width, 0.5 * c.handle_length
        return f"""
<mujoco>
  <worldbody>
    <body name="handle">
      <freejoint name="handle_joint"/>
      <geom name="handle_geom" type="box" size="{hw} {hw} {hl}" rgba="0.25 0.15 0.05 1" mass="{c.handle_mass}"
        friction="{c.handle_friction} 0.01 0.0001" condim="4" contype="{CONTACT_RIGID}" conaffinity="0"/>
      <flexcomp name="rod" type="grid" dim="1" count="{c.num_vertices} 1 1" spacing="{sp} {sp} {sp}"
        pos="0 0 {centre}" euler="0 -90 0" mass="{c.mass}" radius="{c.radius}" rgba="{rgba}">
        <edge equality="true" solref="0.004 1" solimp="0.99 0.999 0.001"/>
        <elasticity young="{young or c.young}" poisson="0.3" damping="{c.damping}"/>
        <contact condim="3" friction="{c.friction} 0.005 0.0001" contype="{CONTACT_DEFORMABLE}"
          conaffinity="{CONTACT_DEFORMABLE}" selfcollide="none" solref="0.004 1"/>
        <pin id="{pins}"/>
      </flexcomp>
    </body>
  </worldbody>
</mujoco>"""

    def add_to_spec(self, spec: mujoco.MjSpec) -> None:
        """Add the whip to the world as a free body (placed at reset by :meth:`place`)."""
        child = mujoco.MjSpec.from_string(self.child_xml())
        frame = spec.worldbody.add_frame(pos=[0.4, 0.0, 0.5])
        frame.attach_body(child.body("handle"), f"{self.name}/", "")

    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve ids in the compiled model and record the built shape."""
        self.bind_flex(model)
        c = self.config
        self.handle_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.handle_body)
        jnt = model.body_jntadr[self.handle_id]
        self._handle_qadr = int(model.jnt_qposadr[jnt])
        self._handle_dadr = int(model.jnt_dofadr[jnt])
        # rest lengths of the free edges (from the last pinned vertex on; the pinned-pinned edges stay)
        e0 = int(model.flex_edgeadr[self.flex_id])
        self._edges = np.arange(e0 + c.pinned - 1, e0 + int(model.flex_edgenum[self.flex_id]))
        self._length0 = model.flexedge_length0[self._edges].copy()
        # bending coefficients: the entries of flex_bending that scale with Young's modulus (found by building the
        # rod once more at twice the modulus; the other entries are vertex indices and flags)
        b0 = int(model.flex_bendingadr[self.flex_id])
        ref = mujoco.MjModel.from_xml_string(self.child_xml(young=2 * c.young))
        n = ref.flex_bending.shape[0]
        self._bend = slice(b0, b0 + n)
        self._bending0 = model.flex_bending[self._bend].copy()
        self._bend_mask = ~np.isclose(ref.flex_bending, self._bending0)
        tip = int(model.flex_vertbodyid[self._vadr + c.num_vertices - 1])
        self._tip_body, self._tip_mass0 = tip, float(model.body_mass[tip])
        # slide joints of the free vertices: (qpos address, axis in the handle frame, rest z in the handle frame)
        self._slides = []
        for k in range(c.pinned, c.num_vertices):
            body = int(model.flex_vertbodyid[self._vadr + k])
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, model.body_quat[body])
            for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]):
                axis = rot.reshape(3, 3) @ model.jnt_axis[j]
                self._slides.append((int(model.jnt_qposadr[j]), axis, float(model.body_pos[body][2])))
                model.dof_damping[model.jnt_dofadr[j]] = c.drag
        self.set_shape(1.0, 1.0, 0.0)

    # --- per-episode shape ------------------------------------------------------------------------------------------
    def set_shape(self, length_scale: float, stiffness_scale: float, tip_mass: float) -> None:
        """Rod free length x ``length_scale``, bending stiffness x ``stiffness_scale``, ``tip_mass`` kg added at the
        tip (edits ``mjModel``; see the module doc)."""
        self.length_scale, self.stiffness_scale, self.tip_mass = float(length_scale), float(stiffness_scale), \
            float(tip_mass)
        m = self.model
        m.flexedge_length0[self._edges] = self._length0 * self.length_scale
        m.flex_bending[self._bend] = np.where(self._bend_mask, self._bending0 * self.stiffness_scale, self._bending0)
        m.body_mass[self._tip_body] = self._tip_mass0 + self.tip_mass

    def reset(self, data: mujoco.MjData) -> None:
        self.set_shape(1.0, 1.0, 0.0)

    def model_state(self) -> np.ndarray:
        return np.array([self.length_scale, self.stiffness_scale, self.tip_mass])

    def set_model_state(self, state: np.ndarray) -> None:
        self.set_shape(*(float(v) for v in state[:3]))

    def place(self, data: mujoco.MjData, handle_pose: np.ndarray) -> None:
        """Put the handle at ``handle_pose`` (4x4, world) with the rod straight along the handle's +z at the current
        length scale, at rest."""
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(handle_pose[:3, :3]).ravel())
        a = self._handle_qadr
        data.qpos[a:a + 3] = handle_pose[:3, 3]
        data.qpos[a + 3:a + 7] = q
        data.qvel[self._handle_dadr:self._handle_dadr + 6] = 0.0
        z_end = 0.5 * self.config.handle_length
        for qadr, axis, z_rest in self._slides:
            data.qpos[qadr] = axis[2] * (self.length_scale - 1.0) * (z_rest - z_end)
        for k in range(self.config.pinned, self.config.num_vertices):
            body = int(self.model.flex_vertbodyid[self._vadr + k])
            for j in range(self.model.body_jntadr[body], self.model.body_jntadr[body] + self.model.body_jntnum[body]):
                data.qvel[self.model.jnt_dofadr[j]] = 0.0

    # --- runtime ----------------------------------------------------------------------------------------------------
    def handle_pose(self, data: mujoco.MjData) -> np.ndarray:
        """Handle frame (4x4, world)."""
        pose = np.eye(4)
        pose[:3, :3] = data.xmat[self.handle_id].reshape(3, 3)
        pose[:3, 3] = data.xpos[self.handle_id]
        return pose

    def tip(self, data: mujoco.MjData) -> np.ndarray:
        """Tip vertex position (3,), world, metres."""
        return data.flexvert_xpos[self._vadr + self.num_vertices - 1].copy()
