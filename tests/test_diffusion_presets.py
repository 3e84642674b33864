"""The tiny Diffusion Policy preset: consistent windows, the training vs evaluation denoising chains."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from softmimicgen.policies.diffusion_presets import diffusion_eval_flags, diffusion_eval_overrides, load_preset

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recipes"))


def test_tiny_windows_and_chains():
    tiny = load_preset("diffusion_tiny").policy
    # lerobot's rule: the last frames that cannot fill a horizon window are not sampled
    assert tiny["drop_n_last_frames"] == tiny["horizon"] - tiny["n_action_steps"] - tiny["n_obs_steps"] + 1
    assert tiny["noise_scheduler_type"] == "DDPM" and tiny["num_train_timesteps"] == 50
    ev = diffusion_eval_overrides("tiny")
    assert ev == {"noise_scheduler_type": "DDIM", "num_inference_steps": 10}
    assert ev["num_inference_steps"] <= tiny["num_train_timesteps"]
    assert diffusion_eval_flags("tiny") == ["--policy.noise_scheduler_type=DDIM", "--policy.num_inference_steps=10"]


def test_recipe_chain_parsing():
    from diffusion_cpu_rope import chain, chain_tag

    assert chain("DDIM:10") == {"noise_scheduler_type": "DDIM", "num_inference_steps": 10}
    assert chain_tag(chain("DDPM:50")) == "DDPM50"
    with pytest.raises(SystemExit, match="DDPM:<steps>"):
        chain("ddim10")


def test_recipe_set_parsing():
    from diffusion_cpu_rope import parse_sets

    assert parse_sets(["horizon=16", "down_dims=[64,128]", "noise_scheduler_type=DDIM"]) == {
        "horizon": 16, "down_dims": [64, 128], "noise_scheduler_type": "DDIM"}
    assert parse_sets([]) == {}
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        parse_sets(["horizon"])


def test_recipe_task_defaults():
    from diffusion_cpu_rope import parse_args

    rope = parse_args([])  # the rope's defaults are unchanged
    assert (rope.task, rope.generated, rope.out) == (
        "franka_rope", "outputs/ropepol/final/rope_gen200", "outputs/polspeed/diffusion_rope")
    cube = parse_args(["--task", "franka_cube_stack", "--out", "x"])
    assert cube.generated.endswith("franka_cube_stack/gen500") and cube.out == "x"
    assert cube.plot == "docs/images/table1_franka_cube_stack_diffusion.png" and cube.source_seeds is None
    assert parse_args(["--seeds", "0", "1", "--source-seeds", "0"]).source_seeds == [0]
    towel = parse_args(["--task", "franka_towel"])  # the towel's BC-RNN-GMM 2x128 row's data
    assert (towel.source, towel.generated) == (
        "outputs/lead/towel/franka_towel/source", "outputs/lead/towel/franka_towel/gen100")
    assert towel.plot == "docs/images/table1_franka_towel_diffusion.png"


def test_recipe_task_without_default_data_needs_generated(monkeypatch):
    import diffusion_cpu_rope

    monkeypatch.setitem(diffusion_cpu_rope.DEFAULTS, "franka_towel", (None, None, "x", "y.png"))
    with pytest.raises(SystemExit, match="--generated is needed for franka_towel"):
        diffusion_cpu_rope.parse_args(["--task", "franka_towel"])
    args = diffusion_cpu_rope.parse_args(["--task", "franka_towel", "--generated", "g", "--skip-source"])
    assert (args.generated, args.source, args.out) == ("g", None, "x")
