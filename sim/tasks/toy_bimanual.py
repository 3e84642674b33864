"""``toy_bimanual``: a MuJoCo-free two-arm task (point grippers, a rigid box, a deformable 3x3 cloth) that exercises
the generator's constraints between arms in seconds.

Scene (world frame, metres, z up, table at z = 0): a square cloth of 3 x 3 nodes (spacing 0.1 m x scale) lies flat
around ``(0.5, 0)``; a rigid box (half size 2 cm) sits on it near the right arm's side. The two arms ``"left"``
(starting at y = +0.25) and ``"right"`` (y = -0.25) are kinematic points: each step the end effector moves to the
commanded absolute position, at most 5 cm (orientation is ignored). Command: one gripper value per arm, 0 open .. 1
closed (>= 0.5 closes).

Grasping: on a close command (open -> closed) within 2.5 cm of the box centre (right arm only) the box is attached;
otherwise within 2.5 cm of a cloth node that node is attached. Attached things follow the end effector; an open
command releases. Non-grasped cloth nodes stay where they are (the cloth deforms).

Task: the right arm moves the box off the cloth (``move_box``), then grasps the cloth's near-right corner; the left arm
grasps the near-left corner, but only once the box is off the cloth (a close on the cloth while the box is still on
it counts as ``box_in_the_way``); then both lift their corners together by 12 cm. If the two grasped corners' distance
leaves 10 % of its rest length the cloth is ``torn``.

Success (held at the final step): box released and off the cloth (its centre at least 3 cm outside the cloth's square
in the cloth frame), both corners held and at least 8 cm above the table, not torn, no ``box_in_the_way``.

Spec: ``Sequential(right/move_box -> left/grasp_corner)`` and ``Coordination(left/lift <-> right/lift,
"transform")``. D: cloth at (0.5, 0) +- 1 cm, yaw +- 2 deg, scale 1, box on it +- 5 mm, yaw +- 5 deg. D': cloth
+- 5 cm, yaw +- 20 deg, scale 0.85-1.15, nodes displaced in the plane (smooth shear +- 10 % and +- 3 mm noise), box
+- 2 cm on the cloth, yaw +- 30 deg.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from ..base import TaskEnv, matrix_from_rot6d, rot6d_from_matrix
from ..registry import register_task
from ..spec import Coordination, Sequential, SubtaskSpec, TaskSpec

ARMS = ("left", "right")
CORNERS = {"left": 2, "right": 0}  # grid index r * 3 + c of each arm's corner (row 0 is the near row)
BOX_HALF = 0.02  # m
NODE_SPACING = 0.1  # m at scale 1
GRASP_RADIUS = 0.025  # m
MAX_STEP = 0.05  # m per control step
LIFT = 0.12  # m
LIFT_STEPS = 10
CARRY = np.array([0.0, -0.25, 0.0])  # box displacement of the scripted demo, m (world)
TEAR_TOLERANCE = 0.10  # relative change of the grasped corners' distance
_BOX = -2  # "attached to the box" marker (cloth nodes are >= 0, nothing is -1)


def _rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@register_task("toy_bimanual")
class ToyBimanualTask(TaskEnv):
    """Two point grippers: move a box off a cloth, then lift the cloth by two corners together (see module doc).

    Features: ``observation.state`` (8: per arm eef position (m, world) and gripper), ``observation.environment_state``
    (30: box position, then the 9 cloth nodes, m), optionally ``observation.images.top``, ``action`` (20: per arm
    position (3), rotation 6D (6), gripper (1)).
    """

    name = "toy_bimanual"
    fps = 10
    arms = ARMS
    objects = ("box", "cloth")
    max_episode_steps = 200
    task_spec = TaskSpec(
        arms={
            "left": (
                SubtaskSpec(name="grasp_corner", object_ref="cloth", term_signal="left_grasped",
                            num_interpolation_steps=4),
                SubtaskSpec(name="lift", object_ref="cloth", num_interpolation_steps=2),
            ),
            "right": (
                SubtaskSpec(name="move_box", object_ref="box", term_signal="box_placed", term_offset_range=(0, 2),
                            num_interpolation_steps=4, soft=False),
                SubtaskSpec(name="grasp_corner", object_ref="cloth", term_signal="right_grasped",
                            num_interpolation_steps=4),
                SubtaskSpec(name="lift", object_ref="cloth", num_interpolation_steps=2),
            ),
        },
        constraints=(
            Sequential(("right", 0), ("left", 0), min_time_diff=-1),
            Coordination(("left", 1), ("right", 2), scheme="transform"),
        ),
    )

    def __init__(self, cameras: tuple[str, ...] = (), image_size: int | tuple[int, int] = 32) -> None:
        """``image_size``: square image side in pixels (an ``(h, w)`` pair uses h)."""
        self.cameras = tuple(cameras)
        self.image_size = int(image_size[0] if isinstance(image_size, tuple | list) else image_size)
        self._eef = {arm: np.zeros(3) for arm in ARMS}
        self._grip = dict.fromkeys(ARMS, 0.0)
        self._held = dict.fromkeys(ARMS, -1)  # -1 nothing, _BOX, or a cloth node index
        self._hold_offset = {arm: np.zeros(3) for arm in ARMS}  # held thing - eef at the grasp (m)
        self._box = np.zeros(3)
        self._box_yaw = 0.0
        self._nodes = np.zeros((9, 3))
        self._cloth_pose = np.eye(4)
        self._half = NODE_SPACING  # half side of the cloth square (m)
        self._rest = 2 * NODE_SPACING  # rest distance of the two corners (m)
        self._torn = False
        self._box_in_the_way = False

    # --- episode ---------------------------------------------------------------------------------------------
    def reset(self, seed: int, distribution: str = "source") -> dict[str, np.ndarray]:
        if distribution not in ("source", "target"):
            raise ValueError(f"distribution must be 'source' or 'target', got {distribution!r}")
        rng = np.random.default_rng(seed)
        wide = distribution == "target"
        centre = np.array([0.5, 0.0, 0.002]) + np.r_[rng.uniform(-1, 1, 2) * (0.05 if wide else 0.01), 0.0]
        yaw = rng.uniform(-1, 1) * np.deg2rad(20 if wide else 2)
        scale = rng.uniform(0.85, 1.15) if wide else 1.0
        grid = np.array([[(r - 1) * NODE_SPACING, (c - 1) * NODE_SPACING, 0.0] for r in range(3) for c in range(3)])
        grid *= scale
        if wide:  # smooth in-plane shear plus a little noise: the cloth is not a rigid copy of the source one
            shear = np.eye(3)
            shear[:2, :2] += rng.uniform(-0.1, 0.1, (2, 2))
            grid = grid @ shear.T + np.c_[rng.uniform(-0.003, 0.003, (9, 2)), np.zeros(9)]
        rot = _rz(yaw)
        self._nodes = centre + grid @ rot.T
        self._cloth_pose = np.eye(4)
        self._cloth_pose[:3, :3], self._cloth_pose[:3, 3] = rot, centre
        self._half = NODE_SPACING * scale
        self._rest = float(np.linalg.norm(self._nodes[CORNERS["left"]] - self._nodes[CORNERS["right"]]))
        rel = np.array([0.0, -0.04, 0.0]) + np.r_[rng.uniform(-1, 1, 2) * (0.02 if wide else 0.005), 0.0]
        self._box = centre + rot @ rel + np.array([0.0, 0.0, BOX_HALF])
        self._box_yaw = yaw + rng.uniform(-1, 1) * np.deg2rad(30 if wide else 5)
        self._eef = {"left": np.array([0.35, 0.25, 0.15]), "right": np.array([0.35, -0.25, 0.15])}
        for arm in ARMS:
            self._eef[arm] = self._eef[arm] + rng.uniform(-0.005, 0.005, 3)
        self._grip = dict.fromkeys(ARMS, 0.0)
        self._held = dict.fromkeys(ARMS, -1)
        self._hold_offset = {arm: np.zeros(3) for arm in ARMS}
        self._torn = self._box_in_the_way = False
        return self.observation()

    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        targets, grippers = self.action_to_target(action)
        for arm in ARMS:
            delta = targets[arm][:3, 3] - self._eef[arm]
            norm = float(np.linalg.norm(delta))
            self._eef[arm] = self._eef[arm] + (delta if norm <= MAX_STEP else delta * (MAX_STEP / norm))
            closing = grippers[arm] >= 0.5 > self._grip[arm]
            self._grip[arm] = float(np.clip(grippers[arm], 0.0, 1.0))
            if self._grip[arm] < 0.5:
                self._held[arm] = -1
            elif closing:
                self._grasp(arm)
            held = self._held[arm]
            if held == _BOX:
                self._box = self._eef[arm] + self._hold_offset[arm]
            elif held >= 0:
                self._nodes[held] = self._eef[arm] + self._hold_offset[arm]
        if all(self._held[a] == CORNERS[a] for a in ARMS):
            dist = float(np.linalg.norm(self._nodes[CORNERS["left"]] - self._nodes[CORNERS["right"]]))
            self._torn |= abs(dist / self._rest - 1.0) > TEAR_TOLERANCE
        return self.observation()

    def _grasp(self, arm: str) -> None:
        p = self._eef[arm]
        if arm == "right" and np.linalg.norm(self._box - p) < GRASP_RADIUS and _BOX not in self._held.values():
            self._held[arm], self._hold_offset[arm] = _BOX, self._box - p
            return
        dists = np.linalg.norm(self._nodes - p, axis=1)
        taken = {v for a, v in self._held.items() if a != arm}
        for i in np.argsort(dists):
            if dists[i] >= GRASP_RADIUS:
                break
            if int(i) not in taken:
                self._held[arm], self._hold_offset[arm] = int(i), self._nodes[i] - p
                if self._box_on_cloth():
                    self._box_in_the_way = True
                return

    def _box_on_cloth(self) -> bool:
        local = self._cloth_pose[:3, :3].T @ (self._box - self._cloth_pose[:3, 3])
        return bool(np.max(np.abs(local[:2])) < self._half + 0.03)

    def observation(self) -> dict[str, np.ndarray]:
        state = np.concatenate([np.r_[self._eef[a], self._grip[a]] for a in ARMS])
        obs = {
            "observation.state": state.astype(np.float32),
            "observation.environment_state": np.concatenate([self._box, self._nodes.reshape(-1)]).astype(np.float32),
        }
        for cam in self.cameras:
            obs[f"observation.images.{cam}"] = self.render(cam, self.image_size, self.image_size)
        return obs

    @property
    def features(self) -> dict[str, dict[str, Any]]:
        pose_names = ["x", "y", "z", "r0", "r1", "r2", "r3", "r4", "r5", "gripper"]
        feats: dict[str, dict[str, Any]] = {
            "observation.state": {"dtype": "float32", "shape": (8,),
                                  "names": [f"{a}.{n}" for a in ARMS for n in ("x", "y", "z", "gripper")]},
            "observation.environment_state": {
                "dtype": "float32", "shape": (30,),
                "names": ["box.x", "box.y", "box.z"] + [f"cloth.{i}.{c}" for i in range(9) for c in "xyz"]},
            "action": {"dtype": "float32", "shape": (20,), "names": [f"{a}.{n}" for a in ARMS for n in pose_names]},
        }
        for cam in self.cameras:
            feats[f"observation.images.{cam}"] = {"dtype": "image", "shape": (self.image_size, self.image_size, 3),
                                                  "names": ["height", "width", "channels"]}
        return feats

    # --- robot -----------------------------------------------------------------------------------------------
    def eef_pose(self, arm: str) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, 3] = self._eef[arm]
        return pose

    def grasp_offset(self, arm: str) -> np.ndarray:
        return np.zeros(3)

    def gripper(self, arm: str) -> float:
        return self._grip[arm]

    def target_to_action(self, targets: dict[str, np.ndarray], grippers: dict[str, Any]) -> np.ndarray:
        parts = [np.r_[targets[a][:3, 3], rot6d_from_matrix(targets[a][:3, :3]), float(np.ravel(grippers[a])[0])]
                 for a in ARMS]
        return np.concatenate(parts).astype(np.float32)

    def action_to_target(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        action = np.asarray(action, float)
        targets, grippers = {}, {}
        for k, arm in enumerate(ARMS):
            a = action[10 * k: 10 * (k + 1)]
            pose = np.eye(4)
            pose[:3, :3], pose[:3, 3] = matrix_from_rot6d(a[3:9]), a[:3]
            targets[arm], grippers[arm] = pose, float(a[9])
        return targets, grippers

    def is_grasping(self, arm: str) -> bool | None:
        return self._held[arm] != -1

    # --- objects ---------------------------------------------------------------------------------------------
    def object_nodes(self, name: str) -> np.ndarray:
        if name == "cloth":
            return self._nodes.copy()
        if name == "box":
            corners = np.array([[sx * BOX_HALF, sy * BOX_HALF, BOX_HALF] for sx in (-1, 1) for sy in (-1, 1)])
            return self._box + np.vstack([corners, np.zeros(3)]) @ _rz(self._box_yaw).T
        raise ValueError(f"unknown object {name!r}; objects are {self.objects}")

    def object_pose(self, name: str) -> np.ndarray:
        """The box's frame (centre, yaw); for the cloth a frame fitted to its nodes (centroid, x along the near row)."""
        pose = np.eye(4)
        if name == "box":
            pose[:3, :3], pose[:3, 3] = _rz(self._box_yaw), self._box
            return pose
        if name == "cloth":
            x = self._nodes[2] - self._nodes[0]
            yaw = float(np.arctan2(x[1], x[0])) - np.pi / 2
            pose[:3, :3], pose[:3, 3] = _rz(yaw), self._nodes.mean(axis=0)
            return pose
        raise ValueError(f"unknown object {name!r}; objects are {self.objects}")

    # --- task ------------------------------------------------------------------------------------------------
    def subtask_signals(self) -> dict[str, bool]:
        return {
            "box_placed": self._held["right"] != _BOX and not self._box_on_cloth(),
            "left_grasped": self._held["left"] == CORNERS["left"],
            "right_grasped": self._held["right"] == CORNERS["right"],
        }

    def failure_reason(self) -> str | None:
        if self._box_in_the_way:
            return "box_in_the_way"
        if self._torn:
            return "torn"
        if self._box_on_cloth() or _BOX in self._held.values():
            return "box_not_placed"
        for arm in ARMS:
            if self._held[arm] != CORNERS[arm]:
                return f"{arm}_corner_not_held"
            if self._nodes[CORNERS[arm], 2] < 0.08:
                return f"{arm}_corner_not_lifted"
        return None

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def make_demonstrator(self, seed: int):
        """Scripted demo for D: right moves the box by ``CARRY`` and grasps its corner; left waits for the box to be
        off the cloth, then grasps its corner; both lift together once both hold. Ends 3 steps after the lift."""
        plans = {"left": self._left_plan(), "right": self._right_plan()}
        last = {arm: (self._eef[arm].copy(), 0.0) for arm in ARMS}

        def demo(env: ToyBimanualTask) -> np.ndarray | None:
            done = 0
            for arm in ARMS:
                try:
                    last[arm] = next(plans[arm])
                except StopIteration:
                    done += 1
            if done == len(ARMS):
                return None
            targets = {}
            for arm in ARMS:
                pose = np.eye(4)
                pose[:3, 3] = last[arm][0]
                targets[arm] = pose
            return env.target_to_action(targets, {arm: last[arm][1] for arm in ARMS})

        return demo

    def _moves(self, arm: str, goal: np.ndarray, grip: float,
               speed: float = 0.03) -> Iterator[tuple[np.ndarray, float]]:
        """Straight-line targets from where the arm is to ``goal`` at ``speed`` m per step."""
        start = self._eef[arm].copy()
        n = max(1, int(np.ceil(np.linalg.norm(goal - start) / speed)))
        for k in range(1, n + 1):
            yield start + (goal - start) * (k / n), grip

    def _hold(self, arm: str, grip: float, steps: int) -> Iterator[tuple[np.ndarray, float]]:
        pos = self._eef[arm].copy()
        for _ in range(steps):
            yield pos, grip

    def _corner_grasp(self, arm: str) -> Iterator[tuple[np.ndarray, float]]:
        corner = self._nodes[CORNERS[arm]].copy()
        yield from self._moves(arm, corner + [0.0, 0.0, 0.06], 0.0)
        yield from self._moves(arm, corner, 0.0, speed=0.02)
        yield from self._hold(arm, 1.0, 2)

    def _lift(self, arm: str) -> Iterator[tuple[np.ndarray, float]]:
        while not (self.subtask_signals()["left_grasped"] and self.subtask_signals()["right_grasped"]):
            yield from self._hold(arm, 1.0, 1)
        start = self._eef[arm].copy()
        for k in range(1, LIFT_STEPS + 1):
            yield start + np.array([0.0, 0.0, LIFT * k / LIFT_STEPS]), 1.0
        yield from self._hold(arm, 1.0, 3)

    def _right_plan(self) -> Iterator[tuple[np.ndarray, float]]:
        box = self._box.copy()
        yield from self._moves("right", box + [0.0, 0.0, 0.06], 0.0)
        yield from self._moves("right", box, 0.0, speed=0.02)
        yield from self._hold("right", 1.0, 2)
        yield from self._moves("right", box + [0.0, 0.0, 0.06], 1.0)
        yield from self._moves("right", box + CARRY + [0.0, 0.0, 0.06], 1.0)
        yield from self._moves("right", box + CARRY, 1.0, speed=0.02)
        yield from self._hold("right", 0.0, 2)
        yield from self._moves("right", self._eef["right"] + [0.0, 0.0, 0.05], 0.0)
        yield from self._corner_grasp("right")
        yield from self._lift("right")

    def _left_plan(self) -> Iterator[tuple[np.ndarray, float]]:
        while not self.subtask_signals()["box_placed"]:
            yield from self._hold("left", 0.0, 1)
        yield from self._corner_grasp("left")
        yield from self._lift("left")

    # --- state & rendering -----------------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        parts = [np.r_[self._eef[a], self._grip[a], self._held[a], self._hold_offset[a]] for a in ARMS]
        flags = [self._box_yaw, self._half, self._rest, float(self._torn), float(self._box_in_the_way)]
        return np.concatenate([*parts, self._box, self._nodes.reshape(-1), self._cloth_pose.reshape(-1), flags])

    def set_state(self, state: np.ndarray) -> None:
        s = np.asarray(state, float)
        for k, arm in enumerate(ARMS):
            part = s[8 * k: 8 * (k + 1)]
            self._eef[arm], self._grip[arm] = part[:3].copy(), float(part[3])
            self._held[arm], self._hold_offset[arm] = int(part[4]), part[5:8].copy()
        self._box = s[16:19].copy()
        self._nodes = s[19:46].reshape(9, 3).copy()
        self._cloth_pose = s[46:62].reshape(4, 4).copy()
        self._box_yaw, self._half, self._rest = float(s[62]), float(s[63]), float(s[64])
        self._torn, self._box_in_the_way = bool(s[65]), bool(s[66])

    def render(self, camera: str | None = None, width: int = 480, height: int = 360) -> np.ndarray:
        """Top-down view of the 0.6 m x 0.6 m workspace centred at (0.5, 0): cloth nodes grey, box red, grippers
        green (open) / blue (closed)."""
        img = np.full((height, width, 3), 230, dtype=np.uint8)

        def dot(p: np.ndarray, colour: tuple[int, int, int], r: int) -> None:
            u = int(np.clip((p[1] + 0.3) / 0.6 * (width - 1), 0, width - 1))
            v = int(np.clip((p[0] - 0.2) / 0.6 * (height - 1), 0, height - 1))
            img[max(0, v - r): v + r + 1, max(0, u - r): u + r + 1] = colour

        r = max(1, min(width, height) // 40)
        for node in self._nodes:
            dot(node, (120, 120, 120), r)
        dot(self._box, (220, 30, 30), 2 * r)
        for arm in ARMS:
            dot(self._eef[arm], (30, 160, 30) if self._grip[arm] < 0.5 else (30, 30, 200), r)
        return img
