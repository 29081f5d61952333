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
def configuration_seed(seed: int, kind: str, index: int) -> int:
    """Seed of the configuration `index` of `kind` ("demo", "relevance", "trial") for run `seed`.

    Disjoint ranges per kind, so demo, relevance and trial configurations never coincide and
    the trials of one seed are shared by every setting of a study.
    """
    offsets = {"demo": 0, "relevance": 20_000, "trial": 50_000}
    if kind not in offsets:
        raise ReshelvingError(f"kind = {kind!r}; one of {sorted(offsets)}")
    return 100_000 * int(seed) + offsets[kind] + int(index)
