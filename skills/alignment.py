"""Keypoint alignment of demonstrations (Sec. III-B, eq. 3-5 of the TPGP paper).

In each frame m the point of demo i closest to demo j is assumed to happen at
the same normalised time in both. The keypoint of demo i in frame m is the
median, over the other demos j, of the progress value of that closest point
(eq. 3-5). Each demo is then resampled with one monotone piecewise-linear warp
of its progress so that its keypoints land on common progress values (the
median keypoint of each frame over the set). The warp is kept, and extras
(gripper, orientation) are resampled with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .demos import Demonstration, validate_demonstrations
from .errors import DemonstrationError

MIN_KNOT_GAP = 1e-3


@dataclass
class Warp:
    """Monotone piecewise-linear map from a demo's own progress to the common
    progress: ``phi_common = interp(phi_own, knots_own, knots_common)``."""

    knots_own: np.ndarray
    knots_common: np.ndarray

    def __call__(self, phi_own):
        return np.interp(phi_own, self.knots_own, self.knots_common)

    def inverse(self, phi_common):
        return np.interp(phi_common, self.knots_common, self.knots_own)


@dataclass
class Alignment:
    """Result of `align_keypoints`.

    Attributes:
        demos: the aligned demonstrations (same sample counts, extras resampled).
        keypoints: (N, M) keypoint progress of each demo in each frame, before alignment (eq. 5).
        common: (M,) common progress value of each frame's keypoint after alignment.
        warps: one `Warp` per demo.
        unenforced: (demo, frame) pairs whose keypoint could not be placed on the
            common value without breaking monotonicity (keypoints of that demo in
            another order than the set's); those frames are left unwarped there.
    """

    demos: list[Demonstration]
    keypoints: np.ndarray
    common: np.ndarray
    warps: list[Warp]
    unenforced: list[tuple[int, int]] = field(default_factory=list)


def closest_point_progress(local_i: np.ndarray, local_j: np.ndarray, tolerance: float = 0.0) -> float:
    """Eq. (3)-(4): the progress value of demo i's point closest to demo j,
    both given in the same frame's coordinates, (T_i, d) and (T_j, d).

    Where the two demos share a stretch of path in this frame (the vertical
    descent onto an object, the hover above it and the lift off it all lie on one
    line in the object's frame), the minimum of eq. (3) is a near-tie over the
    whole stretch and its argmin lands anywhere on it. With `tolerance` > 0 every
    point of demo i within `tolerance` (same units) of the minimum distance is a
    candidate, and the one nearest the frame's origin is taken: the frame is the
    object the motion interacts with, and the shared stretch ends at it. With
    `tolerance` = 0 this is the paper's plain argmin."""
    d = np.sqrt(((local_i[:, None, :] - local_j[None, :, :]) ** 2).sum(-1).min(axis=1))
    if tolerance > 0:
        candidates = np.flatnonzero(d <= d.min() + tolerance)
        h = int(candidates[np.argmin(np.linalg.norm(local_i[candidates], axis=1))])
    else:
        h = int(np.argmin(d))
    return h / (len(local_i) - 1)


def keypoints(demos: list[Demonstration], reference: list[Demonstration] | None = None,
              tolerance: float = 0.0) -> np.ndarray:
    """Eq. (5): keypoint progress ``P[i, m] = median_j B^m_ij`` (N, M).

    With `reference` None, j runs over the other demos of `demos`; otherwise
    over the reference demos (used to align held-out demos to a training set).
    `tolerance` is a fraction of the reference demos' spread in each frame (mean
    standard deviation of their local positions): the near-tie tolerance of
    `closest_point_progress` (0: the paper's plain argmin).
    """
    if tolerance < 0 or not np.isfinite(tolerance):
        raise DemonstrationError(f"keypoint tolerance = {tolerance}; pass a finite fraction >= 0 of the spread")
    ref = demos if reference is None else reference
    M = demos[0].n_frames
    P = np.zeros((len(demos), M))
    for m in range(M):
        local_ref = [d.local_positions(m) for d in ref]
        tol = tolerance * float(np.concatenate(local_ref).std(0).mean()) if tolerance > 0 else 0.0
        for i, demo in enumerate(demos):
            local_i = demo.local_positions(m)
            B = [closest_point_progress(local_i, lj, tol) for j, lj in enumerate(local_ref)
                 if reference is not None or j != i]
            P[i, m] = np.median(B)
    return P


def _warp(own: np.ndarray, common: np.ndarray) -> tuple[Warp, list[int]]:
    """Monotone warp through as many (own -> common) keypoint pairs as keep both
    sequences strictly increasing (longest such chain); returns the frames left out."""
    order = np.argsort(common, kind="stable")
    pairs = [(own[m], common[m], m) for m in order
             if MIN_KNOT_GAP <= own[m] <= 1 - MIN_KNOT_GAP and MIN_KNOT_GAP <= common[m] <= 1 - MIN_KNOT_GAP]
    # longest chain increasing in both coordinates (n is tiny: O(n^2) DP)
    n = len(pairs)
    best, prev = [1] * n, [-1] * n
    for a in range(n):
        for b in range(a):
            if (pairs[a][0] - pairs[b][0] >= MIN_KNOT_GAP and pairs[a][1] - pairs[b][1] >= MIN_KNOT_GAP
                    and best[b] + 1 > best[a]):
                best[a], prev[a] = best[b] + 1, b
    chain = []
    if n:
        k = int(np.argmax(best))
        while k >= 0:
            chain.append(pairs[k])
            k = prev[k]
        chain.reverse()
    kept = {m for _, _, m in chain}
    knots_own = np.array([0.0] + [p[0] for p in chain] + [1.0])
    knots_common = np.array([0.0] + [p[1] for p in chain] + [1.0])
    return Warp(knots_own, knots_common), [m for m in range(len(own)) if m not in kept]


def resample(demo: Demonstration, warp: Warp) -> Demonstration:
    """Resample a demo at evenly spaced common progress values (same T) through
    the inverse warp; extras follow with the same interpolation."""
    T = demo.n_samples
    phi_own = demo.phase
    src = warp.inverse(np.linspace(0.0, 1.0, T))

    def interp(values):
        return np.stack([np.interp(src, phi_own, values[:, k]) for k in range(values.shape[1])], axis=1)

    return Demonstration(interp(demo.positions), demo.frames,
                         {name: interp(v) for name, v in demo.extras.items()}, dt=demo.dt)


def align_keypoints(demos, reference=None, common=None, tolerance: float = 0.0) -> Alignment:
    """Align demonstrations on their keypoints (eq. 3-5).

    Args:
        demos: list of `Demonstration` (one set).
        reference: optional demos the keypoints are measured against (eq. 3 with
            j over `reference`); default: the other demos of `demos`, which
            needs at least two.
        common: optional (M,) common keypoint values to warp onto; default: the
            median keypoint of each frame over `demos`.
        tolerance: near-tie tolerance of the closest point, as a fraction of
            each frame's spread (`keypoints`); 0 is the paper's plain argmin.
    """
    demos = validate_demonstrations(demos, what="alignment set")
    if reference is None and len(demos) < 2:
        raise DemonstrationError("alignment needs at least 2 demonstrations (keypoints compare demos with each other)")
    if reference is not None:
        reference = validate_demonstrations(reference, what="alignment reference set")
        if reference[0].dim != demos[0].dim or reference[0].n_frames != demos[0].n_frames:
            raise DemonstrationError("the reference demos differ from the demos in dimension or number of frames")
    P = keypoints(demos, reference, tolerance)
    if common is None:
        common = np.median(P, axis=0)
    common = np.asarray(common, dtype=float)
    if common.shape != (demos[0].n_frames,):
        raise DemonstrationError(f"common keypoints have shape {common.shape}; pass one value per frame")
    aligned, warps, unenforced = [], [], []
    for i, demo in enumerate(demos):
        w, left = _warp(P[i], common)
        warps.append(w)
        unenforced += [(i, m) for m in left]
        aligned.append(resample(demo, w))
    return Alignment(aligned, P, common, warps, unenforced)
