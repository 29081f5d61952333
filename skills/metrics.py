"""Performance metrics of the paper's Sec. IV and of the pbdlib protocol.

- `goal_distances`: minimum distance of a trajectory to each goal (a frame
  origin), the paper's first metric.
- `frechet_distance`: discrete Frechet distance (Eiter and Mannila 1994, the
  paper's ref. [24]), the paper's second metric; `frechet_distances` for many pairs at once.
- `final_displacement_error`: final-point error expressed in a target frame
  (FDE), the second metric of the pbdlib reach_target protocol.
- `mann_whitney_less`: one-sided Mann-Whitney U test, "a is significantly
  lower than b" (the paper's bold marks, p < 0.05).
- `median_interval`: bootstrap confidence interval of a median over cases that
  come in groups (the pbdlib protocol's held-out demos of one split share its
  training set), resampling whole groups.
"""

from __future__ import annotations

import numpy as np

from .errors import SkillError
from .frames import Frame


def _curve(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise SkillError(f"{name} has shape {arr.shape}; pass a (n, d) array of points with n >= 1")
    if not np.all(np.isfinite(arr)):
        raise SkillError(f"{name} contains NaN or inf; metrics need finite points")
    return arr


def frechet_distance(P, Q) -> float:
    """Discrete Frechet distance between curves P (n, d) and Q (m, d).

    The coupling recursion of Eiter and Mannila (1994),
    ``c[i, j] = max(|P_i - Q_j|, min(c[i-1, j], c[i-1, j-1], c[i, j-1]))``,
    evaluated one anti-diagonal ``i + j = k`` at a time (`frechet_distances`).
    """
    return float(frechet_distances([P], [Q])[0])


def frechet_distances(Ps, Qs) -> np.ndarray:
    """Discrete Frechet distances of curve pairs (Ps[k], Qs[k]), all at once -> (K,).

    Every cell of an anti-diagonal ``i + j = k`` of the coupling depends only on the two previous
    diagonals, so each diagonal is one vectorised step over all pairs, padded to the longest
    curves (a pair's cells beyond its own lengths never reach its last cell). Only max and min
    touch the distances: each value is exactly the pairwise recursion's."""
    Ps, Qs = list(Ps), list(Qs)
    if len(Ps) != len(Qs) or not Ps:
        raise SkillError(f"{len(Ps)} curves P against {len(Qs)} curves Q; pass one or more pairs")
    Ps = [_curve("P", P) for P in Ps]
    Qs = [_curve("Q", Q) for Q in Qs]
    for P, Q in zip(Ps, Qs):
        if P.shape[1] != Q.shape[1]:
            raise SkillError(f"P is {P.shape[1]}-D and Q is {Q.shape[1]}-D; compare curves of one dimension")
    out, start = np.empty(len(Ps)), 0
    while start < len(Ps):   # in chunks whose padded distance grids stay within _FRECHET_CELLS
        stop, n, m = start, 0, 0
        while stop < len(Ps):
            n2, m2 = max(n, len(Ps[stop])), max(m, len(Qs[stop]))
            if stop > start and (stop + 1 - start) * n2 * m2 > _FRECHET_CELLS:
                break
            n, m, stop = n2, m2, stop + 1
        out[start:stop] = _frechet_sweep(Ps[start:stop], Qs[start:stop])
        start = stop
    return out


_FRECHET_CELLS = 1 << 24   # cells of the padded distance grids swept at once (128 MB of float64)


def _frechet_sweep(Ps, Qs) -> np.ndarray:
    """`frechet_distances` of checked pairs, all in one padded anti-diagonal sweep."""
    ns = np.array([len(P) for P in Ps])
    ms = np.array([len(Q) for Q in Qs])
    n, m, K = int(ns.max()), int(ms.max()), len(Ps)
    D = np.zeros((K, n, m))
    for k, (P, Q) in enumerate(zip(Ps, Qs)):
        D[k, :len(P), :len(Q)] = np.sqrt(((P[:, None, :] - Q[None, :, :]) ** 2).sum(-1))
    inf = np.inf
    # diagonals k-2 and k-1 of every pair, indexed by i, inf outside the band; the last cell of
    # pair p, (n_p - 1, m_p - 1), lies on diagonal n_p + m_p - 2
    c_prev2 = np.full((K, n), inf)
    c_prev = np.full((K, n), inf)
    c_prev[:, 0] = D[:, 0, 0]
    out = np.where(ns + ms == 2, D[:, 0, 0], np.nan)
    last = ns + ms - 2
    for k in range(1, n + m - 1):
        i = np.arange(max(0, k - m + 1), min(n - 1, k) + 1)
        j = k - i
        up = np.where(i >= 1, c_prev[:, np.maximum(i - 1, 0)], inf)            # (i-1, j): diagonal k-1
        left = np.where(j >= 1, c_prev[:, i], inf)                            # (i, j-1): diagonal k-1
        diag = np.where((i >= 1) & (j >= 1), c_prev2[:, np.maximum(i - 1, 0)], inf)   # (i-1, j-1): k-2
        c_new = np.full((K, n), inf)
        c_new[:, i] = np.maximum(D[:, i, j], np.minimum(np.minimum(up, left), diag))
        c_prev2, c_prev = c_prev, c_new
        done = last == k
        if done.any():
            out[done] = c_prev[done, ns[done] - 1]
    return out


def goal_distances(trajectory, goals) -> np.ndarray:
    """Minimum distance of a trajectory (T, d) to each goal (G, d) -> (G,)."""
    X = _curve("trajectory", trajectory)
    G = np.asarray(goals, dtype=float)
    if G.ndim == 1:
        G = G[None, :]
    G = _curve("goals", G)
    if G.shape[1] != X.shape[1]:
        raise SkillError(f"goals are {G.shape[1]}-D but the trajectory is {X.shape[1]}-D")
    return np.sqrt(((X[:, None, :] - G[None, :, :]) ** 2).sum(-1)).min(axis=0)


def final_displacement_error(trajectory, reference, frame: Frame | None = None) -> float:
    """Final-point error (FDE) of a trajectory against a reference, in a target frame.

    Args:
        trajectory: (T, d) generated positions in the global frame.
        reference: (T', d) reference trajectory (its last point is used) or a
            (d,) reference end point, in the global frame.
        frame: target frame in which the error is expressed,
            ``R^T (x_T - o) - R^T (y_T - o)``. A rigid frame preserves lengths,
            so the value equals the global end-point distance; the frame is
            accepted (and checked) so that callers state the protocol they
            follow.
    """
    X = _curve("trajectory", trajectory)
    ref = np.asarray(reference, dtype=float)
    if ref.ndim == 1:
        ref = ref[None, :]
    ref = _curve("reference", ref)
    if ref.shape[1] != X.shape[1]:
        raise SkillError(f"reference is {ref.shape[1]}-D but the trajectory is {X.shape[1]}-D")
    x_end, y_end = X[-1], ref[-1]
    if frame is not None:
        if not isinstance(frame, Frame):
            raise SkillError(f"frame is a {type(frame).__name__}; pass a skills.Frame")
        if frame.dim != X.shape[1]:
            raise SkillError(f"frame is {frame.dim}-D but the trajectory is {X.shape[1]}-D")
        x_end, y_end = frame.to_local(x_end), frame.to_local(y_end)
    return float(np.linalg.norm(x_end - y_end))


def mann_whitney_less(a, b) -> float:
    """p-value of the one-sided Mann-Whitney U test that `a` is stochastically
    lower than `b` (``scipy.stats.mannwhitneyu(a, b, alternative="less")``)."""
    from scipy.stats import mannwhitneyu

    a = np.asarray(a, dtype=float).ravel()
    b = np.asarray(b, dtype=float).ravel()
    if a.size == 0 or b.size == 0:
        raise SkillError(f"Mann-Whitney test needs two non-empty samples (got {a.size} and {b.size} values)")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise SkillError("Mann-Whitney test samples contain NaN or inf; drop failed runs explicitly first")
    if np.ptp(np.concatenate([a, b])) == 0.0:
        return 1.0  # all values tied: no evidence that a is lower
    return float(mannwhitneyu(a, b, alternative="less").pvalue)


def median_interval(values, groups, confidence: float = 0.95, n_resamples: int = 2000,
                    seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of ``median(values)``, resampling whole groups.

    Cases of one group (e.g. the held-out demos of one train/test split, which share a
    training set) are not independent, so the bootstrap draws groups with replacement
    and takes the median of all their cases (``scipy.stats.bootstrap`` over the group
    labels). Returns (low, high)."""
    from scipy.stats import bootstrap

    v = np.asarray(values, dtype=float).ravel()
    g = np.asarray(groups).ravel()
    if v.size != g.size:
        raise SkillError(f"{v.size} values but {g.size} group labels; pass one label per value")
    if not np.all(np.isfinite(v)):
        raise SkillError("median_interval values contain NaN or inf; drop failed runs explicitly first")
    if not 0.0 < confidence < 1.0:
        raise SkillError(f"confidence = {confidence}; pass a level in (0, 1), e.g. 0.95")
    labels = np.unique(g)
    if labels.size < 2:
        raise SkillError(f"{labels.size} group(s); a bootstrap interval needs cases from at least 2 groups")
    members = [v[g == lab] for lab in labels]

    def median_of(idx):
        return np.median(np.concatenate([members[i] for i in idx]))

    res = bootstrap((np.arange(labels.size),), median_of, vectorized=False, n_resamples=n_resamples,
                    confidence_level=confidence, method="percentile", rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)
