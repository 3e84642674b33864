"""The built wheel contains every package under its namespaced import name (``softmimicgen.sim``, ...)."""

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"softmimicgen": "softmimicgen", "sim": "softmimicgen/sim", "policies": "softmimicgen/policies"}


def test_wheel_contains_every_package(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp_path)], check=True, cwd=tmp_path)
    wheel = next(tmp_path.glob("softmimicgen-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = set()
    for folder, package in FOLDERS.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            sub = init.parent.relative_to(ROOT / folder).as_posix()
            expected.add(f"{package}/{sub}/__init__.py".replace("/./", "/"))
    missing = sorted(e for e in expected if e not in names)
    assert not missing, f"packages missing from the wheel: {missing}"
    assert not any(n.startswith(("sim/", "policies/")) for n in names), "generic top-level names leaked"
    assert any(n.endswith("entry_points.txt") for n in names)
    # the C source the BC-RNN-GMM training kernels are compiled from on first use
    assert "softmimicgen/policies/bc_rnn_gmm/cpu_kernels.c" in names
