"""One import that registers every SoftMimicGen plugin with lerobot: the ``softmimicgen`` env type and the
``bc_rnn_gmm`` policy type.

``make install`` also installs two tiny plugin distributions (``plugins/lerobot_policy_bc_rnn_gmm``,
``plugins/lerobot_env_softmimicgen``) that lerobot 0.6.1 imports by itself (``register_third_party_plugins``), so
``lerobot-train --policy.type=bc_rnn_gmm`` and ``lerobot-eval --env.type=softmimicgen`` need no flag. Installed
without them, name this package (lerobot imports it and its submodules before parsing)::

    lerobot-train --env.discover_packages_path=softmimicgen.lerobot_plugin --policy.type=bc_rnn_gmm ...
    lerobot-eval  --env.discover_packages_path=softmimicgen.lerobot_plugin --env.type=softmimicgen \
        --env.task=franka_rope --policy.path=outputs/.../pretrained_model

(``--policy.discover_packages_path`` must not be combined with ``--policy.path`` in lerobot-eval.)
"""

from softmimicgen.policies.bc_rnn_gmm import BCRNNGMMConfig, BCRNNGMMPolicy
from softmimicgen.sim.envs.lerobot_env import SoftMimicGenEnvConfig

__all__ = ["BCRNNGMMConfig", "BCRNNGMMPolicy", "SoftMimicGenEnvConfig"]
