"""Test environment: offline Hub, single-threaded BLAS, headless rendering, local Menagerie models."""

import os
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("SVT_LOG", "1")
_local = Path(__file__).resolve().parents[1].parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and (_local / "franka_emika_panda").is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_local)
