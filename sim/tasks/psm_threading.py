"""``psm_threading``: a dVRK PSM grasps a thread near its tip and passes it through a ring on a post.

Scene: a 40 mm thread (:class:`~softmimicgen.sim.objects.thread.Thread`, 21 vertices, 0.5 mm radius, vertex 0 = the
tip) lying on the table, its tip pointing at a rigid ring (:class:`~softmimicgen.sim.objects.thread.Ring`: 8 mm hole,
0.6 mm tube, centre 7 mm above the table, axis horizontal) 15 mm away; the PSM's remote centre of motion 12 cm above
(0.45, 0) m. The forceps grasp vertex 4 (8 mm from the tip), lift it to the ring's height, roll the jaws so that the
held lead points along the ring axis, move to 26 mm before the ring plane on the axis, pull straight along the axis
until the jaws are 3 mm before the plane (the jaws stay out of the ring; the lead passes through), and hold.

Grasp (``attach`` mode): attach-on-close of the nearest thread vertex within 4 mm (the open jaws span ~+-5 mm at the
tips), as in :mod:`softmimicgen.sim.tasks.psm_tissue`, plus a **clamp**: the same step, the vertex's neighbour towards
the tip is also tied to the jaws at its current place (a second ``connect`` equality per vertex, added in
:meth:`PsmThreadingTask.customize_spec`, its anchor in the saved state). Closed forceps hold a thread segment across
their 2.4 mm width, which fixes the thread's direction in the jaws; a single point attachment would let the thread
swivel freely about the grasp point (the lead then trailed 40-70 deg off the axis after the pull, 69% generation
success).

Millimetre-scale settings as ``psm_tissue`` (2 ms timestep, ``discrete`` integrator, Newton, 4 ms contact ``solref``);
the thread's 0.5 mm radius vs. < 0.06 mm of motion per physics step at the demo's speeds (no tunnelling through the
0.6 mm tube); ring contacts ``solref`` 4 ms; thread contacts ``solimp`` (0.95, 0.99, 0.1 mm). Measured over the
scripted demo: deepest thread-table penetration 0.29 mm while the thread is dragged (soft contact at the stiffest
time constant MuJoCo allows at 2 ms, two timesteps; the table is a half-space, so nothing can tunnel), no contact
between the thread and the ring tube (it passes the hole's centre within ~1 mm), the thread at rest after the settle
moves < 1 um per control step.

Distributions:

* ``"source"`` (D): ring at (0.45, 0.012) m +-1 mm, axis along world +y +-3 deg; the thread straight, its tip 15 mm
  before the ring centre on the axis +-1 mm, heading +-3 deg.
* ``"target"`` (D'): ring +-1 cm, axis +-20 deg; thread tip +-1 cm around its nominal place (relative to the
  nominal ring), heading +-30 deg, bent: the thread is laid turning gradually by 20-60 deg (random sign) from tip
  to tail and keeps most of the bend through the 0.2 s settle (table friction vs. its low bending stiffness).

Subtasks: ``grasp_thread`` (thread, non-rigid), ``lift_thread`` (thread, non-rigid; ends when the held vertex is 5 mm
above the table, so the lift happens where the thread is), ``pass_through_ring`` (ring, rigid transform).

Success (held at the final step): the thread passes through the ring - walking from the tip, the thread polyline
crosses the ring's plane at a point less than ``hole_margin`` (default: inner radius 4 mm) from the ring axis - and
the tip is past the plane by at least ``tip_margin`` (default 2 mm). Failures: ``not_through`` (no crossing, or
the tip not past), ``missed_hole`` (the crossing is outside the hole), ``thread_off_table`` (a vertex above 3 cm or
not finite).
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..controllers.waypoints import Segment, down_pose
from ..objects.thread import Ring, RingConfig, Thread
from ..registry import register_task
from ..robots.base import RobotDescription
from ..robots.psm import psm_robot
from ..spec import SubtaskSpec, TaskSpec
from ..task import ComposedTaskEnv
from .psm_tissue import PSM_IK_SETTINGS, RCM, grasp_yaw, set_closeup_camera, stiffen_attach

RING_XY = np.array([0.45, 0.012])
RING_YAW = np.pi / 2  # ring axis along world +y
TIP_DISTANCE = 0.015  # nominal tip distance before the ring centre, metres
GRASP_VERTEX = 4
#: the held vertex above this height (metres) ends the lift subtask
LIFTED_HEIGHT = 0.005


@register_task("psm_threading")
class PsmThreadingTask(ComposedTaskEnv):
    """Threading with one PSM. Objects: ``"thread"`` (21 nodes, 0 = tip, soft), ``"ring"`` (19 nodes, rigid)."""

    name = "psm_threading"
    integrator = "discrete"
    default_grasp_mode = "attach"
    max_episode_steps = 170
    settle_steps = 100
    home_noise = 0.003
    ik_settings = PSM_IK_SETTINGS
    task_spec = TaskSpec(arms={"arm": (
        SubtaskSpec(name="grasp_thread", object_ref="thread", term_signal="grasped", term_offset_range=(2, 4),
                    num_interpolation_steps=8, action_noise=0.0002, soft=True),
        SubtaskSpec(name="lift_thread", object_ref="thread", term_signal="lifted", term_offset_range=(1, 3),
                    num_interpolation_steps=4, action_noise=0.0002, soft=True),
        SubtaskSpec(name="pass_through_ring", object_ref="ring", term_signal=None, num_interpolation_steps=10,
                    action_noise=0.0002, soft=False),
    )})

    def __init__(self, tip_margin: float = 0.002, hole_margin: float | None = None, ring: RingConfig | None = None,
                 target_translation: float = 0.01, thread_yaw_deg: float = 30.0, ring_yaw_deg: float = 20.0,
                 bend_deg: tuple[float, float] = (20.0, 60.0), **kwargs) -> None:
        """Args: success margins (metres; ``hole_margin`` defaults to the ring's inner radius), ring parameters,
        D' ranges (metres, degrees); other kwargs go to :class:`ComposedTaskEnv` (``attach_radius`` 4 mm here)."""
        self._ring_config = ring or RingConfig()
        self.tip_margin = float(tip_margin)
        self.hole_margin = float(hole_margin if hole_margin is not None else self._ring_config.inner_radius)
        self.target_translation = float(target_translation)
        self.thread_yaw = np.deg2rad(thread_yaw_deg)
        self.ring_yaw = np.deg2rad(ring_yaw_deg)
        self.bend_range = tuple(np.deg2rad(bend_deg))
        kwargs.setdefault("attach_radius", 0.004)
        super().__init__(**kwargs)
        self.thread: Thread = self._objects["thread"]
        self.ring: Ring = self._objects["ring"]
        if self.grasp_mode == "attach":
            self._bind_clamp()
        else:
            self._clamp, self._clamp_eq = -1, np.zeros(0, dtype=int)

    def build_robots(self) -> list[RobotDescription]:
        return [psm_robot(mount_pos=RCM)]

    def build_objects(self) -> list:
        return [Thread("thread"), Ring("ring", self._ring_config)]

    def attach_candidates(self) -> tuple[list[str], list[str]]:
        """Only thread vertices (the ring is fixed)."""
        names = self._objects["thread"].grasp_targets()
        return names, ["connect"] * len(names)

    def customize_spec(self, spec: mujoco.MjSpec) -> None:
        set_closeup_camera(spec, eye=(0.485, 0.05, 0.03), target=(0.448, 0.004, 0.005))
        stiffen_attach(spec)
        if self.grasp_mode == "attach":
            hand = self.robots[0].name_of(self.robots[0].end_effectors[0].hand_body)
            for name in self._objects["thread"].grasp_targets():
                eq = spec.add_equality(name=f"clamp_{name}", type=mujoco.mjtEq.mjEQ_CONNECT,
                                       objtype=mujoco.mjtObj.mjOBJ_BODY, name1=name, name2=hand, active=False)
                eq.solref = [0.004, 1.0]
                eq.solimp = [0.95, 0.99, 0.001, 0.5, 2.0]

    # --- the forceps clamp: a second point of the thread held, so the jaws fix the thread's direction ------------
    def _bind_clamp(self) -> None:
        m = self.model
        names = self.thread.grasp_targets()
        self._clamp_eq = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"clamp_{n}") for n in names])
        self._clamp_body = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in names])
        self._clamp = -1  # clamped vertex index, -1 = none

    def _clamp_release(self) -> None:
        if self._clamp >= 0:
            self.data.eq_active[self._clamp_eq[self._clamp]] = 0
        self._clamp = -1

    def _clamp_update(self) -> None:
        """After a step: when the attach grasp holds vertex k, also tie its neighbour towards the tip (k-1; k+1 for
        the tip) to the hand at its current place; release both together."""
        if self.eefs["arm"].attach is None:
            return
        k = self._attached_index()
        if k is None:
            self._clamp_release()
            return
        if self._clamp >= 0:
            return
        j = k - 1 if k > 0 else k + 1
        d, m = self.data, self.model
        hand = self.eefs["arm"].hand_body
        eq = self._clamp_eq[j]
        m.eq_data[eq, 0:3] = 0.0
        m.eq_data[eq, 3:6] = d.xmat[hand].reshape(3, 3).T @ (d.xpos[self._clamp_body[j]] - d.xpos[hand])
        d.eq_active[eq] = 1
        self._clamp = j

    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        obs = super().step(action)
        self._clamp_update()
        return obs

    def get_state(self) -> np.ndarray:
        anchor = self.model.eq_data[self._clamp_eq[self._clamp], 3:6] if self._clamp >= 0 else np.zeros(3)
        return np.concatenate([super().get_state(), [self._clamp], anchor])

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=float)
        self._clamp = int(state[-4])
        if self._clamp >= 0:
            self.model.eq_data[self._clamp_eq[self._clamp], 0:3] = 0.0
            self.model.eq_data[self._clamp_eq[self._clamp], 3:6] = state[-3:]
        super().set_state(state[:-4])  # restores eq_active (part of the MuJoCo state) and runs mj_forward

    # --- scene distribution -----------------------------------------------------------------------------------------
    def reset_objects(self, rng: np.random.Generator, distribution: str) -> None:
        thread, ring = self._objects["thread"], self._objects["ring"]
        self._clamp = -1  # mj_resetData has deactivated the clamp equality
        nominal_axis = np.array([np.cos(RING_YAW), np.sin(RING_YAW)])
        tip0 = RING_XY - TIP_DISTANCE * nominal_axis
        if distribution == "source":
            ring_xy = RING_XY + rng.uniform(-0.001, 0.001, 2)
            ring_yaw = RING_YAW + rng.uniform(-np.deg2rad(3), np.deg2rad(3))
            tip = tip0 + rng.uniform(-0.001, 0.001, 2)
            heading = RING_YAW + rng.uniform(-np.deg2rad(3), np.deg2rad(3))
            turn = 0.0
        else:
            ring_xy = RING_XY + rng.uniform(-self.target_translation, self.target_translation, 2)
            ring_yaw = RING_YAW + rng.uniform(-self.ring_yaw, self.ring_yaw)
            tip = tip0 + rng.uniform(-self.target_translation, self.target_translation, 2)
            heading = RING_YAW + rng.uniform(-self.thread_yaw, self.thread_yaw)
            turn = rng.choice([-1.0, 1.0]) * rng.uniform(*self.bend_range)
        ring.set_pose(self.data, ring_xy, ring_yaw)
        n = thread.num_vertices
        # the thread runs from the tip backwards (heading + pi), turning gradually by ``turn``
        headings = heading + np.pi + turn * (np.arange(n - 1) + 0.5) / (n - 1)
        thread.set_vertices(self.data, thread.polyline(tip, headings))

    # --- task -------------------------------------------------------------------------------------------------------
    def _attached_index(self) -> int | None:
        body = self.attached_body()
        if body is None or not body.startswith("thread_"):
            return None
        return int(body.rsplit("_", 1)[1])

    def _grasped(self) -> bool:
        if self.eefs["arm"].attach is not None:
            return self._attached_index() is not None
        return all(self.finger_flex_contacts(self.thread.flex_id)) and self.gripper() > 0.5

    def threading(self) -> tuple[float | None, float]:
        """(radial distance of the thread's first plane crossing from the ring axis or None, tip distance past the
        ring plane), metres."""
        return self.ring.crossing(self.data, self.thread.nodes(self.data))

    def subtask_signals(self) -> dict[str, bool]:
        k = self._attached_index()
        lifted = k is not None and self.thread.nodes(self.data)[k, 2] > LIFTED_HEIGHT
        return {"grasped": self._grasped(), "lifted": bool(lifted), "through": self.failure_reason() is None}

    def is_success(self) -> bool:
        return self.failure_reason() is None

    def failure_reason(self) -> str | None:
        nodes = self.thread.nodes(self.data)
        if not np.all(np.isfinite(nodes)) or nodes[:, 2].max() > 0.03:
            return "thread_off_table"
        radial, tip_past = self.threading()
        if radial is None or tip_past < self.tip_margin:
            return "not_through"
        if radial >= self.hole_margin:
            return "missed_hole"
        return None

    def metadata(self) -> dict:
        meta = super().metadata()
        c, r = self.thread.config, self.ring.config
        meta.update({"tip_margin": self.tip_margin, "hole_margin": self.hole_margin,
                     "target_translation": self.target_translation,
                     "thread_yaw_deg": float(np.rad2deg(self.thread_yaw)),
                     "ring_yaw_deg": float(np.rad2deg(self.ring_yaw)),
                     "bend_deg": [float(v) for v in np.rad2deg(self.bend_range)],
                     "thread": {"num_vertices": c.num_vertices, "length": c.length, "radius": c.radius,
                                "mass": c.mass, "young": c.young},
                     "ring": {"inner_radius": r.inner_radius, "tube_radius": r.tube_radius, "height": r.height},
                     "grasp_vertex": GRASP_VERTEX})
        return meta

    # --- scripted demonstrator --------------------------------------------------------------------------------------
    def make_demonstrator(self, seed: int = 0):
        """Grasp vertex 4 across the thread, lift to the ring height, go to 26 mm before the ring on its axis, pull
        along the axis until the jaws are 3 mm before the ring plane, hold."""
        rng = np.random.default_rng(seed)
        p = self.thread.nodes(self.data)[GRASP_VERTEX]
        t = self.thread.tangent(self.data, GRASP_VERTEX)
        yaw = grasp_yaw(np.arctan2(t[1], t[0])) + rng.uniform(-0.03, 0.03)
        ring = self.ring.pose(self.data)
        axis, center = ring[:3, 0], ring[:3, 3]
        # roll the jaws by the angle from the thread to the ring axis: the clamped lead turns onto the axis
        turn = (np.arctan2(axis[1], axis[0]) - np.arctan2(t[1], t[0]) + np.pi) % (2 * np.pi) - np.pi
        ring_yaw = yaw + turn
        z = center[2] - 0.0005
        start = center - 0.026 * axis
        stop = center - 0.003 * axis
        at = lambda xy, zz, w: down_pose(np.array([xy[0], xy[1], zz]), w)  # noqa: E731
        segs = [Segment(at(p, p[2] + 0.012, yaw), 0.0, 22), Segment(at(p, p[2] + 0.0005, yaw), 0.0, 14),
                Segment(at(p, p[2] + 0.0005, yaw), 1.0, 6), Segment(at(p, z, yaw), 1.0, 12),
                Segment(at(start, z, ring_yaw), 1.0, 18), Segment(at(stop, z, ring_yaw), 1.0, 34),
                Segment(at(stop, z, ring_yaw), 1.0, 14)]
        return self.waypoint_script(segs)
