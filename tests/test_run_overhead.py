"""What keeps a run's fixed cost low: one observation per control step, workers that notice a dead coordinator
under a fork server, and a coordinator that never imports torch (the dataset work runs in a worker)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from _toy_data import toy_source
from softmimicgen.sim.registry import make_task

from softmimicgen.executors import _proc_stat, process_alive
from softmimicgen.generator import GenerationConfig, run_attempt
from softmimicgen.source import load_source


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return toy_source(tmp_path_factory.mktemp("overhead") / "src")


def test_one_observation_per_step_and_frames_hold_it(source, monkeypatch):
    env = make_task("toy_reach", cameras=())
    lib = load_source(source, "toy_reach", env.task_spec)
    seen: list[dict] = []
    observe = env.observation

    def counted():
        seen.append(observe())
        return seen[-1]

    monkeypatch.setattr(env, "observation", counted)
    res = run_attempt(env, lib, GenerationConfig(task="toy_reach", cameras=False), 0)
    assert res.num_steps > 0 and len(res.frames) == res.num_steps
    assert len(seen) == res.num_steps + 1  # reset + one per step: the recorded frame reuses what step returned
    for frame, obs in zip(res.frames, seen, strict=False):
        np.testing.assert_array_equal(frame["observation.state"], obs["observation.state"])


def test_process_alive_sees_exit_zombies_and_reuse():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        stat = _proc_stat(child.pid)
        assert stat is not None and process_alive(child.pid, stat[1])
        assert not process_alive(child.pid, str(int(stat[1]) + 1))  # another process under the same pid
        child.kill()
        os.waitid(os.P_PID, child.pid, os.WEXITED | os.WNOWAIT)  # dead but not reaped: a zombie
        assert not process_alive(child.pid, stat[1])
    finally:
        child.kill()
        child.wait()
    assert not process_alive(child.pid, stat[1])


def test_pool_run_leaves_torch_out_of_the_coordinator(source, tmp_path):
    out = tmp_path / "gen"
    script = textwrap.dedent(f"""
        import sys
        from softmimicgen.cli import main
        status = main(["generate", "--task=toy_reach", "--source={source}", "--output={out}", "--num_demos=3",
                       "--max_attempts=6", "--shard_size=2", "--workers=2", "--cameras=false"])
        print("STATUS", status, "TORCH", "torch" in sys.modules, "LEROBOT", "lerobot.datasets" in sys.modules)
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert "STATUS 0 TORCH False LEROBOT False" in res.stdout, res.stdout[-2000:] + res.stderr[-2000:]
    from softmimicgen.datasets import check_dataset

    assert check_dataset(out)["total_episodes"] == 3 and (out / "stats.png").is_file()


def _trajectory(reuse: bool, nudge_at: int | None = None) -> tuple[list[np.ndarray], list[dict]]:
    env = make_task("franka_cube_stack", cameras=())
    env.reuse_stages = reuse
    env.reset(0, "target")
    demo = env.make_demonstrator(0)
    states, obs = [], []
    while (action := demo(env)) is not None:
        if len(states) == nudge_at:  # an edit between steps: the cached stages must not be reused
            env.data.qvel[env.eefs["arm"].arm_qadr[0]] += 0.01
            assert not env._stage_valid()
        obs.append(env.step(action))
        states.append(env.get_state())
        assert env._stage_valid() == reuse
    return states, obs


@pytest.mark.parametrize("nudge_at", [None, 20])
def test_step_reuses_the_position_stage_bit_identically(nudge_at):
    """``step`` ends with ``mj_step1`` and the next one starts with ``mj_step2`` (one forward pass fewer per control
    step): the whole scripted episode (grasp and release included: eq_active toggles) is bit-identical to full
    ``mj_step`` calls, and an edit between steps falls back to a full step."""
    fast, full = _trajectory(True, nudge_at), _trajectory(False, nudge_at)
    assert len(fast[0]) == len(full[0]) > 100
    for a, b in zip(fast[0], full[0], strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(fast[1], full[1], strict=True):
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
