"""The Panda hand's two fingers: a force-limited PD on the opening width.

The URDF couples ``panda_finger_joint2`` to ``panda_finger_joint1`` (a SAP
coupler constraint), and only ``panda_finger_joint1`` is actuated. With the
coupling, an actuator force F squeezes an object between the fingers with a
normal force of F / 2 on each finger, so the actuator force is saturated at
``2 * grasp_force``: ``grasp_force`` is the force each finger presses with,
as the Franka Hand's ``grasp(force=...)`` (continuous force 70 N).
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
    """Force-limited PD on the finger opening.

    Input ports:
        ``command`` (1): desired opening width, m, in [0, 0.08] (0 closes on whatever is between).
        ``finger_state`` (4): q1, q2 (m), v1, v2 (m/s) of panda_finger_joint1/2.
    Output ports:
        ``force`` (1): actuator force on ``panda_finger_joint1``, N (positive opens).
        ``width`` (1): measured opening width q1 + q2, m.

    Args:
        grasp_force: largest force each finger presses with, N (40-70 N is the Franka Hand's range).
        kp: N/m on the finger position error; the default saturates the force for errors > 5 mm.
        kd: N s/m on the finger velocity.
    """

    def __init__(self, grasp_force: float = 50.0, kp: float | None = None, kd: float = 40.0):
        super().__init__()
        if not np.isfinite(grasp_force) or not (1.0 <= grasp_force <= FINGER_FORCE_LIMIT / 2):
            raise GripperError(f"grasp_force must be in [1, {FINGER_FORCE_LIMIT / 2}] N per finger, got {grasp_force}")
        self.grasp_force = float(grasp_force)
        self._f_max = 2.0 * self.grasp_force
        self._kp = self._f_max / 0.005 if kp is None else float(kp)
        self._kd = float(kd)
        if not (np.isfinite(self._kp) and self._kp > 0 and np.isfinite(self._kd) and self._kd >= 0):
            raise GripperError(f"kp must be > 0 and kd >= 0, got kp={kp}, kd={kd}")
        self._cmd = self.DeclareVectorInputPort("command", 1)
        self._state = self.DeclareVectorInputPort("finger_state", 4)
        self.DeclareVectorOutputPort("force", 1, self._calc_force)
        self.DeclareVectorOutputPort("width", 1, self._calc_width, {self._state.ticket()})

    def _calc_force(self, context, output: BasicVector):
        width = self._cmd.Eval(context)[0]
        if not np.isfinite(width) or width < -1e-9 or width > GRIPPER_OPEN + 1e-9:
            raise GripperError(f"gripper command must be an opening width in [0, {GRIPPER_OPEN}] m, got {width}")
        s = self._state.Eval(context)
        q = 0.5 * (s[0] + s[1])
        v = 0.5 * (s[2] + s[3])
        f = self._kp * (0.5 * width - q) - self._kd * v
        output.SetAtIndex(0, min(self._f_max, max(-self._f_max, f)))

    def _calc_width(self, context, output: BasicVector):
        s = self._state.Eval(context)
        output.SetAtIndex(0, s[0] + s[1])
