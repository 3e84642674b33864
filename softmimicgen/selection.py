"""Source-segment selection strategies (a registry, as in MimicGen).

A strategy gets one :class:`Candidate` per source segment of the current subtask and returns the chosen index.
``registration_cost`` (SoftMimicGen's default) ranks by the registration objective, ``nearest_object`` by MimicGen's
object-pose distance, ``random`` uniformly; the first two pick uniformly among the ``k`` best. The default ``k`` is 1
(``SubtaskSpec.selection_k``: the lowest cost, the paper's rule); ``--selection_k=3`` gives MimicGen's top-k random
choice, which ``--mode=mimicgen`` uses by default (``nearest_object``, k = 3).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class Candidate:
    index: int  # position in the library's candidate list
    cost: float  # registration cost (lower is better); inf when not computed
    pose_distance: float  # object-pose distance source-start vs now (m + weighted rad)


Strategy = Callable[[list[Candidate], int, np.random.Generator], int]
STRATEGIES: dict[str, Strategy] = {}


def register_strategy(name: str) -> Callable[[Strategy], Strategy]:
    def deco(fn: Strategy) -> Strategy:
        STRATEGIES[name] = fn
        return fn

    return deco


def _top_k(values: np.ndarray, k: int, rng: np.random.Generator) -> int:
    order = np.argsort(values, kind="stable")
    return int(order[rng.integers(min(max(k, 1), len(order)))])


@register_strategy("registration_cost")
def by_registration_cost(cands: list[Candidate], k: int, rng: np.random.Generator) -> int:
    return cands[_top_k(np.array([c.cost for c in cands]), k, rng)].index


@register_strategy("nearest_object")
def by_object_pose(cands: list[Candidate], k: int, rng: np.random.Generator) -> int:
    return cands[_top_k(np.array([c.pose_distance for c in cands]), k, rng)].index


@register_strategy("random")
def uniformly(cands: list[Candidate], k: int, rng: np.random.Generator) -> int:
    return cands[int(rng.integers(len(cands)))].index


def select(name: str, cands: list[Candidate], k: int, rng: np.random.Generator) -> int:
    if name not in STRATEGIES:
        raise ValueError(f"unknown selection strategy {name!r}; known: {sorted(STRATEGIES)}")
    if not cands:
        raise ValueError("no source segments to select from")
    return STRATEGIES[name](cands, k, rng)


def needs_all_registrations(name: str) -> bool:
    """Whether the strategy ranks by registration cost (so every candidate must be registered)."""
    return name == "registration_cost"
