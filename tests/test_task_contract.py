"""The task contract, checked for every registered task (a new task is checked for free).

Per task: it builds and describes itself consistently; resets are deterministic and seed-dependent in both
distributions; observations match ``features`` exactly; registration nodes keep their count and order; save/restore
is exact; success is false at reset and true after the scripted demonstrator in D; gymnasium's checker passes; a
source demo records as a LeRobotDataset that the generator can read. Composed (MuJoCo) tasks also check the
joint-space action layout. Tasks whose robot models are missing (no ``MENAGERIE_ROOT``) are skipped.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from softmimicgen.sim.base import TaskEnv
from softmimicgen.sim.registry import known_tasks, make_task
from softmimicgen.sim.robots.panda import MenagerieModelMissing

TASKS = known_tasks()
_ENVS: dict[str, TaskEnv] = {}


def _env(name: str, **kwargs) -> TaskEnv:
    key = name + json.dumps(kwargs, sort_keys=True)
    if key not in _ENVS:
        try:
            _ENVS[key] = make_task(name, cameras=(), **kwargs)
        except MenagerieModelMissing as e:
            pytest.skip(f"{name}: robot model missing ({e})")
    return _ENVS[key]


def _hold(env: TaskEnv) -> np.ndarray:
    """An action that holds every end effector where it is with its current command."""
    return env.target_to_action({a: env.eef_pose(a) for a in env.arms}, {a: env.gripper(a) for a in env.arms})


def test_every_task_module_is_registered():
    assert {"franka_rope", "franka_towel", "franka_jenga", "franka_cube_stack", "toy_reach"} <= set(TASKS)


@pytest.mark.parametrize("name", TASKS)
def test_builds_and_describes_itself(name):
    env = _env(name)
    assert isinstance(env, TaskEnv) and env.name == name
    assert set(env.task_spec.arms) == set(env.arms), "the subtask spec has one sequence per end effector"
    for arm in env.arms:
        for st in env.task_spec.subtasks(arm):
            assert st.object_ref in env.objects, (arm, st.name)
            assert st.term_signal is None or st.term_signal in env.subtask_signals(), (arm, st.name)
    obs = env.reset(0, "source")
    feats = env.features
    assert set(obs) <= set(feats) and "action" in feats
    for key, spec in feats.items():
        names = spec.get("names")
        if names is not None and spec["dtype"] != "video":
            assert len(names) == int(np.prod(spec["shape"])), f"{key}: {len(names)} names for shape {spec['shape']}"
    action = _hold(env)
    assert action.dtype == np.float32 and action.shape == tuple(feats["action"]["shape"])
    targets, grippers = env.action_to_target(action)
    assert set(targets) == set(env.arms) == set(grippers)
    for arm in env.arms:
        assert np.allclose(targets[arm], env.eef_pose(arm), atol=1e-5)
        assert env.grasp_offset(arm).shape == (3,)
    json.dumps(env.metadata())  # stored in dataset metadata


@pytest.mark.parametrize("name", TASKS)
@pytest.mark.parametrize("distribution", ["source", "target"])
def test_reset_is_deterministic_and_seed_dependent(name, distribution):
    env = _env(name)
    env.reset(5, distribution)
    a = env.get_state()
    nodes_a = {o: env.object_nodes(o) for o in env.objects}
    env.reset(6, distribution)
    b = env.get_state()
    env.reset(5, distribution)
    assert np.array_equal(env.get_state(), a)
    assert not np.array_equal(a, b)
    assert env.step_count == 0 if hasattr(env, "step_count") else True
    for o, n in nodes_a.items():
        assert np.array_equal(env.object_nodes(o), n)


@pytest.mark.parametrize("name", TASKS)
def test_observation_matches_features(name):
    env = _env(name)
    feats = env.features
    for obs in (env.reset(1, "target"), env.step(_hold(env))):
        for key, value in obs.items():
            spec = feats[key]
            assert value.shape == tuple(spec["shape"]), key
            assert value.dtype == (np.uint8 if spec["dtype"] == "video" else np.dtype(spec["dtype"])), key
            assert np.all(np.isfinite(value)), key


@pytest.mark.parametrize("name", TASKS)
def test_node_indices_are_stable(name):
    env = _env(name)
    env.reset(2, "source")
    counts = {o: env.object_nodes(o).shape for o in env.objects}
    first = {o: env.object_nodes(o) for o in env.objects}
    for _ in range(3):
        env.step(_hold(env))
    for o in env.objects:
        now = env.object_nodes(o)
        assert now.shape == counts[o] and now.shape[1] == 3
        # a held scene barely moves: every node stays next to itself (same index, same vertex)
        assert np.max(np.linalg.norm(now - first[o], axis=1)) < 0.02, o
    env.reset(3, "target")
    assert {o: env.object_nodes(o).shape for o in env.objects} == counts


@pytest.mark.parametrize("name", TASKS)
def test_save_restore_is_exact(name):
    """Save mid-demo (grasps and contacts active), reset to another scene (other D' sizes, shapes), restore, replay the
    same actions: the same states, bit for bit."""
    env = _env(name)
    env.reset(2, "target")
    demo = env.make_demonstrator(2)
    actions = []
    while (a := demo(env)) is not None and len(actions) < 0.6 * env.max_episode_steps:
        actions.append(a)
    split = int(0.75 * len(actions))
    for a in actions[:split]:
        env.step(a)
    saved = env.get_state()
    first = [env.step(a)["observation.state"].copy() for a in actions[split:]]
    end = env.get_state()
    env.reset(5, "source")
    env.set_state(saved)
    assert np.array_equal(env.get_state(), saved)
    again = [env.step(a)["observation.state"].copy() for a in actions[split:]]
    assert all(np.array_equal(x, y) for x, y in zip(first, again, strict=True))
    assert np.array_equal(env.get_state(), end)


@pytest.mark.parametrize("name", TASKS)
def test_success_false_at_reset_true_after_scripted_demo(name):
    env = _env(name)
    env.reset(0, "source")
    assert not env.is_success()
    demo = env.make_demonstrator(0)
    steps = 0
    while (action := demo(env)) is not None:
        env.step(action)
        steps += 1
        assert steps <= env.max_episode_steps, "the scripted demo must end within max_episode_steps"
    assert env.is_success(), env.failure_reason()


@pytest.mark.parametrize("name", TASKS)
def test_gymnasium_checker(name):
    from gymnasium.utils.env_checker import check_env
    from softmimicgen.sim.envs import SoftMimicGenGymEnv

    env = SoftMimicGenGymEnv(_env(name), cameras=())
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize("name", TASKS)
def test_gym_id_makes_the_task(name):
    import gymnasium as gym
    import softmimicgen.sim.envs  # noqa: F401 - registers the ids
    from softmimicgen.sim.envs.gym_env import gym_id

    _env(name)  # skips when the robot model is missing
    env = gym.make(gym_id(name), cameras=())
    obs, _ = env.reset(seed=0)
    assert obs["agent_pos"].shape == tuple(_env(name).features["observation.state"]["shape"])
    env.close()


@pytest.mark.parametrize("name", TASKS)
def test_source_demo_records_as_a_dataset(name, tmp_path):
    from softmimicgen.recording import record_source
    from softmimicgen.source import load_source

    _env(name)  # skips when the robot model is missing
    res = record_source(name, tmp_path / "src", num_demos=1, seed=0, cameras=False, show_progress=False)
    assert res.num_demos == 1
    library = load_source(tmp_path / "src", name, make_task(name, cameras=()).task_spec)
    for (arm, i), segments in library.segments.items():
        assert len(segments) == 1 and segments[0].end > segments[0].start, (arm, i)


@pytest.mark.parametrize("name", [t for t in TASKS if not t.startswith("toy_")])
def test_joint_action_space_replays_the_same_trajectory(name):
    """Joint-position actions (what real robot datasets carry) drive the same motion as the end-effector actions
    they were produced from, and replaying recorded joint actions is exact."""
    eef = _env(name)
    joint = _env(name, action_space="joint")
    names = joint.features["action"]["names"]
    assert len(names) == joint.features["action"]["shape"][0] and all(n.startswith(joint.arms) for n in names)
    eef.reset(0, "source")
    joint.reset(0, "source")
    demo = eef.make_demonstrator(0)
    recorded = []
    for _ in range(40):
        action = demo(eef)
        if action is None:
            break
        targets, commands = eef.action_to_target(action)
        recorded.append(joint.target_to_action(targets, commands))
        eef.step(action)
        joint.step(recorded[-1])
    for arm in eef.arms:
        assert np.linalg.norm(eef.eef_pose(arm)[:3, 3] - joint.eef_pose(arm)[:3, 3]) < 1e-3
    end = joint.get_state()
    joint.reset(0, "source")
    for action in recorded:
        joint.step(action)
    assert np.array_equal(joint.get_state(), end)
