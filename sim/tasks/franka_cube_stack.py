"""``franka_cube_stack``: pick cube A and place it on cube B (rigid objects).

Cubes are rigid bodies whose registration nodes are 14 points fixed on the body (8 corners + 6 face centres). The
default grasp is a physical friction grasp with the Franka fingers (``grasp_mode="pinch"``); ``"attach"`` welds the
cube to the hand on close instead.

Distributions: ``"source"`` (D): A around (0.50, -0.12), B around (0.55, 0.10), +-1.5 cm, yaw +-10 deg;
``"target"`` (D'): both anywhere in x 0.40-0.65, y -0.22-0.22 m at least 12 cm apart, yaw +-45 deg.

Generation (opt-in; see ``FrankaCubeStackTask.__init__``): ``grasp_end="lift"`` ends the grasp subtask at the top
of the source's lift instead of just after the grasp, so the generated demos no longer drag A along the table to the
B-relative place segment; ``transit="direct"`` (with it) also drops the source's carry, so they go from above A'
straight to above B'.

Demonstrator (opt-in): ``close="creep"`` raises the tool slowly while the fingers close instead of holding it still.

Success: A resting on top of B (centres within 60% of B's half size horizontally, A's bottom on B's top within 1 cm,
A nearly still), A released, and the tool at least 4 cm from A.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..controllers.waypoints import Segment, down_pose
from ..franka_task import FrankaTaskEnv
from ..objects.rigid import Cube, CubeConfig
from ..registry import register_task
from ..spec import SubtaskSpec, TaskSpec


def _grasp_yaw(cube_yaw: float) -> float:
    """Gripper yaw (radians) aligned with a cube face, wrapped into [-45, 45] deg."""
    return (cube_yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4


@register_task("franka_cube_stack")
class FrankaCubeStackTask(FrankaTaskEnv):
    """Cube stacking. Objects: ``"cube_a"`` (picked, 14 nodes), ``"cube_b"`` (base, 14 nodes)."""

    name = "franka_cube_stack"
    integrator = "implicitfast"
    default_grasp_mode = "pinch"
    max_episode_steps = 200
    settle_steps = 50
    task_spec = TaskSpec(arms={"arm": (
        SubtaskSpec(name="grasp_cube_a", object_ref="cube_a", term_signal="grasped", term_offset_range=(2, 5),
                    num_interpolation_steps=8, action_noise=0.005, soft=False),
        SubtaskSpec(name="place_on_cube_b", object_ref="cube_b", term_signal=None, num_interpolation_steps=8,
                    action_noise=0.005, soft=False),
    )})

    #: ``grasp_end="lift"``: the grasp subtask's end, in control steps after the source's ``grasped`` signal rises,
    #: per grasp mode - the top of the scripted demonstrator's lift (pinch: 11 more closing steps + 16 lifting
    #: + ~3 of tracking lag; attach: 3 + 16 + ~3), so the place segment starts with A lifted
    LIFT_TOP_OFFSETS = {"pinch": (27, 30), "attach": (19, 22)}
    #: ``transit="direct"``: source frames of the demonstrator's carry (lift top -> above B) dropped from the place
    #: segment, so generation interpolates from above A' straight to above B'
    CARRY_STEPS = 28
    #: demonstrator, ``close="creep"``: the tool's rise per control step (m; 4 cm/s at 20 Hz) while the fingers
    #: close - 2.4 cm over the 12 pinch steps, 8 mm over the 4 attach steps. 2 mm, not 1: the generated demos' action
    #: noise (5 mm std per axis per step) makes the tool jitter 3.2 mm per step (median) at grasp height, so the creep
    #: should add up to well above that within a 10-frame window; the pinch holds (A rises with the tool from the
    #: first closing step and keeps its offset to the tool through the lift, source seeds 0-4)
    CLOSE_CREEP_STEP = 0.002

    def __init__(self, grasp_end: str = "grasp", transit: str = "source", close: str = "still", **kwargs) -> None:
        """``grasp_end``: where generation ends the ``grasp_cube_a`` subtask in the source demo.

        ``"grasp"`` (default; every number measured before 2026-12-17 15:00 UTC): 2-5 steps after the ``grasped``
        signal rises, with A still on the table. The ``place_on_cube_b`` segment, moved with B's pose, then starts
        at table height at B' + R (A_src - B_src), so every generated demo drags A along the table to that point
        before lifting it (500 of the 500 Table 1 demos, median 26 cm, up to 66 cm).
        ``"lift"``: at the top of the demonstrator's lift (:data:`LIFT_TOP_OFFSETS` steps after the rise): the
        transit to the B-relative segment happens with A in the air - but that transit is still the detour to
        B' + R (A_src - B_src) and back (out and back at the same height), and BC-RNN-GMM learned it worse.
        ``transit``: ``"source"`` (default) keeps the source's carry in the place segment (moved with B);
        ``"direct"`` (needs ``grasp_end="lift"``) drops it (:data:`CARRY_STEPS` frames, ``SubtaskSpec.skip_head``),
        so the generated demo goes from the lift top above A' straight to above B', then lowers and releases.
        Generation only; the scene, the demonstrator and the success check are the same.

        ``close`` (scripted demonstrator only): ``"still"`` (default; every number measured before 2026-12-17 18:00
        UTC) holds the tool motionless at grasp height while the fingers close (12 control steps in pinch, 4 in
        attach); the gripper observation saturates after ~4, so the rest are identical frames whose next target
        (hold or lift) the observations do not tell. ``"creep"`` spends those steps raising the tool at constant
        speed (:data:`CLOSE_CREEP_STEP`, 2 mm per control step: 2.4 cm in pinch; one-step segments), so every frame of
        the close differs from the last; the lift then starts that much higher and still ends at 13 cm, at the same
        step (:data:`LIFT_TOP_OFFSETS` hold for both).
        """
        if grasp_end not in ("grasp", "lift"):
            raise ValueError(f"grasp_end must be 'grasp' or 'lift', got {grasp_end!r}")
        if transit not in ("source", "direct"):
            raise ValueError(f"transit must be 'source' or 'direct', got {transit!r}")
        if transit == "direct" and grasp_end != "lift":
            raise ValueError("transit='direct' needs grasp_end='lift' (the carry starts at the top of the lift)")
        if close not in ("still", "creep"):
            raise ValueError(f"close must be 'still' or 'creep', got {close!r}")
        self.close_mode = close  # not `self.close`: that is the env's close() method
        super().__init__(**kwargs)
        if grasp_end == "lift":
            grasp, place = self.task_spec.arms["arm"]
            grasp = replace(grasp, term_offset_range=self.LIFT_TOP_OFFSETS[self.grasp_mode])
            if transit == "direct":
                place = replace(place, skip_head=self.CARRY_STEPS)
            self.task_spec = replace(self.task_spec, arms={"arm": (grasp, place)})
        self.cube_a: Cube = self._objects["cube_a"]
        self.cube_b: Cube = self._objects["cube_b"]

    def build_objects(self) -> list:
        return [Cube("cube_a", CubeConfig(half_size=0.022, rgba=(0.9, 0.25, 0.2, 1.0))),
                Cube("cube_b", CubeConfig(half_size=0.026, mass=0.15, rgba=(0.2, 0.45, 0.9, 1.0)))]

    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        a, b = self._objects["cube_a"], self._objects["cube_b"]
        if distribution == "source":
            pa = np.array([0.50, -0.12]) + rng.uniform(-0.015, 0.015, 2)
            pb = np.array([0.55, 0.10]) + rng.uniform(-0.015, 0.015, 2)
            ya, yb = rng.uniform(-np.deg2rad(10), np.deg2rad(10), 2)
        else:
            while True:
                pa, pb = rng.uniform([0.40, -0.22], [0.65, 0.22], size=(2, 2))
                if np.linalg.norm(pa - pb) > 0.12:
                    break
            ya, yb = rng.uniform(-np.pi / 4, np.pi / 4, 2)
        a.set_pose(self.data, np.r_[pa, a.config.half_size], ya)
        b.set_pose(self.data, np.r_[pb, b.config.half_size], yb)

    # --- task -------------------------------------------------------------------------------------------------------
    def _grasped(self) -> bool:
        if self.attach is not None:
            return self.attached_body() == "cube_a"
        return all(self.finger_contacts(self.cube_a.geom_id)) and self.gripper() > 0.5

    def _on_top(self) -> bool:
        pa, pb = self.data.xpos[self.cube_a.body_id], self.data.xpos[self.cube_b.body_id]
        ha, hb = self.cube_a.config.half_size, self.cube_b.config.half_size
        return bool(np.linalg.norm(pa[:2] - pb[:2]) < 0.6 * hb and abs(pa[2] - pb[2] - ha - hb) < 0.01)

    def subtask_signals(self) -> dict[str, bool]:
        return {"grasped": self._grasped(), "on_top": self._on_top()}

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def failure_reason(self) -> str | None:
        if not self._on_top():
            return "not_on_cube_b"
        if self._grasped() or self.gripper() > 0.5:
            return "still_grasped"
        if np.linalg.norm(self.data.cvel[self.cube_a.body_id]) > 0.05:
            return "cube_moving"
        if np.linalg.norm(self.eef_pose()[:3, 3] - self.data.xpos[self.cube_a.body_id]) < 0.04:
            return "gripper_not_away"
        return None

    # --- scripted demonstrator --------------------------------------------------------------------------------------
    def make_demonstrator(self, seed: int = 0):
        """Top-down grasp of A aligned with its faces, lift to 13 cm, carry over B, lower onto it, open, retract.

        ``close="creep"``: the close rises :data:`CLOSE_CREEP_STEP` per step instead of holding still."""
        rng = np.random.default_rng(seed)
        pa, pb = self.data.xpos[self.cube_a.body_id].copy(), self.data.xpos[self.cube_b.body_id].copy()
        ra, rb = self.data.xmat[self.cube_a.body_id].reshape(3, 3), self.data.xmat[self.cube_b.body_id].reshape(3, 3)
        ya = _grasp_yaw(np.arctan2(ra[1, 0], ra[0, 0]))
        yb = _grasp_yaw(np.arctan2(rb[1, 0], rb[0, 0]))
        ha, hb = self.cube_a.config.half_size, self.cube_b.config.half_size
        z_grasp = pa[2] + rng.uniform(-0.002, 0.002)
        z_place = pb[2] + hb + ha + 0.006
        z_high = 0.13
        close_steps = 12 if self.grasp_mode == "pinch" else 4
        if self.close_mode == "creep":  # one-step segments: the target rises CLOSE_CREEP_STEP per control step
            close = [Segment(down_pose(np.r_[pa[:2], z_grasp + self.CLOSE_CREEP_STEP * k], ya), 1.0, 1)
                     for k in range(1, close_steps + 1)]
        else:
            close = [Segment(down_pose(np.r_[pa[:2], z_grasp], ya), 1.0, close_steps)]
        segs = [
            Segment(down_pose(np.r_[pa[:2], z_grasp + 0.10], ya), 0.0, 24),
            Segment(down_pose(np.r_[pa[:2], z_grasp], ya), 0.0, 16),
            *close,
            Segment(down_pose(np.r_[pa[:2], z_high], ya), 1.0, 16),
            Segment(down_pose(np.r_[pb[:2], z_high], yb), 1.0, 28),
            Segment(down_pose(np.r_[pb[:2], z_place], yb), 1.0, 16),
            Segment(down_pose(np.r_[pb[:2], z_place], yb), 0.0, 8),
            Segment(down_pose(np.r_[pb[:2], z_place + 0.10], yb), 0.0, 14),
            Segment(down_pose(np.r_[pb[:2], z_place + 0.10], yb), 0.0, 6),
        ]
        return self.waypoint_script(segs)
