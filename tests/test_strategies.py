"""Registration strategies: the registry, the rule mode + subtask spec -> strategy, and what each one computes."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from softmimicgen.sim.spec import SubtaskSpec

from softmimicgen.config import GenerationConfig
from softmimicgen.generator import Registrar
from softmimicgen.registration import (
    REGISTRATIONS,
    RegistrationStrategy,
    RigidWarp,
    SourceState,
    make_registration,
    register_registration,
    strategy_name,
)
from softmimicgen.trajectory import pose_distance


def _pose(yaw: float, xyz) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
    out[:3, 3] = xyz
    return out


def _grid(n: int = 4, size: float = 0.2) -> np.ndarray:
    u = np.linspace(0.0, size, n)
    x, y = np.meshgrid(u, u)
    return np.stack([x.ravel() + 0.4, y.ravel() - 0.1, np.full(n * n, 0.02)], axis=1)


def test_mode_rule_soft_flag_and_explicit_override():
    assert strategy_name("soft", soft=True) == "tps"
    assert strategy_name("soft", soft=False) == "rigid"  # a rigid object in a deformable task
    assert strategy_name("soft-rpm", soft=True) == "tps_rpm"
    assert strategy_name("soft-rpm", soft=False) == "rigid"
    assert strategy_name("mimicgen", soft=True) == "rigid"
    assert strategy_name("soft", soft=False, explicit="tps") == "tps"  # the spec's choice wins in the soft modes
    assert strategy_name("soft-rpm", soft=True, explicit="tps") == "tps"
    assert strategy_name("mimicgen", soft=True, explicit="tps") == "rigid"  # the baseline stays rigid
    with pytest.raises(ValueError, match="unknown registration 'spline'"):
        strategy_name("soft", soft=True, explicit="spline")
    with pytest.raises(ValueError, match="unknown mode"):
        strategy_name("rigid", soft=True)
    assert {"tps", "tps_rpm", "rigid"} <= set(REGISTRATIONS)


def test_registrar_chooses_per_subtask_and_keeps_one_instance_per_strategy():
    rope, cube = SubtaskSpec("grasp", "rope"), SubtaskSpec("grasp", "cube", soft=False)
    reg = Registrar(GenerationConfig(mode="soft"))
    assert isinstance(reg.strategy(rope), type(make_registration("tps")))
    assert reg.name(cube) == "rigid"
    assert reg.strategy(rope) is reg.strategy(SubtaskSpec("place", "rope"))  # the TPS cache is shared
    rpm = Registrar(GenerationConfig(mode="soft-rpm", rpm_points=50))
    assert rpm.name(rope) == "tps_rpm" and rpm.strategy(rope).num_points == 50
    assert rpm.strategy(rope).settings["n_iter"] == GenerationConfig().registration.rpm.n_iter


def test_rigid_strategy_is_the_object_frame_transform():
    src_pose, now_pose = _pose(0.2, [0.5, 0.0, 0.02]), _pose(-0.3, [0.6, 0.1, 0.02])
    source = SourceState(0, "cube", 5, _grid(), src_pose)
    warp, cost = make_registration("rigid").register(source, {"pose": now_pose})
    assert isinstance(warp, RigidWarp)
    np.testing.assert_allclose(warp.matrix, now_pose @ np.linalg.inv(src_pose), atol=1e-12)
    point_on_object = src_pose @ np.array([0.03, -0.01, 0.02, 1.0])
    np.testing.assert_allclose(warp(point_on_object[:3]), (now_pose @ np.linalg.inv(src_pose) @ point_on_object)[:3])
    assert cost == pytest.approx(pose_distance(src_pose, now_pose))


def test_tps_strategy_fits_nodes_and_caches_the_factorisation():
    strat = make_registration("tps")
    nodes = _grid()
    source = SourceState(3, "towel", 10, nodes, np.eye(4))
    warp, cost = strat.register(source, {"nodes": nodes})
    assert cost < 1e-12
    np.testing.assert_allclose(warp(nodes), nodes, atol=1e-9)
    solver = strat._solvers[source.key]
    bent = nodes + np.stack([np.zeros(len(nodes)), np.zeros(len(nodes)), 0.3 * (nodes[:, 0] - 0.4) ** 2], axis=1)
    warp2, cost2 = strat.register(SourceState(3, "towel", 10, nodes, np.eye(4)), {"nodes": bent})
    assert strat._solvers[source.key] is solver and len(strat._solvers) == 1  # same source start: no new solver
    assert cost2 > cost
    np.testing.assert_allclose(warp2(nodes), bent, atol=2e-3)


def test_tps_rpm_strategy_observes_a_cloud():
    class Env:
        def object_point_cloud(self, name, rng, num_points):
            return rng.normal(size=(num_points, 3))

    obs = make_registration("tps_rpm", num_points=17).observe(Env(), "towel", np.random.default_rng(0))
    assert obs["cloud"].shape == (17, 3)


def test_a_new_strategy_is_reachable_from_the_spec_by_name():
    @register_registration("identity_test")
    class Identity(RegistrationStrategy):
        def observe(self, env, object_name, rng):
            return {}

        def register(self, source, observation):
            return RigidWarp(np.eye(3), np.zeros(3)), 0.0

    try:
        reg = Registrar(GenerationConfig(mode="soft"))
        spec = SubtaskSpec("grasp", "rope", registration="identity_test")
        assert isinstance(reg.strategy(spec), Identity) and Identity.name == "identity_test"
    finally:
        REGISTRATIONS.pop("identity_test")
    with pytest.raises(ValueError, match="unknown registration 'identity_test'"):
        make_registration("identity_test")
