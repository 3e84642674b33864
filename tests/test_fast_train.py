"""The in-memory training path (``softmimicgen.fast_train`` / ``softmimicgen train``) against lerobot-train.

Fast tests build lerobot-train's own DataLoader next to the fast path on a small toy_reach dataset and compare
batches and losses; the ``slow`` ones run the real ``lerobot-train`` / ``lerobot-eval`` CLIs for a few steps.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest
import torch
from lerobot.datasets import EpisodeAwareSampler
from softmimicgen.policies.presets import policy_flags

from softmimicgen.fast_train import LEROBOT_PLUGIN, fast_train, make_trainer, parse_train_config, train_flags
from softmimicgen.training import (
    EvalSpec,
    eval_cli_command,
    evaluate_checkpoint,
    list_checkpoints,
    lowdim_input_features,
    record_scripted_dataset,
    subprocess_env,
)

os.environ.setdefault("HF_HUB_OFFLINE", "1")
PRESETS = ("bc_rnn_gmm_tiny", "diffusion_tiny")


@pytest.fixture(scope="module")
def toy_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fast") / "toy"
    return record_scripted_dataset("toy_reach", root, 6, repo_id="local/toy", distribution="target")


def _flags(data: Path, preset: str, out: Path, steps: int = 6, **kw) -> list[str]:
    flags = policy_flags(preset, overrides={"input_features": lowdim_input_features(data), **kw})
    return train_flags(data, flags, steps=steps, seed=3, output_dir=out, batch_size=8, save_freq=steps, log_freq=1)


def _lerobot_loader(trainer) -> torch.utils.data.DataLoader:
    """lerobot-train's DataLoader for the trainer's dataset (same sampler arguments as lerobot_train.py)."""
    ds, cfg = trainer.dataset, trainer.cfg
    sampler = EpisodeAwareSampler(ds.meta.episodes["dataset_from_index"], ds.meta.episodes["dataset_to_index"],
                                  episode_indices_to_use=ds.episodes,
                                  drop_n_last_frames=getattr(cfg.policy, "drop_n_last_frames", 0), shuffle=True,
                                  seed=cfg.seed, absolute_to_relative_idx=ds.absolute_to_relative_idx)
    return torch.utils.data.DataLoader(ds, batch_size=cfg.batch_size, sampler=sampler, num_workers=0)


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("normalize", ["once", "per_batch"])
def test_fast_batches_and_losses_equal_lerobot(toy_data, tmp_path, preset, normalize):
    """A whole epoch (the last batch is partial) plus the next one: same rows, same tensors (padding flags
    included), same normalised values and the same loss as lerobot's DataLoader + preprocessor."""
    trainer = make_trainer(parse_train_config(_flags(toy_data, preset, tmp_path / "o")), normalize=normalize)
    loader = _lerobot_loader(trainer)
    reference = [b for _ in range(2) for b in loader]  # two epochs
    assert len(reference[0]["index"]) == 8 and len(reference[len(loader) - 1]["index"]) < 8
    keys = [*trainer.policy.config.input_features, "action"]
    for ref in reference:
        fast = trainer.next_batch()
        torch.testing.assert_close(fast["index"], ref["index"], rtol=0, atol=0)
        for k in trainer.frames.delta_indices:
            assert torch.equal(fast[f"{k}_is_pad"], ref[f"{k}_is_pad"]), k
        ref_n = trainer.preprocessor(ref)
        fast_n = fast  # normalised: once in memory, or per batch by the same preprocessor
        for k in keys:
            torch.testing.assert_close(fast_n[k], ref_n[k], rtol=1e-6, atol=1e-6)
        torch.manual_seed(0)
        loss_fast, _ = trainer.policy.forward(fast_n)
        torch.manual_seed(0)
        loss_ref, _ = trainer.policy.forward(ref_n)
        torch.testing.assert_close(loss_fast, loss_ref, rtol=1e-5, atol=1e-5)
    assert any(bool(ref["action_is_pad"].any()) for ref in reference)  # episode ends were sampled


@pytest.mark.parametrize("preset", PRESETS)
def test_planned_batch_equals_reference_gather(toy_data, tmp_path, preset):
    """``InMemoryFrames.batch`` (precomputed windows, one gather per window block) returns the same tensors as
    the direct per-key gather for any rows, episode ends included; and the BC-RNN-GMM fused loss equals the
    autograd composition on such a batch."""
    trainer = make_trainer(parse_train_config(_flags(toy_data, preset, tmp_path / "o")))
    frames = trainer.frames
    rows = torch.cat([torch.arange(frames.num_frames), torch.randint(0, frames.num_frames, (17,))])
    got, ref = frames.batch(rows), frames.batch_reference(rows)
    assert set(got) == set(ref)
    for k, v in ref.items():
        if isinstance(v, torch.Tensor):
            assert got[k].dtype == v.dtype and torch.equal(got[k], v), k
        else:
            assert got[k] == v, k
    if preset.startswith("bc_rnn_gmm"):
        batch = trainer.next_batch()
        policy = trainer.policy
        fused, _ = policy.forward(batch)
        policy.fused_loss = False
        try:
            reference, _ = policy.forward(batch)
        finally:
            policy.fused_loss = True
        torch.testing.assert_close(fused, reference, rtol=1e-5, atol=1e-5)


def test_fast_checkpoint_reloads_and_acts_identically(toy_data, tmp_path):
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    out = tmp_path / "run"
    trainer = fast_train(parse_train_config(_flags(toy_data, "bc_rnn_gmm_tiny", out, steps=4)))
    assert [s for s, _ in list_checkpoints(out)] == [4]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert (out / "checkpoints" / "000004" / "training_state").is_dir()
    assert json.loads((out / "fast_train.json").read_text())["steps"] == 4
    loaded = get_policy_class("bc_rnn_gmm").from_pretrained(ckpt)
    pre, post = make_pre_post_processors(loaded.config, pretrained_path=str(ckpt))
    obs = {k: torch.randn(3, *ft.shape) for k, ft in trainer.policy.config.input_features.items()}
    actions = []
    for policy in (trainer.policy, loaded):
        policy.eval()
        policy.reset()
        torch.manual_seed(5)
        actions.append([post(policy.select_action(trainer.preprocessor(dict(obs)))) for _ in range(12)])
    for a, b in zip(*actions, strict=True):
        torch.testing.assert_close(a, b)
    reloaded, original = pre(dict(obs)), trainer.preprocessor(dict(obs))
    torch.testing.assert_close(reloaded["observation.state"], original["observation.state"])


@pytest.mark.slow
@pytest.mark.parametrize("preset", PRESETS)
def test_fast_train_reproduces_lerobot_train_losses(toy_data, tmp_path, preset):
    """The same flags and seed: lerobot-train's logged per-step losses equal the fast path's (3 decimals)."""
    steps = 5
    flags = _flags(toy_data, preset, tmp_path / "lerobot", steps=steps)
    cmd = [str(Path(os.sys.executable).parent / "lerobot-train"), f"--env.discover_packages_path={LEROBOT_PLUGIN}",
           *flags]
    proc = subprocess.run(cmd, env=subprocess_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    logged = [float(x) for x in re.findall(r"\bloss:(-?[0-9.]+)", proc.stdout + proc.stderr)]
    assert len(logged) == steps
    trainer = fast_train(parse_train_config(_flags(toy_data, preset, tmp_path / "fast", steps=steps)))
    assert [round(x, 3) for x in trainer.losses] == pytest.approx(logged, abs=1.5e-3)


@pytest.mark.slow
def test_lerobot_eval_scores_fast_checkpoint_like_builtin_eval(toy_data, tmp_path):
    out = tmp_path / "run"
    fast_train(parse_train_config(_flags(toy_data, "bc_rnn_gmm_tiny", out, steps=4)))
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    spec = EvalSpec(task="toy_reach", n_episodes=3, eval_seed=1000, cameras="none")
    proc = subprocess.run(eval_cli_command(ckpt, spec, tmp_path / "eval"), env=subprocess_env(),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    cli = info["per_task"][0]["metrics"]["successes"]
    builtin = evaluate_checkpoint(ckpt, spec)
    assert builtin["seeds"] == [1000, 1001, 1002]
    assert [bool(s) for s in cli] == builtin["successes"]


def test_softmimicgen_train_cli(toy_data, tmp_path, capsys):
    from softmimicgen.cli import main

    out = tmp_path / "cli"
    argv = ["train", f"--dataset={toy_data}", "--policy=diffusion", "--steps=3", "--seed=1", f"--output={out}",
            "--batch_size=4", "--set", "horizon=8"]
    assert main(argv) == 0
    assert "trained 3 steps in" in capsys.readouterr().out  # the diffusion policy: no compiled kernels
    cfg = json.loads((out / "checkpoints" / "last" / "pretrained_model" / "config.json").read_text())
    assert cfg["type"] == "diffusion" and set(cfg["input_features"]) == {"observation.state",
                                                                         "observation.environment_state"}
    assert main(argv) == 2  # the output exists and --overwrite was not given
    assert main([*argv, "--overwrite", "--preset=bc_rnn_gmm_tiny"]) == 2  # preset of another policy type
    from softmimicgen.policies.bc_rnn_gmm import cpu_kernels

    bc = ["train", f"--dataset={toy_data}", "--policy=bc_rnn_gmm", "--steps=2", f"--output={out}", "--overwrite",
          "--batch_size=4", "--set", "cpu_kernels=true"]
    capsys.readouterr()
    assert main(bc) == 0
    said = capsys.readouterr().out
    assert ("through the compiled CPU kernels" in said) == (cpu_kernels.load() is not None)


def test_fused_optimizer_follows_the_per_tensor_adam(toy_data, tmp_path):
    """Fused Adam (the fast path's default) and lerobot's per-tensor Adam: same losses and weights after 6 steps."""
    cfg = parse_train_config(_flags(toy_data, "bc_rnn_gmm_tiny", tmp_path / "o"))
    fused, plain = make_trainer(cfg, fused=True), make_trainer(cfg, fused=False)
    assert fused.fused_optimizer and not plain.fused_optimizer
    assert all(g["fused"] for g in fused.optimizer.param_groups)
    assert not any(g["fused"] for g in plain.optimizer.param_groups)
    for _ in range(6):
        torch.manual_seed(1)
        a = fused.train_step()
        torch.manual_seed(1)
        b = plain.train_step()
        assert a == pytest.approx(b, rel=1e-4, abs=1e-4)
    for (name, p), q in zip(fused.policy.named_parameters(), plain.policy.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5, msg=name)
    start = make_trainer(cfg, fused=False).policy
    moved = any(not torch.equal(p, q) for p, q in zip(start.parameters(), fused.policy.parameters(), strict=True))
    assert moved  # the optimizer did step


@pytest.mark.parametrize("schedule", ["constant", "cosine"])
def test_direct_optimizer_step_is_bit_identical(toy_data, tmp_path, schedule):
    """The trainer's direct clip + fused Adam + zero_grad (from the second step on) against torch's
    clip_grad_norm_ / optimizer.step() / zero_grad(): the same losses, weights and optimizer state, bit for bit."""
    cfg = parse_train_config(_flags(toy_data, "bc_rnn_gmm_tiny", tmp_path / "o", steps=7,
                                    optimizer_lr_schedule=schedule, optimizer_warmup_steps=2))
    direct, plain = make_trainer(cfg), make_trainer(cfg)
    plain.direct_step = False
    for _ in range(7):
        assert direct.train_step() == plain.train_step()
    assert direct._direct and plain._direct is False
    assert all(torch.equal(p, q) for p, q in zip(direct.policy.parameters(), plain.policy.parameters(), strict=True))
    a, b = direct.optimizer.state_dict(), plain.optimizer.state_dict()
    assert all(torch.equal(a["state"][k][n], b["state"][k][n]) for k in a["state"] for n in a["state"][k])
    assert a["param_groups"] == b["param_groups"]


def test_cpu_kernels_train_like_the_torch_path(toy_data, tmp_path):
    """``--set cpu_kernels=true``: the same loss at the first step (same weights), close losses after, and the
    checkpoint config records the flag (inference is unchanged: the kernels only train)."""
    from softmimicgen.policies.bc_rnn_gmm import cpu_kernels

    if cpu_kernels.load() is None:
        pytest.skip("no C compiler here: the kernels cannot be built")
    plain = make_trainer(parse_train_config(_flags(toy_data, "bc_rnn_gmm_tiny", tmp_path / "a", steps=5)))
    fast = make_trainer(parse_train_config(_flags(toy_data, "bc_rnn_gmm_tiny", tmp_path / "b", steps=5,
                                                  cpu_kernels=True)))
    assert fast.policy.config.cpu_kernels and not plain.policy.config.cpu_kernels
    losses = [(fast.train_step(), plain.train_step()) for _ in range(5)]
    assert losses[0][0] == pytest.approx(losses[0][1], rel=1e-5)
    assert all(a == pytest.approx(b, rel=1e-3, abs=1e-3) for a, b in losses)
    saved = json.loads((fast.save() / "config.json").read_text())
    assert saved["cpu_kernels"] is True
    assert fast.policy.trained_with_kernels and not plain.policy.trained_with_kernels


@pytest.mark.parametrize("schedule", ["constant", "cosine"])
def test_bc_rnn_gmm_lr_schedule(toy_data, tmp_path, schedule):
    """``optimizer_lr_schedule=cosine``: lerobot's cosine annealing over the run's steps (lr 0 at the end);
    ``constant``: no scheduler (robomimic)."""
    steps = 8
    cfg = parse_train_config(_flags(toy_data, "bc_rnn_gmm_tiny", tmp_path / "o", steps=steps,
                                    optimizer_lr_schedule=schedule))
    trainer = make_trainer(cfg)
    lrs = []
    for _ in range(steps):
        lrs.append(trainer.optimizer.param_groups[0]["lr"])
        trainer.train_step()
    peak = cfg.policy.optimizer_lr
    if schedule == "constant":
        assert trainer.scheduler is None and lrs == [peak] * steps
    else:
        assert trainer.scheduler is not None
        assert lrs[0] == pytest.approx(peak) and all(a > b for a, b in zip(lrs, lrs[1:], strict=False))
        assert trainer.optimizer.param_groups[0]["lr"] == pytest.approx(0.0, abs=1e-12)
