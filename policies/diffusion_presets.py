"""Diffusion Policy presets for lerobot's built-in ``diffusion`` policy (``configs/policy/diffusion_*.yaml``).

``paper``: Chi et al. 2023 (horizon 16, 2 observation steps, 8 action steps, U-Net 512/1024/2048, group norm,
76x76 random crop, no ImageNet download, DDPM 100 steps for training and evaluation; no EMA: lerobot 0.6.1 has
none). ``tiny``: a CPU model for low-dim CPU runs: U-Net 32/64, 2 observation steps, horizon 8, 4 actions executed per
chunk, trained with DDPM (50 timesteps) for 12,000 steps of batch 32, evaluated with DDIM 10 steps (as good as the
50-step DDPM chain on 20 franka_rope D' rollouts, 9/20 vs 10/20, at 0.4x the CPU time per rollout; see
``configs/policy/diffusion_tiny.yaml`` and ``recipes/diffusion_cpu_rope.py``).
"""

from __future__ import annotations

from typing import Any

from .presets import eval_overrides, load_preset, policy_flags

DIFFUSION_PRESETS = {"paper": "diffusion_paper", "tiny": "diffusion_tiny"}


def diffusion_flags(
    preset: str = "paper", *, device: str = "cpu", overrides: dict[str, Any] | None = None
) -> list[str]:
    """lerobot-train flags (``--policy.type=diffusion --policy.horizon=16 ...``) for ``paper`` or ``tiny``."""
    return policy_flags(DIFFUSION_PRESETS.get(preset, preset), device=device, overrides=overrides)


def diffusion_eval_overrides(preset: str = "paper") -> dict[str, Any]:
    """Evaluation-time overrides (the denoising chain used in rollouts)."""
    return eval_overrides(DIFFUSION_PRESETS.get(preset, preset))


def diffusion_eval_flags(preset: str = "paper") -> list[str]:
    """The same overrides as lerobot-eval flags (``--policy.noise_scheduler_type=DDPM ...``)."""
    from .presets import to_flags

    return to_flags(diffusion_eval_overrides(preset))


__all__ = ["DIFFUSION_PRESETS", "diffusion_eval_flags", "diffusion_eval_overrides", "diffusion_flags", "load_preset"]
