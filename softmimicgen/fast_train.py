"""Fast CPU training of lerobot policies on small (low-dim) LeRobotDatasets: ``softmimicgen train``.

``lerobot-train`` spends most of a small policy's step loading data: every sample goes through the HF dataset
(``__getitem__`` per frame, one arrow query per delta-timestamp key), the default collate and the processor pipeline.
For a low-dim dataset of a few hundred episodes the whole dataset fits in a few MB, so this module

* builds the very same :class:`~lerobot.configs.train.TrainPipelineConfig` from the same flags as ``lerobot-train``
  (policy presets, optimizer / scheduler presets, seed, output layout),
* creates the dataset, policy, pre/post-processors, optimizer and scheduler with lerobot's own factories,
* reads every frame once into tensors (:class:`InMemoryFrames`) and gathers batches with lerobot's delta-index
  semantics (``index + delta`` clamped to the episode, ``<key>_is_pad`` outside it),
* draws the batch order from lerobot's :class:`~lerobot.datasets.EpisodeAwareSampler` (same seed, same epoch
  permutations, ``drop_n_last_frames``, last partial batch kept) and consumes the global torch RNG at every epoch
  start exactly as a ``DataLoader`` iterator does, so with the same seed the policy sees the same batches and
  the same random numbers (Diffusion noise) as under ``lerobot-train``,
* normalises the in-memory columns once with the policy's preprocessor (element-wise, so gathering normalised
  frames equals normalising gathered frames; ``normalize="per_batch"`` runs the pipeline on every batch instead),
* runs lerobot's update (forward, backward, grad-norm clip, optimizer step, zero_grad, scheduler step) and writes
  checkpoints with lerobot's ``save_checkpoint`` (``checkpoints/<step>/pretrained_model`` + ``training_state``,
  ``checkpoints/last``), loadable by ``from_pretrained`` and ``lerobot-eval --policy.path=...``.

Only datasets whose policy inputs are non-video features are supported (images stored as video need decoding:
use ``lerobot-train``).
"""

from __future__ import annotations

import json
import logging
import math
import os
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from softmimicgen.optim_step import DirectAdamStep

LEROBOT_PLUGIN = "softmimicgen.lerobot_plugin"
#: columns lerobot's ``__getitem__`` returns besides the features (copied into batches for fidelity)
INDEX_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


# --------------------------------------------------------------------------------------------------------------------
# in-memory frames
# --------------------------------------------------------------------------------------------------------------------
def _column_to_tensor(table: Any, key: str, shape: Sequence[int]) -> Tensor:
    """One arrow column (fixed-size lists or scalars) as a (N, *shape) tensor, without per-row Python."""
    import pyarrow as pa

    col = table.column(key).combine_chunks()
    n = len(col)
    while pa.types.is_list(col.type) or pa.types.is_fixed_size_list(col.type) or pa.types.is_large_list(col.type):
        col = col.flatten()
    values = col.to_numpy(zero_copy_only=False)
    if values.dtype == np.float64:
        values = values.astype(np.float32)
    values = np.array(values, copy=True)  # writable, contiguous
    return torch.from_numpy(values).reshape(n, *shape) if shape else torch.from_numpy(values)


class InMemoryFrames:
    """Every frame of a LeRobotDataset in tensors, with lerobot's delta-timestamp windows.

    Args:
        dataset: a map-style ``LeRobotDataset`` (its ``delta_indices`` define the windows).
        keys: feature keys to hold (default: all non-video features); video keys raise ``ValueError``.

    ``batch(rows)`` returns what ``default_collate([dataset[r] for r in rows])`` returns for those keys: for keys
    with delta indices (B, T, ...) tensors plus ``<key>_is_pad`` (B, T) bools, other keys (B, ...), the index
    columns and ``task`` (a list of strings).
    """

    def __init__(self, dataset: Any, keys: Sequence[str] | None = None):
        meta = dataset.meta
        features = meta.features
        video = set(meta.video_keys)
        if keys is None:
            keys = [k for k, ft in features.items() if k not in INDEX_COLUMNS and k not in video
                    and ft["dtype"] not in ("image", "string")]
        bad = [k for k in keys if k in video or features[k]["dtype"] in ("image", "video")]
        if bad:
            raise ValueError(f"the in-memory path holds non-image features only, not {bad}: use lerobot-train")
        hf = dataset.hf_dataset
        table = hf.data.table if hasattr(hf.data, "table") else hf.data
        self.keys = list(keys)
        self.data: dict[str, Tensor] = {}
        for key in self.keys:
            self.data[key] = _column_to_tensor(table, key, tuple(features[key]["shape"]))
        for key in INDEX_COLUMNS:
            t = _column_to_tensor(table, key, ())
            self.data[key] = t.float() if key == "timestamp" else t.long()
        absolute = self.data["index"]
        episodes = self.data["episode_index"]
        ep_from = torch.as_tensor(np.asarray(meta.episodes["dataset_from_index"]), dtype=torch.long)
        ep_to = torch.as_tensor(np.asarray(meta.episodes["dataset_to_index"]), dtype=torch.long)
        self.abs_index = absolute
        self.ep_start = ep_from[episodes]
        self.ep_end = ep_to[episodes]
        lookup = torch.full((int(absolute.max()) + 1,), -1, dtype=torch.long)
        lookup[absolute] = torch.arange(len(absolute))
        self.abs_to_row = lookup  # absolute frame index -> row of the (possibly episode-filtered) table
        from lerobot.datasets.feature_utils import get_delta_indices

        deltas = get_delta_indices(dataset.delta_timestamps, meta.fps) if dataset.delta_timestamps else {}
        self.delta_indices = {k: torch.as_tensor(v, dtype=torch.long) for k, v in deltas.items() if k in self.data}
        task_names = list(meta.tasks.index)
        self.tasks = task_names
        self.num_frames = len(absolute)

    def normalize_(self, preprocessor: Any, keys: Sequence[str]) -> None:
        """Replace the columns ``keys`` by their normalised values (the preprocessor run once on all frames)."""
        batch = {k: self.data[k] for k in keys}
        out = preprocessor(batch)
        for k in keys:
            self.data[k] = out[k].to(self.data[k].dtype).contiguous()
        self._plan = None  # column blocks are rebuilt from the normalised columns

    def _build_plan(self) -> None:
        """Precompute what ``batch`` gathers: per delta window, every frame's (N, T) window rows and padding flags
        (so a batch takes two lookups instead of the clamp arithmetic), and per window one (N, sum of widths)
        column block of its float features (one gather for all of them; the keys are column slices of it)."""
        windows: dict[tuple[int, ...], dict[str, Any]] = {}
        rows = torch.arange(self.num_frames)
        start, end = self.ep_start[:, None], self.ep_end[:, None]
        for key in self.keys:
            delta = self.delta_indices.get(key)
            if delta is None:
                continue
            sig = tuple(delta.tolist())
            if sig not in windows:
                query = self.abs_index[rows, None] + delta[None, :]
                pad = (query < start) | (query >= end)
                windows[sig] = {"rows": self.abs_to_row[torch.minimum(torch.maximum(query, start), end - 1)],
                                "pad": pad, "keys": []}
            windows[sig]["keys"].append(key)
        for win in windows.values():
            cols = [self.data[k] for k in win["keys"]]
            if len(cols) > 1 and all(c.dim() == 2 and c.dtype == cols[0].dtype for c in cols):
                win["block"] = torch.cat(cols, dim=1)
                edges = np.cumsum([0] + [c.shape[1] for c in cols]).tolist()
                win["slices"] = dict(zip(win["keys"], zip(edges[:-1], edges[1:], strict=True), strict=True))
        self._plan = windows
        self._plain = [k for k in self.keys if k not in self.delta_indices]
        index_cols = [k for k in INDEX_COLUMNS if k != "timestamp"]
        self._index_block = torch.stack([self.data[k] for k in index_cols], dim=1)  # (N, 4) long
        self._index_cols = index_cols

    def batch(self, rows: Tensor) -> dict[str, Any]:
        """The collated sample of table rows ``rows`` (B,) (lerobot ``__getitem__`` + ``default_collate``): the
        same tensors as :meth:`batch_reference` with fewer, larger gathers (window keys may be column views of
        one block)."""
        if getattr(self, "_plan", None) is None:
            self._build_plan()
        out: dict[str, Any] = {}
        for key in self._plain:
            out[key] = self.data[key][rows]
        for win in self._plan.values():
            q_rows = win["rows"][rows]
            pad = win["pad"][rows]
            block = win.get("block")
            if block is not None:
                gathered = block[q_rows]
                for key, (lo, hi) in win["slices"].items():
                    out[key] = gathered[..., lo:hi]
                    out[f"{key}_is_pad"] = pad
            else:
                for key in win["keys"]:
                    out[key] = self.data[key][q_rows]
                    out[f"{key}_is_pad"] = pad
        index = self._index_block[rows]
        for i, key in enumerate(self._index_cols):
            out[key] = index[:, i]
        out["timestamp"] = self.data["timestamp"][rows]
        task_idx = out["task_index"]
        out["task"] = [self.tasks[0]] * len(rows) if len(self.tasks) == 1 else [self.tasks[i] for i in task_idx]
        return out

    def batch_reference(self, rows: Tensor) -> dict[str, Any]:
        """:meth:`batch` computed directly (the windows clamped to the episode per call, one gather per key)."""
        out: dict[str, Any] = {}
        abs_idx = self.abs_index[rows]
        start, end = self.ep_start[rows, None], self.ep_end[rows, None]
        windows: dict[tuple[int, ...], tuple[Tensor, Tensor]] = {}
        for key in self.keys:
            delta = self.delta_indices.get(key)
            if delta is None:
                out[key] = self.data[key][rows]
                continue
            sig = tuple(delta.tolist())
            if sig not in windows:
                query = abs_idx[:, None] + delta[None, :]
                pad = (query < start) | (query >= end)
                windows[sig] = (self.abs_to_row[torch.minimum(torch.maximum(query, start), end - 1)], pad)
            q_rows, pad = windows[sig]
            out[key] = self.data[key][q_rows]
            out[f"{key}_is_pad"] = pad
        for key in INDEX_COLUMNS:
            out[key] = self.data[key][rows]
        task_idx = out["task_index"]
        out["task"] = [self.tasks[0]] * len(rows) if len(self.tasks) == 1 else [self.tasks[i] for i in task_idx]
        return out


class LerobotOrder:
    """Batches of table rows in ``lerobot-train``'s order: the EpisodeAwareSampler's per-epoch permutation,
    ``batch_size`` rows a step, the last partial batch of an epoch kept (``drop_last=False``); the global torch
    RNG is advanced once per epoch as a new ``DataLoader`` iterator does."""

    def __init__(self, sampler: Any, batch_size: int):
        self.sampler = sampler
        self.batch_size = int(batch_size)
        self.frames = torch.as_tensor(sampler.indices, dtype=torch.long)
        self._order = torch.empty(0, dtype=torch.long)
        self._pos = 0

    def _new_epoch(self) -> None:
        epoch = self.sampler._epoch
        self.sampler._epoch += 1
        if self.sampler.shuffle:
            perm = torch.randperm(len(self.frames), generator=self.sampler._epoch_generator(epoch))
            self._order = self.frames[perm]
        else:
            self._order = self.frames
        self._pos = 0
        torch.empty((), dtype=torch.int64).random_()  # DataLoader iterator base seed

    def next(self) -> Tensor:
        if self._pos >= len(self._order):
            self._new_epoch()
        rows = self._order[self._pos : self._pos + self.batch_size]
        self._pos += self.batch_size
        return rows


# --------------------------------------------------------------------------------------------------------------------
# config
# --------------------------------------------------------------------------------------------------------------------
def train_flags(
    dataset_root: str | Path,
    policy_flags: Sequence[str],
    *,
    steps: int,
    seed: int,
    output_dir: str | Path,
    save_freq: int | None = None,
    batch_size: int | None = None,
    repo_id: str | None = None,
    log_freq: int = 200,
    extra_flags: Sequence[str] = (),
) -> list[str]:
    """The lerobot-train flags of one run (also valid for ``lerobot-train`` itself)."""
    flags = [
        f"--dataset.repo_id={repo_id or 'local/' + Path(dataset_root).name}",
        f"--dataset.root={dataset_root}",
        *policy_flags,
        "--policy.push_to_hub=false",
        f"--steps={steps}",
        f"--save_freq={save_freq or steps}",
        f"--log_freq={log_freq}",
        f"--seed={seed}",
        "--num_workers=0",
        f"--output_dir={output_dir}",
        "--wandb.enable=false",
    ]
    if batch_size is not None:
        flags.append(f"--batch_size={batch_size}")
    return flags + list(extra_flags)


def parse_train_config(flags: Sequence[str]) -> Any:
    """A validated ``TrainPipelineConfig`` from lerobot-train flags (plugins registered first)."""
    import draccus
    from lerobot.configs.train import TrainPipelineConfig

    import softmimicgen.lerobot_plugin  # noqa: F401 - registers bc_rnn_gmm + the env

    cfg = draccus.parse(config_class=TrainPipelineConfig, args=list(flags))
    cfg.validate()
    return cfg


# --------------------------------------------------------------------------------------------------------------------
# training
# --------------------------------------------------------------------------------------------------------------------
@dataclass
class Trainer:
    """lerobot's objects for one run plus the in-memory data. Build with :func:`make_trainer`."""

    cfg: Any
    dataset: Any
    policy: Any
    preprocessor: Any
    postprocessor: Any
    optimizer: Any
    scheduler: Any
    frames: InMemoryFrames
    order: LerobotOrder
    normalize: str
    step: int = 0
    losses: list[float] = field(default_factory=list)
    data_s: list[float] = field(default_factory=list)
    update_s: list[float] = field(default_factory=list)
    #: whether the optimizer runs torch's fused Adam / AdamW kernel (see :func:`fuse_optimizer`)
    fused_optimizer: bool = False
    #: clip + Adam step + zero_grad through :class:`~softmimicgen.optim_step.DirectAdamStep` (bit-identical; built
    #: after the first step, where it applies)
    direct_step: bool = True
    _params: list[Tensor] | None = field(default=None, repr=False)
    _foreach_clip: bool = field(default=False, repr=False)
    _direct: Any = field(default=None, repr=False)

    def next_batch(self) -> dict[str, Any]:
        """The next training batch, normalised (what lerobot-train feeds ``update_policy``)."""
        batch = self.frames.batch(self.order.next())
        if self.normalize == "per_batch":
            batch = self.preprocessor(batch)
        return batch

    def update(self, batch: dict[str, Any]) -> float:
        """One optimizer step, as lerobot's ``update_policy`` (single process, no autocast on CPU).

        The same operations in the same order; cheaper where the result is the same: ``train()`` only when the
        policy is not in training mode already, the gradient norm over a cached parameter list with the
        multi-tensor kernels when the device has them (``clip_grad_norm_(foreach=...)``), and from the second step
        on clip + fused Adam + zero_grad as direct kernel calls (:class:`~softmimicgen.optim_step.DirectAdamStep`,
        bit-identical) where they apply."""
        policy = self.policy
        if not policy.training:
            policy.train()
        loss, _ = policy.forward(batch)
        loss.backward()
        clip = self.cfg.optimizer.grad_clip_norm
        max_norm = clip if clip > 0 else float("inf")
        if self._params is None:
            self._params = [p for p in policy.parameters() if p.requires_grad]
            self._foreach_clip = _foreach_supported(self._params)
        if not (self._direct and self._direct()):
            torch.nn.utils.clip_grad_norm_(self._params, max_norm, error_if_nonfinite=False,
                                           foreach=self._foreach_clip or None)
            self.optimizer.step()
            self.optimizer.zero_grad()
            if self._direct is None:  # after the first step the optimizer state exists: try once
                built = DirectAdamStep.build(self.optimizer, self._params, max_norm) if self.direct_step else None
                self._direct = built or False
        if self.scheduler is not None:
            self.scheduler.step()
        if hasattr(policy, "update") and callable(policy.update):
            policy.update()
        return float(loss.detach())

    def train_step(self) -> float:
        t0 = time.perf_counter()
        batch = self.next_batch()
        t1 = time.perf_counter()
        loss = self.update(batch)
        t2 = time.perf_counter()
        self.step += 1
        self.losses.append(loss)
        self.data_s.append(t1 - t0)
        self.update_s.append(t2 - t1)
        return loss

    def save(self) -> Path:
        """lerobot's checkpoint layout at the current step; returns ``.../pretrained_model``."""
        from lerobot.common.train_utils import get_step_checkpoint_dir, save_checkpoint, update_last_checkpoint

        ckpt = get_step_checkpoint_dir(Path(self.cfg.output_dir), self.cfg.steps, self.step)
        save_checkpoint(checkpoint_dir=ckpt, step=self.step, cfg=self.cfg, policy=self.policy,
                        optimizer=self.optimizer, scheduler=self.scheduler, preprocessor=self.preprocessor,
                        postprocessor=self.postprocessor, num_processes=1, batch_size=self.cfg.batch_size)
        update_last_checkpoint(ckpt)
        return ckpt / "pretrained_model"


def _foreach_supported(params: Sequence[Tensor]) -> bool:
    """Whether torch's multi-tensor (``_foreach_*``) kernels take these tensors (one device type, float)."""
    try:
        from torch.utils._foreach_utils import _device_has_foreach_support
    except ImportError:  # pragma: no cover - older torch
        return False
    return bool(params) and all(_device_has_foreach_support(p.device) and p.is_floating_point() for p in params)


def fuse_optimizer(optimizer: Any) -> bool:
    """Switch a ``torch.optim.Adam`` / ``AdamW`` built by lerobot's preset to torch's fused kernel (one kernel over
    all parameters instead of a Python loop over them: the tiny BC-RNN-GMM has 14 parameter tensors). The update
    rule and hyper-parameters are unchanged (results agree to float rounding). Returns whether it switched."""
    if type(optimizer) not in (torch.optim.Adam, torch.optim.AdamW):
        return False
    params = [p for g in optimizer.param_groups for p in g["params"]]
    if not params or any(p.device.type not in ("cpu", "cuda") or p.dtype not in (torch.float32, torch.float64)
                         for p in params):
        return False
    if any(g.get("differentiable") or g.get("capturable") for g in optimizer.param_groups):
        return False
    for g in optimizer.param_groups:
        g["fused"], g["foreach"] = True, False
    return True


def make_trainer(cfg: Any, *, normalize: str = "once", fused: bool = True) -> Trainer:
    """Dataset, policy, processors, optimizer and scheduler from lerobot's factories, in lerobot-train's order
    (so the same seed gives the same initial weights), and the in-memory frames. ``fused``: run Adam / AdamW with
    torch's fused kernel (:func:`fuse_optimizer`; lerobot-train uses the per-tensor loop)."""
    from lerobot.datasets import EpisodeAwareSampler
    from lerobot.datasets.factory import make_train_eval_datasets
    from lerobot.optim.factory import make_optimizer_and_scheduler
    from lerobot.policies import make_policy, make_pre_post_processors
    from lerobot.utils.random_utils import set_seed

    if normalize not in ("once", "per_batch"):
        raise ValueError(f"normalize must be 'once' or 'per_batch', got {normalize!r}")
    if cfg.seed is not None:
        set_seed(cfg.seed)
    dataset, _ = make_train_eval_datasets(cfg)
    policy = make_policy(cfg=cfg.policy, ds_meta=dataset.meta, rename_map=cfg.rename_map)
    preprocessor, postprocessor = make_pre_post_processors(policy_cfg=cfg.policy, dataset_stats=dataset.meta.stats)
    optimizer, scheduler = make_optimizer_and_scheduler(cfg, policy)
    fused_optimizer = fuse_optimizer(optimizer) if fused else False
    keys = [k for k in (*policy.config.input_features, *policy.config.output_features) if k in dataset.meta.features]
    frames = InMemoryFrames(dataset, keys)
    if normalize == "once":
        with torch.no_grad():
            frames.normalize_(preprocessor, keys)
    sampler = EpisodeAwareSampler(
        dataset.meta.episodes["dataset_from_index"], dataset.meta.episodes["dataset_to_index"],
        episode_indices_to_use=dataset.episodes, drop_n_last_frames=getattr(cfg.policy, "drop_n_last_frames", 0),
        shuffle=True, seed=cfg.seed if cfg.seed is not None else 0,
        absolute_to_relative_idx=dataset.absolute_to_relative_idx,
    )
    order = LerobotOrder(sampler, cfg.batch_size)
    policy.train()
    return Trainer(cfg, dataset, policy, preprocessor, postprocessor, optimizer, scheduler, frames, order, normalize,
                   fused_optimizer=fused_optimizer)


def fast_train(cfg: Any, *, normalize: str = "once", log_every: int = 0, fused: bool = True) -> Trainer:
    """Train ``cfg.steps`` steps, checkpoint every ``cfg.save_freq`` steps and at the end; returns the Trainer
    (losses and per-step timings in ``losses`` / ``data_s`` / ``update_s``)."""
    from lerobot.common.train_utils import should_save_checkpoint

    out = Path(cfg.output_dir)
    trainer = make_trainer(cfg, normalize=normalize, fused=fused)
    t0 = time.perf_counter()
    while trainer.step < cfg.steps:
        loss = trainer.train_step()
        if not math.isfinite(loss):
            raise FloatingPointError(f"loss is {loss} at step {trainer.step}")
        if log_every and trainer.step % log_every == 0:
            rate = trainer.step / (time.perf_counter() - t0)
            logging.info("step %d loss %.4f (%.1f steps/s)", trainer.step, loss, rate)
        if cfg.save_checkpoint and should_save_checkpoint(trainer.step, cfg.save_freq, cfg.steps):
            trainer.save()
    wall = time.perf_counter() - t0
    summary = {
        "steps": trainer.step, "wall_s": wall, "steps_per_s": trainer.step / max(wall, 1e-9),
        "median_data_ms": 1e3 * statistics.median(trainer.data_s) if trainer.data_s else None,
        "median_update_ms": 1e3 * statistics.median(trainer.update_s) if trainer.update_s else None,
        "final_loss": trainer.losses[-1] if trainer.losses else None, "normalize": normalize,
        "fused_optimizer": trainer.fused_optimizer, "direct_step": bool(trainer._direct),
        "cpu_kernels": bool(getattr(trainer.policy, "trained_with_kernels", False)),
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "fast_train.json").write_text(json.dumps({**summary, "losses": trainer.losses}))
    return trainer


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m softmimicgen.fast_train <lerobot-train flags>``: the fast path with lerobot-train's command line
    (``--env.*`` / ``--wandb.*`` flags are accepted; ``--num_workers`` is ignored: nothing to load)."""
    import sys

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    flags = [f for f in (sys.argv[1:] if argv is None else argv) if not f.startswith("--env.discover_packages_path")]
    cfg = parse_train_config(flags)
    fast_train(cfg, log_every=max(1, cfg.log_freq))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
