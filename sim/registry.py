"""Task registry: ``make_task(name, **kwargs) -> TaskEnv``.

Every module ``softmimicgen.sim.tasks.<name>`` is a task named ``<name>``; ``TASKS`` lists them without importing
any (so ``make_task("franka_rope")`` never imports the towel code). A task module registers its class with
``@register_task("<name>")``; importing it on first use fills the registry.

Tasks come from this registry only: a task name is never a module path, so no config (a YAML preset, lerobot's
``--env.task``, a downloaded ``train_config.json``) can make SoftMimicGen import and call arbitrary code. A third-party
package adds tasks in one of two explicit ways:

* by import: its module calls ``@register_task("my_task")`` and the user imports it before ``make_task``;
* by an entry point in the group ``softmimicgen.tasks`` of its installed metadata, named like the task::

      [project.entry-points."softmimicgen.tasks"]
      my_task = "my_package.tasks:MyTask"

  ``make_task("my_task")`` loads that entry point (and only that one) on first use. Installing a package is the
  user's decision; naming a task in a config only picks among what is installed.
"""

from __future__ import annotations

import importlib
import pkgutil
import re
from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path

from .base import TaskEnv

_TASKS_PACKAGE = __name__.rsplit(".", 1)[0] + ".tasks"
_REGISTRY: dict[str, Callable[..., TaskEnv]] = {}
#: entry-point group third-party packages register tasks in
ENTRY_POINT_GROUP = "softmimicgen.tasks"
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _discover() -> list[str]:
    folder = Path(__file__).resolve().parent / "tasks"
    return sorted(m.name for m in pkgutil.iter_modules([str(folder)]) if not m.name.startswith("_"))


#: names of the known tasks (modules in ``sim/tasks``), sorted
TASKS: tuple[str, ...] = tuple(_discover())


def _entry_point_tasks() -> dict[str, object]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def known_tasks() -> list[str]:
    """Every task name ``make_task`` accepts: built-in modules, registered classes and entry points."""
    return sorted(set(TASKS) | set(_REGISTRY) | set(_entry_point_tasks()))


def register_task(name: str) -> Callable[[type], type]:
    """Class decorator: ``@register_task("franka_rope")``."""

    def deco(cls: type) -> type:
        _REGISTRY[name] = cls
        return cls

    return deco


def task_class(name: str) -> Callable[..., TaskEnv]:
    """The registered constructor of task ``name`` (imports its module or entry point on first use).

    Raises ``ValueError`` (one line) for a name that is not a registered task, including anything that looks like a
    module path (``"package.module:Callable"``): tasks come from the registry only.
    """
    if name in _REGISTRY:
        return _REGISTRY[name]
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"task {name!r} is not a task name: tasks come from the task registry only, never from a "
                         f"module path; known tasks: {', '.join(known_tasks())}")
    if name in TASKS:
        importlib.import_module(f"{_TASKS_PACKAGE}.{name}")
        if name not in _REGISTRY:
            raise ValueError(f"module {_TASKS_PACKAGE}.{name} did not register a task named {name!r}")
        return _REGISTRY[name]
    ep = _entry_point_tasks().get(name)
    if ep is None:
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(known_tasks())}")
    obj = ep.load()  # type: ignore[attr-defined]
    _REGISTRY.setdefault(name, obj)  # a module that registered itself on import keeps its own entry
    return _REGISTRY[name]


def make_task(name: str, **kwargs) -> TaskEnv:
    """Build the task ``name`` (constructor ``kwargs``, e.g. ``cameras=()``)."""
    return task_class(name)(**kwargs)
