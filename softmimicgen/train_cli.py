"""``softmimicgen train``: arguments and command (light to import: torch and lerobot load only when it runs).

    softmimicgen train --dataset=DIR --policy=bc_rnn_gmm|diffusion [--preset=NAME] [--steps=N] [--seed=S]
        --output=DIR [--batch_size=B] [--save_freq=N] [--inputs=lowdim|all] [--engine=fast|lerobot]
        [--set key=JSON ...] [--overwrite]

``--engine=fast`` (default) trains with :mod:`softmimicgen.fast_train` (in-memory data, lerobot's policy,
processors, optimizer presets and checkpoint layout: ``<output>/checkpoints/<step>/pretrained_model``);
``--engine=lerobot`` runs ``lerobot-train`` with the same flags.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
from pathlib import Path
from typing import Any

# --------------------------------------------------------------------------------------------------------------------
# ``softmimicgen train``
# --------------------------------------------------------------------------------------------------------------------
#: ``--policy`` -> default preset (the cpu profile)
DEFAULT_PRESETS = {"bc_rnn_gmm": "bc_rnn_gmm_tiny", "diffusion": "diffusion_tiny"}


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``softmimicgen train``."""
    p.add_argument("--dataset", required=True, help="LeRobotDataset root (low-dim features)")
    p.add_argument("--policy", choices=sorted(DEFAULT_PRESETS), default="bc_rnn_gmm")
    p.add_argument("--preset", default=None, help="configs/policy/<preset>.yaml (default: the policy's cpu preset)")
    p.add_argument("--steps", type=int, default=None, help="optimizer steps (default: the preset's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--output", required=True, help="output dir (lerobot layout: checkpoints/<step>/...)")
    p.add_argument("--batch_size", type=int, default=None, help="default: the preset's")
    p.add_argument("--save_freq", type=int, default=None, help="checkpoint every N steps (default: the preset's "
                   "eval_freq; always at the end)")
    p.add_argument("--inputs", choices=["lowdim", "all"], default="lowdim",
                   help="lowdim: observation.state + observation.environment_state only")
    p.add_argument("--engine", choices=["fast", "lerobot"], default="fast",
                   help="fast: in-memory data path (this module); lerobot: run lerobot-train with the same flags")
    p.add_argument("--normalize", choices=["once", "per_batch"], default="once")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--overwrite", action="store_true", help="delete an existing --output first")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=JSON",
                   help="policy field override, e.g. --set horizon=16 (repeatable)")


def run_flags(args: argparse.Namespace) -> list[str]:
    """lerobot-train flags for parsed ``softmimicgen train`` arguments."""
    from softmimicgen.policies.presets import load_preset, policy_flags
    from softmimicgen.training import lowdim_input_features

    preset_name = args.preset or DEFAULT_PRESETS[args.policy]
    preset = load_preset(preset_name)
    if preset.policy_type != args.policy:
        raise ValueError(f"preset {preset_name} is a {preset.policy_type} preset, not {args.policy}")
    overrides: dict[str, Any] = {}
    for item in args.overrides:
        key, _, value = item.partition("=")
        try:
            overrides[key] = json.loads(value)
        except json.JSONDecodeError:
            overrides[key] = value
    if args.inputs == "lowdim":
        overrides.setdefault("input_features", lowdim_input_features(args.dataset))
    steps = args.steps or preset.steps
    from softmimicgen.fast_train import train_flags

    return train_flags(args.dataset, policy_flags(preset_name, overrides=overrides), steps=steps, seed=args.seed,
                       output_dir=args.output, save_freq=args.save_freq or min(preset.eval_freq, steps),
                       batch_size=args.batch_size or preset.batch_size)


def cmd_train(args: argparse.Namespace) -> int:
    """``softmimicgen train``: train one policy with the fast path (or lerobot-train); prints the checkpoint."""
    import subprocess
    import sys

    import torch

    from softmimicgen.fast_train import fast_train, parse_train_config
    from softmimicgen.training import LEROBOT_PLUGIN as PLUGIN
    from softmimicgen.training import subprocess_env

    torch.set_num_threads(max(1, args.threads))
    if Path(args.output).exists():
        if not args.overwrite:
            print(f"error: {args.output} exists (pass --overwrite to replace it)", file=sys.stderr)
            return 2
        shutil.rmtree(args.output)
    flags = run_flags(args)
    if args.engine == "lerobot":
        exe = Path(sys.executable).parent / "lerobot-train"
        cmd = [str(exe) if exe.exists() else "lerobot-train", f"--env.discover_packages_path={PLUGIN}", *flags]
        return subprocess.run(cmd, env=subprocess_env()).returncode
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    trainer = fast_train(parse_train_config(flags), normalize=args.normalize, log_every=trainer_log(args))
    last = Path(args.output) / "checkpoints" / "last" / "pretrained_model"
    s = json.loads((Path(args.output) / "fast_train.json").read_text())
    kernels = " through the compiled CPU kernels" if s.get("cpu_kernels") else ""
    print(f"trained {trainer.step} steps{kernels} in {s['wall_s']:.1f} s ({s['steps_per_s']:.1f} steps/s), "
          f"final loss {s['final_loss']:.4f} -> {last}")
    return 0


def trainer_log(args: argparse.Namespace) -> int:
    """Log every ~10% of the run."""
    return max(1, (args.steps or 1000) // 10)


