"""recipes/table1_cpu_rope.py: the commands it runs for Table 2 (no simulation, no training)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "table1_cpu_rope.py"


@pytest.fixture(scope="module")
def recipe():
    spec = importlib.util.spec_from_file_location("table1_cpu_rope", RECIPE)
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(RECIPE.parent))
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def calls(recipe, monkeypatch):
    seen: dict[str, list] = {"cli": [], "table1": [], "table2": []}
    monkeypatch.setattr(recipe, "cli", lambda *a: seen["cli"].append(list(a)))
    monkeypatch.setattr(recipe.table1, "main", lambda argv: seen["table1"].append(argv))
    monkeypatch.setattr(recipe.table2, "main", lambda argv: seen["table2"].append(argv))
    return seen


def _flag(argv: list[str], name: str) -> list[str]:
    i = argv.index(name)
    j = next((k for k in range(i + 1, len(argv)) if argv[k].startswith("--")), len(argv))
    return argv[i + 1:j]


def test_table2_demos_generates_the_larger_set_and_reuses_cells(recipe, calls, tmp_path):
    for cell in ("table1_rope/generated/bc_rnn_gmm", "table2_rope/n50"):
        (tmp_path / cell).mkdir(parents=True)
        (tmp_path / cell / "results.json").write_text("{}")
    (tmp_path / "rope_source").mkdir()
    recipe.main(["--out", str(tmp_path), "--skip-table1", "--table2", "50", "100", "500", "--table2-demos", "500",
                 "--resume"])
    # only the 500-demo set is generated (same flags as the 200-demo one), nothing for Table 1
    (gen,) = calls["cli"]
    assert gen[0] == "generate" and f"--output={tmp_path / 'rope_gen500'}" in gen
    assert {"--num_demos=500", "--max_attempts=1500", "--workers=1", "--seed=0", "--cameras=false"} <= set(gen)
    assert calls["table1"] == []
    (argv,) = calls["table2"]
    assert _flag(argv, "--generated") == [str(tmp_path / "rope_gen500")]
    assert _flag(argv, "--subsets") == ["50", "100", "500"]
    # the Table 1 run is the 200 cell, the finished 50 cell is reused, 100 / 500 are trained
    assert _flag(argv, "--include") == [f"200={tmp_path / 'table1_rope/generated/bc_rnn_gmm'}",
                                        f"50={tmp_path / 'table2_rope/n50'}"]
    assert _flag(argv, "--steps") == ["20000"] and "rnn_hidden_dim=128" in argv


def test_without_resume_every_subset_is_trained(recipe, calls, tmp_path):
    for d in ("rope_source", "rope_gen200", "table2_rope/n50"):
        (tmp_path / d).mkdir(parents=True)
    (tmp_path / "table2_rope/n50/results.json").write_text("{}")
    recipe.main(["--out", str(tmp_path), "--skip-table1", "--table2", "50", "100"])
    assert calls["cli"] == []
    (argv,) = calls["table2"]
    assert _flag(argv, "--generated") == [str(tmp_path / "rope_gen200")] and _flag(argv, "--include") == []


@pytest.mark.parametrize("bad", [["--table2-demos", "100"], ["--table2", "300"],
                                 ["--table2", "600", "--table2-demos", "500"]])
def test_bad_table2_arguments_are_refused(recipe, calls, bad):
    with pytest.raises(SystemExit):
        recipe.main(bad)
