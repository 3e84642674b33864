"""A self-contained picture of trajectory transfer: fit a TPS between a flat and a deformed towel, warp a gripper
trajectory with it, and compare against the ground-truth deformation.

``run_registration_demo(output_dir)`` writes ``registration_demo.png`` (two views: source nodes + trajectory, target
nodes + warped trajectory, gripper frames as small RGB axes) and returns the warp errors.  Metres / degrees, world
frame with z up.  Runs in about a second on one core.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from softmimicgen.registration import fit_rigid, fit_tps
from softmimicgen.registration import synthetic as syn
from softmimicgen.warp import warp_poses

#: Length of the drawn gripper axes (m) and how many frames along the trajectory get axes.
AXIS_LENGTH = 0.025
FRAME_STRIDE = 4


def _draw(ax, nodes: np.ndarray, poses: np.ndarray, title: str, truth: np.ndarray | None = None) -> None:
    ax.scatter(nodes[:, 0], nodes[:, 1], nodes[:, 2], s=4, c="0.55", depthshade=False)
    grasp = poses[:, :3, 3] + poses[:, :3, :3] @ syn.GRASP_OFFSET
    ax.plot(grasp[:, 0], grasp[:, 1], grasp[:, 2], c="k", lw=1.2, label="grasp point")
    ax.plot(poses[:, 0, 3], poses[:, 1, 3], poses[:, 2, 3], c="tab:purple", lw=1.0, ls="--", label="wrist")
    if truth is not None:
        tg = truth[:, :3, 3] + truth[:, :3, :3] @ syn.GRASP_OFFSET
        ax.plot(tg[:, 0], tg[:, 1], tg[:, 2], c="tab:orange", lw=1.0, ls=":", label="ground truth")
    for pose in poses[::FRAME_STRIDE]:
        origin = pose[:3, 3] + pose[:3, :3] @ syn.GRASP_OFFSET
        for axis, colour in zip(range(3), ("r", "g", "b"), strict=True):
            tip = origin + AXIS_LENGTH * pose[:3, axis]
            ax.plot(*zip(origin, tip, strict=True), c=colour, lw=1.5)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    centre, half = nodes.mean(axis=0), 0.22
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(0.0, 2 * half)
    ax.view_init(elev=28, azim=-60)
    ax.legend(loc="upper left", fontsize=7)


def run_registration_demo(output_dir: Path) -> dict:
    """Build a 15x15 towel, deform it (fold + shear + 25 deg yaw and move), fit TPS, warp a corner-fold trajectory.

    Args:
        output_dir: folder for ``registration_demo.png`` (created if missing).

    Returns:
        ``{"image": path, "nodes": 225, "poses": T, "node_rms_mm", "position_error_mm": {"mean", "max"},
        "rotation_error_deg": {"mean", "max"}, "valid_fraction", "cost", "fit_ms", "baselines_mean"}``: errors of
        the warped end-effector poses against the ground-truth deformation's warp (default TPS), and mean errors
        of Kabsch and of TPS with 5 cm surface-normal nodes for comparison.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    source = syn.towel_nodes()
    deform = syn.demo_deformation()
    target = deform(source)
    poses = syn.corner_fold_trajectory(source)

    start = time.perf_counter()
    warp = fit_tps(source, target)
    fit_ms = 1000.0 * (time.perf_counter() - start)
    warped, valid = warp_poses(warp, poses, grasp_offset=syn.GRASP_OFFSET)
    truth, _ = warp_poses(deform, poses, grasp_offset=syn.GRASP_OFFSET, max_condition=np.inf)
    pos_err, rot_err = syn.pose_errors(warped, truth)

    baselines = {}
    for name, other in (
        ("rigid", fit_rigid(source, target)),
        ("tps_normals_5cm", fit_tps(source, target, normal_offset=0.05)),
    ):
        other_warped, _ = warp_poses(other, poses, grasp_offset=syn.GRASP_OFFSET)
        other_pos, other_rot = syn.pose_errors(other_warped, truth)
        baselines[name] = {"position_error_mm": float(other_pos.mean()), "rotation_error_deg": float(other_rot.mean())}

    fig = plt.figure(figsize=(11, 5.2))
    _draw(fig.add_subplot(1, 2, 1, projection="3d"), source, poses, "source: flat towel + demonstrated trajectory")
    _draw(
        fig.add_subplot(1, 2, 2, projection="3d"),
        target,
        warped,
        f"new scene: folded, sheared, yawed; TPS-warped trajectory\n"
        f"error {pos_err.mean():.1f} mm / {rot_err.mean():.1f} deg mean",
        truth=truth,
    )
    fig.tight_layout()
    image = output_dir / "registration_demo.png"
    fig.savefig(image, dpi=110)
    plt.close(fig)
    return {
        "image": str(image),
        "nodes": len(source),
        "poses": len(poses),
        "node_rms_mm": float(1000.0 * np.sqrt(np.mean(np.sum((warp(source) - target) ** 2, axis=1)))),
        "position_error_mm": {"mean": float(pos_err.mean()), "max": float(pos_err.max())},
        "rotation_error_deg": {"mean": float(rot_err.mean()), "max": float(rot_err.max())},
        "baselines_mean": baselines,
        "valid_fraction": float(valid.mean()),
        "cost": warp.cost,
        "fit_ms": fit_ms,
    }


if __name__ == "__main__":
    import json
    import sys

    print(
        json.dumps(run_registration_demo(Path(sys.argv[1] if len(sys.argv) > 1 else "outputs/registration")), indent=2)
    )
