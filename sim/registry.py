"""Task registry: ``make_task(name, **kwargs) -> TaskEnv``.

Every module ``softmimicgen.sim.tasks.<name>`` is a task named ``<name>``; ``TASKS`` lists them without importing
any (so ``make_task("franka_rope")`` never imports the towel code). A task module registers its class with
``@register_task("<name>")``; importing it on first use fills the registry. Extra tasks from elsewhere can call
:func:`register_task` too.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from pathlib import Path

from .base import TaskEnv

_TASKS_PACKAGE = __name__.rsplit(".", 1)[0] + ".tasks"
_REGISTRY: dict[str, Callable[..., TaskEnv]] = {}


def _discover() -> list[str]:
    folder = Path(__file__).resolve().parent / "tasks"
    return sorted(m.name for m in pkgutil.iter_modules([str(folder)]) if not m.name.startswith("_"))


#: names of the known tasks (modules in ``sim/tasks``), sorted
TASKS: tuple[str, ...] = tuple(_discover())


def known_tasks() -> list[str]:
    return sorted(set(TASKS) | set(_REGISTRY))


def register_task(name: str) -> Callable[[type], type]:
    """Class decorator: ``@register_task("franka_rope")``."""

    def deco(cls: type) -> type:
        _REGISTRY[name] = cls
        return cls

    return deco


def make_task(name: str, **kwargs) -> TaskEnv:
    """Build the task ``name`` (constructor ``kwargs``, e.g. ``cameras=()``)."""
    if name not in _REGISTRY:
        if name not in TASKS:
            raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(known_tasks())}")
        importlib.import_module(f"{_TASKS_PACKAGE}.{name}")
        if name not in _REGISTRY:
            raise ValueError(f"module {_TASKS_PACKAGE}.{name} did not register a task named {name!r}")
    return _REGISTRY[name](**kwargs)
