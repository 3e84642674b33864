"""One generation attempt: register, select, warp, interpolate and execute every subtask of every arm.

An attempt is a pure function of (config, source library, scene seed). Each arm owns its own subtask sequence and
waypoint queue (the per-arm data model of Isaac Lab Mimic); single-arm tasks go through the same path. The
episode is kept only if the task succeeds at the end, after ``settle_steps`` of holding the last targets.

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

from softmimicgen.config import GenerationConfig
from softmimicgen.recording import make_frame
from softmimicgen.registration import Observation, RegistrationStrategy, Warp, make_registration, strategy_name
from softmimicgen.selection import Candidate, needs_all_registrations, select
from softmimicgen.sim.spec import SubtaskSpec
from softmimicgen.source import SourceLibrary, SourceSegment
from softmimicgen.trajectory import Waypoints, add_action_noise, hold, interpolation, pose_distance

MODES = ("soft", "soft-rpm", "mimicgen")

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
    arm: str
    subtask: int
    name: str
    source_episode: int
    window: tuple[int, int]
    registration_cost: float
    num_candidates: int
    registration_s: float


@dataclass
class AttemptResult:
    attempt: int
    seed: int
    success: bool
    failure_reason: str | None
    failure_subtask: str | None  # "<arm>/<subtask name>"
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
        return {
            "seed": self.seed,
            "attempt": self.attempt,
            "mode": config.mode,
            "task": config.task,
            "source_episodes": [s.source_episode for s in self.subtasks],
            "registration_costs": [s.registration_cost for s in self.subtasks],
            "subtasks": [f"{s.arm}/{s.name}" for s in self.subtasks],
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

    Works with any task whose ``is_grasping(arm)`` returns a bool; does nothing when it returns None.
    """

    def __init__(self, arms: tuple[str, ...], patience: int) -> None:
        self.patience = patience
        self.closed_for = dict.fromkeys(arms, 0)
        self.held = dict.fromkeys(arms, False)

    def update(self, env, grippers: dict[str, float]) -> str | None:
        for arm, g in grippers.items():
            if g < 0.5:
                self.closed_for[arm], self.held[arm] = 0, False
                continue
            self.closed_for[arm] += 1
            grasping = env.is_grasping(arm)
            if grasping is None:
                continue
            if grasping:
                self.held[arm] = True
            elif self.held[arm]:
                return OBJECT_LOST
            elif self.closed_for[arm] > self.patience:
                return GRASP_MISSED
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
    subtasks: tuple[SubtaskSpec, ...]
    offsets: list[int]
    next_subtask: int = 0
    queue: Waypoints = field(default_factory=Waypoints.empty)
    pos: int = 0
    last_target: np.ndarray = field(default_factory=lambda: np.eye(4))
    last_gripper: float = 0.0
    current: str | None = None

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


def segment_window(seg: SourceSegment, offsets: list[int]) -> tuple[int, int]:
    """Frames ``[start, end)`` of a segment with the attempt's boundary offsets applied (clipped to the episode)."""
    i = seg.subtask_index
    start = seg.start + (offsets[i - 1] if i > 0 else 0)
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


def plan_subtask(env, library: SourceLibrary, config: GenerationConfig, registrar: Registrar, arm: str,
                 state: _ArmState, rng: np.random.Generator) -> tuple[Waypoints, SubtaskRecord]:
    """Choose and warp a source segment for the arm's next subtask; the waypoints to execute."""
    from softmimicgen.warp import warp_poses

    i = state.next_subtask
    spec = config.subtask(state.subtasks[i])
    where = f"{arm}/{spec.name}"
    segments = library.candidates(arm, i)
    t0 = time.perf_counter()
    now = registrar.observe(env, spec, rng)
    windows = [segment_window(s, state.offsets) for s in segments]
    obj_pose = env.object_pose(spec.object_ref) if spec.selection_strategy == "nearest_object" else None
    cands = []
    fitted: dict[int, tuple[Any, float]] = {}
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
    reg_s = time.perf_counter() - t0
    seg = segments[choice]
    ws, we = windows[choice]
    poses, gripper = seg.window(ws, we)
    offset = env.grasp_offset(arm) if config.grasp_point_warp else None
    warped, valid = warp_poses(warp, poses, grasp_offset=offset, max_condition=config.max_condition)
    record = SubtaskRecord(arm, i, spec.name, seg.episode_index, (ws, we), float(cost), len(segments), reg_s)
    if not np.all(valid):
        raise _Failure(WARP_REJECTED, where)
    steps = interpolation_steps(state.last_target, warped[0], spec.num_interpolation_steps, env.fps,
                                config.max_interpolation_speed, config.max_interpolation_angular_speed)
    wp = interpolation(state.last_target, warped[0], state.last_gripper, steps)
    wp = wp.then(hold(warped[0], state.last_gripper, spec.num_fixed_steps))
    wp = add_action_noise(wp.then(Waypoints(warped, gripper)), spec.action_noise, rng)
    return wp, record


def run_attempt(env, library: SourceLibrary, config: GenerationConfig, attempt: int,
                registrar: Registrar | None = None, record: bool = True) -> AttemptResult:
    """Generate one episode in a fresh scene (seed from ``config.seed`` and ``attempt``)."""
    t_start = time.perf_counter()
    seed = attempt_seed(config.seed, attempt)
    registrar = registrar or Registrar(config)
    rng = np.random.default_rng([seed, 1])  # attempt randomness: offsets, selection, noise, point clouds
    env.reset(seed, config.distribution)
    states: dict[str, _ArmState] = {}
    for arm in env.arms:
        subtasks = tuple(config.subtask(s) for s in env.task_spec.subtasks(arm))
        states[arm] = _ArmState(subtasks, sample_offsets(subtasks, rng, config.offsets),
                                last_target=env.eef_pose(arm), last_gripper=env.gripper(arm))
    frames: list[dict[str, Any]] | None = [] if record else None
    records: list[SubtaskRecord] = []
    sim_s = 0.0
    steps = 0
    off_track = 0
    grasp = GraspMonitor(tuple(env.arms), config.grasp_patience)
    failure: _Failure | None = None
    settle_left = config.settle_steps
    try:
        while True:
            for arm, st in states.items():
                if st.idle and st.next_subtask < len(st.subtasks):
                    st.current = f"{arm}/{st.subtasks[st.next_subtask].name}"
                    st.queue, rec = plan_subtask(env, library, config, registrar, arm, st, rng)
                    st.pos = 0
                    st.next_subtask += 1
                    records.append(rec)
            if all(st.finished for st in states.values()):
                if settle_left <= 0:
                    break
                settle_left -= 1
            if steps >= env.max_episode_steps:
                raise _Failure(TIMEOUT, _current(states))
            targets, grippers = {}, {}
            for arm, st in states.items():
                if not st.idle:
                    st.last_target, st.last_gripper = st.queue.poses[st.pos], float(st.queue.gripper[st.pos])
                    st.pos += 1
                targets[arm], grippers[arm] = st.last_target, st.last_gripper
            action = env.target_to_action(targets, grippers)
            if frames is not None:
                frames.append(make_frame(env, action, seed))
            t0 = time.perf_counter()
            env.step(action)
            sim_s += time.perf_counter() - t0
            steps += 1
            err = max(np.linalg.norm(env.eef_pose(a)[:3, 3] - targets[a][:3, 3]) for a in env.arms)
            off_track = off_track + 1 if err > config.tracking_threshold else 0
            if off_track >= config.tracking_patience:
                raise _Failure(TRACKING, _current(states))
            lost = grasp.update(env, grippers)
            if lost is not None:
                raise _Failure(lost, _current(states))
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


def _current(states: dict[str, _ArmState]) -> str | None:
    names = [st.current for st in states.values() if st.current]
    return ",".join(names) if names else None
