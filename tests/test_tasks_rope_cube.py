"""``franka_rope`` and ``franka_cube_stack``: scripted demos succeed, nodes are stable, distributions differ.

Skipped as a whole when the Franka model cannot be found (set MENAGERIE_ROOT to a Menagerie copy).
"""

from __future__ import annotations

import numpy as np
import pytest
from softmimicgen.sim.robots.panda import panda_available  # noqa: E402

if not panda_available():
    pytest.skip("Franka Panda model not found (set MENAGERIE_ROOT)", allow_module_level=True)

from softmimicgen.sim.registry import make_task  # noqa: E402

_ENVS = {}


def _env(name: str, **kwargs):
    key = (name, tuple(sorted(kwargs.items())))
    if key not in _ENVS:
        _ENVS[key] = make_task(name, cameras=(), **kwargs)
    return _ENVS[key]


def _run_demo(env, seed: int) -> tuple[bool, list[dict[str, bool]]]:
    env.reset(seed, "source")
    assert not env.is_success()
    demo = env.make_demonstrator(seed)
    signals = []
    steps = 0
    while (action := demo(env)) is not None:
        env.step(action)
        signals.append(env.subtask_signals())
        steps += 1
    assert steps <= env.max_episode_steps
    return env.is_success(), signals


@pytest.mark.parametrize("name", ["franka_rope", "franka_cube_stack"])
@pytest.mark.parametrize("seed", [0, 7])
def test_scripted_demo_succeeds(name, seed):
    env = _env(name)
    ok, signals = _run_demo(env, seed)
    assert ok, env.failure_reason()
    grasped = [s["grasped"] for s in signals]
    assert any(grasped) and not grasped[-1]  # grasped on the way, released at the end
    assert env.failure_reason() is None


def test_rope_nodes_and_env_state():
    env = _env("franka_rope")
    env.reset(0)
    nodes = env.object_nodes("rope")
    assert nodes.shape == (25, 3)
    assert np.all(np.abs(nodes[:, 2] - 0.008) < 0.003)  # lying on the table
    assert np.allclose(np.linalg.norm(np.diff(nodes, axis=0), axis=1), 0.02, atol=1e-3)
    assert env.env_node_indices.tolist() == list(range(0, 25, 2))
    obs = env.observation()
    assert np.allclose(obs["observation.environment_state"].reshape(-1, 3), nodes[::2], atol=1e-6)
    pose = env.object_pose("rope")
    assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)
    assert env.metadata()["grasp_mode"] == "attach"


def test_rope_target_distribution_bends_one_half():
    env = _env("franka_rope")
    env.reset(5, "target")
    nodes = env.object_nodes("rope")[:, :2]
    first, second = nodes[:13], nodes[12:]

    def bend(points):  # largest distance from the chord of the half
        chord = points[-1] - points[0]
        normal = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
        return np.abs((points - points[0]) @ normal).max()

    assert bend(first) > 0.01 and bend(second) < 0.005  # default variant bends the grasped half only
    env.reset(5, "source")
    assert bend(env.object_nodes("rope")[:, :2]) < 0.005


def test_rope_variants_and_pinch_build():
    env = _env("franka_rope", variant="straight")
    env.reset(2, "target")
    nodes = env.object_nodes("rope")
    assert np.linalg.norm(nodes[-1] - nodes[0]) > 0.47
    paper = _env("franka_rope", variant="paper")
    paper.reset(2, "target")
    nodes = paper.object_nodes("rope")
    assert np.linalg.norm(nodes[12, :2] - [0.55, 0.0]) < 0.02  # fixed half as in D
    assert np.linalg.norm(nodes[-1] - nodes[0]) < 0.47  # grasped half bent
    with pytest.raises(ValueError):
        make_task("franka_rope", cameras=(), variant="spiral")
    pinch = _env("franka_rope", grasp_mode="pinch")
    pinch.reset(0)
    assert pinch.metadata()["grasp_mode"] == "pinch" and pinch.attach is None


def test_cube_nodes_are_body_points():
    env = _env("franka_cube_stack")
    env.reset(1, "target")
    for name in ("cube_a", "cube_b"):
        nodes = env.object_nodes(name)
        pose = env.object_pose(name)
        assert nodes.shape == (14, 3)
        local = (nodes - pose[:3, 3]) @ pose[:3, :3]
        assert np.allclose(local, env._objects[name].local_nodes, atol=1e-9)
    assert env.metadata()["grasp_mode"] == "pinch"
    assert [s.object_ref for s in env.task_spec.subtasks("arm")] == ["cube_a", "cube_b"]


def test_rope_with_pinch_grasp():
    env = _env("franka_rope", grasp_mode="pinch")
    ok, signals = _run_demo(env, 1)
    assert ok, env.failure_reason()
    assert sum(s["grasped"] for s in signals) > 50  # held through the carry


def test_cube_stack_with_attach_grasp():
    env = _env("franka_cube_stack", grasp_mode="attach")
    ok, signals = _run_demo(env, 3)
    assert ok, env.failure_reason()
    assert any(s["grasped"] for s in signals) and env.attached_body() is None
