"""Controllers: end-effector pose -> joint targets (IK), and attach-on-close grasping."""

from .attach import AttachGrasp
from .ik import WholeBodyIK

__all__ = ["AttachGrasp", "WholeBodyIK"]
