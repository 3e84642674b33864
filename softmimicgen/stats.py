"""Run statistics: ``stats.json``, a printed summary and a picture (success over attempts, costs, failure reasons)."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np


def compute_stats(records: list[dict[str, Any]], wall_s: float, workers: int, extra: dict[str, Any] | None = None):
    """Aggregate per-attempt summaries (``AttemptResult.summary()``) into the run's statistics.

    ``wall_s`` is the whole run's wall time (all invocations of a resumed run), so ``attempts_per_minute`` is the
    whole run's throughput.
    """
    n = len(records)
    succ = [r for r in records if r["success"]]
    by_reason = Counter(r["failure_reason"] for r in records if not r["success"])
    by_detail = Counter(r.get("failure_detail") for r in records if not r["success"] and r.get("failure_detail"))
    by_subtask: dict[str, Counter] = defaultdict(Counter)
    for r in records:
        if not r["success"]:
            by_subtask[r["failure_subtask"] or "-"][r["failure_reason"]] += 1
    costs: dict[str, list[float]] = defaultdict(list)
    for r in records:
        for s in r["subtasks"]:
            if np.isfinite(s["registration_cost"]):
                costs[f"{s['arm']}/{s['name']}"].append(s["registration_cost"])
    attempt_s = float(sum(r["total_s"] for r in records))
    reg_s = float(sum(r["registration_s"] for r in records))
    sim_s = float(sum(r["sim_s"] for r in records))
    lengths = [r["num_steps"] for r in succ]
    stats = {
        "num_attempts": n,
        "num_success": len(succ),
        "success_rate": len(succ) / n if n else 0.0,
        "failures_by_reason": dict(by_reason),
        "failures_by_subtask": {k: dict(v) for k, v in by_subtask.items()},
        "task_failure_details": dict(by_detail),
        "wall_time_s": wall_s,
        "workers": workers,
        "attempts_per_minute": 60.0 * n / wall_s if wall_s > 0 else None,
        "attempt_time_s": attempt_s,
        "successes_per_core_hour": 3600.0 * len(succ) / attempt_s if attempt_s > 0 else None,
        "registration_time_s": reg_s,
        "simulation_time_s": sim_s,
        "registration_fraction": reg_s / attempt_s if attempt_s > 0 else None,
        "simulation_fraction": sim_s / attempt_s if attempt_s > 0 else None,
        "registration_cost": {
            k: {"mean": float(np.mean(v)), "median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
                "max": float(np.max(v))}
            for k, v in costs.items()
        },
        "episode_length": {"mean": float(np.mean(lengths)), "min": int(min(lengths)), "max": int(max(lengths))}
        if lengths else None,
    }
    stats.update(extra or {})
    return stats


def format_summary(stats: dict[str, Any]) -> str:
    """A few human-readable lines."""
    resumed = ""
    if stats.get("invocations", 1) > 1:  # wall time and throughput are the whole run's, across the resumes
        resumed = f" over {stats['invocations']} invocations (this one {stats.get('this_invocation_s', 0):.0f} s)"
    lines = [
        f"{stats['num_success']}/{stats['num_attempts']} attempts succeeded ({100 * stats['success_rate']:.1f}%)"
        f" in {stats['wall_time_s']:.0f} s{resumed} with {stats['workers']} worker(s)",
    ]
    if stats.get("attempts_per_minute"):
        lines.append(f"throughput: {stats['attempts_per_minute']:.1f} attempts/min, "
                     f"{stats['successes_per_core_hour'] or 0:.0f} successful demos per core-hour")
    if stats.get("registration_fraction") is not None:
        lines.append(f"time in registration {100 * stats['registration_fraction']:.1f}%, "
                     f"in simulation {100 * stats['simulation_fraction']:.1f}% of attempt time")
    if stats["failures_by_reason"]:
        parts = ", ".join(f"{k}: {v}" for k, v in sorted(stats["failures_by_reason"].items(), key=lambda kv: -kv[1]))
        lines.append(f"failures: {parts}")
    return "\n".join(lines)


def plot_stats(records: list[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """Three panels: running success rate over attempts, registration-cost distribution, failure reasons.

    Drawn on a bare Agg canvas (no ``pyplot``: its import and backend set-up cost more than the drawing).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    fig = Figure(figsize=(13, 3.6))
    FigureCanvasAgg(fig)
    ax = fig.subplots(1, 3)
    ok = np.array([r["success"] for r in records], float)
    if len(ok):
        ax[0].plot(np.arange(1, len(ok) + 1), 100 * np.cumsum(ok) / np.arange(1, len(ok) + 1), color="tab:green")
    ax[0].set(xlabel="attempt", ylabel="success rate so far (%)", ylim=(0, 105), title="success over attempts")
    for success, color in ((True, "tab:green"), (False, "tab:red")):
        c = [s["registration_cost"] for r in records if r["success"] == success for s in r["subtasks"]
             if np.isfinite(s["registration_cost"])]
        if c:
            ax[1].hist(c, bins=30, alpha=0.6, color=color, label="success" if success else "failure")
    ax[1].set(xlabel="registration cost (per subtask)", ylabel="count", title="registration cost")
    if ax[1].has_data():
        ax[1].legend()
    reasons = Counter(r["failure_reason"] for r in records if not r["success"])
    if reasons:
        names, counts = zip(*sorted(reasons.items(), key=lambda kv: -kv[1]), strict=True)
        ax[2].barh(names, counts, color="tab:red")
    else:
        ax[2].text(0.5, 0.5, "no failures", ha="center", va="center", transform=ax[2].transAxes)
    ax[2].set(xlabel="attempts", title="failure reasons")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
