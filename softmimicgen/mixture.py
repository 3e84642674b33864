"""A weighted mixture of LeRobotDatasets (simulated and real) for co-training.

lerobot 0.6.1 trains on one dataset only (a list of repo ids raises ``NotImplementedError``). This module provides
the pieces a co-training loop needs:

* :class:`FeatureMapping` per dataset: key renames (``observation.images.top`` -> ``observation.images.scene``),
  index selection / reordering of a feature's last dimension (a state subset, a different joint order), features to
  drop;
* :func:`reconcile`: after mapping, every dataset must agree on fps and, for every kept feature, dtype, shape and
  meaning (the feature ``names``, and the action space recorded by SoftMimicGen: end-effector vs joint); otherwise a
  :class:`MixtureError` says which feature differs and how;
* :class:`MixtureDataset`: a ``torch.utils.data.Dataset`` over the mapped datasets, with
  :meth:`~MixtureDataset.sampler` drawing frames with the given dataset weights (e.g. 0.1 sim / 0.9 real) or with
  per-episode balancing inside each dataset;
* :func:`combined_stats`: normalisation statistics of the mixture *as sampled* (weighted mean and variance by the
  law of total variance, min/max over all, counts summed);
* :class:`InMemoryMixture`: the fast path for small non-video mixtures: every frame of every dataset read once into
  tensors (``softmimicgen.fast_train.InMemoryFrames``: lerobot's delta-timestamp windows and padding), mapped,
  normalised once, and batches drawn with the mixture's weights without a ``DataLoader``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

BALANCES = ("dataset", "episode")


class MixtureError(ValueError):
    """Two datasets of a mixture cannot be reconciled (the message names the feature and the difference)."""


@dataclass
class FeatureMapping:
    """How one dataset's features become the mixture's features.

    Attributes:
        rename: source key -> mixture key (applied first; ``<key>_is_pad`` follows its key).
        select: mixture key -> indices into the feature's last dimension (subset and/or reorder), applied to frames
            and statistics; its ``names`` follow.
        drop: source keys left out of the mixture.
    """

    rename: dict[str, str] = field(default_factory=dict)
    select: dict[str, list[int]] = field(default_factory=dict)
    drop: list[str] = field(default_factory=list)

    def key(self, source_key: str) -> str:
        return self.rename.get(source_key, source_key)

    def source_key(self, mixture_key: str, source_keys: Sequence[str]) -> str | None:
        """The dataset key (among ``source_keys``, not dropped) that becomes ``mixture_key``, if any."""
        found = [k for k in source_keys if k not in self.drop and self.key(k) == mixture_key]
        return found[0] if found else None

    def features(self, features: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
        """The mapped feature specs (shape and names follow ``select``)."""
        out: dict[str, dict[str, Any]] = {}
        for key, feat in features.items():
            if key in self.drop:
                continue
            new = dict(feat, shape=tuple(feat["shape"]))
            mkey = self.key(key)
            if mkey in self.select:
                idx = list(self.select[mkey])
                n = int(new["shape"][-1])
                bad = [i for i in idx if not -n <= i < n]
                if bad:
                    raise MixtureError(f"select[{mkey!r}] has indices {bad} outside a last dimension of {n}")
                new["shape"] = (*new["shape"][:-1], len(idx))
                names = new.get("names")
                if isinstance(names, list) and len(names) == n:
                    new["names"] = [names[i] for i in idx]
            out[mkey] = new
        return out

    def item(self, item: Mapping[str, Any]) -> dict[str, Any]:
        """Map one sample (``LeRobotDataset.__getitem__`` output)."""
        out: dict[str, Any] = {}
        for key, value in item.items():
            base = key[: -len("_is_pad")] if key.endswith("_is_pad") else key
            if base in self.drop:
                continue
            mkey = self.key(base) + key[len(base):]
            if mkey in self.select and not key.endswith("_is_pad"):
                value = value[..., list(self.select[mkey])]
            out[mkey] = value
        return out

    def stats(self, stats: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, np.ndarray]]:
        """Map a dataset's statistics (per-element stats are selected like the frames)."""
        out: dict[str, dict[str, np.ndarray]] = {}
        for key, st in stats.items():
            if key in self.drop:
                continue
            mkey = self.key(key)
            new = {}
            for name, value in st.items():
                arr = np.asarray(value, dtype=np.float64)
                if mkey in self.select and name != "count" and arr.ndim >= 1 and arr.shape[-1] > 1:
                    arr = arr[..., list(self.select[mkey])]
                new[name] = arr
            out[mkey] = new
        return out


@dataclass
class MixtureSource:
    """One member of a mixture: a LeRobotDataset by ``repo_id`` (from ``root`` on disk, else the Hub), its sampling
    ``weight`` (relative; normalised over the mixture) and its :class:`FeatureMapping`."""

    repo_id: str
    root: str | None = None
    weight: float = 1.0
    mapping: FeatureMapping = field(default_factory=FeatureMapping)
    name: str | None = None

    @property
    def label(self) -> str:
        return self.name or self.repo_id


def _action_space(root: str | Path | None) -> str | None:
    """The action space SoftMimicGen recorded (``eef`` / ``joint``), if the dataset says."""
    if root is None:
        return None
    path = Path(root) / "meta" / "softmimicgen.json"
    try:
        side = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    config = side.get("config") or {}
    return config.get("action_space") or side.get("action_space") or "eef"


def reconcile(sources: Sequence[MixtureSource], metas: Sequence[Any],
              keys: Sequence[str] | None = None) -> dict[str, dict[str, Any]]:
    """The mixture's features, checked for agreement across datasets (``metas``: their ``LeRobotDatasetMetadata``).

    ``keys`` limits the check to those mixture features (default: the features every dataset has, after mapping;
    each of ``keys`` must then exist in every dataset). Raises :class:`MixtureError` naming the feature and what
    differs: fps, dtype, shape, names, or the action space (end-effector vs joint).
    """
    if len(sources) != len(metas) or not sources:
        raise MixtureError("a mixture needs at least one dataset, and one metadata object per dataset")
    fps = {s.label: int(m.fps) for s, m in zip(sources, metas, strict=True)}
    if len(set(fps.values())) > 1:
        raise MixtureError(f"fps differs: {fps} (resample one dataset first: every frame is one control step)")
    mapped = [s.mapping.features(m.features) for s, m in zip(sources, metas, strict=True)]
    common = set(mapped[0]).intersection(*mapped[1:])
    wanted = list(keys) if keys is not None else sorted(common)
    for key in wanted:
        missing = [s.label for s, f in zip(sources, mapped, strict=True) if key not in f]
        if missing:
            raise MixtureError(f"feature {key!r} is missing from {missing} (rename a key with FeatureMapping.rename)")
    first, ref = sources[0], mapped[0]
    for src, feats in zip(sources[1:], mapped[1:], strict=True):
        for key in wanted:
            a, b = ref[key], feats[key]
            for what in ("dtype", "shape"):
                if tuple(np.atleast_1d(a[what])) != tuple(np.atleast_1d(b[what])):
                    raise MixtureError(f"feature {key!r} differs in {what}: {first.label} has {a[what]}, "
                                       f"{src.label} has {b[what]} (FeatureMapping.select picks a subset/order)")
            na, nb = a.get("names"), b.get("names")
            if isinstance(na, list) and isinstance(nb, list) and na != nb:
                raise MixtureError(f"feature {key!r} differs in meaning: {first.label} names {na}, {src.label} "
                                   f"names {nb}")
    if "action" in wanted:
        spaces = {s.label: _action_space(s.root) for s in sources}
        known = {v for v in spaces.values() if v is not None}
        if len(known) > 1:
            raise MixtureError(f"feature 'action' differs in meaning: action spaces {spaces} (end-effector and "
                               "joint actions cannot be mixed; record both in one space, e.g. --action_space=joint)")
    return {k: ref[k] for k in wanted}


def frame_weights(episode_lengths: Sequence[Sequence[int]], weights: Sequence[float],
                  balance: str = "dataset") -> np.ndarray:
    """Per-frame sampling probabilities (sum 1) over the concatenated datasets.

    ``balance="dataset"``: dataset ``d`` gets probability ``weights[d] / sum(weights)``, spread evenly over its
    frames. ``"episode"``: the same per dataset, and within it every episode is equally likely whatever its length.
    """
    if balance not in BALANCES:
        raise MixtureError(f"balance must be one of {BALANCES}, got {balance!r}")
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (len(episode_lengths),) or (w < 0).any() or not np.isfinite(w).all() or w.sum() <= 0:
        raise MixtureError(f"weights must be one finite non-negative number per dataset, not all 0; got {weights}")
    w = w / w.sum()
    parts = []
    for wd, lengths in zip(w, episode_lengths, strict=True):
        lengths = np.asarray(lengths, dtype=np.int64)
        if balance == "dataset":
            parts.append(np.full(int(lengths.sum()), wd / max(int(lengths.sum()), 1)))
        else:
            parts.append(np.repeat(wd / len(lengths) / np.maximum(lengths, 1), lengths))
    return np.concatenate(parts)


def combined_stats(stats: Sequence[Mapping[str, Mapping[str, Any]]], weights: Sequence[float],
                   keys: Sequence[str]) -> dict[str, dict[str, np.ndarray]]:
    """Normalisation statistics of the mixture as sampled with ``weights`` (per dataset, normalised).

    mean = sum w_d mean_d; std from the law of total variance; min/max over the datasets sampled (weight > 0);
    count summed. Quantiles
    are left out (not combinable from summaries): use MEAN_STD or MIN_MAX normalisation with a mixture.
    """
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    out: dict[str, dict[str, np.ndarray]] = {}
    for key in keys:
        per = [s[key] for s in stats]
        mean = sum(wd * np.asarray(p["mean"], np.float64) for wd, p in zip(w, per, strict=True))
        second = sum(wd * (np.asarray(p["std"], np.float64) ** 2 + np.asarray(p["mean"], np.float64) ** 2)
                     for wd, p in zip(w, per, strict=True))
        out[key] = {
            "mean": mean,
            "std": np.sqrt(np.maximum(second - mean**2, 0.0)),
            "min": np.min([np.asarray(p["min"], np.float64) for wd, p in zip(w, per, strict=True) if wd > 0], axis=0),
            "max": np.max([np.asarray(p["max"], np.float64) for wd, p in zip(w, per, strict=True) if wd > 0], axis=0),
            "count": np.asarray([sum(int(np.ravel(p.get("count", [0]))[0]) for p in per)]),
        }
    return out


class MixtureDataset:
    """Several LeRobotDatasets seen as one, each through its :class:`FeatureMapping`.

    Indexing runs over the concatenation (dataset 0's frames first); :meth:`sampler` draws with the mixture's
    weights. ``keys``: the mixture features to keep and check (default: those all datasets share after mapping).
    ``delta_timestamps`` (keyed by mixture features, seconds) is translated to every dataset's own keys; it and
    other keyword arguments go to every ``LeRobotDataset``.
    """

    def __init__(self, sources: Sequence[MixtureSource], keys: Sequence[str] | None = None,
                 balance: str = "dataset", datasets: Sequence[Any] | None = None, **dataset_kwargs: Any) -> None:
        if datasets is None:
            from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

            from softmimicgen.datasets import VIDEO_BACKEND

            dataset_kwargs.setdefault("video_backend", VIDEO_BACKEND)
            delta = dataset_kwargs.pop("delta_timestamps", None)
            datasets = []
            for s in sources:
                own = None
                if delta is not None:
                    names = list(LeRobotDatasetMetadata(s.repo_id, root=s.root).features)
                    own = {sk: v for k, v in delta.items() if (sk := s.mapping.source_key(k, names)) is not None}
                datasets.append(LeRobotDataset(s.repo_id, root=s.root, delta_timestamps=own, **dataset_kwargs))
        self.sources, self.datasets = list(sources), list(datasets)
        self.features = reconcile(self.sources, [d.meta for d in self.datasets], keys)
        self.keys = list(self.features)
        self.balance = balance
        self.fps = int(self.datasets[0].meta.fps)
        self._offsets = np.cumsum([0] + [len(d) for d in self.datasets])
        lengths = [self._episode_lengths(d) for d in self.datasets]
        self.weights = frame_weights(lengths, [s.weight for s in self.sources], balance)
        mapped = [s.mapping.stats(d.meta.stats) for s, d in zip(self.sources, self.datasets, strict=True)]
        stat_keys = [k for k in self.keys if self.features[k]["dtype"] != "string" and all(k in m for m in mapped)]
        self.stats = combined_stats(mapped, [s.weight for s in self.sources], stat_keys)

    @staticmethod
    def _episode_lengths(ds: Any) -> list[int]:
        eps = ds.meta.episodes
        return [int(x) for x in eps["length"]]

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def locate(self, index: int) -> tuple[int, int]:
        """(dataset number, index inside it) of a mixture index."""
        if not 0 <= index < len(self):
            raise IndexError(index)
        d = int(np.searchsorted(self._offsets, index, side="right") - 1)
        return d, int(index - self._offsets[d])

    def __getitem__(self, index: int) -> dict[str, Any]:
        d, i = self.locate(int(index))
        item = self.sources[d].mapping.item(self.datasets[d][i])
        keep = set(self.keys) | {k + "_is_pad" for k in self.keys} | {"task", "index", "episode_index",
                                                                        "frame_index", "timestamp", "task_index"}
        out = {k: v for k, v in item.items() if k in keep}
        out["mixture_source"] = d
        return out

    def sampler(self, num_samples: int, seed: int = 0):
        """A ``torch.utils.data.WeightedRandomSampler`` over mixture indices with the mixture's weights."""
        import torch

        gen = torch.Generator().manual_seed(int(seed))
        return torch.utils.data.WeightedRandomSampler(torch.as_tensor(self.weights, dtype=torch.double),
                                                      num_samples=int(num_samples), replacement=True, generator=gen)


class InMemoryMixture:
    """A :class:`MixtureDataset`'s frames in memory, for training small low-dim policies fast on CPU.

    Every dataset's columns ``keys`` (mixture names) are read once through
    :class:`softmimicgen.fast_train.InMemoryFrames` (the same delta-timestamp windows and ``<key>_is_pad`` as
    ``LeRobotDataset.__getitem__``), renamed and index-selected by the dataset's :class:`FeatureMapping`.
    :meth:`sample` draws ``batch_size`` frames with the mixture's per-frame weights (with replacement, as
    :meth:`MixtureDataset.sampler`) and gathers them: what a ``DataLoader`` over the mixture with that sampler
    yields, grouped by dataset inside the batch. Video features are refused (decode them with the DataLoader path).
    """

    def __init__(self, mixture: MixtureDataset, keys: Sequence[str] | None = None) -> None:
        import torch

        from softmimicgen.fast_train import InMemoryFrames

        self.keys = list(keys if keys is not None else [k for k in mixture.keys
                                                        if mixture.features[k]["dtype"] not in ("string",)])
        self.frames = []
        for src, ds in zip(mixture.sources, mixture.datasets, strict=True):
            names = list(ds.meta.features)
            own = [src.mapping.source_key(k, names) for k in self.keys]
            missing = [k for k, o in zip(self.keys, own, strict=True) if o is None]
            if missing:
                raise MixtureError(f"{src.label} has no feature for {missing}")
            frames = InMemoryFrames(ds, own)
            data, delta = {}, {}
            for mkey, okey in zip(self.keys, own, strict=True):
                col = frames.data[okey]
                if mkey in src.mapping.select:
                    col = col[..., list(src.mapping.select[mkey])].contiguous()
                data[mkey] = col
                if okey in frames.delta_indices:
                    delta[mkey] = frames.delta_indices[okey]
            frames.data = {**{k: v for k, v in frames.data.items() if k not in own}, **data}
            frames.delta_indices, frames.keys = delta, list(self.keys)
            self.frames.append(frames)
        sizes = [f.num_frames for f in self.frames]
        if sizes != [len(d) for d in mixture.datasets]:
            raise MixtureError(f"frame counts {sizes} differ from the datasets' lengths")
        self.offsets = np.cumsum([0, *sizes])
        self.weights = torch.as_tensor(mixture.weights, dtype=torch.double)

    def normalize_(self, preprocessor: Any, keys: Sequence[str]) -> None:
        """Normalise the columns ``keys`` of every dataset once with the policy's ``preprocessor`` (element-wise,
        so gathering normalised frames equals normalising gathered frames)."""
        for frames in self.frames:
            frames.normalize_(preprocessor, keys)

    def sample(self, batch_size: int, generator: Any) -> dict[str, Any]:
        """``batch_size`` frames drawn with the mixture's weights (``generator``: a ``torch.Generator``), collated;
        ``mixture_source`` (B,) says which dataset each row came from."""
        import torch

        idx = torch.multinomial(self.weights, int(batch_size), replacement=True, generator=generator)
        parts, sources = [], []
        for d, frames in enumerate(self.frames):
            lo, hi = int(self.offsets[d]), int(self.offsets[d + 1])
            rows = idx[(idx >= lo) & (idx < hi)] - lo
            if len(rows):
                parts.append(frames.batch(rows))
                sources.append(torch.full((len(rows),), d, dtype=torch.long))
        out: dict[str, Any] = {}
        for key in parts[0]:
            vals = [p[key] for p in parts]
            out[key] = sum(vals, []) if isinstance(vals[0], list) else torch.cat(vals)
        out["mixture_source"] = torch.cat(sources)
        return out
