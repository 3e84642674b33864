"""A whip held by the robot hand: a rigid handle plus a discrete elastic rod (``flexcomp type="grid" dim="1"``).

The whip is not placed in the world: :meth:`Whip.attach_to` adds it under a moving, jointed body (the Panda hand; an
elastic flex cannot hang from a mocap body) before the scene is compiled. Names get the prefix ``<name>/``: body
``<name>/handle``, flex ``<name>/rod``, free vertex bodies ``<name>/rod_<k>``.

Frames (metres): the handle body is fixed in the parent body at ``pos`` with the parent's orientation. The handle is
a visual-only capsule along the handle's +z axis from ``z = 0`` to ``z = handle_length``; the rod continues along
+z, vertex ``k`` at ``z = handle_length + (k - pinned + 1) * spacing``. The first ``pinned`` vertices are pinned to
the handle (carried rigidly), so the rod leaves the handle tangentially; the others have three slide joints in the
handle frame. Open rods get per-edge twist joints; the rod's reference frames live in ``mjData.plastic``
(``mjSTATE_PHYSICS`` / ``mjSTATE_INTEGRATION`` include them). The edge constraints use a stiff solref/solimp: with
the defaults a hanging rod stretches by ~25 %. Needs ``integrator="discrete"``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arena import CONTACT_DEFORMABLE
from .base import FlexObject


@dataclass(frozen=True)
class WhipConfig:
    """Whip geometry and material (SI units).

    Attributes:
        num_vertices: rod vertices, including the pinned ones.
        length: rod length from vertex 0 to the tip, metres.
        radius: rod radius, metres.
        mass: rod mass, kg.
        young: Young's modulus, Pa (bending stiffness ``young * pi r^4 / 4``); ~5e6 gives a springy whip that hangs
            almost straight at rest and trails behind a fast swing.
        damping: elasticity damping, s.
        pinned: vertices pinned to the handle (2 fixes the tangent at the handle).
        handle_length, handle_radius: the visual handle capsule, metres.
        friction: rod sliding friction.
    """

    num_vertices: int = 21
    length: float = 0.36
    radius: float = 0.006
    mass: float = 0.05
    young: float = 5e6
    damping: float = 0.002
    pinned: int = 2
    handle_length: float = 0.04
    handle_radius: float = 0.01
    friction: float = 0.3
    rgba: tuple[float, float, float, float] = (0.45, 0.25, 0.1, 1.0)

    @property
    def spacing(self) -> float:
        return self.length / (self.num_vertices - 1)

    @property
    def reach(self) -> float:
        """Distance from the handle origin to the rod tip when straight, metres."""
        return self.handle_length + (self.num_vertices - self.pinned) * self.spacing


class Whip(FlexObject):
    """Whip object. ``nodes`` are all rod vertices, handle end (0) to tip (N-1), world, metres."""

    soft = True

    @property
    def flex_name(self) -> str:
        return f"{self.name}/rod"

    def __init__(self, name: str = "whip", config: WhipConfig | None = None) -> None:
        self.name = name
        self.config = config or WhipConfig()

    @property
    def num_vertices(self) -> int:
        return self.config.num_vertices

    def grasp_targets(self) -> list[str]:
        """Bodies of the free (unpinned) vertices."""
        return [f"{self.name}/rod_{k}" for k in range(self.config.pinned, self.config.num_vertices)]

    def mjcf(self) -> str:
        """Nothing goes into the world body (see :meth:`attach_to`)."""
        return ""

    def child_xml(self) -> str:
        """A stand-alone MJCF whose body ``<name>_handle`` holds the handle geom and the pinned rod."""
        c = self.config
        sp = c.spacing
        # grid is centred on pos and laid along its local x; euler "0 -90 0" turns local x into the handle's +z
        centre = c.handle_length + (0.5 * (c.num_vertices - 1) - c.pinned + 1) * sp
        pins = " ".join(str(i) for i in range(c.pinned))
        rgba = " ".join(str(v) for v in c.rgba)
        return f"""
<mujoco>
  <worldbody>
    <body name="handle">
      <geom name="handle_geom" type="capsule" fromto="0 0 0 0 0 {c.handle_length}"
        size="{c.handle_radius}" rgba="0.25 0.15 0.05 1" contype="0" conaffinity="0" mass="0.02"/>
      <flexcomp name="rod" type="grid" dim="1" count="{c.num_vertices} 1 1" spacing="{sp} {sp} {sp}"
        pos="0 0 {centre}" euler="0 -90 0" mass="{c.mass}" radius="{c.radius}" rgba="{rgba}">
        <edge equality="true" solref="0.004 1" solimp="0.99 0.999 0.001"/>
        <elasticity young="{c.young}" poisson="0.3" damping="{c.damping}"/>
        <contact condim="3" friction="{c.friction} 0.005 0.0001" contype="{CONTACT_DEFORMABLE}"
          conaffinity="{CONTACT_DEFORMABLE}" selfcollide="none" solref="0.004 1"/>
        <pin id="{pins}"/>
      </flexcomp>
    </body>
  </worldbody>
</mujoco>"""

    def attach_to(self, spec: mujoco.MjSpec, body: str, pos: np.ndarray) -> None:
        """Add the whip under ``body`` of ``spec`` with the handle origin at ``pos`` (3, ``body`` frame, metres)."""
        child = mujoco.MjSpec.from_string(self.child_xml())
        frame = spec.body(body).add_frame(pos=[float(v) for v in pos])
        frame.attach_body(child.body("handle"), f"{self.name}/", "")

    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve ids in the compiled model."""
        self.bind_flex(model)  # (attach_to must have run before compiling)
        self.handle_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{self.name}/handle")



    def tip(self, data: mujoco.MjData) -> np.ndarray:
        """Tip vertex position (3,), world, metres."""
        return data.flexvert_xpos[self._vadr + self.num_vertices - 1].copy()
