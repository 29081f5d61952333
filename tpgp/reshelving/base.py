"""Constants, the error type and the configuration seeds of the re-shelving application."""

from __future__ import annotations

import math


FRAME_CHOICES = ("base", "carton", "goal")
ORIENTATIONS = ("frame", "global")
# Yaw symmetry of each frame's object (rad): the carton's square section repeats every 90 deg.
YAW_SYMMETRY = {"carton": math.pi / 2}
GRIPPER_THRESHOLD = 0.04  # m: a commanded width below closes the hand
SUCCESS_POSITION_TOL = 0.03
SUCCESS_TILT_TOL_DEG = 15.0
META_SUFFIX = ".reshelve.json"


class ReshelvingError(ValueError):
    """The re-shelving pipeline was given something it cannot use; the message says what to do."""

# ------------------------------------------------------------------------------------------ seeds
_OFFSETS = {"demo": 0, "relevance": 20_000, "trial": 50_000}
# The most configurations of each kind one run seed has before they would run into the next range.
MAX_INDEX = {"demo": 20_000, "relevance": 30_000, "trial": 50_000}


def configuration_seed(seed: int, kind: str, index: int) -> int:
    """Seed of the configuration `index` of `kind` ("demo", "relevance", "trial") for run `seed`.

    Disjoint ranges per kind, so demo, relevance and trial configurations never coincide and
    the trials of one seed are shared by every setting of a study.
    """
    if kind not in _OFFSETS:
        raise ReshelvingError(f"kind = {kind!r}; one of {sorted(_OFFSETS)}")
    if not 0 <= int(index) < MAX_INDEX[kind]:
        raise ReshelvingError(f"{kind} configuration {index}: a run has {MAX_INDEX[kind]} of them (0 to "
                              f"{MAX_INDEX[kind] - 1}); more would repeat the configurations of another kind")
    return 100_000 * int(seed) + _OFFSETS[kind] + int(index)
