"""LeRobotDataset v3 writing, reading, provenance and merging for SoftMimicGen.

Every dataset this project writes goes through :class:`DatasetWriter`: it writes into ``<root>.partial``, always
finalizes (also on exceptions and Ctrl-C), and renames to ``<root>`` only when complete, so a directory named like a
dataset is always a complete one. It refuses to overwrite an existing dataset unless asked.

Besides LeRobot's own files, a SoftMimicGen dataset carries two sidecars in ``meta/``:

* ``meta/softmimicgen.json``: task name, datagen schema (arms, objects, signals), scene metadata, annotations.
* ``meta/softmimicgen_provenance.jsonl``: one JSON object per episode (``episode_index``, ``seed``, ...).

Both are caches: the frames carry the same information in ``datagen.provenance`` / ``datagen.dataset`` (first frame
of each episode), which LeRobot's own tools keep (:mod:`softmimicgen.provenance`).

Datagen features (read by the generator, ignored by policies because they are not ``observation.*``):

* ``datagen.eef_pose.<arm>`` / ``datagen.target_pose.<arm>``: float32 (16,), 4x4 world pose, row-major.
* ``datagen.gripper_command.<arm>``: float32 (k,), the end-effector command (a gripper: k = 1, 0 open .. 1 closed;
  a hand: its k finger joint targets, radians).
* ``datagen.nodes.<object>``: float32 (3N,), registration nodes in world metres, flattened row-major (N,3).
* ``datagen.object_pose.<object>``: float32 (16,), object frame (4x4, world).
* ``datagen.signals``: float32 (K,), the subtask signals (0/1) in ``meta/softmimicgen.json["signals"]`` order.
* ``datagen.scene_seed``: int64 (1,), the seed the episode's scene was reset from (provenance that survives any
  LeRobot tool).
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import shutil
import warnings
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from softmimicgen.provenance import (
    PROVENANCE_KEY,
    episode_provenance_values,
    provenance_features,
    read_column_provenance,
    read_column_sidecar,
)

SIDECAR = "softmimicgen.json"
PROVENANCE = "softmimicgen_provenance.jsonl"
PARTIAL_SUFFIX = ".partial"
DATAGEN_PREFIX = "datagen."

log = logging.getLogger(__name__)
os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its whole config per video at the default level
os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")  # one progress bar per run is ours, not per episode
warnings.filterwarnings("ignore", message="Cannot enable progress bars")
# Data-file size cap (MB) for merged datasets. LeRobot's ``aggregate_datasets`` appends each shard by reading the
# current data file and writing it back whole, so below the cap a merge costs O(shards x file size): with LeRobot's
# 100 MB default, 163 shards of a 500-demo cube run rewrote a file growing to 67 MB 163 times (~13 min of a 29-min
# run). Rotating at 8 MB bounds every rewrite, so the merge is linear in the data written.
MERGE_DATA_FILE_MB = 8.0
VIDEO_BACKEND = "pyav"  # torchcodec needs system FFmpeg libraries that most CPU machines lack


class DatasetError(ValueError):
    """A dataset on disk is missing, incomplete, corrupt, or not what was asked for (one-line message)."""


def quiet_libav() -> None:
    """Only errors from FFmpeg itself: LeRobot restores libav's default log callback, which prints a note
    ("Starting second pass: moving the moov atom ...") for every mp4 it closes."""
    import av

    av.logging.set_level(av.logging.ERROR)
    if hasattr(av.logging, "set_libav_level"):
        av.logging.set_libav_level(av.logging.ERROR)


@contextlib.contextmanager
def quiet_lerobot() -> Iterator[None]:
    """Run LeRobot's dataset tools without their progress bars and import notes on stderr.

    ``aggregate_datasets`` / ``delete_episodes`` / ``remove_feature`` print a tqdm bar per step, and the first
    ``LeRobotDataset`` load logs a multi-page torchcodec traceback when system FFmpeg is missing (we decode with pyav
    anyway). A successful run shows our progress bar and summary only; errors still propagate as exceptions.
    """
    quiet_libav()
    noisy = [logging.getLogger(name) for name in ("lerobot.utils.import_utils", "torchcodec")]
    levels = [lg.level for lg in noisy]
    for lg in noisy:
        lg.setLevel(logging.ERROR)
    try:
        with contextlib.redirect_stderr(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, level in zip(noisy, levels, strict=True):
            lg.setLevel(level)


# ----------------------------------------------------------------------------------------------------------------
# protection: a command never deletes or writes into one of its own inputs
# ----------------------------------------------------------------------------------------------------------------
def _real(path: str | Path) -> Path:
    """Absolute path with every symbolic link resolved (also for a path that does not exist yet)."""
    return Path(os.path.realpath(os.path.abspath(os.fspath(path))))


def check_no_overlap(inputs: dict[str, str | Path | None], outputs: dict[str, str | Path | None]) -> None:
    """Refuse (one-line :class:`DatasetError`) when any output is, contains, or lies inside any input.

    ``inputs`` / ``outputs`` map a name for the message (``"--source"``) to a path; ``None`` entries are skipped.
    Paths are compared after resolving symbolic links, so a link to the input is the input. Called before anything is
    created or deleted, so ``--overwrite`` can never remove a command's own input.
    """
    for in_name, in_path in inputs.items():
        if in_path is None:
            continue
        src = _real(in_path)
        for out_name, out_path in outputs.items():
            if out_path is None:
                continue
            dst = _real(out_path)
            if dst == src:
                how = "is"
            elif dst.is_relative_to(src):
                how = "lies inside"
            elif src.is_relative_to(dst):
                how = "contains"
            else:
                continue
            raise DatasetError(f"{out_name} {out_path} {how} {in_name} {in_path}: a command never writes into or "
                               f"deletes its own input; choose another {out_name.split()[0]}")


def check_output_location(root: str | Path, flag: str = "--output", kind: str = "directory") -> None:
    """Refuse (one-line :class:`DatasetError`) an output that is a file, a symbolic link, under a file, or in a
    directory this process cannot write; creates nothing (a write probe is removed at once)."""
    root = Path(root)
    if root.is_symlink():
        raise DatasetError(f"{flag} {root} is a symbolic link; give the real path (links are never deleted or "
                           "replaced)")
    if kind == "directory" and root.exists() and not root.is_dir():
        raise DatasetError(f"{flag} {root} is a file, not a directory")
    if kind == "file" and root.is_dir():
        raise DatasetError(f"{flag} {root} is a directory, not a file")
    parent = _real(root).parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise DatasetError(f"{flag} {root} lies under {parent}, which is a file")
    import tempfile

    try:
        Path(tempfile.mkdtemp(prefix=".softmimicgen-probe-", dir=parent)).rmdir()
    except OSError as e:
        raise DatasetError(f"{flag} {root}: cannot write in {parent} ({e.strerror or e})") from e


# ----------------------------------------------------------------------------------------------------------------
# schema
# ----------------------------------------------------------------------------------------------------------------
def _vec(n: int, names: list[str] | None = None, dtype: str = "float32") -> dict[str, Any]:
    return {"dtype": dtype, "shape": (n,), "names": names}


def datagen_features(env) -> dict[str, dict[str, Any]]:
    """LeRobot feature specs of the datagen features of a task env (see module doc)."""
    feats: dict[str, dict[str, Any]] = {}
    for arm in env.arms:
        feats[f"{DATAGEN_PREFIX}eef_pose.{arm}"] = _vec(16)
        feats[f"{DATAGEN_PREFIX}target_pose.{arm}"] = _vec(16)
        feats[f"{DATAGEN_PREFIX}gripper_command.{arm}"] = _vec(np.atleast_1d(env.gripper(arm)).shape[0])
    for obj in env.objects:
        n = len(env.object_nodes(obj))
        feats[f"{DATAGEN_PREFIX}nodes.{obj}"] = _vec(3 * n)
        feats[f"{DATAGEN_PREFIX}object_pose.{obj}"] = _vec(16)
    signals = sorted(env.subtask_signals())
    feats[f"{DATAGEN_PREFIX}signals"] = _vec(max(len(signals), 1), names=signals or ["none"])
    feats[f"{DATAGEN_PREFIX}scene_seed"] = _vec(1, dtype="int64")
    feats.update(provenance_features())  # per-episode provenance on each episode's first frame (provenance.py)
    return feats


def dataset_features(env, with_datagen: bool = True) -> dict[str, dict[str, Any]]:
    """All features of a dataset recorded from ``env``: its observations and action, plus datagen features."""
    feats = {k: dict(v) for k, v in env.features.items()}
    if with_datagen:
        feats.update(datagen_features(env))
    return feats


def datagen_frame(env, targets: dict[str, np.ndarray], grippers: dict[str, Any], scene_seed: int) -> dict:
    """The datagen part of one frame, read from ``env`` before the action is applied."""
    frame: dict[str, np.ndarray] = {}
    for arm in env.arms:
        frame[f"{DATAGEN_PREFIX}eef_pose.{arm}"] = np.asarray(env.eef_pose(arm), np.float32).reshape(16)
        frame[f"{DATAGEN_PREFIX}target_pose.{arm}"] = np.asarray(targets[arm], np.float32).reshape(16)
        frame[f"{DATAGEN_PREFIX}gripper_command.{arm}"] = np.atleast_1d(np.asarray(grippers[arm], np.float32))
    for obj in env.objects:
        frame[f"{DATAGEN_PREFIX}nodes.{obj}"] = np.asarray(env.object_nodes(obj), np.float32).reshape(-1)
        frame[f"{DATAGEN_PREFIX}object_pose.{obj}"] = np.asarray(env.object_pose(obj), np.float32).reshape(16)
    signals = env.subtask_signals()
    values = [float(bool(signals[k])) for k in sorted(signals)] or [0.0]
    frame[f"{DATAGEN_PREFIX}signals"] = np.asarray(values, np.float32)
    frame[f"{DATAGEN_PREFIX}scene_seed"] = np.array([scene_seed], np.int64)
    return frame


def env_sidecar(env) -> dict[str, Any]:
    """The ``meta/softmimicgen.json`` content describing a dataset recorded from ``env``."""
    from softmimicgen import __version__

    return {
        "format": 1,
        "generator_version": __version__,
        "task": env.name,
        "fps": env.fps,
        "arms": list(env.arms),
        "objects": list(env.objects),
        "signals": sorted(env.subtask_signals()),
        "node_counts": {obj: len(env.object_nodes(obj)) for obj in env.objects},
        "scene": env.metadata(),
        "annotations": {},
    }


# ----------------------------------------------------------------------------------------------------------------
# writing
# ----------------------------------------------------------------------------------------------------------------
def partial_path(root: Path) -> Path:
    return root.with_name(root.name + PARTIAL_SUFFIX)


def prepare_output(root: Path, overwrite: bool) -> None:
    """Refuse (one-line error) or clear an existing output; always remove a stale ``.partial``."""
    root = Path(root)
    check_output_location(root)
    if root.exists():
        if not overwrite:
            raise DatasetError(f"output {root} already exists (pass --overwrite to replace it)")
        shutil.rmtree(root)
    if partial_path(root).exists():
        shutil.rmtree(partial_path(root))


def video_encoder():
    """One pinned encoder config for every writer, so shards always merge (libsvtav1 as LeRobot's default)."""
    from lerobot.configs.video import RGBEncoderConfig

    return RGBEncoderConfig()


class DatasetWriter:
    """Write whole episodes into a LeRobotDataset that only appears at ``root`` once complete.

    Usage::

        with DatasetWriter(root, fps=20, features=..., sidecar=...) as writer:
            writer.write_episode(frames, task="fold the towel", provenance={...})
        # <root> now exists; on an exception <root>.partial is removed and <root> does not exist

    Frames are dicts of feature name -> numpy array (exact dtype/shape of ``features``); ``task`` is added here.
    The LeRobot dataset itself is created lazily on the first episode; a writer that saw no episode leaves nothing
    unless ``allow_empty`` (then an empty marker directory with the sidecar only).
    """

    def __init__(
        self,
        root: str | Path,
        fps: int,
        features: dict[str, dict[str, Any]],
        sidecar: dict[str, Any] | None = None,
        robot_type: str = "franka",
        repo_id: str | None = None,
        overwrite: bool = False,
        keep_partial_on_error: bool = False,
    ) -> None:
        self.root = Path(root)
        self.fps = int(fps)
        self.features = features
        self.sidecar = dict(sidecar or {})
        self.robot_type = robot_type
        self.repo_id = repo_id or f"local/{self.root.name}"
        self.keep_partial_on_error = keep_partial_on_error
        prepare_output(self.root, overwrite)
        self.partial = partial_path(self.root)
        self._ds = None
        self._provenance: list[dict[str, Any]] = []
        self.num_episodes = 0
        self.num_frames = 0

    @property
    def use_videos(self) -> bool:
        return any(f["dtype"] == "video" for f in self.features.values())

    def _dataset(self):
        if self._ds is None:
            from lerobot.datasets.lerobot_dataset import LeRobotDataset

            quiet_libav()  # libav's per-file "second pass" notes

            self._ds = LeRobotDataset.create(
                repo_id=self.repo_id,
                fps=self.fps,
                features=self.features,
                root=self.partial,
                robot_type=self.robot_type,
                use_videos=self.use_videos,
                rgb_encoder=video_encoder() if self.use_videos else None,
                streaming_encoding=self.use_videos,
                video_backend=VIDEO_BACKEND,
            )
        return self._ds

    def write_episode(self, frames: Sequence[dict[str, Any]], task: str, provenance: dict[str, Any] | None = None):
        """Append one complete episode (all frames at once, so a failed attempt never reaches the disk)."""
        if not frames:
            raise ValueError("cannot write an episode with no frames")
        ds = self._dataset()
        record = {"episode_index": self.num_episodes, **(provenance or {})}
        extra = episode_provenance_values(len(frames), record, self.sidecar) if PROVENANCE_KEY in self.features \
            else [{}] * len(frames)
        for frame, columns in zip(frames, extra, strict=True):
            ds.add_frame({**frame, **columns, "task": task})
        ds.save_episode()
        self._provenance.append(record)
        self.num_episodes += 1
        self.num_frames += len(frames)

    def close(self) -> Path | None:
        """Finalize, write the sidecars and rename ``.partial`` -> ``root``. Returns ``root`` or None if empty."""
        if self._ds is None:
            return None
        self._ds.finalize()
        meta = self.partial / "meta"
        sidecar = {**self.sidecar, "num_episodes": self.num_episodes}
        (meta / SIDECAR).write_text(json.dumps(sidecar, indent=2, default=_json_default))
        _write_jsonl(meta / PROVENANCE, self._provenance)
        os.replace(self.partial, self.root)
        return self.root

    def abort(self) -> None:
        """Finalize what was written (so files are closed) and remove the partial directory."""
        if self._ds is not None:
            try:
                self._ds.finalize()
            except Exception:  # noqa: BLE001 - best effort on the error path (the partial is removed below)
                log.debug("finalize failed while aborting %s", self.partial, exc_info=True)
        if not self.keep_partial_on_error and self.partial.exists():
            shutil.rmtree(self.partial, ignore_errors=True)

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _json_default(obj):
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _write_jsonl(path: Path, rows: Iterable[dict[str, Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        for row in rows:
            f.write(json.dumps(row, default=_json_default) + "\n")
    os.replace(tmp, path)


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON via a temporary file and an atomic rename (never a half-written file)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default))
    os.replace(tmp, path)


# ----------------------------------------------------------------------------------------------------------------
# reading and validation
# ----------------------------------------------------------------------------------------------------------------
def check_dataset(root: str | Path) -> dict[str, Any]:
    """Validate that ``root`` is a complete, finalized LeRobotDataset; return its ``meta/info.json``.

    Raises :class:`DatasetError` with a one-line reason otherwise.
    """
    root = Path(root)
    if not root.exists():
        if partial_path(root).exists():
            raise DatasetError(f"{root} is unfinished: only {partial_path(root).name} exists (run did not complete)")
        raise DatasetError(f"no dataset at {root}")
    if root.name.endswith(PARTIAL_SUFFIX):
        raise DatasetError(f"{root} is an unfinished .partial dataset")
    return _check_files(root)


def _check_files(root: Path) -> dict[str, Any]:
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise DatasetError(f"{root} is not a LeRobotDataset (no meta/info.json)")
    try:
        info = json.loads(info_path.read_text())
    except json.JSONDecodeError as e:
        raise DatasetError(f"{root}: meta/info.json is corrupt ({e})") from e
    import pyarrow.parquet as pq

    files = sorted((root / "data").glob("*/*.parquet"))
    if not files:
        raise DatasetError(f"{root} has no data files")
    frames = 0
    for f in files:
        try:
            frames += pq.ParquetFile(f).metadata.num_rows
        except Exception as e:  # noqa: BLE001 - any pyarrow failure means the same thing to the user
            raise DatasetError(f"{root}: data file {f.relative_to(root)} is corrupt or unfinalized ({e})") from e
    if frames != info.get("total_frames"):
        claimed = info.get("total_frames")
        raise DatasetError(f"{root}: data files hold {frames} frames but meta/info.json says {claimed}")
    ep_files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    episodes = 0
    for f in ep_files:
        try:
            episodes += pq.ParquetFile(f).metadata.num_rows
        except Exception as e:  # noqa: BLE001
            raise DatasetError(f"{root}: episode metadata {f.relative_to(root)} is corrupt or unfinalized ({e})") from e
    if episodes != info.get("total_episodes"):
        raise DatasetError(f"{root}: {episodes} episode rows but meta/info.json says {info.get('total_episodes')}")
    return info


def read_sidecar(root: str | Path) -> dict[str, Any]:
    """The dataset's ``meta/softmimicgen.json`` (one-line :class:`DatasetError` if missing or not a JSON object);
    without the file, the copy carried by the ``datagen.dataset`` column (see :mod:`softmimicgen.provenance`)."""
    root = Path(root)
    if not root.exists():
        raise DatasetError(f"no dataset at {root}")
    path = root / "meta" / SIDECAR
    if not path.is_file() and (root / "meta" / "info.json").is_file():
        side = read_column_sidecar(root)  # a LeRobot tool (merge, split) dropped the cache: the frames carry it
        if side is not None:
            return side
    if not path.is_file():
        raise DatasetError(f"{root} has no meta/{SIDECAR}: not recorded by softmimicgen (record-source writes it)")
    try:
        value = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{path} is corrupt: not valid JSON ({e})") from e
    if not isinstance(value, dict):
        raise DatasetError(f"{path} is corrupt: expected a JSON object, got {type(value).__name__}")
    return value


def write_sidecar(root: str | Path, sidecar: dict[str, Any]) -> None:
    write_json_atomic(Path(root) / "meta" / SIDECAR, sidecar)


def read_frames(root: str | Path, columns: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """All frames of a dataset's parquet data as numpy arrays (no video decoding), sorted by global index."""
    import pyarrow.parquet as pq

    root = Path(root)
    tables = [pq.read_table(f, columns=list(columns) + ["index"] if columns else None)
              for f in sorted((root / "data").glob("*/*.parquet"))]
    import pyarrow as pa

    table = pa.concat_tables(tables).sort_by("index")
    out: dict[str, np.ndarray] = {}
    for name in table.column_names:
        col = table.column(name)
        if pa.types.is_list(col.type) or pa.types.is_fixed_size_list(col.type):
            out[name] = np.asarray(col.combine_chunks().flatten().to_numpy(zero_copy_only=False)).reshape(len(col), -1)
        elif name in _INDEX_COLUMNS:
            out[name] = col.to_numpy()
        else:  # a (1,)-shaped feature is stored as a scalar column: keep it (frames, 1) like wider ones
            out[name] = col.to_numpy().reshape(len(col), 1)
    return out


#: LeRobot's per-frame bookkeeping columns (1-D arrays in :func:`read_frames`); every other feature comes back 2-D
_INDEX_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


def read_provenance(path: str | Path) -> list[dict[str, Any]]:
    """Per-episode provenance of a generated dataset: a list of dicts, one per episode, in episode order.

    Each has at least ``episode_index``, ``seed``, ``attempt``, ``source_episodes`` and ``registration_costs``.
    Read from the ``datagen.provenance`` column (which survives LeRobot's merge, split, delete_episodes and Hub
    push/pull; ``episode_index`` as the frames now say) when the dataset has it, else from the
    ``meta/softmimicgen_provenance.jsonl`` sidecar (older datasets).
    """
    root = Path(path)
    check_dataset(root)
    rows = read_column_provenance(root)
    if rows is not None:
        return rows
    prov_path = root / "meta" / PROVENANCE
    if not prov_path.is_file():
        raise DatasetError(f"{root} has no meta/{PROVENANCE}")
    try:
        rows = [json.loads(line) for line in prov_path.read_text().splitlines() if line.strip()]
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{prov_path} is corrupt: not valid JSON lines ({e})") from e
    return sorted(rows, key=lambda r: r["episode_index"])


# ----------------------------------------------------------------------------------------------------------------
# merging
# ----------------------------------------------------------------------------------------------------------------
def merge_datasets(shards: Sequence[Path], output: Path, sidecar: dict[str, Any], repo_id: str | None = None,
                   before_rename=None) -> Path:
    """Merge complete shard datasets (in the given order) into ``output`` with LeRobot's ``aggregate_datasets``
    (data files of at most about ``MERGE_DATA_FILE_MB``; a larger merge gets several files, as LeRobot rotates them).

    Provenance sidecars are concatenated with episode indices offset in the same order, so they stay aligned with
    the merged episodes. Writes into ``<output>.partial`` and renames when complete; ``before_rename(partial)`` can
    add files (reports) first.
    """
    from lerobot.datasets.aggregate import aggregate_datasets

    output = Path(output)
    if not shards:
        raise DatasetError("nothing to merge: no shard holds a successful episode")
    partial = partial_path(output)
    if partial.exists():
        shutil.rmtree(partial)
    repo_id = repo_id or f"local/{output.name}"
    shard_ids = [f"local/{Path(s).name}" for s in shards]
    try:
        with quiet_lerobot():
            aggregate_datasets(shard_ids, repo_id, roots=[Path(s) for s in shards], aggr_root=partial,
                               data_files_size_in_mb=MERGE_DATA_FILE_MB)
        rows: list[dict[str, Any]] = []
        for shard in shards:
            for row in read_provenance(shard):
                rows.append({**row, "episode_index": len(rows)})
        (partial / "meta").mkdir(parents=True, exist_ok=True)
        _write_jsonl(partial / "meta" / PROVENANCE, rows)
        write_json_atomic(partial / "meta" / SIDECAR, {**sidecar, "num_episodes": len(rows)})
        _check_files(partial)  # the merged files are complete and consistent
        if before_rename is not None:
            before_rename(partial)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)  # a failed merge (e.g. a full disk) leaves nothing behind
        raise
    os.replace(partial, output)
    return output


def keep_first_episodes(shard: Path, keep: int, output: Path) -> Path:
    """A copy of ``shard`` with only its first ``keep`` episodes (used to cut a run at exactly ``num_demos``)."""
    from lerobot.datasets.dataset_tools import delete_episodes
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if output.exists():
        shutil.rmtree(output)
    with quiet_lerobot():
        ds = LeRobotDataset(f"local/{shard.name}", root=shard, video_backend=VIDEO_BACKEND)
        drop = list(range(keep, ds.meta.total_episodes))
        delete_episodes(ds, drop, output_dir=output, repo_id=f"local/{output.name}")
    rows = read_provenance(shard)[:keep]
    shutil.copy(shard / "meta" / SIDECAR, output / "meta" / SIDECAR)
    _write_jsonl(output / "meta" / PROVENANCE, rows)
    return output


def push_to_hub(root: str | Path, repo_id: str, private: bool | None = None, tags: list[str] | None = None,
                **kwargs: Any):
    """Publish a complete dataset to the Hugging Face Hub (needs a token and network): one commit with the files
    and a regenerated dataset card, then the codebase-version tag moved to it. See :func:`softmimicgen.hub.push_dataset`
    (``tags`` is kept for callers; the card's tags come from the dataset)."""
    from softmimicgen.hub import push_dataset

    return push_dataset(root, repo_id, private=bool(private), **kwargs)


def strip_datagen(root: str | Path, output: str | Path, overwrite: bool = False) -> Path:
    """A copy of a dataset without its ``datagen.*`` columns, for training (provenance sidecars are kept).

    LeRobot's reader copies the feature schema for every item it loads, so the extra columns make training data
    loading about 2x slower; policies never read them.
    """
    from lerobot.datasets.dataset_tools import remove_feature
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, output = Path(root), Path(output)
    check_no_overlap({"--dataset": root}, {"--output": output, "--output's .partial": partial_path(output)})
    check_dataset(root)
    prepare_output(output, overwrite)
    with quiet_lerobot():
        ds = LeRobotDataset(f"local/{root.name}", root=root, video_backend=VIDEO_BACKEND)
    drop = [k for k in ds.meta.features if k.startswith(DATAGEN_PREFIX)]
    if not drop:
        raise DatasetError(f"{root} has no datagen features to strip")
    partial = partial_path(output)
    try:
        with quiet_lerobot():
            remove_feature(ds, drop, output_dir=partial, repo_id=f"local/{output.name}")
        for name in (SIDECAR, PROVENANCE):
            if (root / "meta" / name).is_file():
                shutil.copy(root / "meta" / name, partial / "meta" / name)
        if (root / "stats.json").is_file():
            shutil.copy(root / "stats.json", partial / "stats.json")
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)  # nothing that looks complete (or half-written) stays
        raise
    os.replace(partial, output)
    return output
