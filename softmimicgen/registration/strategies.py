"""Registration strategies: how one subtask observes its object now and registers a source segment's start to it.

A strategy is an object with two jobs:

* ``observe(env, object_name, rng) -> Observation``: what the generator sees of the object in the current scene
  (the simulator's nodes, a correspondence-free point cloud, or an object frame);
* ``register(source, observation) -> (warp, cost)``: the warp from the source scene (the object at the start frame
  of a source segment, a :class:`SourceState`) to the scene now, and the cost used to rank candidates.

Strategies are registered by name (``"tps"``, ``"tps_rpm"``, ``"rigid"``; more with :func:`register_registration`)
and chosen per subtask by :func:`strategy_name` from the generation mode and the task's ``SubtaskSpec``
(``soft`` and the optional explicit ``registration``). Units: metres, world frame; poses are 4x4 homogeneous.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from softmimicgen.registration.base import Warp
from softmimicgen.registration.rigid import rigid_from_poses
from softmimicgen.registration.tps import TPSSolver
from softmimicgen.registration.tps_rpm import fit_tps_rpm

#: What a strategy observed of an object now. Keys by strategy: ``"nodes"`` (N, 3) for ``tps``, ``"cloud"`` (M, 3)
#: for ``tps_rpm``, ``"pose"`` (4, 4) for ``rigid``; world frame, metres.
Observation = Mapping[str, np.ndarray]


@dataclass(frozen=True)
class SourceState:
    """One object at the (offset-shifted) start frame of a source segment: the registration source.

    Attributes:
        episode: source episode index; object: object name; frame: frame index in that episode
            (together the cache key of per-source factorisations).
        nodes: (N, 3) object nodes at that frame, world, metres.
        pose: (4, 4) object frame at that frame, world.
    """

    episode: int
    object: str
    frame: int
    nodes: np.ndarray
    pose: np.ndarray

    @property
    def key(self) -> tuple[int, str, int]:
        return self.episode, self.object, self.frame


class RegistrationStrategy(ABC):
    """Observe an object now and register a source state to it. Subclasses set ``name`` and are registered with
    :func:`register_registration`; constructor keyword arguments are their fit settings."""

    name: ClassVar[str]

    @abstractmethod
    def observe(self, env: Any, object_name: str, rng: np.random.Generator) -> Observation:
        """What this strategy needs of ``object_name`` in ``env``'s current scene (may draw from ``rng``)."""

    @abstractmethod
    def register(self, source: SourceState, observation: Observation) -> tuple[Warp, float]:
        """The warp source scene -> scene now and its cost (lower is better; comparable within one strategy)."""


REGISTRATIONS: dict[str, type[RegistrationStrategy]] = {}


def register_registration(name: str) -> Callable[[type[RegistrationStrategy]], type[RegistrationStrategy]]:
    """Class decorator: ``@register_registration("tps")`` makes the strategy available by that name."""

    def deco(cls: type[RegistrationStrategy]) -> type[RegistrationStrategy]:
        cls.name = name
        REGISTRATIONS[name] = cls
        return cls

    return deco


def make_registration(name: str, **settings: Any) -> RegistrationStrategy:
    """A new strategy instance ``name`` with fit ``settings`` (one instance keeps its own caches)."""
    if name not in REGISTRATIONS:
        raise ValueError(f"unknown registration {name!r}; known: {', '.join(sorted(REGISTRATIONS))}")
    return REGISTRATIONS[name](**settings)


@register_registration("tps")
class TPSOnNodes(RegistrationStrategy):
    """Thin-plate spline with the simulator's node correspondence (the SoftMimicGen paper).

    The factorisation depends only on the source nodes, so a :class:`TPSSolver` is cached per source state
    (episode, object, frame): every new scene against the same segment start is a cheap solve.
    Settings: :class:`softmimicgen.registration.TPSSettings` fields (``bend_coef``, ``rot_coef``, ...).
    """

    def __init__(self, **settings: Any) -> None:
        self.settings = settings
        self._solvers: dict[tuple[int, str, int], TPSSolver] = {}

    def observe(self, env: Any, object_name: str, rng: np.random.Generator) -> Observation:
        return {"nodes": env.object_nodes(object_name)}

    def register(self, source: SourceState, observation: Observation) -> tuple[Warp, float]:
        solver = self._solvers.get(source.key)
        if solver is None:
            solver = self._solvers[source.key] = TPSSolver(source.nodes, **self.settings)
        warp = solver.fit(observation["nodes"])
        return warp, float(warp.cost)


@register_registration("tps_rpm")
class TPSRPMOnCloud(RegistrationStrategy):
    """TPS-RPM between the source nodes and a correspondence-free point cloud of the object now.

    Settings: ``num_points`` (cloud size, default 200) and :class:`softmimicgen.registration.TPSRPMSettings` fields.
    """

    def __init__(self, num_points: int = 200, **settings: Any) -> None:
        self.num_points = int(num_points)
        self.settings = settings

    def observe(self, env: Any, object_name: str, rng: np.random.Generator) -> Observation:
        return {"cloud": env.object_point_cloud(object_name, rng, self.num_points)}

    def register(self, source: SourceState, observation: Observation) -> tuple[Warp, float]:
        warp = fit_tps_rpm(source.nodes, observation["cloud"], **self.settings)
        return warp, float(warp.cost)


@register_registration("rigid")
class RigidObjectFrame(RegistrationStrategy):
    """MimicGen's rigid transform ``T_now T_src^-1`` of the object frame (``object_pose``, recorded per frame in
    source datasets as ``datagen.object_pose.<object>``).

    The cost is MimicGen's pose distance between the source and current object frames (metres + ``rot_weight`` x
    radians), so ``registration_cost`` selection on a rigid subtask ranks like ``nearest_object``.
    """

    def __init__(self, rot_weight: float = 0.1) -> None:
        self.rot_weight = float(rot_weight)

    def observe(self, env: Any, object_name: str, rng: np.random.Generator) -> Observation:
        return {"pose": env.object_pose(object_name)}

    def register(self, source: SourceState, observation: Observation) -> tuple[Warp, float]:
        from softmimicgen.trajectory import pose_distance

        warp = rigid_from_poses(source.pose, observation["pose"])
        return warp, pose_distance(source.pose, observation["pose"], self.rot_weight)


#: mode -> (strategy for a soft subtask, strategy for a rigid subtask)
MODE_RULES: dict[str, tuple[str, str]] = {
    "soft": ("tps", "rigid"),
    "soft-rpm": ("tps_rpm", "rigid"),
    "mimicgen": ("rigid", "rigid"),
}


def strategy_name(mode: str, soft: bool, explicit: str | None = None) -> str:
    """The registration strategy of one subtask.

    ``mimicgen`` is the rigid baseline: rigid everywhere, whatever the spec says. In ``soft`` / ``soft-rpm`` an
    explicit ``SubtaskSpec.registration`` wins; otherwise soft subtasks get TPS on nodes (``soft``) or TPS-RPM on a
    cloud (``soft-rpm``) and rigid subtasks (``soft=False``) the rigid object-frame transform.
    """
    if mode not in MODE_RULES:
        raise ValueError(f"unknown mode {mode!r}; choose one of {', '.join(MODE_RULES)}")
    if explicit is not None and explicit not in REGISTRATIONS:
        raise ValueError(f"unknown registration {explicit!r}; known: {', '.join(sorted(REGISTRATIONS))}")
    if mode == "mimicgen":
        return "rigid"
    if explicit is not None:
        return explicit
    soft_name, rigid_name = MODE_RULES[mode]
    return soft_name if soft else rigid_name
