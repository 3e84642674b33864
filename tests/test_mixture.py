"""Mixture datasets for co-training: feature mapping, weighted / per-episode sampling, combined statistics, and
reconciliation errors that name the feature."""

from __future__ import annotations

import json

import numpy as np
import pytest

from softmimicgen.datasets import DatasetWriter, read_frames
from softmimicgen.mixture import (
    FeatureMapping,
    MixtureDataset,
    MixtureError,
    MixtureSource,
    combined_stats,
    frame_weights,
)
from softmimicgen.training import record_scripted_dataset

ORDER = [3, 2, 1, 0]  # the "real" robot reports its state reversed


def _real_like(sim, root, fps=10, action_names=None, action_space=None, state_key="observation.robot_state",
               reorder=True):
    """A dataset with the sim dataset's frames under another key and order (what a real robot might record)."""
    cols = read_frames(sim, ["observation.state", "observation.environment_state", "action", "episode_index"])
    inverse = np.argsort(ORDER)
    feats = {state_key: {"dtype": "float32", "shape": (4,), "names": None},
             "observation.environment_state": {"dtype": "float32", "shape": (3,), "names": None},
             "action": {"dtype": "float32", "shape": (10,),
                        "names": action_names or ["x", "y", "z", "r0", "r1", "r2", "r3", "r4", "r5", "gripper"]}}
    side = {"task": "toy_reach", "config": {"action_space": action_space}} if action_space else {"task": "toy_reach"}
    with DatasetWriter(root, fps, feats, sidecar=side) as w:
        for ep in np.unique(cols["episode_index"]):
            rows = np.flatnonzero(cols["episode_index"] == ep)
            state = cols["observation.state"][rows][:, inverse] if reorder else cols["observation.state"][rows]
            w.write_episode([{state_key: state[i].astype(np.float32),
                              "observation.environment_state": cols["observation.environment_state"][r],
                              "action": cols["action"][r]} for i, r in enumerate(rows)], "toy_reach")
    return root


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mix")
    sim = record_scripted_dataset("toy_reach", tmp / "sim", 3, repo_id="local/sim", distribution="target")
    real_src = record_scripted_dataset("toy_reach", tmp / "real_src", 2, repo_id="local/rs", seed=40)
    return tmp, sim, _real_like(real_src, tmp / "real")


def _sources(sim, real, w_sim=0.1, w_real=0.9, **real_map):
    mapping = FeatureMapping(rename={"observation.robot_state": "observation.state"},
                             select={"observation.state": ORDER}, **real_map)
    return [MixtureSource("local/sim", str(sim), w_sim, name="sim"),
            MixtureSource("local/real", str(real), w_real, mapping, name="real")]


KEYS = ["observation.state", "observation.environment_state", "action"]


def test_mapping_restores_the_real_frames_into_the_sim_layout(data):
    tmp, sim, real = data
    mix = MixtureDataset(_sources(sim, real), keys=KEYS)
    raw = read_frames(tmp / "real_src", ["observation.state"])["observation.state"]
    n_sim = len(mix.datasets[0])
    item = mix[n_sim + 3]
    assert item["mixture_source"] == 1 and set(KEYS) <= set(item)
    np.testing.assert_allclose(item["observation.state"].numpy(), raw[3], atol=1e-6)
    assert mix.features["observation.state"]["shape"] == (4,)


def test_weighted_and_per_episode_sampling(data):
    _, sim, real = data
    mix = MixtureDataset(_sources(sim, real), keys=KEYS)
    n_sim = len(mix.datasets[0])
    assert mix.weights[:n_sim].sum() == pytest.approx(0.1) and mix.weights.sum() == pytest.approx(1.0)
    drawn = np.asarray(list(mix.sampler(4000, seed=0)))
    assert abs(np.mean(drawn >= n_sim) - 0.9) < 0.03
    w = frame_weights([[10, 30], [5]], [1, 1], balance="episode")
    assert w[:10].sum() == pytest.approx(0.25) and w[10:40].sum() == pytest.approx(0.25)
    assert w[40:].sum() == pytest.approx(0.5)
    with pytest.raises(MixtureError, match="weights"):
        frame_weights([[3]], [-1])


def test_combined_stats_are_the_stats_of_the_mixture_as_sampled(data):
    tmp, sim, real = data
    mix = MixtureDataset(_sources(sim, real, w_sim=0.3, w_real=0.7), keys=KEYS)
    a = read_frames(sim, ["observation.state"])["observation.state"]
    b = read_frames(tmp / "real_src", ["observation.state"])["observation.state"]
    frames = np.concatenate([a, b]).astype(np.float64)
    mean = np.average(frames, axis=0, weights=mix.weights)
    std = np.sqrt(np.average((frames - mean) ** 2, axis=0, weights=mix.weights))
    np.testing.assert_allclose(mix.stats["observation.state"]["mean"], mean, atol=1e-5)
    np.testing.assert_allclose(mix.stats["observation.state"]["std"], std, atol=1e-5)
    np.testing.assert_allclose(mix.stats["observation.state"]["min"], frames.min(0), atol=1e-6)
    lo = {"k": {"mean": [1.0], "std": [0.0], "min": [1.0], "max": [1.0], "count": [4]}}
    hi = {"k": {"mean": [3.0], "std": [0.0], "min": [3.0], "max": [3.0], "count": [4]}}
    one = combined_stats([lo, hi], [1, 1], ["k"])
    assert one["k"]["mean"][0] == 2.0 and one["k"]["std"][0] == pytest.approx(1.0) and one["k"]["count"][0] == 8
    only_hi = combined_stats([lo, hi], [0, 1], ["k"])  # a dataset never sampled does not widen min/max
    assert only_hi["k"]["min"][0] == 3.0 and only_hi["k"]["mean"][0] == 3.0


def test_reconciliation_errors_name_the_feature(data):
    tmp, sim, real = data
    with pytest.raises(MixtureError, match="'observation.state' is missing from \\['real'\\]"):
        MixtureDataset([MixtureSource("local/sim", str(sim)), MixtureSource("local/real", str(real), name="real")],
                       keys=KEYS)
    src = _sources(sim, real)
    src[1].mapping.select = {"observation.state": [0, 1]}
    with pytest.raises(MixtureError, match="'observation.state' differs in shape"):
        MixtureDataset(src, keys=KEYS)
    fast = _real_like(tmp / "real_src", tmp / "real_fps20", fps=20)
    with pytest.raises(MixtureError, match="fps differs"):
        MixtureDataset(_sources(sim, fast), keys=KEYS)
    joints = _real_like(tmp / "real_src", tmp / "real_names", action_names=[f"joint{i}" for i in range(10)])
    with pytest.raises(MixtureError, match="'action' differs in meaning"):
        MixtureDataset(_sources(sim, joints), keys=KEYS)
    js = _real_like(tmp / "real_src", tmp / "real_joint", action_space="joint")
    (sim_side := sim / "meta" / "softmimicgen.json").write_text(json.dumps({"config": {"action_space": "eef"}}))
    try:
        with pytest.raises(MixtureError, match="action spaces"):
            MixtureDataset(_sources(sim, js), keys=KEYS)
    finally:
        sim_side.unlink()


def test_in_memory_mixture_gathers_what_the_dataset_returns(data):
    import torch

    from softmimicgen.mixture import InMemoryMixture

    _, sim, real = data
    delta = {"observation.state": [-0.1, 0.0], "action": [0.0, 0.1, 0.2]}  # fps 10: frames -1..0 and 0..2
    mix = MixtureDataset(_sources(sim, real), keys=KEYS, delta_timestamps=delta)
    mem = InMemoryMixture(mix, KEYS)
    n_sim = len(mix.datasets[0])
    for index in (0, 5, n_sim - 1, n_sim, n_sim + 7, len(mix) - 1):  # episode edges pad; real rows are remapped
        d, i = mix.locate(index)
        got, want = mem.frames[d].batch(torch.tensor([i])), mix[index]
        for key in (*KEYS, "observation.state_is_pad", "action_is_pad"):
            np.testing.assert_allclose(got[key][0].numpy(), np.asarray(want[key]), atol=1e-6, err_msg=key)
    batch = mem.sample(4000, torch.Generator().manual_seed(0))
    assert batch["observation.state"].shape == (4000, 2, 4) and batch["action"].shape == (4000, 3, 10)
    assert abs(float((batch["mixture_source"] == 1).float().mean()) - 0.9) < 0.03
