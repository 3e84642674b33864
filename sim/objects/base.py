"""The scene-object interface: what a task env and the generator may ask of an object.

Every object in a scene (rope, towel, whip, cube, tower, bag, plush, thread...) subclasses :class:`SceneObject`.
Tasks talk to objects only through this interface and the object's own public methods, never through another
object's private attributes. Frames: world, metres.

Building: an object contributes a worldbody MJCF fragment (:meth:`SceneObject.mjcf`) and/or edits the scene
:class:`mujoco.MjSpec` (:meth:`SceneObject.add_to_spec`, e.g. ``frame.attach_body``); after compiling,
:meth:`SceneObject.bind` resolves its ids.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import mujoco
import numpy as np


class SceneObject(ABC):
    """A scene object.

    Attributes:
        name: the object name (``TaskEnv.object_nodes(name)``), also the prefix of its model elements.
        soft: True for a deformable (non-rigid registration), False for a rigid body.
    """

    name: str
    soft: bool

    # --- build ------------------------------------------------------------------------------------------------------
    def mjcf(self) -> str:
        """A worldbody MJCF fragment (``""`` when the object builds itself in :meth:`add_to_spec`)."""
        return ""

    def add_to_spec(self, spec: mujoco.MjSpec) -> None:  # noqa: B027 - optional hook
        """Edit the scene spec before compiling (after every object's :meth:`mjcf` is in)."""

    @abstractmethod
    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve model ids after compiling."""

    # --- state ------------------------------------------------------------------------------------------------------
    @abstractmethod
    def nodes(self, data: mujoco.MjData) -> np.ndarray:
        """Registration nodes (N, 3), world, metres: flex vertices of a deformable, points fixed on a rigid body.
        The same indices at every call (valid after ``mj_forward``)."""

    def pose(self, data: mujoco.MjData) -> np.ndarray:
        """The object frame (4x4, world) for MimicGen's rigid transform. Default: a frame fitted to the nodes
        (:func:`fit_frame`); rigid objects return their body pose."""
        return fit_frame(self.nodes(data))

    def grasp_targets(self) -> list[str]:
        """Bodies an attach-on-close grasp may tie to a hand (flex vertex bodies, rigid bodies); default none."""
        return []

    def segmentation(self) -> tuple[int, int] | None:
        """``(mjtObj type, id)`` of what a segmentation camera shows for the object (its flex or geom), or None."""
        return None

    def reset(self, data: mujoco.MjData) -> None:  # noqa: B027 - optional hook
        """Undo per-episode changes to the model (e.g. a towel's rest scale) before the task places the object."""

    def model_state(self) -> np.ndarray:
        """Per-episode settings the object keeps in ``mjModel`` (e.g. a towel's rest scale), which the MuJoCo state
        does not carry; the task env appends them to its saved states. Fixed size per object; default none."""
        return np.zeros(0)

    def set_model_state(self, state: np.ndarray) -> None:  # noqa: B027 - optional hook
        """Restore what :meth:`model_state` returned."""


class FlexObject(SceneObject):
    """A deformable made of one MuJoCo flex: its nodes are the flex vertices, in the flex's own order.

    Subclasses give ``num_vertices`` and call :meth:`bind_flex` from ``bind``; ``flex_name`` is the flex's model name
    (default: the object name).
    """

    soft = True
    num_vertices: int

    @property
    def flex_name(self) -> str:
        return self.name

    def bind_flex(self, model: mujoco.MjModel) -> None:
        """Resolve the flex id and its first vertex address; a one-line error when the flex is missing or has another
        vertex count."""
        self.model = model
        self.flex_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, self.flex_name)
        if self.flex_id < 0:
            raise ValueError(f"flex {self.flex_name!r} not in the model")
        self._vadr = int(model.flex_vertadr[self.flex_id])
        n = int(model.flex_vertnum[self.flex_id])
        if n != self.num_vertices:
            raise ValueError(f"flex {self.flex_name!r} has {n} vertices, expected {self.num_vertices}")

    def nodes(self, data: mujoco.MjData) -> np.ndarray:
        """Vertex positions (N, 3), world, metres (valid after ``mj_forward`` / ``mj_kinematics``)."""
        return data.flexvert_xpos[self._vadr:self._vadr + self.num_vertices].copy()

    def segmentation(self) -> tuple[int, int]:
        return int(mujoco.mjtObj.mjOBJ_FLEX), int(self.flex_id)


def fit_frame(nodes: np.ndarray) -> np.ndarray:
    """A frame fitted to points (4x4, world): origin = centroid, x = horizontal principal axis oriented from the
    first to the last node, z = world up."""
    nodes = np.asarray(nodes, float)
    center = nodes.mean(axis=0)
    xy = nodes[:, :2] - center[:2]
    if len(nodes) > 1 and np.linalg.norm(xy) > 1e-9:
        _, _, vt = np.linalg.svd(xy, full_matrices=False)
        axis = vt[0]
        if axis @ (nodes[-1, :2] - nodes[0, :2]) < 0:
            axis = -axis
    else:
        axis = np.array([1.0, 0.0])
    x = np.array([axis[0], axis[1], 0.0])
    z = np.array([0.0, 0.0, 1.0])
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    pose[:3, 3] = center
    return pose
