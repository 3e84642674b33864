"""The G1 humanoid tasks' parts: the plush teddy mesh and its interpolation, the basket, hand synergies and their
closure, hands-only collision, attach-on-close driven by the hand's command closure, the towel crumple folds and the
covered-area measure. The task contract (build, resets, demo success, datasets) is ``tests/test_task_contract.py``."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from softmimicgen.sim.objects.plush import Plush, PlushConfig, star_mesh
from softmimicgen.sim.robots.panda import MenagerieModelMissing
from softmimicgen.sim.tasks.g1_towel_unfold import covered_area, grid_fold, grid_triangles


def test_star_mesh_is_closed_and_star_shaped():
    points, tets = star_mesh(PlushConfig().parts, 2)
    assert points.shape == (163, 3) and tets.shape == (320, 4)
    assert np.all(tets[:, 0] == 162) and np.allclose(points[162], 0.0)
    # every surface triangle is used once and every edge by exactly two triangles (a closed surface)
    edges: dict[tuple[int, int], int] = {}
    for _, a, b, c in tets:
        for e in ((a, b), (b, c), (c, a)):
            key = (min(e), max(e))
            edges[key] = edges.get(key, 0) + 1
    assert set(edges.values()) == {2}
    # positive volumes: the triangles wind outwards as seen from the centre
    vol = np.einsum("ij,ij->i", points[tets[:, 1]], np.cross(points[tets[:, 2]], points[tets[:, 3]]))
    assert np.all(vol > 0)
    lengths = points.max(axis=0) - points.min(axis=0)
    assert 0.15 < lengths[0] < 0.20 and lengths[2] == pytest.approx(0.06, abs=1e-3)  # legs-to-head, thickness


@pytest.fixture(scope="module")
def plush_scene():
    plush = Plush("teddy")
    xml = f'<mujoco><option integrator="discrete"/><worldbody>{plush.mjcf()}</worldbody></mujoco>'
    model = mujoco.MjModel.from_xml_string(xml)
    plush.bind(model)
    return plush, model, mujoco.MjData(model)


def test_plush_nodes_weights_and_posture(plush_scene):
    plush, model, data = plush_scene
    assert plush.grasp_targets() == plush.node_names and len(plush.node_names) == 4 * 3 * 2
    nodes = plush.posed_nodes(np.array([0.1, -0.1]), yaw=0.7, roll=0.3, head_bend=0.4, leg_bend=-0.3, head_tilt=0.1)
    plush.set_node_positions(data, nodes)
    mujoco.mj_forward(model, data)
    assert np.allclose(plush.node_positions(data), nodes, atol=1e-9)
    verts = plush.vertices_for(nodes)
    assert np.allclose(data.flexvert_xpos[plush._vadr:plush._vadr + len(verts)], verts, atol=1e-9)
    assert verts[:, 2].min() == pytest.approx(plush.config.radius + 0.001, abs=1e-9)  # lying on the table
    assert np.allclose(plush.nodes(data), verts[:-1]) and plush.nodes(data).shape == (162, 3)
    # the frame's x axis runs from the legs to the head: the yaw (the head bends it a little)
    x = plush.pose(data)[:3, 0]
    assert abs(np.arctan2(x[1], x[0]) - 0.7) < 0.25


def test_basket_inside_and_above():
    from softmimicgen.sim.objects.basket import Basket, BasketConfig

    basket = Basket("basket", BasketConfig(center=(0.1, 0.2), inner=(0.1, 0.1), height=0.05))
    model = mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{basket.mjcf()}</worldbody></mujoco>")
    basket.bind(model)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert basket.contains(data, np.array([0.12, 0.18, 0.02]))
    assert not basket.contains(data, np.array([0.16, 0.2, 0.02]))  # beyond the inner wall
    assert not basket.contains(data, np.array([0.1, 0.2, 0.07]))  # above the rim
    assert basket.above(data, np.array([0.1, 0.2, 0.09]), clearance=0.03)
    assert not basket.above(data, np.array([0.1, 0.2, 0.07]), clearance=0.03)
    assert basket.nodes(data).shape == (12, 3) and np.allclose(basket.pose(data)[:3, 3], [0.1, 0.2, 0.0])


def test_grid_folds_are_isometric_and_cover_less():
    n, sp = 10, 0.02
    ix, iy = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    u, v, lift = ix.ravel(), iy.ravel(), np.zeros(n * n)
    tris = grid_triangles(n)
    edges = {tuple(sorted(e)) for t in tris for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
    edges = np.array(sorted(edges))

    def planar(u, v, lift):
        return np.stack([u * sp, v * sp, lift], axis=1)

    flat = planar(u, v, lift)
    rest = np.linalg.norm(flat[edges[:, 0], :2] - flat[edges[:, 1], :2], axis=1)
    assert covered_area(flat, tris, cell=0.002) == pytest.approx((sp * (n - 1)) ** 2, rel=0.05)
    axis_edges = np.isclose(rest, sp)
    for kind, where, cut, exact in (("x", 5, 1.0, True), ("corner", (9, 0), 4.0, True), ("corner", (0, 9), 2.0, True),
                                    ("corner", (0, 0), 3.0, False), ("corner", (9, 9), 3.0, False)):
        fu, fv, fl = grid_fold(u, v, lift, kind, where, cut, count=n)
        folded = planar(fu, fv, fl)
        length = np.linalg.norm(folded[edges[:, 0], :2] - folded[edges[:, 1], :2], axis=1)
        assert np.allclose(length[axis_edges], rest[axis_edges]), (kind, where)  # grid edges always keep length
        # triangle diagonals keep theirs too when the crease runs along them; across them they fold onto themselves
        assert np.allclose(length, rest) == exact, (kind, where)
        assert fl.max() > 0 and covered_area(folded, tris, cell=0.002) < 0.99 * covered_area(flat, tris, cell=0.002)


def _g1_or_skip():
    try:
        from softmimicgen.sim.robots.g1 import load_g1_spec

        load_g1_spec()
    except MenagerieModelMissing as e:
        pytest.skip(f"G1 model missing ({e})")


def test_hand_synergies_and_closure():
    _g1_or_skip()
    from softmimicgen.sim.robots.binding import _between
    from softmimicgen.sim.robots.g1 import g1_hand, hand_synergy

    for side in ("left", "right"):
        hand = g1_hand(side)
        assert np.allclose(hand_synergy(side, "open"), hand.open)
        assert np.allclose(hand_synergy(side, "power"), hand.closed)
        assert _between(hand_synergy(side, "open"), hand.open, hand.closed) == 0.0
        assert _between(hand_synergy(side, "power"), hand.open, hand.closed) == 1.0
        assert _between(hand_synergy(side, "pinch"), hand.open, hand.closed) == pytest.approx(0.75)
        assert _between(hand_synergy(side, "power", 0.4), hand.open, hand.closed) == pytest.approx(0.4)
    # the right hand mirrors the left hand's finger joints (all but thumb_0)
    assert np.allclose(hand_synergy("right", "pinch")[1:], -hand_synergy("left", "pinch")[1:])
    with pytest.raises(ValueError, match="unknown synergy"):
        hand_synergy("left", "fist")


def test_only_the_hands_collide():
    _g1_or_skip()
    from softmimicgen.sim.robots.g1 import prepare_g1_spec

    hands = prepare_g1_spec("attach", collision="hands").compile()
    full = prepare_g1_spec("attach", collision="all").compile()
    colliding = [hands.body(hands.geom_bodyid[g]).name for g in range(hands.ngeom) if hands.geom_contype[g]]
    assert colliding and all("_hand_" in b or b.endswith("_wrist_yaw_link") for b in colliding)
    assert sum(1 for g in range(full.ngeom) if full.geom_contype[g]) > len(colliding)
    with pytest.raises(ValueError, match="collision"):
        prepare_g1_spec("attach", collision="none")


def test_teddy_attach_follows_the_hand_closure():
    """Attach-on-close in g1_teddy is driven by the hand's command closure: nothing at 0.45, the teddy at 0.55 (the
    close threshold 0.5), released at the open threshold 0.3."""
    _g1_or_skip()
    from softmimicgen.sim.registry import make_task
    from softmimicgen.sim.robots.g1 import hand_synergy
    from softmimicgen.sim.tasks.g1_teddy import ATTACH_CLOSE, ATTACH_OPEN, _palm_down

    env = make_task("g1_teddy", cameras=())
    env.reset(0, "source")
    assert env.metadata()["grasp"]["close_threshold"] == ATTACH_CLOSE == 0.5
    grasp = env.grasp_point()
    left = env.eef_pose("left")
    for _ in range(40):  # bring the palm site to the grasp point, hand open
        env.step(env.target_to_action({"left": left, "right": _palm_down(grasp)},
                                      {"left": hand_synergy("left", "open"), "right": hand_synergy("right", "open")}))
    assert np.linalg.norm(env.eef_pose("right")[:3, 3] - grasp) < 0.01
    for amount, attached in ((0.45, False), (0.55, True), (0.35, True), (0.25, False)):
        cmd = hand_synergy("right", "power", amount)
        assert env.command_closure("right", cmd) == pytest.approx(amount)
        env.step(env.target_to_action({"left": left, "right": _palm_down(grasp)},
                                      {"left": hand_synergy("left", "open"), "right": cmd}))
        assert (env.attached_body("right") is not None) == attached, amount
    assert ATTACH_OPEN == 0.3
