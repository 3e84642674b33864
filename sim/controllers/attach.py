"""Attach-on-close grasping (the SoftGym "picker" idea) with MuJoCo equality constraints.

At build time one inactive equality per candidate body is added between that body (``body1``) and the hand
(``body2``): ``connect`` for flex vertex bodies (a point), ``weld`` for rigid bodies (full pose). When the gripper
closes, the candidate whose origin is nearest to the grasp point (the tool site) and within ``radius`` metres is
attached: its equality's ``eq_data`` is set to the current relative pose and the equality is activated. Opening the
gripper releases it. ``eq_data`` lives in ``mjModel``, so the attachment (candidate index + data) is part of the
controller state (:meth:`AttachGrasp.get_state`).
"""

from __future__ import annotations

import mujoco
import numpy as np

_DATA = mujoco.mjNEQDATA  # eq_data entries kept per equality


class AttachGrasp:
    """Equality-based attachment of the nearest candidate body to the hand.

    Args:
        candidates: body names (after any attach prefix) that can be grasped.
        kind: ``"connect"`` (point, for flex vertices) or ``"weld"`` (pose, for rigid bodies); one per candidate or
            one for all.
        radius: largest distance from the grasp point to a candidate origin, metres.
        close_threshold, open_threshold: gripper command hysteresis (0 open .. 1 closed).
        prefix: equality name prefix.
        window: control steps after the closing edge during which attaching is still tried (the fingers need
            ~0.15 s to close, so a grasp point arriving slightly late is still caught).
    """

    def __init__(
        self,
        candidates: list[str],
        kind: str | list[str] = "connect",
        radius: float = 0.02,
        close_threshold: float = 0.5,
        open_threshold: float = 0.3,
        prefix: str = "attach",
        window: int = 4,
    ) -> None:
        self.candidates = list(candidates)
        self.kinds = [kind] * len(candidates) if isinstance(kind, str) else list(kind)
        self.radius = radius
        self.close_threshold = close_threshold
        self.open_threshold = open_threshold
        self.prefix = prefix
        self.window = window
        self.attached: int = -1  # candidate index, -1 = none
        self._closed = False
        self._tries_left = 0

    # --- build ------------------------------------------------------------------------------------------------------
    def add_to_spec(self, spec: mujoco.MjSpec, hand_body: str) -> None:
        """Add one inactive equality per candidate (call before compiling)."""
        for i, (name, kind) in enumerate(zip(self.candidates, self.kinds, strict=True)):
            eq_type = mujoco.mjtEq.mjEQ_CONNECT if kind == "connect" else mujoco.mjtEq.mjEQ_WELD
            eq = spec.add_equality(name=f"{self.prefix}_{i}", type=eq_type, objtype=mujoco.mjtObj.mjOBJ_BODY,
                                   name1=name, name2=hand_body, active=False)
            eq.solref = [0.01, 1.0]
            eq.solimp = [0.95, 0.99, 0.001, 0.5, 2.0]
            if kind == "weld":
                eq.data[6:10] = [1.0, 0.0, 0.0, 0.0]  # explicit relpose, updated on attach
                eq.data[10] = 1.0

    def bind(self, model: mujoco.MjModel, hand_body: str, grasp_site: str) -> None:
        """Resolve ids after compiling."""
        self.model = model
        self._eq_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"{self.prefix}_{i}")
                                 for i in range(len(self.candidates))], dtype=int)
        self._body_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in self.candidates],
                                  dtype=int)
        self._hand = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, hand_body)
        self._site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, grasp_site)
        self._default_data = model.eq_data[self._eq_ids].copy()

    # --- runtime ----------------------------------------------------------------------------------------------------
    def reset(self, data: mujoco.MjData) -> None:
        self._release(data)
        self._closed = False
        self._tries_left = 0

    def update(self, data: mujoco.MjData, gripper: float) -> None:
        """Call once per control step: attach on a closing edge of the gripper command (or within ``window`` steps
        after it), release on opening. Needs up-to-date kinematics."""
        if not self._closed and gripper >= self.close_threshold:
            self._closed = True
            self._tries_left = self.window
        elif self._closed and gripper <= self.open_threshold:
            self._closed = False
            self._tries_left = 0
            self._release(data)
        if self._closed and self.attached < 0 and self._tries_left > 0:
            self._tries_left -= 1
            self._try_attach(data)

    def attached_body(self) -> str | None:
        return self.candidates[self.attached] if self.attached >= 0 else None

    def _try_attach(self, data: mujoco.MjData) -> None:
        if not self.candidates:
            return
        grasp_point = data.site_xpos[self._site]
        dist = np.linalg.norm(data.xpos[self._body_ids] - grasp_point, axis=1)
        best = int(np.argmin(dist))
        if dist[best] <= self.radius:
            self._activate(data, best)

    def _activate(self, data: mujoco.MjData, index: int) -> None:
        eq, body = self._eq_ids[index], self._body_ids[index]
        hand_pos, hand_rot = data.xpos[self._hand], data.xmat[self._hand].reshape(3, 3)
        obj_pos = data.xpos[body]
        eq_data = self.model.eq_data[eq]
        if self.kinds[index] == "connect":
            eq_data[0:3] = 0.0  # anchor: the vertex body origin, in body1 frame
            eq_data[3:6] = hand_rot.T @ (obj_pos - hand_pos)  # the same point in the hand frame
        else:
            eq_data[0:3] = hand_rot.T @ (obj_pos - hand_pos)  # anchor (body1 origin) in the hand (body2) frame
            eq_data[3:6] = 0.0
            rel = np.zeros(4)
            inv = np.zeros(4)
            mujoco.mju_negQuat(inv, data.xquat[body])
            mujoco.mju_mulQuat(rel, inv, data.xquat[self._hand])  # hand orientation relative to body1
            eq_data[6:10] = rel
            eq_data[10] = 1.0
        data.eq_active[eq] = 1
        self.attached = index

    def _release(self, data: mujoco.MjData) -> None:
        if self.attached >= 0:
            data.eq_active[self._eq_ids[self.attached]] = 0
        self.attached = -1

    # --- state ------------------------------------------------------------------------------------------------------
    @property
    def state_size(self) -> int:
        return 3 + _DATA

    def get_state(self) -> np.ndarray:
        data = self.model.eq_data[self._eq_ids[self.attached]] if self.attached >= 0 else np.zeros(_DATA)
        return np.concatenate([[self.attached, float(self._closed), self._tries_left], data[:_DATA]])

    def set_state(self, state: np.ndarray, data: mujoco.MjData) -> None:
        self.model.eq_data[self._eq_ids] = self._default_data
        data.eq_active[self._eq_ids] = 0
        self.attached = int(state[0])
        self._closed = bool(state[1])
        self._tries_left = int(state[2])
        if self.attached >= 0:
            self.model.eq_data[self._eq_ids[self.attached], :_DATA] = state[3:]
            data.eq_active[self._eq_ids[self.attached]] = 1
