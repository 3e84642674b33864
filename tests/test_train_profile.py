"""benchmarks/train_profile.py --compare-update: every variant runs, the paired speed-up and the picture."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

from softmimicgen.training import record_scripted_dataset

os.environ.setdefault("HF_HUB_OFFLINE", "1")
ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("train_profile", ROOT / "benchmarks" / "train_profile.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_compare_update_variants_and_plot(tmp_path):
    tp = _module()
    data = record_scripted_dataset("toy_reach", tmp_path / "toy", 3, repo_id="local/toy", distribution="target")
    row = tp.compare_update("bc_rnn_gmm_tiny", data, 2, 2, tmp_path / "w", ("fused", "now", "kernels"),
                            {"rnn_hidden_dim": 16})
    assert row["overrides"] == {"rnn_hidden_dim": 16}
    assert row["fused_paired_speedup_cpu"] == 1.0
    for name in ("fused", "now", "kernels"):
        assert row[f"{name}_cpu_steps_per_s"] > 0 and len(row[f"{name}_rounds_cpu_steps_per_s"]) == 2
    # each variant ran its own configuration (one policy config per trainer)
    assert [row[f"{n}_cpu_kernels"] for n in ("fused", "now", "kernels")] == [False, False, True]
    assert [row[f"{n}_direct_step"] for n in ("fused", "now", "kernels")] == [False, True, True]
    tp.plot_compare([row], tmp_path / "p.png", goal=200)
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_a_set_without_a_key_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    tp = _module()
    monkeypatch.setattr("sys.argv", ["train_profile.py", "--dataset", str(tmp_path), "--compare-update",
                                     "--set", "rnn_hidden_dim"])
    with pytest.raises(SystemExit) as exc:
        tp.main()
    assert str(exc.value) == "--set wants KEY=VALUE, got 'rnn_hidden_dim'"
    assert not any(tmp_path.iterdir())  # nothing ran, nothing written
