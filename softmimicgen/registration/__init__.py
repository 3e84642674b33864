"""Registration of object nodes between a source scene and a new scene (pure numpy/scipy).

- :func:`fit_tps`: thin-plate spline, known correspondences (simulator nodes); :class:`TPSSolver` caches per source.
- :func:`fit_tps_rpm`: bidirectional TPS-RPM, unknown correspondences (point clouds of any sizes).
- :func:`fit_rigid` / :func:`rigid_from_poses`: the MimicGen SE(3) baseline.
- :mod:`~softmimicgen.registration.strategies`: the per-subtask strategies (``"tps"``, ``"tps_rpm"``, ``"rigid"``)
  by name, and the rule mode + subtask spec -> strategy.

Every result is a :class:`Warp`: ``warp(points)``, ``warp.jacobian(points)``, ``warp.cost``, ``warp.cost_terms``.
Units are metres and all points are in one world frame.
"""

from softmimicgen.registration.base import Warp
from softmimicgen.registration.rigid import RigidWarp, fit_rigid, rigid_from_poses
from softmimicgen.registration.strategies import (
    REGISTRATIONS,
    Observation,
    RegistrationStrategy,
    SourceState,
    make_registration,
    register_registration,
    strategy_name,
)
from softmimicgen.registration.tps import TPSSettings, TPSSolver, TPSWarp, fit_tps
from softmimicgen.registration.tps_rpm import TPSRPMSettings, TPSRPMWarp, farthest_point_sample, fit_tps_rpm

__all__ = [
    "REGISTRATIONS",
    "Observation",
    "RegistrationStrategy",
    "SourceState",
    "make_registration",
    "register_registration",
    "strategy_name",
    "RigidWarp",
    "TPSRPMSettings",
    "TPSRPMWarp",
    "TPSSettings",
    "TPSSolver",
    "TPSWarp",
    "Warp",
    "farthest_point_sample",
    "fit_rigid",
    "fit_tps",
    "fit_tps_rpm",
    "rigid_from_poses",
]
