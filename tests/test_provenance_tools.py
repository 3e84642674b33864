"""Provenance survives LeRobot's own tools: ``lerobot-edit-dataset`` merge and split, ``delete_episodes``; every
episode's provenance is read back from the frames, and a merged dataset still serves as a source."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _toy_data import toy_generated, toy_source

from softmimicgen.datasets import PROVENANCE, SIDECAR, read_frames, read_provenance, read_sidecar
from softmimicgen.provenance import DATASET_KEY, PROVENANCE_KEY, has_provenance_columns, restore_sidecars
from softmimicgen.training import subprocess_env


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("prov")
    src = toy_source(tmp / "src")
    a = toy_generated(src, tmp / "gen_a", num_demos=3, seed=0)
    b = toy_generated(src, tmp / "gen_b", num_demos=2, seed=7)
    return src, a, b


def _edit(*flags: str) -> None:
    cmd = [str(Path(sys.executable).parent / "lerobot-edit-dataset"), *flags]
    proc = subprocess.run(cmd, env=subprocess_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]


def _key(row: dict) -> tuple:
    return (row["seed"], row["attempt"], tuple(row["source_episodes"]), tuple(row["registration_costs"]),
            row["config_hash"], row["mode"], row["generator_version"])


def _seed_per_episode(root: Path) -> dict[int, int]:
    frames = read_frames(root, ["datagen.scene_seed", "episode_index"])
    return {int(e): int(np.ravel(s)[0]) for e, s in zip(frames["episode_index"], frames["datagen.scene_seed"],
                                                         strict=True)}


def test_generated_frames_carry_provenance_and_the_sidecar_agrees(generated):
    _, a, _ = generated
    assert has_provenance_columns(a)
    frames = read_frames(a, [PROVENANCE_KEY, DATASET_KEY, "episode_index", "frame_index"])
    first = frames["frame_index"] == 0
    assert all(frames[PROVENANCE_KEY][first, 0]) and not any(frames[PROVENANCE_KEY][~first, 0])
    assert all(frames[DATASET_KEY][first, 0]) and not any(frames[DATASET_KEY][~first, 0])
    import json

    cached = [json.loads(line) for line in (a / "meta" / PROVENANCE).read_text().splitlines()]
    assert read_provenance(a) == cached  # the sidecar is a cache of the columns


def test_lerobot_merge_and_split_keep_every_episodes_provenance(generated, tmp_path):
    src, a, b = generated
    want = [_key(r) for r in read_provenance(a) + read_provenance(b)]
    merged = tmp_path / "merged"
    _edit("--operation.type=merge", '--operation.repo_ids=["local/a","local/b"]',
          f'--operation.roots=["{a}","{b}"]', "--new_repo_id=local/merged", f"--new_root={merged}")
    assert not (merged / "meta" / PROVENANCE).exists() and not (merged / "meta" / SIDECAR).exists()  # lerobot's own
    prov = read_provenance(merged)
    assert [r["episode_index"] for r in prov] == list(range(5))
    assert [_key(r) for r in prov] == want
    assert _seed_per_episode(merged) == {r["episode_index"]: r["seed"] for r in prov}
    assert read_sidecar(merged)["task"] == "toy_reach" and read_sidecar(merged)["num_episodes"] == 5

    split = tmp_path / "split"
    _edit("--operation.type=split", '--operation.splits={"train":[0,2,4],"val":[1,3]}', "--repo_id=local/merged",
          f"--root={merged}", f"--new_root={split}")
    train, val = read_provenance(split / "train"), read_provenance(split / "val")
    assert [_key(r) for r in train] == [want[i] for i in (0, 2, 4)]
    assert [_key(r) for r in val] == [want[i] for i in (1, 3)]
    assert [r["episode_index"] for r in val] == [0, 1]
    assert _seed_per_episode(split / "val") == {r["episode_index"]: r["seed"] for r in val}

    assert restore_sidecars(merged)  # the cache rebuilt from the columns
    assert (merged / "meta" / SIDECAR).is_file() and read_provenance(merged) == prov

    # the merged dataset (no softmimicgen sidecar of its own) serves as a source again
    from softmimicgen.sim.registry import make_task

    from softmimicgen.source import load_source

    (merged / "meta" / SIDECAR).unlink()
    env = make_task("toy_reach")
    lib = load_source(merged, "toy_reach", env.task_spec)
    assert len(lib.episodes) == 5


def test_delete_episodes_keeps_the_rest(generated, tmp_path):
    from lerobot.datasets.dataset_tools import delete_episodes
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    _, a, _ = generated
    want = [_key(r) for r in read_provenance(a)]
    copy = tmp_path / "a"
    shutil.copytree(a, copy)
    out = tmp_path / "a_del"
    delete_episodes(LeRobotDataset("local/a", root=copy, video_backend="pyav"), [1], output_dir=out,
                    repo_id="local/a_del")
    assert [_key(r) for r in read_provenance(out)] == [want[0], want[2]]
