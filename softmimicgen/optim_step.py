"""Gradient-norm clip + fused Adam / AdamW step + ``zero_grad`` in a handful of kernel calls, bit for bit.

``clip_grad_norm_(foreach=True)`` + ``optimizer.step()`` + ``optimizer.zero_grad()`` spend ~0.9 ms of Python per
step on the tiny BC-RNN-GMM's 14 parameter tensors (grouping tensors by device, hooks, profiler records, building
the state lists again every step), against ~0.1 ms of arithmetic. :class:`DirectAdamStep` caches those lists once
and calls the same kernels in the same order - ``_foreach_norm`` / ``vector_norm`` / ``clamp`` / ``_foreach_mul_``,
then per parameter group ``_foreach_add_`` on the step counts and ``_fused_adam_`` (``_fused_adamw_``) - so the
parameters and the optimizer state are bit-identical to torch's path (``tests/test_fast_train.py``), and the
optimizer's ``state`` / ``state_dict`` (lerobot's checkpoints) stay what torch would have written.

Built only where it is exactly that computation: a torch ``Adam`` / ``AdamW`` with ``fused=True`` (see
:func:`softmimicgen.fast_train.fuse_optimizer`), no amsgrad / maximize / capturable / differentiable, float lr,
every parameter on the CPU with one dtype, no optimizer hooks, and the state already initialised (so the first step
runs through ``optimizer.step()``). :meth:`DirectAdamStep.__call__` returns ``False`` without touching anything when
a step is not that computation (a parameter without a gradient, a tensor lr); the caller then takes torch's path.
It holds the optimizer's state tensors: after ``optimizer.load_state_dict`` (which replaces them) build it again.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor


def _has_hooks(optimizer: Any) -> bool:
    from torch.optim import optimizer as optim_module

    return bool(getattr(optimizer, "_optimizer_step_pre_hooks", None)
                or getattr(optimizer, "_optimizer_step_post_hooks", None)
                or getattr(optim_module, "_global_optimizer_pre_hooks", None)
                or getattr(optim_module, "_global_optimizer_post_hooks", None))


class DirectAdamStep:
    """clip + step + zero_grad for one (optimizer, parameter list, max norm); build with :meth:`build`."""

    def __init__(self, optimizer: Any, clip_params: list[Tensor], max_norm: float, groups: list[dict[str, Any]]):
        self.optimizer = optimizer
        self.clip_params = clip_params
        self.max_norm = float(max_norm)
        self.groups = groups  # per param group: the group dict and its cached parameter / state lists

    @classmethod
    def build(cls, optimizer: Any, clip_params: Sequence[Tensor], max_norm: float) -> DirectAdamStep | None:
        """The direct step for this optimizer, or ``None`` where it would not be torch's computation exactly."""
        if type(optimizer) not in (torch.optim.Adam, torch.optim.AdamW) or _has_hooks(optimizer):
            return None
        if not (hasattr(torch, "_fused_adam_") and hasattr(torch, "_fused_adamw_") and hasattr(torch, "_foreach_norm")):
            return None
        clip_params = list(clip_params)
        every = clip_params + [p for g in optimizer.param_groups for p in g["params"]]
        if not clip_params or any(p.device.type != "cpu" or p.dtype != every[0].dtype for p in every):
            return None
        groups = []
        for group in optimizer.param_groups:
            if not group.get("fused") or group.get("foreach") or group.get("amsgrad") or group.get("maximize"):
                return None
            if group.get("capturable") or group.get("differentiable") or isinstance(group["lr"], Tensor):
                return None
            if any(isinstance(b, Tensor) for b in group["betas"]):
                return None
            params = [p for p in group["params"] if p.requires_grad]
            states = [optimizer.state.get(p, {}) for p in params]
            if any(not all(k in s for k in ("step", "exp_avg", "exp_avg_sq")) for s in states):
                return None  # state not initialised yet: let optimizer.step() create it
            decoupled = type(optimizer) is torch.optim.AdamW or bool(group.get("decoupled_weight_decay"))
            groups.append({"group": group, "params": params, "steps": [s["step"] for s in states],
                           "exp_avgs": [s["exp_avg"] for s in states],
                           "exp_avg_sqs": [s["exp_avg_sq"] for s in states],
                           "fn": torch._fused_adamw_ if decoupled else torch._fused_adam_})
        return cls(optimizer, clip_params, max_norm, groups)

    @torch.no_grad()
    def __call__(self) -> bool:
        """clip_grad_norm_ + optimizer.step() + optimizer.zero_grad(); ``False`` (nothing done) if it does not apply."""
        grads = [p.grad for p in self.clip_params]
        if any(g is None for g in grads) or any(isinstance(e["group"]["lr"], Tensor) for e in self.groups):
            return False
        for entry in self.groups:
            if any(p.grad is None for p in entry["params"]):
                return False
        # torch.nn.utils.clip_grad_norm_(foreach=True): norms of the norms, one clamped factor
        norms = torch._foreach_norm(grads, 2.0)
        total = torch.linalg.vector_norm(torch.stack(norms), 2.0)
        torch._foreach_mul_(grads, torch.clamp(self.max_norm / (total + 1e-6), max=1.0))
        # torch.optim.adam._fused_adam, one device / dtype group
        for entry in self.groups:
            group = entry["group"]
            beta1, beta2 = group["betas"]
            torch._foreach_add_(entry["steps"], 1)
            entry["fn"](entry["params"], [p.grad for p in entry["params"]], entry["exp_avgs"], entry["exp_avg_sqs"],
                        [], entry["steps"], amsgrad=False, lr=group["lr"], beta1=beta1, beta2=beta2,
                        weight_decay=group["weight_decay"], eps=group["eps"], maximize=False, grad_scale=None,
                        found_inf=None)
        for p in self.clip_params:  # optimizer.zero_grad(set_to_none=True)
            p.grad = None
        for entry in self.groups:
            for p in entry["params"]:
                p.grad = None
        return True
