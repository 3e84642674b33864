"""One import that registers every SoftMimicGen plugin with lerobot: the ``softmimicgen`` env type and the
``bc_rnn_gmm`` policy type.

Use it from the lerobot CLIs (lerobot 0.6.1 imports the package and its submodules before parsing)::

    lerobot-train --env.discover_packages_path=softmimicgen.lerobot_plugin --policy.type=bc_rnn_gmm ...
    lerobot-eval  --env.discover_packages_path=softmimicgen.lerobot_plugin --env.type=softmimicgen \
        --env.task=franka_rope --policy.path=outputs/.../pretrained_model

(``--policy.discover_packages_path`` must not be combined with ``--policy.path`` in lerobot-eval.)
"""

from softmimicgen.policies.bc_rnn_gmm import BCRNNGMMConfig, BCRNNGMMPolicy
from softmimicgen.sim.envs.lerobot_env import SoftMimicGenEnvConfig

__all__ = ["BCRNNGMMConfig", "BCRNNGMMPolicy", "SoftMimicGenEnvConfig"]
