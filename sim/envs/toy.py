"""Compatibility alias: the toy task lives in :mod:`softmimicgen.sim.tasks.toy_reach` (``make_task("toy_reach")``)."""

from ..tasks.toy_reach import ToyReachTask

__all__ = ["ToyReachTask"]
