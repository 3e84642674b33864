"""The built-in evaluation records, per episode, how many steps it ran and which success check failed.

toy_reach, CPU, a BC-RNN-GMM trained 30 steps (a few seconds). The task's ``failure_reason()`` is read at the
episode's last step (before the vector env's autoreset replaces the scene); a task without one reports
``UNKNOWN_FAILURE``; ``episode_length`` caps the rollout.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from _toy_data import toy_bc_checkpoint
from softmimicgen.sim.tasks.toy_reach import ToyReachTask

from softmimicgen.training import (
    UNKNOWN_FAILURE,
    EvalSpec,
    evaluate_checkpoint,
    reason_counts,
)

os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="module")
def toy_checkpoint(tmp_path_factory) -> Path:
    return toy_bc_checkpoint(tmp_path_factory.mktemp("reasons"), 4, steps=30, batch_size=8)


def test_reason_counts():
    assert reason_counts([None, "ends_apart", None, "still_grasped", "ends_apart"]) == {
        "ends_apart": 2, "success": 2, "still_grasped": 1}
    assert list(reason_counts(["b", "a", None, "a"])) == ["a", "b", "success"]
    assert reason_counts([]) == {}


def test_failure_reason_and_steps_per_episode(toy_checkpoint, monkeypatch):
    # 3 steps cannot reach the goal from the start pose (at most 3 cm per step): every episode truncates
    spec = EvalSpec(task="toy_reach", n_episodes=3, eval_seed=500, cameras="none", episode_length=3)
    res = evaluate_checkpoint(toy_checkpoint, spec)
    assert res["successes"] == [False] * 3
    assert res["steps"] == [3, 3, 3]
    assert res["failure_reasons"] == [UNKNOWN_FAILURE] * 3  # toy_reach has no failure_reason()
    assert res["reason_counts"] == {UNKNOWN_FAILURE: 3}

    # the reason is the task's, read at the last step: here the goal distance then (mm), which differs per seed
    def why(self):
        import numpy as np

        return f"far_{int(1000 * np.linalg.norm(self._eef - self._goal))}mm"

    monkeypatch.setattr(ToyReachTask, "failure_reason", why)
    res2 = evaluate_checkpoint(toy_checkpoint, spec)
    assert res2["successes"] == res["successes"]
    assert all(r.startswith("far_") for r in res2["failure_reasons"])
    assert len(set(res2["failure_reasons"])) == 3
    assert sum(res2["reason_counts"].values()) == 3


def test_markdown_reasons_lists_every_checkpoint():
    from softmimicgen.training import markdown_reasons

    res = {"episodes": [
        {"seed": 0, "step": 100, "success_rate": 0.5, "reason_counts": {"success": 1, "ends_apart": 1},
         "steps": [90, 240]},
        {"seed": 1, "step": 100, "success_rate": 1.0},  # evaluated before reasons were recorded
    ]}
    md = markdown_reasons({"rope": res})
    assert "| rope | 0 | 100 | 50% | success 1, ends_apart 1 | 165 |" in md
    assert "| rope | 1 | 100 | 100% | - | - |" in md
