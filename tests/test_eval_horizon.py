"""One evaluation with a long rollout limit gives the success at every shorter limit (recipes/eval_horizon.py).

toy_reach, CPU, a BC-RNN-GMM trained on 10 scripted demos (~20 s). The built-in evaluation re-seeds every RNG per
episode and the env terminates on success, so an episode succeeds within ``L`` steps of a run capped at ``L2 > L``
exactly when the run capped at ``L`` succeeds - checked here at the success steps themselves (``L`` = the step an
episode succeeded at, and one less).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
from _toy_data import toy_bc_checkpoint

from softmimicgen.training import EvalSpec, evaluate_checkpoint

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recipes"))
import eval_horizon  # noqa: E402

SEED, N = 500, 8


@pytest.fixture(scope="module")
def toy_checkpoint(tmp_path_factory) -> Path:
    return toy_bc_checkpoint(tmp_path_factory.mktemp("horizon"), 10, steps=400, batch_size=16)


def _spec(limit: int) -> EvalSpec:
    return EvalSpec(task="toy_reach", n_episodes=N, eval_seed=SEED, cameras="none", episode_length=limit)


def test_long_run_contains_every_shorter_limit(toy_checkpoint):
    long = evaluate_checkpoint(toy_checkpoint, _spec(30))  # toy_reach's own limit
    won = sorted({n for s, n in zip(long["successes"], long["steps"], strict=True) if s})
    assert won, "the toy policy succeeded in no episode: the check below would test nothing"
    for limit in {won[0] - 1, won[0], won[-1]}:
        short = evaluate_checkpoint(toy_checkpoint, _spec(limit))
        assert eval_horizon.success_within(long, limit) == short["successes"]
        assert all(n <= limit for n in short["steps"])


def test_recipe_tables_cache_and_errors(toy_checkpoint, tmp_path, capsys):
    out = tmp_path / "h"
    argv = ["--task", "toy_reach", "--episode-length", "40", "--n-episodes", "4", "--eval-seed", str(SEED),
            "--out", str(out), "--task-kwargs", "{}", "--run", f"toy:0={toy_checkpoint}"]
    summary = eval_horizon.main(argv)
    run = summary["runs"][0]
    assert summary["limits"] == [30, 40]
    assert run["at"]["30"]["wins"] == sum(eval_horizon.success_within(run, 30))
    assert run["at"]["30"]["wins"] <= run["at"]["40"]["wins"]
    assert 0.0 <= run["at"]["40"]["ci95"][0] <= run["at"]["40"]["success"] <= run["at"]["40"]["ci95"][1] <= 1.0
    md = (out / "horizon.md").read_text()
    assert "| toy | 0 | 4 |" in md and "within 30" in md and "within 40" in md
    assert (out / "horizon.png").stat().st_size > 0
    cache = out / "toy_s0.json"
    stamp = json.loads(cache.read_text())["result"]["cpu_s"]
    again = eval_horizon.main(argv)  # cached: no new rollouts, the same numbers
    assert json.loads(cache.read_text())["result"]["cpu_s"] == stamp
    assert again["runs"][0]["successes"] == run["successes"]

    with pytest.raises(SystemExit, match="GROUP:SEED=CHECKPOINT"):
        eval_horizon.parse_run("no-seed-here")
    with pytest.raises(SystemExit, match="not a pretrained_model folder"):
        eval_horizon.parse_run(f"toy:0={tmp_path}")
    with pytest.raises(SystemExit):
        eval_horizon.main([*argv[:2], "--episode-length", "10", *argv[4:]])  # below the task's 30 steps
    assert "below toy_reach's own limit" in capsys.readouterr().err
