"""``--grasp_mode``: which tasks have which modes, the source's mode is stored and reused by ``generate``, a different
mode is refused before anything is written, and a pinch-mode rope source generates in pinch mode."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from softmimicgen.cli import main
from softmimicgen.config import ConfigError, GenerationConfig, grasp_mode_kwargs, resolve_grasp_mode, task_grasp_modes
from softmimicgen.datasets import read_sidecar
from softmimicgen.source import source_grasp_mode


@pytest.mark.parametrize("task", ["franka_rope", "franka_towel", "franka_jenga", "franka_cube_stack"])
def test_franka_tasks_have_both_modes(task):
    modes, default = task_grasp_modes(task)
    assert modes == ("attach", "pinch") and default in modes
    assert grasp_mode_kwargs(task, "pinch") == {"grasp_mode": "pinch"}
    assert grasp_mode_kwargs(task, None) == {}


def test_rope_and_cube_keep_their_default_modes():
    assert task_grasp_modes("franka_rope")[1] == "attach" and task_grasp_modes("franka_cube_stack")[1] == "pinch"


def test_a_task_without_modes_takes_only_its_own():
    assert task_grasp_modes("toy_reach") == (("attach",), "attach")
    assert grasp_mode_kwargs("toy_reach", "attach") == {}  # its constructor takes no grasp_mode
    with pytest.raises(ConfigError, match="task 'toy_reach' has no such grasp mode"):
        grasp_mode_kwargs("toy_reach", "pinch")


def test_resolve_takes_the_sources_mode_and_refuses_another():
    cfg = GenerationConfig(task="franka_rope")
    assert resolve_grasp_mode(cfg, "pinch").grasp_mode == "pinch"
    assert resolve_grasp_mode(cfg, None).grasp_mode == "attach"  # an old source: recorded with the task default
    assert resolve_grasp_mode(GenerationConfig(task="franka_cube_stack"), None).grasp_mode == "pinch"
    explicit = GenerationConfig(task="franka_rope", grasp_mode="pinch")
    assert resolve_grasp_mode(explicit, "pinch") == resolve_grasp_mode(cfg, "pinch")  # same settings, same hash
    with pytest.raises(ConfigError, match="--grasp_mode=pinch: src was recorded with grasp_mode=attach"):
        resolve_grasp_mode(explicit, "attach", "src")
    assert resolve_grasp_mode(GenerationConfig(task="toy_reach"), "attach").grasp_mode is None
    with pytest.raises(ConfigError, match="--grasp_mode must be one of attach, pinch"):
        GenerationConfig(grasp_mode="glue")


def test_source_grasp_mode_reads_the_sidecar():
    assert source_grasp_mode({"grasp_mode": "pinch", "scene": {"grasp_mode": "attach"}}) == "pinch"
    assert source_grasp_mode({"scene": {"grasp_mode": "pinch"}}) == "pinch"
    assert source_grasp_mode({"task": "x"}) is None


def _snapshot(root: Path) -> list[tuple[str, int]]:
    return sorted((str(p.relative_to(root)), p.stat().st_mtime_ns) for p in root.rglob("*"))


@pytest.fixture(scope="module")
def pinch_rope_source(tmp_path_factory):
    from softmimicgen.sim.robots.panda import panda_available

    if not panda_available():
        pytest.skip("Franka Panda model not found (set MENAGERIE_ROOT)")
    root = tmp_path_factory.mktemp("grasp")
    assert main(["record-source", "--task=franka_rope", f"--output={root}/src", "--num_demos=1", "--seed=0",
                 "--cameras=false", "--grasp_mode=pinch"]) == 0
    return root


def test_record_source_stores_the_mode(pinch_rope_source):
    side = read_sidecar(pinch_rope_source / "src")
    assert side["grasp_mode"] == "pinch" and side["scene"]["grasp_mode"] == "pinch"


def test_generate_with_another_mode_is_refused_and_writes_nothing(pinch_rope_source, capsys):
    before = _snapshot(pinch_rope_source)
    status = main(["generate", "--task=franka_rope", f"--source={pinch_rope_source}/src",
                   f"--output={pinch_rope_source}/gen", "--grasp_mode=attach", "--cameras=false", "--workers=0"])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert status == 2 and len(err) == 1, err
    assert "--grasp_mode=attach" in err[0] and "recorded with grasp_mode=pinch" in err[0]
    assert _snapshot(pinch_rope_source) == before


def test_generate_defaults_to_the_sources_mode(pinch_rope_source, capsys):
    out = pinch_rope_source / "gen"
    status = main(["generate", "--task=franka_rope", f"--source={pinch_rope_source}/src", f"--output={out}",
                   "--cameras=false", "--workers=0", "--num_demos=1", "--max_attempts=1", "--distribution=source"])
    capsys.readouterr()
    assert status in (0, 1, 3)  # one attempt: success is not the point here, the mode is
    where = out if out.exists() else Path(f"{out}.work")
    sidecars = [where / "meta" / "softmimicgen.json"] if out.exists() else list(where.rglob("softmimicgen.json"))
    assert sidecars, "no dataset or shard was written"
    for path in sidecars:
        side = json.loads(path.read_text())
        assert side["scene"]["grasp_mode"] == "pinch"  # the env was built in pinch mode
        assert side["config"]["grasp_mode"] == "pinch"  # and the provenance config says so
