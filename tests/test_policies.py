"""BC-RNN-GMM plugin, Diffusion presets, seeded train/eval and the over-seeds report.

Unit tests run on hand-made tensors; the ``slow`` ones build a small LeRobotDataset from the toy task and run
the real ``lerobot-train`` / ``lerobot-eval`` CLIs for a few steps on CPU.
"""

from __future__ import annotations

import json
import math
import os
import subprocess

import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature
from scipy.stats import norm
from softmimicgen.policies.bc_rnn_gmm import BCRNNGMMConfig, BCRNNGMMPolicy
from softmimicgen.policies.bc_rnn_gmm.modeling_bc_rnn_gmm import GMMHead, crop_images, gmm_log_prob
from softmimicgen.policies.diffusion_presets import diffusion_eval_overrides, diffusion_flags
from softmimicgen.policies.presets import PRESETS, load_preset, policy_flags

from softmimicgen.training import (
    EvalRecord,
    EvalSpec,
    TrainSpec,
    eval_cli_command,
    evaluate_checkpoint,
    list_checkpoints,
    markdown_table,
    record_scripted_dataset,
    run_seeds,
    subprocess_env,
    summarize,
    train,
)

os.environ.setdefault("HF_HUB_OFFLINE", "1")


def lowdim_config(**kw) -> BCRNNGMMConfig:
    return BCRNNGMMConfig(
        input_features={
            "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(4,)),
            "observation.environment_state": PolicyFeature(type=FeatureType.ENV, shape=(3,)),
        },
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(10,))},
        device="cpu",
        **{"rnn_hidden_dim": 16, **kw},
    )


# --- GMM ----------------------------------------------------------------------------------------------------------
def test_gmm_log_likelihood_one_mode_matches_scipy():
    means = torch.tensor([[[0.2, -0.5]]])  # (B=1, K=1, A=2)
    std = torch.tensor([[[0.3, 0.1]]])
    action = torch.tensor([[0.1, -0.45]])
    got = gmm_log_prob(means, std, torch.zeros(1, 1), action).item()
    want = norm.logpdf(0.1, 0.2, 0.3) + norm.logpdf(-0.45, -0.5, 0.1)
    assert math.isclose(got, want, rel_tol=1e-5, abs_tol=1e-6)


def test_gmm_log_likelihood_two_modes_by_hand():
    means = torch.tensor([[[0.0], [1.0]]])
    std = torch.tensor([[[0.5], [0.2]]])
    logits = torch.log(torch.tensor([[0.25, 0.75]]))
    a = 0.8
    got = gmm_log_prob(means, std, logits, torch.tensor([[a]])).item()
    want = math.log(0.25 * norm.pdf(a, 0.0, 0.5) + 0.75 * norm.pdf(a, 1.0, 0.2))
    assert math.isclose(got, want, rel_tol=1e-5, abs_tol=1e-6)


def test_gmm_head_squashes_means_and_floors_std():
    head = GMMHead(8, 3, num_modes=5, min_std=0.01)
    means, std, logits = head.params(100 * torch.randn(4, 8))
    assert means.shape == (4, 5, 3) and std.shape == (4, 5, 3) and logits.shape == (4, 5)
    assert means.abs().max() <= 1.0 and std.min() >= 0.01


# --- policy -------------------------------------------------------------------------------------------------------
def _batch(b=3, t=10, with_image=False):
    g = torch.Generator().manual_seed(0)
    batch = {
        "observation.state": torch.randn(b, t, 4, generator=g),
        "observation.environment_state": torch.randn(b, t, 3, generator=g),
        "action": torch.rand(b, t, 10, generator=g) * 2 - 1,
        "action_is_pad": torch.zeros(b, t, dtype=torch.bool),
    }
    if with_image:
        batch["observation.images.top"] = torch.rand(b, t, 3, 32, 32, generator=g)
    return batch


def test_forward_loss_finite_and_trains():
    torch.manual_seed(0)
    policy = BCRNNGMMPolicy(lowdim_config())
    batch = _batch()
    opt = torch.optim.Adam(policy.parameters(), lr=1e-2)
    first = None
    for _ in range(30):
        loss, info = policy.forward(batch)
        assert torch.isfinite(loss)
        first = first if first is not None else loss.item()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < first
    assert policy.config.observation_delta_indices == list(range(10))


def test_padding_is_masked():
    policy = BCRNNGMMPolicy(lowdim_config())
    batch = _batch()
    batch["action_is_pad"][:, 5:] = True
    loss_a, _ = policy.forward(batch)
    batch["action"][:, 5:] = 0.99  # padded targets must not matter
    loss_b, _ = policy.forward(batch)
    assert torch.allclose(loss_a, loss_b)


def test_lstm_state_reset_every_rnn_horizon():
    torch.manual_seed(0)
    policy = BCRNNGMMPolicy(lowdim_config(gmm_eval_mode="mode", rnn_horizon=10))
    obs = {"observation.state": torch.ones(1, 4), "observation.environment_state": torch.zeros(1, 3)}
    actions = [policy.select_action(obs) for _ in range(20)]
    assert torch.allclose(actions[0], actions[10]) and torch.allclose(actions[3], actions[13])
    assert not torch.allclose(actions[0], actions[1])  # state carried within the horizon
    policy.reset()
    assert torch.allclose(policy.select_action(obs), actions[0])


def test_image_encoder_forward_and_crop():
    cfg = lowdim_config(crop_shape=(28, 28))
    cfg.input_features["observation.images.top"] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, 32, 32))
    policy = BCRNNGMMPolicy(cfg)
    policy.train()
    loss, _ = policy.forward(_batch(b=2, t=3, with_image=True))
    assert torch.isfinite(loss)
    img = torch.arange(2 * 3 * 6 * 6, dtype=torch.float32).reshape(2, 3, 6, 6)
    centre = crop_images(img, (4, 4), random=False)
    assert torch.equal(centre, img[..., 1:5, 1:5])
    rand = crop_images(img, (4, 4), random=True)
    assert rand.shape == (2, 3, 4, 4)
    obs = {k: v[:, 0] for k, v in _batch(b=2, t=1, with_image=True).items() if k.startswith("observation")}
    assert policy.select_action(obs).shape == (2, 10)


def test_save_and_reload_acts_identically(tmp_path):
    torch.manual_seed(0)
    policy = BCRNNGMMPolicy(lowdim_config())
    policy.save_pretrained(tmp_path)
    loaded = BCRNNGMMPolicy.from_pretrained(tmp_path)
    obs = {"observation.state": torch.randn(2, 4), "observation.environment_state": torch.randn(2, 3)}
    for p in (policy, loaded):
        p.reset()
    torch.manual_seed(1)
    a = [policy.select_action(obs) for _ in range(12)]
    torch.manual_seed(1)
    b = [loaded.select_action(obs) for _ in range(12)]
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x, y)


# --- presets ------------------------------------------------------------------------------------------------------
def test_presets_parse():
    for name in PRESETS:
        preset = load_preset(name)
        assert preset.policy_type in ("bc_rnn_gmm", "diffusion") and preset.steps > 0
    paper = load_preset("diffusion_paper").policy
    assert (paper["horizon"], paper["n_obs_steps"], paper["n_action_steps"]) == (16, 2, 8)
    assert paper["use_group_norm"] is True and paper["pretrained_backbone_weights"] is None
    assert "--policy.pretrained_backbone_weights=null" in diffusion_flags("paper")
    assert "--policy.horizon=8" in diffusion_flags("tiny")
    assert diffusion_eval_overrides("paper") == {"noise_scheduler_type": "DDPM", "num_inference_steps": 100}
    assert "--policy.rnn_hidden_dim=1000" in policy_flags("bc_rnn_gmm_image")
    # the diffusion config accepts every preset field
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

    fields = set(DiffusionConfig.__dataclass_fields__)
    assert set(paper) - {"type"} <= fields and set(load_preset("diffusion_tiny").policy) - {"type"} <= fields


# --- report -------------------------------------------------------------------------------------------------------
def test_summary_over_seeds_known_table():
    table = {  # seed -> {step: success}
        0: {100: 0.2, 200: 0.6, 300: 0.4},
        1: {100: 0.8, 200: 0.8, 300: 0.1},
        2: {100: 0.0, 200: 0.3, 300: 0.5},
    }
    records = [EvalRecord(s, step, v) for s, row in table.items() for step, v in row.items()]
    summary = summarize(records)
    assert summary["per_seed"] == {0: {"step": 200, "success": 0.6}, 1: {"step": 100, "success": 0.8},
                                   2: {"step": 300, "success": 0.5}}
    assert summary["max"] == pytest.approx(0.8)
    assert summary["mean"] == pytest.approx((0.6 + 0.8 + 0.5) / 3)
    assert summary["std"] == pytest.approx(np.std([0.6, 0.8, 0.5]))
    assert summary["last_mean"] == pytest.approx((0.4 + 0.1 + 0.5) / 3)
    md = markdown_table({"bc": summary})
    assert "| bc | 80.0 | 63.3 ± 12.5 |" in md
    assert math.isnan(summarize([])["max"])


def test_best_checkpoint_counts_and_interval_table(tmp_path):
    from softmimicgen.training import best_checkpoint_counts, markdown_table_ci, plot_seed_bars

    def ep(seed: int, step: int, wins: int, n: int = 10) -> dict:
        return {"seed": seed, "step": step, "success_rate": wins / n, "successes": [True] * wins + [False] * (n - wins)}

    results = {"gen": {"episodes": [ep(0, 5, 6), ep(0, 10, 9), ep(1, 5, 4), ep(1, 10, 4)]},
               "src": {"episodes": [ep(0, 10, 0), ep(1, 10, 1)]}}
    per = best_checkpoint_counts(results["gen"])
    assert {s: (v["step"], v["wins"], v["trials"]) for s, v in per.items()} == {0: (10, 9, 10), 1: (5, 4, 10)}
    lo, hi = per[0]["ci95"]
    assert lo == pytest.approx(0.5958, abs=1e-3) and hi == pytest.approx(0.9821, abs=1e-3)  # Wilson, 9/10
    md = markdown_table_ci(results)
    assert "| gen | 10 | s0: 90 [60, 98] @10, s1: 40 [17, 69] @5 | 90.0 | 65.0 ± 25.0 |" in md
    assert "| src | 10 | s0: 0 [0, 28] @10, s1: 10 [2, 40] @10 | 10.0 | 5.0 ± 5.0 |" in md
    png = plot_seed_bars(results, tmp_path / "bars.png")
    assert png.stat().st_size > 1000


# --- end to end with the real CLIs --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def toy_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "toy"
    return record_scripted_dataset("toy_reach", root, 20, repo_id="local/toy", distribution="target")


@pytest.fixture(scope="module")
def bc_run(toy_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "bc"
    spec = TrainSpec(str(toy_dataset), policy_flags("bc_rnn_gmm_tiny"), steps=4, eval_freq=2, repo_id="local/toy",
                     batch_size=8)
    ev = EvalSpec(task="toy_reach", n_episodes=3, eval_seed=1000)
    results = run_seeds("bc_rnn_gmm_tiny", spec, ev, out, seeds=(0,))
    return out, results, ev


@pytest.mark.slow
def test_train_eval_report_bc_rnn_gmm(bc_run):
    out, results, _ = bc_run
    assert [(r["seed"], r["step"]) for r in results["records"]] == [(0, 2), (0, 4)]
    assert all(0.0 <= r["success"] <= 1.0 for r in results["records"])
    assert results["episodes"][0]["seeds"] == [1000, 1001, 1002]
    for name in ("results.json", "results.md", "success_vs_step.png"):
        assert (out / name).exists()
    assert json.loads((out / "results.json").read_text())["summary"]["num_seeds"] == 1


@pytest.mark.slow
def test_checkpoint_reloads_and_eval_is_deterministic(bc_run):
    out, _, ev = bc_run
    step, ckpt = list_checkpoints(out / "seed0")[-1]
    assert step == 4
    a = evaluate_checkpoint(ckpt, ev)
    b = evaluate_checkpoint(ckpt, ev)
    assert a == b
    policy = BCRNNGMMPolicy.from_pretrained(ckpt)
    obs = {"observation.state": torch.zeros(1, 4), "observation.environment_state": torch.zeros(1, 3)}
    torch.manual_seed(0)
    x = policy.select_action(obs)
    policy2 = BCRNNGMMPolicy.from_pretrained(ckpt)
    torch.manual_seed(0)
    torch.testing.assert_close(x, policy2.select_action(obs))


@pytest.mark.slow
def test_lerobot_eval_cli_with_env_plugin(bc_run, tmp_path):
    out, _, ev = bc_run
    _, ckpt = list_checkpoints(out / "seed0")[-1]
    spec = EvalSpec(task="toy_reach", n_episodes=2, eval_seed=1000)
    proc = subprocess.run(eval_cli_command(ckpt, spec, tmp_path / "eval"), env=subprocess_env(),
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2
    in_process = evaluate_checkpoint(ckpt, spec)
    assert info["overall"]["pc_success"] == pytest.approx(100 * in_process["success_rate"])


@pytest.mark.slow
def test_train_diffusion_tiny_preset(toy_dataset, tmp_path):
    spec = TrainSpec(str(toy_dataset), diffusion_flags("tiny"), steps=4, eval_freq=4, repo_id="local/toy",
                     batch_size=8)
    run = train(spec, seed=0, output_dir=tmp_path / "dp")
    (step, ckpt), = list_checkpoints(run)
    assert step == 4
    ev = EvalSpec(task="toy_reach", n_episodes=2, eval_seed=1000, policy_overrides=diffusion_eval_overrides("tiny"))
    res = evaluate_checkpoint(ckpt, ev)
    assert len(res["successes"]) == 2


@pytest.mark.slow
def test_subset_dataset_and_recipe_dry_run(toy_dataset, tmp_path, capsys):
    from softmimicgen.training import dataset_info, make_specs, subset_dataset

    sub = subset_dataset(toy_dataset, 5, tmp_path / "first5")
    assert dataset_info(sub)["total_episodes"] == 5
    with pytest.raises(ValueError):
        subset_dataset(toy_dataset, 10_000, tmp_path / "too_many")
    train_spec, eval_spec = make_specs(sub, "toy_reach", "diffusion", "cpu", steps=3)
    assert train_spec.steps == 3 and eval_spec.cameras == "none"
    assert eval_spec.policy_overrides == diffusion_eval_overrides("tiny")
    assert any(f.startswith("--policy.input_features=") for f in train_spec.policy_flags)

    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "recipes" / "table1.py"
    spec = importlib.util.spec_from_file_location("table1", path)
    table1 = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table1)
    table1.main(["--task", "toy_reach", "--source", str(sub), "--output", str(tmp_path / "t1"), "--dry-run"])
    out = capsys.readouterr().out
    assert out.count("-m softmimicgen.fast_train") == 2  # the cpu profile trains with the in-memory fast path
    assert "--policy.type=bc_rnn_gmm" in out and "--policy.type=diffusion" in out


@pytest.mark.slow
def test_image_bc_rnn_gmm_train_and_eval(tmp_path):
    """Images end to end: an 84x84 camera dataset -> lerobot-train (ResNet18 + spatial softmax, crop 76) -> rollout
    with ``pixels`` from the gym env."""
    kwargs = {"cameras": ["top"], "image_size": 84}
    data = record_scripted_dataset("toy_reach", tmp_path / "img", 3, repo_id="local/img", task_kwargs=kwargs)
    flags = policy_flags("bc_rnn_gmm_tiny", overrides={"crop_shape": [76, 76]})
    run = train(TrainSpec(str(data), flags, steps=2, eval_freq=2, repo_id="local/img", batch_size=2), 0,
                tmp_path / "run")
    (_, ckpt), = list_checkpoints(run)
    cfg = json.loads((ckpt / "config.json").read_text())
    assert "observation.images.top" in cfg["input_features"]
    res = evaluate_checkpoint(ckpt, EvalSpec(task="toy_reach", n_episodes=1, task_kwargs=kwargs))
    assert len(res["successes"]) == 1


# --- per-episode noise (batch-independent sampling) -------------------------------------------------------------
def test_per_episode_noise_does_not_depend_on_the_batch():
    """Row b of a batch gets the same samples as the same observation alone: seeded from the first observation."""
    torch.manual_seed(0)
    policy = BCRNNGMMPolicy(lowdim_config(gmm_low_noise_eval=False))
    obs = {"observation.state": torch.randn(3, 4), "observation.environment_state": torch.randn(3, 3)}
    policy.reset()
    batched = torch.stack([policy.select_action(obs) for _ in range(5)])  # (T, 3, A)
    for b in range(3):
        policy.reset()
        torch.manual_seed(123 + b)  # the global RNG must not matter
        alone = torch.stack([policy.select_action({k: v[b : b + 1] for k, v in obs.items()}) for _ in range(5)])
        assert torch.equal(alone[:, 0], batched[:, b])
    assert not torch.allclose(batched[:, 0], batched[:, 1])
    policy.config.eval_noise = "global"
    policy.reset()
    torch.manual_seed(0)
    first = policy.select_action(obs)
    policy.reset()
    torch.manual_seed(1)
    assert not torch.allclose(first, policy.select_action(obs))


def test_paper_profile_preset_and_image_inputs(tmp_path):
    from softmimicgen.training import image_input_features

    assert load_preset("diffusion_paper").policy["down_dims"] == [512, 1024, 2048]
    meta = tmp_path / "meta"
    meta.mkdir()
    feats = {"observation.state": {"dtype": "float32", "shape": [15]},
             "observation.environment_state": {"dtype": "float32", "shape": [39]},
             "observation.images.agentview": {"dtype": "video", "shape": [84, 84, 3]},
             "action": {"dtype": "float32", "shape": [10]}}
    (meta / "info.json").write_text(json.dumps({"features": feats}))
    got = image_input_features(tmp_path)
    assert got == {"observation.state": {"type": "STATE", "shape": [15]},
                   "observation.images.agentview": {"type": "VISUAL", "shape": [3, 84, 84]}}
    del feats["observation.images.agentview"]
    (meta / "info.json").write_text(json.dumps({"features": feats}))
    with pytest.raises(ValueError, match="no camera"):
        image_input_features(tmp_path)
