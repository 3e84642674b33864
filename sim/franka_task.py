"""``FrankaTaskEnv``: the single-Panda table-top task, a :class:`~softmimicgen.sim.task.ComposedTaskEnv` with one
robot part.

A Franka task subclasses it and provides what any composed task provides (``build_objects``, ``reset_objects``,
signals, success, demonstrator, spec; see :mod:`softmimicgen.sim.task`); the robot is the prepared Menagerie Panda
(:func:`softmimicgen.sim.robots.panda.panda_robot`) at the world origin facing +x, its end effector ``"arm"`` (the
``tool`` site between the finger pads, z = approach direction, ``grasp_offset`` zero), a parallel gripper (command
0 open .. 1 closed) and a wrist camera. Action ``[pos 3, rot6d 6, gripper 1]`` absolute; state ``[eef pos 3, eef
quat wxyz 4, measured closure 1, 7 joints]``.
"""

from __future__ import annotations

from .objects.base import fit_frame  # noqa: F401 - re-exported for older imports
from .robots.base import RobotDescription
from .robots.panda import panda_robot
from .task import ComposedTaskEnv

ROBOT_PREFIX = "panda/"


class FrankaTaskEnv(ComposedTaskEnv):
    """Base class of the single-Panda tasks (see :class:`ComposedTaskEnv` for the constructor arguments)."""

    def build_robots(self) -> list[RobotDescription]:
        return [panda_robot(prefix=ROBOT_PREFIX)]

    @property
    def attach(self):
        """The arm's attach-on-close grasp (None in pinch mode)."""
        return self.eefs["arm"].attach
