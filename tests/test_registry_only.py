"""Tasks come from the task registry only: no config can make SoftMimicGen import and call a ``module:Callable``."""

from __future__ import annotations

import sys
from importlib.metadata import EntryPoint

import pytest
from softmimicgen.sim import registry
from softmimicgen.sim.envs import SoftMimicGenGymEnv, make_task_env

#: a module whose import would prove that code from a config ran
CANARY = "softmimicgen_test_canary_module"


@pytest.fixture
def canary(tmp_path, monkeypatch):
    """An importable module that records being imported and called (it must never be)."""
    (tmp_path / f"{CANARY}.py").write_text(
        "import builtins\nbuiltins.SOFTMIMICGEN_CANARY = 'imported'\n"
        "def Evil(**kw):\n    builtins.SOFTMIMICGEN_CANARY = 'called'\n    raise SystemExit('ran code from a config')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield f"{CANARY}:Evil"
    sys.modules.pop(CANARY, None)
    import builtins

    assert not hasattr(builtins, "SOFTMIMICGEN_CANARY"), "a module:Callable task string was imported"


@pytest.mark.parametrize("spelling", ["{}", "os:system", "softmimicgen.sim.tasks.toy_reach:ToyReachTask"])
def test_module_callable_task_is_refused(canary, spelling):
    task = canary if spelling == "{}" else spelling
    for build in (lambda: registry.make_task(task), lambda: make_task_env(task),
                  lambda: SoftMimicGenGymEnv(task, task_kwargs={"command": "true"})):
        with pytest.raises(ValueError, match="registry only"):
            build()


def test_lerobot_env_config_refuses_module_callable(canary):
    """The path a downloaded ``train_config.json`` takes: lerobot builds the env config from ``--env.task``."""
    from lerobot.envs.factory import make_env_config

    import softmimicgen.lerobot_plugin  # noqa: F401 - registers "softmimicgen"

    with pytest.raises(ValueError, match="registry only"):
        make_env_config("softmimicgen", task=canary, task_kwargs={})


def test_registered_names_still_work():
    env = make_task_env("toy_reach")
    assert env.name == "toy_reach" and "toy_reach" in registry.known_tasks()
    with pytest.raises(ValueError, match="unknown task 'no_such_task'"):
        registry.make_task("no_such_task")


def test_third_party_task_by_import_and_by_entry_point(monkeypatch):
    from softmimicgen.sim.tasks.toy_reach import ToyReachTask

    @registry.register_task("third_party_reach")
    class ThirdParty(ToyReachTask):
        name = "third_party_reach"

    try:
        assert isinstance(make_task_env("third_party_reach"), ThirdParty)
    finally:
        registry._REGISTRY.pop("third_party_reach")
    # an installed package's entry point in the documented group, loaded by name only
    ep = EntryPoint(name="plugin_reach", value="softmimicgen.sim.tasks.toy_reach:ToyReachTask",
                    group=registry.ENTRY_POINT_GROUP)
    monkeypatch.setattr(registry, "entry_points", lambda group: [ep] if group == registry.ENTRY_POINT_GROUP else [])
    try:
        assert "plugin_reach" in registry.known_tasks()
        assert isinstance(registry.make_task("plugin_reach"), ToyReachTask)
    finally:
        registry._REGISTRY.pop("plugin_reach", None)
