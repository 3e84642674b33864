"""One generation attempt: register, select, warp, interpolate and execute every subtask of every arm.

An attempt is a pure function of (config, source library, scene seed). Each arm owns its own subtask sequence and
waypoint queue (the per-arm data model of Isaac Lab Mimic); single-arm tasks go through the same path. The
episode is kept only if the task succeeds at the end, after ``settle_steps`` of holding the last targets.

Every control step each arm executes one waypoint of its current subtask, or holds its last target while it waits.
An arm whose queue is empty plans its next subtask as soon as the task spec's constraints allow
(:mod:`softmimicgen.sim.spec`): a ``Sequential`` wait (``min_time_diff=-1``) keeps it from starting, a
``Sequential`` with ``min_time_diff=N >= 0`` holds it N steps before the end of its subtask, and a ``Coordination``
plans both arms of the pair at once from one source episode with one transform. Step counts in records are control
steps since the reset.

Registration is chosen per subtask from a registry of strategies (:mod:`softmimicgen.registration.strategies`):
* ``soft``: thin-plate spline on the simulator's node correspondence (the SoftMimicGen paper) for soft subtasks,
  the rigid object-frame transform for rigid ones (``SubtaskSpec.soft=False``).
* ``soft-rpm``: TPS-RPM between the source nodes and a correspondence-free point cloud of the object now (soft
  subtasks), rigid for rigid ones.
* ``mimicgen``: the rigid transform ``T_now . T_src^-1`` of an object frame everywhere (the MimicGen baseline).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from softmimicgen.config import MODES, GenerationConfig
from softmimicgen.recording import make_frame
from softmimicgen.registration import (
    Observation,
    RegistrationStrategy,
    RigidWarp,
    Warp,
    make_registration,
    strategy_name,
)
from softmimicgen.selection import Candidate, needs_all_registrations, select
from softmimicgen.sim.spec import Coordination, SubtaskRef, SubtaskSpec, TaskSpec
from softmimicgen.source import SourceLibrary, SourceSegment
from softmimicgen.trajectory import Command, Waypoints, add_action_noise, hold, interpolation, pose_distance

__all__ = ["MODES", "AttemptResult", "GenerationConfig", "Registrar", "SubtaskRecord", "plan_subtask", "run_attempt"]

# failure reasons (stats.json counts them per subtask)
WARP_REJECTED = "warp_rejected"
TRACKING = "ik_tracking_failure"
OBJECT_LOST = "object_lost"
GRASP_MISSED = "grasp_missed"
TASK_FAILURE = "task_failure"
TIMEOUT = "step_limit"
SIM_ERROR = "sim_error"


def attempt_seed(base_seed: int, attempt: int) -> int:
    """The scene seed of attempt ``attempt`` of a run with ``base_seed`` (independent streams, 31-bit)."""
    return int(np.random.SeedSequence([base_seed, attempt]).generate_state(1)[0] & 0x7FFFFFFF)


@dataclass
class SubtaskRecord:
    """What one arm's subtask of an attempt used and when it ran (provenance; ``stats.json`` counts per
    ``"<arm>/<name>"``).

    Attributes:
        arm, subtask, name: the end effector, its subtask index and the subtask's name.
        source_episode: the source episode the segment was cut from; window: its frames ``[start, end)``.
        registration_cost: cost of the chosen registration (the pair's ``first`` for a coordinated subtask).
        num_candidates: source segments the choice was made among.
        registration_s: seconds spent observing, registering and selecting (0 for the second arm of a pair).
        registration: the strategy that produced the warp (``"tps"``, ``"tps_rpm"``, ``"rigid"``).
        scheme: for a coordinated subtask, how the pair was moved (``"transform"``, ``"translate"``, ``"replay"``).
        coordinated_with: ``"<arm>/<subtask name>"`` of the partner of a coordinated subtask, else None.
        start_step: control step of the subtask's first waypoint (its approach); segment_step: control step at
            which its source segment started playing; end_step: control steps done when its last waypoint was
            executed (-1 while unfinished).
    """

    arm: str
    subtask: int
    name: str
    source_episode: int
    window: tuple[int, int]
    registration_cost: float
    num_candidates: int
    registration_s: float
    registration: str = ""
    scheme: str | None = None
    coordinated_with: str | None = None
    start_step: int = -1
    segment_step: int = -1
    end_step: int = -1


@dataclass
class AttemptResult:
    attempt: int
    seed: int
    success: bool
    failure_reason: str | None
    failure_subtask: str | None  # "<arm>/<subtask name>" (comma-separated when several arms were at fault)
    failure_detail: str | None  # the task's own reason (``env.failure_reason()``) for a task failure
    subtasks: list[SubtaskRecord]
    num_steps: int
    registration_s: float
    sim_s: float
    total_s: float
    frames: list[dict[str, Any]] | None = None

    def summary(self) -> dict[str, Any]:
        """JSON-ready record without frames."""
        d = asdict(self)
        d.pop("frames")
        return d

    def provenance(self, config: GenerationConfig, version: str) -> dict[str, Any]:
        """Per-episode provenance; list entries are per subtask record, in planning order."""
        return {
            "seed": self.seed,
            "attempt": self.attempt,
            "mode": config.mode,
            "task": config.task,
            "source_episodes": [s.source_episode for s in self.subtasks],
            "registration_costs": [s.registration_cost for s in self.subtasks],
            "subtasks": [f"{s.arm}/{s.name}" for s in self.subtasks],
            "arms": [s.arm for s in self.subtasks],
            "subtask_indices": [s.subtask for s in self.subtasks],
            "registrations": [s.registration for s in self.subtasks],
            "coordinated_with": [s.coordinated_with for s in self.subtasks],
            "windows": [list(s.window) for s in self.subtasks],
            "generator_version": version,
            "config_hash": config.hash(),
        }


class _Failure(Exception):
    def __init__(self, reason: str, where: str | None, detail: str | None = None) -> None:
        super().__init__(reason)
        self.reason, self.where, self.detail = reason, where, detail


class GraspMonitor:
    """Per arm: a close command must produce a grasp within ``patience`` steps and keep it until the next open.

    Whether a command means "closed" is the env's call (``env.command_closure(arm, command)`` >= 0.5, so commands
    of any width work). Works with any task whose ``is_grasping(arm)`` returns a bool; does nothing for an arm
    while it returns None.
    """

    def __init__(self, arms: tuple[str, ...], patience: int) -> None:
        self.patience = patience
        self.closed_for = dict.fromkeys(arms, 0)
        self.held = dict.fromkeys(arms, False)

    def update(self, env, commands: dict[str, Command]) -> tuple[str, str] | None:
        """``(failure reason, arm)`` of the first arm that missed or lost its grasp this step, else None."""
        for arm, command in commands.items():
            if env.command_closure(arm, command) < 0.5:
                self.closed_for[arm], self.held[arm] = 0, False
                continue
            self.closed_for[arm] += 1
            grasping = env.is_grasping(arm)
            if grasping is None:
                continue
            if grasping:
                self.held[arm] = True
            elif self.held[arm]:
                return OBJECT_LOST, arm
            elif self.closed_for[arm] > self.patience:
                return GRASP_MISSED, arm
        return None


# --------------------------------------------------------------------------------------------------------------
# registration per subtask
# --------------------------------------------------------------------------------------------------------------
class Registrar:
    """The registration strategies of one generation config, chosen per subtask (see
    :func:`softmimicgen.registration.strategy_name`): in ``soft`` mode TPS on nodes for soft subtasks and the rigid
    object-frame transform for rigid ones, in ``soft-rpm`` TPS-RPM / rigid, in ``mimicgen`` rigid everywhere; a
    subtask's explicit ``registration`` wins in the soft modes.

    One instance per strategy name lives as long as the registrar, so the TPS strategy's solver cache (one
    factorisation per source segment start) is shared by every attempt of a worker.
    """

    #: strategy name -> the config's fit-settings kind (``GenerationConfig.registration_kwargs``)
    SETTINGS_KIND = {"tps": "tps", "tps_rpm": "rpm"}

    def __init__(self, config: GenerationConfig) -> None:
        self.config = config
        self._strategies: dict[str, RegistrationStrategy] = {}

    def name(self, spec: SubtaskSpec) -> str:
        """The strategy name for a subtask under this config's mode."""
        return strategy_name(self.config.mode, spec.soft, spec.registration)

    def strategy(self, spec: SubtaskSpec) -> RegistrationStrategy:
        name = self.name(spec)
        if name not in self._strategies:
            kind = self.SETTINGS_KIND.get(name)
            settings = self.config.registration_kwargs(kind) if kind is not None else {}
            if name == "tps_rpm":
                settings = {"num_points": self.config.rpm_points, **settings}
            self._strategies[name] = make_registration(name, **settings)
        return self._strategies[name]

    def observe(self, env, spec: SubtaskSpec, rng: np.random.Generator) -> Observation:
        """What the subtask's strategy observes of its object in the current scene."""
        return self.strategy(spec).observe(env, spec.object_ref, rng)

    def register(self, seg: SourceSegment, start: int, now: Observation) -> tuple[Warp, float]:
        """Warp from ``seg``'s object at frame ``start`` to the observation ``now``, and its cost."""
        return self.strategy(seg.spec).register(seg.start_state(start), now)


# --------------------------------------------------------------------------------------------------------------
# the attempt
# --------------------------------------------------------------------------------------------------------------
@dataclass
class _ArmState:
    """One arm during an attempt: its subtasks, boundary offsets and the waypoint queue being executed.

    ``gates``: ``(queue position, subtask waited for)``; the arm holds at that position until that subtask (of
    another arm) has ended (``Sequential`` with ``min_time_diff >= 0``). ``ended``: subtask index -> control steps
    done when it ended.
    """

    subtasks: tuple[SubtaskSpec, ...]
    offsets: list[int]
    next_subtask: int = 0
    queue: Waypoints = field(default_factory=Waypoints.empty)
    pos: int = 0
    last_target: np.ndarray = field(default_factory=lambda: np.eye(4))
    last_gripper: Command = 0.0
    current: str | None = None
    record: SubtaskRecord | None = None
    segment_pos: int = 0
    gates: list[tuple[int, SubtaskRef]] = field(default_factory=list)
    ended: dict[int, int] = field(default_factory=dict)

    @property
    def idle(self) -> bool:
        return self.pos >= len(self.queue)

    @property
    def finished(self) -> bool:
        return self.idle and self.next_subtask >= len(self.subtasks)


def sample_offsets(subtasks: tuple[SubtaskSpec, ...], rng: np.random.Generator, enabled: bool) -> list[int]:
    """Per-subtask boundary offsets (steps), inclusive ranges; the last subtask's end never moves."""
    out = []
    for i, st in enumerate(subtasks):
        lo, hi = st.term_offset_range
        out.append(int(rng.integers(lo, hi + 1)) if enabled and i < len(subtasks) - 1 and hi >= lo else 0)
    return out


def segment_window(seg: SourceSegment, offsets: list[int], skip_head: int = 0) -> tuple[int, int]:
    """Frames ``[start, end)`` of a segment with the attempt's boundary offsets applied and ``skip_head`` frames
    dropped from its start (the subtask's ``SubtaskSpec.skip_head``), clipped to the episode."""
    i = seg.subtask_index
    start = seg.start + (offsets[i - 1] if i > 0 else 0) + int(skip_head)
    end = seg.end + offsets[i]
    length = seg.episode.length
    start = int(np.clip(start, 0, length - 1))
    end = int(np.clip(end, start + 1, length))
    return start, end


def interpolation_steps(start: np.ndarray, end: np.ndarray, min_steps: int, fps: int, speed: float,
                        angular_speed: float) -> int:
    """Steps to move from ``start`` to ``end`` (4x4 poses): at least ``min_steps``, and no faster than ``speed`` m/s
    and ``angular_speed`` rad/s at ``fps`` control steps per second."""
    dist = float(np.linalg.norm(end[:3, 3] - start[:3, 3]))
    r = start[:3, :3].T @ end[:3, :3]
    angle = float(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)))
    need = max(dist / speed if speed > 0 else 0.0, angle / angular_speed if angular_speed > 0 else 0.0) * fps
    return max(int(min_steps), int(np.ceil(need)))


@dataclass
class _Choice:
    """A selected source segment and the warp that moves it into the scene now."""

    segment: SourceSegment
    window: tuple[int, int]
    warp: Warp
    cost: float
    registration: str
    num_candidates: int
    registration_s: float


def _choose(env, library: SourceLibrary, config: GenerationConfig, registrar: Registrar, arm: str, index: int,
            spec: SubtaskSpec, offsets: list[int], rng: np.random.Generator,
            episodes: set[int] | None = None) -> _Choice:
    """Observe the subtask's object, register the candidate segments (restricted to ``episodes``) and select one."""
    segments = library.candidates(arm, index)
    if episodes is not None:
        segments = [s for s in segments if s.episode_index in episodes]
        if not segments:
            raise ValueError(f"no source segment of {arm}/{spec.name} in episodes {sorted(episodes)}")
    t0 = time.perf_counter()
    now = registrar.observe(env, spec, rng)
    windows = [segment_window(s, offsets, spec.skip_head) for s in segments]
    obj_pose = env.object_pose(spec.object_ref) if spec.selection_strategy == "nearest_object" else None
    cands = []
    fitted: dict[int, tuple[Warp, float]] = {}
    for j, (seg, (ws, _)) in enumerate(zip(segments, windows, strict=True)):
        dist = pose_distance(seg.start_object_pose(ws), obj_pose) if obj_pose is not None else np.inf
        cost = np.inf
        if needs_all_registrations(spec.selection_strategy) or len(segments) == 1:
            fitted[j] = registrar.register(seg, ws, now)
            cost = fitted[j][1]
        cands.append(Candidate(j, cost, dist))
    choice = select(spec.selection_strategy, cands, spec.selection_k, rng)
    if choice not in fitted:
        fitted[choice] = registrar.register(segments[choice], windows[choice][0], now)
    warp, cost = fitted[choice]
    return _Choice(segments[choice], windows[choice], warp, float(cost), registrar.name(spec), len(segments),
                   time.perf_counter() - t0)


def _warped_segment(env, config: GenerationConfig, arm: str, state: _ArmState, spec: SubtaskSpec,
                    seg: SourceSegment, window: tuple[int, int], warp: Warp) -> tuple[Waypoints, Waypoints]:
    """(approach, segment): interpolation from the arm's last target + fixed steps, and the warped source segment
    (its commands replayed unwarped). Raises a ``warp_rejected`` failure for an invalid warp."""
    from softmimicgen.warp import warp_poses

    poses, commands = seg.window(*window)
    offset = env.grasp_offset(arm) if config.grasp_point_warp else None
    warped, valid = warp_poses(warp, poses, grasp_offset=offset, max_condition=config.max_condition)
    if not np.all(valid):
        raise _Failure(WARP_REJECTED, f"{arm}/{spec.name}")
    steps = interpolation_steps(state.last_target, warped[0], spec.num_interpolation_steps, env.fps,
                                config.max_interpolation_speed, config.max_interpolation_angular_speed)
    approach = interpolation(state.last_target, warped[0], state.last_gripper, steps)
    approach = approach.then(hold(warped[0], state.last_gripper, spec.num_fixed_steps))
    return approach, Waypoints(warped, commands)


def plan_subtask(env, library: SourceLibrary, config: GenerationConfig, registrar: Registrar, arm: str,
                 state: _ArmState, rng: np.random.Generator,
                 episodes: set[int] | None = None) -> tuple[Waypoints, SubtaskRecord]:
    """Choose and warp a source segment for the arm's next subtask (not coordinated); the waypoints to execute.

    ``episodes`` restricts the choice to those source episodes (shared source selection).
    """
    i = state.next_subtask
    spec = config.subtask(state.subtasks[i])
    c = _choose(env, library, config, registrar, arm, i, spec, state.offsets, rng, episodes)
    record = SubtaskRecord(arm, i, spec.name, c.segment.episode_index, c.window, c.cost, c.num_candidates,
                           c.registration_s, registration=c.registration)
    approach, segment = _warped_segment(env, config, arm, state, spec, c.segment, c.window, c.warp)
    state.segment_pos = len(approach)
    return add_action_noise(approach.then(segment), spec.action_noise, rng), record


def _pair_warp(env, config: GenerationConfig, coord: Coordination, choice: _Choice) -> Warp:
    """The one warp both arms of a coordinated pair are moved by (see ``Coordination.scheme``)."""
    if coord.scheme == "transform":
        return choice.warp
    shift = np.zeros(3)
    if coord.scheme == "translate":
        pose = choice.segment.window(*choice.window)[0][0]
        grasp = pose[:3, 3] + pose[:3, :3] @ (env.grasp_offset(coord.first[0]) if config.grasp_point_warp else 0.0)
        shift = np.asarray(choice.warp(grasp)) - grasp
    return RigidWarp(np.eye(3), shift)


class _Scheduler:
    """The attempt's constraint bookkeeping: who may start, who must hold, pair decisions, shared source."""

    def __init__(self, spec: TaskSpec, states: dict[str, _ArmState]) -> None:
        self.spec, self.states = spec, states
        self.pair_choices: dict[Coordination, tuple[_Choice, Warp]] = {}
        self.shared_episode: int | None = None

    def ended(self, ref: SubtaskRef) -> bool:
        return ref[1] in self.states[ref[0]].ended

    def may_start(self, ref: SubtaskRef) -> bool:
        """All ``min_time_diff=-1`` waits of ``ref`` are over."""
        return all(self.ended(c.first) for c in self.spec.waits_for(ref) if c.min_time_diff < 0)

    def ready(self, ref: SubtaskRef) -> bool:
        """The arm of ``ref`` is free, at that subtask, and may start it."""
        st = self.states[ref[0]]
        return st.idle and st.next_subtask == ref[1] < len(st.subtasks) and self.may_start(ref)

    def holding(self, st: _ArmState) -> bool:
        """The arm stands at a ``min_time_diff >= 0`` gate whose subtask has not ended."""
        return any(st.pos >= at and not self.ended(ref) for at, ref in st.gates)

    def episodes(self) -> set[int] | None:
        return None if self.shared_episode is None else {self.shared_episode}

    def chose(self, episode: int) -> None:
        if self.spec.select_source == "shared" and self.shared_episode is None:
            self.shared_episode = episode


def _label(states: dict[str, _ArmState], ref: SubtaskRef) -> str:
    return f"{ref[0]}/{states[ref[0]].subtasks[ref[1]].name}"


def _start(state: _ArmState, queue: Waypoints, record: SubtaskRecord, step: int, sched: _Scheduler) -> None:
    """Make ``queue`` the arm's current subtask from control step ``step`` on, with its ``min_time_diff >= 0``
    gates."""
    ref = (record.arm, record.subtask)
    state.current = f"{record.arm}/{record.name}"
    state.queue, state.pos, state.record = queue, 0, record
    record.start_step = step
    state.gates = [(max(0, len(queue) - c.min_time_diff), c.first) for c in sched.spec.waits_for(ref)
                   if c.min_time_diff >= 0 and not sched.ended(c.first)]
    state.next_subtask += 1


def _plan_pair(env, library: SourceLibrary, config: GenerationConfig, registrar: Registrar,
               states: dict[str, _ArmState], sched: _Scheduler, coord: Coordination, arms: list[str], step: int,
               rng: np.random.Generator) -> list[SubtaskRecord]:
    """Plan the members of a coordinated pair given in ``arms`` (both, or the late one without synchronised start):
    one source episode and one warp, chosen on ``coord.first``."""
    for ref in coord.members:
        if ref[0] in arms:
            states[ref[0]].current = _label(states, ref)
    if coord not in sched.pair_choices:
        arm, i = coord.first
        spec = config.subtask(states[arm].subtasks[i])
        choice = _choose(env, library, config, registrar, arm, i, spec, states[arm].offsets, rng, sched.episodes())
        sched.chose(choice.segment.episode_index)
        sched.pair_choices[coord] = (choice, _pair_warp(env, config, coord, choice))
    choice, warp = sched.pair_choices[coord]
    planned = []
    for ref in coord.members:
        if ref[0] not in arms:
            continue
        st = states[ref[0]]
        spec = config.subtask(st.subtasks[ref[1]])
        seg = next(s for s in library.candidates(*ref) if s.episode_index == choice.segment.episode_index)
        window = choice.window if ref == coord.first else segment_window(seg, st.offsets, spec.skip_head)
        approach, segment = _warped_segment(env, config, ref[0], st, spec, seg, window, warp)
        planned.append((ref, st, spec, window, approach, segment))
    if coord.synchronize_start and len(planned) == 2:
        # align in source time: both segments start at the earlier source start frame, plus each one's delay
        first_frame = min(p[3][0] for p in planned)
        begin = max(len(p[4]) - (p[3][0] - first_frame) for p in planned)
        planned = [(ref, st, spec, window, approach.then(hold(segment.poses[0], st.last_gripper,
                                                              begin + window[0] - first_frame - len(approach))),
                    segment) for ref, st, spec, window, approach, segment in planned]
    records = []
    for ref, st, spec, window, approach, segment in planned:
        partner = coord.partner(ref)
        first = ref == coord.first
        record = SubtaskRecord(ref[0], ref[1], spec.name, choice.segment.episode_index, window, choice.cost,
                               choice.num_candidates, choice.registration_s if first else 0.0,
                               registration=choice.registration, scheme=coord.scheme,
                               coordinated_with=_label(states, partner))
        st.segment_pos = len(approach)
        _start(st, add_action_noise(approach.then(segment), spec.action_noise, rng), record, step, sched)
        records.append(record)
    return records


def _plan_ready(env, library: SourceLibrary, config: GenerationConfig, registrar: Registrar,
                states: dict[str, _ArmState], sched: _Scheduler, step: int,
                rng: np.random.Generator) -> list[SubtaskRecord]:
    """Plan the next subtask of every free arm whose constraints allow it (arms in env order)."""
    records: list[SubtaskRecord] = []
    for arm, st in states.items():
        ref = (arm, st.next_subtask)
        if not sched.ready(ref):
            continue
        coord = sched.spec.coordination(ref)
        if coord is None:
            st.current = f"{arm}/{st.subtasks[ref[1]].name}"
            queue, record = plan_subtask(env, library, config, registrar, arm, st, rng, sched.episodes())
            sched.chose(record.source_episode)
            _start(st, queue, record, step, sched)
            records.append(record)
        elif not coord.synchronize_start:
            records += _plan_pair(env, library, config, registrar, states, sched, coord, [arm], step, rng)
        elif sched.ready(coord.partner(ref)):
            records += _plan_pair(env, library, config, registrar, states, sched, coord,
                                  [coord.first[0], coord.second[0]], step, rng)
    return records


def run_attempt(env, library: SourceLibrary, config: GenerationConfig, attempt: int,
                registrar: Registrar | None = None, record: bool = True) -> AttemptResult:
    """Generate one episode in a fresh scene (seed from ``config.seed`` and ``attempt``)."""
    t_start = time.perf_counter()
    seed = attempt_seed(config.seed, attempt)
    registrar = registrar or Registrar(config)
    rng = np.random.default_rng([seed, 1])  # attempt randomness: offsets, selection, noise, point clouds
    obs = env.reset(seed, config.distribution)
    spec: TaskSpec = env.task_spec
    states: dict[str, _ArmState] = {}
    for arm in env.arms:
        subtasks = tuple(config.subtask(s) for s in spec.subtasks(arm))
        states[arm] = _ArmState(subtasks, sample_offsets(subtasks, rng, config.offsets),
                                last_target=env.eef_pose(arm), last_gripper=env.gripper(arm))
    sched = _Scheduler(spec, states)
    frames: list[dict[str, Any]] | None = [] if record else None
    records: list[SubtaskRecord] = []
    sim_s = 0.0
    steps = 0
    off_track = 0
    grasp = GraspMonitor(tuple(env.arms), config.grasp_patience)
    failure: _Failure | None = None
    settle_left = config.settle_steps
    early_failure = getattr(env, "early_failure", None)  # ComposedTaskEnv's fail-fast hook (None: not offered)
    try:
        while True:
            records += _plan_ready(env, library, config, registrar, states, sched, steps, rng)
            if all(st.finished for st in states.values()):
                if settle_left <= 0:
                    break
                settle_left -= 1
            if steps >= env.max_episode_steps:
                raise _Failure(TIMEOUT, _current(states))
            targets, grippers = {}, {}
            for arm, st in states.items():
                if not st.idle and not sched.holding(st):
                    if st.pos == st.segment_pos and st.record is not None:
                        st.record.segment_step = steps
                    st.last_target, st.last_gripper = st.queue.poses[st.pos], st.queue.command(st.pos)
                    st.pos += 1
                targets[arm], grippers[arm] = st.last_target, st.last_gripper
            action = env.target_to_action(targets, grippers)
            if frames is not None:
                # the observation the last reset/step returned: planning since then only observed the scene
                frames.append(make_frame(env, action, seed, observation=obs if isinstance(obs, dict) else None))
            t0 = time.perf_counter()
            obs = env.step(action)
            sim_s += time.perf_counter() - t0
            steps += 1
            for st in states.values():
                if st.idle and st.record is not None and st.record.end_step < 0:
                    st.record.end_step = steps
                    st.ended[st.record.subtask] = steps
            errors = {a: float(np.linalg.norm(env.eef_pose(a)[:3, 3] - targets[a][:3, 3])) for a in env.arms}
            worst = max(errors, key=errors.__getitem__)
            off_track = off_track + 1 if errors[worst] > config.tracking_threshold else 0
            if off_track >= config.tracking_patience:
                raise _Failure(TRACKING, states[worst].current)
            lost = grasp.update(env, grippers)
            if lost is not None:
                raise _Failure(lost[0], states[lost[1]].current)
            if early_failure is not None:
                reason = early_failure({arm: _subtask_name(st) for arm, st in states.items()})
                if reason is not None:  # the task says the attempt can no longer succeed: stop it now
                    raise _Failure(TASK_FAILURE, _current(states), str(reason))
        success = bool(env.is_success())
        if not success:
            failure = _Failure(TASK_FAILURE, _current(states), env.failure_reason())
    except _Failure as f:
        failure, success = f, False
    except (ValueError, FloatingPointError, np.linalg.LinAlgError, mujoco_errors()) as e:
        # one broken attempt (unstable physics, a degenerate registration) must not end a run of thousands
        failure, success = _Failure(SIM_ERROR, _current(states), f"{type(e).__name__}: {e}"[:300]), False
    return AttemptResult(
        attempt=attempt,
        seed=seed,
        success=success,
        failure_reason=None if failure is None else failure.reason,
        failure_subtask=None if failure is None else failure.where,
        failure_detail=None if failure is None else failure.detail,
        subtasks=records,
        num_steps=steps,
        registration_s=sum(r.registration_s for r in records),
        sim_s=sim_s,
        total_s=time.perf_counter() - t_start,
        frames=frames,
    )


def mujoco_errors() -> type[Exception]:
    """MuJoCo's own exception type (FatalError), or a placeholder when MuJoCo is not installed."""
    try:
        import mujoco

        return mujoco.FatalError
    except (ImportError, AttributeError):
        return RuntimeError


def _subtask_name(state: _ArmState) -> str | None:
    """Name of the subtask the arm executes (or last executed), None before its first one."""
    return state.record.name if state.record is not None else None


def _current(states: dict[str, _ArmState]) -> str | None:
    names = [st.current for st in states.values() if st.current]
    return ",".join(names) if names else None
