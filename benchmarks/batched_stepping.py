"""MuJoCo's batched stepping (``mujoco.rollout``) and threaded stepping vs a plain loop, on the Franka task scenes.

    python benchmarks/batched_stepping.py --tasks=franka_rope,franka_cube_stack,franka_towel --batch=4 \
        --control_steps=20 --repeats=3 [--json out.json]

MuJoCo 4 has no ``mujoco.batch``; its batched API is ``mujoco.rollout`` (``rollout.rollout`` / ``rollout.Rollout``:
open-loop rollouts of ``nbatch`` initial states, ``nstep`` physics steps each, on a thread pool of ``nthread``
``MjData``). Per task, ``--batch`` scenes are reset from different seeds (D'); each control step holds the arm's
current position targets for the task's substeps (25 x 2 ms at 20 Hz). Compared, all on the same states:

* ``loop``: for each scene ``mj_step(m, d, nstep=substeps)`` (what ``ComposedTaskEnv.step`` does),
* ``threads``: the same calls from a ``ThreadPoolExecutor`` of ``--threads`` (the bindings release the GIL in
  ``mj_step``), one scene per call,
* ``rollout open-loop``: one ``Rollout(nthread)`` call for all scenes and all ``control_steps x substeps`` steps with
  the controls fixed in advance (how an evaluation of a precomputed plan, or physics-only work, could use it),
* ``rollout per control step``: one call per control step (what a closed-loop controller - IK every 50 ms, as the
  generator and policy evaluation run - needs), with each scene's state copied in (``mjSTATE_FULLPHYSICS`` + warm
  start) and the last state copied back.

Bit-identity: the final ``mjSTATE_INTEGRATION`` state of every scene is compared with the loop's (max abs
difference; 0.0 = bit-identical). Times: wall seconds per simulated second of all scenes (lower is better), median
over ``--repeats``; the machine's load average is printed (2 shared cores: threads compete with other jobs).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import rollout  # noqa: E402
from softmimicgen.sim.registry import make_task  # noqa: E402

FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION


def get_state(m: mujoco.MjModel, d: mujoco.MjData, spec=INTEGRATION) -> np.ndarray:
    out = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, out, spec)
    return out


def scenes(task: str, batch: int) -> list:
    envs = []
    for i in range(batch):
        env = make_task(task, cameras=())
        env.reset(1000 + i, "target")
        envs.append(env)
    return envs


def run_loop(envs, start, k: int) -> float:
    for env, s in zip(envs, start, strict=True):
        mujoco.mj_setState(env.model, env.data, s, INTEGRATION)
    t0 = time.perf_counter()
    for _ in range(k):
        for env in envs:
            mujoco.mj_step(env.model, env.data, nstep=env.n_substeps)
    return time.perf_counter() - t0


def run_threads(envs, start, k: int, pool: ThreadPoolExecutor) -> float:
    for env, s in zip(envs, start, strict=True):
        mujoco.mj_setState(env.model, env.data, s, INTEGRATION)

    def one(env) -> None:
        mujoco.mj_step(env.model, env.data, nstep=env.n_substeps)

    t0 = time.perf_counter()
    for _ in range(k):
        list(pool.map(one, envs))
    return time.perf_counter() - t0


def run_rollout_open(envs, start, k: int, runner: rollout.Rollout, thread_data) -> float:
    models = [e.model for e in envs]
    for env, s in zip(envs, start, strict=True):
        mujoco.mj_setState(env.model, env.data, s, INTEGRATION)
    init = np.stack([get_state(e.model, e.data, FULL) for e in envs])
    warm = np.stack([e.data.qacc_warmstart.copy() for e in envs])
    ctrl = np.stack([e.data.ctrl.copy() for e in envs])[:, None, :]
    nstep = k * envs[0].n_substeps
    t0 = time.perf_counter()
    state, _ = runner.rollout(models, thread_data, init, ctrl, nstep=nstep, initial_warmstart=warm)
    dt = time.perf_counter() - t0
    for env, s in zip(envs, state[:, -1], strict=True):
        mujoco.mj_setState(env.model, env.data, s, FULL)  # warm start of the last step is not returned
    return dt


def run_rollout_steps(envs, start, k: int, runner: rollout.Rollout, thread_data) -> float:
    models = [e.model for e in envs]
    for env, s in zip(envs, start, strict=True):
        mujoco.mj_setState(env.model, env.data, s, INTEGRATION)
    t0 = time.perf_counter()
    for _ in range(k):
        init = np.stack([get_state(e.model, e.data, FULL) for e in envs])
        warm = np.stack([e.data.qacc_warmstart for e in envs])
        ctrl = np.stack([e.data.ctrl for e in envs])[:, None, :]
        state, _ = runner.rollout(models, thread_data, init, ctrl, nstep=envs[0].n_substeps, initial_warmstart=warm)
        for env, s in zip(envs, state[:, -1], strict=True):
            mujoco.mj_setState(env.model, env.data, s, FULL)
    return time.perf_counter() - t0


def final_diff(envs, reference) -> float:
    """Largest |difference| between the scenes' physics (qpos, qvel, act, ...) and the loop's."""
    return float(max(np.max(np.abs(get_state(e.model, e.data, FULL) - r)) for e, r in zip(envs, reference,
                                                                                          strict=True)))


def bench_task(task: str, batch: int, k: int, threads: int, repeats: int) -> dict:
    envs = scenes(task, batch)
    start = [get_state(e.model, e.data) for e in envs]
    sim_s = batch * k / envs[0].fps
    times: dict[str, list[float]] = {"loop": [], "threads": [], "rollout open-loop": [], "rollout per control step": []}
    diffs: dict[str, float] = {}
    thread_data = [mujoco.MjData(envs[0].model) for _ in range(threads)]
    with ThreadPoolExecutor(threads) as pool, rollout.Rollout(nthread=threads) as runner:
        for _ in range(repeats):
            times["loop"].append(run_loop(envs, start, k))
            reference = [get_state(e.model, e.data, FULL) for e in envs]
            times["threads"].append(run_threads(envs, start, k, pool))
            diffs["threads"] = final_diff(envs, reference)
            times["rollout open-loop"].append(run_rollout_open(envs, start, k, runner, thread_data))
            diffs["rollout open-loop"] = final_diff(envs, reference)
            times["rollout per control step"].append(run_rollout_steps(envs, start, k, runner, thread_data))
            diffs["rollout per control step"] = final_diff(envs, reference)
    for e in envs:
        e.close()
    med = {name: statistics.median(v) / sim_s for name, v in times.items()}
    return {"task": task, "batch": batch, "threads": threads, "control_steps": k, "nv": int(envs[0].model.nv),
            "s_per_sim_s": med, "speedup_vs_loop": {n: med["loop"] / v for n, v in med.items()},
            "max_abs_diff_vs_loop": diffs}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="franka_rope,franka_cube_stack,franka_towel")
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--control_steps", type=int, default=20)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    load0 = os.getloadavg()[0]
    rows = [bench_task(t, args.batch, args.control_steps, args.threads, args.repeats) for t in args.tasks.split(",")]
    names = list(rows[0]["s_per_sim_s"])
    lines = [f"mujoco {mujoco.__version__}; load average {load0:.1f} at start, {os.getloadavg()[0]:.1f} at end; "
             f"{args.batch} scenes, {args.threads} threads, {args.control_steps} control steps, "
             f"median of {args.repeats}", "",
             "| task (nv) | " + " | ".join(f"{n}: s per sim s (x loop)" for n in names) + " | max abs diff vs loop |",
             "|---|" + "---:|" * len(names) + "---|"]
    for r in rows:
        cells = [f"{r['s_per_sim_s'][n]:.3f} ({r['speedup_vs_loop'][n]:.2f}x)" for n in names]
        diffs = ", ".join(f"{n} {v:.1e}" for n, v in r["max_abs_diff_vs_loop"].items())
        lines.append(f"| {r['task']} ({r['nv']}) | " + " | ".join(cells) + f" | {diffs} |")
    print("\n".join(lines))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
