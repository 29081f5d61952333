"""The Panda hand's two fingers, on the plant's own force-limited PD actuation.

Each finger joint has its own actuator (the converted URDF drops the mimic
coupling, whose SAP constraint doubled the plant's step cost). Both are PD
controlled by the plant itself (``PdControllerGains``, solved implicitly by
SAP, no Python per step) towards half the commanded width, and each finger's
force is limited to ``grasp_force`` (the actuator's effort limit): the force it
presses with once it rests on an object, as the Franka Hand's
``grasp(force=...)`` (continuous force 70 N).

    gripper = PandaGripper(grasp_force=50.0)
    gripper.configure(plant, panda)        # before plant.Finalize()
    ...
    gripper.connect(builder, plant, panda)  # after: "command" (width, m) in, "width" out
"""
from __future__ import annotations

import math

import numpy as np

from robot.panda import FINGER_FORCE_LIMIT, FINGER_JOINTS

__all__ = ["GripperError", "PandaGripper"]


class GripperError(ValueError):
    """The gripper was configured or commanded with values it cannot use."""


class PandaGripper:
    """Force-limited PD of the two fingers towards half the commanded opening width each.

    After `connect`: ``GetInputPort("command")`` (1: opening width, m, in [0, 0.08]) and
    ``GetOutputPort("width")`` (1: measured opening width q1 + q2, m), both C++ systems.

    Args:
        grasp_force: largest force each finger presses with, N (the Franka Hand: up to 70 N).
        kp: N/m on each finger's position error; the default saturates the force for errors > 5 mm.
        kd: N s/m on each finger's velocity; the default closes a free finger at ~0.3 m/s.
    """

    def __init__(self, grasp_force: float = 50.0, kp: float | None = None, kd: float | None = None):
        if not (isinstance(grasp_force, (int, float)) and math.isfinite(grasp_force)
                and 1.0 <= grasp_force <= FINGER_FORCE_LIMIT):
            raise GripperError(f"grasp_force must be in [1, {FINGER_FORCE_LIMIT}] N per finger, got {grasp_force}")
        self.grasp_force = float(grasp_force)
        self.kp = self.grasp_force / 0.005 if kp is None else float(kp)
        self.kd = self.grasp_force / 0.05 if kd is None else float(kd)
        if not (math.isfinite(self.kp) and self.kp > 0 and math.isfinite(self.kd) and self.kd >= 0):
            raise GripperError(f"kp must be > 0 and kd >= 0, got kp={kp}, kd={kd}")
        self._ports: dict = {}

    def configure(self, plant, panda) -> None:
        """Give the finger actuators of ``panda`` their PD gains and force limit (before Finalize)."""
        from pydrake.multibody.tree import PdControllerGains

        if plant.is_finalized():
            raise GripperError("PandaGripper.configure must run before plant.Finalize()")
        for joint in FINGER_JOINTS:
            actuator = plant.GetJointActuatorByName(f"{joint}_motor", panda)
            actuator.set_controller_gains(PdControllerGains(p=self.kp, d=self.kd))
            actuator.set_effort_limit(self.grasp_force)

    def connect(self, builder, plant, panda) -> None:
        """Add the command and width gains and wire them to ``panda``'s desired state and state ports."""
        from pydrake.systems.primitives import MatrixGain

        nq, nv = plant.num_positions(panda), plant.num_velocities(panda)
        actuated = [plant.get_joint_actuator(a).joint() for a in plant.GetJointActuatorIndices(panda)]
        names = [j.name() for j in actuated]
        if any(j not in names for j in FINGER_JOINTS) or nq != 9 or nv != 9:
            raise GripperError("PandaGripper needs the 9-joint Panda (panda.urdf) with its finger actuators")
        # desired state (q_d for every actuator, then v_d): each finger at half the width, at rest
        # (the arm's entries are ignored: its actuators have no PD gains).
        D = np.zeros((2 * len(actuated), 1))
        for j in FINGER_JOINTS:
            D[names.index(j), 0] = 0.5
        command = builder.AddNamedSystem("gripper_command", MatrixGain(D))
        builder.Connect(command.get_output_port(), plant.get_desired_state_input_port(panda))
        W = np.zeros((1, nq + nv))
        for j in FINGER_JOINTS:
            W[0, plant.GetJointByName(j, panda).position_start() - _first_position(plant, panda)] = 1.0
        width = builder.AddNamedSystem("gripper_width", MatrixGain(W))
        builder.Connect(plant.get_state_output_port(panda), width.get_input_port())
        self._ports = {"command": command.get_input_port(), "width": width.get_output_port()}

    def GetInputPort(self, name: str):
        return self._port(name, "command")

    def GetOutputPort(self, name: str):
        return self._port(name, "width")

    def _port(self, name, expected):
        if name != expected:
            raise GripperError(f"the gripper has no port {name!r}; it has 'command' (in) and 'width' (out)")
        if not self._ports:
            raise GripperError("call PandaGripper.connect(builder, plant, panda) before using its ports")
        return self._ports[name]


def _first_position(plant, panda) -> int:
    return min(plant.get_joint(j).position_start() for j in plant.GetJointIndices(panda)
               if plant.get_joint(j).num_positions())
