"""The generator's fail-fast hook: ``env.early_failure(current)`` stops an attempt the step it returns a reason."""

from __future__ import annotations

import numpy as np
import pytest
from softmimicgen.sim.registry import make_task

from softmimicgen.generator import TASK_FAILURE, GenerationConfig, run_attempt
from softmimicgen.recording import record_source
from softmimicgen.source import load_source


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    root = tmp_path_factory.mktemp("early") / "toy_src"
    record_source("toy_reach", root, num_demos=1, seed=0, cameras=False, show_progress=False)
    env = make_task("toy_reach", cameras=())
    return env, load_source(root, "toy_reach", env.task_spec)


class _Hook:
    """``early_failure`` that records its calls and gives up at control step ``at`` (never when None)."""

    def __init__(self, env, at: int | None) -> None:
        self.env, self.at, self.calls = env, at, []

    def __call__(self, current: dict[str, str | None]) -> str | None:
        self.calls.append(dict(current))
        return "gave_up" if self.at is not None and len(self.calls) >= self.at else None


def test_hook_stops_the_attempt_at_once(toy, monkeypatch):
    env, lib = toy
    cfg = GenerationConfig(task="toy_reach", cameras=False)
    full = run_attempt(env, lib, cfg, 0)
    assert full.success and full.num_steps > 8
    hook = _Hook(env, at=5)
    monkeypatch.setattr(env, "early_failure", hook, raising=False)
    res = run_attempt(env, lib, cfg, 0)
    assert not res.success
    assert (res.failure_reason, res.failure_detail, res.failure_subtask) == (TASK_FAILURE, "gave_up", "arm/reach")
    assert res.num_steps == 5 and len(res.frames) == 5  # stopped right after the fifth step
    assert hook.calls[0] == {"arm": "reach"}  # arm -> the subtask it executes


def test_hook_returning_none_changes_nothing(toy, monkeypatch):
    env, lib = toy
    cfg = GenerationConfig(task="toy_reach", cameras=False)
    plain = run_attempt(env, lib, cfg, 1)
    hook = _Hook(env, at=None)
    monkeypatch.setattr(env, "early_failure", hook, raising=False)
    hooked = run_attempt(env, lib, cfg, 1)
    assert hooked.success == plain.success and hooked.num_steps == plain.num_steps
    assert len(hook.calls) == plain.num_steps  # called once per control step, settle steps included
    np.testing.assert_array_equal(np.stack([f["action"] for f in hooked.frames]),
                                  np.stack([f["action"] for f in plain.frames]))


def test_composed_task_default_is_none():
    from softmimicgen.sim.task import ComposedTaskEnv

    assert ComposedTaskEnv.early_failure.__doc__ and ComposedTaskEnv.early_failure(object(), {"arm": None}) is None
