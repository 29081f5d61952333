"""The paper's simulated 2-D tasks (Sec. IV), generated with a seed.

Two tasks: ``two-frame`` (approach the origin of frame 1 along its x-axis, leave
along it, then approach frame 2 the same way) and ``three-frame`` (the same
with three frames visited in order).

A configuration is a start position and the frames:

* frame origins uniform in ``[1, 9]^2``, pairwise at least 3 apart;
* the start near the global origin (std 0.3);
* each frame's x-axis points along the line of sight to it (from the start for
  frame 1, from the previous frame's origin for the others), perturbed
  uniformly by +-60 deg.

The expert path curves (cubic Hermite) to a point ``APPROACH = 0.8`` before
frame 1 on its negative x-axis, goes straight through the origin and on for the
same distance along the x-axis, curves to the point 0.8 before frame 2, and
ends at frame 2's origin (frame 3's for the three-frame task).

Demonstrations imitate a human drawing with a mouse: random speed profile
(smooth random fluctuation, slowing near the frames), pauses at the frames
(probability 0.5 each, 3-15 samples), +-20 % path variation (tangent lengths,
approach distance and a lateral bulge of each curved segment), Gaussian noise
of std 0.01 and 180-220 samples. The expert trajectory of a configuration
(``expert_trajectory(..., seed=None)``) is the same path without variation,
pauses or noise, at constant speed: the reference for test configurations.

Every demonstration carries the extra ``gripper`` (T, 1): 1 (open) until the
path reaches frame 1's origin, 0 (closed) until it reaches the last frame,
then 1 again, as a pick-and-place would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .demos import Demonstration
from .errors import SkillError
from .frames import Frame

TASKS = {"two-frame": 2, "three-frame": 3}
WORKSPACE = (1.0, 9.0)
MIN_FRAME_DISTANCE = 3.0
START_STD = 0.3
ANGLE_PERTURBATION = np.deg2rad(60.0)
APPROACH = 0.8
PATH_VARIATION = 0.2
NOISE_STD = 0.01
SAMPLES = (180, 220)
EXPERT_SAMPLES = 200


@dataclass
class Configuration:
    """A start position (d,) and the task's frames."""

    start: np.ndarray
    frames: list[Frame]

    def __iter__(self):  # allows ``start, frames = config``
        return iter((self.start, self.frames))

    @property
    def goals(self) -> np.ndarray:
        """The frame origins (M, d), the goals of the task in order."""
        return np.stack([f.origin for f in self.frames])


def task_frames(task: str) -> int:
    """Number of frames of a task name ("two-frame", "three-frame"; "_" also accepted)."""
    key = str(task).replace("_", "-")
    if key not in TASKS:
        raise SkillError(f"unknown task '{task}'; choose one of {sorted(TASKS)}")
    return TASKS[key]


def _sample_configuration(rng: np.random.Generator, n_frames: int) -> Configuration:
    start = rng.normal(0.0, START_STD, size=2)
    for _ in range(10000):
        origins = rng.uniform(*WORKSPACE, size=(n_frames, 2))
        dists = np.linalg.norm(origins[:, None] - origins[None], axis=-1)
        if n_frames == 1 or np.min(dists[np.triu_indices(n_frames, 1)]) >= MIN_FRAME_DISTANCE:
            break
    else:  # pragma: no cover - the rejection rate is far below this
        raise SkillError("could not place frames at least 3 apart; this should not happen")
    frames, prev = [], start
    for o in origins:
        sight = np.arctan2(o[1] - prev[1], o[0] - prev[0])
        frames.append(Frame.from_angle(o, sight + rng.uniform(-ANGLE_PERTURBATION, ANGLE_PERTURBATION)))
        prev = o
    return Configuration(start, frames)


def sample_configurations(task: str, n: int, seed: int) -> list[Configuration]:
    """`n` random configurations (start, frames) of `task`, seeded."""
    n_frames = task_frames(task)
    if int(n) < 1:
        raise SkillError(f"asked for {n} configurations; ask for at least 1")
    rng = np.random.default_rng(seed)
    return [_sample_configuration(rng, n_frames) for _ in range(int(n))]


def _hermite(p0, p1, m0, m1, n, bulge=0.0):
    """Cubic Hermite curve p0 -> p1 with end tangents m0, m1 (scaled by the
    chord), n points, plus a lateral bulge (fraction of the chord) at mid-way."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    chord = p1 - p0
    length = np.linalg.norm(chord)
    normal = np.array([-chord[1], chord[0]]) / max(length, 1e-12)
    bump = bulge * length * 4 * s * (1 - s) * np.sin(np.pi * s)  # zero slope at both ends
    return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1 + bump * normal


def _path(start, frames, rng=None) -> tuple[np.ndarray, list[int]]:
    """Dense polyline of the (possibly varied) expert path and the indices of the
    frame origins on it."""
    def vary():
        return 1.0 if rng is None else rng.uniform(1 - PATH_VARIATION, 1 + PATH_VARIATION)

    def bulge():
        return 0.0 if rng is None else rng.uniform(-PATH_VARIATION, PATH_VARIATION) * 0.25

    pieces, origin_idx, count = [], [], 0
    pos, tangent = np.asarray(start, float), None
    for k, f in enumerate(frames):
        e = f.rotation[:, 0]
        pre = f.origin - APPROACH * vary() * e
        chord = np.linalg.norm(pre - pos)
        m0 = (pre - pos) / max(chord, 1e-12) if tangent is None else tangent
        curve = _hermite(pos, pre, m0 * chord * vary(), e * chord * vary(), 400, bulge())
        line_in = pre + np.linspace(0, 1, 60)[1:, None] * (f.origin - pre)
        pieces += [curve, line_in]
        count += len(curve) + len(line_in)
        origin_idx.append(count - 1)
        if k < len(frames) - 1:
            post = f.origin + APPROACH * vary() * e
            line_out = f.origin + np.linspace(0, 1, 60)[1:, None] * (post - f.origin)
            pieces.append(line_out)
            count += len(line_out)
            pos, tangent = post, e
    return np.concatenate(pieces), origin_idx


def _arc_length(path):
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def expert_trajectory(task: str, start, frames, seed: int | None = None,
                      n_samples: int | None = None) -> np.ndarray:
    """Trajectory (T, 2) of `task` from `start` through `frames`.

    With ``seed=None``: the expert path at constant speed with
    ``n_samples`` (default 200) samples, no noise (the paper's "automatically
    generated expert trajectories"). With a seed: a human-like demonstration
    path (see the module docstring), 180-220 samples unless `n_samples` is given.
    """
    n_frames = task_frames(task)
    frames = list(frames)
    if len(frames) != n_frames:
        raise SkillError(f"task '{task}' has {n_frames} frames but {len(frames)} were given")
    start = np.asarray(start, dtype=float)
    if start.shape != (2,) or any(f.dim != 2 for f in frames):
        raise SkillError("the 2-D tasks need a (2,) start and 2-D frames")
    return _trajectory(start, frames, None if seed is None else np.random.default_rng(seed), n_samples)[0]


def _trajectory(start, frames, rng, n_samples=None):
    path, origin_idx = _path(start, frames, rng)
    s = _arc_length(path)
    total = s[-1]
    if rng is None:
        T = n_samples or EXPERT_SAMPLES
        targets = np.linspace(0.0, total, T)
        pos = np.stack([np.interp(targets, s, path[:, j]) for j in range(2)], axis=1)
        return pos, [int(np.searchsorted(targets, s[i])) for i in origin_idx]
    T = n_samples or int(rng.integers(SAMPLES[0], SAMPLES[1] + 1))
    # Pauses at the frame origins take samples away from moving.
    pauses = [int(rng.integers(3, 16)) if rng.uniform() < 0.5 else 0 for _ in origin_idx]
    n_move = T - sum(pauses)
    # Speed over the path: a smooth random fluctuation, slower near the frames.
    u = np.linspace(0.0, 1.0, 2000)
    speed = np.ones_like(u)
    for k in range(1, 4):
        speed += rng.uniform(-0.3, 0.3) / k * np.sin(2 * np.pi * k * u + rng.uniform(0, 2 * np.pi))
    su = u * total
    for i in origin_idx:
        speed *= 1.0 - 0.6 * np.exp(-0.5 * ((su - s[i]) / 0.6) ** 2)
    speed = np.clip(speed, 0.15, None)
    # time needed to cover each bit of path is ds / speed; invert to sample evenly in time
    t_of_s = np.concatenate([[0.0], np.cumsum(np.diff(su) / (0.5 * (speed[1:] + speed[:-1])))])
    targets_s = np.interp(np.linspace(0.0, t_of_s[-1], n_move), t_of_s, su)
    # insert the pauses where the path passes the origins
    out, origin_samples, last = [], [], 0
    for i, p in zip(origin_idx, pauses):
        k = int(np.searchsorted(targets_s, s[i]))
        out.append(targets_s[last:k])
        out.append(np.full(p, s[i]))
        origin_samples.append(sum(len(o) for o in out) - 1 if p else sum(len(o) for o in out))
        last = k
    out.append(targets_s[last:])
    targets_s = np.concatenate(out)
    pos = np.stack([np.interp(targets_s, s, path[:, j]) for j in range(2)], axis=1)
    pos += rng.normal(0.0, NOISE_STD, size=pos.shape)
    return pos, origin_samples


def demonstrate(task: str, start, frames, seed: int) -> Demonstration:
    """One human-like demonstration of `task` in the configuration (start, frames)."""
    n_frames = task_frames(task)
    frames = list(frames)
    if len(frames) != n_frames:
        raise SkillError(f"task '{task}' has {n_frames} frames but {len(frames)} were given")
    rng = np.random.default_rng(seed)
    pos, origin_samples = _trajectory(np.asarray(start, float), frames, rng)
    T = len(pos)
    gripper = np.ones((T, 1))
    gripper[origin_samples[0]:origin_samples[-1]] = 0.0
    return Demonstration(pos, frames, extras={"gripper": gripper})


def generate(task: str, n_demos: int, seed: int) -> list[Demonstration]:
    """`n_demos` demonstrations of `task` in random configurations, seeded."""
    if int(n_demos) < 1:
        raise SkillError(f"asked for {n_demos} demonstrations; ask for at least 1")
    configs = sample_configurations(task, n_demos, seed)
    seeds = np.random.default_rng([seed, 1]).integers(0, 2**31 - 1, size=len(configs))
    return [demonstrate(task, c.start, c.frames, int(s)) for c, s in zip(configs, seeds)]


def two_frame(n_demos: int = 10, seed: int = 0) -> list[Demonstration]:
    """Demonstrations of the two-frame task (frame 1, then frame 2)."""
    return generate("two-frame", n_demos, seed)


def three_frame(n_demos: int = 10, seed: int = 0) -> list[Demonstration]:
    """Demonstrations of the three-frame task (frames 1, 2, 3 in order)."""
    return generate("three-frame", n_demos, seed)


def configuration_of(demo: Demonstration) -> Configuration:
    """The configuration a demonstration was recorded in (its first sample, its frames)."""
    return Configuration(demo.positions[0].copy(), list(demo.frames))
