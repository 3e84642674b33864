"""Gallery videos: decoded from camera videos (the right episode in the right tile), or replayed from the scene
seed and the recorded actions (which reproduces the episode), and the ``softmimicgen gallery`` command."""

from __future__ import annotations

import av
import numpy as np
import pytest
from _toy_data import toy_generated, toy_source

from softmimicgen import cli
from softmimicgen.datasets import DatasetWriter, read_frames
from softmimicgen.gallery import GALLERY_NAME, pick_episodes, write_generation_gallery
from softmimicgen.provenance import provenance_features


def _decode(path) -> list[np.ndarray]:
    with av.open(str(path)) as c:
        return [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gal")
    src = toy_source(tmp / "src")
    return src, toy_generated(src, tmp / "gen", num_demos=3)


def test_replayed_actions_reproduce_the_recorded_episode(toy):
    from softmimicgen.sim.registry import make_task

    _, gen = toy
    cols = read_frames(gen, ["action", "datagen.scene_seed", "datagen.eef_pose.arm", "episode_index"])
    rows = np.flatnonzero(cols["episode_index"] == 1)
    env = make_task("toy_reach", cameras=())
    env.reset(int(cols["datagen.scene_seed"][rows[0], 0]), "target")
    for i, row in enumerate(rows):
        np.testing.assert_allclose(env.eef_pose("arm").reshape(16), cols["datagen.eef_pose.arm"][row], atol=1e-5,
                                   err_msg=f"frame {i}")
        env.step(cols["action"][row])


def test_gallery_cli_replays_a_dataset_without_videos(toy, tmp_path):
    _, gen = toy
    out = tmp_path / "g.mp4"
    assert cli.main(["gallery", f"--dataset={gen}", "--episodes=0,2", f"--output={out}"]) == 0
    frames = _decode(out)
    longest = max(np.sum(read_frames(gen, ["episode_index"])["episode_index"] == e) for e in (0, 2))
    assert len(frames) == longest
    tile = 168
    assert frames[0].shape == (tile, tile + 2 * tile, 3)  # the source square (as tall as the grid) + 2 tiles
    assert cli.main(["gallery", f"--dataset={gen}", "--episodes=0,99", f"--output={out}"]) == 2
    assert cli.main(["gallery", f"--dataset={gen}", "--episodes=a", f"--output={out}"]) == 2
    assert cli.main(["gallery", f"--dataset={gen}", f"--output={gen / 'inside.mp4'}"]) == 2


def test_gallery_from_camera_videos_puts_each_episode_in_its_tile(tmp_path):
    features = {"observation.images.scene": {"dtype": "video", "shape": (32, 32, 3),
                                             "names": ["height", "width", "channels"]},
                "action": {"dtype": "float32", "shape": (2,), "names": None},
                "datagen.scene_seed": {"dtype": "int64", "shape": (1,), "names": None}, **provenance_features()}
    colours = {0: (230, 30, 30), 1: (30, 230, 30), 2: (30, 30, 230)}
    root = tmp_path / "cams.partial"  # as generate calls it: on the merged dataset before its rename
    with DatasetWriter(root, 10, features, sidecar={"task": "toy_reach", "kind": "generated"}) as w:
        for ep, colour in colours.items():
            frames = [{"observation.images.scene": np.full((32, 32, 3), colour, np.uint8),
                       "action": np.zeros(2, np.float32), "datagen.scene_seed": np.array([100 + ep])}
                      for _ in range(6 + 2 * ep)]
            w.write_episode(frames, "t", {"seed": 100 + ep, "registration_costs": [0.1 * ep], "source_episodes": [0]})
    assert write_generation_gallery(root, tmp_path / "missing_source") == root / GALLERY_NAME
    frames = _decode(root / GALLERY_NAME)
    assert len(frames) == 10  # the longest episode; the others hold their last frame
    tile = 168
    for i, colour in colours.items():  # no source tile: three tiles in one row, label band at the top
        centre = frames[-1][tile // 2 + 20, i * tile + tile // 2].astype(int)
        assert np.abs(centre - np.array(colour)).max() < 40, (i, centre)


def test_no_gallery_without_videos_after_generation(toy):
    _, gen = toy
    assert write_generation_gallery(gen, "unused") is None and not (gen / GALLERY_NAME).exists()


def test_pick_episodes():
    assert pick_episodes(3, 6) == [0, 1, 2]
    assert pick_episodes(100, 3) == [0, 50, 99]
