"""BC-RNN-GMM policy (robomimic design, written for lerobot).

Per step: observation encoder (low-dim concatenation + one ResNet/spatial-softmax encoder per camera) -> 2-layer LSTM
-> optional MLP -> Gaussian mixture over (normalized) actions with tanh-squashed means and softplus std + floor.
Training minimises the negative log-likelihood of the action sequence (``seq_length`` steps, padding masked).
Inference keeps the LSTM state across calls within an episode and resets it every ``rnn_horizon`` steps.
All tensors here are normalized by the lerobot pre/post-processors (actions in [-1, 1]).
"""

from __future__ import annotations

import hashlib
import logging
import math
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
import torchvision
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from torch import Tensor, nn
from torch.distributions import Categorical, Independent, MixtureSameFamily, Normal

from . import cpu_kernels
from .configuration_bc_rnn_gmm import BCRNNGMMConfig


class SpatialSoftmax(nn.Module):
    """Feature map (B, C, H, W) -> expected image coordinates of ``num_kp`` keypoints (B, num_kp * 2) in [-1, 1]."""

    def __init__(self, in_channels: int, height: int, width: int, num_kp: int = 32):
        super().__init__()
        self.keypoints = nn.Conv2d(in_channels, num_kp, kernel_size=1)
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
        self.register_buffer("grid", torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=1))  # (H*W, 2)

    def forward(self, features: Tensor) -> Tensor:
        maps = self.keypoints(features).flatten(2)  # (B, K, H*W)
        attention = torch.softmax(maps, dim=-1)
        return (attention @ self.grid).flatten(1)  # (B, K*2)


def crop_images(images: Tensor, shape: tuple[int, int], random: bool) -> Tensor:
    """Crop (N, C, H, W) images to ``shape``: one random window per image if ``random`` else the centre."""
    h, w = images.shape[-2:]
    ch, cw = shape
    if (ch, cw) == (h, w):
        return images
    if not random:
        top, left = (h - ch) // 2, (w - cw) // 2
        return images[..., top : top + ch, left : left + cw]
    n = images.shape[0]
    tops = torch.randint(0, h - ch + 1, (n,), device=images.device)
    lefts = torch.randint(0, w - cw + 1, (n,), device=images.device)
    rows = (tops[:, None] + torch.arange(ch, device=images.device)[None])[:, None, :, None]
    cols = (lefts[:, None] + torch.arange(cw, device=images.device)[None])[:, None, None, :]
    batch = torch.arange(n, device=images.device)[:, None, None, None]
    chans = torch.arange(images.shape[1], device=images.device)[None, :, None, None]
    return images[batch, chans, rows, cols]


def _replace_batchnorm(module: nn.Module) -> nn.Module:
    for name, child in module.named_children():
        if isinstance(child, nn.BatchNorm2d):
            setattr(module, name, nn.GroupNorm(max(1, child.num_features // 16), child.num_features))
        else:
            _replace_batchnorm(child)
    return module


class ImageEncoder(nn.Module):
    """ResNet trunk (no pooling / fc) -> SpatialSoftmax -> Linear: (N, 3, H, W) in [0, 1] -> (N, feature_dim)."""

    def __init__(self, config: BCRNNGMMConfig, image_shape: tuple[int, int, int]):
        super().__init__()
        self.config = config
        backbone = getattr(torchvision.models, config.vision_backbone)(weights=config.pretrained_backbone_weights)
        if config.use_group_norm:
            backbone = _replace_batchnorm(backbone)
        self.trunk = nn.Sequential(*list(backbone.children())[:-2])
        c, h, w = image_shape
        if config.crop_shape is not None:
            h, w = config.crop_shape
        self.trunk.eval()  # shape probe with batch 1: BatchNorm must not use batch statistics
        with torch.no_grad():
            out = self.trunk(torch.zeros(1, c, h, w))
        self.trunk.train()
        self.pool = SpatialSoftmax(out.shape[1], out.shape[2], out.shape[3], config.spatial_softmax_num_keypoints)
        self.out = nn.Linear(config.spatial_softmax_num_keypoints * 2, config.image_feature_dim)

    def forward(self, images: Tensor) -> Tensor:
        if self.config.crop_shape is not None:
            images = crop_images(images, self.config.crop_shape, random=self.training and self.config.crop_is_random)
        return self.out(self.pool(self.trunk(images)))


class ObservationEncoder(nn.Module):
    """Encodes one time step: ``[state, env_state, image features...]`` concatenated (N, out_dim)."""

    def __init__(self, config: BCRNNGMMConfig):
        super().__init__()
        self.low_dim_keys = [k for k in (OBS_STATE, OBS_ENV_STATE) if k in config.input_features]
        self.image_keys = sorted(config.image_features)
        self.image_encoders = nn.ModuleDict(
            {k.replace(".", "_"): ImageEncoder(config, tuple(config.image_features[k].shape)) for k in self.image_keys}
        )
        self.out_dim = sum(config.input_features[k].shape[0] for k in self.low_dim_keys)
        self.out_dim += config.image_feature_dim * len(self.image_keys)

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        parts = [obs[k] for k in self.low_dim_keys]
        for k in self.image_keys:
            parts.append(self.image_encoders[k.replace(".", "_")](obs[k]))
        return torch.cat(parts, dim=-1)


class GMMHead(nn.Module):
    """Hidden (..., D) -> mixture of ``num_modes`` diagonal Gaussians over actions (..., A)."""

    def __init__(self, in_dim: int, action_dim: int, num_modes: int, min_std: float):
        super().__init__()
        self.action_dim, self.num_modes, self.min_std = action_dim, num_modes, min_std
        self.means = nn.Linear(in_dim, num_modes * action_dim)
        self.scales = nn.Linear(in_dim, num_modes * action_dim)
        self.logits = nn.Linear(in_dim, num_modes)

    def params(self, hidden: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(means in (-1, 1), std >= min_std, mixture logits), means/std shaped (..., modes, A)."""
        shape = (*hidden.shape[:-1], self.num_modes, self.action_dim)
        means = torch.tanh(self.means(hidden)).reshape(shape)
        std = F.softplus(self.scales(hidden)).reshape(shape) + self.min_std
        return means, std, self.logits(hidden)


def gmm_distribution(means: Tensor, std: Tensor, logits: Tensor) -> MixtureSameFamily:
    """Mixture over the last-but-one axis of diagonal Gaussians (means/std (..., K, A), logits (..., K))."""
    return MixtureSameFamily(Categorical(logits=logits), Independent(Normal(means, std), 1))


_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


def gmm_log_prob(means: Tensor, std: Tensor, logits: Tensor, actions: Tensor) -> Tensor:
    """log p(actions) (...,) under the GMM, in nats.

    Written out (log-softmax weights + diagonal Gaussian log-densities, log-sum-exp over modes) rather than through
    ``torch.distributions``: the same value as ``gmm_distribution(...).log_prob`` without its argument validation
    and wrapper objects, about a third of the tiny preset's step time.
    """
    z = (actions.unsqueeze(-2) - means) / std  # (..., K, A)
    comp = -0.5 * z.square().sum(-1) - std.log().sum(-1) - means.shape[-1] * _HALF_LOG_2PI  # (..., K)
    return torch.logsumexp(comp + torch.log_softmax(logits, dim=-1), dim=-1)


class _GMMHeadNLL(torch.autograd.Function):
    """GMM head (three linear maps, tanh / softplus) + masked mean negative log-likelihood in one autograd node.

    The same arithmetic as ``GMMHead.params`` followed by :func:`gmm_log_prob` and the masked mean of
    ``BCRNNGMMPolicy.forward``, with the backward pass written out (mixture responsibilities instead of autograd
    through log-sum-exp): one graph node instead of ~25 small ones, the tiny preset's step is mostly per-op
    overhead. Values agree with the autograd composition to float rounding (``tests/test_gmm_fused.py``).

    Inputs: hidden (N, D) (N = batch x time rows), the head's weights / biases, actions (N, A), valid (N,) 0/1
    weights, ``num_modes`` K, ``min_std``. Outputs: the loss (scalar, nats) and the mean std (no gradient).
    """

    @staticmethod
    def forward(ctx, hidden, w_mean, b_mean, w_scale, b_scale, w_logit, b_logit, actions, valid, num_modes, min_std):
        n, a = actions.shape
        weight = torch.cat([w_mean, w_scale, w_logit])
        bias = torch.cat([b_mean, b_scale, b_logit])
        pre = torch.addmm(bias, hidden, weight.t())  # (N, 2KA + K)
        ka = num_modes * a
        means = torch.tanh(pre[:, :ka]).reshape(n, num_modes, a)
        pre_scale = pre[:, ka : 2 * ka]
        std = (F.softplus(pre_scale) + min_std).reshape(n, num_modes, a)
        log_w = torch.log_softmax(pre[:, 2 * ka :], dim=-1)
        z = (actions.unsqueeze(-2) - means) / std  # (N, K, A)
        comp = -0.5 * z.square().sum(-1) - std.log().sum(-1) - a * _HALF_LOG_2PI  # (N, K)
        joint = comp + log_w
        log_prob = torch.logsumexp(joint, dim=-1)  # (N,)
        denom = valid.sum().clamp_min(1.0)
        loss = -(log_prob * valid).sum() / denom
        ctx.save_for_backward(hidden, weight, pre_scale, means, std, z, joint, log_prob, log_w, valid, denom)
        ctx.split = (w_mean.shape[0], w_scale.shape[0], w_logit.shape[0])
        std_mean = std.mean()
        ctx.mark_non_differentiable(std_mean)
        return loss, std_mean

    @staticmethod
    def backward(ctx, grad_loss, _grad_std):
        hidden, weight, pre_scale, means, std, z, joint, log_prob, log_w, valid, denom = ctx.saved_tensors
        n, k, a = means.shape
        d_lp = (-grad_loss / denom) * valid  # (N,)
        resp = torch.exp(joint - log_prob.unsqueeze(-1))  # (N, K): posterior over modes
        d_comp = d_lp.unsqueeze(-1) * resp  # (N, K)
        d_logits = d_comp - d_lp.unsqueeze(-1) * log_w.exp()
        dc = d_comp.unsqueeze(-1)
        d_means = dc * z / std  # d comp / d mean = z / std
        d_std = dc * (z.square() - 1.0) / std  # d comp / d std = (z^2 - 1) / std
        d_pre = torch.cat([(d_means * (1.0 - means.square())).reshape(n, k * a),
                           (d_std.reshape(n, k * a) * torch.sigmoid(pre_scale)), d_logits], dim=1)
        d_hidden = d_pre @ weight if ctx.needs_input_grad[0] else None
        d_weight = d_pre.t() @ hidden
        d_bias = d_pre.sum(0)
        dw_m, dw_s, dw_l = d_weight.split(ctx.split)
        db_m, db_s, db_l = d_bias.split(ctx.split)
        return d_hidden, dw_m, db_m, dw_s, db_s, dw_l, db_l, None, None, None, None


def gmm_head_nll(head: GMMHead, hidden: Tensor, actions: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """Masked mean NLL (nats) of ``actions`` (..., A) under ``head``'s GMM at ``hidden`` (..., D), ``valid`` (...)
    0/1 weights; returns (loss, mean std). Equal to ``-(gmm_log_prob(*head.params(hidden), actions) * valid).sum()
    / valid.sum().clamp_min(1)`` to float rounding, as one autograd node (:class:`_GMMHeadNLL`)."""
    d, a = hidden.shape[-1], actions.shape[-1]
    return _GMMHeadNLL.apply(hidden.reshape(-1, d), head.means.weight, head.means.bias, head.scales.weight,
                             head.scales.bias, head.logits.weight, head.logits.bias, actions.reshape(-1, a),
                             valid.reshape(-1).to(hidden.dtype), head.num_modes, head.min_std)


class BCRNNGMMModel(nn.Module):
    """Encoder + LSTM + MLP + GMM head; operates on normalized tensors."""

    def __init__(self, config: BCRNNGMMConfig):
        super().__init__()
        self.config = config
        self.encoder = ObservationEncoder(config)
        self.rnn = nn.LSTM(
            input_size=self.encoder.out_dim,
            hidden_size=config.rnn_hidden_dim,
            num_layers=config.rnn_num_layers,
            dropout=config.rnn_dropout if config.rnn_num_layers > 1 else 0.0,
            batch_first=True,
        )
        layers: list[nn.Module] = []
        dim = config.rnn_hidden_dim
        for width in config.mlp_dims:
            layers += [nn.Linear(dim, width), nn.ReLU()]
            dim = width
        self.mlp = nn.Sequential(*layers)
        self.head = GMMHead(dim, config.action_feature.shape[0], config.gmm_num_modes, config.gmm_min_std)

    def encode_sequence(self, batch: dict[str, Tensor]) -> Tensor:
        """Observations (B, T, ...) -> per-step features (B, T, F)."""
        keys = self.encoder.low_dim_keys + self.encoder.image_keys
        b, t = batch[keys[0]].shape[:2]
        flat = {k: batch[k].flatten(0, 1) for k in keys}
        return self.encoder(flat).reshape(b, t, -1)

    def forward(
        self, features: Tensor, state: tuple[Tensor, Tensor] | None = None
    ) -> tuple[tuple[Tensor, Tensor, Tensor], tuple[Tensor, Tensor]]:
        """Features (B, T, F) -> GMM params for every step and the final LSTM state."""
        out, state = self.rnn(features, state)
        return self.head.params(self.mlp(out)), state


class BCRNNGMMPolicy(PreTrainedPolicy):
    """lerobot policy wrapper: ``forward`` returns the NLL loss, ``select_action`` one action per call."""

    config_class = BCRNNGMMConfig
    name = "bc_rnn_gmm"
    #: set when a training step ran through the compiled CPU kernels (``config.cpu_kernels``; :mod:`.cpu_kernels`)
    trained_with_kernels: bool = False
    #: training loss through the fused head + NLL node (:func:`gmm_head_nll`); False: the autograd composition
    #: ``gmm_log_prob(*head.params(...))`` (same values to float rounding; kept for tests and benchmarks)
    fused_loss: bool = True

    def __init__(self, config: BCRNNGMMConfig, **kwargs: Any):
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.model = BCRNNGMMModel(config)
        self.reset()

    def get_optim_params(self) -> Any:
        return self.parameters()

    def reset(self) -> None:
        """Call at every environment reset: clears the LSTM state and the step counter."""
        self._rnn_state: tuple[Tensor, Tensor] | None = None
        self._step = 0
        self._generators: list[torch.Generator] | None = None

    def _obs_keys(self) -> list[str]:
        return self.model.encoder.low_dim_keys + self.model.encoder.image_keys

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Negative log-likelihood of ``action`` (B, T, A) given observations (B, T, ...), mean over valid steps."""
        if not self.fused_loss:
            return self._forward_reference(batch)
        features = self.model.encode_sequence(batch)
        actions = batch[ACTION]
        pad = batch.get(f"{ACTION}_is_pad")
        valid = features.new_ones(actions.shape[:-1]) if pad is None else (~pad.bool()).to(features.dtype)
        if self.config.cpu_kernels and self._kernels_apply(features):
            # compiled kernels, rows in (time, batch) order throughout: the loss is a masked mean over rows
            self.trained_with_kernels = True
            hidden = self.model.mlp(cpu_kernels.lstm_time_major(self.model.rnn, features))
            loss, std_mean = cpu_kernels.gmm_head_nll(self.model.head, hidden, actions.transpose(0, 1),
                                                      valid.transpose(0, 1))
        else:
            out, _ = self.model.rnn(features)
            hidden = self.model.mlp(out)
            # fused head + loss (one autograd node; = gmm_log_prob on self.model.head.params(hidden), masked mean)
            loss, std_mean = gmm_head_nll(self.model.head, hidden, actions, valid)
        return loss, {"log_likelihood": float(-loss.detach()), "std_mean": float(std_mean)}

    def _kernels_apply(self, features: Tensor) -> bool:
        """Whether the compiled kernels train this batch (``cpu_kernels=True``); says once when they cannot. The
        answer depends only on devices, dtypes and the train / eval mode, so it is worked out once per those."""
        rnn = self.model.rnn
        key = (features.device, features.dtype, rnn.weight_ih_l0.device, rnn.weight_ih_l0.dtype, rnn.training)
        known = self.__dict__.setdefault("_kernels_ok", {})
        if key not in known:
            known[key] = cpu_kernels.lstm_applies(rnn, features) and cpu_kernels.head_applies(
                features, self.model.head.num_modes)
        ok = known[key]
        if not ok and not getattr(self, "_kernels_refused", False):
            self._kernels_refused = True
            logging.getLogger(__name__).warning(
                "cpu_kernels=True, but the compiled kernels do not apply here (device %s, dtype %s, LSTM dropout %s, "
                "%d modes, kernels %s): training through torch's ops", features.device, features.dtype,
                self.model.rnn.dropout, self.model.head.num_modes,
                "loaded" if cpu_kernels.load() is not None else "not built")
        return ok

    def _forward_reference(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """``forward`` through autograd op by op (the definition the fused path is tested against)."""
        features = self.model.encode_sequence(batch)
        (means, std, logits), _ = self.model(features)
        log_prob = gmm_log_prob(means, std, logits, batch[ACTION])  # (B, T)
        pad = batch.get(f"{ACTION}_is_pad")
        valid = torch.ones_like(log_prob) if pad is None else (~pad.bool()).float()
        loss = -(log_prob * valid).sum() / valid.sum().clamp_min(1.0)
        return loss, {"log_likelihood": float(-loss.detach()), "std_mean": float(std.detach().mean())}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        return self.select_action(batch)[:, None]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """One normalized action (B, A) for the current observation (B, ...); keeps the LSTM state."""
        self.eval()
        if self._step % self.config.rnn_horizon == 0:
            self._rnn_state = None  # robomimic: fresh LSTM state every rnn_horizon steps
        if self._step == 0 and self.config.eval_noise == "per_episode":
            self._generators = episode_generators(batch, self._obs_keys(), self.config.eval_noise_seed)
        obs = {k: batch[k][:, None] for k in self._obs_keys()}
        rows = obs[self._obs_keys()[0]].shape[0]
        if self.config.eval_noise == "per_episode" and rows > 1:
            # row by row: batched matrix products round differently for different batch sizes, and a rope sim
            # amplifies a last-bit difference into another episode; one row at a time gives every episode the
            # same numbers in any batch
            parts = []
            for b in range(rows):
                state = None if self._rnn_state is None else tuple(x[:, b : b + 1] for x in self._rnn_state)
                feats = self.model.encode_sequence({k: v[b : b + 1] for k, v in obs.items()})
                parts.append(self.model(feats, state))
            means, std, logits = (torch.cat([p[0][i] for p in parts]) for i in range(3))
            self._rnn_state = tuple(torch.cat([p[1][i] for p in parts], dim=1) for i in range(2))
        else:
            features = self.model.encode_sequence(obs)
            (means, std, logits), self._rnn_state = self.model(features, self._rnn_state)
        self._step += 1
        means, std, logits = means[:, -1], std[:, -1], logits[:, -1]
        if self.config.gmm_eval_mode == "mode":
            best = logits.argmax(dim=-1)
            return means[torch.arange(means.shape[0]), best]
        if self.config.gmm_low_noise_eval:
            std = torch.full_like(std, self.config.gmm_eval_std)
        if self._generators is None or len(self._generators) != means.shape[0]:
            return gmm_distribution(means, std, logits).sample()
        return sample_gmm_rows(means, std, logits, self._generators)

    def _save_pretrained(self, save_directory, state_dict: dict[str, Tensor] | None = None) -> None:
        # safetensors rejects tensors sharing storage (the LSTM's flat weights): save independent copies.
        if state_dict is None:
            state_dict = {k: v.detach().clone().contiguous() for k, v in self.state_dict().items()}
        super()._save_pretrained(save_directory, state_dict=state_dict)


def episode_generators(batch: dict[str, Tensor], keys: list[str], seed: int = 0) -> list[torch.Generator]:
    """One CPU generator per batch row, seeded from a hash of the row's observation (``keys``) and ``seed``: the
    same first observation (the same episode seed) gives the same random stream in any batch."""
    gens = []
    rows = batch[keys[0]].shape[0]
    for b in range(rows):
        digest = hashlib.blake2b(str(seed).encode(), digest_size=8)
        for k in keys:
            digest.update(batch[k][b].detach().to("cpu", torch.float32).contiguous().numpy().tobytes())
        gens.append(torch.Generator().manual_seed(int.from_bytes(digest.digest(), "little") & (2**63 - 1)))
    return gens


def sample_gmm_rows(means: Tensor, std: Tensor, logits: Tensor, generators: list[torch.Generator]) -> Tensor:
    """One GMM sample per row (means/std (B, K, A), logits (B, K)), row b drawn with ``generators[b]``."""
    probs = torch.softmax(logits.float(), dim=-1).cpu()
    out = []
    for b, gen in enumerate(generators):
        k = int(torch.multinomial(probs[b], 1, generator=gen))
        noise = torch.randn(means.shape[-1], generator=gen).to(means.device, means.dtype)
        out.append(means[b, k] + std[b, k] * noise)
    return torch.stack(out)


def num_parameters(module: nn.Module) -> int:
    """Trainable parameter count."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


