"""Small generated toy_reach datasets for the Hub / provenance / gallery tests (seconds, no robot model)."""

from __future__ import annotations

from pathlib import Path

from softmimicgen.config import GenerationConfig
from softmimicgen.recording import record_source
from softmimicgen.run import RunConfig, generate


def toy_source(root: Path) -> Path:
    """Two scripted toy_reach source demos (no cameras)."""
    record_source("toy_reach", root, num_demos=2, seed=0, cameras=False, show_progress=False)
    return root


def toy_generated(source: Path, output: Path, num_demos: int = 3, seed: int = 0) -> Path:
    """A generated toy_reach dataset made in this process (``workers=0``)."""
    run = RunConfig(source=str(source), output=str(output),
                    generation=GenerationConfig(task="toy_reach", mode="soft", seed=seed, cameras=False),
                    num_demos=num_demos, max_attempts=3 * num_demos, workers=0, show_progress=False)
    generate(run)
    return output


def toy_bc_checkpoint(root: Path, num_demos: int, steps: int, batch_size: int, **overrides) -> Path:
    """A bc_rnn_gmm_tiny checkpoint trained ``steps`` steps (fast path) on ``num_demos`` scripted toy_reach demos from
    D'; ``overrides`` are extra policy config fields. Returns its ``pretrained_model`` directory."""
    from softmimicgen.policies.presets import policy_flags

    from softmimicgen.fast_train import fast_train, parse_train_config, train_flags
    from softmimicgen.training import lowdim_input_features, record_scripted_dataset

    data = record_scripted_dataset("toy_reach", root / "toy", num_demos, repo_id="local/toy", distribution="target")
    flags = policy_flags("bc_rnn_gmm_tiny", overrides={"input_features": lowdim_input_features(data), **overrides})
    fast_train(parse_train_config(train_flags(data, flags, steps=steps, seed=0, output_dir=root / "run",
                                              batch_size=batch_size)))
    return root / "run" / "checkpoints" / "last" / "pretrained_model"
