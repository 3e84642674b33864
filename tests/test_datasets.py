"""The dataset writer never leaves a half-written dataset that looks complete; merges keep provenance aligned."""

import json

import numpy as np
import pytest

from softmimicgen.datasets import (
    DatasetError,
    DatasetWriter,
    check_dataset,
    keep_first_episodes,
    merge_datasets,
    partial_path,
    read_frames,
    read_provenance,
)

FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (3,), "names": None},
    "action": {"dtype": "float32", "shape": (2,), "names": None},
    "datagen.scene_seed": {"dtype": "int64", "shape": (1,), "names": None},
}


def _episode(seed: int, length: int = 12) -> list[dict]:
    return [{"observation.state": np.full(3, seed + t / 100, np.float32), "action": np.zeros(2, np.float32),
             "datagen.scene_seed": np.array([seed])} for t in range(length)]


def _write(root, seeds, **kw):
    with DatasetWriter(root, 20, FEATURES, sidecar={"task": "unit"}, **kw) as w:
        for s in seeds:
            w.write_episode(_episode(s), "unit task", {"seed": s})
    return root


def test_writer_renames_when_complete_and_refuses_overwrite(tmp_path):
    root = _write(tmp_path / "ds", [3, 4])
    assert root.exists() and not partial_path(root).exists()
    info = check_dataset(root)
    assert info["total_episodes"] == 2 and info["total_frames"] == 24
    assert [r["seed"] for r in read_provenance(root)] == [3, 4]
    assert json.loads((root / "meta" / "softmimicgen.json").read_text())["num_episodes"] == 2
    with pytest.raises(DatasetError, match="already exists"):
        _write(root, [5])
    _write(root, [5], overwrite=True)
    assert [r["seed"] for r in read_provenance(root)] == [5]


def test_exception_leaves_nothing_that_looks_complete(tmp_path):
    root = tmp_path / "ds"
    with pytest.raises(RuntimeError, match="boom"):
        with DatasetWriter(root, 20, FEATURES) as w:
            w.write_episode(_episode(1), "t")
            raise RuntimeError("boom")
    assert not root.exists() and not partial_path(root).exists()
    with pytest.raises(DatasetError, match="no dataset"):
        check_dataset(root)


def test_check_dataset_detects_unfinished_and_corrupt(tmp_path):
    root = _write(tmp_path / "ds", [1])
    partial = partial_path(tmp_path / "other")
    partial.mkdir()
    with pytest.raises(DatasetError, match="unfinished"):
        check_dataset(tmp_path / "other")
    data = sorted((root / "data").glob("*/*.parquet"))[0]
    data.write_bytes(data.read_bytes()[:-20])  # cut the footer, as a kill -9 mid-write does
    with pytest.raises(DatasetError, match="corrupt or unfinalized"):
        check_dataset(root)


def test_merge_keeps_order_and_provenance_and_cut(tmp_path):
    a = _write(tmp_path / "a", [10, 11])
    b = _write(tmp_path / "b", [20, 21, 22])
    cut = keep_first_episodes(b, 2, tmp_path / "b_cut")
    assert [r["seed"] for r in read_provenance(cut)] == [20, 21]
    merged = merge_datasets([a, cut], tmp_path / "merged", {"task": "unit"})
    prov = read_provenance(merged)
    assert [r["seed"] for r in prov] == [10, 11, 20, 21]
    assert [r["episode_index"] for r in prov] == [0, 1, 2, 3]
    frames = read_frames(merged, ["datagen.scene_seed", "episode_index"])
    pairs = zip(frames["episode_index"], frames["datagen.scene_seed"], strict=True)
    per_episode = {int(e): int(np.ravel(s)[0]) for e, s in pairs}
    assert per_episode == {0: 10, 1: 11, 2: 20, 3: 21}  # the sidecar agrees with the frames after the merge


def test_merge_rotates_data_files_and_keeps_every_frame(tmp_path, monkeypatch):
    """With a tiny data-file cap the merge writes several data files (bounded rewrites); LeRobot reads them back as
    one dataset with every frame in order."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    import softmimicgen.datasets as datasets_mod

    shards = [_write(tmp_path / f"s{i}", [10 * i, 10 * i + 1]) for i in range(4)]
    whole = merge_datasets(shards, tmp_path / "whole", {"task": "unit"})
    monkeypatch.setattr(datasets_mod, "MERGE_DATA_FILE_MB", 1e-4)
    rotated = merge_datasets(shards, tmp_path / "rotated", {"task": "unit"})
    assert len(list((whole / "data").glob("*/*.parquet"))) == 1
    assert len(list((rotated / "data").glob("*/*.parquet"))) > 1
    assert check_dataset(rotated)["total_frames"] == 8 * 12
    for key in ("observation.state", "datagen.scene_seed", "episode_index", "frame_index"):
        np.testing.assert_array_equal(read_frames(rotated, [key])[key], read_frames(whole, [key])[key])
    ds = LeRobotDataset("local/rotated", root=rotated)
    assert ds.num_episodes == 8 and len(ds) == 96
    assert [int(ds[i]["datagen.scene_seed"].reshape(-1)[0]) for i in (0, 12, 95)] == [0, 1, 31]
    assert [r["seed"] for r in read_provenance(rotated)] == [0, 1, 10, 11, 20, 21, 30, 31]


def test_strip_datagen_keeps_policy_columns_and_provenance(tmp_path):
    from softmimicgen.datasets import strip_datagen

    src = _write(tmp_path / "src", [7, 8])
    out = strip_datagen(src, tmp_path / "slim")
    info = check_dataset(out)
    assert "datagen.scene_seed" not in info["features"]
    assert {"observation.state", "action"} <= set(info["features"])
    assert info["total_episodes"] == 2 and info["total_frames"] == 24
    assert [r["seed"] for r in read_provenance(out)] == [7, 8]
    np.testing.assert_array_equal(read_frames(out, ["action"])["action"], read_frames(src, ["action"])["action"])
    with pytest.raises(DatasetError, match="no datagen features"):
        strip_datagen(out, tmp_path / "again")
