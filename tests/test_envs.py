"""Gymnasium env + lerobot env plugin (fast: the MuJoCo-free toy task; real tasks when the registry has them)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import softmimicgen.sim.envs  # noqa: F401 - registers the gym ids
from gymnasium.utils.env_checker import check_env
from softmimicgen.sim.envs import GYM_IDS, SoftMimicGenGymEnv


def test_gym_ids_registered():
    for gym_id in ("FrankaRope-v0", "FrankaTowel-v0", "FrankaJenga-v0", "FrankaCubeStack-v0", "Task-v0"):
        assert f"softmimicgen/{gym_id}" in gym.registry
    assert GYM_IDS["franka_rope"] == "softmimicgen/FrankaRope-v0"


@pytest.mark.parametrize("cameras", [(), ("top",)])
def test_check_env_toy(cameras):
    env = gym.make("softmimicgen/Task-v0", task="toy_reach", task_kwargs={"cameras": cameras}).unwrapped
    check_env(env)
    obs, info = env.reset(seed=3)
    assert set(obs) == ({"agent_pos", "environment_state"} | ({"pixels"} if cameras else set()))
    assert env.metadata == {"render_modes": ["rgb_array"], "render_fps": 10}
    assert env._max_episode_steps == 30
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert info["is_success"] is False


def test_reset_seed_and_distribution():
    env = SoftMimicGenGymEnv("toy_reach", distribution="target")
    a, _ = env.reset(seed=7)
    b, _ = env.reset(seed=7)
    np.testing.assert_array_equal(a["environment_state"], b["environment_state"])
    goals_target = np.array([env.reset(seed=s)[0]["environment_state"] for s in range(50)])
    goals_source = np.array([env.reset(seed=s, options={"distribution": "source"})[0]["environment_state"]
                             for s in range(50)])
    assert np.ptp(goals_target[:, 1]) > 2 * np.ptp(goals_source[:, 1])  # D' is wider than D
    with pytest.raises(ValueError):
        SoftMimicGenGymEnv("toy_reach", distribution="nope")


def test_scripted_demo_succeeds_and_reports_is_success():
    env = SoftMimicGenGymEnv("toy_reach")
    env.reset(seed=0)
    demo = env.task_env.make_demonstrator(0)
    terminated = truncated = False
    while not (terminated or truncated):
        _, reward, terminated, truncated, info = env.step(demo(env.task_env))
    assert terminated and info["is_success"] and reward == 1.0


def test_lerobot_env_config_and_make_env():
    from lerobot.configs import FeatureType
    from lerobot.envs.factory import make_env, make_env_config
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    import softmimicgen.lerobot_plugin  # noqa: F401 - registers "softmimicgen"

    cfg = make_env_config("softmimicgen", task="toy_reach", task_kwargs={"cameras": ["top"]})
    assert cfg.type == "softmimicgen" and cfg.fps == 10 and cfg.episode_length == 30
    feats = env_to_policy_features(cfg)
    assert feats["action"].shape == (10,) and feats["action"].type is FeatureType.ACTION
    assert feats["observation.state"].shape == (4,)
    assert feats["observation.environment_state"].type is FeatureType.ENV
    assert feats["observation.images.top"].shape == (3, 32, 32)
    envs = make_env(cfg, n_envs=2)
    vec = envs["softmimicgen"][0]
    try:
        obs, _ = vec.reset(seed=[0, 1])
        batch = preprocess_observation(obs)
        assert batch["observation.images.top"].shape == (2, 3, 32, 32)
        assert batch["observation.state"].shape == (2, 4)
        assert vec.call("_max_episode_steps")[0] == 30
        _, _, _, _, info = vec.step(np.zeros((2, 10), np.float32))
        assert "is_success" in info
    finally:
        vec.close()


def test_real_task_check_env():
    """The Franka rope task through the gym wrapper (skipped until ``softmimicgen.sim.registry`` provides it)."""
    try:
        from softmimicgen.sim.registry import make_task

        task = make_task("franka_rope")
    except Exception as exc:  # registry or task not there yet / no renderer
        pytest.skip(f"franka_rope not available: {exc!r}")
    env = SoftMimicGenGymEnv(task, cameras=())
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs["agent_pos"].dtype == np.float32
