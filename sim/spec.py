"""Declarative subtask specs: what the generator needs to know about a task, per arm.

A task says *what* its subtasks are (object, termination signal, boundary offsets) and gives defaults for how to
generate them (selection strategy, interpolation, settle steps, action noise). The generator reads these; the
simulation never reads the generator. Modelled on MimicGen's ``SubTaskSpec``.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class SubtaskSpec:
    """One object-centric subtask of one arm.

    Attributes:
        name: human-readable subtask name (e.g. ``"grasp_end"``).
        object_ref: name accepted by ``TaskEnv.object_nodes`` / ``object_pose`` whose nodes the segment is warped by.
        term_signal: key of ``TaskEnv.subtask_signals()`` whose first 0->1 transition ends the subtask; ``None`` for
            the last subtask (it ends with the episode).
        term_offset_range: (lo, hi) integer steps added to the boundary, sampled uniformly per attempt (inclusive).
        selection_strategy: ``"registration_cost"`` | ``"nearest_object"`` | ``"random"``.
        selection_k: pick uniformly among the k best candidates.
        num_interpolation_steps: control steps of linear interpolation from the current pose to the segment start.
        num_fixed_steps: control steps to hold the segment's first pose before executing it (settle).
        action_noise: std of Gaussian noise added to the commanded position (metres) and rotation (radians).
        soft: True for a deformable object (non-rigid warp), False for a rigid one (object nodes still exist).
    """

    name: str
    object_ref: str
    term_signal: str | None = None
    term_offset_range: tuple[int, int] = (0, 0)
    selection_strategy: str = "registration_cost"
    selection_k: int = 3
    num_interpolation_steps: int = 5
    num_fixed_steps: int = 0
    action_noise: float = 0.0
    soft: bool = True


@dataclass(frozen=True)
class TaskSpec:
    """Per-arm subtask sequences. ``arms[arm]`` is the ordered list of that arm's subtasks."""

    arms: dict[str, tuple[SubtaskSpec, ...]] = field(default_factory=dict)

    def subtasks(self, arm: str) -> tuple[SubtaskSpec, ...]:
        if arm not in self.arms:
            raise ValueError(f"task spec has no arm {arm!r}; arms are {sorted(self.arms)}")
        return self.arms[arm]
