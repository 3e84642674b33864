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
