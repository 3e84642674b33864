"""``softmimicgen.optim_step.DirectAdamStep``: clip + fused Adam / AdamW + zero_grad, bit for bit torch's path."""

from __future__ import annotations

import copy

import pytest
import torch

from softmimicgen.optim_step import DirectAdamStep


def _model(seed: int = 0) -> torch.nn.Module:
    torch.manual_seed(seed)
    return torch.nn.Sequential(torch.nn.Linear(6, 16), torch.nn.Tanh(), torch.nn.LSTM(16, 8, batch_first=True))


def _loss(model, x):
    return model(x)[0].square().mean()


@pytest.mark.parametrize("opt_class, kwargs", [(torch.optim.Adam, {}), (torch.optim.AdamW, {"weight_decay": 0.1}),
                                                (torch.optim.Adam, {"weight_decay": 0.01})])
@pytest.mark.parametrize("max_norm", [0.05, float("inf")])
def test_direct_step_is_bit_identical_to_torch(opt_class, kwargs, max_norm):
    ref_model = _model()
    model = copy.deepcopy(ref_model)
    ref_opt = opt_class(ref_model.parameters(), lr=1e-2, fused=True, **kwargs)
    opt = opt_class(model.parameters(), lr=1e-2, fused=True, **kwargs)
    params = list(model.parameters())
    assert DirectAdamStep.build(opt, params, max_norm) is None  # no optimizer state yet
    direct = None
    for step in range(8):
        x = torch.randn(3, 5, 6, generator=torch.Generator().manual_seed(step))
        for m in (ref_model, model):
            _loss(m, x).backward()
        ref_norm = torch.nn.utils.clip_grad_norm_(list(ref_model.parameters()), max_norm, foreach=True)
        ref_opt.step()
        ref_opt.zero_grad()
        if direct is None:  # the first step through torch creates the state, as in Trainer.update
            torch.nn.utils.clip_grad_norm_(params, max_norm, foreach=True)
            opt.step()
            opt.zero_grad()
            direct = DirectAdamStep.build(opt, params, max_norm)
            assert direct is not None
        else:
            assert direct()
        assert ref_norm.isfinite()
        for g_ref, g in zip(ref_opt.param_groups, opt.param_groups, strict=True):
            g["lr"] = g_ref["lr"] = 1e-2 / (step + 2)  # a schedule: the direct step reads the group's lr
        assert all(p.grad is None for p in params)
        assert all(torch.equal(a, b) for a, b in zip(ref_model.parameters(), params, strict=True))
    ref_state, state = ref_opt.state_dict()["state"], opt.state_dict()["state"]
    assert ref_state.keys() == state.keys()
    for k in state:
        for name in ("step", "exp_avg", "exp_avg_sq"):
            assert torch.equal(ref_state[k][name], state[k][name])


def test_direct_step_refuses_what_it_does_not_compute():
    model = _model()
    params = list(model.parameters())

    def primed(opt):
        _loss(model, torch.randn(2, 3, 6)).backward()
        opt.step()
        opt.zero_grad()
        return opt

    assert DirectAdamStep.build(primed(torch.optim.Adam(params)), params, 1.0) is None  # per-tensor loop, not fused
    assert DirectAdamStep.build(primed(torch.optim.Adam(params, fused=True, amsgrad=True)), params, 1.0) is None
    assert DirectAdamStep.build(primed(torch.optim.SGD(params, lr=0.1)), params, 1.0) is None
    opt = primed(torch.optim.Adam(params, fused=True))
    handle = opt.register_step_post_hook(lambda *a: None)
    assert DirectAdamStep.build(opt, params, 1.0) is None  # a hook would be skipped
    handle.remove()
    direct = DirectAdamStep.build(opt, params, 1.0)
    assert direct is not None
    before = [p.detach().clone() for p in params]
    assert direct() is False  # no gradients: nothing to do, nothing touched
    assert all(torch.equal(a, b) for a, b in zip(before, params, strict=True))
