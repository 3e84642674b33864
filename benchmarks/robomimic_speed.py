"""robomimic 0.3.0's BC-RNN-GMM (low-dim) training speed on a SoftMimicGen dataset, for comparison with ours.

robomimic cannot live in the project venv (see ``/work/shared/notes/policies.md``), so this script runs in its own
venv (``python -m venv /tmp/rmvenv && /tmp/rmvenv/bin/pip install --no-deps robomimic==0.3.0 h5py tensorboardX``,
with a ``.pth`` file pointing at the project venv's site-packages for torch / numpy / pyarrow - the same torch
build for both sides). It converts the LeRobotDataset's ``observation.state``, ``observation.environment_state``
and ``action`` columns (actions min-max scaled to [-1, 1], as our policy sees them) to a robomimic HDF5 file, builds
robomimic's low-dim BC-RNN-GMM (LSTM 2x400, 5 modes, sequences of 10, batch 100; the same 2,007,675-parameter
network shape as our ``bc_rnn_gmm_lowdim``) and times, in rounds, robomimic's own ``TrainUtils.run_epoch``
(``SequenceDataset`` with ``hdf5_cache_mode="all"``, ``num_workers=0``) and ``train_on_batch`` on one fixed batch.

    /tmp/rmvenv/bin/python benchmarks/robomimic_speed.py --dataset /tmp/p/gen_strip [--json out.json]
    .venv/bin/python benchmarks/train_profile.py --dataset /tmp/p/gen_strip --presets bc_rnn_gmm_lowdim
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def to_robomimic_hdf5(dataset: Path, out: Path) -> dict[str, int]:
    """state / env_state / actions per episode into ``out`` (robomimic's ``data/demo_<i>/...`` layout)."""
    import h5py
    import pyarrow.parquet as pq

    tables = [pq.read_table(f) for f in sorted(glob.glob(str(dataset / "data" / "*" / "*.parquet")))]
    cols = {}
    for key in ("observation.state", "observation.environment_state", "action", "episode_index"):
        parts = [t.column(key).to_pylist() for t in tables]
        cols[key] = np.asarray([v for p in parts for v in p], dtype=np.float32 if key != "episode_index" else int)
    act = cols["action"]
    lo, hi = act.min(0), act.max(0)
    act = 2 * (act - lo) / np.maximum(hi - lo, 1e-8) - 1
    with h5py.File(out, "w") as f:
        data = f.create_group("data")
        total = 0
        for i, ep in enumerate(np.unique(cols["episode_index"])):
            m = cols["episode_index"] == ep
            g = data.create_group(f"demo_{i}")
            g.create_dataset("obs/state", data=cols["observation.state"][m])
            g.create_dataset("obs/env_state", data=cols["observation.environment_state"][m])
            g.create_dataset("actions", data=act[m])
            g.attrs["num_samples"] = int(m.sum())
            total += int(m.sum())
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps({"env_name": "softmimicgen", "type": 1, "env_kwargs": {}})
    return {"episodes": i + 1, "frames": total, "state_dim": cols["observation.state"].shape[1],
            "env_dim": cols["observation.environment_state"].shape[1], "action_dim": act.shape[1]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", required=True, type=Path)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    import torch

    torch.set_num_threads(1)
    import robomimic
    import robomimic.utils.obs_utils as ObsUtils  # noqa: N812
    import robomimic.utils.train_utils as TrainUtils  # noqa: N812
    from robomimic.algo import algo_factory
    from robomimic.config import config_factory
    from robomimic.utils.dataset import SequenceDataset

    with tempfile.TemporaryDirectory() as tmp:
        h5 = Path(tmp) / "data.hdf5"
        info = to_robomimic_hdf5(args.dataset, h5)
        config = config_factory("bc")
        with config.values_unlocked():
            config.train.data = str(h5)
            config.train.batch_size = 100
            config.train.seq_length = 10
            config.train.frame_stack = 1
            config.train.hdf5_cache_mode = "all"
            config.train.num_data_workers = 0
            config.train.dataset_keys = ("actions",)
            config.observation.modalities.obs.low_dim = ["state", "env_state"]
            config.observation.modalities.obs.rgb = []
            config.algo.actor_layer_dims = ()
            config.algo.rnn.enabled = True
            config.algo.rnn.horizon = 10
            config.algo.rnn.hidden_dim = 400
            config.algo.rnn.num_layers = 2
            config.algo.gmm.enabled = True
            config.algo.gmm.num_modes = 5
            config.algo.gmm.min_std = 0.0001
            config.algo.optim_params.policy.learning_rate.initial = 1e-3
        ObsUtils.initialize_obs_utils_with_config(config)
        shapes = {"state": [info["state_dim"]], "env_state": [info["env_dim"]]}
        model = algo_factory("bc", config, obs_key_shapes=shapes, ac_dim=info["action_dim"],
                             device=torch.device("cpu"))
        params = sum(p.numel() for p in model.nets.parameters())
        ds = SequenceDataset(hdf5_path=str(h5), obs_keys=("state", "env_state"), dataset_keys=("actions",),
                             load_next_obs=False, frame_stack=1, seq_length=10, pad_frame_stack=True,
                             pad_seq_length=True, get_pad_mask=False, goal_mode=None, hdf5_cache_mode="all",
                             hdf5_use_swmr=True, hdf5_normalize_obs=False, filter_by_attribute=None)
        loader = torch.utils.data.DataLoader(ds, sampler=ds.get_dataset_sampler(), batch_size=100, shuffle=True,
                                             num_workers=0, drop_last=True)
        fixed = model.process_batch_for_training(next(iter(loader)))
        e2e, model_only, cpu_e2e, cpu_model = [], [], [], []
        TrainUtils.run_epoch(model, loader, 0, num_steps=1)  # warm-up
        for r in range(args.rounds):
            t, c = time.perf_counter(), time.process_time()
            TrainUtils.run_epoch(model, loader, r + 1, num_steps=args.steps)
            e2e.append((time.perf_counter() - t) / args.steps)
            cpu_e2e.append((time.process_time() - c) / args.steps)
            t, c = time.perf_counter(), time.process_time()
            for _ in range(args.steps):
                model.train_on_batch(fixed, r + 1, validate=False)
            model_only.append((time.perf_counter() - t) / args.steps)
            cpu_model.append((time.process_time() - c) / args.steps)
    res = {"robomimic": robomimic.__version__, "torch": torch.__version__, "params": params, **info,
           "e2e_steps_per_s": 1 / statistics.median(e2e), "model_steps_per_s": 1 / statistics.median(model_only),
           "cpu_e2e_steps_per_s": 1 / statistics.median(cpu_e2e),
           "cpu_model_steps_per_s": 1 / statistics.median(cpu_model), "load": os.getloadavg()[0]}
    res["e2e_over_model"] = res["model_steps_per_s"] / res["e2e_steps_per_s"]
    print(json.dumps(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
