"""Surface normals carried through known correspondences, to give the spline the out-of-surface direction.

A flat source towel gives a thin-plate spline no information about how its normal moves: on the node plane the
kernel part has zero derivative along the normal, so ``J_f n`` is just the (penalised) affine column and a gripper
approaching a folded region keeps its source direction.  :class:`NormalAugmentation` adds, for every node on a
surface patch, virtual nodes ``a_i +- eps n_i`` in the source and ``b_i +- eps n'_i`` in the target, where ``n'_i``
is the normal of the target patch mapped through the local linear fit of the same neighbours (so its orientation
follows the correspondences and needs no sign heuristics).  Units: metres, world frame.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

#: A node is on a surface patch if its neighbourhood's 2nd PCA variance is > this fraction of the 1st
#: (not a line) and its 3rd is < this fraction of the 2nd (not a volume).
PLANARITY_RTOL = 0.05


class NormalAugmentation:
    """Virtual normal-offset nodes for one source node set.

    Args:
        nodes: ``(N, 3)`` source nodes (metres).
        offset: ``eps``, distance of the virtual nodes from the surface (metres).
        neighbours: patch size (nodes per local PCA, including the node itself).
    """

    def __init__(self, nodes: np.ndarray, offset: float, neighbours: int = 9) -> None:
        k = min(neighbours, len(nodes))
        _, idx = cKDTree(nodes).query(nodes, k=k)
        diff = nodes[idx] - nodes[idx[:, :1]]  # (N, k, 3), relative to the patch's first node (itself)
        cov = np.einsum("nki,nkj->nij", diff, diff) / k
        evals, evecs = np.linalg.eigh(cov)  # ascending
        t1, t2 = evecs[:, :, 2], evecs[:, :, 1]
        on_surface = (evals[:, 1] > PLANARITY_RTOL * evals[:, 2]) & (evals[:, 0] < PLANARITY_RTOL * evals[:, 1])
        self.mask = on_surface
        self.offset = float(offset)
        self._idx = idx[on_surface]
        tangents = np.stack([t1, t2], axis=-1)[on_surface]  # (S, 3, 2)
        self._coords = np.einsum("ski,sij->skj", diff[on_surface], tangents)  # (S, k, 2) tangent coordinates
        self._gram_inv = np.linalg.inv(np.einsum("ski,skj->sij", self._coords, self._coords))
        self.normals = np.cross(t1, t2)[on_surface]  # right-handed with (t1, t2)
        centres = nodes[on_surface]
        self.virtual_source = np.vstack([centres + offset * self.normals, centres - offset * self.normals])

    @property
    def count(self) -> int:
        """Number of virtual nodes added (2 per surface node)."""
        return len(self.virtual_source)

    def target_normals(self, target: np.ndarray) -> np.ndarray:
        """Unit normals ``(S, 3)`` of the target patches, oriented like the source normals."""
        diff = target[self._idx] - target[self._idx[:, :1]]  # (S, k, 3)
        mapped = np.einsum("sij,skj,skd->sid", self._gram_inv, self._coords, diff)  # rows: L t1, L t2
        normal = np.cross(mapped[:, 0], mapped[:, 1])
        norm = np.linalg.norm(normal, axis=1, keepdims=True)
        return np.where(norm > 1e-12, normal / np.maximum(norm, 1e-300), self.normals)

    def virtual_target(self, target: np.ndarray) -> np.ndarray:
        """The target virtual nodes ``b_i +- eps n'_i`` matching :attr:`virtual_source`, ``(2 S, 3)``."""
        n = self.target_normals(target)
        centres = target[self.mask]
        return np.vstack([centres + self.offset * n, centres - self.offset * n])
