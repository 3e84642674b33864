"""Policy presets: ``configs/policy/<name>.yaml`` -> lerobot-train / evaluation settings.

A preset file has a ``policy`` section (fields of the lerobot policy config, ``type`` included), an optional
``eval_policy`` section (policy fields overridden at evaluation, e.g. DDIM with few steps) and the training scale
(``batch_size``, ``steps``, ``eval_freq`` in optimizer steps, ``eval_episodes`` rollouts).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

#: ``configs/policy`` of the source checkout (the package is installed in editable mode)
PRESET_DIR = Path(__file__).resolve().parents[1] / "configs" / "policy"

PRESETS = (
    "bc_rnn_gmm_lowdim",
    "bc_rnn_gmm_image",
    "bc_rnn_gmm_tiny",
    "diffusion_paper",
    "diffusion_tiny",
)


@dataclass
class Preset:
    """A parsed preset. ``policy`` / ``eval_policy`` map config field -> value."""

    name: str
    policy: dict[str, Any]
    eval_policy: dict[str, Any] = field(default_factory=dict)
    batch_size: int = 32
    steps: int = 1000
    eval_freq: int = 500
    eval_episodes: int = 20

    @property
    def policy_type(self) -> str:
        return str(self.policy["type"])


def load_preset(name_or_path: str | Path) -> Preset:
    """Load ``configs/policy/<name>.yaml`` (or a path to such a file)."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = PRESET_DIR / f"{name_or_path}.yaml"
    data = yaml.safe_load(path.read_text())
    return Preset(name=path.stem, **data)


def _cli_value(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ",".join(_cli_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return json.dumps(value)
    return str(value)


def to_flags(section: dict[str, Any], prefix: str = "policy") -> list[str]:
    """``{"horizon": 16}`` -> ``["--policy.horizon=16"]`` (lists as ``[a,b]``, dicts as JSON, None as null)."""
    return [f"--{prefix}.{k}={_cli_value(v)}" for k, v in section.items()]


def policy_flags(name: str, *, device: str = "cpu", overrides: dict[str, Any] | None = None) -> list[str]:
    """lerobot-train flags for a preset: ``--policy.*`` plus ``--batch_size``."""
    preset = load_preset(name)
    section = {**preset.policy, "device": device, **(overrides or {})}
    return [*to_flags(section), f"--batch_size={preset.batch_size}"]


def eval_overrides(name: str) -> dict[str, Any]:
    """Policy config fields to override at evaluation (e.g. ``noise_scheduler_type="DDIM"``)."""
    return dict(load_preset(name).eval_policy)
