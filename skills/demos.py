"""Demonstrations and demonstration sets, with their on-disk `.npz` schema.

Schema of a demonstration-set file (version 1), written by
`save_demonstrations` and read by `load_demonstrations` with
``allow_pickle=False``; a real robot's recorder can write the same keys:

=========================  ==============  ==========================================
key                        shape / dtype   meaning
=========================  ==============  ==========================================
``schema``                 () str          ``"tpgp.demonstrations"``
``schema_version``         () int          ``1``
``n_demos``                () int          N
``frame_names``            (M,) str        optional names of the M reference frames
``positions_{i}``          (T_i, d) float  positions in the global frame, fixed rate
``frame_origins_{i}``      (M, d) float    frame origins in the global frame
``frame_rotations_{i}``    (M, d, d)       frame rotations (columns = frame axes)
``extra_{i}__{name}``      (T_i, k) float  optional per-sample extras (gripper, quat)
``dt_{i}``                 () float        optional sample period in seconds
=========================  ==============  ==========================================

Frames are recorded once before each demonstration and held fixed during it,
as in the paper (Sec. III-A).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .checks import describe, real_array, real_number
from .errors import DemonstrationError, FrameError, SkillFileError
from .frames import Frame
from .npz import NpzReader, file_path

MIN_SAMPLES = 10
SCHEMA = "tpgp.demonstrations"
SCHEMA_VERSION = 1


@dataclass(eq=False)
class Demonstration:
    """One demonstration: positions ``(T, d)`` in the global frame, the poses of
    the M reference frames recorded before it, and optional extras
    ``{name: (T, k)}`` (gripper width, orientation quaternion, ...) that follow
    the positions through alignment.

    Progress is ``phi = index / (T - 1)`` (Sec. III-A).
    """

    positions: np.ndarray
    frames: list[Frame]
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    dt: float | None = None

    def __post_init__(self):
        pos = real_array(self.positions, "demonstration positions", DemonstrationError)
        if pos.ndim != 2:
            raise DemonstrationError(
                f"demonstration positions have shape {pos.shape}; pass a (T, d) array")
        T, d = pos.shape
        if d not in (2, 3):
            raise DemonstrationError(
                f"demonstration positions are {d}-D; TPGP learns 2-D or 3-D positions")
        if T < MIN_SAMPLES:
            raise DemonstrationError(
                f"demonstration has {T} sample{'s' if T != 1 else ''}; at least {MIN_SAMPLES} are needed")
        bad = ~np.all(np.isfinite(pos), axis=1)
        if bad.any():
            raise DemonstrationError(
                f"demonstration has non-finite positions at sample(s) {np.flatnonzero(bad)[:10].tolist()}; "
                "remove or interpolate them before learning")
        if isinstance(self.frames, (Frame, str, bytes, dict, np.ndarray)) or not hasattr(self.frames, "__iter__"):
            raise DemonstrationError(f"demonstration frames are {describe(self.frames)}; pass a list of skills.Frame")
        frames = list(self.frames)
        if not frames:
            raise DemonstrationError("demonstration has no reference frames; pass at least one Frame")
        for m, f in enumerate(frames):
            if not isinstance(f, Frame):
                raise DemonstrationError(f"frame {m} is a {type(f).__name__}; pass skills.Frame objects")
            if f.dim != d:
                raise DemonstrationError(
                    f"frame {m} is {f.dim}-D but the positions are {d}-D; use frames of the positions' dimension")
        if self.extras is not None and not isinstance(self.extras, Mapping):
            raise DemonstrationError(f"demonstration extras are {describe(self.extras)}; pass a dict "
                                     "{name: (T, k) array}")
        extras = {}
        for name, value in (self.extras or {}).items():
            if not isinstance(name, str):
                raise DemonstrationError(f"extra name {name!r} is a {type(name).__name__}; name each extra with a text")
            arr = real_array(value, f"extra '{name}'", DemonstrationError)
            if arr.ndim == 1:
                arr = arr[:, None]
            if arr.ndim != 2 or arr.shape[0] != T:
                raise DemonstrationError(
                    f"extra '{name}' has shape {np.shape(arr)}; it must have one row per sample, ({T}, k)")
            if not np.all(np.isfinite(arr)):
                raise DemonstrationError(f"extra '{name}' contains NaN or inf; clean it before learning")
            extras[str(name)] = arr
        dt = self.dt
        if dt is not None:
            dt = real_number(dt, "dt", DemonstrationError)
            if not (np.isfinite(dt) and dt > 0):
                raise DemonstrationError(f"dt = {self.dt}; the sample period must be a positive number of seconds")
        self.positions = pos
        self.frames = frames
        self.extras = extras
        self.dt = dt

    @property
    def n_samples(self) -> int:
        return self.positions.shape[0]

    @property
    def dim(self) -> int:
        return self.positions.shape[1]

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    @property
    def phase(self) -> np.ndarray:
        """Progress ``phi = index / (T - 1)``, shape (T,)."""
        return np.linspace(0.0, 1.0, self.n_samples)

    def local_positions(self, m: int) -> np.ndarray:
        """Positions in frame m's coordinates, (T, d) (eq. 2)."""
        return self.frames[m].to_local(self.positions)


def validate_demonstrations(demos, what: str = "demonstration set", min_count: int = 1) -> list[Demonstration]:
    """Check that demos form one set: same dimension, same frames, same extras."""
    demos = list(demos)
    if len(demos) < min_count:
        raise DemonstrationError(
            f"{what} has {len(demos)} demonstration(s); at least {min_count} are needed")
    for i, demo in enumerate(demos):
        if not isinstance(demo, Demonstration):
            raise DemonstrationError(f"{what}: item {i} is a {type(demo).__name__}; pass skills.Demonstration objects")
    d0, m0, e0 = demos[0].dim, demos[0].n_frames, sorted(demos[0].extras)
    for i, demo in enumerate(demos[1:], start=1):
        if demo.dim != d0:
            raise DemonstrationError(
                f"{what}: demo {i} is {demo.dim}-D but demo 0 is {d0}-D; all demos of a set need one dimension")
        if demo.n_frames != m0:
            raise DemonstrationError(
                f"{what}: demo {i} has {demo.n_frames} frames but demo 0 has {m0}; record the same frames for every demo")
        if sorted(demo.extras) != e0:
            raise DemonstrationError(
                f"{what}: demo {i} has extras {sorted(demo.extras)} but demo 0 has {e0}; record the same extras for every demo")
        for name in e0:
            if demo.extras[name].shape[1] != demos[0].extras[name].shape[1]:
                raise DemonstrationError(
                    f"{what}: extra '{name}' of demo {i} has width {demo.extras[name].shape[1]}, "
                    f"demo 0 has {demos[0].extras[name].shape[1]}")
    return demos


def save_demonstrations(path, demos, frame_names=None) -> None:
    """Write a demonstration set to `path` (.npz, schema in the module docstring)."""
    demos = validate_demonstrations(demos)
    arrays: dict[str, np.ndarray] = {
        "schema": np.array(SCHEMA), "schema_version": np.array(SCHEMA_VERSION),
        "n_demos": np.array(len(demos))}
    if frame_names is not None:
        if len(frame_names) != demos[0].n_frames:
            raise DemonstrationError(
                f"{len(frame_names)} frame names for {demos[0].n_frames} frames; give one name per frame")
        arrays["frame_names"] = np.array([str(n) for n in frame_names])
    for i, demo in enumerate(demos):
        arrays[f"positions_{i}"] = demo.positions
        arrays[f"frame_origins_{i}"] = np.stack([f.origin for f in demo.frames])
        arrays[f"frame_rotations_{i}"] = np.stack([f.rotation for f in demo.frames])
        for name, value in demo.extras.items():
            if "__" in name:
                raise DemonstrationError(f"extra name '{name}' contains '__', which the file schema reserves")
            arrays[f"extra_{i}__{name}"] = value
        if demo.dt is not None:
            arrays[f"dt_{i}"] = np.array(demo.dt)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    np.savez_compressed(path, **arrays)


def load_demonstrations(path, return_names: bool = False):
    """Read a demonstration set written by `save_demonstrations` (or a recorder following the same
    schema). No pickle is involved: a member holding Python objects is refused unread, and every
    damaged, missing or malformed entry is a `SkillFileError` (a bad demo a `DemonstrationError`)
    that names the file and the key."""
    path = file_path(path, "demonstration file")
    if not os.path.exists(path):
        raise SkillFileError(f"demonstration file {path} does not exist")
    with NpzReader(path, "a tpgp demonstration set") as data:
        files = data.files
        if "n_demos" not in files:
            raise SkillFileError(f"{path} has no 'n_demos' key; it is not a tpgp demonstration set")
        if "schema" in files and data.text("schema") != SCHEMA:
            raise SkillFileError(f"{path} has schema {data.text('schema')!r}; it is not a tpgp demonstration set "
                                 f"({SCHEMA!r})")
        version = data.whole("schema_version") if "schema_version" in files else SCHEMA_VERSION
        if version != SCHEMA_VERSION:
            raise SkillFileError(f"{path} has schema version {version}; this tpgp reads version {SCHEMA_VERSION}")
        n = data.whole("n_demos")
        if n < 1:
            raise SkillFileError(f"{path} has n_demos = {n}; a demonstration set holds at least one demo")
        names = data.texts("frame_names") if "frame_names" in files else None
        demos = []
        for i in range(n):
            for key in (f"positions_{i}", f"frame_origins_{i}", f"frame_rotations_{i}"):
                if key not in files:
                    raise SkillFileError(f"{path} lacks '{key}' (n_demos = {n}); the file is incomplete")
            origins, rotations = data.numbers(f"frame_origins_{i}", 2), data.numbers(f"frame_rotations_{i}", 3)
            if len(origins) != len(rotations):
                raise SkillFileError(f"{path}: demo {i} has {len(origins)} frame origins but {len(rotations)} frame "
                                     "rotations; record one origin and one rotation per frame")
            try:
                frames = [Frame(o, R) for o, R in zip(origins, rotations)]
            except FrameError as e:
                raise FrameError(f"{path}, demo {i}: {e}") from None
            prefix = f"extra_{i}__"
            extras = {k[len(prefix):]: data[k] for k in sorted(files) if k.startswith(prefix)}
            dt = data.real(f"dt_{i}") if f"dt_{i}" in files else None
            try:
                demos.append(Demonstration(data[f"positions_{i}"], frames, extras, dt=dt))
            except DemonstrationError as e:
                raise DemonstrationError(f"{path}, demo {i}: {e}") from None
    validate_demonstrations(demos, what=str(path))
    if names is not None and len(names) != demos[0].n_frames:
        raise SkillFileError(f"{path} names {len(names)} frames but its demos have {demos[0].n_frames}; "
                             "give one name per frame")
    return (demos, names) if return_names else demos
