"""The dataset card (``README.md`` on the Hub) of a SoftMimicGen dataset: what the data is and how it was made.

Everything comes from the dataset's own files: ``meta/info.json`` (LeRobot), ``meta/softmimicgen.json`` (task, scene
and D' parameters, generation config), ``stats.json`` (attempts, successes, failure reasons, registration costs),
the per-episode provenance, and the task module's docstring (its distributions D and D'). The card is a pure
function of those files, so it is regenerated (not patched) on every push.
"""

from __future__ import annotations

import importlib
import json
import math
import re
from pathlib import Path
from typing import Any

DEFAULT_LICENSE = "apache-2.0"


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95% for ``z=1.96``), as fractions in [0, 1].

    Unlike the normal approximation it stays inside [0, 1] and is sensible for 0/n and n/n.
    """
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def _read_json(path: Path) -> dict[str, Any]:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def task_distributions_text(task: str | None) -> str | None:
    """The "Distributions" paragraph of a built-in task's module docstring (D and D' in words), if it has one."""
    if not task or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", task):
        return None
    try:
        doc = importlib.import_module(f"softmimicgen.sim.tasks.{task}").__doc__ or ""
    except Exception:  # noqa: BLE001 - a third-party or broken task: the card just leaves the paragraph out
        return None
    match = re.search(r"^Distributions:?\s*\n(.*?)(?:\n\s*\n(?=\S)(?![*-] )|\Z)", doc, flags=re.S | re.M)
    return match.group(1).strip().replace("``", "`") if match else None


def _scene_parameters(scene: dict[str, Any]) -> dict[str, Any]:
    """Scene metadata minus bookkeeping (node index lists, robot assembly): what defines D' for this dataset."""
    skip = ("task", "fps", "robot", "robots", "end_effectors")
    return {k: v for k, v in scene.items() if not k.endswith("_indices") and k not in skip}


def _fmt(x: Any, digits: int = 4) -> str:
    return f"{x:.{digits}g}" if isinstance(x, float) else str(x)


def dataset_card(root: str | Path, repo_id: str, license: str = DEFAULT_LICENSE,
                 provenance: list[dict[str, Any]] | None = None) -> str:
    """Markdown with YAML front matter (``license``, ``task_categories: robotics``, tags, ``configs``) for the
    dataset at ``root`` published as ``repo_id``. ``provenance`` (per-episode rows) is read if not given."""
    root = Path(root)
    info = _read_json(root / "meta" / "info.json")
    side = _read_json(root / "meta" / "softmimicgen.json")
    stats = _read_json(root / "stats.json")
    if provenance is None:
        try:
            from softmimicgen.datasets import read_provenance

            provenance = read_provenance(root)
        except (ValueError, OSError):
            provenance = []
    task = side.get("task") or stats.get("task")
    config = side.get("config") or {}
    command = side.get("command") or {}
    kind = side.get("kind", "source" if not stats else "generated")
    mode = stats.get("mode") or config.get("mode")
    robot = info.get("robot_type")
    tags = ["LeRobot", "softmimicgen", "simulation", "mujoco"] + ([task] if task else []) + ([mode] if mode else [])

    front = ["---", f"license: {license}", "task_categories:", "- robotics", "tags:"]
    front += [f"- {t}" for t in tags]
    front += ["configs:", "- config_name: default", "  data_files: data/*/*.parquet", "---", ""]

    lines = [f"# {repo_id}", ""]
    what = f"A **{kind}** LeRobotDataset ({info.get('codebase_version', '?')}) made with "
    what += "SoftMimicGen in MuJoCo: "
    what += f"task `{task}`, robot `{robot}`, {info.get('total_episodes', '?')} episodes, "
    what += f"{info.get('total_frames', '?')} frames at {info.get('fps', '?')} fps."
    lines += [what, ""]

    lines += ["## How it was made", ""]
    scene_robot = (side.get("scene") or {}).get("robot")
    rows = [("task", f"`{task}`"), ("robot", f"`{robot}`" + (f" ({scene_robot})" if scene_robot else "")),
            ("kind", kind)]
    if mode:
        rows.append(("mode", f"`{mode}` (soft: TPS on the simulator's nodes; soft-rpm: TPS-RPM on a point cloud; "
                             "mimicgen: rigid object frame)"))
    if provenance:
        used = sorted({e for row in provenance for e in row.get("source_episodes", [])})
        rows.append(("source demos", f"{len(used)} source episode(s) used: {used}"
                     + (f" of `{Path(command['source']).name}`" if command.get("source") else "")))
    if config.get("distribution"):
        rows.append(("scene distribution", f"`{config['distribution']}` (target = the wide distribution D')"))
    if stats:
        n, s = int(stats.get("num_attempts", 0)), int(stats.get("num_success", 0))
        lo, hi = wilson_interval(s, n)
        rows.append(("attempts", f"{n} (budget {stats.get('max_attempts', '?')}, asked for "
                                 f"{stats.get('num_demos_requested', '?')} demos)"))
        rows.append(("success rate", f"{s}/{n} = {100 * s / max(n, 1):.1f}% (95% Wilson interval "
                                     f"{100 * lo:.1f}-{100 * hi:.1f}%)"))
    version = stats.get("generator_version") or side.get("generator_version")
    rows.append(("generator version", f"`{version}`"))
    chash = stats.get("config_hash") or command.get("config_hash")
    if chash:
        rows.append(("config hash", f"`{chash}` (same hash + same source + same seed = the same dataset)"))
    if config.get("seed") is not None:
        rows.append(("seed", str(config["seed"])))
    lines += ["| | |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows] + [""]

    dist = task_distributions_text(task)
    scene = _scene_parameters(side.get("scene") or {})
    if dist or scene:
        lines += ["### Scene distributions (D and D')", ""]
        if dist:
            lines += [dist, ""]
        if scene:
            lines += ["Parameters of this dataset's task (ranges are +- around the nominal pose):", "", "```json",
                      json.dumps(scene, indent=1, default=str), "```", ""]

    if stats:
        lines += ["### Failures", ""]
        by_reason = stats.get("failures_by_reason") or {}
        if by_reason:
            lines += ["| reason | attempts |", "|---|---|"]
            lines += [f"| `{k}` | {v} |" for k, v in sorted(by_reason.items(), key=lambda kv: -kv[1])]
            by_sub = stats.get("failures_by_subtask") or {}
            if by_sub:
                lines += ["", "By subtask: " + ", ".join(f"`{k}` {json.dumps(v)}" for k, v in by_sub.items())]
            details = stats.get("task_failure_details") or {}
            if details:
                lines += ["", "Task failure details: " + ", ".join(f"`{k}` {v}" for k, v in details.items())]
        else:
            lines += ["No failed attempt."]
        lines += [""]
        reg = stats.get("registration_cost") or {}
        if reg:
            lines += ["### Registration cost (per subtask, over the kept episodes)", "",
                      "| subtask | mean | median | p90 | max |", "|---|---|---|---|---|"]
            for sub, v in reg.items():
                lines.append(f"| `{sub}` | " + " | ".join(_fmt(v.get(k)) for k in ("mean", "median", "p90", "max"))
                             + " |")
            frac = stats.get("registration_fraction")
            if frac is not None:
                lines += ["", f"Registration took {100 * frac:.2f}% of attempt time."]
            lines += [""]
        if (root / "stats.png").is_file():
            lines += ["### Statistics", "", "![generation statistics](stats.png)", ""]
    if (root / "gallery.mp4").is_file():
        lines += ["A gallery video of source and generated episodes: [gallery.mp4](gallery.mp4)", ""]

    lines += ["## Provenance", "",
              "Every episode carries its provenance in the data itself (the `datagen.provenance` column on its "
              "first frame, and `datagen.scene_seed` on every frame), so it survives LeRobot's merge, split, "
              "delete_episodes and Hub push/pull. Read it with:", "", "```python",
              "from softmimicgen.datasets import read_provenance",
              "rows = read_provenance(root)  # one dict per episode: seed, attempt, source_episodes, "
              "registration_costs, ...", "```", ""]

    lines += ["## How to load it", "", "```python", "from lerobot.datasets.lerobot_dataset import LeRobotDataset", "",
              f'ds = LeRobotDataset("{repo_id}")  # reads the {info.get("codebase_version", "v3.0")} tag', "```", "",
              "```bash", f"softmimicgen pull --repo_id={repo_id} --output=data/{repo_id.split('/')[-1]}",
              f"lerobot-train --dataset.repo_id={repo_id} --policy.type=bc_rnn_gmm --policy.device=cpu "
              "--policy.push_to_hub=false", "```", "",
              "Features: `observation.state`, `observation.environment_state`, `observation.images.*` (if any), "
              "`action`; `datagen.*` columns are for the generator (a pulled dataset can serve as a source again) "
              "and are ignored by policies (`softmimicgen strip-datagen` removes them for faster training).", ""]
    lines += ["## Licence", "", f"`{license}`. Simulated data; robot models from MuJoCo Menagerie under their own "
              "licences.", ""]
    return "\n".join(front + lines)
