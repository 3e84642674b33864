"""The co-training recipe end to end (tiny): all three conditions, every checkpoint evaluated, both data paths."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

from _toy_data import toy_generated, toy_source

RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "cotrain.py"


def _recipe():
    spec = importlib.util.spec_from_file_location("cotrain", RECIPE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cotrain_recipe_runs_all_three_conditions(tmp_path):
    src = toy_source(tmp_path / "src")
    sim = toy_generated(src, tmp_path / "sim", num_demos=2)
    out = tmp_path / "out"
    assert _recipe().main(["--task", "toy_reach", "--sim", str(sim), "--record_real", "2", "--real_root",
                           str(tmp_path / "real"), "--steps", "4", "--eval_at", "2", "4", "--seeds", "0",
                           "--eval_episodes", "2", "--sim_weight", "0.1", "--overrides", '{"rnn_hidden_dim": 8}',
                           "--output", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())["results"]
    assert list(res) == ["real-only", "sim-only (zero-shot)", "co-trained (0.1 sim)"]
    for r in res.values():
        (seed,) = r["seeds"]
        assert set(seed["episodes"]) == {"2", "4"} and all(len(v) == 2 for v in seed["episodes"].values())
        assert r["summary"]["max"] == max(seed["checkpoints"].values())
        assert r["summary"]["pooled_last"][1] == 2
    assert json.loads((out / "results.json").read_text())["shift"]["latency_steps"] == 1
    assert (out / "results.md").read_text().count("@4") == 3
    assert (tmp_path / "real" / "meta" / "softmimicgen.json").exists()


def test_both_data_paths_train_on_the_weighted_mixture(tmp_path):
    from softmimicgen.mixture import MixtureSource

    src = toy_source(tmp_path / "src")
    sim = toy_generated(src, tmp_path / "sim", num_demos=2)
    sources = [MixtureSource("local/sim", str(sim), 1.0, name="sim")]
    for loader in ("memory", "dataloader"):
        _, _, _, losses, rate = _recipe().train_policy(sources, 30, 0, 8, None, loader, rnn_hidden_dim=8)
        assert len(losses) == 30 and rate > 0
        assert sum(losses[-5:]) < sum(losses[:5])  # it learns
