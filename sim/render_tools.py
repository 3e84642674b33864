"""Pictures and videos of tasks for people: a scene image and a scripted-demo video (mp4 via PyAV, else OpenCV)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .registry import make_task


def _save_png(path: str | Path, image: np.ndarray) -> None:
    import cv2

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image[..., ::-1]):
        raise OSError(f"could not write {path}")


def render_task_image(task_name: str, output_png: str | Path, seed: int = 0, distribution: str = "source",
                      width: int = 640, height: int = 480, camera: str = "scene") -> Path:
    """Reset ``task_name`` from ``seed``, save a ``width`` x ``height`` RGB picture of ``camera``; returns the path."""
    env = make_task(task_name, cameras=())
    try:
        env.reset(seed, distribution)
        _save_png(output_png, env.render(camera, width=width, height=height))
    finally:
        env.close()
    return Path(output_png)


def write_video(frames: list[np.ndarray], output_mp4: str | Path, fps: int) -> Path:
    """Encode RGB uint8 frames (H, W, 3) as H.264 mp4 (PyAV) or mp4v (OpenCV fallback)."""
    output_mp4 = Path(output_mp4)
    output_mp4.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    try:
        import av

        with av.open(str(output_mp4), mode="w") as container:
            stream = container.add_stream("libx264", rate=fps)
            stream.width, stream.height, stream.pix_fmt = w - w % 2, h - h % 2, "yuv420p"
            for frame in frames:
                container.mux(stream.encode(av.VideoFrame.from_ndarray(frame[: h - h % 2, : w - w % 2],
                                                                        format="rgb24")))
            container.mux(stream.encode())
    except Exception:  # noqa: BLE001 - fall back to OpenCV when PyAV/libx264 is unavailable
        import cv2

        writer = cv2.VideoWriter(str(output_mp4), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        for frame in frames:
            writer.write(frame[..., ::-1])
        writer.release()
    return output_mp4


def render_demo_video(task_name: str, output_mp4: str | Path, seed: int = 0, width: int = 480, height: int = 360,
                      camera: str = "scene") -> Path:
    """Run the scripted demonstrator of ``task_name`` (distribution D, ``seed``) and save it as an mp4 at the
    control rate; returns the path. Prints whether the demo succeeded."""
    env = make_task(task_name, cameras=())
    try:
        env.reset(seed, "source")
        demo = env.make_demonstrator(seed)
        frames = [env.render(camera, width=width, height=height)]
        while (action := demo(env)) is not None:
            env.step(action)
            frames.append(env.render(camera, width=width, height=height))
        print(f"{task_name} seed {seed}: {len(frames) - 1} steps, success={env.is_success()}")
        return write_video(frames, output_mp4, env.fps)
    finally:
        env.close()
