"""Provenance stored where LeRobot's own tools carry it: in the frames.

LeRobot's merge (``aggregate_datasets``, ``lerobot-edit-dataset --operation.type=merge``), split, delete_episodes and
Hub push/pull copy every data column (re-indexing episodes) but only their own metadata files, and split/delete
rebuild ``meta/episodes`` from a fixed set of columns. So every SoftMimicGen dataset carries two string features,
filled on the **first frame of each episode** (empty on the others, so they cost a few bytes per frame):

* ``datagen.provenance``: JSON object, the episode's provenance (scene ``seed``, ``attempt``, ``source_episodes``
  and ``registration_costs`` per subtask, ``mode``, ``generator_version``, ``config_hash``, ...), without its
  ``episode_index`` (which the tools renumber: it is read from the frame's own ``episode_index``).
* ``datagen.dataset``: JSON object, the ``meta/softmimicgen.json`` the episode was written with (task, arms,
  objects, signals, scene and D' parameters, generation config), so a merged or split dataset can still serve as a
  source.

``meta/softmimicgen_provenance.jsonl`` and ``meta/softmimicgen.json`` remain as a cache (fast to read, what older
datasets have); :func:`restore_sidecars` rebuilds them from the columns after a LeRobot tool dropped them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

PROVENANCE_KEY = "datagen.provenance"
DATASET_KEY = "datagen.dataset"
#: sidecar keys that describe one particular file set, not the episodes (left out of ``datagen.dataset``)
_PER_FILE_KEYS = ("num_episodes",)


def provenance_features() -> dict[str, dict[str, Any]]:
    """LeRobot feature specs of the two provenance columns (dtype ``string``: no statistics, not normalised)."""
    return {key: {"dtype": "string", "shape": (1,), "names": None} for key in (PROVENANCE_KEY, DATASET_KEY)}


def _dumps(value: Any) -> str:
    from softmimicgen.datasets import _json_default

    return json.dumps(value, default=_json_default, sort_keys=True, separators=(",", ":"))


def episode_provenance_values(num_frames: int, row: dict[str, Any], sidecar: dict[str, Any]) -> list[dict[str, str]]:
    """Per frame, the values of the two provenance columns for an episode of ``num_frames`` frames."""
    prov = _dumps({k: v for k, v in row.items() if k != "episode_index"})
    meta = _dumps({k: v for k, v in sidecar.items() if k not in _PER_FILE_KEYS})
    first = {PROVENANCE_KEY: prov, DATASET_KEY: meta}
    empty = {PROVENANCE_KEY: "", DATASET_KEY: ""}
    return [first] + [empty] * (num_frames - 1)


def _data_files(root: Path) -> list[Path]:
    return sorted((Path(root) / "data").glob("*/*.parquet"))


def has_provenance_columns(root: str | Path) -> bool:
    """Whether the dataset's frames carry ``datagen.provenance`` (datasets written since this module exists)."""
    import pyarrow.parquet as pq

    files = _data_files(Path(root))
    return bool(files) and PROVENANCE_KEY in pq.read_schema(files[0]).names


def _first_frames(root: Path, key: str) -> list[tuple[int, str]]:
    """(episode_index, value) of every non-empty ``key`` cell, in data order."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    tables = [pq.read_table(f, columns=[key, "episode_index"]) for f in _data_files(root)]
    table = pa.concat_tables(tables)
    table = table.filter(pc.not_equal(table.column(key), ""))
    return list(zip(table.column("episode_index").to_pylist(), table.column(key).to_pylist(), strict=True))


def read_column_provenance(root: str | Path) -> list[dict[str, Any]] | None:
    """Per-episode provenance read from the ``datagen.provenance`` column, in episode order (``episode_index`` from
    the frames); ``None`` when the dataset has no such column."""
    root = Path(root)
    if not has_provenance_columns(root):
        return None
    rows: dict[int, dict[str, Any]] = {}
    for ep, text in _first_frames(root, PROVENANCE_KEY):
        try:
            value = json.loads(text)
        except ValueError as e:
            from softmimicgen.datasets import DatasetError

            raise DatasetError(f"{root}: episode {ep} has a corrupt {PROVENANCE_KEY} value ({e})") from e
        rows[int(ep)] = {"episode_index": int(ep), **value}
    return [rows[e] for e in sorted(rows)]


def read_column_sidecar(root: str | Path) -> dict[str, Any] | None:
    """The dataset description (``meta/softmimicgen.json`` content) from the ``datagen.dataset`` column of the first
    episode, with ``num_episodes`` from LeRobot's metadata; ``None`` without the column."""
    root = Path(root)
    if not has_provenance_columns(root):
        return None
    import pyarrow.parquet as pq

    for f in _data_files(root):
        col = pq.read_table(f, columns=[DATASET_KEY]).column(DATASET_KEY)
        for text in col.to_pylist():
            if text:
                value = json.loads(text)
                info = json.loads((root / "meta" / "info.json").read_text())
                return {**value, "num_episodes": int(info.get("total_episodes", 0))}
    return None


def restore_sidecars(root: str | Path) -> bool:
    """Rebuild ``meta/softmimicgen.json`` and ``meta/softmimicgen_provenance.jsonl`` from the columns (e.g. after
    ``lerobot-edit-dataset`` merged or split generated datasets). Returns False when there is nothing to rebuild
    from (no provenance columns)."""
    from softmimicgen.datasets import PROVENANCE, SIDECAR, _write_jsonl, write_json_atomic

    root = Path(root)
    rows = read_column_provenance(root)
    side = read_column_sidecar(root)
    if rows is None or side is None:
        return False
    write_json_atomic(root / "meta" / SIDECAR, side)
    _write_jsonl(root / "meta" / PROVENANCE, rows)
    return True
