"""lerobot plugin shim: importing it registers ``--env.type=softmimicgen`` and the gym ids of every task.

lerobot 0.6.1's CLIs import every installed distribution whose name starts with ``lerobot_env_`` before they parse
flags. The env config lives in the main package (:mod:`softmimicgen.sim.envs.lerobot_env`); this module only
imports it.
"""

from softmimicgen.sim.envs.lerobot_env import SoftMimicGenEnvConfig

__all__ = ["SoftMimicGenEnvConfig"]
