"""SoftMimicGen: generate many deformable-object manipulation demos from a few, as LeRobotDatasets.

Importing the package registers one gymnasium id per task (``softmimicgen/<CamelCaseTask>-v0`` and the generic
``softmimicgen/Task-v0``), so the ecosystem's idiom works::

    import gymnasium as gym
    import softmimicgen

    gym.register_envs(softmimicgen)  # a no-op that keeps linters from removing the import (as ale-py)
    env = gym.make("softmimicgen/FrankaRope-v0")

Registration only records entry points: no task module (and no MuJoCo model) is loaded before ``gym.make``.
"""

__version__ = "0.1.0"


def _register_gym_envs() -> None:
    """Register the gym ids of every task (idempotent; skipped if gymnasium is not importable)."""
    try:
        from softmimicgen.sim.envs.gym_env import register_gym_envs
    except ImportError:  # pragma: no cover - gymnasium is a dependency; a broken install should still import
        return
    register_gym_envs()


_register_gym_envs()
