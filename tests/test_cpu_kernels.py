"""The compiled BC-RNN-GMM training kernels (``policies/bc_rnn_gmm/cpu_kernels``) against torch's ops.

float64 checks the arithmetic (the kernels' float64 build uses libm's exp / log, so any difference is a formula
error, not rounding); float32 checks the polynomial exp / log the training path uses.
"""

from __future__ import annotations

import copy

import pytest
import torch
from softmimicgen.policies.bc_rnn_gmm import cpu_kernels
from softmimicgen.policies.bc_rnn_gmm.modeling_bc_rnn_gmm import GMMHead, gmm_head_nll

KERNELS = cpu_kernels.load()
needs_kernels = pytest.mark.skipif(KERNELS is None, reason="no C compiler here: the kernels cannot be built")


def _policy(state_dim: int, action_dim: int, **config):
    """A low-dim BCRNNGMMPolicy on CPU (``config``: BCRNNGMMConfig fields)."""
    from lerobot.configs.types import FeatureType, PolicyFeature
    from softmimicgen.policies.bc_rnn_gmm.configuration_bc_rnn_gmm import BCRNNGMMConfig
    from softmimicgen.policies.bc_rnn_gmm.modeling_bc_rnn_gmm import BCRNNGMMPolicy

    cfg = BCRNNGMMConfig(device="cpu",
                         input_features={"observation.state": PolicyFeature(FeatureType.STATE, (state_dim,))},
                         output_features={"action": PolicyFeature(FeatureType.ACTION, (action_dim,))}, **config)
    return BCRNNGMMPolicy(cfg)


def _grads(out, inputs, seed):
    g = torch.randn(out.shape, dtype=out.dtype, generator=torch.Generator().manual_seed(seed))
    return torch.autograd.grad(out, inputs, g)


@needs_kernels
@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-12), (torch.float32, 2e-5)])
@pytest.mark.parametrize("layers, steps", [(1, 1), (2, 10), (3, 4)])
def test_lstm_kernel_equals_nn_lstm(dtype, tol, layers, steps):
    torch.manual_seed(layers * 10 + steps)
    rnn = torch.nn.LSTM(7, 16, layers, batch_first=True).to(dtype)
    x = torch.randn(5, steps, 7, dtype=dtype, requires_grad=True)
    assert cpu_kernels.lstm_applies(rnn, x)
    ref, got = rnn(x)[0], cpu_kernels.lstm_sequence(rnn, x)
    inputs = [x, *rnn.parameters()]
    for a, b in zip(_grads(ref, inputs, 0), _grads(got, inputs, 0), strict=True):
        assert (a - b).abs().max() <= tol * a.abs().max().clamp_min(1.0)
    assert (ref - got).abs().max() <= tol
    assert torch.equal(cpu_kernels.lstm_time_major(rnn, x), got.transpose(0, 1))


@needs_kernels
@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-12), (torch.float32, 2e-5)])
def test_head_kernel_equals_fused_head(dtype, tol):
    torch.manual_seed(0)
    head = GMMHead(12, 3, 4, 0.01).to(dtype)
    hidden = (3 * torch.randn(40, 12, dtype=dtype)).requires_grad_(True)  # large pre-activations: both softplus arms
    actions = torch.rand(40, 3, dtype=dtype) * 2 - 1
    valid = (torch.rand(40) > 0.3).to(dtype)
    inputs = [hidden, *head.parameters()]
    for v in (valid, torch.zeros_like(valid)):  # zero weights everywhere: the mean's denominator is clamped to 1
        ref, ref_std = gmm_head_nll(head, hidden, actions, v)
        got, got_std = cpu_kernels.gmm_head_nll(head, hidden, actions, v)
        assert abs(float((ref - got).detach())) <= tol * max(1.0, abs(float(ref.detach())))
        assert abs(float((ref_std - got_std).detach())) <= tol
        if float(v.sum()) == 0:
            assert float(got.detach()) == 0.0
            continue
        for a, b in zip(torch.autograd.grad(ref, inputs), torch.autograd.grad(got, inputs), strict=True):
            assert (a - b).abs().max() <= tol * a.abs().max().clamp_min(1.0)


@needs_kernels
def test_float32_kernel_follows_float64_over_a_wide_range():
    """Pre-activations over +-40 (tanh saturated, both softplus arms, exp clamped): the float32 kernel's loss and
    gradient (polynomial exp / log) against torch's float64 path."""
    torch.manual_seed(1)
    head = GMMHead(4, 2, 3, 0.01).double()
    hidden = (12 * torch.randn(300, 4, dtype=torch.float64)).requires_grad_(True)
    actions, valid = torch.rand(300, 2, dtype=torch.float64) * 2 - 1, torch.ones(300, dtype=torch.float64)
    ref, _ = gmm_head_nll(head, hidden, actions, valid)
    (d_ref,) = torch.autograd.grad(ref, [hidden])
    head32, hidden32 = copy.deepcopy(head).float(), hidden.detach().float().requires_grad_(True)
    got, _ = cpu_kernels.gmm_head_nll(head32, hidden32, actions.float(), valid.float())
    (d_got,) = torch.autograd.grad(got, [hidden32])
    assert abs(float(got) - float(ref)) <= 1e-5 * abs(float(ref))
    assert (d_got.double() - d_ref).abs().max() <= 1e-4 * d_ref.abs().max()


def test_lstm_applies_only_where_the_kernels_compute_the_same():
    x = torch.randn(2, 3, 4)
    assert not cpu_kernels.lstm_applies(torch.nn.LSTM(4, 8, batch_first=False), x)
    assert not cpu_kernels.lstm_applies(torch.nn.LSTM(4, 8, batch_first=True, bidirectional=True), x)
    dropout = torch.nn.LSTM(4, 8, 2, batch_first=True, dropout=0.5)
    assert not cpu_kernels.lstm_applies(dropout.train(), x)
    assert not cpu_kernels.lstm_applies(torch.nn.LSTM(4, 8, batch_first=True).half(), x.half())
    assert not cpu_kernels.head_applies(x, cpu_kernels.MAX_MODES + 1)


def test_build_without_a_compiler_returns_none(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("SOFTMIMICGEN_CACHE", str(tmp_path / "cache"))
    assert cpu_kernels.build() is None
    assert "no C compiler" in caplog.text
    assert not (tmp_path / "cache").exists()


@needs_kernels
def test_build_is_cached_and_atomic(tmp_path, monkeypatch):
    monkeypatch.setenv("SOFTMIMICGEN_CACHE", str(tmp_path))
    first = cpu_kernels.build()
    assert first is not None and first.parent == tmp_path / "kernels"
    mtime = first.stat().st_mtime_ns
    assert cpu_kernels.build() == first and first.stat().st_mtime_ns == mtime  # reused, not rebuilt
    assert [p.name for p in first.parent.iterdir()] == [first.name]  # no temporary file left behind


@needs_kernels
def test_policy_loss_and_gradients_match_the_torch_path():
    """BCRNNGMMPolicy.forward with cpu_kernels=True: the loss of the torch path and the same gradients."""
    torch.manual_seed(0)
    policy = _policy(5, 3, rnn_hidden_dim=16, seq_length=6)
    fast = copy.deepcopy(policy)
    fast.config.cpu_kernels = True
    assert not policy.config.cpu_kernels
    batch = {"observation.state": torch.randn(4, 6, 5), "action": torch.rand(4, 6, 3) * 2 - 1,
             "action_is_pad": torch.rand(4, 6) > 0.7}
    ref, _ = policy.forward(batch)
    got, info = fast.forward(batch)
    assert float(got) == pytest.approx(float(ref), rel=1e-5, abs=1e-5)
    assert info["log_likelihood"] == pytest.approx(-float(got))
    ref.backward()
    got.backward()
    for (name, a), b in zip(policy.named_parameters(), fast.parameters(), strict=True):
        torch.testing.assert_close(b.grad, a.grad, rtol=1e-4, atol=1e-6, msg=name)


def test_policy_falls_back_to_torch_with_one_warning_where_kernels_do_not_apply(caplog):
    """cpu_kernels=True with LSTM dropout (the kernels have none): torch's path, the same loss, one warning."""
    policy = _policy(4, 2, rnn_hidden_dim=8, seq_length=3, rnn_dropout=0.5, cpu_kernels=True)
    batch = {"observation.state": torch.randn(2, 3, 4), "action": torch.rand(2, 3, 2) * 2 - 1}
    for _ in range(2):
        torch.manual_seed(5)
        got, _ = policy.forward(batch)
        policy.config.cpu_kernels = False
        torch.manual_seed(5)
        ref, _ = policy.forward(batch)
        policy.config.cpu_kernels = True
        assert torch.equal(got, ref)
    assert caplog.text.count("do not apply here") == 1


def test_build_with_an_unwritable_cache_returns_none(tmp_path, monkeypatch, caplog):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("SOFTMIMICGEN_CACHE", str(blocker))  # <file>/kernels cannot be created
    assert cpu_kernels.build() is None
    assert "SOFTMIMICGEN_CACHE" in caplog.text


@needs_kernels
@pytest.mark.parametrize("flags", [cpu_kernels.FLAG_SETS[-2], cpu_kernels.FLAG_SETS[-1]])
def test_fallback_flag_sets_build_kernels_that_agree(tmp_path, monkeypatch, flags):
    """The portable flag sets (no -march=native; plain -O2), tried where the first fails, build a library whose
    LSTM and head agree with torch's."""
    monkeypatch.setenv("SOFTMIMICGEN_CACHE", str(tmp_path))
    monkeypatch.setattr(cpu_kernels, "FLAG_SETS", (flags,))
    cpu_kernels.load.cache_clear()
    try:
        kernels = cpu_kernels.load()
        assert kernels is not None and kernels.path.parent == tmp_path / "kernels"
        torch.manual_seed(3)
        rnn = torch.nn.LSTM(5, 8, 2, batch_first=True)
        x = torch.randn(3, 4, 5)
        assert (rnn(x)[0] - cpu_kernels.lstm_sequence(rnn, x)).abs().max() <= 2e-5
        head = GMMHead(8, 2, 3, 0.01)
        hidden, actions, valid = torch.randn(12, 8), torch.rand(12, 2) * 2 - 1, torch.ones(12)
        ref, _ = gmm_head_nll(head, hidden, actions, valid)
        got, _ = cpu_kernels.gmm_head_nll(head, hidden, actions, valid)
        assert abs(float(ref.detach()) - float(got.detach())) <= 2e-5 * max(1.0, abs(float(ref.detach())))
    finally:
        cpu_kernels.load.cache_clear()  # the next user builds / loads the default library again
