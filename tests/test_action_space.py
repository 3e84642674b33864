"""Joint-space datasets (``--action_space=joint``): what real robot datasets carry, recorded and generated."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from softmimicgen.sim.robots.panda import panda_available

if not panda_available():
    pytest.skip("Franka Panda model not found (set MENAGERIE_ROOT)", allow_module_level=True)

from softmimicgen.sim.registry import make_task  # noqa: E402

from softmimicgen.config import ConfigError, GenerationConfig  # noqa: E402
from softmimicgen.datasets import read_frames, read_provenance, read_sidecar  # noqa: E402
from softmimicgen.recording import record_source  # noqa: E402
from softmimicgen.run import RunConfig, generate  # noqa: E402

TASK = "franka_cube_stack"


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    root = tmp_path_factory.mktemp("joint") / "src"
    record_source(TASK, root, num_demos=1, seed=0, cameras=False, show_progress=False, action_space="joint")
    return root


def test_record_source_writes_joint_actions(source):
    info_names = read_sidecar(source)["scene"]["end_effectors"]["arm"]["arm_joints"]
    assert read_sidecar(source)["scene"]["action_space"] == "joint"
    frames = read_frames(source, ["action", "observation.state"])
    assert frames["action"].shape[1] == len(info_names) + 1  # 7 joint targets + the gripper
    # the joint targets are what the arm then reaches: recorded targets vs the measured joints a few steps later
    q_next = frames["observation.state"][5:, 8:15]
    assert np.max(np.abs(frames["action"][:-5, :7] - q_next)) < 0.5


def test_generated_joint_dataset_replays_to_success(source, tmp_path):
    cfg = GenerationConfig(task=TASK, mode="soft", seed=0, cameras=False, action_space="joint")
    out = tmp_path / "gen"
    stats = generate(RunConfig(str(source), str(out), cfg, num_demos=1, max_attempts=4, workers=0,
                               show_progress=False))
    assert stats["num_success"] >= 1
    prov = read_provenance(out)[0]
    frames = read_frames(out, ["action", "episode_index"])
    actions = frames["action"][frames["episode_index"] == 0]
    env = make_task(TASK, cameras=(), action_space="joint")
    env.reset(prov["seed"], "target")
    for a in actions:
        env.step(a)
    for _ in range(cfg.settle_steps):  # the generator holds the last targets before checking success
        env.step(actions[-1])
    assert env.is_success(), env.failure_reason()


def test_joint_action_space_needs_a_task_that_has_one(tmp_path):
    with pytest.raises(ConfigError, match="action_space"):
        GenerationConfig(task=TASK, action_space="cartesian").validate()
    out = subprocess.run([sys.executable, "-m", "softmimicgen.cli", "record-source", "--task=toy_reach",
                          f"--output={tmp_path / 'x'}", "--action_space=joint", "--cameras=false"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "no joint action space" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "x").exists()
