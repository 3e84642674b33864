"""Cameras: a fixed scene camera, the wrist camera (added by the robot), and an offscreen renderer rig.

Images are RGB uint8 (H, W, 3); depth is float32 metres (H, W); segmentation gives MuJoCo (object id, object type)
per pixel. :func:`depth_to_points` back-projects depth into world points (the camera looks along its -z axis).
"""

from __future__ import annotations

import mujoco
import numpy as np

SCENE_CAMERA = "scene"


def look_at_quat(eye: np.ndarray, target: np.ndarray, up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera orientation (wxyz quaternion, world) looking from ``eye`` at ``target`` (metres), ``up`` world."""
    return view_quat(np.asarray(target, float) - np.asarray(eye, float), up)


def view_quat(view: np.ndarray, up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Orientation (wxyz quaternion, parent frame) of a MuJoCo camera whose view (its -z axis) points along
    ``view`` with ``up`` roughly up in the image."""
    up = np.asarray(up, float)
    z = -np.asarray(view, float)
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.stack([x, y, z], axis=1).ravel())
    return quat


def add_scene_camera(spec: mujoco.MjSpec, eye=(1.25, 0.0, 0.75), target=(0.5, 0.0, 0.05), fovy: float = 45.0,
                     name: str = SCENE_CAMERA) -> None:
    """Add the fixed scene camera (world metres, fovy degrees) in front of the robot, looking back at the table."""
    spec.worldbody.add_camera(name=name, pos=list(eye), quat=list(look_at_quat(np.array(eye), np.array(target))),
                              fovy=fovy)


def aim_camera(spec: mujoco.MjSpec, eye, target, fovy: float, name: str = SCENE_CAMERA) -> None:
    """Move an existing camera ``name`` of ``spec`` to ``eye`` looking at ``target`` (world, metres; fovy degrees)."""
    cam = spec.camera(name)
    cam.pos = list(eye)
    cam.quat = list(look_at_quat(np.array(eye), np.array(target)))
    cam.fovy = fovy


class CameraRig:
    """Offscreen renderers for a list of cameras at one resolution.

    Args:
        model: compiled scene.
        cameras: camera names.
        height, width: image size, pixels.
        geom_groups: geom groups drawn (the Panda's visual meshes are group 2, collision meshes group 3; flexes and
            objects group 0; table group 0/1).
        samples: offscreen multisampling (MSAA) samples; 0 renders ~2.3x faster on the CPU renderer (aliased edges).
    """

    def __init__(self, model: mujoco.MjModel, cameras: tuple[str, ...], height: int = 84, width: int = 84,
                 geom_groups: tuple[int, ...] = (0, 1, 2), samples: int = 4) -> None:
        self.model = model
        self.samples = samples
        self.cameras = tuple(cameras)
        self.height, self.width = height, width
        for cam in self.cameras:
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, cam) < 0:
                raise ValueError(f"camera {cam!r} not in the model")
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = 0
        for g in geom_groups:
            self.option.geomgroup[g] = 1
        self.option.flexgroup[:] = 1
        self._renderer: mujoco.Renderer | None = None
        self._extra: dict[tuple[int, int], mujoco.Renderer] = {}

    def _make(self, height: int, width: int) -> mujoco.Renderer:
        """A renderer whose framebuffer has the image size (cheaper) and ``samples`` MSAA samples."""
        vis, quality = self.model.vis.global_, self.model.vis.quality
        saved = (vis.offwidth, vis.offheight, quality.offsamples)
        vis.offwidth, vis.offheight, quality.offsamples = width, height, self.samples
        try:
            return mujoco.Renderer(self.model, height, width)
        finally:
            vis.offwidth, vis.offheight, quality.offsamples = saved

    @property
    def renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            self._renderer = self._make(self.height, self.width)
        return self._renderer

    def _get(self, height: int, width: int) -> mujoco.Renderer:
        if (height, width) == (self.height, self.width):
            return self.renderer
        if (height, width) not in self._extra:
            self._extra[(height, width)] = self._make(height, width)
        return self._extra[(height, width)]

    def rgb(self, data: mujoco.MjData, camera: str, height: int | None = None, width: int | None = None,
            option: mujoco.MjvOption | None = None) -> np.ndarray:
        r = self._get(height or self.height, width or self.width)
        r.update_scene(data, camera=camera, scene_option=option or self.option)
        return r.render().copy()

    def depth(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        r = self.renderer
        r.enable_depth_rendering()
        try:
            r.update_scene(data, camera=camera, scene_option=self.option)
            return r.render().astype(np.float32)
        finally:
            r.disable_depth_rendering()

    def segmentation(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        """(H, W, 2) int32: object id and ``mjtObj`` type per pixel (-1 for background)."""
        r = self.renderer
        r.enable_segmentation_rendering()
        try:
            r.update_scene(data, camera=camera, scene_option=self.option)
            return r.render().copy()
        finally:
            r.disable_segmentation_rendering()

    def close(self) -> None:
        for r in [self._renderer, *self._extra.values()]:
            if r is not None:
                r.close()
        self._renderer = None
        self._extra = {}


def depth_to_points(model: mujoco.MjModel, data: mujoco.MjData, camera: str, depth: np.ndarray,
                    mask: np.ndarray | None = None) -> np.ndarray:
    """Back-project a depth image (metres) of ``camera`` into world points (M,3); ``mask`` selects pixels."""
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    h, w = depth.shape
    fovy = np.deg2rad(model.cam_fovy[cam])
    f = 0.5 * h / np.tan(fovy / 2)
    v, u = np.nonzero(mask if mask is not None else np.ones_like(depth, dtype=bool))
    z = depth[v, u]
    x = (u + 0.5 - w / 2) / f * z
    y = -(v + 0.5 - h / 2) / f * z
    pts_cam = np.stack([x, y, -z], axis=1)  # camera looks along -z, y up
    rot = data.cam_xmat[cam].reshape(3, 3)
    return pts_cam @ rot.T + data.cam_xpos[cam]
