"""Controllers: end-effector pose -> joint targets (IK), and attach-on-close grasping."""

from .attach import AttachGrasp
from .ik import EefIKController

__all__ = ["AttachGrasp", "EefIKController"]
