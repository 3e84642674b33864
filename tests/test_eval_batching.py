"""Batched evaluation equals sequential evaluation for the same seeds (toy_reach, CPU).

* lerobot's ``eval_policy`` over a vector env of 3 (what ``lerobot-eval --eval.batch_size=3`` runs) gives every
  episode bit-identical actions and the same success as with 1 env: the BC-RNN-GMM draws its samples from
  per-episode generators and computes rows one at a time (``eval_noise="per_episode"``); with torch's global RNG
  and batched rows (``eval_noise="global"``) they differ.
* the built-in evaluation in worker processes (``EvalSpec.batch_size=2``) equals the in-process one.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from _toy_data import toy_bc_checkpoint

from softmimicgen.training import (
    EvalSpec,
    evaluate_checkpoint,
    vector_eval,
)

os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="module")
def toy_checkpoint(tmp_path_factory) -> Path:
    """A BC-RNN-GMM trained 60 steps on 8 toy demos (stochastic enough that sampling matters)."""
    return toy_bc_checkpoint(tmp_path_factory.mktemp("evb"), 8, steps=60, batch_size=16, gmm_low_noise_eval=False)


def _episodes(info: dict) -> list[tuple[int, bool, torch.Tensor]]:
    """(seed, success, actions of the episode) per episode of an eval_policy info with episode data."""
    data = info["episodes"]
    out = []
    for i, ep in enumerate(info["per_episode"]):
        mask = data["episode_index"] == i
        out.append((ep["seed"], ep["success"], data["action"][mask]))
    return out


@pytest.mark.parametrize("noise", ["per_episode", "global"])
def test_vector_eval_batch_of_3_equals_one_by_one(toy_checkpoint, noise):
    spec = EvalSpec(task="toy_reach", n_episodes=6, eval_seed=2000, cameras="none",
                    policy_overrides={"eval_noise": noise})
    one = _episodes(vector_eval(toy_checkpoint, spec, return_episode_data=True))
    spec.batch_size = 3
    three = _episodes(vector_eval(toy_checkpoint, spec, return_episode_data=True))
    assert [e[0] for e in one] == [e[0] for e in three] == list(range(2000, 2006))
    same = all(a[2].shape == b[2].shape and torch.equal(a[2], b[2]) for a, b in zip(one, three, strict=True))
    if noise == "per_episode":
        assert same
        assert [e[1] for e in one] == [e[1] for e in three]
    else:  # the shared global RNG: the draws of an episode depend on its batch neighbours
        assert not same


@pytest.mark.slow
def test_builtin_eval_in_workers_equals_in_process(toy_checkpoint):
    spec = EvalSpec(task="toy_reach", n_episodes=4, eval_seed=3000, cameras="none",
                    policy_overrides={"eval_noise": "global"})  # per-episode seeding makes even this one exact
    sequential = evaluate_checkpoint(toy_checkpoint, spec)
    spec.batch_size = 2
    parallel = evaluate_checkpoint(toy_checkpoint, spec)
    assert parallel == sequential
    assert sequential["seeds"] == [3000, 3001, 3002, 3003]
