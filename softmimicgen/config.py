"""Typed generation settings: dataclasses parsed with draccus (as lerobot parses its configs).

* :class:`GenerationConfig`: everything one attempt depends on (hashed into provenance), including the
  registration fit settings :class:`TPSConfig` (mode ``soft``) and :class:`RPMConfig` (mode ``soft-rpm``).
* :class:`GenerateConfig`: the ``softmimicgen generate`` command: a :class:`GenerationConfig` plus where to read and
  write and the run's budget. Its fields are the command-line flags (``--mode=soft``,
  ``--registration.tps.bend_coef=1e-4``) and the keys of a YAML preset; flags on the command line win over the file.

Presets ship inside the package (``softmimicgen/presets/*.yaml``), so ``--config=franka_rope`` works from a wheel
install; ``--config`` also takes a path to any YAML file. Every value is validated when the dataclass is built, so a
bad setting is a one-line :class:`ConfigError` before any file is touched or worker started.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from softmimicgen.sim.spec import SubtaskSpec

MODES = ("soft", "soft-rpm", "mimicgen")
DISTRIBUTIONS = ("source", "target")
ACTION_SPACES = ("eef", "joint")
GRASP_MODES = ("attach", "pinch")
MIMICGEN_SELECTION_K = 3  # MimicGen's default nearest-object selection picks uniformly among the 3 nearest
PRESET_DIR = Path(__file__).resolve().parent / "presets"


class ConfigError(ValueError):
    """A setting has a bad value (one-line message that names the flag)."""


def _finite(value: Any, flag: str, low: float | None = None, low_open: bool = False) -> None:
    """``value`` is a finite real number (``>= low``, or ``> low`` with ``low_open``), else a ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"--{flag} must be a finite number, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ConfigError(f"--{flag} must be {'>' if low_open else '>='} {low}, got {value!r}")


def _integer(value: Any, flag: str, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"--{flag} must be an integer, got {value!r}")
    if value < low:
        raise ConfigError(f"--{flag} must be >= {low}, got {value}")


@dataclass
class TPSConfig:
    """Thin-plate spline on known node correspondences (mode ``soft``); see ``registration.tps.TPSSettings``.

    Attributes:
        bend_coef: weight of the bending energy (lambda, with residual weights 1/N).
        rot_coef: per-axis penalty on the affine part's deviation from a rotation (x, y, z).
        prealign: fit a yaw + translation first, then the spline relative to it.
        normal_offset: metres; > 0 adds virtual nodes along the surface normals (0 = off).
    """

    bend_coef: float = 1e-5
    rot_coef: tuple[float, float, float] = (1e-4, 1e-4, 1e-1)
    prealign: bool = True
    normal_offset: float = 0.0


@dataclass
class RPMConfig:
    """TPS-RPM on correspondence-free point clouds (mode ``soft-rpm``); see ``registration.tps_rpm.TPSRPMSettings``.

    Attributes:
        n_iter: annealing steps.
        bend_init, bend_final: bending weight at the first / last step (geometric in between).
        var_init: correspondence variance at the first step (m^2).
        var_final: variance at the last step (m^2); ``None`` = from the target cloud's point spacing.
        rot_coef: per-axis rotation penalty of both splines.
        outlier_prior, outlier_frac: outlier-bin affinity and mass.
        sinkhorn_iters: balancing sweeps per step.
        max_points: larger clouds are farthest-point sampled to this many points.
        prealign: yaw pre-alignment inside each spline fit.
    """

    n_iter: int = 20
    bend_init: float = 1.0
    bend_final: float = 1e-4
    var_init: float = 1e-2
    var_final: float | None = None
    rot_coef: tuple[float, float, float] = (1e-4, 1e-4, 1e-1)
    outlier_prior: float = 0.1
    outlier_frac: float = 1e-2
    sinkhorn_iters: int = 10
    max_points: int = 300
    prealign: bool = True


@dataclass
class RegistrationConfig:
    """Fit settings per registration kind (``--registration.tps.*``, ``--registration.rpm.*``)."""

    tps: TPSConfig = field(default_factory=TPSConfig)
    rpm: RPMConfig = field(default_factory=RPMConfig)


@dataclass
class GenerationConfig:
    """Everything an attempt depends on (hashed into provenance). Distances in metres, angles in radians."""

    task: str = "franka_rope"
    mode: str = "soft"  # soft | soft-rpm | mimicgen
    seed: int = 0
    distribution: str = "target"  # target (D') | source (D)
    task_kwargs: dict[str, Any] = field(default_factory=dict)  # e.g. {"variant": "half_bent"}
    cameras: bool = True
    image_size: int = 84
    # per-subtask overrides of the task spec (None = the task's default)
    selection_strategy: str | None = None  # registration_cost | nearest_object | random
    selection_k: int | None = None  # top-k random among the best; the spec's default is 1 (argmin, the paper's rule)
    action_noise: float | None = None
    num_interpolation_steps: int | None = None
    num_fixed_steps: int | None = None
    offsets: bool = True  # randomise subtask boundaries within the spec's offset ranges
    # the transition to a warped segment may take more steps than the spec's interpolation steps: never faster than
    # these speeds (m/s, rad/s) - a far jump in 5 steps shakes a held object loose
    max_interpolation_speed: float = 0.4
    max_interpolation_angular_speed: float = 1.6
    settle_steps: int = 10  # hold the final targets; success must hold at the very end
    grasp_point_warp: bool = True  # warp the grasp point, not the wrist
    tracking_threshold: float = 0.06  # m; eef-target distance that counts as a tracking failure ...
    tracking_patience: int = 10  # ... for this many consecutive steps
    grasp_patience: int = 10  # steps after a close command by which the env must report a grasp
    max_condition: float = 10.0  # reject warps whose Jacobian condition number exceeds this
    rpm_points: int = 200  # point-cloud size in soft-rpm mode
    action_space: str = "eef"  # eef (absolute end-effector poses) | joint (the IK's joint-position targets)
    # attach (attach-on-close equality) | pinch (physical friction grasp by the finger pads); None = the mode the
    # source was recorded with (``generate`` resolves it before the first attempt; a different mode is refused)
    grasp_mode: str | None = None
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)  # fit settings per kind

    def __post_init__(self) -> None:
        if isinstance(self.registration, dict):  # plain dicts from Python callers: {"tps": {...}, "rpm": {...}}
            self.registration = registration_from_dict(self.registration)
        self.validate()

    def validate(self) -> None:
        """Raise a one-line :class:`ConfigError` naming the flag of the first bad setting."""
        from softmimicgen.selection import STRATEGIES

        if self.mode not in MODES:
            raise ConfigError(f"--mode: unknown mode {self.mode!r}; choose one of {', '.join(MODES)}")
        if self.distribution not in DISTRIBUTIONS:
            raise ConfigError(f"--distribution must be 'source' or 'target', got {self.distribution!r}")
        if not isinstance(self.task, str) or not self.task:
            raise ConfigError(f"--task must be a task name, got {self.task!r}")
        _integer(self.seed, "seed", 0)
        if not isinstance(self.task_kwargs, dict):
            raise ConfigError(f"--task_kwargs must be a JSON object, got {self.task_kwargs!r}")
        _integer(self.image_size, "image_size", 1)
        if self.selection_strategy is not None and self.selection_strategy not in STRATEGIES:
            raise ConfigError(f"--selection_strategy: unknown strategy {self.selection_strategy!r}; choose one of "
                              f"{', '.join(sorted(STRATEGIES))}")
        if self.selection_k is not None:
            _integer(self.selection_k, "selection_k", 1)
        if self.action_noise is not None:
            _finite(self.action_noise, "action_noise", 0.0)
        for name in ("num_interpolation_steps", "num_fixed_steps"):
            if getattr(self, name) is not None:
                _integer(getattr(self, name), name, 0)
        _integer(self.settle_steps, "settle_steps", 0)
        _finite(self.max_interpolation_speed, "max_interpolation_speed", 0.0, low_open=True)
        _finite(self.max_interpolation_angular_speed, "max_interpolation_angular_speed", 0.0, low_open=True)
        _finite(self.tracking_threshold, "tracking_threshold")
        _integer(self.tracking_patience, "tracking_patience", 1)
        _integer(self.grasp_patience, "grasp_patience", 1)
        _finite(self.max_condition, "max_condition", 1.0)
        _integer(self.rpm_points, "rpm_points", 4)
        if self.action_space not in ACTION_SPACES:
            raise ConfigError(f"--action_space must be one of {', '.join(ACTION_SPACES)}, got {self.action_space!r}")
        if self.grasp_mode is not None and self.grasp_mode not in GRASP_MODES:
            raise ConfigError(f"--grasp_mode must be one of {', '.join(GRASP_MODES)}, got {self.grasp_mode!r}")
        self._validate_registration()

    def _validate_registration(self) -> None:
        from softmimicgen.registration import TPSRPMSettings, TPSSettings

        for kind, settings_cls in (("tps", TPSSettings), ("rpm", TPSRPMSettings)):
            values = self.registration_kwargs(kind)
            for name, value in values.items():
                if isinstance(value, tuple):
                    for v in value:
                        _finite(v, f"registration.{kind}.{name}", 0.0)
                elif value is not None and not isinstance(value, bool):
                    _finite(value, f"registration.{kind}.{name}")
            try:
                settings_cls(**values)
            except (ValueError, TypeError) as e:
                raise ConfigError(f"--registration.{kind}: {e}") from e

    def env_kwargs(self) -> dict[str, Any]:
        """Task-constructor arguments of this config besides cameras: ``task_kwargs``, the action space and the grasp
        mode (only for tasks that take one: see :func:`grasp_mode_kwargs`)."""
        extra = {"action_space": self.action_space} if self.action_space != "eef" else {}
        return {**self.task_kwargs, **extra, **grasp_mode_kwargs(self.task, self.grasp_mode)}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def registration_kwargs(self, kind: str) -> dict[str, Any]:
        """Fit settings for one registration kind (``"tps"`` or ``"rpm"``) as keyword arguments
        (for ``TPSSolver(nodes, **kwargs)`` / ``fit_tps_rpm(src, dst, **kwargs)``)."""
        if kind not in ("tps", "rpm"):
            raise ValueError(f"unknown registration kind {kind!r}; choose 'tps' or 'rpm'")
        values = asdict(getattr(self.registration, kind))
        return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}

    def hash(self) -> str:
        """A short hash of every setting that changes attempts (not output paths, workers or limits)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True, default=str).encode()).hexdigest()[:12]

    def subtask(self, spec: SubtaskSpec) -> SubtaskSpec:
        """The task's subtask spec with this config's overrides applied."""
        over = {
            "selection_strategy": self.selection_strategy,
            "selection_k": self.selection_k,
            "action_noise": self.action_noise,
            "num_interpolation_steps": self.num_interpolation_steps,
            "num_fixed_steps": self.num_fixed_steps,
        }
        spec = replace(spec, **{k: v for k, v in over.items() if v is not None})
        by_cost = spec.selection_strategy == "registration_cost"
        if self.mode == "mimicgen" and self.selection_strategy is None and by_cost:
            # MimicGen has no registration cost: its own default, a uniform pick among the 3 nearest object poses
            spec = replace(spec, selection_strategy="nearest_object",
                           selection_k=MIMICGEN_SELECTION_K if self.selection_k is None else spec.selection_k)
        return spec


def task_grasp_modes(task: str) -> tuple[tuple[str, ...], str]:
    """``(modes, default)``: the grasp modes task ``task`` can be built with and the one it uses by default.

    A task whose constructor takes ``grasp_mode`` (every composed robot task) offers both :data:`GRASP_MODES`, with
    its ``default_grasp_mode``; any other task (the MuJoCo-free toys) has only its fixed ``grasp_mode``.
    """
    import inspect

    from softmimicgen.sim.registry import task_class

    cls = task_class(task)
    takes = False
    for klass in cls.__mro__:  # a task's __init__ may pass grasp_mode on to its base class through **kwargs
        if "__init__" not in vars(klass):
            continue
        try:
            params = inspect.signature(klass.__init__).parameters
        except (TypeError, ValueError):
            break
        takes = "grasp_mode" in params
        if takes or not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            break
    if takes:
        return GRASP_MODES, str(getattr(cls, "default_grasp_mode", GRASP_MODES[0]))
    fixed = str(getattr(cls, "grasp_mode", GRASP_MODES[0]))
    return (fixed,), fixed


def grasp_mode_kwargs(task: str, grasp_mode: str | None) -> dict[str, Any]:
    """Task-constructor arguments that select ``grasp_mode`` (``{}`` for ``None`` or a task without modes).

    Raises a one-line :class:`ConfigError` when the task cannot be built with that mode.
    """
    if grasp_mode is None:
        return {}
    modes, _ = task_grasp_modes(task)
    if grasp_mode not in modes:
        raise ConfigError(f"--grasp_mode={grasp_mode}: task {task!r} has no such grasp mode (it has: "
                          f"{', '.join(modes)})")
    return {"grasp_mode": grasp_mode} if len(modes) > 1 else {}


def resolve_grasp_mode(cfg: GenerationConfig, recorded: str | None, source: str = "the source") -> GenerationConfig:
    """``cfg`` with the grasp mode filled in from the source's: ``recorded`` is the mode stored in the source's
    metadata (``None`` for sources recorded before the mode was stored: those used the task's default).

    A ``cfg.grasp_mode`` that differs from the source's is refused (one-line :class:`ConfigError`): the source's
    gripper timing and grasp heights were made for its mode. Tasks without grasp modes keep ``grasp_mode=None``.
    """
    modes, default = task_grasp_modes(cfg.task)
    recorded = recorded or default
    if cfg.grasp_mode is not None and cfg.grasp_mode != recorded:
        raise ConfigError(f"--grasp_mode={cfg.grasp_mode}: {source} was recorded with grasp_mode={recorded}; "
                          f"generate with --grasp_mode={recorded} (or leave it out), or record a source with "
                          f"`softmimicgen record-source --grasp_mode={cfg.grasp_mode}`")
    if recorded not in modes:
        raise ConfigError(f"{source} was recorded with grasp_mode={recorded}, which task {cfg.task!r} does not "
                          f"have ({', '.join(modes)})")
    return replace(cfg, grasp_mode=recorded if len(modes) > 1 else None)


def registration_from_dict(values: dict[str, Any]) -> RegistrationConfig:
    """A :class:`RegistrationConfig` from ``{"tps": {...}, "rpm": {...}}`` (unknown keys are a ConfigError)."""
    unknown = set(values) - {"tps", "rpm"}
    if unknown:
        raise ConfigError(f"--registration: unknown keys {sorted(unknown)}; known: ['rpm', 'tps']")
    parts: dict[str, Any] = {}
    for kind, cls in (("tps", TPSConfig), ("rpm", RPMConfig)):
        given = dict(values.get(kind) or {})
        names = {f.name for f in fields(cls)}
        bad = set(given) - names
        if bad:
            raise ConfigError(f"--registration.{kind}: unknown keys {sorted(bad)}; known: {sorted(names)}")
        if isinstance(given.get("rot_coef"), int | float):
            given["rot_coef"] = (float(given["rot_coef"]),) * 3
        parts[kind] = cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in given.items()})
    return RegistrationConfig(**parts)


@dataclass
class GenerateConfig(GenerationConfig):
    """The ``softmimicgen generate`` command: attempt settings (inherited) plus input, output and budget.

    Attributes:
        source: source LeRobotDataset (recorded by ``record-source``).
        output: where the generated dataset appears (by rename, only when complete).
        num_demos: successful demos wanted.
        max_attempts: attempt budget.
        workers: worker processes; ``None`` = the number of cores, 0 = inline in this process. Capped at the
            number of cores and of shards.
        shard_size: attempts per shard (the unit of crash safety).
        time_limit_s: stop starting new shards after this many seconds.
        save_failures: keep failed attempts in ``<output>_failures/``.
        overwrite: replace an existing output (never one that overlaps the source, never a live run's files).
        keep_work: keep ``<output>.work/`` after a complete run.
    """

    source: str | None = None
    output: str | None = None
    num_demos: int = 10
    max_attempts: int = 30
    workers: int | None = None
    shard_size: int = 4
    time_limit_s: float | None = None
    save_failures: bool = False
    overwrite: bool = False
    keep_work: bool = False
    #: where shards run: "local" (worker processes, the default) or "ray" (Ray tasks, the ``[ray]`` extra; the same
    #: dataset for the same seed); ray_address: an existing Ray cluster (default: a private local instance)
    executor: str = "local"
    ray_address: str | None = None

    def validate(self) -> None:
        super().validate()
        for key in ("source", "output"):
            value = getattr(self, key)
            if not value or not isinstance(value, str):
                raise ConfigError(f"--{key} is required (a directory path)")
        _integer(self.num_demos, "num_demos", 1)
        _integer(self.max_attempts, "max_attempts", 1)
        if self.workers is not None:
            _integer(self.workers, "workers", 0)
        _integer(self.shard_size, "shard_size", 1)
        if self.time_limit_s is not None:
            _finite(self.time_limit_s, "time_limit_s", 0.0, low_open=True)

    def generation(self) -> GenerationConfig:
        """The attempt settings alone (what provenance hashes)."""
        return GenerationConfig(**{f.name: getattr(self, f.name) for f in fields(GenerationConfig)})

    def resolved_workers(self) -> int:
        return (os.cpu_count() or 1) if self.workers is None else self.workers


def preset_names() -> list[str]:
    """Names of the presets shipped with the package (``--config=<name>``)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def resolve_config_path(value: str) -> Path:
    """``--config`` value -> a YAML file: an existing path, or the name of a shipped preset."""
    path = Path(value)
    if path.is_file():
        return path
    preset = PRESET_DIR / f"{value}.yaml"
    if os.sep not in value and preset.is_file():
        return preset
    if path.exists():
        raise ConfigError(f"--config {value}: not a file")
    raise ConfigError(f"--config {value}: no such file and no preset of that name (presets: "
                      f"{', '.join(preset_names()) or 'none'})")
