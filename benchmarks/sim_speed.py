"""Simulation speed and scripted-demo success of every registered task (one process, one thread).

For each task: (a) physics + controller, cameras off: simulated seconds per wall second over the scripted demos of
``--seeds`` seeds (resets excluded), and the demonstrator's success rate over those seeds; (b) the same with both
cameras (scene + wrist) rendering at ``--size`` at the control rate, over ``--camera-seeds`` demos.

    OPENBLAS_NUM_THREADS=1 MUJOCO_GL=egl MENAGERIE_ROOT=/path/to/menagerie python benchmarks/sim_speed.py

Prints a markdown table (goals: (a) >= 2x, (b) >= 1x real time). On a shared machine wall-clock ratios depend on
the load; the table also gives simulated seconds per process CPU second (one dedicated core).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from softmimicgen.sim.registry import TASKS, make_task  # noqa: E402


def run_demos(env, seeds: range) -> tuple[float, float, float, int]:
    """(simulated seconds, wall seconds, process CPU seconds of stepping, successes) over scripted demos in D."""
    sim_s = wall_s = cpu_s = 0.0
    successes = 0
    for seed in seeds:
        env.reset(seed, "source")
        demo = env.make_demonstrator(seed)
        steps = 0
        t0, c0 = time.perf_counter(), time.process_time()
        while (action := demo(env)) is not None:
            env.step(action)
            steps += 1
        wall_s += time.perf_counter() - t0
        cpu_s += time.process_time() - c0
        sim_s += steps / env.fps
        successes += bool(env.is_success())
    return sim_s, wall_s, cpu_s, successes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", nargs="*", default=list(TASKS))
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--camera-seeds", type=int, default=2)
    parser.add_argument("--size", type=int, default=84)
    parser.add_argument("--cameras", default="scene,wrist",
                        help="(b) cameras, comma-separated; a two-arm task (yam_towel) reads 'wrist' as both wrist "
                             "cameras, so give e.g. 'scene,left_wrist' for two cameras")
    args = parser.parse_args()
    cameras = tuple(c.strip() for c in args.cameras.split(",") if c.strip())
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, OPENBLAS_NUM_THREADS="
          f"{os.environ['OPENBLAS_NUM_THREADS']}")
    print(f"# load average at start: {os.getloadavg()[0]:.1f}; x real time = simulated s / wall s "
          "(in brackets: simulated s / process CPU s, i.e. on one dedicated core)")
    print(f"| task | grasp | (a) no cameras | (b) scene + wrist {args.size}x{args.size} | demo success (D) |")
    print("|---|---|---|---|---|")
    for name in args.tasks:
        try:
            env = make_task(name, cameras=())
            sim_a, wall_a, cpu_a, ok = run_demos(env, range(args.seeds))
            grasp = env.grasp_mode
            env.close()
            env = make_task(name, cameras=cameras, image_size=(args.size, args.size))
            sim_b, wall_b, cpu_b, _ = run_demos(env, range(args.camera_seeds))
            drawn = "" if len(env.cameras) == 2 else f" [{len(env.cameras)} cameras: {', '.join(env.cameras)}]"
            env.close()
        except Exception as err:  # noqa: BLE001 - report and go on with the next task
            print(f"| {name} | - | error: {type(err).__name__}: {err} | | |")
            continue
        print(f"| {name} | {grasp} | {sim_a / wall_a:.2f} ({sim_a / cpu_a:.2f}) | {sim_b / wall_b:.2f} "
              f"({sim_b / cpu_b:.2f}){drawn} | {ok}/{args.seeds} |", flush=True)


if __name__ == "__main__":
    main()
