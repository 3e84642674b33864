"""Generation on franka_rope end to end: datasets, provenance, identity warps, kill -9 + resume, bad inputs."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from softmimicgen.datasets import DatasetError, check_dataset, read_frames, read_provenance

pytest.importorskip("mujoco")
try:
    from softmimicgen.sim.registry import make_task

    make_task("franka_rope", cameras=()).close()
except Exception as e:  # noqa: BLE001 - no robot model on this machine
    pytest.skip(f"franka_rope unavailable: {e}", allow_module_level=True)

from softmimicgen.generator import GenerationConfig, Registrar, run_attempt  # noqa: E402
from softmimicgen.recording import record_source  # noqa: E402
from softmimicgen.run import GenerationError, RunConfig, generate, work_dir  # noqa: E402
from softmimicgen.source import load_source  # noqa: E402

CLI = [sys.executable, "-m", "softmimicgen.cli"]


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    root = tmp_path_factory.mktemp("src") / "rope_source"
    record_source("franka_rope", root, num_demos=2, seed=0, cameras=False, show_progress=False)
    return root


def test_source_dataset_segments(source):
    env = make_task("franka_rope", cameras=())
    lib = load_source(source, "franka_rope", env.task_spec)
    assert len(lib.episodes) == 2
    for segs in lib.segments.values():
        assert len(segs) == 2
        for seg in segs:
            assert 0 <= seg.start < seg.end <= seg.episode.length
    # the first subtask ends when "grasped" first rises
    ep = lib.episodes[0]
    b = lib.boundaries["arm"][0][0]
    assert ep.signals["grasped"][b] and not ep.signals["grasped"][b - 1]


def test_unchanged_scene_reproduces_the_source_segment(source):
    """Same scene as the source demo -> the TPS warp is the identity -> warped targets equal the source's."""
    env = make_task("franka_rope", cameras=())
    lib = load_source(source, "franka_rope", env.task_spec)
    cfg = GenerationConfig(distribution="source", action_noise=0.0, offsets=False, selection_k=1)
    seg = lib.candidates("arm", 0)[0]
    env.reset(0, "source")  # the seed source episode 0 was recorded from
    from softmimicgen.warp import warp_poses

    warp, cost = Registrar(cfg).register(seg, seg.start, {"nodes": env.object_nodes("rope")})
    poses, gripper = seg.window(seg.start, seg.end)
    warped, valid = warp_poses(warp, poses, grasp_offset=env.grasp_offset("arm"))
    assert valid.all()
    assert cost < 1e-9
    np.testing.assert_allclose(warped[:, :3, 3], poses[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(warped[:, :3, :3], poses[:, :3, :3], atol=1e-6)


def test_attempt_is_deterministic(source):
    env = make_task("franka_rope", cameras=())
    lib = load_source(source, "franka_rope", env.task_spec)
    cfg = GenerationConfig(cameras=False)
    a = run_attempt(env, lib, cfg, 3)
    b = run_attempt(env, lib, cfg, 3)
    assert a.success == b.success and a.num_steps == b.num_steps
    np.testing.assert_array_equal(np.stack([f["action"] for f in a.frames]), np.stack([f["action"] for f in b.frames]))


def test_generate_writes_dataset_with_provenance(source, tmp_path):
    out = tmp_path / "gen"
    run = RunConfig(str(source), str(out), GenerationConfig(cameras=False, seed=1), num_demos=3, max_attempts=8,
                    workers=0, shard_size=2, show_progress=False)
    stats = generate(run)
    info = check_dataset(out)
    assert info["total_episodes"] == 3 == stats["num_success"]
    prov = read_provenance(out)
    assert [p["episode_index"] for p in prov] == [0, 1, 2]
    assert all(len(p["source_episodes"]) == 2 and len(p["registration_costs"]) == 2 for p in prov)
    frames = read_frames(out, ["datagen.scene_seed", "episode_index"])
    seeds = {int(e): int(np.ravel(s)[0]) for e, s in zip(frames["episode_index"], frames["datagen.scene_seed"],
                                                         strict=True)}
    assert seeds == {p["episode_index"]: p["seed"] for p in prov}
    saved = json.loads((out / "stats.json").read_text())
    assert saved["num_attempts"] >= 3 and 0 < saved["success_rate"] <= 1
    assert (out / "stats.png").stat().st_size > 1000
    assert not work_dir(out).exists()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/gen", root=out, video_backend="pyav")
    assert len(ds) == info["total_frames"] and ds[0]["action"].shape == (10,)
    # the same command with the same seed reproduces the same dataset
    again = tmp_path / "again"
    generate(RunConfig(str(source), str(again), run.generation, num_demos=3, max_attempts=8, workers=0,
                       shard_size=2, show_progress=False))
    assert [p["seed"] for p in read_provenance(again)] == [p["seed"] for p in prov]
    np.testing.assert_array_equal(read_frames(again, ["action"])["action"], read_frames(out, ["action"])["action"])


def test_kill9_then_resume(source, tmp_path):
    out = tmp_path / "killed"
    cmd = CLI + ["generate", "--task=franka_rope", f"--source={source}", f"--output={out}", "--num_demos=6",
                 "--max_attempts=12", "--workers=2", "--shard_size=2", "--cameras=false", "--seed=5"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    shards = work_dir(out) / "shards"
    deadline = time.time() + 300
    while time.time() < deadline and not list(shards.glob("shard-*.json")):
        time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)  # only the coordinator, mid-run: its workers must notice and stop
    proc.wait()
    gone = time.time() + 20
    while time.time() < gone:
        try:
            os.killpg(proc.pid, 0)  # any process of the run (workers, progress manager) still alive?
        except ProcessLookupError:
            break
        time.sleep(0.25)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("worker processes outlived the killed coordinator")
    assert not out.exists(), "an unfinished run must not look complete"
    with pytest.raises(DatasetError):
        check_dataset(out)
    done_before = {p.name for p in shards.glob("shard-*.json")}
    assert done_before
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    prov = read_provenance(out)
    seeds = [p["seed"] for p in prov]
    assert len(prov) == 6 and len(set(seeds)) == 6
    attempts = [p["attempt"] for p in prov]
    assert attempts == sorted(attempts)  # first successes in attempt order, none skipped or repeated
    stats = json.loads((out / "stats.json").read_text())
    assert stats["num_success"] == 6
    assert stats["num_attempts"] == attempts[-1] + 1  # every attempt up to the last kept one is counted once


def test_bad_inputs(source, tmp_path):
    def run(*args):
        return subprocess.run(CLI + list(args), capture_output=True, text=True, timeout=300)

    r = run("generate", "--task=franka_towel_x", f"--source={source}", f"--output={tmp_path / 'o'}")
    assert r.returncode == 2 and "unknown task" in r.stderr
    r = run("generate", "--task=franka_rope", f"--source={tmp_path / 'nope'}", f"--output={tmp_path / 'o'}")
    assert r.returncode == 2 and "no dataset" in r.stderr
    r = run("generate", "--task=franka_cube_stack", f"--source={source}", f"--output={tmp_path / 'o'}")
    assert r.returncode == 2 and "recorded for task 'franka_rope'" in r.stderr
    r = run("generate", "--task=franka_rope", f"--source={source}", f"--output={tmp_path / 'o'}", "--num_demos=0")
    assert r.returncode == 2 and "num_demos" in r.stderr
    r = run("generate", "--task=franka_rope", f"--source={source}", f"--output={source}")
    assert r.returncode == 2 and "own input" in r.stderr
    r = run("record-source", "--task=franka_rope", f"--output={source}", "--num_demos=1")
    assert r.returncode == 2 and "already exists" in r.stderr
    r = run("annotate", f"--source={source}", "--boundaries=0:5000")
    assert r.returncode == 2 and "out of range" in r.stderr
    r = run("annotate", f"--source={source}", "--boundaries=0:30;1:40")
    assert r.returncode == 0, r.stderr
    env = make_task("franka_rope", cameras=())
    lib = load_source(source, "franka_rope", env.task_spec)
    assert lib.boundaries["arm"][0] == [30] and lib.boundaries["arm"][1] == [40]
    assert lib.candidates("arm", 1)[0].start == 30


def test_zero_successes_is_an_error_not_a_dataset(source, tmp_path):
    out = tmp_path / "none"
    # an absurd tracking threshold makes every attempt fail at its first step
    cfg = GenerationConfig(cameras=False, tracking_threshold=-1.0, tracking_patience=1)
    with pytest.raises(GenerationError, match="0 of 2 attempts"):
        generate(RunConfig(str(source), str(out), cfg, num_demos=1, max_attempts=2, workers=0, show_progress=False))
    assert not out.exists()


def test_registration_cost_selection_picks_the_matching_source(source):
    """A bent rope now; candidates: a straight source segment and one whose start shape is the bent rope (moved
    10 cm). With k=1 ``registration_cost`` must pick the same-shape one (the cost ignores in-plane pose)."""
    import copy

    from softmimicgen.generator import _ArmState, plan_subtask

    env = make_task("franka_rope", cameras=())
    lib = load_source(source, "franka_rope", env.task_spec)
    env.reset(7, "target")
    bent = env.object_nodes("rope")
    same_shape = copy.deepcopy(lib.episodes[1])
    same_shape.nodes["rope"] = np.repeat((bent + [0.1, 0.0, 0.0])[None], same_shape.length, axis=0)
    straight = lib.candidates("arm", 0)[0]
    lib.segments[("arm", 0)] = [straight, copy.copy(straight)]
    lib.segments[("arm", 0)][1].episode = same_shape
    cfg = GenerationConfig(selection_k=1, offsets=False)
    state = _ArmState(env.task_spec.subtasks("arm"), [0, 0], last_target=env.eef_pose("arm"))
    _, record = plan_subtask(env, lib, cfg, Registrar(cfg), "arm", state, np.random.default_rng(0))
    assert record.num_candidates == 2
    assert record.source_episode == 1, "the same-shape candidate has the lower registration cost"


def test_resume_with_a_larger_attempt_budget_runs_every_attempt_once(source, tmp_path):
    import shutil

    out = tmp_path / "grow"
    cfg = GenerationConfig(cameras=False, seed=3)
    first = RunConfig(str(source), str(out), cfg, num_demos=50, max_attempts=3, workers=0, shard_size=2,
                      show_progress=False, keep_work=True)
    generate(first)
    shutil.rmtree(out)  # as if the first run had been interrupted before its merge
    second = RunConfig(str(source), str(out), cfg, num_demos=50, max_attempts=5, workers=0, shard_size=2,
                       show_progress=False)
    stats = generate(second)
    assert stats["num_attempts"] == 5
    assert sorted(p["attempt"] for p in read_provenance(out)) == [p["attempt"] for p in read_provenance(out)]
    assert len({p["seed"] for p in read_provenance(out)}) == stats["num_success"]
