"""BC-RNN-GMM as a lerobot policy plugin (``--policy.type=bc_rnn_gmm``).

Import this package (or ``softmimicgen.lerobot_plugin``) to register the config with lerobot.
"""

from .configuration_bc_rnn_gmm import BCRNNGMMConfig
from .modeling_bc_rnn_gmm import BCRNNGMMPolicy
from .processor_bc_rnn_gmm import make_bc_rnn_gmm_pre_post_processors

__all__ = ["BCRNNGMMConfig", "BCRNNGMMPolicy", "make_bc_rnn_gmm_pre_post_processors"]
