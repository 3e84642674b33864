"""Configuration of BC-RNN-GMM (robomimic's recurrent behaviour cloning with a Gaussian-mixture action head).

Defaults follow robomimic's low-dim BC-RNN-GMM (LSTM 2x400, 5 modes, sequences of 10, lr 1e-4). Presets for the
paper's low-dim / image settings and a tiny CPU setting are in :mod:`.presets` and ``configs/policy/*.yaml``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamConfig
from lerobot.optim.schedulers import CosineAnnealingWithWarmupSchedulerConfig, LRSchedulerConfig


@PreTrainedConfig.register_subclass("bc_rnn_gmm")
@dataclass
class BCRNNGMMConfig(PreTrainedConfig):
    """BC-RNN-GMM hyper-parameters.

    Inputs: ``observation.state`` and/or ``observation.environment_state`` (concatenated, low-dim) and any
    ``observation.images.<cam>`` (each through its own ResNet18 + spatial-softmax encoder). Output: ``action``,
    which must be min-max normalized to [-1, 1] (the GMM means are tanh-squashed).

    Attributes:
        seq_length: training sequence length (steps); observations and actions at offsets ``0..seq_length-1``.
        rnn_horizon: at inference the LSTM state is reset every ``rnn_horizon`` control steps.
        rnn_hidden_dim / rnn_num_layers: LSTM size.
        mlp_dims: optional MLP between the LSTM output and the GMM head (robomimic: none).
        gmm_num_modes: number of mixture components.
        gmm_min_std: floor added to softplus(std) (normalized action units); robomimic 1e-4, 1e-2 is more stable.
        gmm_low_noise_eval: at inference use ``gmm_eval_std`` for every component (robomimic's low-noise eval).
        gmm_eval_mode: ``"sample"`` (sample a component, then its Gaussian) or ``"mode"`` (mean of the most likely
            component; deterministic).
        eval_noise: where ``select_action`` draws its samples from. ``"per_episode"``: one generator per batch row,
            seeded at the first step after ``reset()`` from a hash of that row's first observation and
            ``eval_noise_seed`` - an episode then gets the same random numbers whatever the batch it runs in (a
            vectorised ``lerobot-eval --eval.batch_size=N`` scores each seed as ``batch_size=1`` does; the rows are
            also computed one at a time, because batched matrix products round differently per batch size);
            ``"global"``: torch's global RNG (the draws depend on the batch composition).
        eval_noise_seed: mixed into the per-episode seeds.
        vision_backbone: torchvision ResNet name; ``pretrained_backbone_weights`` None = random init (no download).
        spatial_softmax_num_keypoints: keypoints per camera (2 coordinates each).
        image_feature_dim: per-camera feature size after the linear layer on the keypoints.
        crop_shape: (H, W) random crop during training, centre crop at inference; None = no crop.
        use_group_norm: replace the backbone's BatchNorm by GroupNorm (16 channels per group).
        optimizer_*: Adam settings; ``optimizer_grad_clip_norm`` clips the global gradient norm.
        cpu_kernels: train the LSTM and the GMM head's loss through SoftMimicGen's compiled CPU kernels
            (:mod:`.cpu_kernels`: the LSTM stack and the head + loss, forward and backward, one C call each; built
            with the system C compiler on first use). Same values as torch's ops to float rounding, not bit for bit,
            so a seed trains a different (statistically equivalent) policy. Used where it applies (CPU, float32/64,
            no LSTM dropout, <= 64 modes) and the kernels build; elsewhere, or without a compiler, torch's path
            runs. Training only: inference and checkpoints are unchanged. Off by default: the published tables
            were trained with torch's ops.
        optimizer_lr_schedule: ``"constant"`` (robomimic) or ``"cosine"``: linear warm-up over
            ``optimizer_warmup_steps`` steps, then cosine annealing to 0 at the run's last step (lerobot's
            ``cosine_annealing_with_warmup`` scheduler; it spans whatever ``--steps`` the run has).
    """

    # Input / output structure
    n_obs_steps: int = 1
    seq_length: int = 10
    rnn_horizon: int = 10
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MIN_MAX,
            "ENV": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )

    # RNN
    rnn_hidden_dim: int = 400
    rnn_num_layers: int = 2
    rnn_dropout: float = 0.0
    mlp_dims: tuple[int, ...] = ()

    # GMM head
    gmm_num_modes: int = 5
    gmm_min_std: float = 0.01
    gmm_low_noise_eval: bool = True
    gmm_eval_std: float = 1e-4
    gmm_eval_mode: str = "sample"
    eval_noise: str = "per_episode"
    eval_noise_seed: int = 0

    # Vision
    vision_backbone: str = "resnet18"
    pretrained_backbone_weights: str | None = None
    spatial_softmax_num_keypoints: int = 32
    image_feature_dim: int = 64
    crop_shape: tuple[int, int] | None = (76, 76)
    crop_is_random: bool = True
    use_group_norm: bool = False

    # Training kernels
    cpu_kernels: bool = False

    # Training presets
    optimizer_lr: float = 1e-4
    optimizer_weight_decay: float = 0.0
    optimizer_grad_clip_norm: float = 10.0
    optimizer_lr_schedule: str = "constant"
    optimizer_warmup_steps: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.gmm_eval_mode not in ("sample", "mode"):
            raise ValueError(f"gmm_eval_mode must be 'sample' or 'mode', got {self.gmm_eval_mode!r}")
        if self.eval_noise not in ("per_episode", "global"):
            raise ValueError(f"eval_noise must be 'per_episode' or 'global', got {self.eval_noise!r}")
        if self.optimizer_lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"optimizer_lr_schedule must be constant or cosine, not {self.optimizer_lr_schedule!r}")
        if self.optimizer_warmup_steps < 0:
            raise ValueError("optimizer_warmup_steps must be >= 0")
        if self.seq_length < 1 or self.rnn_horizon < 1 or self.gmm_num_modes < 1:
            raise ValueError("seq_length, rnn_horizon and gmm_num_modes must be >= 1")
        if self.gmm_min_std <= 0:
            raise ValueError("gmm_min_std must be > 0")
        if not self.vision_backbone.startswith("resnet"):
            raise ValueError(f"vision_backbone must be a torchvision ResNet, got {self.vision_backbone!r}")

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> LRSchedulerConfig | None:
        if self.optimizer_lr_schedule == "cosine":
            return CosineAnnealingWithWarmupSchedulerConfig(num_warmup_steps=self.optimizer_warmup_steps)
        return None  # robomimic: constant learning rate

    def validate_features(self) -> None:
        if self.robot_state_feature is None and self.env_state_feature is None and not self.image_features:
            raise ValueError("BC-RNN-GMM needs observation.state, observation.environment_state or an image.")
        if self.action_feature is None:
            raise ValueError("BC-RNN-GMM needs an 'action' output feature.")
        if self.crop_shape is not None:
            for key, ft in self.image_features.items():
                if self.crop_shape[0] > ft.shape[1] or self.crop_shape[1] > ft.shape[2]:
                    raise ValueError(f"crop_shape {self.crop_shape} does not fit {key} of shape {ft.shape}")

    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(self.seq_length))

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.seq_length))

    @property
    def reward_delta_indices(self) -> None:
        return None
