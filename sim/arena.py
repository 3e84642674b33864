"""The table-top arena: a collision ``plane`` table top at world z = 0, a visual-only box under it, light, floor.

The robot base stands on the table top at the world origin, facing +x. Objects lie in front of it
(x ~ 0.35-0.7 m). Collision bit masks shared by all scene pieces:

* ``CONTACT_RIGID`` (1): table and rigid objects (``conaffinity`` 1 | 2: they also accept flexes).
* ``CONTACT_ROBOT`` (4): robot geoms' ``contype``; their ``conaffinity`` is 1, so the robot touches the table and
  rigid objects but not itself (no link self-collision, cheaper) and not flexes.
* ``CONTACT_DEFORMABLE`` (2): flexes. A flex has ``contype = conaffinity = 2`` so it touches the table and rigid
  objects (their ``conaffinity`` includes 2) and other flexes, but not robot geoms unless they opt in (finger pads in
  ``pinch`` grasp mode).

A flat collision plane (instead of a box) keeps flex contact counts and cost low (see ``shared/notes/mujoco4.md``).
"""

from __future__ import annotations

import mujoco

CONTACT_RIGID = 1
CONTACT_DEFORMABLE = 2
CONTACT_ROBOT = 4
#: table top height in the world frame, metres
TABLE_HEIGHT = 0.0
#: the robot base frame (where the Panda is attached), world frame
ROBOT_BASE_POS = (0.0, 0.0, 0.0)

_ARENA_XML = """
<mujoco model="{model}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep}" integrator="{integrator}" solver="Newton" cone="{cone}" {option_extra}/>
  <visual>
    <quality shadowsize="0"/>
    <global offwidth="{offwidth}" offheight="{offheight}"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.5 0.5 0.5"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.78 0.72" rgb2="0.76 0.72 0.66"
      width="256" height="256"/>
    <material name="table_top" texture="grid" texrepeat="8 8" reflectance="0"/>
    <material name="table_body" rgba="0.45 0.33 0.22 1"/>
    <material name="floor" rgba="0.3 0.3 0.32 1"/>
    {assets}
  </asset>
  <worldbody>
    <light name="key" pos="0.6 -0.6 1.6" dir="-0.3 0.4 -1" diffuse="0.6 0.6 0.6" castshadow="false"/>
    <geom name="table_top" type="plane" pos="0.45 0 {table_z}" size="0.6 0.7 0.02" material="table_top"
      contype="{rigid}" conaffinity="{both}" friction="{table_friction}" condim="3"/>
    <geom name="table_body" type="box" pos="0.45 0 {table_body_z}" size="0.6 0.7 0.37" material="table_body"
      contype="0" conaffinity="0" group="1"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" material="floor" contype="0" conaffinity="0"
      group="1"/>
    {mounts}
    {bodies}
  </worldbody>
  {extra}
</mujoco>
"""


def build_arena_spec(
    bodies_xml: str = "",
    assets_xml: str = "",
    extra_xml: str = "",
    integrator: str = "implicitfast",
    timestep: float = 0.002,
    cone: str = "pyramidal",
    table_friction: str = "0.8 0.005 0.0001",
    option_extra: str = "",
    offscreen_size: tuple[int, int] = (640, 480),
    model_name: str = "softmimicgen_scene",
    mounts: tuple[tuple[str, tuple[float, ...], tuple[float, ...]], ...] = (("robot_base", ROBOT_BASE_POS,
                                                                           (1.0, 0.0, 0.0, 0.0)),),
) -> mujoco.MjSpec:
    """Arena spec with object MJCF fragments inserted.

    Args:
        bodies_xml: MJCF placed inside ``<worldbody>`` (objects, flexcomps, cameras).
        assets_xml: MJCF placed inside ``<asset>``.
        extra_xml: top-level MJCF after ``<worldbody>`` (``<equality>``, ``<contact>``, ...).
        integrator: ``"discrete"`` is required by flex ``<elasticity>``; ``"implicitfast"`` for rigid-only scenes.
        timestep: physics step, seconds.
        table_friction: sliding, torsional, rolling friction of the table top.
        offscreen_size: largest offscreen render (width, height), pixels.
        mounts: ``(frame name, position (m), quaternion wxyz)`` of each robot mount frame, world.
    """
    mount_xml = "\n    ".join(
        f'<frame name="{name}" pos="{" ".join(str(v) for v in pos)}" quat="{" ".join(str(v) for v in quat)}"/>'
        for name, pos, quat in mounts)
    xml = _ARENA_XML.format(
        model=model_name, timestep=timestep, integrator=integrator, cone=cone, option_extra=option_extra,
        offwidth=offscreen_size[0], offheight=offscreen_size[1], assets=assets_xml, table_z=TABLE_HEIGHT,
        table_body_z=TABLE_HEIGHT - 0.372, rigid=CONTACT_RIGID, both=CONTACT_RIGID | CONTACT_DEFORMABLE,
        table_friction=table_friction, mounts=mount_xml, bodies=bodies_xml,
        extra=extra_xml,
    )
    return mujoco.MjSpec.from_string(xml)
