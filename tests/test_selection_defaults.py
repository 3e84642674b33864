"""Source selection defaults: the paper's rule (lowest registration cost, k = 1); top-k random stays a flag; the
``mimicgen`` mode keeps MimicGen's own default (nearest object pose, uniform among the 3 nearest)."""

from __future__ import annotations

import numpy as np
from softmimicgen.sim.registry import known_tasks, task_class
from softmimicgen.sim.spec import SubtaskSpec

from softmimicgen.cli import parse_generate
from softmimicgen.config import MIMICGEN_SELECTION_K, GenerationConfig
from softmimicgen.selection import Candidate, select

SPEC = SubtaskSpec(name="grasp", object_ref="obj", term_signal="grasped")


def test_spec_and_config_default_to_the_lowest_cost():
    assert (SPEC.selection_strategy, SPEC.selection_k) == ("registration_cost", 1)
    for mode in ("soft", "soft-rpm"):
        spec = GenerationConfig(mode=mode).subtask(SPEC)
        assert (spec.selection_strategy, spec.selection_k) == ("registration_cost", 1)


def test_every_registered_task_selects_by_lowest_cost():
    for name in known_tasks():
        spec = task_class(name).task_spec
        for arm in spec.arms:
            for sub in spec.subtasks(arm):
                got = GenerationConfig(task=name).subtask(sub)
                assert got.selection_k == 1, (name, sub.name)


def test_top_k_is_a_flag_and_mimicgen_keeps_its_own_default():
    cfg, _ = parse_generate(["--source=s", "--output=o", "--selection_k=3"])
    assert cfg.generation().subtask(SPEC).selection_k == 3
    mg = GenerationConfig(mode="mimicgen").subtask(SPEC)
    assert (mg.selection_strategy, mg.selection_k) == ("nearest_object", MIMICGEN_SELECTION_K) == ("nearest_object", 3)
    assert GenerationConfig(mode="mimicgen", selection_k=1).subtask(SPEC).selection_k == 1
    assert GenerationConfig(mode="mimicgen", selection_strategy="random").subtask(SPEC).selection_k == 1


def test_k1_always_takes_the_argmin_and_k3_spreads():
    cands = [Candidate(0, 2.0, 0.3), Candidate(1, 0.5, 0.2), Candidate(2, 1.0, 0.1), Candidate(3, 9.0, 0.0)]
    rng = np.random.default_rng(3)
    assert {select("registration_cost", cands, SPEC.selection_k, rng) for _ in range(50)} == {1}
    assert {select("registration_cost", cands, 3, rng) for _ in range(200)} == {0, 1, 2}
