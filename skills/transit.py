"""Transit bridges between keypoints (``TPGP(transit_bridge=True)``, beyond the paper).

Near a keypoint the demos agree in that keypoint's frame, and the frame's local
policy carries the rollout there. Between two keypoints they agree in no frame:
in the frame they leave they fan out towards wherever the next frame lies, in
the next frame they arrive from wherever the last one lay. The relevance-weighted
sum of the two frames' first-order fields turns at once for the next frame when
the relevance hands over, where a person (and the 2-D tasks' expert) keeps the
heading it leaves with and sweeps round onto the next frame's approach.

A bridge replaces the field on such a stretch of progress, from
`BRIDGE_OPEN_AFTER` after one keypoint to `BRIDGE_CLOSE_BEFORE` before the next,
by a cubic Hermite curve (the path of least squared acceleration between two
states) from the rollout's own state where the stretch begins (its position and
the heading of its step) to an end state learned in the next keypoint's frame:
the demos' mean local position and heading there, where they agree again. Its
tangents are the two headings times the chord times two tangent scales, fitted
to the demos' own transits (each demo's stretch against the curve between its
own end states; `fit_tangent_scales`). Along the bridge the position is the
curve at the stretch's share of progress; the phase still advances by the
fields' own progress steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BRIDGE_OPEN_AFTER = 0.05     # progress after a keypoint where its bridge begins
BRIDGE_CLOSE_BEFORE = 0.05   # progress before the next keypoint where the bridge ends
MIN_BRIDGE = 0.02            # a stretch shorter than this (keypoints close together) is not bridged
HEADING_SAMPLES = 3          # a demo's heading at a sample: the chord from this many samples before to after
TANGENT_COARSE = np.round(np.arange(0.0, 4.0001, 0.4), 10)   # tangent scales tried first ...
TANGENT_FINE = np.round(np.arange(-0.2, 0.2001, 0.05), 10)   # ... then around the best pair
CURVE_SAMPLES = 200          # points of a candidate curve when a demo's stretch is compared with it


@dataclass(frozen=True)
class TransitBridge:
    """One bridged stretch of progress, learned from the aligned demos.

    Attributes:
        start_phase, end_phase: the stretch of progress the bridge covers.
        frame: the frame its end state is expressed in (the next keypoint's).
        end_position, end_heading: (d,) that end state in the frame's coordinates: the
            demos' mean local position at `end_phase` and their mean heading (unit).
        tangent_scales: (start, end) multipliers of the chord for the two tangents.
        fit_error: mean distance of the demos' stretches to their own fitted curves.
    """

    start_phase: float
    end_phase: float
    frame: int
    end_position: np.ndarray
    end_heading: np.ndarray
    tangent_scales: tuple[float, float]
    fit_error: float

    def to_json(self) -> dict:
        return {"start_phase": self.start_phase, "end_phase": self.end_phase, "frame": self.frame,
                "end_position": self.end_position.tolist(), "end_heading": self.end_heading.tolist(),
                "tangent_scales": list(self.tangent_scales), "fit_error": self.fit_error}

    @classmethod
    def from_json(cls, d: dict) -> "TransitBridge":
        return cls(float(d["start_phase"]), float(d["end_phase"]), int(d["frame"]),
                   np.asarray(d["end_position"], float), np.asarray(d["end_heading"], float),
                   (float(d["tangent_scales"][0]), float(d["tangent_scales"][1])), float(d["fit_error"]))


def hermite_basis(s):
    """The cubic Hermite basis at parameters s: the weights (h00, h10, h01, h11) of p0, m0, p1, m1."""
    s2, s3 = s * s, s * s * s
    return 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, 3 * s2 - 2 * s3, s3 - s2


def hermite(s, p0, p1, m0, m1):
    """Cubic Hermite curve at parameters s (...,) from p0 to p1 with end tangents m0, m1
    (each (..., d), broadcast against s[..., None]); NumPy arrays or torch tensors."""
    h00, h10, h01, h11 = hermite_basis(s[..., None])
    return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1


def unit(v, eps: float = 1e-12):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps)


def heading(positions: np.ndarray, i: int, w: int = HEADING_SAMPLES) -> np.ndarray:
    """Unit heading of a trajectory (T, d) at sample i: the chord from w samples before to w after
    (clipped to the ends), so the samples' noise averages out."""
    a, b = max(i - w, 0), min(i + w, len(positions) - 1)
    return unit(positions[b] - positions[a])


def fit_tangent_scales(stretches) -> tuple[float, float, float]:
    """The tangent scales (k0, k1) whose curves lie closest to demos' stretches.

    `stretches`: (x0, u0, x1, u1, points) per demo: its positions and unit headings where the
    stretch begins and ends, and its positions (n, d) along it. Each demo is compared with
    ``hermite(s, x0, x1, k0 L u0, k1 L u1)`` (L = |x1 - x0|) by the mean distance of its points to
    the curve (the path's shape, not its timing); the pair minimising the mean over the demos is
    searched on `TANGENT_COARSE` squared, then refined by `TANGENT_FINE` around the best. Returns
    (k0, k1, mean distance)."""
    h = np.stack(hermite_basis(np.linspace(0.0, 1.0, CURVE_SAMPLES)), 1)   # (S, 4)
    parts = []
    for x0, u0, x1, u1, pts in stretches:
        L = np.linalg.norm(x1 - x0)
        base = h[:, :1] * x0 + h[:, 2:3] * x1            # (S, d)
        parts.append((base, h[:, 1:2] * L * u0, h[:, 3:4] * L * u1, np.asarray(pts, float)))

    def score(k0s, k1s):
        total = np.zeros((len(k0s), len(k1s)))
        for base, a, b, pts in parts:
            curves = base + k0s[:, None, None, None] * a + k1s[None, :, None, None] * b   # (G0, G1, S, d)
            # squared distances of every point to every curve sample, (G0, G1, S, n), by one product
            d2 = (curves * curves).sum(-1)[..., None] - 2.0 * curves @ pts.T + (pts * pts).sum(-1)
            total += np.sqrt(np.maximum(d2.min(-2), 0.0)).mean(-1)
        return total / len(parts)

    coarse = score(TANGENT_COARSE, TANGENT_COARSE)
    i, j = np.unravel_index(np.argmin(coarse), coarse.shape)
    k0s = np.clip(TANGENT_COARSE[i] + TANGENT_FINE, 0.0, None)
    k1s = np.clip(TANGENT_COARSE[j] + TANGENT_FINE, 0.0, None)
    fine = score(k0s, k1s)
    a, b = np.unravel_index(np.argmin(fine), fine.shape)
    return round(float(k0s[a]), 10), round(float(k1s[b]), 10), float(fine[a, b])


def learn_bridges(aligned, keypoints) -> list[TransitBridge]:
    """The bridges of aligned demos (their progress uniform in [0, 1], each frame's keypoint at
    `keypoints` (M,)): one per pair of consecutive keypoints whose stretch is at least `MIN_BRIDGE`
    long, in progress order."""
    kp = np.asarray(keypoints, float)
    order = np.argsort(kp, kind="stable")
    bridges = []
    for a, b in zip(order[:-1], order[1:]):
        start, end = float(kp[a] + BRIDGE_OPEN_AFTER), float(kp[b] - BRIDGE_CLOSE_BEFORE)
        if end - start < MIN_BRIDGE:
            continue
        local_ends, local_heads, stretches = [], [], []
        for dm in aligned:
            T = dm.n_samples
            i0, i1 = int(round(start * (T - 1))), int(round(end * (T - 1)))
            x, f = dm.positions, dm.frames[b]
            local_ends.append(f.rotation.T @ (x[i1] - f.origin))
            local_heads.append(f.rotation.T @ heading(x, i1))
            stretches.append((x[i0], heading(x, i0), x[i1], heading(x, i1), x[i0:i1 + 1]))
        k0, k1, err = fit_tangent_scales(stretches)
        bridges.append(TransitBridge(start, end, int(b), np.mean(local_ends, 0), unit(np.mean(local_heads, 0)),
                                     (k0, k1), err))
    return bridges
