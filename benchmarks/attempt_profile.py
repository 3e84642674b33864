"""Where one generation attempt's time goes, per Franka task: physics, IK, rendering, registration, frames, writing.

    python benchmarks/attempt_profile.py --tasks=franka_rope,franka_cube_stack,franka_towel,franka_jenga \
        --attempts=3 [--cameras=true] [--json out.json]

Per task: one scripted source demo in D (seed 0, cameras off), then ``--attempts`` attempts of ``soft`` generation on
D' (attempt indices 0.., seed 0), in this process, with probes wrapped around the env's parts (the code under test
is unchanged):

* ``physics``: ``env.step`` minus the IK and the observation it returns (``mj_step`` x substeps + ``mj_forward``),
* ``IK``: ``env.ik.solve`` (mink QP iterations), called from ``step``,
* ``rendering``: ``CameraRig.rgb`` (scene + wrist 84x84 when ``--cameras``), wherever it is called,
* ``registration``: observing the object, registering and selecting (``AttemptResult.registration_s``),
* ``frames``: building the recorded frames (``make_frame`` without its rendering: state, datagen poses, nodes),
* ``writing``: ``DatasetWriter.write_episode`` + ``close`` of the successful episodes into a scratch dataset
  (LeRobot parquet, AV1 video with cameras), per attempt,
* ``reset``: ``env.reset`` without its observation (placing the objects, the settle steps),
* ``other``: the rest of ``run_attempt`` (planning, warps, interpolation, checks).

``frames`` counts the non-rendering part of every observation (state vector, nodes) plus ``make_frame``'s datagen
features; every part is disjoint and they add up to the attempt plus its writing.

Times are CPU seconds of this process (``time.process_time``, which the machine's load hardly changes; the encoder
threads of video writing are included) summed over the attempts and given per attempt and in % of the attempt; the
wall-clock total is printed beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from softmimicgen.sim.registry import make_task  # noqa: E402

import softmimicgen.generator as generator  # noqa: E402
from softmimicgen.datasets import DatasetWriter, dataset_features, env_sidecar  # noqa: E402
from softmimicgen.recording import camera_kwargs, record_source, task_description  # noqa: E402
from softmimicgen.source import load_source  # noqa: E402

PARTS = ("physics", "IK", "rendering", "registration", "frames", "reset", "writing", "other")


class Probe:
    """CPU seconds per named part; ``wrap`` replaces a bound method or function by a timed one. Observations are
    keyed by the call they ran in (``observation@step``: the one ``env.step`` returns, ``observation@make_frame``,
    ``observation@reset``), and so are renders (``rgb@...``)."""

    def __init__(self) -> None:
        self.s: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.stack: list[str] = []

    def wrap(self, fn, name: str):
        def timed(*args: Any, **kwargs: Any):
            key = f"{name}@{self.stack[-1]}" if name in ("observation", "rgb") and self.stack else name
            self.stack.append(name)
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.s[key] += time.process_time() - t0
                self.calls[key] += 1
                self.stack.pop()

        return timed


def profile_task(task: str, source: Path, attempts: int, cameras: bool, scratch: Path) -> dict[str, Any]:
    env = make_task(task, **camera_kwargs(cameras, 84))
    library = load_source(source, task, env.task_spec)
    cfg = generator.GenerationConfig(task=task, mode="soft", cameras=cameras, seed=0)
    registrar = generator.Registrar(cfg)
    probe = Probe()
    env.ik.solve = probe.wrap(env.ik.solve, "ik")
    env.step = probe.wrap(env.step, "step")
    env.reset = probe.wrap(env.reset, "reset")
    env.observation = probe.wrap(env.observation, "observation")
    if env.rig is not None:
        env.rig.rgb = probe.wrap(env.rig.rgb, "rgb")
    make_frame = generator.make_frame
    generator.make_frame = probe.wrap(make_frame, "make_frame")
    t = {"attempt": 0.0, "registration": 0.0, "writing": 0.0, "wall": 0.0, "steps": 0, "success": 0}
    try:
        for a in range(attempts):
            w0, c0 = time.perf_counter(), time.process_time()
            res = generator.run_attempt(env, library, cfg, a, registrar)
            t["attempt"] += time.process_time() - c0
            t["wall"] += time.perf_counter() - w0
            t["registration"] += res.registration_s
            t["steps"] += res.num_steps
            t["success"] += int(res.success)
            if res.success:
                c1 = time.process_time()
                root = scratch / f"{task}_{a}"
                writer = DatasetWriter(root, env.fps, dataset_features(env), sidecar=env_sidecar(env), overwrite=True)
                writer.write_episode(res.frames, task_description(env), res.provenance(cfg, "bench"))
                writer.close()
                t["writing"] += time.process_time() - c1
                shutil.rmtree(root, ignore_errors=True)
    finally:
        generator.make_frame = make_frame
        env.close()
    s = probe.s
    rgb = sum(v for k, v in s.items() if k.startswith("rgb"))
    obs = sum(v for k, v in s.items() if k.startswith("observation"))
    parts = {
        "physics": s["step"] - s["ik"] - s["observation@step"],
        "IK": s["ik"],
        "rendering": rgb,
        "registration": t["registration"],
        "frames": s["make_frame"] - s["observation@make_frame"] + obs - rgb,  # datagen + observation state
        "reset": s["reset"] - s["observation@reset"],
        "writing": t["writing"],
        "other": t["attempt"] - s["step"] - s["make_frame"] - s["reset"] - t["registration"],
    }
    total = t["attempt"] + t["writing"]
    n = max(attempts, 1)
    return {"task": task, "cameras": cameras, "attempts": attempts, "success": t["success"],
            "control_steps": t["steps"], "cpu_s_per_attempt": total / n, "wall_s_per_attempt": t["wall"] / n,
            "ms_per_step": 1000 * total / max(t["steps"], 1),
            "parts_s_per_attempt": {k: parts[k] / n for k in PARTS},
            "parts_pct": {k: 100 * parts[k] / total if total else 0.0 for k in PARTS},
            "calls": dict(probe.calls)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="franka_rope,franka_cube_stack,franka_towel,franka_jenga")
    p.add_argument("--attempts", type=int, default=3)
    p.add_argument("--cameras", default="true", choices=("true", "false"))
    p.add_argument("--output", default="outputs/bench_attempt_profile")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()[0]
    rows = []
    for task in args.tasks.split(","):
        source = out / f"{task}_source"
        if not source.exists():
            record_source(task, source, num_demos=1, seed=0, cameras=False, show_progress=False)
        rows.append(profile_task(task, source, args.attempts, args.cameras == "true", out / "scratch"))
        r = rows[-1]
        print(f"{task}: {r['success']}/{r['attempts']}, {r['cpu_s_per_attempt']:.2f} CPU s per attempt",
              file=sys.stderr, flush=True)
    lines = [f"load average {load0:.1f} at start, {os.getloadavg()[0]:.1f} at end; cameras "
             f"{'scene + wrist 84x84' if args.cameras == 'true' else 'off'}; {args.attempts} attempts per task", "",
             "| task | success | CPU s / attempt (wall) | ms / control step | "
             + " | ".join(f"{k} %" for k in PARTS) + " |",
             "|---|---|---|---|" + "---:|" * len(PARTS)]
    for r in rows:
        lines.append(f"| {r['task']} | {r['success']}/{r['attempts']} | {r['cpu_s_per_attempt']:.2f} "
                     f"({r['wall_s_per_attempt']:.2f}) | {r['ms_per_step']:.1f} | "
                     + " | ".join(f"{r['parts_pct'][k]:.1f}" for k in PARTS) + " |")
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
