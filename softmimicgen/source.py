"""Read source LeRobotDatasets and segment each episode into object-centric subtasks, per arm.

A subtask ends at the first 0->1 transition of its termination signal after the previous boundary (MimicGen's
rule), or at a boundary given by hand (``softmimicgen annotate``), or - for datasets without signals - at gripper
changes. Boundaries are frame indices: subtask ``i`` of an episode covers frames ``[b_{i-1}, b_i)`` with
``b_{-1} = 0`` and the last subtask running to the end of the episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from softmimicgen.datasets import DATAGEN_PREFIX, DatasetError, check_dataset, read_frames, read_sidecar, write_sidecar
from softmimicgen.registration.strategies import REGISTRATIONS, SourceState
from softmimicgen.sim.spec import Coordination, SubtaskSpec, TaskSpec


@dataclass
class SourceEpisode:
    """One source episode's datagen arrays (frames ``0..T-1``), world frame, metres."""

    episode_index: int
    target_poses: dict[str, np.ndarray]  # arm -> (T,4,4) commanded eef poses
    eef_poses: dict[str, np.ndarray]  # arm -> (T,4,4) measured eef poses
    gripper: dict[str, np.ndarray]  # arm -> (T,) gripper commands in [0,1], or (T,k) commands of width k
    nodes: dict[str, np.ndarray]  # object -> (T,N,3)
    object_poses: dict[str, np.ndarray]  # object -> (T,4,4)
    signals: dict[str, np.ndarray]  # name -> (T,) bool

    @property
    def length(self) -> int:
        return len(next(iter(self.target_poses.values())))


@dataclass
class SourceSegment:
    """One subtask segment of one arm of one source episode.

    ``start``/``end`` are frame indices of the unshifted boundaries. The generator may move ``end`` by the subtask's
    offset range at generation time (:meth:`poses`).
    """

    episode: SourceEpisode
    arm: str
    subtask_index: int
    spec: SubtaskSpec
    start: int
    end: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def episode_index(self) -> int:
        return self.episode.episode_index

    def start_nodes(self, start: int | None = None) -> np.ndarray:
        """Object nodes (N,3) at the segment start (the registration source)."""
        return self.episode.nodes[self.spec.object_ref][self.start if start is None else start]

    def start_object_pose(self, start: int | None = None) -> np.ndarray:
        """Object frame (4,4, world) at the segment start (the rigid registration source)."""
        return self.episode.object_poses[self.spec.object_ref][self.start if start is None else start]

    def start_state(self, start: int | None = None) -> SourceState:
        """The object at frame ``start`` (default: the unshifted start) as a registration source."""
        frame = self.start if start is None else int(start)
        return SourceState(self.episode_index, self.spec.object_ref, frame, self.start_nodes(frame),
                           self.start_object_pose(frame))

    def window(self, start: int, end: int) -> tuple[np.ndarray, np.ndarray]:
        """Target poses (K,4,4) and end-effector commands (K,) or (K,k) for frames ``[start, end)`` of this arm."""
        return self.episode.target_poses[self.arm][start:end], self.episode.gripper[self.arm][start:end]


@dataclass
class SourceLibrary:
    """All segments of a source dataset, indexed by ``(arm, subtask_index)``."""

    task: str
    spec: TaskSpec
    episodes: list[SourceEpisode]
    boundaries: dict[str, dict[int, list[int]]]  # arm -> episode -> boundaries
    segments: dict[tuple[str, int], list[SourceSegment]]
    root: Path

    def candidates(self, arm: str, subtask_index: int) -> list[SourceSegment]:
        return self.segments[(arm, subtask_index)]


def required_features(sidecar: dict[str, Any]) -> list[str]:
    feats = []
    for arm in sidecar["arms"]:
        feats += [f"{DATAGEN_PREFIX}target_pose.{arm}", f"{DATAGEN_PREFIX}eef_pose.{arm}",
                  f"{DATAGEN_PREFIX}gripper_command.{arm}"]
    for obj in sidecar["objects"]:
        feats += [f"{DATAGEN_PREFIX}nodes.{obj}", f"{DATAGEN_PREFIX}object_pose.{obj}"]
    feats.append(f"{DATAGEN_PREFIX}signals")
    return feats


def load_episodes(root: str | Path, task: str | None = None) -> tuple[dict[str, Any], list[SourceEpisode]]:
    """Validate and read a source dataset. Raises :class:`DatasetError` with a one-line reason."""
    root = Path(root)
    info = check_dataset(root)
    sidecar = read_sidecar(root)
    if task is not None and sidecar.get("task") != task:
        raise DatasetError(f"{root} was recorded for task {sidecar.get('task')!r}, not {task!r}")
    needed = required_features(sidecar)
    missing = [f for f in needed if f not in info["features"]]
    if missing:
        raise DatasetError(f"{root} lacks datagen features {missing} (record it with `softmimicgen record-source`)")
    cols = read_frames(root, needed + ["episode_index", "frame_index"])
    ep_index = cols["episode_index"].astype(int)
    episodes = []
    signal_names = sidecar.get("signals", [])
    for e in np.unique(ep_index):
        rows = np.flatnonzero(ep_index == e)
        rows = rows[np.argsort(cols["frame_index"][rows])]

        def pose(name: str, rows=rows) -> np.ndarray:
            return cols[name][rows].astype(np.float64).reshape(-1, 4, 4)

        sig = cols[f"{DATAGEN_PREFIX}signals"][rows]
        episodes.append(
            SourceEpisode(
                episode_index=int(e),
                target_poses={a: pose(f"{DATAGEN_PREFIX}target_pose.{a}") for a in sidecar["arms"]},
                eef_poses={a: pose(f"{DATAGEN_PREFIX}eef_pose.{a}") for a in sidecar["arms"]},
                gripper={a: _commands(cols[f"{DATAGEN_PREFIX}gripper_command.{a}"][rows]) for a in sidecar["arms"]},
                nodes={o: cols[f"{DATAGEN_PREFIX}nodes.{o}"][rows].astype(np.float64).reshape(len(rows), -1, 3)
                       for o in sidecar["objects"]},
                object_poses={o: pose(f"{DATAGEN_PREFIX}object_pose.{o}") for o in sidecar["objects"]},
                signals={n: sig[:, i] > 0.5 for i, n in enumerate(signal_names)},
            )
        )
    return sidecar, episodes


def _commands(column: np.ndarray) -> np.ndarray:
    """A command column as (T,) for width 1 or (T,k) for wider commands (hand joint targets), float64."""
    arr = np.asarray(column, float)
    arr = arr.reshape(len(arr), -1)
    return arr[:, 0].copy() if arr.shape[1] == 1 else arr


def source_grasp_mode(sidecar: dict[str, Any]) -> str | None:
    """The grasp mode a source dataset was recorded with (``"attach"`` | ``"pinch"``), from its sidecar: the
    top-level ``grasp_mode`` written by ``record-source``, else the scene metadata's; ``None`` when neither is there
    (then the source used its task's default mode)."""
    mode = sidecar.get("grasp_mode")
    if mode is None and isinstance(sidecar.get("scene"), dict):
        mode = sidecar["scene"].get("grasp_mode")
    return mode if isinstance(mode, str) else None


def first_rise(signal: np.ndarray, after: int) -> int | None:
    """Index of the first 0->1 transition of a boolean signal strictly after frame ``after`` (the new-1 frame)."""
    s = np.asarray(signal, bool)
    for t in range(max(after, 0) + 1, len(s)):
        if s[t] and not s[t - 1]:
            return t
    return None


def gripper_changes(gripper: np.ndarray, threshold: float = 0.5) -> list[int]:
    """Frames where the binarised gripper command changes (open<->closed). For (T,k) commands the first component
    is used (``TaskEnv.command_closure``'s default); tasks with hands should give termination signals instead."""
    g = np.asarray(gripper, float)
    closed = (g if g.ndim == 1 else g.reshape(len(g), -1)[:, 0]) > threshold
    return [int(t) for t in np.flatnonzero(closed[1:] != closed[:-1]) + 1]


def auto_boundaries(episode: SourceEpisode, arm: str, subtasks: tuple[SubtaskSpec, ...]) -> list[int]:
    """Subtask end frames (one per subtask but the last) from termination signals; gripper changes as fallback."""
    bounds: list[int] = []
    prev = 0
    for i, st in enumerate(subtasks[:-1]):
        t = None
        if st.term_signal is not None and st.term_signal in episode.signals:
            t = first_rise(episode.signals[st.term_signal], prev)
        if t is None:
            changes = [c for c in gripper_changes(episode.gripper[arm]) if c > prev]
            if changes:
                t = changes[0]
        if t is None:
            raise DatasetError(
                f"episode {episode.episode_index}: cannot find the end of subtask {i} ({st.name!r}) for arm {arm!r}: "
                f"signal {st.term_signal!r} never rises and the gripper never changes (annotate it by hand)"
            )
        bounds.append(t)
        prev = t
    return bounds


def validate_boundaries(bounds: list[int], length: int, num_subtasks: int, where: str) -> None:
    if len(bounds) != num_subtasks - 1:
        raise DatasetError(f"{where}: expected {num_subtasks - 1} boundaries for {num_subtasks} subtasks, got {bounds}")
    prev = 0
    for b in bounds:
        if not 0 < b < length:
            raise DatasetError(f"{where}: boundary {b} out of range (1..{length - 1})")
        if b <= prev:
            raise DatasetError(f"{where}: boundaries {bounds} are not strictly increasing")
        prev = b


def load_source(root: str | Path, task_name: str, spec: TaskSpec) -> SourceLibrary:
    """Read a source dataset and build its segment library (hand annotations win over automatic ones)."""
    for arm, subtasks in spec.arms.items():
        for st in subtasks:
            if st.registration is not None and st.registration not in REGISTRATIONS:
                raise ValueError(f"task {task_name!r} subtask {arm}/{st.name}: unknown registration "
                                 f"{st.registration!r}; known: {', '.join(sorted(REGISTRATIONS))}")
    sidecar, episodes = load_episodes(root, task_name)
    annotations = sidecar.get("annotations", {})
    boundaries: dict[str, dict[int, list[int]]] = {}
    segments: dict[tuple[str, int], list[SourceSegment]] = {}
    for arm, subtasks in spec.arms.items():
        if arm not in sidecar["arms"]:
            raise DatasetError(f"{root} has no data for arm {arm!r} (arms: {sidecar['arms']})")
        boundaries[arm] = {}
        for i in range(len(subtasks)):
            segments[(arm, i)] = []
        for ep in episodes:
            given = annotations.get(arm, {}).get(str(ep.episode_index))
            bounds = list(given) if given is not None else auto_boundaries(ep, arm, subtasks)
            validate_boundaries(bounds, ep.length, len(subtasks), f"{root} episode {ep.episode_index} arm {arm}")
            boundaries[arm][ep.episode_index] = bounds
            edges = [0, *bounds, ep.length]
            for i, st in enumerate(subtasks):
                segments[(arm, i)].append(SourceSegment(ep, arm, i, st, edges[i], edges[i + 1]))
    check_coordination(spec, segments, root)
    return SourceLibrary(task_name, spec, episodes, boundaries, segments, Path(root))


def check_coordination(spec: TaskSpec, segments: dict[tuple[str, int], list[SourceSegment]], root: str | Path) -> None:
    """Every coordinated pair must overlap in time in every source episode (one-line :class:`DatasetError`).

    The generator aligns a pair in source time, so segments of different lengths are fine; segments that never
    overlap (the two arms did those subtasks at different times in the demo) cannot run in lockstep.
    """
    for c in spec.constraints:
        if not isinstance(c, Coordination):
            continue
        (a, i), (b, j) = c.members
        for sa, sb in zip(segments[(a, i)], segments[(b, j)], strict=True):
            if max(sa.start, sb.start) >= min(sa.end, sb.end):
                raise DatasetError(
                    f"{root} episode {sa.episode_index}: coordinated subtasks {a}/{sa.spec.name} [{sa.start}, "
                    f"{sa.end}) and {b}/{sb.spec.name} [{sb.start}, {sb.end}) do not overlap in time (annotate "
                    f"the boundaries so they do, or drop the Coordination)")


def parse_boundaries(text: str) -> dict[int, list[int]]:
    """Parse ``"0:40,90;1:35,80"`` (episode:boundaries; ...) into ``{0: [40, 90], 1: [35, 80]}``."""
    out: dict[int, list[int]] = {}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        if ":" not in part:
            raise ValueError(f"bad boundaries {part!r}: expected EPISODE:B1,B2,... (e.g. 0:40,90;1:35,80)")
        ep, values = part.split(":", 1)
        try:
            out[int(ep)] = [int(v) for v in values.split(",") if v.strip()]
        except ValueError as e:
            raise ValueError(f"bad boundaries {part!r}: episode and boundaries must be integers") from e
    if not out:
        raise ValueError("no boundaries given (expected e.g. 0:40,90;1:35,80)")
    return out


def annotate(root: str | Path, spec: TaskSpec, arm: str, boundaries: dict[int, list[int]]) -> dict[str, Any]:
    """Validate hand-given boundaries against the dataset and store them in its sidecar."""
    sidecar, episodes = load_episodes(root)
    if arm not in spec.arms:
        raise DatasetError(f"task {sidecar['task']!r} has no arm {arm!r} (arms: {sorted(spec.arms)})")
    by_index = {ep.episode_index: ep for ep in episodes}
    for e, bounds in boundaries.items():
        if e not in by_index:
            raise DatasetError(f"episode {e} not in {root} (episodes 0..{len(episodes) - 1})")
        validate_boundaries(bounds, by_index[e].length, len(spec.arms[arm]), f"episode {e} arm {arm}")
    ann = sidecar.setdefault("annotations", {}).setdefault(arm, {})
    ann.update({str(e): b for e, b in boundaries.items()})
    write_sidecar(root, sidecar)
    return sidecar
