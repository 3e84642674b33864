"""Declarative subtask specs: what the generator needs to know about a task, per arm, and how arms are coordinated.

A task says *what* its subtasks are (object, termination signal, boundary offsets) and gives defaults for how to
generate them (selection strategy, interpolation, settle steps, action noise, registration). Constraints between
arms' subtasks follow Isaac Lab Mimic / NVIDIA AutoData:

* :class:`Sequential` - one arm's subtask waits for another arm's subtask to end;
* :class:`Coordination` - two arms' subtasks are cut from the same source episode, moved by one transform and
  started together, the overlap of their segments running in lockstep;
* no constraint - the arms are independent.

Everything is checked when the :class:`TaskSpec` is built (unknown arm or subtask, a cycle of waits, a subtask in
two coordinations, ...): a bad spec raises a one-line ``ValueError`` at import of the task module, not mid-run.
The generator reads these; the simulation never reads the generator. Modelled on MimicGen's ``SubTaskSpec``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: ``(arm, subtask index)``: one subtask of one arm, e.g. ``("left", 0)``
SubtaskRef = tuple[str, int]

#: how a coordinated pair's segments are moved into the new scene
COORDINATION_SCHEMES = ("replay", "transform", "translate")
#: how source episodes are chosen across arms
SOURCE_SELECTION = ("per_arm", "shared")


@dataclass(frozen=True)
class SubtaskSpec:
    """One object-centric subtask of one arm.

    Attributes:
        name: human-readable subtask name (e.g. ``"grasp_end"``).
        object_ref: name accepted by ``TaskEnv.object_nodes`` / ``object_pose`` whose nodes the segment is warped by.
        term_signal: key of ``TaskEnv.subtask_signals()`` whose first 0->1 transition ends the subtask; ``None`` for
            the last subtask (it ends with the episode).
        term_offset_range: (lo, hi) integer steps added to the boundary, sampled uniformly per attempt (inclusive).
            Must be (0, 0) for an arm's last subtask (its end is the end of the episode).
        selection_strategy: ``"registration_cost"`` | ``"nearest_object"`` | ``"random"``.
        selection_k: pick uniformly among the k best candidates; 1 (default) = the lowest cost, the paper's rule
            (MimicGen's top-k random choice: e.g. 3).
        num_interpolation_steps: control steps of linear interpolation from the current pose to the segment start.
        num_fixed_steps: control steps to hold the segment's first pose before executing it (settle).
        action_noise: std of Gaussian noise added to the commanded position (metres) and rotation (radians).
        soft: True for a deformable object (non-rigid warp), False for a rigid one (object nodes still exist). In
            ``soft`` / ``soft-rpm`` generation a rigid subtask gets the rigid object-frame transform.
        registration: explicit registration strategy name (``"tps"``, ``"tps_rpm"``, ``"rigid"``) that overrides the
            mode's choice in ``soft`` / ``soft-rpm`` generation (``mimicgen`` is rigid everywhere); None = by mode.
        skip_head: source frames dropped from the start of this subtask's segment (after the previous boundary and
            its offset): a free-space transit there (e.g. a carry toward the next object) is replaced by the
            interpolation from the previous segment's end straight to the first kept frame, instead of being moved
            with this subtask's object into a detour. 0 (default) keeps the whole segment (MimicGen).
    """

    name: str
    object_ref: str
    term_signal: str | None = None
    term_offset_range: tuple[int, int] = (0, 0)
    selection_strategy: str = "registration_cost"
    selection_k: int = 1
    num_interpolation_steps: int = 5
    num_fixed_steps: int = 0
    action_noise: float = 0.0
    soft: bool = True
    registration: str | None = None
    skip_head: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "term_offset_range", tuple(int(v) for v in self.term_offset_range))
        if self.skip_head < 0:
            raise ValueError(f"subtask {self.name!r}: skip_head must be >= 0, got {self.skip_head}")
        if len(self.term_offset_range) != 2:
            raise ValueError(f"subtask {self.name!r}: term_offset_range must be (lo, hi), got {self.term_offset_range}")


def _ref(value: object, what: str) -> SubtaskRef:
    """Coerce ``value`` (a tuple, or a list from YAML) into a ``(arm, subtask index)`` pair."""
    if not isinstance(value, tuple | list) or len(value) != 2 or not isinstance(value[0], str) \
            or isinstance(value[1], bool) or not isinstance(value[1], int):
        raise ValueError(f"{what} must be (arm, subtask index), e.g. ('left', 0); got {value!r}")
    return value[0], int(value[1])


def _fmt(ref: SubtaskRef) -> str:
    return f"{ref[0]}/{ref[1]}"


@dataclass(frozen=True)
class Sequential:
    """Arm B's subtask ``then`` waits for arm A's subtask ``first`` to end (its last waypoint executed).

    Attributes:
        first: ``(arm A, subtask index i)``, the subtask waited for.
        then: ``(arm B, subtask index j)``, the waiting subtask (another arm).
        min_time_diff: control steps. ``-1``: B's subtask j starts (is registered, selected and planned) only once
            A's subtask i has ended, so it sees the scene A left behind. ``N >= 0``: B's subtask j is planned when B
            is free, runs until N of its steps remain, holds there until A's subtask i has ended, then runs those
            N steps, so it ends at least N steps after A's subtask i (Isaac Lab Mimic's
            ``sequential_min_time_diff``).
    """

    first: SubtaskRef
    then: SubtaskRef
    min_time_diff: int = -1

    def __post_init__(self) -> None:
        object.__setattr__(self, "first", _ref(self.first, "Sequential.first"))
        object.__setattr__(self, "then", _ref(self.then, "Sequential.then"))
        if isinstance(self.min_time_diff, bool) or not isinstance(self.min_time_diff, int) or self.min_time_diff < -1:
            raise ValueError(f"{self}: min_time_diff must be an integer >= -1 (steps), got {self.min_time_diff!r}")
        if self.first[0] == self.then[0]:
            raise ValueError(f"{self}: both subtasks are on arm {self.first[0]!r} (an arm's own subtasks already run "
                             f"in order)")

    def __str__(self) -> str:
        return f"Sequential({_fmt(self.first)} -> {_fmt(self.then)})"


@dataclass(frozen=True)
class Coordination:
    """Two arms' subtasks generated as one: same source episode, one transform, synchronised start.

    The pair is selected once (ranked by ``first``'s registration) from episodes that have both segments, and both
    arms' segments come from that episode.

    Attributes:
        first: ``(arm A, subtask i)``; its object's registration drives the pair.
        second: ``(arm B, subtask j)`` on another arm.
        scheme: how both segments are moved: ``"transform"`` - both through ``first``'s registration warp (TPS or
            rigid; the arms keep their relation to the object); ``"translate"`` - both by one translation, the
            displacement that warp gives ``first``'s grasp point at its segment start (orientations as recorded);
            ``"replay"`` - both exactly as recorded (world frame), e.g. for arms that act on each other.
        synchronize_start: True: the pair is planned at one step once both arms are free, and the two segments are
            aligned in source time - they start together at the earlier of the two source start frames (the arm
            whose segment starts later in the source holds its first pose for the difference), so in the overlap
            both arms play the same source frame at every step (lockstep) whatever the segments' lengths. False:
            each arm starts its segment as soon as its own approach is done (same episode and transform, no wait).
    """

    first: SubtaskRef
    second: SubtaskRef
    scheme: str = "transform"
    synchronize_start: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "first", _ref(self.first, "Coordination.first"))
        object.__setattr__(self, "second", _ref(self.second, "Coordination.second"))
        if self.scheme not in COORDINATION_SCHEMES:
            raise ValueError(f"{self}: unknown scheme {self.scheme!r}; choose one of {', '.join(COORDINATION_SCHEMES)}")
        if self.first[0] == self.second[0]:
            raise ValueError(f"{self}: an arm cannot be coordinated with itself ({self.first[0]!r})")

    @property
    def members(self) -> tuple[SubtaskRef, SubtaskRef]:
        return self.first, self.second

    def partner(self, ref: SubtaskRef) -> SubtaskRef:
        return self.second if ref == self.first else self.first

    def __str__(self) -> str:
        return f"Coordination({_fmt(self.first)} <-> {_fmt(self.second)})"


Constraint = Sequential | Coordination


@dataclass(frozen=True)
class TaskSpec:
    """Per-arm subtask sequences and the constraints between arms' subtasks.

    Attributes:
        arms: ``arms[arm]`` is the ordered tuple of that arm's subtasks.
        constraints: :class:`Sequential` and :class:`Coordination` constraints; arms without any are independent.
        select_source: ``"per_arm"`` - each arm chooses a source segment for each of its subtasks (a coordinated
            pair always chooses once, together); ``"shared"`` - the first choice of an attempt fixes one source
            episode for every later subtask of every arm.
    """

    arms: dict[str, tuple[SubtaskSpec, ...]] = field(default_factory=dict)
    constraints: tuple[Constraint, ...] = ()
    select_source: str = "per_arm"

    def __post_init__(self) -> None:
        object.__setattr__(self, "arms", {arm: tuple(subs) for arm, subs in self.arms.items()})
        object.__setattr__(self, "constraints", tuple(self.constraints))
        if self.select_source not in SOURCE_SELECTION:
            raise ValueError(f"select_source must be one of {', '.join(SOURCE_SELECTION)}, got {self.select_source!r}")
        for arm, subs in self.arms.items():
            if not subs:
                raise ValueError(f"arm {arm!r} has no subtasks")
            if tuple(subs[-1].term_offset_range) != (0, 0):
                raise ValueError(f"the last subtask of arm {arm!r} ({subs[-1].name!r}) must have term_offset_range "
                                 f"(0, 0): its end is the end of the episode, got {subs[-1].term_offset_range}")
        coordinated: dict[SubtaskRef, Coordination] = {}
        for c in self.constraints:
            if not isinstance(c, Sequential | Coordination):
                raise ValueError(f"unknown constraint {c!r}: use Sequential or Coordination")
            refs = (c.first, c.then) if isinstance(c, Sequential) else c.members
            for ref in refs:
                self._check_ref(ref, c)
            if isinstance(c, Coordination):
                for ref in c.members:
                    if ref in coordinated:
                        raise ValueError(f"{c}: {_fmt(ref)} is already coordinated in {coordinated[ref]}")
                    coordinated[ref] = c
        for c in self.constraints:
            if isinstance(c, Sequential) and c.min_time_diff >= 0 and c.then in coordinated:
                raise ValueError(f"{c}: {_fmt(c.then)} is coordinated, so it may only wait before it starts "
                                 f"(min_time_diff=-1); a hold inside it would break the pair's lockstep")
        self._check_acyclic(coordinated)

    def _check_ref(self, ref: SubtaskRef, where: Constraint) -> None:
        arm, i = ref
        if arm not in self.arms:
            raise ValueError(f"{where}: unknown arm {arm!r}; arms are {', '.join(sorted(self.arms))}")
        if not 0 <= i < len(self.arms[arm]):
            raise ValueError(f"{where}: arm {arm!r} has no subtask {i} (subtasks 0..{len(self.arms[arm]) - 1})")

    def _check_acyclic(self, coordinated: dict[SubtaskRef, Coordination]) -> None:
        """Waits form a DAG: an arm's subtasks run in order, a Sequential is an edge, a coordinated pair is one node
        (it starts together). A cycle would deadlock every attempt."""
        def node(ref: SubtaskRef) -> SubtaskRef:
            c = coordinated.get(ref)
            return min(c.members) if c is not None else ref

        edges: dict[SubtaskRef, list[tuple[SubtaskRef, str]]] = {}
        for arm, subs in self.arms.items():
            for i in range(len(subs) - 1):
                edges.setdefault(node((arm, i)), []).append((node((arm, i + 1)), f"{arm} order"))
        for c in self.constraints:
            if isinstance(c, Sequential):
                edges.setdefault(node(c.first), []).append((node(c.then), str(c)))
        def label(n: SubtaskRef) -> str:
            c = coordinated.get(n)
            return "+".join(_fmt(r) for r in c.members) if c is not None else _fmt(n)

        state: dict[SubtaskRef, int] = {}  # 1 = on the stack, 2 = done

        def visit(path: list[SubtaskRef]) -> None:
            n = path[-1]
            state[n] = 1
            for m, _ in edges.get(n, []):
                if state.get(m) == 1:
                    loop = " -> ".join(label(p) for p in [*path[path.index(m):], m])
                    raise ValueError(f"constraints form a cycle (every attempt would deadlock): {loop}")
                if state.get(m) is None:
                    visit([*path, m])
            state[n] = 2

        for n in sorted(edges):
            if state.get(n) is None:
                visit([n])

    # --- queries --------------------------------------------------------------------------------------------------
    def subtasks(self, arm: str) -> tuple[SubtaskSpec, ...]:
        if arm not in self.arms:
            raise ValueError(f"task spec has no arm {arm!r}; arms are {sorted(self.arms)}")
        return self.arms[arm]

    def waits_for(self, ref: SubtaskRef) -> tuple[Sequential, ...]:
        """The Sequential constraints whose waiting subtask is ``ref``."""
        return tuple(c for c in self.constraints if isinstance(c, Sequential) and c.then == tuple(ref))

    def coordination(self, ref: SubtaskRef) -> Coordination | None:
        """The Coordination that ``ref`` belongs to, if any."""
        for c in self.constraints:
            if isinstance(c, Coordination) and tuple(ref) in c.members:
                return c
        return None
