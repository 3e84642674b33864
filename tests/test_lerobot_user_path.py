"""The LeRobot user's path, tried as a user would: bare CLIs (no ``--env.discover_packages_path``) through the
installed plugin distributions, and ``gym.make`` after ``import softmimicgen``."""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
from softmimicgen.sim.envs.gym_env import GYM_IDS, gym_id

import softmimicgen
from softmimicgen.training import record_scripted_dataset, subprocess_env

PLUGINS = ("lerobot_policy_bc_rnn_gmm", "lerobot_env_softmimicgen")


def _bin(name: str) -> str:
    return str(Path(sys.executable).parent / name)


def test_plugin_distributions_are_installed_and_named_as_lerobot_discovers_them():
    names = {d.metadata["Name"] for d in importlib.metadata.distributions()}
    for plugin in PLUGINS:
        assert plugin in names, f"{plugin} not installed: run `make install`"


def test_gym_make_after_import_softmimicgen_in_a_fresh_interpreter():
    code = ("import gymnasium as gym, softmimicgen\n"
            "gym.register_envs(softmimicgen)\n"
            "env = gym.make('softmimicgen/ToyReach-v0')\n"
            "obs, info = env.reset(seed=0)\n"
            "print(sorted(obs), env.unwrapped.task)\n")
    out = subprocess.run([sys.executable, "-c", code], env=subprocess_env(), capture_output=True, text=True,
                         check=True).stdout
    assert "agent_pos" in out and "toy_reach" in out


def test_every_task_has_a_gym_id_registered_by_the_package_import():
    gym.register_envs(softmimicgen)
    assert GYM_IDS and all(gym_id(task) == gid and gid in gym.registry for task, gid in GYM_IDS.items())


@pytest.mark.slow
def test_lerobot_train_and_eval_bare(tmp_path):
    data = record_scripted_dataset("toy_reach", tmp_path / "toy", 3, repo_id="local/toy", distribution="target")
    run = tmp_path / "run"
    train = subprocess.run(
        [_bin("lerobot-train"), "--dataset.repo_id=local/toy", f"--dataset.root={data}", "--policy.type=bc_rnn_gmm",
         "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.rnn_hidden_dim=8", "--steps=2",
         "--save_freq=2", "--batch_size=4", "--num_workers=0", f"--output_dir={run}", "--wandb.enable=false"],
        env=subprocess_env(), capture_output=True, text=True, timeout=300)
    assert train.returncode == 0, train.stderr[-3000:]
    ckpt = run / "checkpoints" / "000002" / "pretrained_model"
    assert json.loads((ckpt / "config.json").read_text())["type"] == "bc_rnn_gmm"
    ev = subprocess.run(
        [_bin("lerobot-eval"), "--env.type=softmimicgen", "--env.task=toy_reach", f"--policy.path={ckpt}",
         "--policy.device=cpu", "--eval.n_episodes=1", "--eval.batch_size=1", "--seed=7",
         f"--output_dir={tmp_path / 'eval'}"],
        env=subprocess_env(), capture_output=True, text=True, timeout=300)
    assert ev.returncode == 0, ev.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1
