"""Attractor sequences: the poses (and gripper commands) streamed to the impedance controller.

The paper executes a generated trajectory "offline ... by the controller as a
sequence of attractors" at about 20 Hz (Sec. V). An :class:`AttractorSequence`
holds them; :class:`AttractorSource` is the Drake system that streams them.

Conventions: positions ``p_WT`` in metres in the world frame W; orientations
``R_WT`` as unit quaternions ``(w, x, y, z)``; the gripper command is the
desired finger opening width in metres (0 = close with the force limit,
:data:`GRIPPER_OPEN` = fully open).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from pydrake.systems.framework import BasicVector, LeafSystem

__all__ = ["AttractorError", "AttractorSequence", "AttractorSource", "GRIPPER_OPEN", "GRIPPER_CLOSED"]

GRIPPER_OPEN = 0.08  # m, the Panda hand's largest opening width
GRIPPER_CLOSED = 0.0

_UNIT_TOL = 1e-3


class AttractorError(ValueError):
    """An attractor sequence is malformed (shapes, non-finite values, non-unit quaternions, rate)."""


@dataclasses.dataclass(frozen=True)
class AttractorSequence:
    """``T`` attractors streamed at ``rate_hz``.

    Attributes:
        positions: (T, 3) p_WT, metres.
        quaternions: (T, 4) R_WT as unit quaternions (w, x, y, z).
        gripper: (T,) desired finger opening width, metres, in [0, GRIPPER_OPEN].
        rate_hz: streaming rate (the paper's controller took attractors at about 20 Hz).
    """

    positions: np.ndarray
    quaternions: np.ndarray
    gripper: np.ndarray
    rate_hz: float = 20.0

    def __post_init__(self):
        p = _as_array(self.positions, "positions")
        q = _as_array(self.quaternions, "quaternions")
        g = _as_array(self.gripper, "gripper")
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
            raise AttractorError(f"positions must have shape (T, 3) with T >= 1, got {p.shape}")
        T = p.shape[0]
        if q.shape != (T, 4):
            raise AttractorError(f"quaternions must have shape ({T}, 4) (w, x, y, z), one per position, got {q.shape}")
        if g.shape != (T,):
            raise AttractorError(f"gripper must have shape ({T},), one width per position, got {g.shape}")
        for name, a in (("positions", p), ("quaternions", q), ("gripper", g)):
            bad = np.flatnonzero(~np.all(np.isfinite(a.reshape(T, -1)), axis=1))
            if bad.size:
                raise AttractorError(f"{name} of attractor {bad[0]} is not finite ({a[bad[0]]}); {bad.size} attractor(s) affected")
        norms = np.linalg.norm(q, axis=1)
        bad = np.flatnonzero(np.abs(norms - 1.0) > _UNIT_TOL)
        if bad.size:
            raise AttractorError(
                f"quaternion of attractor {bad[0]} has norm {norms[bad[0]]:.6f}, not 1 (tolerance {_UNIT_TOL}); "
                "normalise the quaternions (w, x, y, z) before building the sequence"
            )
        bad = np.flatnonzero((g < GRIPPER_CLOSED) | (g > GRIPPER_OPEN))
        if bad.size:
            raise AttractorError(
                f"gripper command of attractor {bad[0]} is {g[bad[0]]} m; it must be a width in [0, {GRIPPER_OPEN}] m"
            )
        rate = self.rate_hz
        if not isinstance(rate, (int, float, np.floating, np.integer)) or not np.isfinite(rate) or not (0.1 <= rate <= 1000.0):
            raise AttractorError(f"rate_hz must be a finite number in [0.1, 1000] Hz, got {rate!r}")
        # Store exact-unit quaternions so downstream code need not renormalise.
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "quaternions", q / norms[:, None])
        object.__setattr__(self, "gripper", g)
        object.__setattr__(self, "rate_hz", float(rate))
        for a in (self.positions, self.quaternions, self.gripper):
            a.setflags(write=False)

    def __len__(self) -> int:
        return self.positions.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first attractor until the last one is reached (T / rate_hz)."""
        return len(self) / self.rate_hz

    def index_at(self, t: float) -> int:
        """Index of the attractor held at time ``t`` seconds after the start (zero-order hold, last one kept)."""
        k = int(np.floor(t * self.rate_hz + 1e-9))
        return min(max(k, 0), len(self) - 1)

    @staticmethod
    def hold(position, quaternion, gripper: float, n: int = 1, rate_hz: float = 20.0) -> "AttractorSequence":
        """``n`` copies of one attractor."""
        return AttractorSequence(
            np.tile(np.asarray(position, float), (n, 1)),
            np.tile(np.asarray(quaternion, float), (n, 1)),
            np.full(n, float(gripper)),
            rate_hz,
        )


def _as_array(x, name):
    try:
        a = np.array(x, dtype=float)
    except (TypeError, ValueError) as e:
        raise AttractorError(f"{name} must be numeric: {e}") from e
    return a


class AttractorSource(LeafSystem):
    """Streams an :class:`AttractorSequence`: zero-order hold at ``rate_hz``, the last one held at the end.

    Output ports:
        ``attractor`` (7): p_WT (3, m) and R_WT as a quaternion (w, x, y, z) (4).
        ``gripper`` (1): desired finger opening width, m.
        ``done`` (1): 1.0 once the last attractor has been streamed for one period
        (``t >= start_time + sequence.duration``), else 0.0.
        ``index`` (1): index of the current attractor.

    The output is a pure function of time (no state), so it costs nothing to evaluate.
    """

    def __init__(self, sequence: AttractorSequence, start_time: float = 0.0):
        super().__init__()
        if not isinstance(sequence, AttractorSequence):
            raise AttractorError(f"AttractorSource needs an AttractorSequence, got {type(sequence).__name__}")
        if not np.isfinite(start_time) or start_time < 0:
            raise AttractorError(f"start_time must be a finite number >= 0 s, got {start_time}")
        self.sequence = sequence
        self.start_time = float(start_time)
        self._poses = np.hstack([sequence.positions, sequence.quaternions])
        self.DeclareVectorOutputPort("attractor", 7, self._calc_pose, {self.time_ticket()})
        self.DeclareVectorOutputPort("gripper", 1, self._calc_gripper, {self.time_ticket()})
        self.DeclareVectorOutputPort("done", 1, self._calc_done, {self.time_ticket()})
        self.DeclareVectorOutputPort("index", 1, self._calc_index, {self.time_ticket()})

    @property
    def end_time(self) -> float:
        """Simulation time at which the sequence is done."""
        return self.start_time + self.sequence.duration

    def index_at(self, t: float) -> int:
        return self.sequence.index_at(t - self.start_time)

    def done_at(self, t: float) -> bool:
        return t >= self.end_time - 1e-9

    def _calc_pose(self, context, output: BasicVector):
        output.SetFromVector(self._poses[self.index_at(context.get_time())])

    def _calc_gripper(self, context, output: BasicVector):
        output.SetAtIndex(0, self.sequence.gripper[self.index_at(context.get_time())])

    def _calc_done(self, context, output: BasicVector):
        output.SetAtIndex(0, 1.0 if self.done_at(context.get_time()) else 0.0)

    def _calc_index(self, context, output: BasicVector):
        output.SetAtIndex(0, float(self.index_at(context.get_time())))
