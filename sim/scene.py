"""The scene composer: arena + robots at their mounts + objects + cameras -> one MjSpec (MjSpec attach).

Order (it fixes the compiled model's element order, hence bit-identical physics for the same parts): the arena with
one mount frame per robot, the objects' worldbody fragments, the objects' own spec edits, the scene camera, then each
robot attached at its mount frame under its prefix. :func:`compose_robots` builds the same robots at the same mounts
into an empty world: the model the whole-body IK runs on, where every joint and site has its scene name.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco

from .arena import build_arena_spec
from .cameras import add_scene_camera
from .objects.base import SceneObject
from .robots.base import RobotDescription


def mount_frame(robot: RobotDescription) -> str:
    """Name of the arena frame a robot is attached at."""
    return robot.prefix.rstrip("/") + "_mount"


def compose_scene(robots: Sequence[RobotDescription], objects: Sequence[SceneObject], grasp_mode: str,
                  integrator: str = "implicitfast", timestep: float = 0.002) -> mujoco.MjSpec:
    """The task scene as one spec (not yet compiled: attach-on-close equalities and task edits still go in)."""
    prefixes = [r.prefix for r in robots]
    if len(set(prefixes)) != len(prefixes) or any(not p for p in prefixes):
        raise ValueError(f"robots need distinct, non-empty prefixes, got {prefixes}")
    bodies_xml = "".join(o.mjcf() for o in objects)
    spec = build_arena_spec(bodies_xml=bodies_xml, integrator=integrator, timestep=timestep,
                            mounts=tuple((mount_frame(r), r.mount_pos, r.mount_quat) for r in robots))
    for obj in objects:
        obj.add_to_spec(spec)
    add_scene_camera(spec)
    for robot in robots:
        part = robot.build(grasp_mode)
        part.option.integrator = spec.option.integrator
        part.option.timestep = spec.option.timestep
        spec.attach(part, frame=mount_frame(robot), prefix=robot.prefix)
    return spec


def compose_robots(robots: Sequence[RobotDescription], grasp_mode: str = "attach") -> mujoco.MjModel:
    """The robots alone at their mounts, with their scene names (the whole-body IK model)."""
    spec = mujoco.MjSpec()
    for robot in robots:
        part = robot.build(grasp_mode)
        spec.option.integrator, spec.option.timestep = part.option.integrator, part.option.timestep
        frame = spec.worldbody.add_frame(pos=list(robot.mount_pos), quat=list(robot.mount_quat))
        spec.attach(part, frame=frame, prefix=robot.prefix)
    return spec.compile()
