"""Gymnasium envs and the lerobot env plugin for SoftMimicGen tasks.

Importing this package registers the gym ids ``softmimicgen/FrankaRope-v0``, ``softmimicgen/FrankaTowel-v0``,
``softmimicgen/FrankaJenga-v0``, ``softmimicgen/FrankaCubeStack-v0``, ``softmimicgen/ToyReach-v0`` and the generic
``softmimicgen/Task-v0`` (``gym.make("softmimicgen/Task-v0", task="<name>")``). The lerobot ``EnvConfig``
(``softmimicgen``) lives in :mod:`softmimicgen.sim.envs.lerobot_env` and is imported lazily so the gym part does
not need lerobot.
"""

from .gym_env import GENERIC_GYM_ID, GYM_IDS, SoftMimicGenGymEnv, make_task_env, register_gym_envs

register_gym_envs()

__all__ = ["GENERIC_GYM_ID", "GYM_IDS", "SoftMimicGenGymEnv", "make_task_env", "register_gym_envs"]
