"""A stand-in "real" domain for co-training experiments: a SoftMimicGen gym env with a domain shift.

No real robot is reachable here, so ``recipes/cotrain.py`` measures co-training against a **stand-in**: the same
task seen through :class:`DomainShiftWrapper`, which no generated data comes from. What :class:`DomainShift` can
shift, and how (every model parameter is changed in the compiled ``mujoco.MjModel`` before the task's reset, so the
settling steps of the reset already run in the shifted world):

===================  ======================================================================  ===================
field                what changes                                                            unit
===================  ======================================================================  ===================
``state_noise``      Gaussian noise on ``agent_pos`` (``observation.state``), per element     its own units (m,
                                                                                             6D rotation, 0-1)
``env_noise``        Gaussian noise on ``environment_state`` (object nodes)                  metres
``latency_steps``    every action takes effect this many control steps late (the first       control steps
                     steps repeat the start pose's hold action)
``friction_scale``   sliding friction (first coefficient) of every geom and every flex       factor
                     (MuJoCo combines a contact pair's friction with ``max``, so both sides
                     are scaled)
``damping_scale``    flex damping: ``flex_damping`` and ``flex_edgedamping``                 factor
``object_rgba``      colour of every flex (deformable objects): ``flex_rgba``                RGBA in [0, 1]
``light_offset``     added to every light's position ``light_pos``                           metres (x, y, z)
``light_scale``      multiplies every light's ``light_diffuse``                              factor
``camera_offset``    added to ``cam_pos`` of the world-fixed cameras (not wrist cameras)     metres (x, y, z)
``camera_pitch``     rotates those cameras about their own x axis (tilt up/down)             degrees
``camera_fovy``      added to those cameras' vertical field of view ``cam_fovy``             degrees
===================  ======================================================================  ===================

Every factor and offset is either a number (a fixed "real world") or a ``(low, high)`` range drawn uniformly per
episode from the episode's seed (so the same seed gives the same world).

Object *size* and *stiffness* are build-time parameters and go through the task's constructor (``task_kwargs`` of
:func:`make_shifted_env`, e.g. ``{"rope": RopeConfig(length=0.42, young=9e4)}`` for ``franka_rope``): the rope's
vertex spacing and edge lengths are compiled into the model, and MuJoCo 4 packs a rod's bending/twist coefficients
into ``flex_bending`` together with integer vertex indices, so scaling that array after compilation corrupts the
rod (measured: NaN on the first step). Only flexes' damping is scaled in the compiled model.

Honesty notes. Low-dim policies (``observation.state`` + ``observation.environment_state``, the ``cpu`` profile)
never see a camera: colour, lighting and camera shifts change rendered images only and are inert for them. Tasks
without a MuJoCo model (``toy_reach``) support the observation and latency shifts only. It is a stand-in, not a real
robot: numbers measured with it say how well co-training bridges *this* shift.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

#: a fixed value or a (low, high) range drawn per episode
Value = float | tuple[float, float]
Vec3 = tuple[float, float, float] | tuple[tuple[float, float], tuple[float, float], tuple[float, float]]

_SEED_SALT = 7919  # keeps the shift's draws independent of the task's own use of the episode seed


@dataclass(frozen=True)
class DomainShift:
    """The parameters of a stand-in "real" domain (see the module table for units). Defaults shift nothing."""

    state_noise: float = 0.0
    env_noise: float = 0.0
    latency_steps: int = 0
    friction_scale: Value = 1.0
    damping_scale: Value = 1.0
    object_rgba: tuple[float, float, float, float] | None = None
    light_offset: Vec3 = (0.0, 0.0, 0.0)
    light_scale: Value = 1.0
    camera_offset: Vec3 = (0.0, 0.0, 0.0)
    camera_pitch: Value = 0.0
    camera_fovy: Value = 0.0

    def __post_init__(self) -> None:
        if self.state_noise < 0 or self.env_noise < 0 or self.latency_steps < 0:
            raise ValueError("state_noise, env_noise and latency_steps must be >= 0")
        for name in ("friction_scale", "damping_scale", "light_scale"):
            lo, hi = _range(getattr(self, name))
            if lo < 0 or hi < lo:
                raise ValueError(f"{name} must be >= 0 (a range as (low, high) with low <= high), got "
                                 f"{getattr(self, name)}")
        if self.object_rgba is not None and (len(self.object_rgba) != 4
                                             or not all(0.0 <= c <= 1.0 for c in self.object_rgba)):
            raise ValueError(f"object_rgba must be 4 numbers in [0, 1], got {self.object_rgba}")

    @property
    def changes_model(self) -> bool:
        """Whether any model parameter (physics, colour, light, camera) is shifted."""
        base = DomainShift()
        return any(getattr(self, f.name) != getattr(base, f.name) for f in dataclasses.fields(self)
                   if f.name not in ("state_noise", "env_noise", "latency_steps"))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (tuples become lists)."""
        return json_ready(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DomainShift:
        def tup(v: Any) -> Any:
            return tuple(tup(x) for x in v) if isinstance(v, list | tuple) else v

        return cls(**{k: tup(v) for k, v in values.items()})


def json_ready(value: Any) -> Any:
    """Tuples -> lists, dataclasses -> dicts, recursively (for JSON sidecars and results)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    return value


def _range(value: Value) -> tuple[float, float]:
    if isinstance(value, tuple | list):
        lo, hi = value
        return float(lo), float(hi)
    return float(value), float(value)


def _draw(value: Value, rng: np.random.Generator) -> float:
    lo, hi = _range(value)
    return lo if lo == hi else float(rng.uniform(lo, hi))


def _draw3(value: Vec3, rng: np.random.Generator) -> np.ndarray:
    return np.array([_draw(v, rng) for v in value])


def _quat_about_x(degrees: float) -> np.ndarray:
    half = np.deg2rad(degrees) / 2
    return np.array([np.cos(half), np.sin(half), 0.0, 0.0])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


class ModelShifter:
    """Applies a :class:`DomainShift`'s model parameters to one ``mujoco.MjModel``, always from the nominal values
    saved at construction (so shifts never accumulate over episodes)."""

    _FIELDS = ("geom_friction", "flex_friction", "flex_damping", "flex_edgedamping", "flex_rgba", "light_pos",
               "light_diffuse", "cam_pos", "cam_quat", "cam_fovy")

    def __init__(self, model: Any, cameras: Sequence[int] | None = None):
        self.model = model
        self.nominal = {f: np.array(getattr(model, f), copy=True) for f in self._FIELDS}
        #: shifted cameras: the world-fixed ones (a wrist camera moves with the robot)
        self.cameras = (np.flatnonzero(np.asarray(model.cam_bodyid) == 0) if cameras is None
                        else np.asarray(cameras, dtype=int))

    def apply(self, shift: DomainShift, rng: np.random.Generator) -> dict[str, Any]:
        """Set the model's parameters for one episode; returns the values drawn (factors, metres, degrees)."""
        m, nom = self.model, self.nominal
        for f in self._FIELDS:
            getattr(m, f)[...] = nom[f]
        drawn: dict[str, Any] = {
            "friction_scale": _draw(shift.friction_scale, rng), "damping_scale": _draw(shift.damping_scale, rng),
            "light_offset": _draw3(shift.light_offset, rng),
            "light_scale": _draw(shift.light_scale, rng), "camera_offset": _draw3(shift.camera_offset, rng),
            "camera_pitch": _draw(shift.camera_pitch, rng), "camera_fovy": _draw(shift.camera_fovy, rng),
        }
        m.geom_friction[:, 0] = nom["geom_friction"][:, 0] * drawn["friction_scale"]
        m.flex_friction[:, 0] = nom["flex_friction"][:, 0] * drawn["friction_scale"]
        m.flex_damping[...] = nom["flex_damping"] * drawn["damping_scale"]
        m.flex_edgedamping[...] = nom["flex_edgedamping"] * drawn["damping_scale"]
        if shift.object_rgba is not None:
            m.flex_rgba[...] = np.asarray(shift.object_rgba, dtype=np.float32)
        m.light_pos[...] = nom["light_pos"] + drawn["light_offset"]
        m.light_diffuse[...] = np.clip(nom["light_diffuse"] * drawn["light_scale"], 0.0, 1.0)
        tilt = _quat_about_x(drawn["camera_pitch"])
        for c in self.cameras:
            m.cam_pos[c] = nom["cam_pos"][c] + drawn["camera_offset"]
            q = _quat_mul(nom["cam_quat"][c], tilt)
            m.cam_quat[c] = q / np.linalg.norm(q)
            m.cam_fovy[c] = nom["cam_fovy"][c] + drawn["camera_fovy"]
        return {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in drawn.items()}


class DomainShiftWrapper(gym.Wrapper):
    """A :class:`DomainShift` around a :class:`~softmimicgen.sim.envs.gym_env.SoftMimicGenGymEnv`.

    ``info["domain_shift"]`` of ``reset`` holds the model parameters drawn for the episode.
    """

    def __init__(self, env: gym.Env, shift: DomainShift | None = None, **shift_fields: Any):
        super().__init__(env)
        self.shift = shift if shift is not None else DomainShift(**shift_fields)
        if shift is not None and shift_fields:
            raise TypeError("give a DomainShift or its fields, not both")
        self._rng = np.random.default_rng(0)
        self._queue: deque[np.ndarray] = deque()
        model = getattr(self.env.unwrapped.task_env, "model", None)
        if self.shift.changes_model and model is None:
            raise ValueError(f"task {self.env.unwrapped.task!r} has no MuJoCo model: only state_noise, env_noise "
                             "and latency_steps can be shifted")
        self.shifter = ModelShifter(model) if model is not None and self.shift.changes_model else None

    @property
    def state_noise(self) -> float:
        return self.shift.state_noise

    @property
    def env_noise(self) -> float:
        return self.shift.env_noise

    @property
    def latency_steps(self) -> int:
        return self.shift.latency_steps

    def _noisy(self, obs: dict[str, Any]) -> dict[str, Any]:
        out = dict(obs)
        if self.state_noise and "agent_pos" in out:
            out["agent_pos"] = (out["agent_pos"] + self._rng.normal(0, self.state_noise, out["agent_pos"].shape)
                                ).astype(np.float32)
        if self.env_noise and "environment_state" in out:
            es = out["environment_state"]
            out["environment_state"] = (es + self._rng.normal(0, self.env_noise, es.shape)).astype(np.float32)
        return out

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._rng = np.random.default_rng(None if seed is None else seed + _SEED_SALT)
        drawn = self.shifter.apply(self.shift, self._rng) if self.shifter is not None else {}
        obs, info = self.env.reset(seed=seed, options=options)
        task = self.env.unwrapped.task_env
        hold = task.target_to_action({a: task.eef_pose(a) for a in task.arms}, {a: task.gripper(a) for a in task.arms})
        self._queue = deque([np.asarray(hold, np.float32)] * self.latency_steps)
        return self._noisy(obs), {**info, "domain_shift": drawn}

    def step(self, action: np.ndarray):
        self._queue.append(np.asarray(action, np.float32))
        obs, reward, terminated, truncated, info = self.env.step(self._queue.popleft())
        return self._noisy(obs), reward, terminated, truncated, info


def make_shifted_env(task: str, shift: DomainShift | None = None, task_kwargs: dict[str, Any] | None = None,
                     **env_kwargs: Any) -> DomainShiftWrapper:
    """The stand-in "real" env of ``task``: ``SoftMimicGenGymEnv(task, task_kwargs=..., **env_kwargs)`` (state-only
    observations unless ``cameras`` is given) through :class:`DomainShiftWrapper`.

    ``shift`` defaults to the :class:`DomainShift` fields among ``env_kwargs``; ``task_kwargs`` carry the
    build-time shifts such as object size."""
    from .gym_env import SoftMimicGenGymEnv

    fields = {f.name for f in dataclasses.fields(DomainShift)}
    shift_fields = {k: env_kwargs.pop(k) for k in list(env_kwargs) if k in fields}
    if shift is None:
        shift = DomainShift(**shift_fields)
    elif shift_fields:
        raise TypeError("give a DomainShift or its fields, not both")
    env_kwargs.setdefault("cameras", ())
    return DomainShiftWrapper(SoftMimicGenGymEnv(task, task_kwargs=task_kwargs, **env_kwargs), shift)
