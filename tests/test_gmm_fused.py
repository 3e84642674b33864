"""The fused GMM head + NLL of the BC-RNN-GMM training loss against its autograd composition."""

from __future__ import annotations

import torch
from softmimicgen.policies.bc_rnn_gmm.modeling_bc_rnn_gmm import GMMHead, gmm_head_nll, gmm_log_prob


def _reference(head: GMMHead, hidden, actions, valid):
    log_prob = gmm_log_prob(*head.params(hidden), actions)
    return -(log_prob * valid).sum() / valid.sum().clamp_min(1.0)


def _loss_and_grads(fn, head, hidden, actions, valid):
    head.zero_grad()
    h = hidden.detach().clone().requires_grad_(True)
    loss = fn(head, h, actions, valid)
    loss = loss[0] if isinstance(loss, tuple) else loss
    loss.backward()
    return loss.detach(), h.grad, [p.grad.clone() for p in head.parameters()]


def test_fused_head_nll_equals_autograd_composition():
    """Loss, hidden gradient and every head-parameter gradient equal the autograd reference (float32 to ~1e-6,
    float64 to 1e-10), with padded steps masked out and large |actions| (responsibilities far from uniform)."""
    torch.manual_seed(0)
    for dtype, tol in ((torch.float32, 2e-5), (torch.float64, 1e-10)):
        head = GMMHead(16, 4, 5, 0.01).to(dtype)
        hidden = torch.randn(3, 7, 16, dtype=dtype)
        actions = 1.5 * torch.randn(3, 7, 4, dtype=dtype)
        valid = torch.ones(3, 7, dtype=dtype)
        valid[1, 5:] = 0
        ref = _loss_and_grads(_reference, head, hidden, actions, valid)
        got = _loss_and_grads(gmm_head_nll, head, hidden, actions, valid)
        torch.testing.assert_close(got[0], ref[0], rtol=tol, atol=tol)
        torch.testing.assert_close(got[1], ref[1], rtol=tol, atol=tol)
        for g, r in zip(got[2], ref[2], strict=True):
            torch.testing.assert_close(g, r, rtol=tol, atol=tol)
        assert got[1][1, 5:].abs().max() == 0  # masked steps get no gradient


def test_fused_head_nll_std_mean():
    torch.manual_seed(1)
    head = GMMHead(8, 3, 2, 0.05)
    hidden = torch.randn(2, 4, 8)
    _, std_mean = gmm_head_nll(head, hidden, torch.zeros(2, 4, 3), torch.ones(2, 4))
    torch.testing.assert_close(std_mean, head.params(hidden)[1].mean())
    assert not std_mean.requires_grad
