"""Pre/post-processors of BC-RNN-GMM: rename -> batch -> device -> normalize (min-max for state, env state and
action, so actions lie in [-1, 1]); unnormalize -> cpu."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_bc_rnn_gmm import BCRNNGMMConfig


def make_bc_rnn_gmm_pre_post_processors(
    config: BCRNNGMMConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
    **kwargs: Any,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """lerobot's default policy pipelines with the config's ``normalization_mapping``."""
    return make_default_pre_post_processors(config, dataset_stats)
