"""Task families of the evaluation suite (`skills.suite`): generators of 2-D multi-frame tasks and
readers of recorded ones, each with its own validation and test seeds.

A family hands out *problems*: the demonstrations a method trains on, how many of them the
paper's split gives to the relevance, and the cases it is scored on (a start, the frames, the
reference trajectory and the goals). Validation problems choose settings; test problems give
the figures. Their seeds never overlap.

Synthetic families (`PathFamily`) share one generator, set by a `PathSpec`:

* frame origins uniform in ``[1, 9]^2``, pairwise at least `min_distance` apart, the start near
  the global origin, each frame's approach axis along the line of sight to it (+-60 deg);
* the path leaves the start, and at each frame runs along the frame's approach axis through
  the frame's goal point (its origin, or a point beside it with `pass_offset`), then leaves along
  the departure axis; between frames a transit curve of the spec's `transit` kind;
* a demonstration is that path with +-20 % variation of its free shape parameters, Gaussian noise
  of std 0.01, the spec's timing profile and standstills; the *expert* (the test reference) is the
  path without variation at constant speed.

``two-frame`` and ``three-frame`` are the paper's tasks (`skills.tasks`); the others change one
structural property each: a frame passed at a distance, a full stop, a corner approached along
another axis, four frames, and transits that are arcs, polylines or multi-knot splines.
"""

from __future__ import annotations

import os
import pathlib
from dataclasses import dataclass

import numpy as np

from .benchmark import Case
from .demos import Demonstration
from .errors import SkillError, SkillFileError
from .frames import Frame

TRANSITS = ("hermite", "arc", "corner", "spline")
TIMINGS = ("fluctuating", "min-jerk")
NOISE_STD = 0.01
VARIATION = 0.2
ANGLE_PERTURBATION = np.deg2rad(60.0)


@dataclass(frozen=True)
class Problem:
    """One training set and the cases scored after training on it.

    `n_relevance`: how many of the last `demos` the paper's split holds out for the relevance."""

    demos: list
    n_relevance: int
    cases: list
    name: str = ""


@dataclass(frozen=True)
class PathSpec:
    """The structure of a synthetic 2-D family."""

    n_frames: int = 2
    approach: tuple = (1.0, 0.0)       # local direction of travel into each frame's goal point
    depart: tuple = (1.0, 0.0)         # local direction of travel out of it
    pass_offset: tuple = (0.0, 0.0)    # goal point in each frame's coordinates (the path passes it)
    approach_length: float = 0.8       # straight run into and out of each goal point
    transit: str = "hermite"           # curve between frames: one of TRANSITS
    timing: str = "fluctuating"        # speed profile: one of TIMINGS
    dwell: tuple = (0, 0)              # standstill samples at each goal point (min, max; 0: none)
    dwell_probability: float = 1.0
    samples: tuple = (180, 220)
    min_distance: float = 3.0


def _unit(v):
    v = np.asarray(v, float)
    return v / max(np.linalg.norm(v), 1e-12)


def _normal(v):
    return np.array([-v[1], v[0]])


def _hermite(p0, p1, m0, m1, s):
    s = s[:, None]
    return ((2 * s**3 - 3 * s**2 + 1) * p0 + (s**3 - 2 * s**2 + s) * m0 + (-2 * s**3 + 3 * s**2) * p1
            + (s**3 - s**2) * m1)


def _transit(kind, p0, t0, p1, t1, vary, n=400):
    """A curve p0 -> p1 leaving along the unit tangent t0 and (where the kind allows) arriving
    along t1; `vary()` returns a factor near 1 (exactly 1 for the expert)."""
    chord = p1 - p0
    L = float(np.linalg.norm(chord))
    s = np.linspace(0.0, 1.0, n)
    if kind == "hermite":
        return _hermite(p0, p1, t0 * L * vary(), t1 * L * vary(), s)
    if kind == "arc":
        # a circular arc from p0 to p1 that leaves at most 70 deg off the chord (a corner at p0 where
        # t0 turns further), then a corner onto t1 at p1
        u = _unit(chord)
        turn = np.clip(np.arctan2(u[0] * t0[1] - u[1] * t0[0], u @ t0), -np.deg2rad(70), np.deg2rad(70))
        t0 = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]]) @ u
        nrm = _normal(t0)
        denom = 2.0 * float(chord @ nrm)
        if abs(denom) < 1e-9 * L:
            return p0 + s[:, None] * chord
        radius = float(chord @ chord) / denom * vary()
        center = p0 + radius * nrm
        a0 = np.arctan2(*(p0 - center)[::-1])
        a1 = np.arctan2(*(p1 - center)[::-1])
        sweep = (a1 - a0) % (2 * np.pi) if radius > 0 else -((a0 - a1) % (2 * np.pi))
        ang = a0 + s * sweep
        pts = center + abs(radius) * np.stack([np.cos(ang), np.sin(ang)], 1)
        # the varied radius misses p1 slightly: a linear correction keeps the end point
        return pts + s[:, None] * (p1 - pts[-1])
    if kind == "corner":
        # straight lines through one via point beside the chord's middle
        via = p0 + 0.5 * vary() * chord + 0.25 * (vary() - 0.4) * L * _normal(_unit(chord))
        k = n // 2
        first = p0 + np.linspace(0, 1, k)[:, None] * (via - p0)
        return np.concatenate([first, via + np.linspace(0, 1, n - k + 1)[1:, None] * (p1 - via)])
    if kind == "spline":
        from scipy.interpolate import CubicSpline

        u = _unit(chord)
        nrm = _normal(u)
        knots = [p0, p0 + chord / 3 + 0.2 * vary() * L * nrm, p0 + 2 * chord / 3 - 0.2 * vary() * L * nrm, p1]
        tk = np.array([0.0, 1 / 3, 2 / 3, 1.0])
        cs = CubicSpline(tk, np.stack(knots), bc_type=((1, t0 * L), (1, t1 * L)))
        return cs(s)
    raise SkillError(f"unknown transit {kind!r}; choose one of {TRANSITS}")


def _line(a, b, n=60):
    return a + np.linspace(0.0, 1.0, n)[1:, None] * (b - a)


def sample_frames(spec: PathSpec, rng) -> tuple[np.ndarray, list[Frame]]:
    """A start (2,) and `spec.n_frames` frames, each turned so that its approach axis points
    along the line of sight to it (+-60 deg)."""
    start = rng.normal(0.0, 0.3, size=2)
    for _ in range(10000):
        origins = rng.uniform(1.0, 9.0, size=(spec.n_frames, 2))
        d = np.linalg.norm(origins[:, None] - origins[None], axis=-1)[np.triu_indices(spec.n_frames, 1)]
        if spec.n_frames == 1 or d.min() >= spec.min_distance:
            break
    else:  # pragma: no cover - far below the rejection rate
        raise SkillError("could not place the frames apart; lower min_distance")
    offset = np.arctan2(spec.approach[1], spec.approach[0])
    frames, prev = [], start
    for o in origins:
        sight = np.arctan2(o[1] - prev[1], o[0] - prev[0])
        frames.append(Frame.from_angle(o, sight - offset + rng.uniform(-ANGLE_PERTURBATION, ANGLE_PERTURBATION)))
        prev = o
    return start, frames


def goal_points(spec: PathSpec, frames) -> np.ndarray:
    """The points the path passes in each frame, in global coordinates (M, 2)."""
    return np.stack([f.to_global(np.asarray(spec.pass_offset, float)[None])[0] for f in frames])


def _path(spec: PathSpec, start, frames, rng):
    """Dense polyline of the path and the index on it of each goal point."""
    def vary():
        return 1.0 if rng is None else rng.uniform(1 - VARIATION, 1 + VARIATION)

    goals = goal_points(spec, frames)
    pieces, idx, count = [np.asarray(start, float)[None]], [], 1
    pos, tangent = np.asarray(start, float), None
    for k, (f, g) in enumerate(zip(frames, goals)):
        a, e = f.rotation @ _unit(spec.approach), f.rotation @ _unit(spec.depart)
        pre = g - spec.approach_length * vary() * a
        t0 = _unit(pre - pos) if tangent is None else tangent
        pieces += [_transit(spec.transit, pos, t0, pre, a, vary)[1:], _line(pre, g)]
        count += len(pieces[-2]) + len(pieces[-1])
        idx.append(count - 1)
        if k < len(frames) - 1:
            post = g + spec.approach_length * vary() * e
            pieces.append(_line(g, post))
            count += len(pieces[-1])
            pos, tangent = post, e
    return np.concatenate(pieces), idx


def _arc_length(path):
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def _speed(spec: PathSpec, su, goal_s, rng):
    """Speed over arc length (relative): the fluctuating profile of `skills.tasks`, or a
    minimum-jerk bell per stretch between goal points (zero speed at each of them)."""
    if spec.timing == "fluctuating":
        u = su / su[-1]
        speed = np.ones_like(u)
        for k in range(1, 4):
            speed += rng.uniform(-0.3, 0.3) / k * np.sin(2 * np.pi * k * u + rng.uniform(0, 2 * np.pi))
        for s in goal_s:
            speed *= 1.0 - 0.6 * np.exp(-0.5 * ((su - s) / 0.6) ** 2)
        return np.clip(speed, 0.15, None)
    if spec.timing == "min-jerk":
        edges = np.concatenate([[0.0], goal_s, [su[-1]]])
        edges = np.unique(edges)
        speed = np.empty_like(su)
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = (su >= lo) & (su <= hi)
            z = (su[sel] - lo) / max(hi - lo, 1e-12)
            peak = rng.uniform(0.8, 1.2)
            speed[sel] = peak * (30 * z**2 * (1 - z) ** 2 * (1 + 0.3 * rng.uniform(-1, 1) * (z - 0.5)))
        return np.clip(speed, 0.08, None)
    raise SkillError(f"unknown timing {spec.timing!r}; choose one of {TIMINGS}")


def trajectory(spec: PathSpec, start, frames, rng=None, n_samples=None) -> np.ndarray:
    """The path of `spec` from `start` through `frames` (T, 2): with ``rng=None`` the expert
    (no variation, constant speed, 200 samples unless `n_samples`), else one demonstration."""
    path, idx = _path(spec, start, frames, rng)
    s = _arc_length(path)
    if rng is None:
        targets = np.linspace(0.0, s[-1], n_samples or 200)
        return np.stack([np.interp(targets, s, path[:, j]) for j in range(2)], 1)
    T = n_samples or int(rng.integers(spec.samples[0], spec.samples[1] + 1))
    dwell = [int(rng.integers(spec.dwell[0], spec.dwell[1] + 1))
             if spec.dwell[1] > 0 and rng.uniform() < spec.dwell_probability else 0 for _ in idx]
    su = np.linspace(0.0, s[-1], 4000)
    speed = _speed(spec, su, s[idx], rng)
    t_of_s = np.concatenate([[0.0], np.cumsum(np.diff(su) / (0.5 * (speed[1:] + speed[:-1])))])
    targets = np.interp(np.linspace(0.0, t_of_s[-1], T - sum(dwell)), t_of_s, su)
    out, last = [], 0
    for i, p in zip(idx, dwell):
        k = int(np.searchsorted(targets, s[i]))
        out += [targets[last:k], np.full(p, s[i])]
        last = k
    out.append(targets[last:])
    targets = np.concatenate(out)
    pos = np.stack([np.interp(targets, s, path[:, j]) for j in range(2)], 1)
    return pos + rng.normal(0.0, NOISE_STD, size=pos.shape)


@dataclass(frozen=True)
class PathFamily:
    """A synthetic family: `n_demos` demonstrations in random configurations per problem
    (`n_relevance` of them the paper's relevance demos), scored against the expert in fresh
    configurations."""

    name: str
    description: str
    spec: PathSpec
    n_demos: int = 15
    n_relevance: int = 5
    goal_tolerance: float = 0.2
    validation_seeds: tuple = (1000,)
    test_seeds: tuple = (0, 1)
    validation_cases: int = 20
    test_cases: int = 25
    kind: str = "synthetic"

    def generator(self):
        return _SpecGenerator(self.spec)

    def problems(self, stage: str, quick: bool = False) -> list[Problem]:
        seeds, n_cases = _stage(self, stage)
        gen = self.generator()
        if quick:
            seeds, n_cases = seeds[:1], 4
        n_demos = 6 if quick else self.n_demos
        n_rel = 2 if quick else self.n_relevance
        out = []
        for seed in seeds:
            rng = np.random.default_rng([seed, 11])
            demos = []
            for _ in range(n_demos):
                start, frames = gen.configuration(rng)
                demos.append(Demonstration(gen.demonstrate(start, frames, rng), frames))
            crng = np.random.default_rng([seed, 12])
            cases = []
            for _ in range(n_cases):
                start, frames = gen.configuration(crng)
                cases.append(Case(start, frames, gen.expert(start, frames), gen.goals(frames)))
            out.append(Problem(demos, n_rel, cases, name=f"{self.name} seed {seed}"))
        return out


def _stage(family, stage):
    if stage == "validation":
        return tuple(family.validation_seeds), getattr(family, "validation_cases", None)
    if stage == "test":
        return tuple(family.test_seeds), getattr(family, "test_cases", None)
    raise SkillError(f"stage {stage!r}; choose 'validation' or 'test'")


class _SpecGenerator:
    def __init__(self, spec):
        self.spec = spec

    def configuration(self, rng):
        return sample_frames(self.spec, rng)

    def demonstrate(self, start, frames, rng):
        return trajectory(self.spec, start, frames, rng)

    def expert(self, start, frames):
        return trajectory(self.spec, start, frames)

    def goals(self, frames):
        return goal_points(self.spec, frames)


class _PaperTaskGenerator:
    """The paper's tasks through `skills.tasks` (their own generator, unchanged)."""

    def __init__(self, task):
        self.task = task

    def configuration(self, rng):
        from . import tasks

        c = tasks._sample_configuration(rng, tasks.task_frames(self.task))
        return c.start, c.frames

    def demonstrate(self, start, frames, rng):
        from . import tasks

        return tasks.demonstrate(self.task, start, frames, int(rng.integers(0, 2**31 - 1))).positions

    def expert(self, start, frames):
        from . import tasks

        return tasks.expert_trajectory(self.task, start, frames)

    def goals(self, frames):
        return np.stack([f.origin for f in frames])


@dataclass(frozen=True)
class PaperFamily(PathFamily):
    task: str = "two-frame"

    def generator(self):
        return _PaperTaskGenerator(self.task)


@dataclass(frozen=True)
class RecordedFamily:
    """Recorded demonstrations (pbdlib's mouse-drawn sets): each problem trains on a random
    `train_sizes` subset and is scored against the held-out demos (Frechet, and FDE in the
    target frame); the goal is the held-out demo's end point."""

    name: str
    description: str
    filename: str
    train_sizes: tuple = (5, 6, 7)
    n_relevance: int = 2
    goal_tolerance: float = 5.0
    target_frame: int = 1
    validation_seeds: tuple = (101, 102, 103, 104)
    test_seeds: tuple = tuple(range(8))
    kind: str = "recorded"
    data_dir: str | None = None

    def path(self) -> pathlib.Path:
        root = self.data_dir or os.environ.get("TPGP_DATA_DIR") or \
            pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "data" / "pbdlib"
        return pathlib.Path(root) / self.filename

    def available(self) -> bool:
        return self.path().exists()

    def demos(self) -> list[Demonstration]:
        return load_pbdlib(self.path())

    def problems(self, stage: str, quick: bool = False) -> list[Problem]:
        seeds = _stage(self, stage)[0]
        if quick:
            seeds = seeds[:1]
        demos = self.demos()
        out = []
        for seed in seeds:
            rng = np.random.default_rng([seed, 21])
            n_train = int(rng.choice([n for n in self.train_sizes if n < len(demos)]))
            perm = rng.permutation(len(demos))
            train, held = sorted(perm[:n_train].tolist()), sorted(perm[n_train:].tolist())
            cases = [Case(demos[i].positions[0].copy(), list(demos[i].frames), demos[i].positions,
                          demos[i].positions[-1:].copy(), target_frame=self.target_frame) for i in held]
            out.append(Problem([demos[i] for i in train], self.n_relevance, cases, name=f"{self.name} split {seed}"))
        return out


def load_pbdlib(path) -> list[Demonstration]:
    """Demonstrations of a pbdlib set converted to `.npz` (keys ``x_i``, ``A_i``, ``b_i``; see the
    data README): positions (T, d), frames ``Frame(b_i[m], A_i[m])`` with A_i (M, d, d) and b_i
    (M, d). No pickle is loaded; a damaged or malformed file is a `SkillFileError` (a bad demo a
    `DemonstrationError` or `FrameError`) that names the key."""
    from .errors import DemonstrationError, FrameError
    from .npz import NpzReader, file_path

    path = file_path(path, "pbdlib data")
    if not os.path.exists(path):
        raise SkillFileError(f"{path} does not exist; set TPGP_DATA_DIR to the folder holding pbdlib's .npz "
                             "files (../shared/data/pbdlib beside the checkout)")
    with NpzReader(path, "a pbdlib .npz") as data:
        files, demos, i = data.files, [], 0
        while f"x_{i}" in files:
            for key in (f"A_{i}", f"b_{i}"):
                if key not in files:
                    raise SkillFileError(f"{path} lacks '{key}'; every demo needs x_i, A_i and b_i")
            A, b = data.numbers(f"A_{i}", 3), data.numbers(f"b_{i}", 2)
            if len(A) != len(b):
                raise SkillFileError(f"{path}: A_{i} holds {len(A)} frames but b_{i} {len(b)}; give one A and one b "
                                     "per frame")
            try:
                demos.append(Demonstration(data[f"x_{i}"], [Frame(o, R) for o, R in zip(b, A)]))
            except (DemonstrationError, FrameError) as e:
                raise type(e)(f"{path}, demo {i}: {e}") from None
            i += 1
    if not demos:
        raise SkillFileError(f"{path} has no 'x_0' key; a pbdlib set has keys x_i, A_i and b_i")
    return demos


FAMILIES = {f.name: f for f in (
    PaperFamily("two-frame", "the paper's task: through frame 1 along its x-axis, then into frame 2",
                PathSpec(n_frames=2), task="two-frame"),
    PaperFamily("three-frame", "the paper's task with three frames visited in turn",
                PathSpec(n_frames=3), task="three-frame"),
    PathFamily("pass-by", "frame 1 passed 0.6 beside its origin (along its y-axis), then into frame 2; "
                          "transits are circular arcs",
               PathSpec(n_frames=2, pass_offset=(0.0, 0.6), transit="arc")),
    PathFamily("dwell", "a full stop of 20-40 samples at each frame, minimum-jerk timing between them, "
                        "multi-knot spline transits",
               PathSpec(n_frames=2, timing="min-jerk", dwell=(20, 40), transit="spline")),
    PathFamily("corner", "each of three frames approached along its y-axis and left along its x-axis "
                         "(a right-angle turn at the origin); straight transits through a via point",
               PathSpec(n_frames=3, approach=(0.0, 1.0), depart=(1.0, 0.0), transit="corner")),
    PathFamily("four-frame", "four frames visited in turn, multi-knot spline transits",
               PathSpec(n_frames=4, transit="spline", samples=(230, 270), min_distance=2.5)),
    RecordedFamily("reach-target", "pbdlib's 9 mouse-drawn reaches from a start frame to a rotated target frame",
                   "reach_target.npz"),
    RecordedFamily("tp-hmm-reg", "pbdlib's 8 mouse-drawn demos between two frames that move (no rotation)",
                   "tp_hmm_reg.npz", train_sizes=(5, 6)),
)}


def family(name: str):
    """The family called `name` (see `FAMILIES`)."""
    if name not in FAMILIES:
        raise SkillError(f"unknown task family {name!r}; choose from {sorted(FAMILIES)}")
    return FAMILIES[name]
