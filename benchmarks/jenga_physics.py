"""franka_jenga: scripted demo success, generation success and cost per attempt, per grasp mode and physics setting.

    python benchmarks/jenga_physics.py [--grasp_modes=pinch,attach] [--modes=soft] [--attempts=60] \
        [--demo_seeds=20] [--physics=fast,reference] [--settle=still]

For each grasp mode: the scripted demonstrator on seeds ``0..demo_seeds-1`` in D (success, CPU seconds per demo);
one source demo (D, seed 0, recorded with the first ``--physics`` setting) and, for each physics setting
(:data:`softmimicgen.sim.tasks.franka_jenga.PHYSICS`: ``fast`` = 5 ms step / 10 substeps, ``reference`` = the
settings before the speed work, 2 ms / 25 substeps) and generation mode, ``--attempts`` generation attempts on D'
(``run_attempt``, cameras off, nothing written): success, failure reasons, CPU seconds per attempt and successful
demos per CPU core-hour (attempt CPU time only: no start-up, dataset writing or merge). Settings alternate attempt by
attempt, so load changes hit them alike. ``--settle`` picks the demonstrator's settle before the sweep (``still``:
the default; ``creep``: see :class:`~softmimicgen.sim.tasks.franka_jenga.FrankaJengaTask`) for the scripted demos and
the source demo. Prints Markdown tables; ``--output`` gets a JSON copy.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from softmimicgen.sim.registry import make_task  # noqa: E402

from softmimicgen.generator import GenerationConfig, Registrar, run_attempt  # noqa: E402
from softmimicgen.recording import record_source  # noqa: E402
from softmimicgen.source import load_source  # noqa: E402

TASK = "franka_jenga"


def scripted(grasp_mode: str, seeds: int, settle: str = "still") -> dict:
    """Scripted demonstrator in D on seeds 0..seeds-1."""
    env = make_task(TASK, cameras=(), grasp_mode=grasp_mode, settle=settle)
    ok, fails, cpu = 0, Counter(), 0.0
    for seed in range(seeds):
        t0 = time.process_time()
        env.reset(seed, "source")
        demo = env.make_demonstrator(seed)
        while (action := demo(env)) is not None:
            env.step(action)
        cpu += time.process_time() - t0
        ok += env.is_success()
        if not env.is_success():
            fails[env.failure_reason()] += 1
    env.close()
    return {"success": ok, "seeds": seeds, "failures": dict(fails), "cpu_s_per_demo": cpu / max(seeds, 1)}


def generation(grasp_mode: str, modes: list[str], physics: list[str], attempts: int, workdir: Path,
               settle: str = "still") -> dict:
    """Attempts on D' per (generation mode, physics), interleaved attempt by attempt."""
    source = workdir / f"source_{grasp_mode}"
    record_source(TASK, source, num_demos=1, seed=0, cameras=False, show_progress=False, grasp_mode=grasp_mode,
                  task_kwargs={"settle": settle} if settle != "still" else None)
    runs = {}
    for mode in modes:
        for ph in physics:
            cfg = GenerationConfig(task=TASK, mode=mode, cameras=False, grasp_mode=grasp_mode,
                                   task_kwargs={"physics": ph})
            env = make_task(TASK, cameras=(), **cfg.env_kwargs())
            runs[(mode, ph)] = {"cfg": cfg, "env": env, "lib": load_source(source, TASK, env.task_spec),
                                "registrar": Registrar(cfg), "ok": 0, "fails": Counter(), "cpu": 0.0, "steps": 0}
    for attempt in range(attempts):
        for r in runs.values():
            t0 = time.process_time()
            res = run_attempt(r["env"], r["lib"], r["cfg"], attempt, r["registrar"], record=False)
            r["cpu"] += time.process_time() - t0
            r["ok"] += res.success
            r["steps"] += res.num_steps
            if not res.success:
                r["fails"][res.failure_detail or res.failure_reason] += 1
    out = {}
    for (mode, ph), r in runs.items():
        r["env"].close()
        out[f"{mode}/{ph}"] = {"mode": mode, "physics": ph, "success": r["ok"], "attempts": attempts,
                               "failures": dict(r["fails"]), "cpu_s_per_attempt": r["cpu"] / attempts,
                               "steps_per_attempt": r["steps"] / attempts,
                               "demos_per_core_hour": r["ok"] / (r["cpu"] / 3600.0) if r["cpu"] else 0.0}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grasp_modes", default="pinch,attach")
    p.add_argument("--modes", default="soft")
    p.add_argument("--physics", default="fast,reference")
    p.add_argument("--attempts", type=int, default=60)
    p.add_argument("--demo_seeds", type=int, default=20)
    p.add_argument("--settle", choices=["still", "creep"], default="still",
                   help="the scripted demonstrator's settle before the sweep (scripted demos and the source demo)")
    p.add_argument("--output", default="")
    args = p.parse_args(argv)
    results: dict = {"settings": vars(args), "uptime_start": os.getloadavg(), "grasp_modes": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for gm in args.grasp_modes.split(","):
            r = results["grasp_modes"][gm] = {}
            if args.demo_seeds:
                r["scripted"] = scripted(gm, args.demo_seeds, args.settle)
                s = r["scripted"]
                print(f"{gm} scripted (D): {s['success']}/{s['seeds']} {s['failures']} "
                      f"{s['cpu_s_per_demo']:.2f} CPU s/demo", flush=True)
            if args.attempts:
                r["generation"] = generation(gm, args.modes.split(","), args.physics.split(","), args.attempts,
                                             Path(tmp), args.settle)
                for key, g in r["generation"].items():
                    print(f"{gm} {key}: {g['success']}/{g['attempts']} {g['failures']} "
                          f"{g['cpu_s_per_attempt']:.2f} CPU s/attempt", flush=True)
        shutil.rmtree(tmp, ignore_errors=True)
    results["uptime_end"] = os.getloadavg()
    print(f"\nload average at start {results['uptime_start']}, at end {results['uptime_end']}\n")
    print("| grasp | mode | physics | success (D') | failures | CPU s/attempt | steps/attempt | demos/core-h |")
    print("|---|---|---|---|---|---|---|---|")
    for gm, r in results["grasp_modes"].items():
        for g in r.get("generation", {}).values():
            fails = ", ".join(f"{k} {v}" for k, v in sorted(g["failures"].items(), key=lambda kv: -kv[1])) or "-"
            print(f"| {gm} | {g['mode']} | {g['physics']} | {g['success']}/{g['attempts']} "
                  f"({100 * g['success'] / g['attempts']:.0f}%) | {fails} | {g['cpu_s_per_attempt']:.2f} | "
                  f"{g['steps_per_attempt']:.0f} | {g['demos_per_core_hour']:.0f} |")
    if args.output:
        Path(args.output).write_text(json.dumps(results, indent=2, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
