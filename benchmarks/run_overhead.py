"""Fixed cost of a ``softmimicgen generate`` run: where the wall time outside attempts goes.

    python benchmarks/run_overhead.py --task=franka_cube_stack --attempts=4,30 --workers=2 --repeats=3 \
        --versions=before=/path/to/old/checkout,after=.

Each run is the real command line (``softmimicgen generate ...`` as its console script runs it: a fresh
interpreter, cameras off, ``--num_demos`` = ``--max_attempts``) timed from outside; :mod:`_overhead_trace`
(installed in the coordinator and every worker through ``sitecustomize``) times the steps inside without changing
the code under test. ``--versions`` names source roots put first on ``PYTHONPATH`` (a checkout with
``softmimicgen/``, ``sim/`` and ``policies/``; an old checkout needs ``softmimicgen/sim`` and
``softmimicgen/policies`` links to its own folders); versions and sizes are interleaved per repeat so that machine
load hits them alike, and every number is a median over the repeats.

Rows (seconds): ``CPU`` (user + system of every process of the run up to its last traced event or its exit: the
load-independent cost; ``in attempts`` = ``run_attempt`` calls, ``outside`` = the rest), ``wall`` (command start to
exit), ``attempts / worker`` (summed attempt time / workers that ran attempts), ``outside attempts`` (the
difference: the fixed cost plus the per-episode writing cost), ``head`` (process start to the first attempt),
``tail`` (last attempt to exit) and the steps: interpreter + imports before ``cmd_generate``, ``validate_run``,
``prepare_work``, executor start, worker start-up (process start to its env ready), env build, shard writing
(``DatasetWriter``), trimming, merge, stats picture, gallery, exit.
With several sizes, ``outside attempts`` is fitted as ``fixed + per_episode * episodes written`` (least squares over
the medians). The last repeat's datasets of each version are compared file by file (``data/``, ``meta/``,
``videos/``: SHA-256) and the result printed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent


def record_source(task: str, out: Path) -> None:
    """One scripted source demo in D, seed 0, cameras off (with the code under ``ROOT``)."""
    subprocess.run([sys.executable, "-m", "softmimicgen.cli", "record-source", f"--task={task}", f"--output={out}",
                    "--num_demos=1", "--seed=0", "--cameras=false"], check=True, cwd=ROOT, capture_output=True)


def run_once(root: Path, source: Path, out: Path, task: str, attempts: int, workers: int, trace: Path) -> dict:
    """One traced ``generate`` command; returns its events and wall time."""
    if trace.exists():
        shutil.rmtree(trace)
    trace.mkdir(parents=True)
    (trace / "sitecustomize.py").write_text(
        f"import sys\nsys.path.insert(0, {str(BENCH)!r})\nimport _overhead_trace\n_overhead_trace.install()\n")
    env = {**os.environ, "PYTHONPATH": f"{root}{os.pathsep}{trace}", "SMG_TRACE_DIR": str(trace),
           "OPENBLAS_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    entry = "import sys; from softmimicgen.cli import main; sys.exit(main())"
    cmd = [sys.executable, "-c", entry, "generate", f"--task={task}", f"--source={source}", f"--output={out}",
           f"--num_demos={attempts}", f"--max_attempts={attempts}", f"--workers={workers}", "--cameras=false",
           "--overwrite"]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.time()
    proc = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
    t1 = time.time()
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)  # every process of the run (all reaped)
    if proc.returncode not in (0, 3):
        raise RuntimeError(f"generate failed ({proc.returncode}): {proc.stderr[-2000:]}")
    events = []
    for f in trace.glob("*.jsonl"):
        events += [json.loads(line) for line in f.read_text().splitlines() if line.strip()]
    stats = json.loads((out / "stats.json").read_text())
    return {"events": events, "t0": t0, "t1": t1, "cpu": cpu, "num_success": stats["num_success"]}


def breakdown(run: dict) -> dict[str, float]:
    """Seconds per step of one traced run (see the module doc)."""
    ev = run["events"]
    by: dict[str, list[dict]] = defaultdict(list)
    for e in ev:
        by[e["name"].rsplit(".", 1)[-1] if e["name"].startswith("softmimicgen.") else e["name"]].append(e)
    # DatasetWriter methods keep their class in the key
    for e in ev:
        if ".DatasetWriter." in e["name"]:
            by["DatasetWriter." + e["name"].rsplit(".", 1)[-1]].append(e)

    def total(name: str) -> float:
        return sum(e["t1"] - e["t0"] for e in by.get(name, []))

    cmd = by["cmd_generate"][0]
    coord = cmd["pid"]
    start = next(e["t0"] for e in by["process_start"] if e["pid"] == coord)
    attempts = by["run_attempt"]
    attempt_s = sum(e["t1"] - e["t0"] for e in attempts)
    workers = {e["pid"] for e in attempts}
    starts = {e["pid"]: e["t0"] for e in by["process_start"]}
    ctx_first: dict[int, dict] = {}  # per process, its first env build (a probe job, or its first shard's)
    for e in sorted(by["_worker_context"] + by["_prepare_worker"], key=lambda e: e["t0"]):
        ctx_first.setdefault(e["pid"], e)
    worker_start = [ctx_first[p]["t1"] - starts.get(p, ctx_first[p]["t0"]) for p in workers if p in ctx_first]
    env_build = [ctx_first[p]["t1"] - ctx_first[p]["t0"] for p in workers if p in ctx_first]
    writing = sum(total(f"DatasetWriter.{m}") for m in ("__init__", "write_episode", "close", "abort"))
    plot, gallery = total("plot_stats"), total("write_generation_gallery")
    wall = run["t1"] - start
    attempt_cpu = sum(e.get("cpu", 0.0) for e in attempts)
    last_cpu: dict[int, float] = defaultdict(float)
    for e in ev:
        last_cpu[e["pid"]] = max(last_cpu[e["pid"]], e.get("pcpu", 0.0))
    cpu = sum(last_cpu.values())
    return {
        "CPU, all processes": cpu,
        "CPU in attempts": attempt_cpu,
        "CPU outside attempts": cpu - attempt_cpu,
        "processes": float(len(last_cpu)),
        "wall": wall,
        "attempts / worker": attempt_s / max(len(workers), 1),
        "outside attempts": wall - attempt_s / max(len(workers), 1),
        "head: start to first attempt": min(e["t0"] for e in attempts) - start,
        "tail: last attempt to exit": run["t1"] - max(e["t1"] for e in attempts),
        "coordinator interpreter + imports": cmd["t0"] - start,
        "generate() start to prepare_work (checks, probe, executor)":
            by["prepare_work"][0]["t0"] - by["generate"][0]["t0"],
        "validate_run (probe in this process)": total("validate_run"),
        "prepare_work": total("prepare_work"),
        "executor + progress queue start": total("make_executor") + total("_progress_queue"),
        "worker start-up (to env ready, mean)": statistics.fmean(worker_start) if worker_start else 0.0,
        "env build in worker (mean)": statistics.fmean(env_build) if env_build else 0.0,
        "shard writing (DatasetWriter, all workers)": writing,
        "trim (keep_first_episodes)": total("keep_first_episodes"),
        "merge (without reports)": total("merge_datasets") - plot - gallery,
        "stats picture": plot,
        "gallery": gallery,
        "finish total": total("finish"),
        "exit after cmd_generate": run["t1"] - cmd["t1"],
        "episodes written": float(run["num_success"]),
    }


def dataset_digest(root: Path) -> dict[str, str]:
    """SHA-256 of every file of a dataset's ``data/``, ``meta/`` and ``videos/``."""
    out = {}
    for sub in ("data", "meta", "videos"):
        for f in sorted((root / sub).rglob("*")):
            if f.is_file():
                out[str(f.relative_to(root))] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def fit(points: list[tuple[float, float]]) -> tuple[float, float] | None:
    """Least-squares ``y = a + b x`` over (x, y) points (None with fewer than two distinct x)."""
    xs = [x for x, _ in points]
    if len(set(xs)) < 2:
        return None
    mx, my = statistics.fmean(xs), statistics.fmean(y for _, y in points)
    b = sum((x - mx) * (y - my) for x, y in points) / sum((x - mx) ** 2 for x in xs)
    return my - b * mx, b


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="franka_cube_stack")
    p.add_argument("--attempts", default="4,30", help="comma-separated run sizes (attempts = demos asked)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--versions", default=f"current={ROOT}", help="name=root,... (source roots to compare)")
    p.add_argument("--source", default=None, help="source dataset (default: record one demo, seed 0)")
    p.add_argument("--output", default="outputs/bench_overhead")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    out = Path(args.output).resolve()
    out.mkdir(parents=True, exist_ok=True)
    versions = dict(v.split("=", 1) for v in args.versions.split(","))
    sizes = [int(s) for s in args.attempts.split(",")]
    source = Path(args.source).resolve() if args.source else out / f"{args.task}_source"
    if not source.exists():
        record_source(args.task, source)
    load0 = os.getloadavg()
    rows: dict[tuple[str, int], list[dict[str, float]]] = defaultdict(list)
    for rep in range(args.repeats):
        for n in sizes:
            for name, root in versions.items():
                dest = out / f"{name}_{n}"
                run = run_once(Path(root).resolve(), source, dest, args.task, n, args.workers, out / "trace")
                b = breakdown(run)
                rows[(name, n)].append(b)
                print(f"repeat {rep} {name} n={n}: wall {b['wall']:.1f} s, outside attempts "
                      f"{b['outside attempts']:.1f} s, load {os.getloadavg()[0]:.1f}", file=sys.stderr, flush=True)
    load1 = os.getloadavg()
    med = {k: {m: statistics.median(r[m] for r in v) for m in v[0]} for k, v in rows.items()}
    cols = [(name, n) for n in sizes for name in versions]
    lines = [f"load average {load0[0]:.1f} at start, {load1[0]:.1f} at end; {args.repeats} repeats, medians (s); "
             f"task {args.task}, {args.workers} workers, cameras off", "",
             "| step | " + " | ".join(f"{name}, {n} attempts" for name, n in cols) + " |",
             "|---|" + "---:|" * len(cols)]
    for metric in med[cols[0]]:
        lines.append(f"| {metric} | " + " | ".join(f"{med[c][metric]:.2f}" for c in cols) + " |")
    for name in versions:
        for metric in ("outside attempts", "CPU outside attempts"):
            f = fit([(r["episodes written"], r[metric]) for n in sizes for r in rows[(name, n)]])
            if f:
                lines.append(f"{name}: {metric} = {f[0]:.2f} s + {f[1]:.3f} s per episode written")
    if len(versions) > 1:
        names = list(versions)
        for n in sizes:
            digests = {v: dataset_digest(out / f"{v}_{n}") for v in names}
            same = all(digests[v] == digests[names[0]] for v in names[1:])
            lines.append(f"{n} attempts: datasets of {', '.join(names)} "
                         f"{'bit-identical' if same else 'DIFFER'} ({len(digests[names[0]])} files)")
            if not same:
                diff = sorted(k for v in names[1:] for k in set(digests[v]) ^ set(digests[names[0]])
                              | {k for k in digests[v] if digests[v].get(k) != digests[names[0]].get(k)})
                lines.append(f"  differing files: {diff[:10]}")
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": {f"{k[0]}_{k[1]}": v for k, v in rows.items()},
                                               "load": [load0, load1]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
