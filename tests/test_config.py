"""Typed generation configs: one dataclass gives the YAML keys and the flags (draccus), every setting (TPS / TPS-RPM
included) reaches the code that uses it, and the presets ship inside the wheel."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from softmimicgen.cli import parse_generate
from softmimicgen.config import (
    PRESET_DIR,
    ConfigError,
    GenerateConfig,
    GenerationConfig,
    RPMConfig,
    TPSConfig,
    preset_names,
)
from softmimicgen.registration import TPSRPMSettings, TPSSettings

ROOT = Path(__file__).resolve().parents[1]
IO = ["--source=s", "--output=o"]


def _leaves(cls: type, prefix: str = "") -> list[tuple[str, dataclasses.Field]]:
    out = []
    for f in dataclasses.fields(cls):
        sub = f.default_factory if f.default_factory is not dataclasses.MISSING else None  # type: ignore[misc]
        if dataclasses.is_dataclass(sub):
            out += _leaves(sub, f"{prefix}{f.name}.")
        else:
            out.append((prefix + f.name, f))
    return out


def test_registration_defaults_are_the_solvers_defaults():
    for ours, theirs, skip in ((TPSConfig(), TPSSettings(), {"weights"}), (RPMConfig(), TPSRPMSettings(), set())):
        names = {f.name for f in dataclasses.fields(theirs)} - skip
        assert {f.name for f in dataclasses.fields(ours)} == names
        for name in names:
            assert np.all(np.asarray(getattr(ours, name)) == np.asarray(getattr(theirs, name))), name


def test_generate_is_still_a_generation_config():
    from softmimicgen.generator import GenerationConfig as FromGenerator

    assert FromGenerator is GenerationConfig and issubclass(GenerateConfig, GenerationConfig)
    cfg, _ = parse_generate(IO + ["--mode=soft-rpm", "--seed=4"])
    gen = cfg.generation()
    assert type(gen) is GenerationConfig and gen.mode == "soft-rpm" and gen.seed == 4
    assert gen.hash() == GenerationConfig(mode="soft-rpm", seed=4).hash() != GenerationConfig().hash()


@pytest.mark.parametrize("name", [n for n, _ in _leaves(GenerateConfig)])
def test_every_setting_is_a_flag(name):
    """Each leaf field of the dataclass is reachable from the command line (a valid non-default value sticks)."""
    values = {"task": "toy_reach", "mode": "mimicgen", "seed": "7", "distribution": "source",
              "task_kwargs": '{"success_radius": 0.05}', "cameras": "false", "image_size": "32",
              "selection_strategy": "random", "selection_k": "2", "action_noise": "0.01",
              "num_interpolation_steps": "3", "num_fixed_steps": "2", "offsets": "false",
              "max_interpolation_speed": "0.3", "max_interpolation_angular_speed": "1.0", "settle_steps": "4",
              "grasp_point_warp": "false", "tracking_threshold": "0.05", "tracking_patience": "3",
              "grasp_patience": "4", "max_condition": "20", "rpm_points": "100", "action_space": "joint",
              "grasp_mode": "pinch",
              "registration.tps.bend_coef": "0.001", "registration.tps.rot_coef": "[0.1, 0.2, 0.3]",
              "registration.tps.prealign": "false", "registration.tps.normal_offset": "0.01",
              "registration.rpm.n_iter": "5", "registration.rpm.bend_init": "0.5",
              "registration.rpm.bend_final": "0.001", "registration.rpm.var_init": "0.02",
              "registration.rpm.var_final": "0.0001", "registration.rpm.rot_coef": "[0.1, 0.1, 0.1]",
              "registration.rpm.outlier_prior": "0.2", "registration.rpm.outlier_frac": "0.02",
              "registration.rpm.sinkhorn_iters": "5", "registration.rpm.max_points": "100",
              "registration.rpm.prealign": "false", "source": "elsewhere", "output": "there", "num_demos": "3",
              "max_attempts": "9", "workers": "1", "shard_size": "2", "time_limit_s": "60",
              "save_failures": "true", "overwrite": "true", "keep_work": "true",
              "executor": "ray", "ray_address": "ray://head:10001"}
    assert name in values, f"new setting {name}: add it to this test"
    cfg, _ = parse_generate(IO + [f"--{name}={values[name]}"])
    default = GenerateConfig(source="s", output="o")
    got, base = cfg, default
    for part in name.split("."):
        got, base = getattr(got, part), getattr(base, part)
    assert got != base, f"--{name} did not change the setting"


def test_yaml_and_flags_come_from_the_same_dataclass(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("task: toy_reach\nnum_demos: 5\nregistration:\n  tps:\n    bend_coef: 1.0e-3\n  rpm:\n"
                    "    n_iter: 4\n")
    cfg, used = parse_generate(IO + [f"--config={path}", "--num_demos=6", "--registration.rpm.n_iter=3"])
    assert used == path
    assert (cfg.task, cfg.num_demos) == ("toy_reach", 6)  # the flag wins over the file
    assert cfg.generation().registration_kwargs("tps")["bend_coef"] == 1e-3
    assert cfg.generation().registration_kwargs("rpm")["n_iter"] == 3


def test_registration_settings_reach_the_solvers():
    """``registration_kwargs`` feeds TPSSolver / fit_tps_rpm: a changed setting changes the fit."""
    from softmimicgen.registration import TPSSolver, fit_tps_rpm

    rng = np.random.default_rng(0)
    src = rng.uniform(-0.1, 0.1, (30, 3))
    dst = src + 0.02 * np.sin(8 * src[:, [1, 2, 0]])
    stiff = GenerationConfig(registration={"tps": {"bend_coef": 1.0}})
    costs = [TPSSolver(src, **cfg.registration_kwargs("tps")).fit(dst).cost for cfg in (GenerationConfig(), stiff)]
    assert costs[0] != pytest.approx(costs[1])
    short = GenerationConfig(registration={"rpm": {"n_iter": 2, "max_points": 20}})
    warp = fit_tps_rpm(src, dst, **short.registration_kwargs("rpm"))
    assert np.isfinite(warp.cost)
    assert GenerationConfig(registration={"rpm": {"rot_coef": 0.5}}).registration.rpm.rot_coef == (0.5, 0.5, 0.5)
    with pytest.raises(ConfigError, match="registration.tps: unknown keys"):
        GenerationConfig(registration={"tps": {"bend": 1.0}})
    with pytest.raises(ConfigError, match="--registration.rpm"):
        GenerationConfig(registration={"rpm": {"var_init": 0.0}})


@pytest.mark.parametrize("name", ["franka_rope", "franka_towel", "franka_jenga", "franka_cube_stack"])
def test_presets_parse_and_the_checkout_paths_point_at_them(name):
    assert name in preset_names()
    cfg, path = parse_generate(IO + [f"--config={name}"])
    assert path == PRESET_DIR / f"{name}.yaml" and cfg.task == name and cfg.num_demos == 1000
    assert cfg.registration == GenerationConfig().registration  # the presets spell out the defaults
    checkout = ROOT / "configs" / "generate" / f"{name}.yaml"
    assert checkout.resolve() == (PRESET_DIR / f"{name}.yaml").resolve()
    assert parse_generate(IO + [f"--config={checkout}"])[0] == cfg


def test_presets_work_from_a_wheel_install(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp_path)], check=True, cwd=tmp_path)
    wheel = next(tmp_path.glob("softmimicgen-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {f"softmimicgen/presets/{n}.yaml" for n in preset_names()} <= names
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = ("import softmimicgen.config as c, softmimicgen.cli as cli; "
            "cfg, p = cli.parse_generate(['--config=franka_towel', '--source=s', '--output=o']); "
            "print(c.__file__); print(p); print(cfg.task)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin", "HF_HUB_OFFLINE": "1"}, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    module, preset, task = res.stdout.split()
    assert module.startswith(str(site)) and preset.startswith(str(site)) and task == "franka_towel"
