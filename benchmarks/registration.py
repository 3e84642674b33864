"""Registration speed and accuracy; prints Markdown tables (not a pass/fail test).

Run single-threaded (the numbers in docs/benchmarks.md come from this exact command)::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/registration.py

Times are medians over repeats, in milliseconds, on whatever machine runs it.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time
from collections.abc import Callable

import numpy as np
from scipy.interpolate import RBFInterpolator

from softmimicgen.registration import TPSSolver, fit_rigid, fit_tps, fit_tps_rpm
from softmimicgen.registration import synthetic as syn
from softmimicgen.warp import warp_poses


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000.0 * float(np.median(times))


def cloud(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A random 3-D cloud in a 30 cm box and a smooth deformation of it (metres)."""
    a = np.random.default_rng(seed).uniform(0.0, 0.3, (n, 3))
    return a, a + 0.02 * np.sin(6.0 * a[:, [1, 2, 0]]) + [0.05, 0.0, 0.0]


def timing_table(sizes: list[int], quick: bool) -> list[str]:
    rows = [
        "| N | fit_tps fresh (ms) | fit_tps cached (ms) | scipy RBFInterpolator fit (ms) | fresh / scipy "
        "| warp + Jacobian, 200 pts (ms) |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for n in sizes:
        reps = (3 if quick else 5) if n >= 2000 else (5 if quick else 15)
        a, b = cloud(n, seed=n)
        solver = TPSSolver(a)
        warp = solver.fit(b)
        query = np.random.default_rng(1).uniform(0.0, 0.3, (200, 3))
        fresh = median_ms(lambda a=a, b=b: TPSSolver(a).fit(b), reps)
        cached = median_ms(lambda s=solver, b=b: s.fit(b), reps * 10)
        ref = median_ms(
            lambda a=a, b=b, n=n: RBFInterpolator(a, b, kernel="thin_plate_spline", degree=1, smoothing=1e-5 * n),
            reps,
        )
        evaluate = median_ms(lambda w=warp, q=query: (w(q), w.jacobian(q)), reps * 4)
        rows.append(f"| {n} | {fresh:.1f} | {cached:.2f} | {ref:.1f} | {fresh / ref:.2f} | {evaluate:.1f} |")
    return rows


def rpm_timing_table(sizes: list[int], quick: bool) -> list[str]:
    rows = ["| N = M | fit_tps_rpm (ms) |", "|---:|---:|"]
    deform = syn.Compose((syn.shear(0.15), syn.yaw_move(20.0)))
    for n in sizes:
        src = syn.towel_surface_samples(n, seed=1)
        tgt = deform(syn.towel_surface_samples(n, seed=2))
        rows.append(f"| {n} | {median_ms(lambda s=src, t=tgt: fit_tps_rpm(s, t), 3 if quick else 5):.0f} |")
    return rows


def suite() -> dict[str, tuple[Callable, float]]:
    """name -> (ground-truth deformation, target node noise std in metres)."""
    return {
        "yaw 25 deg + move": (syn.yaw_move(25.0), 0.0),
        "shear 0.3": (syn.shear(0.3), 0.0),
        "fold (29 deg bend)": (syn.Fold(), 0.0),
        "0.7x planar scale": (syn.planar_scale(0.7), 0.0),
        "yaw + 2 mm node noise": (syn.yaw_move(25.0), 0.002),
    }


def accuracy_table() -> list[str]:
    nodes = syn.towel_nodes()
    poses = syn.corner_fold_trajectory(nodes)
    methods = {
        "TPS (defaults)": lambda s, t, c: fit_tps(s, t),
        "TPS, r_xy = 1e-6": lambda s, t, c: fit_tps(s, t, rot_coef=(1e-6, 1e-6, 1e-1)),
        "TPS + normals (5 cm)": lambda s, t, c: fit_tps(s, t, normal_offset=0.05),
        "TPS-RPM (resampled cloud)": lambda s, t, c: fit_tps_rpm(s, c),
        "rigid (Kabsch)": lambda s, t, c: fit_rigid(s, t),
    }
    rows = [
        "| case | " + " | ".join(methods) + " |",
        "|---|" + "---:|" * len(methods),
    ]
    totals = {m: [] for m in methods}
    rng = np.random.default_rng(0)
    for case, (deform, noise) in suite().items():
        target = deform(nodes) + noise * rng.standard_normal(nodes.shape)
        resampled = deform(syn.towel_surface_samples(260, seed=3)) + noise * rng.standard_normal((260, 3))
        resampled = resampled[rng.permutation(len(resampled))]
        truth, _ = warp_poses(deform, poses, syn.GRASP_OFFSET, max_condition=1e9)
        cells = []
        for name, method in methods.items():
            est, _ = warp_poses(method(nodes, target, resampled), poses, syn.GRASP_OFFSET)
            pos, rot = syn.pose_errors(est, truth)
            totals[name].append((pos, rot))
            cells.append(f"{pos.mean():.1f} / {pos.max():.1f} mm, {rot.mean():.1f} / {rot.max():.1f} deg")
        rows.append(f"| {case} | " + " | ".join(cells) + " |")
    cells = []
    for name in methods:
        pos = np.concatenate([p for p, _ in totals[name]])
        rot = np.concatenate([r for _, r in totals[name]])
        cells.append(f"**{pos.mean():.1f} / {pos.max():.1f} mm, {rot.mean():.1f} / {rot.max():.1f} deg**")
    rows.append("| all cases | " + " | ".join(cells) + " |")
    return rows


def selection_table(trials: int, candidates: int = 5) -> list[str]:
    """Pick the true source among candidate towels (random fold/shear/yaw) for a moved, re-deformed, noisy scene.

    Rows: scene yaw within +-20 deg (TPS and TPS-RPM on the shuffled scene nodes) and within +-90 deg (TPS only:
    the square towel is 4-fold symmetric, so TPS-RPM's annealing cannot tell a 90 deg turn from a relabelling).
    """
    nodes = syn.towel_nodes()
    rows = ["| scene yaw | selection by | correct |", "|---|---|---:|"]
    for max_yaw, methods in ((20.0, ("TPS cost", "TPS-RPM cost")), (90.0, ("TPS cost",))):
        rng = np.random.default_rng(42)
        hits = dict.fromkeys(methods, 0)
        for _ in range(trials):
            sources = []
            for _ in range(candidates):
                deform = syn.Compose(
                    (
                        syn.Fold(x_start=rng.uniform(-0.05, 0.05), radius=rng.uniform(0.15, 0.4)),
                        syn.shear(rng.uniform(-0.3, 0.3)),
                        syn.yaw_move(rng.uniform(-30.0, 30.0), (0.0, 0.0, 0.0)),
                    )
                )
                sources.append(deform(nodes))
            true = int(rng.integers(candidates))
            shift = rng.uniform(-0.1, 0.1, 3) * [1, 1, 0]
            move = syn.Compose(
                (syn.shear(rng.uniform(-0.05, 0.05)), syn.yaw_move(rng.uniform(-max_yaw, max_yaw), shift))
            )
            scene = move(sources[true]) + 0.002 * rng.standard_normal(nodes.shape)
            hits["TPS cost"] += int(np.argmin([fit_tps(s, scene).cost for s in sources]) == true)
            if "TPS-RPM cost" in hits:
                shuffled = scene[rng.permutation(len(scene))]
                hits["TPS-RPM cost"] += int(np.argmin([fit_tps_rpm(s, shuffled).cost for s in sources]) == true)
        rows += [f"| +-{max_yaw:.0f} deg | {k} | {v} / {trials} |" for k, v in hits.items()]
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and trials")
    args = parser.parse_args()
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}\n")
    print("### fit_tps vs scipy (random 3-D cloud in a 30 cm box, defaults)\n")
    print("\n".join(timing_table([100, 500, 2000], args.quick)))
    print("\n### fit_tps_rpm (towel surface samples, sheared + yawed, different samples)\n")
    print("\n".join(rpm_timing_table([100, 300], args.quick)))
    print("\n### End-effector warp error on the synthetic towel suite (mean / max, corner-fold trajectory)\n")
    print("\n".join(accuracy_table()))
    print("\n### Source selection (5 candidate source towels per trial, argmin of the cost; 2 mm noise)\n")
    print("\n".join(selection_table(8 if args.quick else 24)))


if __name__ == "__main__":
    main()
