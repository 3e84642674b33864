"""CPU Table 1 for franka_rope as run for docs/benchmarks.md: BC-RNN-GMM (tiny preset) on the source demo vs on the
generated data, one seed, 20 D' rollouts per checkpoint.

Expects ``outputs/table1/rope_source`` (``softmimicgen record-source --task=franka_rope --num_demos=1 --cameras=false``)
and ``outputs/table1/rope_generated`` (``softmimicgen generate ... --num_demos=200 --cameras=false``).
Usage: ``OMP_NUM_THREADS=1 python recipes/table1_cpu_rope.py x 0`` (steps per data set below; seeds after the x).
"""
import json
import shutil
import sys
import time
from pathlib import Path

from lerobot.datasets.lerobot_dataset import LeRobotDataset

from softmimicgen.datasets import strip_datagen
from softmimicgen.training import make_specs, markdown_table, run_seeds

OUT = Path("outputs/table1")
STEPS = {"source": 600, "generated": 1500}
SEEDS = [int(s) for s in sys.argv[2].split(",")] if len(sys.argv) > 2 else [0]

def slim(root: Path) -> Path:
    """A copy without datagen.* columns (lerobot's per-item feature copies scale with the column count)."""
    out = root.with_name(root.name + "_policy")
    if not out.exists():
        strip_datagen(root, out)
    return out

summaries = {}
for name, root in (("source (1 demo)", OUT / "rope_source"), ("generated", OUT / "rope_generated")):
    while not root.exists():
        time.sleep(10)
    data = slim(root)
    steps = STEPS[name.split()[0]]
    tr, ev = make_specs(data, "franka_rope", "bc_rnn_gmm", "cpu", steps=steps, eval_freq=steps // 2, n_episodes=20,
                        task_kwargs={"cameras": []})
    tr.num_workers = 0
    cell = OUT / "cells" / name.split()[0]
    if cell.exists():
        shutil.rmtree(cell)
    t0 = time.time()
    res = run_seeds(f"franka_rope / {name} / bc_rnn_gmm", tr, ev, cell, seeds=SEEDS)
    episodes = LeRobotDataset(f"local/{data.name}", root=data, video_backend="pyav").meta.total_episodes
    summaries[name] = {**res["summary"], "wall_s": time.time() - t0, "episodes": episodes}
    (OUT / "table1.json").write_text(json.dumps(summaries, indent=2))
print(markdown_table(summaries, title=f"Table 1, franka_rope, cpu profile, steps {STEPS}, seeds {SEEDS}"))
