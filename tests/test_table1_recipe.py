"""recipes/table1_cpu_tasks.py: argument checks and the commands it would run (no simulation, no training)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "table1_cpu_tasks.py"


@pytest.fixture(scope="module")
def recipe():
    spec = importlib.util.spec_from_file_location("table1_cpu_tasks", RECIPE)
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(RECIPE.parent))
    spec.loader.exec_module(mod)
    return mod


def test_defaults_build_the_protocol_commands(recipe):
    args = recipe.parse_args(["--task", "franka_jenga", "--out", "o"])
    cmds = recipe.data_commands(args)
    assert cmds["source"][1:] == ["record-source", "--task=franka_jenga", "--output=o/franka_jenga/source",
                                  "--num_demos=1", "--seed=0", "--cameras=false"]
    gen = cmds["generated"]
    assert "--num_demos=100" in gen and "--source=o/franka_jenga/source" in gen and "--workers=1" in gen
    # the task's default grasp mode: neither command names one
    assert not any(a.startswith("--grasp_mode") for a in cmds["source"] + gen)
    argv = recipe.table1_argv(args)
    flag = {argv[i]: argv[i + 1] for i in range(len(argv) - 1) if argv[i].startswith("--")}
    assert flag["--policies"] == "bc_rnn_gmm" and flag["--profile"] == "cpu"
    assert flag["--steps"] == flag["--eval-freq"] == "10000" and flag["--n-episodes"] == "50"
    assert flag["--source-episodes"] == "50" and flag["--source-steps"] == "2000"
    assert flag["--set"] == "optimizer_lr_schedule=cosine"
    assert json.loads(flag["--task-kwargs"]) == {"cameras": []}
    assert argv[argv.index("--seeds") + 1:argv.index("--seeds") + 4] == ["0", "1", "2"]
    assert flag["--plot"] == "docs/images/table1_franka_jenga.png"


def test_variant_runs_only_the_generated_row(recipe):
    args = recipe.parse_args(["--task", "franka_towel", "--variant", "s20k", "--generated-only", "--steps", "20000",
                              "--n-episodes", "20"])
    argv = recipe.variant_argv(args)
    assert argv[argv.index("--dataset") + 1].endswith("franka_towel/gen100")
    assert argv[argv.index("--output") + 1].endswith("franka_towel/s20k/generated/bc_rnn_gmm")
    assert argv[argv.index("--steps") + 1] == "20000" and argv[argv.index("--n-episodes") + 1] == "20"
    assert recipe.paths(args)["plot"].name == "table1_franka_towel_s20k.png"


@pytest.mark.parametrize("bad", [["--task", "franka_rope"], ["--task", "franka_towel", "--demos", "0"],
                                 ["--task", "franka_towel", "--eval-freq", "20000"],
                                 ["--task", "franka_towel", "--variant", "x"],
                                 ["--task", "franka_cube_stack", "--hidden", "0"],
                                 ["--task", "franka_jenga", "--source-task-kwargs", "[1]"],
                                 ["--task", "franka_cube_stack", "--generate-task-kwargs", '"lift"']])
def test_bad_arguments_are_refused(recipe, bad):
    with pytest.raises(SystemExit):
        recipe.parse_args(bad)


def test_checkpoint_rows_wilson(recipe):
    results = {"gen": {"episodes": [{"seed": 0, "step": 10, "successes": [True] * 7 + [False] * 3,
                                     "steps": [100] * 10, "reason_counts": {"success": 7, "x": 3}}]}}
    (row,) = recipe.checkpoint_rows(results)
    assert (row["wins"], row["trials"], row["success"]) == (7, 10, 0.7)
    lo, hi = row["ci95"]
    assert 0.39 < lo < 0.40 and 0.89 < hi < 0.90  # Wilson 95% for 7/10: [0.397, 0.892]


def test_data_only_stops_before_training(recipe, tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(recipe, "run_data_step", lambda name, *a: calls.append(name))
    out = recipe.main(["--task", "franka_cube_stack", "--out", str(tmp_path), "--data-only"])
    assert calls == ["source", "generated"] and out == {"provenance": {}}


def test_hidden_passes_the_lstm_width(recipe):
    argv = recipe.common_args(recipe.parse_args(["--task", "franka_cube_stack", "--hidden", "128"]))
    assert "rnn_hidden_dim=128" in argv
    assert not any("rnn_hidden_dim" in a for a in recipe.common_args(recipe.parse_args(["--task", "franka_jenga"])))


def test_set_passes_policy_overrides_after_the_recipes_own(recipe):
    args = recipe.parse_args(["--task", "franka_jenga", "--hidden", "128", "--set", "seq_length=20",
                              "--set", "rnn_horizon=20", "--set", "optimizer_lr_schedule=constant",
                              "--variant", "v", "--generated-only"])
    argv = recipe.variant_argv(args)
    sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
    assert sets == ["optimizer_lr_schedule=cosine", "rnn_hidden_dim=128", "seq_length=20", "rnn_horizon=20",
                    "optimizer_lr_schedule=constant"]
    import train_eval  # the parser train_eval applies: later --set wins, JSON values
    assert train_eval.parse_overrides(sets) == {"optimizer_lr_schedule": "constant", "rnn_hidden_dim": 128,
                                                "seq_length": 20, "rnn_horizon": 20}
    assert sets == [recipe.table1_argv(args)[i + 1] for i, a in enumerate(recipe.table1_argv(args)) if a == "--set"]
    with pytest.raises(SystemExit):
        recipe.parse_args(["--task", "franka_jenga", "--set", "seq_length"])


def test_source_task_kwargs_go_to_record_source_only(recipe):
    args = recipe.parse_args(["--task", "franka_jenga", "--source-task-kwargs", '{"settle": "creep"}'])
    cmds = recipe.data_commands(args)
    assert cmds["source"][-1] == '--task_kwargs={"settle": "creep"}'
    assert not any("task_kwargs" in a for a in cmds["generated"])
    assert not any(a.startswith("--task_kwargs") for a in recipe.data_commands(recipe.parse_args(
        ["--task", "franka_jenga"]))["source"])


def test_generate_task_kwargs_go_to_generate_only(recipe):
    args = recipe.parse_args(["--task", "franka_cube_stack", "--generate-task-kwargs", '{"grasp_end": "lift"}'])
    cmds = recipe.data_commands(args)
    assert cmds["generated"][-1] == '--task_kwargs={"grasp_end": "lift"}'
    assert not any("task_kwargs" in a for a in cmds["source"])
