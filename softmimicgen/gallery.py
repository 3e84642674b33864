"""A gallery video of a generated dataset: the source demo beside a grid of generated episodes.

Each tile is labelled with the episode's scene seed and its registration cost (the sum over subtasks, the number
the selection minimised); the source tile with its source episode. Frames come from the dataset's camera videos
when it has them; otherwise each episode is **replayed**: the task is reset from the episode's scene seed (the
``datagen.scene_seed`` column, the same distribution the run used) and its recorded actions are applied open loop,
which reproduces the episode because every attempt is a pure function of (config, seed). Shorter episodes hold
their last frame until the longest one ends.

``softmimicgen gallery --dataset=DIR [--episodes=0,3,5] [--output=FILE.mp4]`` makes one for any generated
dataset; ``softmimicgen generate`` (and so ``make demo``) writes ``<output>/gallery.mp4`` when the dataset has
camera videos.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)
IMAGE_PREFIX = "observation.images."
GALLERY_NAME = "gallery.mp4"


def video_keys(info: dict[str, Any]) -> list[str]:
    """Camera features stored as videos, the scene camera first."""
    keys = [k for k, f in info.get("features", {}).items() if f.get("dtype") == "video"]
    return sorted(keys, key=lambda k: (k != IMAGE_PREFIX + "scene", k))


def pick_episodes(num_episodes: int, count: int) -> list[int]:
    """``count`` episode indices spread evenly over ``0..num_episodes-1`` (all of them if fewer)."""
    if num_episodes <= count:
        return list(range(num_episodes))
    return sorted({int(round(x)) for x in np.linspace(0, num_episodes - 1, count)})


def _episode_rows(root: Path) -> dict[int, dict[str, Any]]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = [pq.read_table(f) for f in sorted((root / "meta" / "episodes").glob("*/*.parquet"))]
    table = pa.concat_tables(tables)
    keep = [c for c in table.column_names if not c.startswith("stats/")]
    return {int(r["episode_index"]): r for r in table.select(keep).to_pylist()}


def decode_episode(root: Path, info: dict[str, Any], episode: int, key: str) -> list[np.ndarray]:
    """RGB uint8 frames (H, W, 3) of one episode's camera video."""
    from lerobot.datasets.video_utils import decode_video_frames

    row = _episode_rows(root)[episode]
    path = root / info["video_path"].format(video_key=key, chunk_index=row[f"videos/{key}/chunk_index"],
                                            file_index=row[f"videos/{key}/file_index"])
    fps = float(info["fps"])
    start = float(row[f"videos/{key}/from_timestamp"])
    times = [start + i / fps for i in range(int(row["length"]))]
    frames = decode_video_frames(path, times, tolerance_s=0.5 / fps, backend="pyav", return_uint8=True)
    return [np.ascontiguousarray(f.permute(1, 2, 0).numpy()) for f in frames]


def replay_episode(root: Path, episode: int, sidecar: dict[str, Any], size: int, camera: str | None = None,
                   distribution: str | None = None) -> list[np.ndarray]:
    """Frames of one episode rendered by resetting its task from the episode's scene seed and replaying its actions
    (``size`` x ``size`` px, the task's scene camera unless ``camera``)."""
    from softmimicgen.config import grasp_mode_kwargs
    from softmimicgen.datasets import read_frames
    from softmimicgen.sim.registry import make_task
    from softmimicgen.source import source_grasp_mode

    config = sidecar.get("config") or {}
    kwargs = dict(config.get("task_kwargs") or {})
    if config.get("action_space", "eef") != "eef":
        kwargs["action_space"] = config["action_space"]
    kwargs.update(grasp_mode_kwargs(sidecar["task"], source_grasp_mode(sidecar)))  # replay with the recorded grasp
    dist = distribution or config.get("distribution") or ("source" if sidecar.get("kind") != "generated" else
                                                          "target")
    cols = read_frames(root, ["action", "datagen.scene_seed", "episode_index"])
    rows = np.flatnonzero(cols["episode_index"] == episode)
    if rows.size == 0:
        raise ValueError(f"{root} has no episode {episode}")
    seed = int(np.ravel(cols["datagen.scene_seed"][rows[0]])[0])
    env = make_task(sidecar["task"], cameras=(), **kwargs)
    try:
        env.reset(seed, dist)
        frames = [env.render(camera, width=size, height=size)]
        for action in cols["action"][rows[:-1]]:
            env.step(np.asarray(action, np.float32))
            frames.append(env.render(camera, width=size, height=size))
    finally:
        env.close()
    return frames


def episode_frames(root: Path, episode: int, size: int, info: dict[str, Any] | None = None,
                   sidecar: dict[str, Any] | None = None) -> list[np.ndarray]:
    """One episode's frames, ``size`` x ``size``: decoded from its scene video, else replayed."""
    import cv2

    from softmimicgen.datasets import read_sidecar

    info = info or json.loads((root / "meta" / "info.json").read_text())
    keys = video_keys(info)
    if keys:
        frames = decode_episode(root, info, episode, keys[0])
    else:
        frames = replay_episode(root, episode, sidecar or read_sidecar(root), size)
    return [cv2.resize(f, (size, size), interpolation=cv2.INTER_LINEAR) if f.shape[:2] != (size, size) else f
            for f in frames]


def _label(image: np.ndarray, lines: Sequence[str], colour: tuple[int, int, int] = (255, 255, 255)) -> np.ndarray:
    import cv2

    out = image.copy()
    scale = min(0.5, max(0.3, image.shape[0] / 420))
    height = int(16 * scale / 0.4)
    band = out[: height * len(lines) + 4]
    band[:] = (0.45 * band).astype(np.uint8)
    for i, text in enumerate(lines):
        cv2.putText(out, text, (3, height * (i + 1)), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    return out


def compose(source: list[np.ndarray] | None, tiles: list[list[np.ndarray]], labels: list[list[str]],
            source_label: list[str], tile: int) -> list[np.ndarray]:
    """Video frames: the source (a square as tall as the grid) left of a grid of labelled tiles."""
    import cv2

    n = len(tiles)
    cols = n if n <= 3 else int(np.ceil(n / 2))
    rows = int(np.ceil(n / cols))
    length = max([len(t) for t in tiles] + [len(source) if source else 0])
    side = rows * tile
    width = (side if source is not None else 0) + cols * tile
    out = []
    for t in range(length):
        canvas = np.zeros((side, width, 3), np.uint8)
        x0 = 0
        if source is not None:
            frame = cv2.resize(source[min(t, len(source) - 1)], (side, side), interpolation=cv2.INTER_LINEAR)
            canvas[:, :side] = _label(frame, source_label, (255, 220, 120))
            x0 = side
        for i, frames in enumerate(tiles):
            r, c = divmod(i, cols)
            canvas[r * tile:(r + 1) * tile, x0 + c * tile:x0 + (c + 1) * tile] = _label(
                frames[min(t, len(frames) - 1)], labels[i])
        out.append(canvas)
    return out


def write_gallery(dataset: str | Path, output: str | Path | None = None, episodes: Sequence[int] | None = None,
                  source: str | Path | None = None, max_tiles: int = 6, tile: int = 168,
                  unfinished_ok: bool = False) -> Path:
    """Write the gallery video of ``dataset`` (default ``<dataset>_gallery.mp4`` next to it); returns the path.

    Args:
        dataset: a generated dataset (provenance gives seeds, costs and source episodes).
        output: the mp4 to write.
        episodes: episode indices for the grid (default: ``max_tiles`` spread over the dataset).
        source: the source dataset (default: the one the run read, if it still exists); without it, no source tile.
        tile: tile side in pixels (the source square is as tall as the grid).
        unfinished_ok: accept a ``.partial`` dataset whose files are complete (a run writing its reports).
    """
    from softmimicgen.datasets import DatasetError, _check_files, check_dataset, read_provenance, read_sidecar
    from softmimicgen.provenance import read_column_provenance
    from softmimicgen.sim.render_tools import write_video

    root = Path(dataset)
    info = _check_files(root) if unfinished_ok else check_dataset(root)
    sidecar = read_sidecar(root)
    rows = read_column_provenance(root)
    prov = {r["episode_index"]: r for r in (rows if rows is not None else read_provenance(root))}
    total = int(info["total_episodes"])
    chosen = list(episodes) if episodes else pick_episodes(total, max_tiles)
    bad = [e for e in chosen if not 0 <= int(e) < total]
    if bad:
        raise DatasetError(f"--episodes {bad}: {root} has episodes 0..{total - 1}")
    tiles, labels = [], []
    for ep in chosen:
        row = prov.get(int(ep), {})
        costs = row.get("registration_costs") or []
        cost = f"cost {sum(costs):.3g}" if costs else "cost -"
        tiles.append(episode_frames(root, int(ep), tile, info, sidecar))
        labels.append([f"ep {ep} seed {row.get('seed', '?')}", cost])
    src_frames, src_label = None, []
    src_root = Path(source) if source else Path((sidecar.get("command") or {}).get("source", "")) or None
    first = prov.get(int(chosen[0]), {})
    src_ep = (first.get("source_episodes") or [0])[0]
    if src_root is not None and str(src_root) and (src_root / "meta" / "info.json").is_file():
        try:
            src_info = check_dataset(src_root)
            src_ep = min(int(src_ep), int(src_info["total_episodes"]) - 1)
            src_frames = episode_frames(src_root, src_ep, tile * 2, src_info)
            src_label = [f"source ep {src_ep}", f"{sidecar.get('task')} [{(sidecar.get('config') or {}).get('mode')}]"]
        except (DatasetError, OSError, ValueError, KeyError) as e:
            log.warning("gallery: no source tile (%s)", e)
    output = Path(output) if output else root.with_name(root.name + "_gallery.mp4")
    frames = compose(src_frames, tiles, labels, src_label, tile)
    return write_video(frames, output, int(info["fps"]))


def write_generation_gallery(partial: str | Path, source: str | Path) -> Path | None:
    """After a generation run: ``<dataset>/gallery.mp4`` when the dataset has camera videos (else nothing, as
    replaying every run would cost simulation time); a failure is a warning, never a failed run."""
    partial = Path(partial)
    try:
        info = json.loads((partial / "meta" / "info.json").read_text())
        if not video_keys(info):
            return None
        return write_gallery(partial, partial / GALLERY_NAME, source=source, unfinished_ok=True)
    except Exception as e:  # noqa: BLE001 - the gallery is for people; the dataset is what the run is for
        log.warning("gallery video not written: %s", e)
        return None
