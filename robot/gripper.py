"""The Panda hand's two fingers: force-limited PDs on the opening width.

Each finger joint has its own actuator (the converted URDF drops the mimic
coupling, whose SAP constraint doubled the plant's step cost). Both fingers
are driven to half the commanded width, with a synchronising term that keeps
them moving together like the real hand's coupled fingers, and each finger's
force is saturated at ``grasp_force``: the force each finger presses with once
it rests on an object, as the Franka Hand's ``grasp(force=...)`` (continuous
force 70 N).
"""
from __future__ import annotations

import numpy as np

from pydrake.systems.framework import BasicVector, LeafSystem

from robot.attractors import GRIPPER_OPEN
from robot.panda import FINGER_FORCE_LIMIT

__all__ = ["GripperError", "PandaGripper"]


class GripperError(ValueError):
    """The gripper was configured or commanded with values it cannot use."""


class PandaGripper(LeafSystem):
    """Force-limited PD of the two fingers towards half the commanded width each.

    Input ports:
        ``command`` (1): desired opening width, m, in [0, 0.08] (0 closes on whatever is between).
        ``finger_state`` (4): q1, q2 (m), v1, v2 (m/s) of panda_finger_joint1/2.
    Output ports:
        ``force`` (2): actuator forces on panda_finger_joint1/2, N (positive opens), each in
            [-grasp_force, grasp_force].
        ``width`` (1): measured opening width q1 + q2, m.

    Args:
        grasp_force: largest force each finger presses with, N (the Franka Hand: up to 70 N).
        kp: N/m on each finger's position error; the default saturates the force for errors > 5 mm.
        kd: N s/m on each finger's velocity, applied after the position term's saturation, so a
            finger closes at most at grasp_force / kd (0.2 m/s by default) and, once it rests on
            an object, presses with exactly grasp_force.
        k_sync: N/m pulling each finger towards the other's position (q2 - q1), so that the
            fingers close together; it stops acting once both rest on an object (forces saturate).
    """

    def __init__(self, grasp_force: float = 50.0, kp: float | None = None, kd: float | None = None, k_sync: float | None = None):
        super().__init__()
        if not np.isfinite(grasp_force) or not (1.0 <= grasp_force <= FINGER_FORCE_LIMIT):
            raise GripperError(f"grasp_force must be in [1, {FINGER_FORCE_LIMIT}] N per finger, got {grasp_force}")
        self.grasp_force = float(grasp_force)
        self._kp = self.grasp_force / 0.005 if kp is None else float(kp)
        self._kd = self.grasp_force / 0.2 if kd is None else float(kd)
        self._ks = self._kp if k_sync is None else float(k_sync)
        if not (np.isfinite(self._kp) and self._kp > 0 and np.isfinite(self._kd) and self._kd >= 0 and np.isfinite(self._ks) and self._ks >= 0):
            raise GripperError(f"kp must be > 0, kd and k_sync >= 0, got kp={kp}, kd={kd}, k_sync={k_sync}")
        self._cmd = self.DeclareVectorInputPort("command", 1)
        self._state = self.DeclareVectorInputPort("finger_state", 4)
        self.DeclareVectorOutputPort("force", 2, self._calc_force)
        self.DeclareVectorOutputPort("width", 1, self._calc_width, {self._state.ticket()})

    def _calc_force(self, context, output: BasicVector):
        width = self._cmd.Eval(context)[0]
        if not (-1e-9 <= width <= GRIPPER_OPEN + 1e-9):  # also refuses NaN
            raise GripperError(f"gripper command must be an opening width in [0, {GRIPPER_OPEN}] m, got {width}")
        q1, q2, v1, v2 = self._state.Eval(context).tolist()
        half = 0.5 * width
        f_max = self.grasp_force
        f1 = min(f_max, max(-f_max, self._kp * (half - q1) + self._ks * (q2 - q1))) - self._kd * v1
        f2 = min(f_max, max(-f_max, self._kp * (half - q2) + self._ks * (q1 - q2))) - self._kd * v2
        output.SetAtIndex(0, min(f_max, max(-f_max, f1)))
        output.SetAtIndex(1, min(f_max, max(-f_max, f2)))

    def _calc_width(self, context, output: BasicVector):
        s = self._state.Eval(context)
        output.SetAtIndex(0, s[0] + s[1])
