"""``yam_bag`` benchmark: scripted demo success, physics + control speed (and what the bag costs), generation in
``soft`` and ``mimicgen`` mode with failures split into bag-opening and placing failures, and the Sequential check
on every generated episode.

    python benchmarks/yam_bag.py --attempts=100 --sources=3 --modes=soft,mimicgen --demo_seeds=20

Speed: control steps of the scripted demo (20 Hz) per wall second and per CPU second of ``env.step`` (x real time),
for ``yam_bag``, for ``yam_towel`` (the baseline, measured in the same run) and for a twin of the ``yam_bag`` scene
without the bag (the same two YAMs and banana, replaying the same actions): the difference is the bag's cost.

Generation: ``softmimicgen.run.generate`` with one worker, cameras off, on D'. The shard records (kept) give each
subtask's start and end step: every attempt must start ``left/place_banana`` only after ``right/open_bag`` ended and
``right/release_rim`` only after ``left/place_banana`` ended; from the written dataset (signals and target poses)
every episode must show ``bag_open`` before the left target first comes over the bag's floor.
Writes ``<output>/yam_bag_bench.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
from softmimicgen.sim.objects.banana import Banana  # noqa: E402
from softmimicgen.sim.registry import make_task  # noqa: E402
from softmimicgen.sim.task import ComposedTaskEnv  # noqa: E402
from softmimicgen.sim.tasks.yam_bag import YamBagTask  # noqa: E402

from softmimicgen.generator import GenerationConfig  # noqa: E402
from softmimicgen.recording import record_source  # noqa: E402
from softmimicgen.run import GenerationError, RunConfig, generate, work_dir  # noqa: E402
from softmimicgen.source import load_episodes  # noqa: E402

TASK = "yam_bag"
OPENING_DETAILS = {"bag_not_opened", "bag_tipped"}
PLACING_DETAILS = {"banana_not_in_bag", "banana_moving", "left_touches_banana"}


class _NoBagTwin(ComposedTaskEnv):
    """The ``yam_bag`` scene without the bag (two YAMs, banana), for the bag's cost."""

    name = "yam_bag_nobag"
    integrator = YamBagTask.integrator
    timestep = YamBagTask.timestep
    settle_steps = 20
    max_episode_steps = YamBagTask.max_episode_steps
    build_robots = YamBagTask.build_robots
    customize_spec = YamBagTask.customize_spec

    def build_objects(self):
        return [Banana("banana")]

    def reset_objects(self, rng, distribution):
        self._objects["banana"].set_pose(self.data, np.array([0.2, 0.15]), 0.0)

    def subtask_signals(self):
        return {}

    def is_success(self):
        return False

    def make_demonstrator(self, seed=0):
        raise NotImplementedError("replays yam_bag's actions")


def _load() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"


def run_demo(env, seed: int, distribution: str) -> dict:
    """One scripted episode: success, reason, control steps, wall and CPU seconds in ``env.step``, the actions."""
    env.reset(seed, distribution)
    demo = env.make_demonstrator(seed)
    wall = cpu = 0.0
    actions = []
    while (a := demo(env)) is not None:
        actions.append(a)
        w, c = time.perf_counter(), time.process_time()
        env.step(a)
        wall += time.perf_counter() - w
        cpu += time.process_time() - c
    return {"success": env.is_success(), "reason": env.failure_reason(), "steps": len(actions), "wall_s": wall,
            "cpu_s": cpu, "actions": actions}


def replay_speed(env, actions: list[np.ndarray]) -> dict:
    env.reset(0, "source")
    w, c = time.perf_counter(), time.process_time()
    for a in actions:
        env.step(a)
    return {"steps": len(actions), "wall_s": time.perf_counter() - w, "cpu_s": time.process_time() - c}


def _rt(steps: int, seconds: float, fps: int = 20) -> float:
    return steps / fps / seconds if seconds > 0 else float("nan")


def demo_section(n: int, dists: tuple[str, ...] = ("source", "target")) -> dict:
    env = make_task(TASK, cameras=())
    out: dict = {"load_before": _load()}
    for dist in dists if n > 0 else ():
        runs = [run_demo(env, s, dist) for s in range(n)]
        steps, wall, cpu = (sum(r[k] for r in runs) for k in ("steps", "wall_s", "cpu_s"))
        out[dist] = {"success": sum(r["success"] for r in runs), "seeds": n,
                     "reasons": dict(Counter(r["reason"] for r in runs if not r["success"])),
                     "x_real_time_wall": _rt(steps, wall), "x_real_time_cpu": _rt(steps, cpu)}
        print(f"demo {dist}: {out[dist]['success']}/{n}, x real time {out[dist]['x_real_time_wall']:.2f} wall / "
              f"{out[dist]['x_real_time_cpu']:.2f} per CPU s, reasons {out[dist]['reasons']}", flush=True)
    # the bag's cost: the same actions with and without the bag, and yam_towel's demo as the baseline
    bag_run = run_demo(env, 0, "source")
    twin = _NoBagTwin(cameras=())
    nobag = replay_speed(twin, bag_run["actions"])
    towel = make_task("yam_towel", cameras=())
    towel_run = run_demo(towel, 0, "source")
    cams = make_task(TASK, cameras=("scene", "right_wrist"))
    cam_run = run_demo(cams, 0, "source")
    speed = {
        "yam_bag": {"wall": _rt(bag_run["steps"], bag_run["wall_s"]), "cpu": _rt(bag_run["steps"], bag_run["cpu_s"])},
        "yam_bag_without_bag": {"wall": _rt(nobag["steps"], nobag["wall_s"]),
                                "cpu": _rt(nobag["steps"], nobag["cpu_s"])},
        "yam_towel": {"wall": _rt(towel_run["steps"], towel_run["wall_s"]),
                      "cpu": _rt(towel_run["steps"], towel_run["cpu_s"])},
        "yam_bag_scene_right_wrist_84": {"wall": _rt(cam_run["steps"], cam_run["wall_s"]),
                                         "cpu": _rt(cam_run["steps"], cam_run["cpu_s"])},
        "bag_ms_per_control_step_cpu": 1000 * (bag_run["cpu_s"] / bag_run["steps"] - nobag["cpu_s"] / nobag["steps"]),
        "model": {"nv": int(env.model.nv), "bag_vertices": env.bag.num_vertices, "bag_free_vertices": len(env.bag.free),
                  "nv_without_bag": int(twin.model.nv)},
    }
    out["speed"] = speed
    out["load_after"] = _load()
    for k, v in speed.items():
        print(f"speed {k}: {v}", flush=True)
    for e in (env, twin, towel, cams):
        e.close()
    return out


def classify(record: dict) -> str:
    """``"opening"``, ``"placing"`` or ``"other"`` for a failed attempt record."""
    detail = record.get("failure_detail") or ""
    where = record.get("failure_subtask") or ""
    if detail in OPENING_DETAILS:
        return "opening"
    if detail in PLACING_DETAILS:
        return "placing"
    if "right/grasp_rim" in where or "right/open_bag" in where or "right/hold_open" in where:
        return "opening"
    if "left/grasp_banana" in where or "left/place_banana" in where:
        return "placing"
    return "other"


def sequential_violations(record: dict) -> list[str]:
    """Constraint violations in one attempt record's subtask schedule (empty when both Sequentials hold)."""
    subs = {(s["arm"], s["name"]): s for s in record["subtasks"]}
    bad = []
    for first, then in ((("right", "open_bag"), ("left", "place_banana")),
                        (("left", "place_banana"), ("right", "release_rim"))):
        if then in subs:
            end = subs[first]["end_step"] if first in subs else -1
            if end < 0 or subs[then]["start_step"] < end:
                bad.append(f"{then} started at {subs[then]['start_step']} before {first} ended ({end})")
    return bad


def dataset_check(root: Path, env) -> dict:
    """From the written dataset: in every episode ``bag_open`` is true at a frame before the left target first comes
    over the bag floor (the placing cannot have started on a closed bag)."""
    _, episodes = load_episodes(root, TASK)
    c = env.bag.config
    ok, gaps = 0, []
    for ep in episodes:
        opened = np.flatnonzero(ep.signals["bag_open"])
        target = ep.target_poses["left"][:, :3, 3]
        bag = ep.object_poses["bag"]
        local = np.einsum("tji,tj->ti", bag[:, :3, :3], target - bag[:, :3, 3])
        over = np.flatnonzero((np.abs(local[:, 0]) <= c.length / 2) & (np.abs(local[:, 1]) <= c.width / 2))
        if len(opened) and len(over) and opened[0] <= over[0]:
            ok += 1
            gaps.append(int(over[0] - opened[0]))
    return {"episodes": len(episodes), "open_before_over": ok,
            "frames_from_open_to_over_min": min(gaps) if gaps else None}


def generation_section(args, source: Path) -> dict:
    out: dict = {}
    env = make_task(TASK, cameras=())
    modes = args.modes.split(",")
    limits = dict(zip(modes, (float(v) for v in args.time_limit_min.split(",")), strict=False)) \
        if args.time_limit_min else {}
    for mode in modes:
        dest = Path(args.output) / f"gen_{mode}"
        shutil.rmtree(dest, ignore_errors=True)
        shutil.rmtree(work_dir(dest), ignore_errors=True)
        cfg = GenerationConfig(task=TASK, mode=mode, seed=args.seed, cameras=False)
        run = RunConfig(str(source), str(dest), cfg, num_demos=args.attempts, max_attempts=args.attempts,
                        workers=1, overwrite=True, show_progress=False, keep_work=True,
                        time_limit_s=limits[mode] * 60 if mode in limits else None)
        load = _load()
        t0 = time.perf_counter()
        try:
            stats = generate(run)
        except GenerationError:
            stats = json.loads((work_dir(dest) / "stats.json").read_text())
        wall = time.perf_counter() - t0
        records = []
        for shard in sorted((work_dir(dest) / "shards").glob("*.json")):
            records += json.loads(shard.read_text())["attempts"]
        failed = [r for r in records if not r["success"]]
        split = Counter(classify(r) for r in failed)
        reasons = Counter(f"{r['failure_subtask'] or '-'}: {r.get('failure_detail') or r['failure_reason']}"
                          for r in failed)
        violations = [v for r in records for v in sequential_violations(r)]
        check = dataset_check(dest, env) if dest.exists() else {"episodes": 0}
        out[mode] = {"attempts": len(records), "success": sum(r["success"] for r in records),
                     "failures": dict(split), "reasons": dict(reasons), "sequential_violations": violations,
                     "dataset_check": check, "wall_s": wall, "load": load,
                     "successes_per_core_hour": stats.get("successes_per_core_hour"),
                     "registration_fraction": stats.get("registration_fraction")}
        (Path(args.output) / f"partial_{mode}.json").write_text(json.dumps(out[mode], indent=1, default=str))
        print(f"generation {mode}: {out[mode]['success']}/{len(records)}, failures {dict(split)}, "
              f"violations {len(violations)}, dataset {check}, wall {wall:.0f} s, load {load}", flush=True)
        print(f"  reasons: {dict(reasons)}", flush=True)
        if not args.keep:
            shutil.rmtree(dest, ignore_errors=True)
            shutil.rmtree(work_dir(dest), ignore_errors=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--attempts", type=int, default=100)
    p.add_argument("--sources", type=int, default=3)
    p.add_argument("--modes", default="soft,mimicgen")
    p.add_argument("--demo_seeds", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--skip_demo", action="store_true")
    p.add_argument("--demo_dists", default="source,target", help="distributions of the scripted-demo check")
    p.add_argument("--time_limit_min", default=None,
                   help="wall-clock limit per generation mode, minutes, comma-separated in --modes order")
    p.add_argument("--keep", action="store_true", help="keep the generated datasets")
    p.add_argument("--output", default="outputs/bench_yam_bag")
    args = p.parse_args(argv)
    Path(args.output).mkdir(parents=True, exist_ok=True)
    result: dict = {"args": vars(args)}
    if not args.skip_demo:
        result["demo"] = demo_section(args.demo_seeds, tuple(args.demo_dists.split(",")))
    if args.attempts > 0:
        source = Path(args.output) / "source"
        rec = record_source(TASK, source, num_demos=args.sources, seed=args.seed, cameras=False, overwrite=True,
                            show_progress=False)
        result["sources"] = {"num_demos": rec.num_demos, "seeds": rec.seeds, "failed_seeds": rec.failed_seeds}
        result["generation"] = generation_section(args, source)
    (Path(args.output) / "yam_bag_bench.json").write_text(json.dumps(result, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
