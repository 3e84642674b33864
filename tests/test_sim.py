"""Simulation layer: registry, scene composition, controller, state save/restore, action round trip (all tasks).

Skipped as a whole when the Franka model cannot be found (set MENAGERIE_ROOT to a Menagerie copy).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from softmimicgen.sim.robots.panda import panda_available  # noqa: E402

if not panda_available():
    pytest.skip("Franka Panda model not found (set MENAGERIE_ROOT)", allow_module_level=True)

from softmimicgen.sim.base import TaskEnv  # noqa: E402
from softmimicgen.sim.registry import TASKS, make_task  # noqa: E402

MY_TASKS = [t for t in ("franka_rope", "franka_cube_stack") if t in TASKS]
_ENVS: dict[str, TaskEnv] = {}


def _env(name: str) -> TaskEnv:
    if name not in _ENVS:
        _ENVS[name] = make_task(name, cameras=())
    return _ENVS[name]


def test_registry_lists_tasks_and_rejects_unknown():
    import subprocess
    import sys

    assert {"franka_rope", "franka_cube_stack"} <= set(TASKS)
    with pytest.raises(ValueError, match="franka_rope"):
        make_task("no_such_task")
    code = ("import sys; from softmimicgen.sim.registry import make_task; make_task('franka_rope', cameras=()); "
            "print(sorted(m for m in sys.modules if m.startswith('softmimicgen.sim.tasks.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['softmimicgen.sim.tasks.franka_rope']", out


@pytest.mark.parametrize("name", MY_TASKS)
def test_builds_with_interface(name):
    env = _env(name)
    assert isinstance(env, TaskEnv)
    assert env.n_substeps == 25 and env.fps == 20
    obs = env.reset(0, "source")
    feats = env.features
    for key, value in obs.items():
        assert key in feats, key
        assert tuple(feats[key]["shape"]) == value.shape, key
        assert value.dtype == np.float32
    assert feats["action"]["shape"] == (10,)
    assert obs["observation.state"].shape == (15,)
    assert np.allclose(env.grasp_offset("arm"), 0.0)
    meta = env.metadata()
    assert meta["grasp_mode"] in ("attach", "pinch")
    json.dumps(meta)  # stored in dataset metadata
    for arm in env.arms:
        for sub in env.task_spec.subtasks(arm):
            assert sub.object_ref in env.objects
            assert sub.term_signal is None or sub.term_signal in env.subtask_signals()


@pytest.mark.parametrize("name", MY_TASKS)
def test_action_round_trip(name):
    env = _env(name)
    env.reset(0)
    pose = env.eef_pose("arm")
    action = env.target_to_action({"arm": pose}, {"arm": 0.7})
    assert action.dtype == np.float32 and action.shape == (10,)
    targets, grippers = env.action_to_target(action)
    assert np.allclose(targets["arm"], pose, atol=1e-6)
    assert grippers["arm"] == pytest.approx(0.7)
    assert np.allclose(env.target_to_action(targets, grippers), action, atol=1e-6)


def test_controller_tracks_a_pose():
    from softmimicgen.sim.controllers.waypoints import down_pose

    env = _env(MY_TASKS[0])
    env.reset(0)
    target = down_pose(np.array([0.45, 0.1, 0.15]), 0.3)
    for _ in range(40):
        env.step(env.target_to_action({"arm": target}, {"arm": 0.0}))
    pose = env.eef_pose("arm")
    assert np.linalg.norm(pose[:3, 3] - target[:3, 3]) < 0.005
    assert np.arccos(np.clip((np.trace(pose[:3, :3].T @ target[:3, :3]) - 1) / 2, -1, 1)) < 0.03


def test_cameras_and_point_cloud():
    env = make_task("franka_rope", cameras=("scene", "wrist"), image_size=(48, 64))
    try:
        obs = env.reset(0)
        for cam in ("scene", "wrist"):
            img = obs[f"observation.images.{cam}"]
            assert img.shape == (48, 64, 3) and img.dtype == np.uint8
            assert env.features[f"observation.images.{cam}"]["names"] == ["height", "width", "channels"]
        cloud = env.object_point_cloud("rope", np.random.default_rng(0), 100)
        assert cloud.shape == (100, 3)
        nodes = env.object_nodes("rope")
        dist = np.linalg.norm(cloud[:, None] - nodes[None], axis=2).min(axis=1)
        assert np.median(dist) < 0.02
        assert env.render(width=80, height=60).shape == (60, 80, 3)
    finally:
        env.close()


def test_render_tools_write_files(tmp_path):
    import cv2
    from softmimicgen.sim.render_tools import render_task_image, write_video

    png = render_task_image("franka_cube_stack", tmp_path / "scene.png", seed=0, width=96, height=72)
    assert cv2.imread(str(png)).shape == (72, 96, 3)
    frames = [np.full((48, 64, 3), i * 20, dtype=np.uint8) for i in range(5)]
    mp4 = write_video(frames, tmp_path / "clip.mp4", fps=20)
    assert mp4.stat().st_size > 0
