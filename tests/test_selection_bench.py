"""The selection benchmark's own logic: Wilson intervals, nested source libraries, scene descriptors (no simulation)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from softmimicgen.source import SourceLibrary


def _bench():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "selection.py"
    spec = importlib.util.spec_from_file_location("selection_bench", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["selection_bench"] = module
    spec.loader.exec_module(module)
    return module


bench = _bench()


def test_wilson_interval_closed_forms() -> None:
    z2 = 1.959964**2
    lo, hi = bench.wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(z2 / (10 + z2))  # x = 0: upper bound z^2 / (n + z^2)
    lo, hi = bench.wilson_interval(40, 40)
    assert hi == 1.0 and lo == pytest.approx(40 / (40 + z2))  # x = n: lower bound n / (n + z^2)
    lo, hi = bench.wilson_interval(20, 40)
    assert lo + hi == pytest.approx(1.0) and 0.351 < lo < 0.353  # symmetric about 1/2; 0.3520 by hand


def test_sub_library_keeps_first_episodes_everywhere() -> None:
    eps = [SimpleNamespace(episode_index=i) for i in (2, 0, 1)]
    segs = {("arm", j): [SimpleNamespace(episode_index=e.episode_index) for e in eps] for j in range(2)}
    lib = SourceLibrary("t", None, eps, {"arm": {0: [5], 1: [6], 2: [7]}}, segs, Path("."))
    sub = bench.sub_library(lib, 2)
    assert sorted(e.episode_index for e in sub.episodes) == [0, 1]
    assert sub.boundaries == {"arm": {0: [5], 1: [6]}}
    assert all(sorted(s.episode_index for s in v) == [0, 1] for v in sub.segments.values())
    assert len(lib.episodes) == 3  # the full library is untouched


def test_rope_descriptor_measures_the_bend_of_each_half() -> None:
    n, spacing, turn = 25, 0.02, np.deg2rad(60)
    m = (n - 1) // 2
    pts = np.zeros((n, 3))
    for side, idx in ((0, np.arange(m - 1, -1, -1)), (1, np.arange(m + 1, n))):
        prev, k = pts[m, :2].copy(), len(idx)
        for j, i in enumerate(idx):
            heading = (np.pi if side == 0 else 0.0) + (-turn * (j + 0.5) / k if side == 0 else 0.0)
            prev = prev + spacing * np.array([np.cos(heading), np.sin(heading)])
            pts[i, :2] = prev
    d = bench.describe("franka_rope", pts)
    assert abs(d["bend_other_deg"]) < 1e-9
    assert abs(d["bend_grasped_deg"]) == pytest.approx(60 * (k - 1) / k, abs=1e-6)  # first to last link heading
