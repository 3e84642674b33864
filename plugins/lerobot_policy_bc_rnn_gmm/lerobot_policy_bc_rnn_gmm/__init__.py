"""lerobot plugin shim: importing it registers ``--policy.type=bc_rnn_gmm``.

lerobot 0.6.1's CLIs (``lerobot-train``, ``lerobot-eval``, ...) import every installed distribution whose name
starts with ``lerobot_policy_`` before they parse flags. The policy itself lives in the main package
(:mod:`softmimicgen.policies.bc_rnn_gmm`); this module only imports it.
"""

from softmimicgen.policies.bc_rnn_gmm import BCRNNGMMConfig, BCRNNGMMPolicy, make_bc_rnn_gmm_pre_post_processors

__all__ = ["BCRNNGMMConfig", "BCRNNGMMPolicy", "make_bc_rnn_gmm_pre_post_processors"]
