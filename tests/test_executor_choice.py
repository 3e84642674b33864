"""``generate --executor`` / ``--ray_address`` are checked before any work, with or without Ray installed; the
local executor stays the default."""

from __future__ import annotations

import importlib.util

import pytest
from _toy_data import toy_source

from softmimicgen import cli
from softmimicgen.config import GenerateConfig
from softmimicgen.executors import InlineExecutor, make_executor


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return toy_source(tmp_path_factory.mktemp("exec_src") / "src")


def _generate(source, out, *flags):
    return cli.main(["generate", "--task=toy_reach", f"--source={source}", f"--output={out}", "--workers=0", *flags])


def test_bad_executor_flags_are_one_line_and_touch_nothing(source, tmp_path, capsys, monkeypatch):
    out = tmp_path / "never"
    assert _generate(source, out, "--executor=dask") == 2
    assert "--executor must be one of local, ray" in capsys.readouterr().err
    assert _generate(source, out, "--ray_address=ray://head:10001") == 2
    assert "--ray_address needs --executor=ray" in capsys.readouterr().err
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real_find_spec(name,
                                                                                                               *a))
    assert _generate(source, out, "--executor=ray") == 2
    assert "pip install 'softmimicgen[ray]'" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "never.work").exists()


def test_local_is_the_default():
    cfg = GenerateConfig(source="s", output="o")
    assert cfg.executor == "local" and cfg.ray_address is None
    assert isinstance(make_executor(0), InlineExecutor)
    with pytest.raises(ValueError, match="--executor"):
        make_executor(1, "slurm")
