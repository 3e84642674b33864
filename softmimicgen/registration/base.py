"""The warp interface shared by every registration result (TPS, TPS-RPM, rigid).

A warp ``f`` maps points in the source scene's world frame to the new scene's world frame (metres -> metres).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Warp(ABC):
    """A smooth map ``f: R^3 -> R^3`` with its Jacobian and the objective value its fit reached.

    Attributes:
        cost: the minimised objective (m^2 for the residual part); comparable across candidates fitted with the
            same settings and units.
        cost_terms: its parts, at least ``residual``, ``bending`` and ``rotation`` (their sum is ``cost``).
    """

    cost: float
    cost_terms: dict[str, float]

    @abstractmethod
    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Warp points ``(K, 3)`` (or one ``(3,)`` point) in metres; returns the same shape."""

    @abstractmethod
    def jacobian(self, points: np.ndarray) -> np.ndarray:
        """Jacobians ``d f / d x`` at points ``(K, 3)``: ``(K, 3, 3)`` with ``J[k, i, j] = d f_i / d x_j``."""
