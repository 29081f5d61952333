"""Disturbances of an execution: a push on the hand or the carton, the carton moved by someone.

    disturbance = Disturbances(station, sequence, rng, push=Push(force=15.0, duration=0.3))
    execute(station, sequence, on_sample=disturbance)

A push is an ``ExternallyAppliedSpatialForce`` on a body, fixed on the plant's
applied-spatial-force input for its duration (no system is added to the diagram). Its
direction is horizontal and random; it starts at a random moment of the phase it is set
for: ``"carry"`` (gripper closed, after the lift) or ``"approach"`` (before the grasp). The
carton is moved ``move_carton`` metres in a random horizontal direction at a random moment
of the approach. `events` lists what was done and when.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DisturbanceError", "Push", "Disturbances"]


class DisturbanceError(ValueError):
    """A disturbance was configured with values it cannot use."""


@dataclass(frozen=True)
class Push:
    """A horizontal push of ``force`` N for ``duration`` s on ``body`` during ``phase``: at the hand's
    origin, or at the centre of the carton's bottom face (a nudge that slides it, not one that tips it)."""

    force: float = 15.0
    duration: float = 0.3
    body: str = "panda_hand"
    phase: str = "carry"

    def __post_init__(self):
        if not (math.isfinite(self.force) and self.force >= 0 and math.isfinite(self.duration) and self.duration > 0):
            raise DisturbanceError(f"push force {self.force} N, duration {self.duration} s: both must be finite, "
                                   "force >= 0 and duration > 0")
        if self.phase not in ("carry", "approach"):
            raise DisturbanceError(f"push phase {self.phase!r}: choose 'carry' or 'approach'")
        if self.body not in ("panda_hand", "carton"):
            raise DisturbanceError(f"push body {self.body!r}: choose 'panda_hand' or 'carton'")


class Disturbances:
    """The ``on_sample`` callback of `robot.execution.execute` that applies the disturbances."""

    def __init__(self, station, sequence, rng: np.random.Generator, *, push: Push | None = None,
                 move_carton: float = 0.0, closed_below: float = 0.02):
        if not (math.isfinite(move_carton) and move_carton >= 0):
            raise DisturbanceError(f"move_carton = {move_carton} m; it must be finite and >= 0")
        self.station, self.push, self.move_carton = station, push, float(move_carton)
        self.events: list = []
        t0 = station.time
        times = t0 + np.arange(len(sequence)) / sequence.rate_hz
        closed = np.flatnonzero(np.asarray(sequence.gripper) < closed_below)
        t_close = times[closed[0]] if closed.size else times[-1]
        t_open = times[closed[-1]] if closed.size else times[-1]
        self._push_window = None
        if push is not None:
            lo, hi = ((t_close + 1.0, t_open - 0.5 - push.duration) if push.phase == "carry"
                      else (t0 + 0.5, t_close - 0.5 - push.duration))
            if hi <= lo:
                raise DisturbanceError(f"the sequence's {push.phase} phase is too short for a {push.duration} s push")
            start = float(rng.uniform(lo, hi))
            a = float(rng.uniform(0.0, 2 * math.pi))
            self._push_window = (start, start + push.duration, push.force * np.array([math.cos(a), math.sin(a), 0.0]))
        self._move_at, self._move_by = None, None
        if self.move_carton > 0:
            self._move_at = float(rng.uniform(t0 + 0.3 * (t_close - t0), t0 + 0.6 * (t_close - t0)))
            a = float(rng.uniform(0.0, 2 * math.pi))
            self._move_by = self.move_carton * np.array([math.cos(a), math.sin(a), 0.0])
        self._pushing = False
        self._clear()

    def _port_context(self):
        st = self.station
        return st.plant.get_applied_spatial_force_input_port(), st.plant.GetMyMutableContextFromRoot(st.context)

    def _clear(self):
        port, pc = self._port_context()
        port.FixValue(pc, [])

    def __call__(self, station, t: float) -> None:
        if self._push_window is not None:
            start, end, f = self._push_window
            if start <= t < end and not self._pushing:
                from pydrake.multibody.math import SpatialForce
                from pydrake.multibody.plant import ExternallyAppliedSpatialForce

                body = station.carton_body if self.push.body == "carton" else station.plant.GetBodyByName(
                    self.push.body, station.panda)
                force = ExternallyAppliedSpatialForce()
                force.body_index = body.index()
                force.p_BoBq_B = np.zeros(3)
                if self.push.body == "carton":  # at the base of the scenario's object
                    force.p_BoBq_B = np.array([0.0, 0.0, 0.005 - station.scenario.object.height / 2])
                force.F_Bq_W = SpatialForce(np.zeros(3), f)
                port, pc = self._port_context()
                port.FixValue(pc, [force])
                self._pushing = True
                self.events.append({"t": float(t), "event": f"push {self.push.force:.0f} N on {self.push.body}",
                                    "direction": (f / max(np.linalg.norm(f), 1e-12)).tolist()})
            elif t >= end and self._pushing:
                self._clear()
                self._pushing = False
        if self._move_at is not None and t >= self._move_at:
            from pydrake.math import RigidTransform

            plant, pc = station.plant, station.plant.GetMyMutableContextFromRoot(station.context)
            X = plant.EvalBodyPoseInWorld(pc, station.carton_body)
            plant.SetFreeBodyPose(pc, station.carton_body, RigidTransform(X.rotation(), X.translation() + self._move_by))
            plant.SetFreeBodySpatialVelocity(pc, station.carton_body, _zero_velocity())
            self.events.append({"t": float(t), "event": f"carton moved {100 * self.move_carton:.0f} cm",
                                "by": self._move_by.tolist()})
            self._move_at = None

    def finish(self) -> None:
        """Take any force off the plant (the station is reused for the next episode)."""
        self._clear()
        self._pushing = False


def _zero_velocity():
    from pydrake.multibody.math import SpatialVelocity

    return SpatialVelocity(np.zeros(3), np.zeros(3))
