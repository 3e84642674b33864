"""The stand-in "real" domain: observation noise, control latency and model-parameter shifts (friction, damping,
colour, light, camera) applied from the wrapper, seeded per episode and never accumulated."""

from __future__ import annotations

import numpy as np
import pytest
from softmimicgen.sim.envs.domain_shift import DomainShift, make_shifted_env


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


def test_invalid_shifts_are_refused():
    with pytest.raises(ValueError, match="friction_scale"):
        DomainShift(friction_scale=(0.7, 0.5))
    with pytest.raises(ValueError, match="object_rgba"):
        DomainShift(object_rgba=(1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="no MuJoCo model"):
        make_shifted_env("toy_reach", friction_scale=0.5)
    assert DomainShift.from_dict(DomainShift(friction_scale=(0.5, 0.7)).to_dict()) == DomainShift(
        friction_scale=(0.5, 0.7))


def test_model_shift_is_seeded_not_accumulated_and_changes_physics_and_images():
    shift = DomainShift(friction_scale=(0.5, 0.7), damping_scale=2.0, object_rgba=(0.1, 0.3, 0.9, 1.0),
                        light_offset=(0.3, 0.0, 0.0), light_scale=0.5, camera_offset=(0.05, 0.0, 0.05),
                        camera_pitch=4.0, camera_fovy=3.0)
    env = make_shifted_env("franka_rope", shift)
    plain = make_shifted_env("franka_rope")
    m, m0 = env.unwrapped.task_env.model, plain.unwrapped.task_env.model
    _, info = env.reset(seed=3)
    f3 = info["domain_shift"]["friction_scale"]
    assert 0.5 <= f3 <= 0.7
    for _ in range(2):  # twice: values come from the nominal model, not from the previous episode
        _, info = env.reset(seed=3)
    assert info["domain_shift"]["friction_scale"] == f3
    np.testing.assert_allclose(m.flex_friction[:, 0], m0.flex_friction[:, 0] * f3)
    np.testing.assert_allclose(m.geom_friction[:, 0], m0.geom_friction[:, 0] * f3)
    np.testing.assert_allclose(m.flex_friction[:, 1:], m0.flex_friction[:, 1:])
    np.testing.assert_allclose(m.flex_damping, 2 * m0.flex_damping)
    np.testing.assert_allclose(m.flex_rgba[0], [0.1, 0.3, 0.9, 1.0], atol=1e-6)
    np.testing.assert_allclose(m.light_diffuse, 0.5 * m0.light_diffuse, atol=1e-6)
    scene, wrist = (np.flatnonzero(m0.cam_bodyid == 0), np.flatnonzero(m0.cam_bodyid != 0))
    np.testing.assert_allclose(m.cam_pos[scene], m0.cam_pos[scene] + [0.05, 0.0, 0.05])
    np.testing.assert_allclose(m.cam_fovy[scene], m0.cam_fovy[scene] + 3.0)
    np.testing.assert_allclose(m.cam_pos[wrist], m0.cam_pos[wrist])  # the wrist camera moves with the robot
    assert env.reset(seed=4)[1]["domain_shift"]["friction_scale"] != f3
    plain.reset(seed=4)
    a = env.unwrapped.task_env.render("scene", 64, 48).astype(float)
    b = plain.unwrapped.task_env.render("scene", 64, 48).astype(float)
    assert np.abs(a - b).mean() > 5  # camera, light and colour change the picture
    # the same push on the rope's end with half the friction and twice the damping moves it differently
    for e in (env, plain):
        demo = e.unwrapped.task_env.make_demonstrator(4)
        for _ in range(70):
            e.step(demo(e.unwrapped.task_env))
    n_shift, n_plain = (e.unwrapped.task_env.object_nodes("rope") for e in (env, plain))
    assert np.isfinite(n_shift).all() and np.abs(n_shift - n_plain).max() > 1e-3
