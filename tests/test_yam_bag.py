"""``yam_bag``: the bag shell and banana, what counts as success, and the Sequential constraint in generated data.

The task contract (``tests/test_task_contract.py -k yam_bag``) already checks determinism, save/restore, the scripted
demo's success in D and recording. Here: the bag's mesh and pins, that a collapsed bag stays closed to a banana the
left arm drops without the right arm opening it (a failure named ``bag_not_opened``), and that in every generated
episode the left arm's placing starts only after the right arm's opening ended (read back from the dataset).
"""

import json

import numpy as np
import pytest
from softmimicgen.sim.objects.bag import Bag, BagConfig, wall_mesh
from softmimicgen.sim.registry import make_task
from softmimicgen.sim.robots.yam import yam_available
from softmimicgen.sim.tasks.yam_bag import OPEN_WIDTH

from softmimicgen.config import GenerationConfig
from softmimicgen.datasets import read_provenance
from softmimicgen.recording import record_source
from softmimicgen.run import RunConfig, generate, work_dir
from softmimicgen.source import load_episodes

needs_yam = pytest.mark.skipif(not yam_available(), reason="i2rt_yam model not available (set MENAGERIE_ROOT)")
TASK = "yam_bag"


def test_bag_mesh_pins_and_grasp_targets():
    c = BagConfig()
    verts, tris = wall_mesh(c)
    n = c.perimeter
    assert verts.shape == (c.rows * n, 3) and tris.shape == (2 * n * (c.rows - 1), 3)
    # every triangle joins neighbours: no edge longer than a grid diagonal
    spacing = max(c.length / c.nx, c.width / c.ny, c.height / (c.rows - 1))
    edges = np.concatenate([verts[tris[:, i]] - verts[tris[:, (i + 1) % 3]] for i in range(3)])
    assert np.linalg.norm(edges, axis=1).max() <= np.sqrt(2) * spacing + 1e-9
    bag = Bag("bag", c)
    assert len(bag.pinned) == n + c.nx + 1 and len(bag.free) == c.rows * n - len(bag.pinned)
    assert np.allclose(verts[bag.pinned[:n], 2], c.floor_z)  # the bottom row is pinned to the base
    assert np.allclose(verts[bag.near_rim_mid], (0.0, -c.width / 2, c.rim_z))
    assert np.allclose(verts[bag.far_rim_mid], (0.0, c.width / 2, c.rim_z))
    targets = bag.grasp_targets()
    assert len(targets) == n - (c.nx + 1) and bag.vertex_body(bag.near_rim_mid) in targets
    assert bag.vertex_body(bag.far_rim_mid) not in targets  # the reinforced far rim is pinned


@pytest.fixture(scope="module")
def env():
    if not yam_available():
        pytest.skip("i2rt_yam model not available (set MENAGERIE_ROOT)")
    return make_task(TASK, cameras=())


@needs_yam
def test_collapsed_bag_at_rest_and_a_banana_dropped_on_it_fails(env):
    env.reset(0, "source")
    c = env.bag.config
    nodes = env.bag.nodes(env.data)
    assert nodes[:, 2].min() > -0.002, "the shell must not pass through the table"
    assert env.bag.mouth_width(env.data) < 0.6 * c.width and env.bag.near_rim_height(env.data) < 0.5 * c.height
    assert env.bag.vertex_speed(env.data) < 0.01 and env.bag.tilt(env.data) < 0.05
    assert not any(env.subtask_signals().values())
    # the scripted demo with the right gripper never closing: the left arm drops the banana onto the folded wall
    demo = env.make_demonstrator(0)
    while (action := demo(env)) is not None:
        targets, commands = env.action_to_target(action)
        commands["right"] = 0.0
        env.step(env.target_to_action(targets, commands))
    assert env.bag.mouth_width(env.data) < OPEN_WIDTH * c.width
    assert not env.banana_in_bag() and env.failure_reason() == "bag_not_opened"
    # the banana lies over the floor, but on the outer side of the collapsed near wall
    centre = env.banana.centre(env.data)
    assert env.bag.contains(env.data, centre) and not env.bag.inside_near_wall(env.data, centre)
    # the "was open" latch is part of the saved state
    state = env.get_state()
    env._was_open = True
    env.set_state(state)
    assert env.failure_reason() == "bag_not_opened"


@needs_yam
def test_half_closed_target_shapes_settle(env):
    widths = []
    for seed in range(3):
        env.reset(seed, "target")
        assert env.bag.vertex_speed(env.data) < 0.02
        widths.append(env.bag.mouth_width(env.data))
    assert max(widths) < OPEN_WIDTH * env.bag.config.width  # D' starts closed or half closed, never open


@needs_yam
def test_sequential_constraint_holds_in_every_generated_episode(tmp_path):
    """Generate on D' with one source demo; from the dataset's provenance and signals (and the shard records' step
    counts): ``left/place_banana`` starts only after ``right/open_bag`` ended, the bag is open before the left hand
    comes over it, and the waiting left arm holds still."""
    source = tmp_path / "src"
    record_source(TASK, source, num_demos=1, seed=0, cameras=False, show_progress=False)
    _, (src,) = load_episodes(source, TASK)
    assert np.flatnonzero(src.signals["bag_open"])[0] <= np.flatnonzero(src.signals["left_ready"])[0]
    out = tmp_path / "gen"
    stats = generate(RunConfig(str(source), str(out), GenerationConfig(task=TASK, cameras=False), num_demos=2,
                               max_attempts=3, workers=0, shard_size=3, show_progress=False, keep_work=True))
    assert stats["num_success"] == 2
    records = {r["attempt"]: r for shard in sorted((work_dir(out) / "shards").glob("*.json"))
               for r in json.loads(shard.read_text())["attempts"]}
    _, episodes = load_episodes(out, TASK)
    c = BagConfig()
    provenance = read_provenance(out)
    assert len(provenance) == len(episodes) == 2
    for prov, ep in zip(provenance, episodes, strict=True):
        rec = records[prov["attempt"]]
        assert rec["success"]
        order = prov["subtasks"]
        assert order.index("right/open_bag") < order.index("left/place_banana") < order.index("right/release_rim")
        assert prov["registrations"][order.index("right/grasp_rim")] == "tps"
        assert prov["registrations"][order.index("left/grasp_banana")] == "rigid"
        steps = {s["name"]: s for s in rec["subtasks"]}
        assert steps["place_banana"]["start_step"] >= steps["open_bag"]["end_step"] > 0
        assert steps["release_rim"]["start_step"] >= steps["place_banana"]["end_step"]
        # the waiting left arm held its target still between its grasp and its placing
        held = ep.target_poses["left"][steps["grasp_banana"]["end_step"]:steps["place_banana"]["start_step"]]
        assert np.allclose(held, held[:1])
        # signals: the bag was open before the left target first came over the bag floor
        opened = np.flatnonzero(ep.signals["bag_open"])
        bag = ep.object_poses["bag"]
        local = np.einsum("tji,tj->ti", bag[:, :3, :3], ep.target_poses["left"][:, :3, 3] - bag[:, :3, 3])
        over = np.flatnonzero((np.abs(local[:, 0]) <= c.length / 2) & (np.abs(local[:, 1]) <= c.width / 2))
        assert len(opened) and len(over) and opened[0] <= over[0]
        assert over[0] >= steps["place_banana"]["start_step"]
