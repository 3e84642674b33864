"""``franka_towel`` and ``franka_jenga``: build, deterministic resets, scripted demos succeed, stable nodes, exact
save/restore.

Skipped as a whole when the Franka model cannot be found (set MENAGERIE_ROOT to a Menagerie copy).
"""

from __future__ import annotations

import numpy as np
import pytest
from softmimicgen.sim.robots.panda import panda_available  # noqa: E402

if not panda_available():
    pytest.skip("Franka Panda model not found (set MENAGERIE_ROOT)", allow_module_level=True)

from softmimicgen.sim.objects.cloth import diagonal_mirror_pairs, fold_corners, grid_index  # noqa: E402
from softmimicgen.sim.objects.jenga import block_corners_xy, rect_overlap  # noqa: E402
from softmimicgen.sim.registry import make_task  # noqa: E402

TASKS = ("franka_towel", "franka_jenga")
_ENVS: dict[str, object] = {}


def _env(name: str):
    if name not in _ENVS:
        _ENVS[name] = make_task(name, cameras=())
    return _ENVS[name]


def _run_demo(env, seed: int) -> list[dict[str, bool]]:
    env.reset(seed, "source")
    assert not env.is_success()
    demo = env.make_demonstrator(seed)
    signals = []
    while (action := demo(env)) is not None:
        env.step(action)
        signals.append(env.subtask_signals())
    assert len(signals) <= env.max_episode_steps
    return signals


# --- pure geometry helpers -----------------------------------------------------------------------------------------
def test_mirror_pairs_and_corners():
    pairs = diagonal_mirror_pairs(4)
    assert pairs.shape == (6, 2)
    assert (grid_index(0, 3, 4), grid_index(3, 0, 4)) in {tuple(p) for p in pairs}
    assert fold_corners(10) == (9, 90)


def test_rect_overlap():
    a = block_corners_xy(np.zeros(2), 0.0, 0.1, 0.1)
    assert rect_overlap(a, block_corners_xy(np.array([0.09, 0.0]), 0.3, 0.1, 0.03))
    assert not rect_overlap(a, block_corners_xy(np.array([0.0, 0.08]), 0.0, 0.1, 0.03))


def test_towel_nodes_stable():
    env = _env("franka_towel")
    env.reset(0)
    nodes = env.object_nodes("towel")
    assert nodes.shape == (100, 3)
    assert np.all(np.abs(nodes[:, 2] - env.towel.config.radius) < 0.003)  # flat on the table
    assert env.env_node_indices.shape == (36,)
    obs = env.observation()
    assert np.allclose(obs["observation.environment_state"].reshape(-1, 3), nodes[env.env_node_indices], atol=1e-6)
    env.reset(1, "target")
    assert env.object_nodes("towel").shape == (100, 3)
    assert env.env_node_indices.tolist() == sorted(env.env_node_indices.tolist())


def test_jenga_nodes_stable():
    env = _env("franka_jenga")
    env.reset(0)
    assert env.object_nodes("pink").shape == (14, 3)
    assert env.object_nodes("tower").shape == (11, 3)
    whip = env.object_nodes("whip")
    assert whip.shape == (21, 3)
    assert np.allclose(np.linalg.norm(np.diff(whip, axis=0), axis=1), env.whip.config.spacing, atol=1e-3)
    assert whip[-1, 2] > 0.05  # the hanging whip clears the table at reset
    assert env.subtask_signals()["tower_standing"]
    pose = env.object_pose("pink")
    assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)


@pytest.mark.parametrize("name", TASKS)
@pytest.mark.parametrize("seed", [0, 11])
def test_scripted_demo_succeeds(name, seed):
    env = _env(name)
    signals = _run_demo(env, seed)
    assert env.is_success(), env.failure_reason()
    if name == "franka_towel":
        grasped = [s["grasped"] for s in signals]
        assert any(grasped) and not grasped[-1]
        assert env.mirror_distance() < env.fold_threshold
    else:
        assert signals[-1]["pink_out"] and any(s["pink_hit"] for s in signals)


@pytest.mark.slow
def test_towel_generation_folds_both_ends_of_scale_range(tmp_path):
    """One source demo (D, scale 1) warped onto the smallest and largest D' towels of the first 20 attempts
    (attempt 9: scale 0.852, attempt 19: 1.142). The TPS warp scales the carry in the table plane but not its
    height, so an arc tuned to one towel size creases the others one grid diagonal off (mirror distance >= 4 cm)."""
    from softmimicgen.generator import GenerationConfig, Registrar, run_attempt
    from softmimicgen.recording import record_source
    from softmimicgen.source import load_source

    env = _env("franka_towel")
    record_source("franka_towel", tmp_path / "src", num_demos=1, seed=0, cameras=False, show_progress=False)
    lib = load_source(tmp_path / "src", "franka_towel", env.task_spec)
    cfg = GenerationConfig(task="franka_towel", cameras=False)
    registrar = Registrar(cfg)
    for attempt, (lo, hi) in ((9, (0.85, 0.86)), (19, (1.13, 1.15))):
        result = run_attempt(env, lib, cfg, attempt, registrar, record=False)
        assert lo <= env.towel.scale <= hi
        assert result.success, (attempt, env.towel.scale, result.failure_reason, result.failure_detail,
                                env.mirror_distance())


def test_jenga_creep_settle_never_stands_still_and_succeeds():
    """``settle="creep"``: the tool target moves every control step from the carry's end to the sweep (the default
    ``"still"`` holds it for ``settle_whip_steps``), the creep ends where ``"still"`` starts the sweep, the sweep and
    everything after are the same targets, and the demo still succeeds."""
    still, creep = _env("franka_jenga"), make_task("franka_jenga", cameras=(), settle="creep")
    plans = {}
    for name, env in (("still", still), ("creep", creep)):
        env.reset(0, "source")
        plans[name] = np.array([pose[:3, 3] for pose, _ in env.make_demonstrator(0)._plan])
    assert plans["still"].shape == plans["creep"].shape
    a = still.carry_steps + 4  # the descent's last target (start of the settle), 0-based index a - 1
    n = still.settle_whip_steps
    moves = {k: np.linalg.norm(np.diff(p[a - 1:a + n], axis=0), axis=1) for k, p in plans.items()}
    assert np.all(moves["still"] < 1e-12)  # motionless settle
    assert np.allclose(moves["creep"], creep.creep / n, atol=1e-9)  # constant-speed creep, 3 mm per step
    assert np.allclose(plans["creep"][a + n - 1:], plans["still"][a + n - 1:], atol=1e-9)  # same sweep on
    creep.reset(0, "source")
    demo = creep.make_demonstrator(0)
    while (action := demo(creep)) is not None:
        creep.step(action)
    assert creep.is_success(), creep.failure_reason()
    creep.close()
    with pytest.raises(ValueError, match="settle"):
        make_task("franka_jenga", cameras=(), settle="wait")
