"""Source-selection benchmark: success on D' with N source demos and each selection strategy.

    python benchmarks/selection.py --tasks=franka_rope,franka_towel --sources=1,3,10 \
        --strategies=registration_cost,nearest_object,random --attempts=50 --k=1 [--source_distribution=source]
    python benchmarks/selection.py --tasks=yam_towel --sources=3 --strategies=registration_cost --k=1,3   # k=1 vs 3

Per task: record ``max(sources)`` scripted demos once (scene seeds ``source_seed, source_seed + 1, ...``; cameras
off) and use their first N episodes as the source library of every setting with N sources (nested libraries). Each
setting (N, strategy) then runs the same attempts ``0 .. attempts-1`` (same ``--seed``, so the same D' scenes) in
this process through :func:`softmimicgen.generator.run_attempt` (no dataset is written: the attempts are what a
``generate`` run would do, minus the writing). ``registration_cost`` and ``nearest_object`` pick among the ``k``
best (``--k``, comma-separated for several settings; 1 = the paper's argmin), ``random`` uniformly. With one
source every strategy and k picks it, so N=1 runs once (``registration_cost``, the first k).

``--select_source=shared`` makes the first choice of an attempt fix the source episode for its later subtasks
(MimicGen's default, ``generation_select_src_per_subtask=False``) on this env instance; the Franka tasks' own
spec is ``per_arm`` (a new choice per subtask).

``--source_distribution=target`` records the sources with the scripted demonstrator in the task's wide distribution
(scene seeds from ``source_seed``, disjoint from the attempt seeds) instead of the narrow D: a source set with more
variety, for when the narrow D makes every source alike. ``--source_distribution=mixed``: the first source from D,
the others from the wide distribution (a library where one source differs in kind from the rest).

Analysis written with every setting: per attempt the registration cost of every source at the first subtask
(the scene right after the reset, where the first choice is made), the cost rank of the chosen source, and simple
scene descriptors (rope: bend of each half, towel: side length and yaw) of the scene and of every source, so one can
see whether a lower cost goes with success. Prints Markdown tables and writes ``<output>/selection_bench.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402

from softmimicgen.generator import GenerationConfig, Registrar, attempt_seed, run_attempt  # noqa: E402
from softmimicgen.source import SourceLibrary  # noqa: E402

STRATEGIES = ("registration_cost", "nearest_object", "random")


# --------------------------------------------------------------------------------------------------------------
# statistics
# --------------------------------------------------------------------------------------------------------------
def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval (95% for the default ``z``) of a binomial proportion ``successes / n``."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def point_biserial(values: list[float], outcomes: list[bool]) -> float | None:
    """Pearson correlation between ``values`` and 0/1 ``outcomes`` (None when either is constant)."""
    x, y = np.asarray(values, float), np.asarray(outcomes, float)
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(np.corrcoef(x, y)[0, 1])


# --------------------------------------------------------------------------------------------------------------
# sources
# --------------------------------------------------------------------------------------------------------------
def record_sources(task: str, output: Path, num: int, seed: int, distribution: str) -> list[int]:
    """Record ``num`` successful scripted demos (cameras off) at ``output``; the scene seeds used.

    ``distribution="source"`` is ``softmimicgen record-source``; ``"target"`` runs the same scripted demonstrator
    from ``reset(seed, "target")`` (the task's wide distribution) and writes the same dataset layout; ``"mixed"``:
    episode 0 from the narrow D (scene seed ``seed``), the others from the wide distribution (seeds from ``seed``).
    """
    if distribution == "source":
        from softmimicgen.recording import record_source

        return record_source(task, output, num_demos=num, seed=seed, cameras=False, show_progress=False).seeds
    from softmimicgen.sim.registry import make_task

    from softmimicgen.datasets import DatasetWriter, dataset_features, env_sidecar
    from softmimicgen.recording import camera_kwargs, make_frame, task_description

    env = make_task(task, **camera_kwargs(False, 84))
    env.reset(seed, distribution.replace("mixed", "target"))
    sidecar = {**env_sidecar(env), "kind": "source", "recorded_by": "scripted_demonstrator", "base_seed": seed,
               "grasp_mode": getattr(env, "grasp_mode", None), "distribution": distribution}
    seeds: list[int] = []
    with DatasetWriter(output, env.fps, dataset_features(env), sidecar=sidecar, overwrite=True) as writer:
        s = seed
        while len(seeds) < num and s < seed + 3 * num:
            dist = "source" if distribution == "mixed" and not seeds else distribution.replace("mixed", "target")
            env.reset(s, dist)
            demo = env.make_demonstrator(s)
            frames = []
            for _ in range(env.max_episode_steps):
                action = demo(env)
                if action is None:
                    break
                frames.append(make_frame(env, action, s))
                env.step(action)
            if frames and env.is_success():
                writer.write_episode(frames, task_description(env), {"seed": s, "kind": "source",
                                                                     "distribution": dist})
                seeds.append(s)
                if dist == "source" and distribution == "mixed":
                    continue  # the wide-distribution episodes start from the same seed
            s += 1
    env.close()
    if len(seeds) < num:
        raise RuntimeError(f"{task}: the scripted demonstrator succeeded on only {len(seeds)} of {s - seed} seeds")
    return seeds


def sub_library(library: SourceLibrary, num: int) -> SourceLibrary:
    """The library restricted to its first ``num`` source episodes (by episode index)."""
    keep = {ep.episode_index for ep in sorted(library.episodes, key=lambda e: e.episode_index)[:num]}
    return replace(library, episodes=[e for e in library.episodes if e.episode_index in keep],
                   boundaries={a: {e: b for e, b in eps.items() if e in keep} for a, eps in library.boundaries.items()},
                   segments={k: [s for s in v if s.episode_index in keep] for k, v in library.segments.items()})


# --------------------------------------------------------------------------------------------------------------
# scene descriptors (for the analysis only)
# --------------------------------------------------------------------------------------------------------------
def _heading(v: np.ndarray) -> float:
    return float(np.arctan2(v[1], v[0]))


def _wrap_deg(a: float) -> float:
    return float(np.rad2deg((a + np.pi) % (2 * np.pi) - np.pi))


def describe(task: str, nodes: np.ndarray) -> dict[str, float]:
    """A few numbers that say how a scene differs (degrees, metres): the rope's signed bend of the grasped half
    (vertex 0 side) and of the other half; the towel's side length (vertex 0 -> 9) and the yaw of that edge."""
    if task == "franka_rope":
        n = len(nodes)
        m = (n - 1) // 2
        bend0 = _wrap_deg(_heading(nodes[0, :2] - nodes[1, :2]) - _heading(nodes[m - 1, :2] - nodes[m, :2]))
        bend1 = _wrap_deg(_heading(nodes[n - 1, :2] - nodes[n - 2, :2]) - _heading(nodes[m + 1, :2] - nodes[m, :2]))
        return {"bend_grasped_deg": bend0, "bend_other_deg": bend1,
                "yaw_deg": _wrap_deg(_heading(nodes[n - 1, :2] - nodes[0, :2]))}
    if task == "franka_towel" and len(nodes) == 100:
        edge = nodes[9, :2] - nodes[0, :2]
        return {"side_m": float(np.linalg.norm(edge)), "yaw_deg": _wrap_deg(_heading(edge) - np.pi / 2),
                "height_m": float(np.ptp(nodes[:, 2]))}
    return {}


def first_subtask_costs(env, library: SourceLibrary, registrar: Registrar, cfg: GenerationConfig,
                        seed: int) -> tuple[list[float], dict[str, float]]:
    """Registration cost of every source episode's first segment (first arm) in the scene of ``seed`` right after
    the reset, and the scene's descriptors."""
    env.reset(seed, cfg.distribution)
    arm = env.arms[0]
    segments = library.candidates(arm, 0)
    spec = cfg.subtask(segments[0].spec)
    now = registrar.observe(env, spec, np.random.default_rng(0))
    costs = [float(registrar.register(seg, seg.start, now)[1]) for seg in segments]
    return costs, describe(cfg.task, env.object_nodes(spec.object_ref))


# --------------------------------------------------------------------------------------------------------------
# provenance of the measured code
# --------------------------------------------------------------------------------------------------------------
def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        return ""


def code_state() -> dict[str, Any]:
    """What code this process runs: HEAD, and every loaded repository module whose file differs from HEAD
    (others edit the shared checkout in parallel; modules are read once, at import, so call this right after the
    task is built)."""
    import hashlib

    root = Path(_git("rev-parse", "--show-toplevel") or ".").resolve()
    tree = _git("ls-tree", "-r", "HEAD", "--", "sim", "softmimicgen", "benchmarks").splitlines()
    head = dict(line.split("\t", 1)[::-1] for line in (ln.split(" ", 2)[2] for ln in tree))
    differ = []
    for module in list(sys.modules.values()):
        f = getattr(module, "__file__", None)
        if not f:
            continue
        path = Path(f).resolve()
        if root not in path.parents or ".venv" in path.parts or not path.is_file():
            continue  # (a module whose __file__ is relative and names no file, e.g. torch's "_ops.py")
        rel = path.relative_to(root).as_posix()
        data = path.read_bytes()
        blob = hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()
        if head.get(rel) != blob:
            differ.append(rel)
    return {"head": _git("rev-parse", "--short", "HEAD"), "loaded_files_differing_from_head": sorted(set(differ)),
            "time_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "load": os.getloadavg()[0]}


# --------------------------------------------------------------------------------------------------------------
# the benchmark
# --------------------------------------------------------------------------------------------------------------
def run_setting(env, library: SourceLibrary, cfg: GenerationConfig, attempts: int,
                first_costs: list[list[float]]) -> dict[str, Any]:
    """All attempts of one (sources, strategy) setting; per-attempt records and a summary."""
    registrar = Registrar(cfg)
    n = len(library.episodes)
    records = []
    t0 = time.perf_counter()
    for a in range(attempts):
        res = run_attempt(env, library, cfg, a, registrar, record=False)
        costs = first_costs[a][:n]
        chosen = [s.source_episode for s in res.subtasks]
        rank = int(np.argsort(np.argsort(costs, kind="stable"), kind="stable")[chosen[0]]) if chosen else None
        records.append({"attempt": a, "seed": res.seed, "success": res.success, "failure": res.failure_reason,
                        "failure_subtask": res.failure_subtask, "failure_detail": res.failure_detail,
                        "sources": chosen, "costs": [s.registration_cost for s in res.subtasks],
                        "first_cost_rank": rank,
                        "first_cost_excess": float(costs[chosen[0]] - min(costs)) if chosen else None,
                        "s": round(res.total_s, 2)})
    wall = time.perf_counter() - t0
    ok = sum(r["success"] for r in records)
    fails: dict[str, int] = {}
    for r in records:
        if not r["success"]:
            key = r["failure"] + (f" ({r['failure_detail']})" if r["failure_detail"] and
                                  r["failure"] == "task_failure" else "")
            fails[key] = fails.get(key, 0) + 1
    by_rank: dict[int, list[int]] = {}
    for r in records:
        if r["first_cost_rank"] is not None:
            by_rank.setdefault(r["first_cost_rank"], [0, 0])
            by_rank[r["first_cost_rank"]][0] += int(r["success"])
            by_rank[r["first_cost_rank"]][1] += 1
    lo, hi = wilson_interval(ok, attempts)
    same = [r["success"] for r in records if len(set(r["sources"])) == 1]
    mixed = [r["success"] for r in records if len(set(r["sources"])) > 1]
    return {"num_sources": n, "strategy": cfg.selection_strategy, "k": cfg.selection_k, "attempts": attempts,
            "successes": ok, "rate": ok / attempts, "wilson95": [lo, hi], "failures": fails,
            "success_by_first_cost_rank": {str(k): v for k, v in sorted(by_rank.items())},
            "corr_cost_excess_success": point_biserial(  # attempts whose first subtask got a source
                [r["first_cost_excess"] for r in records if r["first_cost_excess"] is not None],
                [r["success"] for r in records if r["first_cost_excess"] is not None]),
            "success_same_source": [sum(same), len(same)], "success_mixed_sources": [sum(mixed), len(mixed)],
            "wall_s": wall, "records": records}


def run_task(task: str, args: argparse.Namespace, out: Path, results: dict[str, Any]) -> None:
    from softmimicgen.sim.registry import make_task

    from softmimicgen.recording import camera_kwargs
    from softmimicgen.source import load_source

    sources = sorted(int(s) for s in args.sources.split(","))
    strategies = args.strategies.split(",")
    ks = [int(k) for k in str(args.k).split(",")]
    source_root = out / f"{task}_{args.source_distribution}_src{sources[-1]}_seed{args.source_seed}"
    r = results["tasks"].setdefault(task, {"settings": []})
    env = make_task(task, **camera_kwargs(False, 84))
    r["code"] = code_state()  # the task and generator modules are loaded now, once for the whole process
    task_spec = env.task_spec
    if not (source_root / "meta" / "info.json").exists():
        t0 = time.perf_counter()
        r["source_seeds"] = record_sources(task, source_root, sources[-1], args.source_seed, args.source_distribution)
        r["record_s"] = time.perf_counter() - t0
    full = load_source(source_root, task, env.task_spec)
    base = GenerationConfig(task=task, mode=args.mode, seed=args.seed, cameras=False)
    reg = Registrar(base)
    scans = [first_subtask_costs(env, full, reg, base, attempt_seed(args.seed, a)) for a in range(args.attempts)]
    first_costs = [c for c, _ in scans]
    arm = env.arms[0]
    r["source_descriptors"] = [describe(task, seg.start_nodes()) for seg in full.candidates(arm, 0)]
    r["scene_descriptors"] = [d for _, d in scans]
    r["first_costs"] = first_costs
    r["source_wrist_yaw_deg"] = {  # per subtask: the commanded wrist yaw at each source segment's start
        f"{a}/{i}": [_wrap_deg(_heading(seg.window(seg.start, seg.start + 1)[0][0][:2, 0]))
                     for seg in full.candidates(a, i)] for (a, i) in full.segments}
    for select_source in (args.select_source or task_spec.select_source).split(","):
        # this env instance only: the task's class-level spec is untouched
        env.task_spec = replace(task_spec, select_source=select_source)
        for n in sources:
            lib = sub_library(full, n)
            for strategy, k in [(st, None if st == "random" else k) for st in (strategies if n > 1 else strategies[:1])
                                for k in (ks if st != "random" and n > 1 else ks[:1])]:
                cfg = replace(base, selection_strategy=strategy, selection_k=k)
                s = run_setting(env, lib, cfg, args.attempts, first_costs)
                s["select_source"] = select_source
                s["time_utc"], s["load"] = time.strftime("%H:%M", time.gmtime()), os.getloadavg()[0]
                r["settings"].append(s)
                lo, hi = s["wilson95"]
                print(f"{task} {select_source} N={n} {strategy} k={k}: {s['successes']}/{s['attempts']} "
                      f"[{100 * lo:.0f}-{100 * hi:.0f}%] {s['failures']} same/mixed sources "
                      f"{s['success_same_source']}/{s['success_mixed_sources']} "
                      f"({s['wall_s']:.0f} s, load {s['load']:.1f})", flush=True)
                (out / "selection_bench.json").write_text(json.dumps(results, indent=1, default=str))
    env.close()


def format_tables(results: dict[str, Any]) -> str:
    """Markdown: success per setting with Wilson 95% intervals and failures; success by cost rank of the choice."""
    dist = results["settings"]["source_distribution"]
    lines = [f"| task | select_source | sources ({dist}) | strategy (k) | success | 95% Wilson | failures | "
             "choice = cost argmin | success: one source / mixed |", "|---|---|---:|---|---|---|---|---:|---|"]
    for task, r in results["tasks"].items():
        for s in r["settings"]:
            lo, hi = s["wilson95"]
            fails = ", ".join(f"{k} {v}" for k, v in sorted(s["failures"].items(), key=lambda kv: -kv[1])) or "-"
            best = s["success_by_first_cost_rank"].get("0", [0, 0])[1]
            k = "" if s["strategy"] == "random" else f" (k={s['k']})"
            one = [x["success"] for x in s["records"] if len(set(x["sources"])) == 1]
            mixed = [x["success"] for x in s["records"] if len(set(x["sources"])) > 1]
            split = f"{sum(one)}/{len(one)} / {sum(mixed)}/{len(mixed)}"
            lines.append(f"| {task} | {s.get('select_source', 'per_arm')} | {s['num_sources']} | {s['strategy']}{k} | "
                         f"{s['successes']}/{s['attempts']} ({100 * s['rate']:.0f}%) | "
                         f"{100 * lo:.0f}-{100 * hi:.0f}% | {fails} | {best}/{s['attempts']} | {split} |")
    lines += ["", "| task | sources | strategy | success by cost rank of the first choice (0 = lowest cost) | "
              "corr(cost excess, success) |", "|---|---:|---|---|---:|"]
    for task, r in results["tasks"].items():
        for s in r["settings"]:
            if s["num_sources"] < 2:
                continue
            ranks = ", ".join(f"{k}: {v[0]}/{v[1]}" for k, v in s["success_by_first_cost_rank"].items())
            c = s["corr_cost_excess_success"]
            lines.append(f"| {task} | {s['num_sources']} | {s['strategy']} | {ranks} | "
                         f"{'-' if c is None else f'{c:+.2f}'} |")
    lines += ["", "| task | sources | strategy | relative cost spread of the sources (median, max) | "
              "mean abs(chosen source - scene) per descriptor |", "|---|---:|---|---|---|"]
    for task, r in results["tasks"].items():
        for s in r["settings"]:
            if s["num_sources"] < 2:
                continue
            lines.append(f"| {task} | {s['num_sources']} | {s['strategy']} | {cost_spread(r, s['num_sources'])} | "
                         f"{choice_match(r, s)} |")
    return "\n".join(lines)


def cost_spread(task_result: dict[str, Any], num: int) -> str:
    """How different the first-subtask costs of the first ``num`` sources are per scene: (max - min) / min."""
    spread = [(max(c[:num]) - min(c[:num])) / max(min(c[:num]), 1e-300) for c in task_result["first_costs"]]
    return f"{np.median(spread):.2g}, {np.max(spread):.2g}"


def choice_match(task_result: dict[str, Any], setting: dict[str, Any]) -> str:
    """Mean absolute difference between the scene's descriptors and those of the source chosen first."""
    src, scenes = task_result["source_descriptors"], task_result["scene_descriptors"]
    diffs: dict[str, list[float]] = {}
    for rec in setting["records"]:
        if not rec["sources"]:
            continue
        for key, value in scenes[rec["attempt"]].items():
            diffs.setdefault(key, []).append(abs(src[rec["sources"][0]][key] - value))
    return ", ".join(f"{k} {np.mean(v):.3g}" for k, v in diffs.items()) or "-"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="franka_rope,franka_towel")
    p.add_argument("--sources", default="1,3,10", help="numbers of source demos, comma-separated")
    p.add_argument("--strategies", default=",".join(STRATEGIES))
    p.add_argument("--k", default="1", help="top-k for registration_cost / nearest_object, comma-separated for "
                   "several settings on the same attempts (1 = argmin, the default rule; 3 = MimicGen's top-k)")
    p.add_argument("--attempts", type=int, default=50)
    p.add_argument("--mode", default="soft")
    p.add_argument("--seed", type=int, default=0, help="generation seed (the attempts' D' scenes)")
    p.add_argument("--source_seed", type=int, default=0, help="scene seed of the first source demo")
    p.add_argument("--source_distribution", default="source", choices=("source", "target", "mixed"))
    p.add_argument("--select_source", default=None,
                   help="per_arm and/or shared, comma-separated: override the task spec's select_source (shared: "
                        "the first choice fixes the source episode "
                        "for every later subtask, MimicGen's default); default: the task's own")
    p.add_argument("--output", default="outputs/bench_selection")
    p.add_argument("--tables", default=None, help="only print the tables of an existing selection_bench.json")
    args = p.parse_args(argv)
    if args.tables:
        print(format_tables(json.loads(Path(args.tables).read_text())))
        return 0
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"settings": vars(args), "tasks": {}}
    for task in args.tasks.split(","):
        run_task(task, args, out, results)
    (out / "selection_bench.json").write_text(json.dumps(results, indent=1, default=str))
    print(format_tables(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
