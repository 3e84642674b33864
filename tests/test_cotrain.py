"""The stand-in "real" domain (observation noise, control latency) and the co-training recipe end to end (tiny)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
from _toy_data import toy_generated, toy_source
from softmimicgen.sim.envs.domain_shift import make_shifted_env

RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "cotrain.py"


def _recipe():
    spec = importlib.util.spec_from_file_location("cotrain", RECIPE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_latency_delays_actions_and_noise_perturbs_observations():
    env = make_shifted_env("toy_reach", state_noise=0.01, env_noise=0.0, latency_steps=2)
    executed = []
    inner_step = env.env.step
    env.env.step = lambda a: (executed.append(np.array(a)), inner_step(a))[1]
    obs, _ = env.reset(seed=3)
    clean = env.unwrapped.task_env.observation()["observation.state"]
    assert 0 < np.abs(obs["agent_pos"] - clean).max() < 0.1
    actions = [np.full(env.action_space.shape, v, np.float32) for v in (0.1, 0.2, 0.3)]
    for a in actions:
        env.step(a)
    np.testing.assert_array_equal(executed[2], actions[0])  # two steps late
    assert not np.array_equal(executed[0], actions[0])  # the first steps hold the start pose
    obs2, _ = make_shifted_env("toy_reach", state_noise=0.01).reset(seed=3)
    np.testing.assert_array_equal(obs2["agent_pos"], obs["agent_pos"])  # noise drawn from the episode seed


def test_cotrain_recipe_runs_all_three_conditions(tmp_path):
    src = toy_source(tmp_path / "src")
    sim = toy_generated(src, tmp_path / "sim", num_demos=2)
    out = tmp_path / "out"
    assert _recipe().main(["--task", "toy_reach", "--sim", str(sim), "--record_real", "2", "--real_root",
                           str(tmp_path / "real"), "--steps", "3", "--seeds", "0", "--eval_episodes", "1",
                           "--hidden", "8", "--output", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())["results"]
    assert list(res) == ["real-only", "sim-only (zero-shot)", "co-trained (0.1 sim)"]
    assert all(0.0 <= r["mean"] <= 1.0 and len(r["seeds"]) == 1 for r in res.values())
    assert (out / "results.md").read_text().count("|") > 10
