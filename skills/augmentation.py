"""The local policies' training data (Sec. III-C, eq. 6): each demo's transitions in a frame and,
beyond the paper, rest samples at its end and corrective augmentation for input coverage."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .policy import transitions


@dataclass(frozen=True)
class AugmentationConfig:
    """The local policies' training data beyond the demos' own transitions (beyond the paper)."""

    copies: int = 2                # perturbed copies of each demo (0: the paper's data)
    std: float = 0.25              # their perturbation, a fraction of the frame's spread of local positions
    horizon: int = 2               # correction horizon (samples) at the frame's origin ...
    horizon_far: int = 25          # ... growing to this at `far_distance` x spread and beyond
    far_distance: float = 0.5
    horizon_to_go: float = 0.4     # cap max(horizon, f k) k samples before the closest approach (0: none)
    end_rest: int = 20             # each demo's last state added this many times with a zero step (0: none)



def corrective_augmentation(local_positions: np.ndarray, phase: np.ndarray, rng: np.random.Generator,
                            copies: int, std: float, horizon) -> tuple[np.ndarray, np.ndarray]:
    """Perturbed states with corrective labels, for input coverage (as in ILoSA-style data
    augmentation).

    Each copy displaces every state of the demo by Gaussian noise of `std` in position (phi
    unchanged) and labels it with the demo's own step plus a pull back over `horizon` samples:
    ``Delta xi = (xi_{t+1} - xi_t) - (xi' - xi_t) / h``, ``Delta phi`` the demo's. At zero
    displacement that is the demo's step itself, so a sharp turn (a descent onto an object and
    the lift) is kept. `horizon` is an int or one per transition (T-1,): a short horizon corrects
    hard, a long one mostly carries the demo's velocity. Returns states and labels
    (copies * (T-1), d+1).
    """
    T, d = local_positions.shape
    idx = np.arange(T - 1)
    horizon = np.broadcast_to(np.asarray(horizon, dtype=int), idx.shape)
    ahead = np.minimum(idx + np.maximum(horizon, 1), T - 1)
    steps = np.maximum(ahead - idx, 1)[:, None]
    dphi = np.diff(phase)[:, None]
    Xs, Ys = [], []
    for _ in range(copies):
        delta = rng.normal(0.0, std, size=(T - 1, d))
        Xs.append(np.concatenate([local_positions[idx] + delta, phase[idx, None]], axis=1))
        Ys.append(np.concatenate([np.diff(local_positions, axis=0) - delta / steps, dphi], axis=1))
    return np.concatenate(Xs), np.concatenate(Ys)


def correction_horizons(local_positions: np.ndarray, spread: float, config: AugmentationConfig) -> np.ndarray:
    """The correction horizon (samples) of each transition of one demo in one frame:
    `horizon` at the frame's origin, growing to `horizon_far` at `far_distance` x `spread` and
    beyond; with `horizon_to_go` f > 0, at most max(horizon, rint(f k)) k samples before the
    demo's closest approach to the origin (a rollout pushed off the demo meets it before the
    origin, rather than cutting the corner the demo turns there)."""
    c = config
    near = np.minimum(1.0, np.linalg.norm(local_positions[:-1], axis=1) / (c.far_distance * spread))
    horizon = np.rint(c.horizon + (c.horizon_far - c.horizon) * near)
    if c.horizon_to_go > 0:
        to_go = int(np.argmin(np.linalg.norm(local_positions, axis=1))) - np.arange(len(local_positions) - 1)
        capped = np.maximum(c.horizon, np.rint(c.horizon_to_go * to_go))
        horizon = np.where(to_go > 0, np.minimum(horizon, capped), horizon)
    return horizon


def policy_data(local_positions: list, phases: list, config: AugmentationConfig, rng: np.random.Generator):
    """One frame's training data from aligned demos (lists of local positions (T, d) and phases
    (T,)): their transitions (eq. 6), `end_rest` rest samples of each demo's last state and the
    corrective augmentation. Returns states X (N, d+1) and transitions Y (N, d+1)."""
    c = config
    spread = np.concatenate(local_positions).std(0).mean()
    Xs, Ys = [], []
    for loc, phase in zip(local_positions, phases):
        X, Y = transitions(loc, phase)
        Xs.append(X), Ys.append(Y)
        if c.end_rest:
            rest = np.repeat(np.concatenate([loc[-1], phase[-1:]])[None], c.end_rest, axis=0)
            Xs.append(rest), Ys.append(np.zeros_like(rest))
        if c.copies and c.std > 0:
            Xa, Ya = corrective_augmentation(loc, phase, rng, c.copies, c.std * spread,
                                             correction_horizons(loc, spread, c))
            Xs.append(Xa), Ys.append(Ya)
    return np.concatenate(Xs), np.concatenate(Ys)
