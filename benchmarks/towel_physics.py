"""``franka_towel`` physics benchmarks: pinch contact quality, self-collision modes, and the cost of an attempt.

    python benchmarks/towel_physics.py contact [--seeds=0,1,2] [--distribution=source]
    python benchmarks/towel_physics.py selfcollide [--modes=none,narrow,bvh,sap,auto] [--seeds=0,1]
    python benchmarks/towel_physics.py profile [--seeds=0,1] [--variants='{"before": {...}, "after": {}}']
    python benchmarks/towel_physics.py demos --grasp_mode=pinch --seeds=0,...,19 [--variants=...]
    python benchmarks/towel_physics.py generate --grasp_mode=pinch [--attempts=60] [--sources=1] \\
        [--variants='{"before": {"physics": "legacy"}, "after": {}}']

``contact``: the scripted demo in pinch mode; per step of the grasp (both pads on the cloth) the number of pad-cloth
contacts (total and per finger), the deepest pad-cloth penetration (MuJoCo contact distance, metres; the cloth is a
slab of half-thickness ``radius``, so a penetration of ``radius`` puts the cloth mid-surface on the pad face) and
tunnelling: vertices whose centre is inside a pad box, or that cross from between the pads to behind one of them.

``selfcollide``: the scripted fold (physics + IK + control, no cameras) per ``selfcollide`` mode: simulated seconds per
CPU second (one core) and per wall second, and layer interpenetration after the fold: for every top-layer vertex
(``iy > ix``) the signed height above the bottom-layer triangle under it (negative = passed through; with
self-collision the layers should stay about ``2 * radius`` apart).

``profile``: CPU seconds per scripted attempt split into physics (``env.step`` less the IK), IK and the demonstrator
(no cameras: rendering, registration and writing are not part of a scripted attempt; ``generate`` covers
registration, and ``benchmarks/generation.py`` the whole run).

``demos``: scripted demos per variant (success, failure reasons, CPU seconds per demo).

``generate``: records ``--sources`` scripted demos in D and runs ``--attempts`` generation attempts on D' (``soft``
mode, cameras off) for each variant of task keyword arguments, interleaved attempt by attempt so every variant sees
the same machine load; prints success, failure reasons, CPU seconds per attempt and successful demos per core-hour
(CPU time of the attempts only: no dataset writing, no worker start-up).

Prints Markdown tables. Numbers are deterministic except the timings (state the machine load with them).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from softmimicgen.sim.tasks.franka_towel import FrankaTowelTask  # noqa: E402

FINGERS = ("panda/left_finger", "panda/right_finger")


def make_env(variant: dict, **kwargs) -> FrankaTowelTask:
    """The task with ``variant`` applied: keys naming class attributes of :class:`FrankaTowelTask` (demonstrator
    and pinch-contact settings) go into a subclass, the others are constructor arguments."""
    attrs = {k: v for k, v in variant.items()
             if hasattr(FrankaTowelTask, k) and not callable(getattr(FrankaTowelTask, k))}
    args = {k: v for k, v in variant.items() if k not in attrs}
    cls = type("FrankaTowelVariant", (FrankaTowelTask,), attrs) if attrs else FrankaTowelTask
    return cls(cameras=(), **args, **kwargs)


# --------------------------------------------------------------------------------------------------------------
# contact quality
# --------------------------------------------------------------------------------------------------------------
def pad_geoms(env: FrankaTowelTask) -> dict[int, list[int]]:
    """Finger index -> ids of the finger geoms that collide with the towel."""
    m = env.model
    out: dict[int, list[int]] = {0: [], 1: []}
    for g in range(m.ngeom):
        name = m.body(m.geom_bodyid[g]).name
        if name in FINGERS and m.geom_conaffinity[g] & 2:
            out[FINGERS.index(name)].append(g)
    return out


def contact_step_stats(env: FrankaTowelTask, pads: dict[int, list[int]]) -> dict[str, float]:
    """Pad-cloth contacts this step: count per finger and the deepest penetration (m, >= 0)."""
    m, d = env.model, env.data
    f = env.towel.flex_id
    owner = {g: k for k, gs in pads.items() for g in gs}
    count = [0, 0]
    depth = 0.0
    for i in range(d.ncon):
        c = d.contact[i]
        for k in (0, 1):
            g = c.geom[1 - k]
            if c.flex[k] == f and g in owner:
                count[owner[g]] += 1
                depth = max(depth, -float(c.dist))
    del m
    return {"left": count[0], "right": count[1], "depth": depth}


def vertices_in_pads(env: FrankaTowelTask, pads: dict[int, list[int]]) -> int:
    """Number of towel vertices whose centre lies inside a pad box (a vertex tunnelling into a pad)."""
    d = env.data
    nodes = env.towel.nodes(d)
    inside = np.zeros(len(nodes), bool)
    for gs in pads.values():
        for g in gs:
            if env.model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
                continue
            local = (nodes - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)
            inside |= np.all(np.abs(local) < env.model.geom_size[g], axis=1)
    return int(inside.sum())


def side_of_pads(env: FrankaTowelTask, pads: dict[int, list[int]]) -> np.ndarray:
    """Per vertex, its coordinate along the finger travel axis (tool y, m) relative to the two main pads' inner
    faces: < 0 between the pads, > 0 behind one of them; ``-inf`` for vertices outside the pads' footprint (further
    than the towel radius from the large pad boxes along tool x or z)."""
    d, m = env.data, env.model
    tool = env.eef_pose()
    rot, origin = tool[:3, :3], tool[:3, 3]
    local = (env.towel.nodes(d) - origin) @ rot
    r = env.towel.config.radius
    faces, inside = [], np.ones(len(local), bool)
    for k in (0, 1):
        g = max(pads[k], key=lambda g: float(np.prod(m.geom_size[g])))  # the large pad box
        c = (d.geom_xpos[g] - origin) @ rot
        half = np.abs(rot.T @ d.geom_xmat[g].reshape(3, 3)) @ m.geom_size[g]
        faces.append(c[1] - np.sign(c[1]) * half[1])
        inside &= (np.abs(local[:, 0] - c[0]) < half[0] + r) & (np.abs(local[:, 2] - c[2]) < half[2] + r)
    lo, hi = min(faces), max(faces)
    side = np.maximum(lo - local[:, 1], local[:, 1] - hi)
    return np.where(inside, side, -np.inf)


def run_contact(seeds: list[int], distribution: str, variant: dict) -> dict:
    """Contact statistics of the pinch demo per seed (see the module doc)."""
    env = make_env(variant, grasp_mode="pinch")
    pads = pad_geoms(env)
    rows = []
    for seed in seeds:
        env.reset(seed, distribution)
        demo = env.make_demonstrator(seed)
        counts, depths, inside, crossed = [], [], 0, 0
        between = None
        while (action := demo(env)) is not None:
            env.step(action)
            s = contact_step_stats(env, pads)
            grasped = env.subtask_signals()["grasped"]
            if grasped:
                counts.append((s["left"], s["right"]))
                depths.append(s["depth"])
                side = side_of_pads(env, pads)
                if between is None:
                    between = np.isfinite(side) & (side < 0)
                crossed = max(crossed, int(np.sum(between & (side > env.towel.config.radius))))
            inside = max(inside, vertices_in_pads(env, pads))
        c = np.array(counts) if counts else np.zeros((1, 2))
        rows.append({"seed": seed, "success": env.is_success(), "reason": env.failure_reason(),
                     "grasp_steps": len(counts), "contacts_mean": float(c.sum(axis=1).mean()),
                     "contacts_min_per_finger": int(c.min()) if counts else 0,
                     "depth_max_m": float(max(depths, default=0.0)), "depth_mean_m": float(np.mean(depths or [0])),
                     "vertices_inside_pads_max": inside, "vertices_crossed": crossed})
    return {"variant": variant, "rows": rows}


# --------------------------------------------------------------------------------------------------------------
# self-collision
# --------------------------------------------------------------------------------------------------------------
def run_selfcollide(modes: list[str], seeds: list[int], grasp_mode: str, variant: dict) -> list[dict]:
    rows = []
    for mode in modes:
        env = make_env(variant, grasp_mode=grasp_mode, selfcollide=mode)
        cpu = wall = sim = 0.0
        results = []
        for seed in seeds:
            env.reset(seed, "source")
            demo = env.make_demonstrator(seed)
            c0, w0 = time.process_time(), time.perf_counter()
            steps = 0
            while (action := demo(env)) is not None:
                env.step(action)
                steps += 1
            cpu += time.process_time() - c0
            wall += time.perf_counter() - w0
            sim += steps / env.fps
            results.append((env.failure_reason(), env.mirror_distance(), *env.layer_gap()))
        rows.append({"selfcollide": mode, "x_real_cpu": sim / cpu, "x_real_wall": sim / wall,
                     "success": sum(r[0] is None for r in results), "seeds": len(seeds),
                     "reasons": [r[0] for r in results], "mirror_m": [r[1] for r in results],
                     "gap_min_m": min(r[2] for r in results),
                     "gap_median_m": float(np.median([r[3] for r in results]))})
        print(json.dumps(rows[-1]), flush=True)
        env.close()
    return rows


# --------------------------------------------------------------------------------------------------------------
# profile
# --------------------------------------------------------------------------------------------------------------
def run_profile(seeds: list[int], grasp_mode: str, variant: dict) -> dict:
    """CPU seconds per scripted attempt on D': ``env.step`` less the IK (physics: ``mj_step`` x substeps +
    ``mj_forward``, actuator and attach updates), the IK solve (wrapped and timed), and the demonstrator (planning
    and building actions)."""
    env = make_env(variant, grasp_mode=grasp_mode)
    ik_time = [0.0]
    solve = env.ik.solve

    def timed_solve(*args, **kwargs):
        t0 = time.process_time()
        out = solve(*args, **kwargs)
        ik_time[0] += time.process_time() - t0
        return out

    env.ik.solve = timed_solve  # type: ignore[method-assign]
    total = physics = 0.0
    steps = 0
    for seed in seeds:
        env.reset(seed, "target")
        demo = env.make_demonstrator(seed)
        t0 = time.process_time()
        while (action := demo(env)) is not None:
            p0 = time.process_time()
            env.step(action)
            physics += time.process_time() - p0
            steps += 1
        total += time.process_time() - t0
    n = len(seeds)
    step_other = physics - ik_time[0]
    return {"variant": variant, "cpu_s_per_attempt": total / n, "physics_s_per_attempt": step_other / n,
            "ik_s_per_attempt": ik_time[0] / n, "demonstrator_s_per_attempt": (total - physics) / n,
            "steps_per_attempt": steps / n}


# --------------------------------------------------------------------------------------------------------------
# generation
# --------------------------------------------------------------------------------------------------------------
def run_generate(variants: dict[str, dict], grasp_mode: str, attempts: int, sources: int, seed: int,
                 mode: str) -> dict[str, dict]:
    """Generation attempts per variant, interleaved (see the module doc)."""
    from softmimicgen.sim.registry import register_task

    from softmimicgen.generator import GenerationConfig, Registrar, run_attempt
    from softmimicgen.recording import record_source
    from softmimicgen.source import load_source

    envs, libs, registrars, stats = {}, {}, {}, {}
    tmp = Path(tempfile.mkdtemp(prefix="towel_bench_"))
    cfg = GenerationConfig(task="franka_towel", mode=mode, seed=seed, cameras=False)
    for name, kwargs in variants.items():
        task_name = f"franka_towel_bench_{name}"
        full = {"grasp_mode": grasp_mode, **kwargs}
        register_task(task_name)(lambda full=full, **kw: make_env(full, **{k: v for k, v in kw.items()
                                                                         if k != "cameras"}))
        record_source(task_name, tmp / name, num_demos=sources, seed=seed, cameras=False, show_progress=False)
        envs[name] = make_env(full)
        libs[name] = load_source(tmp / name, "franka_towel", envs[name].task_spec)
        registrars[name] = Registrar(cfg)
        stats[name] = {"success": 0, "attempts": 0, "cpu_s": 0.0, "reasons": Counter(), "scales_failed": []}
    for attempt in range(attempts):
        for name, env in envs.items():
            t0 = time.process_time()
            result = run_attempt(env, libs[name], cfg, attempt, registrars[name], record=False)
            s = stats[name]
            s["cpu_s"] += time.process_time() - t0
            s["attempts"] += 1
            s["success"] += int(result.success)
            if not result.success:
                s["reasons"][result.failure_detail or result.failure_reason] += 1
                s["scales_failed"].append(round(env.towel.scale, 3))
        if (attempt + 1) % 10 == 0:
            print(f"attempt {attempt + 1}: " + ", ".join(f"{n} {s['success']}/{s['attempts']} {s['cpu_s']:.0f} cpu-s"
                                                        for n, s in stats.items()), flush=True)
    for s in stats.values():
        s["cpu_s_per_attempt"] = s["cpu_s"] / max(s["attempts"], 1)
        s["demos_per_core_hour"] = 3600.0 * s["success"] / max(s["cpu_s"], 1e-9)
        s["reasons"] = dict(s["reasons"])
    return stats


def run_demos(variants: dict[str, dict], grasp_mode: str, seeds: list[int], distribution: str) -> dict[str, dict]:
    """Scripted demos per variant: success, failure reasons, CPU seconds per demo."""
    out = {}
    for name, kwargs in variants.items():
        env = make_env(kwargs, grasp_mode=grasp_mode)
        ok, reasons, cpu = 0, Counter(), 0.0
        for seed in seeds:
            env.reset(seed, distribution)
            demo = env.make_demonstrator(seed)
            t0 = time.process_time()
            while (action := demo(env)) is not None:
                env.step(action)
            cpu += time.process_time() - t0
            reason = env.failure_reason()
            ok += reason is None
            if reason is not None:
                reasons[reason] += 1
        out[name] = {"success": ok, "demos": len(seeds), "reasons": dict(reasons), "cpu_s_per_demo": cpu / len(seeds)}
        print(name, json.dumps(out[name]), flush=True)
        env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("contact", "selfcollide", "profile", "generate", "demos"))
    p.add_argument("--seeds", default="0,1")
    p.add_argument("--distribution", default="source")
    p.add_argument("--modes", default="none,narrow,bvh,sap,auto")
    p.add_argument("--grasp_mode", default="pinch")
    p.add_argument("--variant", default="{}", help="task keyword arguments (JSON) for contact/selfcollide/profile")
    p.add_argument("--variants", default='{"default": {}}',
                   help="name -> task keyword arguments (JSON): generate, demos, profile")
    p.add_argument("--attempts", type=int, default=60)
    p.add_argument("--sources", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mode", default="soft")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    variant = json.loads(args.variant)
    if args.what == "contact":
        out = run_contact(seeds, args.distribution, variant)
        print("| seed | success | grasp steps | contacts (mean) | min per finger | depth max / mean (mm) | "
              "vertices in pads | crossed |\n|---|---|---|---|---|---|---|---|")
        for r in out["rows"]:
            print(f"| {r['seed']} | {r['reason'] or 'yes'} | {r['grasp_steps']} | {r['contacts_mean']:.1f} | "
                  f"{r['contacts_min_per_finger']} | {1e3 * r['depth_max_m']:.1f} / {1e3 * r['depth_mean_m']:.1f} | "
                  f"{r['vertices_inside_pads_max']} | {r['vertices_crossed']} |")
    elif args.what == "selfcollide":
        rows = run_selfcollide(args.modes.split(","), seeds, args.grasp_mode, variant)
        print("| selfcollide | x real time (CPU) | x real time (wall) | folds | layer gap min / median (mm) |\n"
              "|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['selfcollide']} | {r['x_real_cpu']:.2f} | {r['x_real_wall']:.2f} | "
                  f"{r['success']}/{r['seeds']} | {1e3 * r['gap_min_m']:.1f} / {1e3 * r['gap_median_m']:.1f} |")
    elif args.what == "demos":
        stats = run_demos(json.loads(args.variants), args.grasp_mode, seeds, args.distribution)
        print("| variant | demos succeeded | CPU s / demo | failures |\n|---|---|---|---|")
        for name, s in stats.items():
            print(f"| {name} | {s['success']}/{s['demos']} | {s['cpu_s_per_demo']:.2f} | {s['reasons'] or '-'} |")
    elif args.what == "profile":
        rows = {name: run_profile(seeds, args.grasp_mode, v) for name, v in json.loads(args.variants).items()}
        print("| variant | CPU s / attempt | physics | IK | demonstrator | steps |\n|---|---|---|---|---|---|")
        for name, r in rows.items():
            print(f"| {name} | {r['cpu_s_per_attempt']:.2f} | {r['physics_s_per_attempt']:.2f} | "
                  f"{r['ik_s_per_attempt']:.2f} | {r['demonstrator_s_per_attempt']:.3f} | "
                  f"{r['steps_per_attempt']:.0f} |")
    else:
        stats = run_generate(json.loads(args.variants), args.grasp_mode, args.attempts, args.sources, args.seed,
                             args.mode)
        print("| variant | success | CPU s / attempt | demos / core-hour | failures |\n|---|---|---|---|---|")
        for name, s in stats.items():
            print(f"| {name} | {s['success']}/{s['attempts']} | {s['cpu_s_per_attempt']:.2f} | "
                  f"{s['demos_per_core_hour']:.0f} | {s['reasons'] or '-'} |")
        print(json.dumps(stats, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
