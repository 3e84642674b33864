"""Merge cost vs number of shards: LeRobot's ``aggregate_datasets`` with a data-file cap of ``--caps`` MB.

    python benchmarks/merge_scaling.py --dataset outputs/franka/franka_cube_stack/gen500 --shards 40,80 \
        --caps 100,8 [--episodes-per-shard 4]

A run of ``generate`` writes shards of ``shard_size`` (4) attempts and merges them at the end
(``softmimicgen.datasets.merge_datasets``). This builds one shard of the first ``--episodes-per-shard`` episodes of
``--dataset`` (``keep_first_episodes``), copies it ``K`` times (what ``K`` shards of a real run look like on disk) and
times the merge of the ``K`` copies with each data-file cap (LeRobot's default is 100 MB; ``MERGE_DATA_FILE_MB``
is softmimicgen's). Prints the CPU seconds of this process per merge, the bytes merged and the data files written.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import softmimicgen.datasets as datasets_mod  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", required=True, help="a generated LeRobotDataset (its first episodes form the shard)")
    p.add_argument("--shards", default="40,80", help="numbers of shards, comma-separated")
    p.add_argument("--caps", default="100,8", help="data-file caps in MB, comma-separated")
    p.add_argument("--episodes-per-shard", type=int, default=4)
    args = p.parse_args(argv)
    counts = [int(x) for x in args.shards.split(",")]
    caps = [float(x) for x in args.caps.split(",")]
    with tempfile.TemporaryDirectory(prefix="merge_scaling_") as tmp:
        tmp = Path(tmp)
        base = datasets_mod.keep_first_episodes(Path(args.dataset), args.episodes_per_shard, tmp / "base")
        shard_mb = sum(f.stat().st_size for f in (base / "data").glob("*/*.parquet")) / 2**20
        shards = []
        for i in range(max(counts)):
            dst = tmp / f"shard-{i:05d}"
            shutil.copytree(base, dst)
            shards.append(dst)
        print(f"one shard: {args.episodes_per_shard} episodes, {shard_mb:.2f} MB of data")
        print("| shards | episodes | data (MB) | cap (MB) | merge CPU s | wall s | data files |")
        print("|---:|---:|---:|---:|---:|---:|---:|")
        for k in counts:
            for cap in caps:
                datasets_mod.MERGE_DATA_FILE_MB = cap
                out = tmp / f"merged-{k}-{cap:g}"
                c0, w0 = time.process_time(), time.perf_counter()
                datasets_mod.merge_datasets(shards[:k], out, {"task": "merge_scaling"})
                cpu, wall = time.process_time() - c0, time.perf_counter() - w0
                files = len(list((out / "data").glob("*/*.parquet")))
                print(f"| {k} | {k * args.episodes_per_shard} | {k * shard_mb:.1f} | {cap:g} | {cpu:.1f} | {wall:.1f} "
                      f"| {files} |", flush=True)
                shutil.rmtree(out)


if __name__ == "__main__":
    main()
