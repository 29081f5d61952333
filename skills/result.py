"""The result of a rollout, shared by TPGP and the TPGMM baseline."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RolloutResult:
    """A generated trajectory in the global frame.

    Attributes:
        positions: (T, d) positions, ``positions[0]`` is the start.
        phase: (T,) progress values phi in [0, 1].
        relevance: (T, M) frame relevance weights (rows sum to 1).
        std: (T, d) predictive standard deviation of the step at each sample
            (zeros for methods that do not predict one).
        extras: {name: (T, k)} extras (gripper, orientation) attached to the
            trajectory, e.g. from the most correlated training point.
        reached_end: whether phi reached 1 before the step limit.
        matched_sample: (T,) index, into the skill's training samples, of the
            point the extras were taken from (None where not applicable).
    """

    positions: np.ndarray
    phase: np.ndarray
    relevance: np.ndarray
    std: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    reached_end: bool = True
    matched_sample: np.ndarray | None = None

    def __len__(self) -> int:
        return self.positions.shape[0]

    @property
    def most_relevant_frame(self) -> np.ndarray:
        """(T,) index of the frame with the highest relevance weight at each step."""
        return np.argmax(self.relevance, axis=1)
