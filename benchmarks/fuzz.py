"""Property-based fuzzing of every loader and constructor a user reaches (issue 31, untrusted files).

    python -m benchmarks.fuzz [--cases 5000] [--seed 0] [--targets demo_file,skill_file]

prints ``{"cases": n, "unhandled": k, "by_target": {NAME: {"cases", "unhandled", "examples"}}}``.
`run_fuzz(cases, seed)` returns the same dict (``tpgp faults`` reads ``cases`` and ``unhandled``).

The contract each target checks: bad input ends in one of the project's typed errors (a
`SkillError`, `ScenarioError`, `ReshelvingError` or `PerceptionError`, each a ValueError or
RuntimeError) whose message is not empty and never advises loading a file unsafely; never another
exception type, never code run from a file. Each case draws its input with hypothesis (seeded:
the same seed gives the same cases); tests/test_fuzz.py runs the same targets with fewer cases and
shrinks what fails.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import pickle
import sys
import tempfile
import zipfile

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import seed as hypothesis_seed
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

#: what a message of a typed error must never say
FORBIDDEN = ("weights_only=False", "allow_pickle=True")


class Unhandled(AssertionError):
    """A case broke the contract: another exception type, or a typed error with a bad message."""


def _short(value, n: int = 160) -> str:
    text = repr(value)
    return text if len(text) <= n else text[:n] + "..."


def expect_typed(fn, allowed, what: str):
    """Run `fn`; an exception of `allowed` (with a proper message) passes, any other is `Unhandled`."""
    try:
        return fn()
    except Unhandled:
        raise
    except allowed as e:
        msg = str(e)
        if not msg.strip() or any(f in msg for f in FORBIDDEN):
            raise Unhandled(f"{type(e).__name__} with a bad message {msg[:200]!r} <- {what}") from e
        return e
    except Exception as e:  # noqa: BLE001 - the point: anything else is a finding
        raise Unhandled(f"{type(e).__name__}: {str(e)[:200]} <- {what}") from e


def _skill_errors():
    from skills.errors import SkillError

    return (SkillError,)


# ------------------------------------------------------------------------------------ strategies
_SHAPES = hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=5)
_DTYPES = st.one_of(hnp.floating_dtypes(), hnp.integer_dtypes(), hnp.boolean_dtypes(), hnp.complex_number_dtypes(),
                    hnp.unicode_string_dtypes(max_len=3), hnp.byte_string_dtypes(max_len=3),
                    hnp.datetime64_dtypes(), hnp.timedelta64_dtypes())
ANY_ARRAY = hnp.arrays(_DTYPES, _SHAPES)
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(), st.integers(min_value=-2**80, max_value=2**80),
                    st.floats(), st.complex_numbers(), st.text(max_size=6), st.binary(max_size=6))
FLOAT_EDGES = st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.5, 1e-300, 1e300, float("nan"), float("inf"), float("-inf")])
MESSY = st.recursive(st.one_of(SCALARS, ANY_ARRAY, FLOAT_EDGES),
                     lambda c: st.one_of(st.lists(c, max_size=4), st.tuples(c, c),
                                         st.dictionaries(st.text(max_size=4), c, max_size=3)),
                     max_leaves=8)
JSONISH = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(), st.integers(min_value=-2**70, max_value=2**70),
                                 st.floats(), st.text(max_size=8), FLOAT_EDGES),
                       lambda c: st.one_of(st.lists(c, max_size=4), st.dictionaries(st.text(max_size=8), c, max_size=4)),
                       max_leaves=10)


def _rotation(d: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if d == 2:
        return np.array([[c, -s], [s, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@st.composite
def near_arrays(draw, shape, base=None):
    """Float arrays of `shape` near `base` (or small), sometimes with NaN/inf/huge entries or
    another dtype."""
    arr = np.array(base, dtype=float) if base is not None else \
        draw(hnp.arrays(np.float64, shape, elements=st.floats(-5, 5)))
    arr = np.array(arr, dtype=float).reshape(shape)
    if arr.size and draw(st.booleans()):
        idx = draw(st.integers(0, arr.size - 1))
        arr.flat[idx] = draw(st.one_of(FLOAT_EDGES, st.floats()))
    kind = draw(st.sampled_from(["float64", "float64", "float32", "int64", "bool", "complex", "object", "str"]))
    if kind == "float32":
        return arr.astype(np.float32)
    if kind == "int64":
        return np.nan_to_num(arr).clip(-1e6, 1e6).astype(np.int64)
    if kind == "bool":
        return arr != 0
    if kind == "complex":
        return arr + 1j * draw(st.floats(-1, 1))
    if kind == "object":
        return arr.astype(object)
    if kind == "str":
        return arr.astype(str)
    return arr


def frames_strategy(d: int):
    """A valid frame's (origin, rotation), a perturbed one, or anything."""
    valid = st.builds(lambda o, a: (np.asarray(o), _rotation(d, a)),
                      hnp.arrays(np.float64, (d,), elements=st.floats(-10, 10)), st.floats(-7, 7))
    return st.one_of(valid, valid, st.tuples(valid.flatmap(lambda v: near_arrays((d,), v[0])),
                                             valid.flatmap(lambda v: near_arrays((d, d), v[1]))),
                     st.tuples(MESSY, MESSY))


# ------------------------------------------------------------------------------------ targets
def case_frame(data):
    """`Frame(origin, rotation)`, `Frame.from_yaw`, `Frame.from_angle`, `Frame.identity`."""
    from skills import Frame

    allowed = _skill_errors()
    which = data.draw(st.sampled_from(["init", "init", "yaw", "angle", "identity"]), label="constructor")
    d = data.draw(st.sampled_from([2, 3]))
    if which == "init":
        origin, rotation = data.draw(frames_strategy(d), label="origin, rotation")
        f = expect_typed(lambda: Frame(origin, rotation), allowed, f"Frame({_short(origin)}, {_short(rotation)})")
    elif which in ("yaw", "angle"):
        origin = data.draw(st.one_of(hnp.arrays(np.float64, (3 if which == "yaw" else 2,)), MESSY), label="origin")
        angle = data.draw(st.one_of(st.floats(), MESSY), label="angle")
        make = Frame.from_yaw if which == "yaw" else Frame.from_angle
        f = expect_typed(lambda: make(origin, angle), allowed, f"Frame.from_{which}({_short(origin)}, {_short(angle)})")
    else:
        dim = data.draw(st.one_of(st.integers(-3, 5), MESSY), label="dim")
        f = expect_typed(lambda: Frame.identity(dim), allowed, f"Frame.identity({_short(dim)})")
    if isinstance(f, Frame):
        assert np.all(np.isfinite(f.origin)) and f.rotation.dtype == float, "a Frame holds finite floats"


def _valid_frames(d, M):
    from skills import Frame

    return [Frame.from_angle(np.full(2, float(m)), 0.3 * m) if d == 2 else Frame.from_yaw(np.full(3, float(m)), 0.3 * m)
            for m in range(M)]


def case_demonstration(data):
    """`Demonstration(positions, frames, extras, dt)`."""
    from skills import Demonstration, Frame

    d = data.draw(st.sampled_from([2, 3]))
    T = data.draw(st.integers(0, 25))
    positions = data.draw(st.one_of(near_arrays((T, d)), near_arrays((T, d)), hnp.arrays(np.float64, _SHAPES), MESSY),
                          label="positions")
    frames = data.draw(st.one_of(st.just(_valid_frames(d, 2)), st.just(_valid_frames(5 - d, 2)),
                                 st.lists(st.one_of(st.just(Frame.identity(d)), MESSY), max_size=3), MESSY),
                       label="frames")
    extras = data.draw(st.one_of(st.just({}), st.dictionaries(st.one_of(st.text(max_size=5), st.integers()),
                                                              st.one_of(near_arrays((T, 1)), near_arrays((T,)), MESSY),
                                                              max_size=2), MESSY), label="extras")
    dt = data.draw(st.one_of(st.none(), st.floats(), SCALARS, MESSY), label="dt")
    demo = expect_typed(lambda: Demonstration(positions, frames, extras, dt), _skill_errors(),
                        f"Demonstration({_short(positions)}, {_short(frames)}, {_short(extras)}, {_short(dt)})")
    if isinstance(demo, Demonstration):
        assert demo.positions.dtype == float and np.all(np.isfinite(demo.positions))
        assert demo.dt is None or (type(demo.dt) is float and demo.dt > 0)


class _Workspace:
    """A temporary folder for the file targets, with valid files to mutate (made once)."""

    _dir = None
    _cache: dict = {}

    @classmethod
    def path(cls, name: str) -> str:
        if cls._dir is None:
            cls._dir = tempfile.TemporaryDirectory(prefix="tpgp-fuzz-")
        return os.path.join(cls._dir.name, name)

    @classmethod
    def cached(cls, key, make):
        if key not in cls._cache:
            cls._cache[key] = make()
        return cls._cache[key]


def _valid_demo_arrays() -> dict:
    def make():
        from skills import save_demonstrations, tasks

        demos = tasks.two_frame(2, seed=0)
        for i, dm in enumerate(demos):
            dm.extras["gripper"] = np.zeros((dm.n_samples, 1))
            dm.dt = 0.05
        p = _Workspace.path("valid_demos.npz")
        save_demonstrations(p, demos, frame_names=["a", "b"])
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        with open(p, "rb") as f:
            return arrays, f.read()
    return _Workspace.cached("demos", make)


@st.composite
def mutated_bytes(draw, valid: bytes):
    """Random bytes, or `valid` truncated, with bytes overwritten, or with a chunk inserted."""
    kind = draw(st.sampled_from(["random", "truncate", "flip", "insert", "empty"]))
    if kind == "random":
        return draw(st.binary(max_size=600))
    if kind == "empty":
        return b""
    if kind == "truncate":
        return valid[:draw(st.integers(0, len(valid)))]
    buf = bytearray(valid)
    if kind == "flip":
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(buf) - 1))
            buf[i] = draw(st.integers(0, 255))
        return bytes(buf)
    i = draw(st.integers(0, len(buf)))
    return bytes(buf[:i]) + draw(st.binary(min_size=1, max_size=64)) + bytes(buf[i:])


@st.composite
def mutated_arrays(draw, valid: dict, extra_keys=()):
    """`valid` (key -> array) with keys dropped, replaced by arbitrary arrays or added."""
    arrays = dict(valid)
    keys = sorted(arrays) + list(extra_keys)
    for _ in range(draw(st.integers(1, 4))):
        key = draw(st.sampled_from(keys))
        op = draw(st.sampled_from(["drop", "any", "near", "object", "scalar"]))
        if op == "drop":
            arrays.pop(key, None)
        elif op == "any":
            arrays[key] = draw(ANY_ARRAY)
        elif op == "near" and key in arrays and np.asarray(arrays[key]).dtype.kind in "biuf":
            arrays[key] = draw(near_arrays(np.shape(arrays[key]), arrays[key]))
        elif op == "object":
            arrays[key] = np.array([draw(st.one_of(st.integers(), st.text(max_size=3), st.none()))], dtype=object)
        else:
            arrays[key] = np.array(draw(st.one_of(st.integers(-3, 5), st.integers(), st.floats(), st.text(max_size=4))))
    return arrays


def _crafted_npz(key: str, shape, descr: str = "<f8") -> bytes:
    """A .npz whose member `key` has a header claiming `shape` but holds 8 bytes of data."""
    header = "{'descr': '%s', 'fortran_order': False, 'shape': %r, }" % (descr, tuple(shape))
    header = header + " " * (63 - (len(header) + 10) % 64) + "\n"
    npy = b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode("latin1") + b"\0" * 8
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr(f"{key}.npy", npy)
    return buf.getvalue()


def _npz_bytes(draw, valid_arrays: dict, valid_bytes: bytes, keys=()) -> bytes:
    kind = draw(st.sampled_from(["bytes", "arrays", "arrays", "arrays", "crafted"]), label="file kind")
    if kind == "bytes":
        return draw(mutated_bytes(valid_bytes))
    if kind == "crafted":
        key = draw(st.sampled_from(sorted(valid_arrays) + list(keys)))
        shape = draw(st.sampled_from([(10**12,), (10**6, 10**6), (2**62,), (3, 4), (-1,)]))
        return _crafted_npz(key, shape, draw(st.sampled_from(["<f8", "|O", "<c16", "<U3", "|V8"])))
    arrays = draw(mutated_arrays(valid_arrays, keys), label="arrays")
    buf = io.BytesIO()
    (np.savez_compressed if draw(st.booleans()) else np.savez)(buf, **arrays)
    return buf.getvalue()


def case_demo_file(data):
    """`skills.load_demonstrations` on corrupt, truncated and malformed `.npz` files."""
    from skills import load_demonstrations

    arrays, raw = _valid_demo_arrays()
    blob = _npz_bytes(data.draw, arrays, raw, keys=("extra_0__g__x", "extra_1__", "positions_2", "dt_0"))
    path = _Workspace.path("demos.npz")
    with open(path, "wb") as f:
        f.write(blob)
    expect_typed(lambda: load_demonstrations(path, return_names=data.draw(st.booleans())), _skill_errors(),
                 f"load_demonstrations({len(blob)} bytes {_short(blob[:40])})")


def _valid_pbdlib_arrays():
    def make():
        rng = np.random.default_rng(0)
        arrays = {}
        for i in range(2):
            arrays[f"x_{i}"] = np.cumsum(rng.normal(size=(20, 2)), axis=0)
            arrays[f"A_{i}"] = np.stack([np.eye(2), _rotation(2, 0.4)])
            arrays[f"b_{i}"] = rng.normal(size=(2, 2))
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        return arrays, buf.getvalue()
    return _Workspace.cached("pbdlib", make)


def case_pbdlib_file(data):
    """`skills.families.load_pbdlib` (``tpgp bench-pbdlib --data FILE``) on malformed files."""
    from skills.families import load_pbdlib

    arrays, raw = _valid_pbdlib_arrays()
    blob = _npz_bytes(data.draw, arrays, raw, keys=("x_2", "A_2"))
    path = _Workspace.path("pbdlib.npz")
    with open(path, "wb") as f:
        f.write(blob)
    expect_typed(lambda: load_pbdlib(path), _skill_errors(), f"load_pbdlib({len(blob)} bytes {_short(blob[:40])})")


# -- skill files
TINY_TPGP = dict(n_inducing=12, iterations=3, lr=0.05, batch_size=128, relevance_iterations=3, relevance_inducing=6,
                 relevance_delay=0.0, transit_bridge=False)


def _valid_skill():
    """A tiny trained skill with an extra, saved once: (meta dict, tensors dict, file bytes)."""
    def make():
        import torch

        from skills import TPGP, tasks

        torch.set_num_threads(1)
        demos = tasks.two_frame(4, seed=0)
        for dm in demos:
            dm.extras["gripper"] = np.linspace(0, 1, dm.n_samples)[:, None]
        skill = TPGP(seed=0, **TINY_TPGP).fit(demos[:3], demos[3:])
        path = _Workspace.path("valid_skill.pt")
        skill.save(path)
        meta, tensors = read_skill_parts(path)
        with open(path, "rb") as f:
            return meta, tensors, f.read()
    return _Workspace.cached("skill", make)


def read_skill_parts(path):
    """(meta, {name: ndarray}) of a skill file (`skills.skillfile`)."""
    from skills.skillfile import read_skill_file

    meta, tensors = read_skill_file(path)
    return meta, {k: v.numpy() for k, v in tensors.items()}


def write_skill_parts(path, meta, tensors, raw_meta=None):
    """Write a skill file of this tpgp's format from parts (`raw_meta`: the header text as is)."""
    import torch

    from skills.skillfile import write_skill_file

    text = raw_meta if raw_meta is not None else json.dumps(meta)
    # (torch holds native byte order only)
    tensors = {k: torch.as_tensor(np.ascontiguousarray(v, dtype=v.dtype.newbyteorder("="))) for k, v in tensors.items()}
    write_skill_file(path, text, tensors)


def _json_paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _json_paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _json_paths(v, prefix + (i,))


@st.composite
def mutated_json(draw, valid):
    """`valid` (JSON data) with a few nodes replaced by arbitrary JSON values or removed."""
    import copy

    out = copy.deepcopy(valid)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _json_paths(out) if p]
        if not paths:
            return draw(JSONISH)
        path = draw(st.sampled_from(paths))
        parent = out
        for k in path[:-1]:
            parent = parent[k]
        if draw(st.integers(0, 3)) == 0:
            del parent[path[-1]]
        else:
            parent[path[-1]] = draw(st.one_of(JSONISH, FLOAT_EDGES, st.integers(-3, 5)))
    return out


def _roll(skill):
    """A loaded skill must roll out (3 steps) or refuse with a typed error."""
    from skills import Frame

    start = np.zeros(skill.dim)
    frames = [Frame.identity(skill.dim)] * skill.n_frames
    res = skill.rollout(start, frames, max_steps=3)
    assert res.positions.shape[1] == skill.dim


def case_skill_file(data):
    """`TPGP.load` on corrupt files, malformed headers and tensors, and pickles; a skill it loads
    must roll out."""
    from skills import TPGP

    meta, tensors, raw = _valid_skill()
    kind = data.draw(st.sampled_from(["bytes", "meta", "meta", "tensors", "tensors", "header", "pickle"]),
                     label="file kind")
    path = _Workspace.path("skill.pt")
    if kind == "bytes":
        blob = data.draw(mutated_bytes(raw))
        with open(path, "wb") as f:
            f.write(blob)
        what = f"TPGP.load({len(blob)} bytes {_short(blob[:40])})"
    elif kind == "meta":
        m = data.draw(mutated_json(meta), label="meta")
        write_skill_parts(path, m, tensors)
        what = f"TPGP.load(meta {_short(m, 300)})"
    elif kind == "tensors":
        t = data.draw(mutated_arrays({k: v for k, v in tensors.items()},
                                     extra_keys=("policy.Q", "train_states.2")), label="tensors")
        t = {k: v for k, v in t.items() if v.dtype.kind in "biuf" and v.dtype != np.float16}   # what tensors hold
        write_skill_parts(path, meta, t)
        what = f"TPGP.load(tensors {_short({k: (v.dtype.str, v.shape) for k, v in t.items()}, 300)})"
    elif kind == "header":
        text = data.draw(st.one_of(st.text(max_size=40), st.just(json.dumps(meta)[:-5]), JSONISH.map(json.dumps)))
        write_skill_parts(path, meta, tensors, raw_meta=text)
        what = f"TPGP.load(header {_short(text)})"
    else:
        blob = pickle.dumps(data.draw(JSONISH))
        with open(path, "wb") as f:
            f.write(blob)
        what = "TPGP.load(a plain pickle)"

    def load_and_roll():
        skill = TPGP.load(path)
        _roll(skill)
    expect_typed(load_and_roll, _skill_errors(), what)


# -- settings
def _flat_names():
    from skills.options import FLAT

    return sorted(FLAT)


NEAR_NUMBERS = st.one_of(st.integers(-3, 300), st.floats(-2, 2), FLOAT_EDGES, st.sampled_from(["auto", "step", "start"]))


def case_tpgp_options(data):
    """`TPGP(**options)`: every flat option with arbitrary values."""
    from skills import TPGP

    options = data.draw(st.dictionaries(st.one_of(st.sampled_from(_flat_names()), st.text(max_size=6)),
                                        st.one_of(NEAR_NUMBERS, MESSY), max_size=3), label="options")
    expect_typed(lambda: TPGP(**options), _skill_errors(), f"TPGP(**{_short(options, 300)})")


def case_tpgmm_options(data):
    """`TPGMM(**options)` (``--tpgmm-states``, ``--tpgmm-reg``, ``--tpgmm-control-cost``)."""
    from skills import TPGMM

    names = ["n_states", "seed", "sequence", "control_cost", "reg", "n_iter", "tol", "min_duration_std", "start_frame",
             "duration_model", "state_choice"]
    options = data.draw(st.dictionaries(st.sampled_from(names), st.one_of(NEAR_NUMBERS, MESSY), max_size=3),
                        label="options")
    expect_typed(lambda: TPGMM(**options), _skill_errors(), f"TPGMM(**{_short(options, 300)})")


def _yaml_texts():
    import yaml

    def dump(obj):
        try:
            return yaml.safe_dump(obj)
        except yaml.YAMLError:
            return "{}"
    options = st.dictionaries(st.one_of(st.sampled_from(_flat_names()), st.text(max_size=5)),
                              st.one_of(NEAR_NUMBERS, JSONISH), max_size=4)
    return st.one_of(options.map(dump), JSONISH.map(dump), st.text(max_size=80),
                     st.sampled_from(["!!python/object/apply:os.system ['true']", "a: &x [*x]", "[[[[", "key: !!binary x",
                                      "beta: 1.5\nbeta: 2", "? [1, 2]\n: 3", "\t- x", "%YAML 9.9\n---\n{}"]))


def case_preset(data):
    """`skills.config.load_preset` (``--config``) on arbitrary YAML files, bytes and names, then
    `TPGP(**options)` as every command does."""
    from skills import TPGP
    from skills.config import load_preset

    kind = data.draw(st.sampled_from(["yaml", "yaml", "bytes", "name", "dir"]), label="kind")
    if kind == "name":
        arg = data.draw(st.text(alphabet=st.characters(blacklist_characters="/"), max_size=12), label="name")
    elif kind == "dir":
        arg = _Workspace.path("adir.yaml")
        os.makedirs(arg, exist_ok=True)
    else:
        arg = _Workspace.path("preset.yaml")
        blob = data.draw(_yaml_texts()).encode() if kind == "yaml" else data.draw(st.binary(max_size=80))
        with open(arg, "wb") as f:
            f.write(blob)
        arg = arg if data.draw(st.booleans()) else __import__("pathlib").Path(arg)

    def load():
        TPGP(**load_preset(arg))
    expect_typed(load, _skill_errors(), f"load_preset({_short(arg)}) of {kind}")


def case_overrides(data):
    """`skills.config.apply_overrides` (``--set KEY=VALUE``), then `TPGP(**options)`."""
    from skills import TPGP
    from skills.config import apply_overrides

    value = st.one_of(st.text(max_size=12), NEAR_NUMBERS.map(str), _yaml_texts())
    item = st.one_of(st.builds(lambda k, v: f"{k}={v}", st.one_of(st.sampled_from(_flat_names()), st.text(max_size=6)),
                               value), st.text(max_size=20))
    overrides = data.draw(st.one_of(st.lists(item, max_size=3), MESSY), label="overrides")

    def apply():
        TPGP(**apply_overrides({}, overrides))
    expect_typed(apply, _skill_errors(), f"apply_overrides({_short(overrides, 300)})")


# -- the scene
def _default_scenario_data():
    def make():
        import yaml

        from robot.scenario import DEFAULT_SCENARIO

        text = DEFAULT_SCENARIO.read_text()
        return yaml.safe_load(text), text
    return _Workspace.cached("scenario", make)


def case_scenario(data):
    """`robot.scenario.load_scenario(data=...)` on arbitrary text and mutated scenarios."""
    import yaml

    from robot.scenario import ScenarioError, load_scenario

    tree, text = _default_scenario_data()
    kind = data.draw(st.sampled_from(["text", "mutated", "mutated", "mutated", "bytes-like"]), label="kind")
    if kind == "text":
        doc = data.draw(st.one_of(st.text(max_size=120), st.just(text[:data.draw(st.integers(0, len(text)))])))
    elif kind == "bytes-like":
        doc = data.draw(st.binary(max_size=80)).decode("latin1")
    else:
        doc = yaml.safe_dump(data.draw(mutated_json(tree), label="scenario"))
    expect_typed(lambda: load_scenario(data=doc), (ScenarioError,), f"load_scenario(data={_short(doc, 300)})")


# -- the re-shelving skill
def case_reshelving_skill(data):
    """`tpgp.reshelving.skill.ReshelvingSkill.load` with malformed settings files beside a valid
    TPGP file (and beside none)."""
    from skills.errors import SkillError
    from tpgp.reshelving.base import META_SUFFIX, ReshelvingError
    from tpgp.reshelving.skill import ReshelvingSkill

    _, _, raw = _valid_skill()
    path = _Workspace.path("reshelve.pt")
    with open(path, "wb") as f:
        f.write(raw if data.draw(st.integers(0, 4)) else data.draw(mutated_bytes(raw)))
    valid = {"format": "tpgp.reshelving", "version": 1,
             "settings": {"frames": ["base", "carton", "goal"], "orientation": "frame", "variance_minimisation": True,
                          "rate_hz": 20.0, "seed": 0, "method": "tpgp", "contact_refinement": 2.0, "tpgp_options": {}},
             "goals_local": {"carton": [0.0, 0.0, 0.1], "goal": [0.0, 0.0, 0.05]}, "info": {}}
    kind = data.draw(st.sampled_from(["mutated", "mutated", "json", "bytes"]), label="kind")
    if kind == "bytes":
        blob = data.draw(st.binary(max_size=80))
    else:
        blob = json.dumps(data.draw(mutated_json(valid) if kind == "mutated" else JSONISH, label="meta")).encode()
    with open(path + META_SUFFIX, "wb") as f:
        f.write(blob)
    expect_typed(lambda: ReshelvingSkill.load(path), (SkillError, ReshelvingError),
                 f"ReshelvingSkill.load(settings {_short(blob, 300)})")


# -- the command line
class Reached(Exception):
    """A command got past its checks of the command line to its first real work (the fuzz stops it there)."""


def _mostly(valid, junk):
    """Values of a flag: mostly plausible ones (so a case gets past argparse to the command's own
    checks), sometimes anything."""
    return st.one_of(valid, valid, valid, junk)


_INT_JUNK = st.one_of(st.sampled_from(["1e3", "0x10", " 3", "", "nan", "3.5"]), st.text(max_size=6))
INT_VALUES = _mostly(st.one_of(st.integers(-3, 12), st.sampled_from([-(10**30), 10**30, 2**63, 2**31, 2**64 + 1]))
                     .map(str), _INT_JUNK)
SEED_VALUES = _mostly(st.one_of(st.integers(-3, 3), st.sampled_from([-(2**63), 2**32, 2**63, 10**30])).map(str),
                      _INT_JUNK)
FLOAT_VALUES = _mostly(st.one_of(st.floats().map(repr), st.sampled_from(["nan", "inf", "-inf", "0", "-1", "1e400",
                                                                         "1e-400", "0.5", "20"])),
                       st.text(max_size=6))
PATH_VALUES = _mostly(st.sampled_from(["out", "a/b/c", "afile", "afile/below", "adir", ".", "..", "", "x" * 300,
                                       "y/" * 2100, "a\0b", "missing/scenario.yaml", "bad.yaml", "good.npz",
                                       "bad.npz", "out/f.json", "ro/x", "/proc/version/x"]),
                      st.text(alphabet=st.characters(blacklist_characters="/\0", blacklist_categories=("Cs",)),
                              min_size=1, max_size=10))
CONFIG_VALUES = _mostly(st.sampled_from(["default", "paper", "bad.yaml", "afile", "adir", "x" * 300, "nope", "a\0b",
                                         "missing.yaml"]), st.text(max_size=8))
SET_VALUES = _mostly(st.sampled_from(["beta=1.5", "n_inducing=0", "seed=-1", "augment_copies=", "fusion=[1]", "x=1",
                                      "beta", "=3", "lr=nan", "relevance_delay=auto", "progress=maybe"]),
                     st.text(max_size=12))


def _lists(names):
    return _mostly(st.one_of(st.lists(st.sampled_from(names), min_size=1, max_size=3).map(",".join),
                             st.sampled_from([",", "", " ", "nope", f"{names[0]},nope"])), st.text(max_size=12))


METHODS = _lists(["tpgp", "tpgp-no-varmin", "tpgmm-viterbi", "tpgmm-forward", "tpgp-paper", "straight-line"])
FAMILIES = _lists(["two-frame", "three-frame", "pass-by", "reach-target", "reshelve"])
_COMMON = {"--config": CONFIG_VALUES, "--set": SET_VALUES}

#: command -> (required argv, {flag: values}); the flags' values are drawn, each flag at most once
CLI = {
    "demo2d": (["--out", "out"], {"--task": st.sampled_from(["two-frame", "three-frame", "four"]), "--out": PATH_VALUES,
                                  "--json": PATH_VALUES, "--seed": SEED_VALUES, "--demos": INT_VALUES,
                                  "--relevance-demos": INT_VALUES, "--test": INT_VALUES, "--threads": INT_VALUES,
                                  **_COMMON}),
    "bench2d": (["--task", "two-frame"], {"--demos": INT_VALUES, "--relevance-demos": INT_VALUES,
                                          "--relevance-folds": INT_VALUES, "--tpgp-inducing": INT_VALUES,
                                          "--test": INT_VALUES, "--seed": SEED_VALUES, "--json": PATH_VALUES,
                                          "--plots": PATH_VALUES, "--methods": METHODS,
                                          "--tpgmm-states": INT_VALUES, "--tpgmm-reg": FLOAT_VALUES,
                                          "--tpgmm-control-cost": FLOAT_VALUES, "--validation": INT_VALUES, **_COMMON}),
    "bench-pbdlib": (["--data", "good.npz"], {"--data": PATH_VALUES, "--repeats": INT_VALUES, "--seed": SEED_VALUES,
                                              "--relevance-demos": INT_VALUES, "--relevance-folds": INT_VALUES,
                                              "--methods": METHODS, "--tpgmm-states": INT_VALUES,
                                              "--tpgmm-reg": FLOAT_VALUES, "--tpgmm-control-cost": FLOAT_VALUES,
                                              "--jobs": INT_VALUES, "--json": PATH_VALUES, "--plots": PATH_VALUES,
                                              **_COMMON}),
    "suite": ([], {"--families": FAMILIES, "--methods": METHODS,
                   "--stage": st.sampled_from(["test", "validation", "x"]), "--jobs": INT_VALUES,
                   "--seed": SEED_VALUES, "--json": PATH_VALUES, "--out": PATH_VALUES, **_COMMON}),
    "scene": ([], {"--seed": SEED_VALUES, "--record": PATH_VALUES, "--json": PATH_VALUES, "--scenario": PATH_VALUES,
                   "--visuals": st.sampled_from(["collision", "visual", "x"]), "--record-fps": FLOAT_VALUES}),
    # parsed only: its pipeline is long and is not stopped early here
    "reshelve": ([], {"--demos": INT_VALUES, "--relevance-demos": INT_VALUES, "--trials": INT_VALUES,
                      "--seed": SEED_VALUES, "--out": PATH_VALUES, "--json": PATH_VALUES, "--skill": PATH_VALUES,
                      "--frames": _lists(["base", "carton", "goal"]), "--jobs": INT_VALUES, "--record": PATH_VALUES}),
}
FLAGS_ONLY = {"demo2d": ["--no-variance-minimisation"], "bench2d": ["--quiet", "--tune-tpgmm"],
              "bench-pbdlib": ["--quiet", "--tune-tpgmm"], "suite": ["--quick", "--quiet"], "scene": [],
              "reshelve": ["--study", "--resume", "--quiet"]}


def _cli_files(root: str):
    """The files the drawn paths name: a file where a folder is expected, a folder, a broken YAML,
    a valid and a broken .npz."""
    with open(os.path.join(root, "afile"), "w") as f:
        f.write("x")
    os.makedirs(os.path.join(root, "adir"), exist_ok=True)
    with open(os.path.join(root, "bad.yaml"), "w") as f:
        f.write("beta: [1, 2\n")
    with open(os.path.join(root, "bad.npz"), "wb") as f:
        f.write(b"PK\x03\x04 not really")
    ro = os.path.join(root, "ro")
    os.makedirs(ro, exist_ok=True)
    os.chmod(ro, 0o555)   # read-only (root may still write there)
    _, raw = _valid_pbdlib_arrays()
    with open(os.path.join(root, "good.npz"), "wb") as f:
        f.write(raw)


@contextlib.contextmanager
def _patched(obj, name, value):
    old = getattr(obj, name)
    setattr(obj, name, value)
    try:
        yield
    finally:
        setattr(obj, name, old)


@contextlib.contextmanager
def cli_sandbox(command: str):
    """The working folder a temporary one, the commands' first real work replaced by `Reached`,
    stdout/stderr captured (yields the captured stderr)."""
    import torch

    import skills.suite
    import skills.tasks
    import tpgp.commands.bench_pbdlib as bench_pbdlib

    def reached(*args, **kwargs):
        raise Reached()

    def checked_suite(families=None, methods=(), tpgp_options=None, stage="test", quick=False, seed=0, jobs=1, **kw):
        check = getattr(skills.suite, "check_suite_arguments", None)
        if check is not None:
            check(families, methods, stage=stage, jobs=jobs)
        raise Reached()

    root = _Workspace.path("cli")
    os.makedirs(root, exist_ok=True)
    _cli_files(root)
    cwd, threads = os.getcwd(), torch.get_num_threads()
    err = io.StringIO()
    with contextlib.ExitStack() as stack:
        stack.enter_context(_patched(skills.tasks, "generate", reached))
        stack.enter_context(_patched(bench_pbdlib, "run_protocol", reached))
        stack.enter_context(_patched(skills.suite, "run_suite", checked_suite))
        if command == "scene":
            import robot.scripted

            stack.enter_context(_patched(robot.scripted, "run_scripted_episode", reached))
        stack.enter_context(contextlib.redirect_stdout(io.StringIO()))
        stack.enter_context(contextlib.redirect_stderr(err))
        os.chdir(root)
        try:
            yield err
        finally:
            os.chdir(cwd)
            torch.set_num_threads(threads)


def case_cli(data):
    """`tpgp.cli.main([...])` with drawn values for the commands' numeric, path and list options: an
    argparse error (exit 2), a typed error (exit 2, one line) or the command's first real work."""
    from tpgp.cli import build_parser, main

    command = data.draw(st.sampled_from(sorted(CLI)), label="command")
    required, options = CLI[command]
    argv = [command, *required]
    for flag in data.draw(st.lists(st.sampled_from(sorted(options)), unique=True, max_size=3), label="flags"):
        argv += [flag, str(data.draw(options[flag], label=flag))]
    if FLAGS_ONLY[command]:
        argv += data.draw(st.lists(st.sampled_from(FLAGS_ONLY[command]), unique=True, max_size=2))
    what = f"tpgp {_short(argv, 300)}"

    def run():
        with cli_sandbox(command) as err:
            try:
                if command == "reshelve":
                    build_parser().parse_args(argv)
                    return
                rc = main(argv)
            except SystemExit as e:   # argparse: usage and one line, exit code 2 (0 for --help)
                if e.code not in (0, 2):
                    raise Unhandled(f"SystemExit({e.code!r}) <- {what}") from None
                return
            except Reached:
                return
            text = err.getvalue()
        if rc != 2 or "Traceback" in text or any(f in text for f in FORBIDDEN) or not text.strip():
            raise Unhandled(f"exit code {rc!r}, stderr {text[:200]!r} <- {what}")
    expect_typed(run, (), what)


# ------------------------------------------------------------------------------------ perception
def case_perception(data):
    """perception's constructors a user reaches: `look_at`, `camera_config`, `as_gray` and a tag
    layout (`TagSpec` objects checked by `check_layout`)."""
    from perception import PerceptionError

    which = data.draw(st.sampled_from(["look_at", "camera_config", "as_gray", "layout"]), label="constructor")
    allowed = (PerceptionError,)
    if which == "look_at":
        from perception import look_at

        eye, target, up = (data.draw(st.one_of(near_arrays((3,)), MESSY)) for _ in range(3))
        expect_typed(lambda: look_at(eye, target, up), allowed, f"look_at({_short(eye)}, {_short(target)}, {_short(up)})")
    elif which == "camera_config":
        from perception import camera_config, look_at

        kw = data.draw(st.dictionaries(st.sampled_from(["width", "height", "fov_y_deg"]),
                                       st.one_of(NEAR_NUMBERS, MESSY), max_size=3))
        name = data.draw(st.one_of(st.text(max_size=6), MESSY))
        X = look_at([1.0, 0.0, 1.0], [0.0, 0.0, 0.0])
        expect_typed(lambda: camera_config(name, X, **kw), allowed, f"camera_config({_short(name)}, X, **{_short(kw)})")
    elif which == "as_gray":
        from perception.detect import as_gray

        image = data.draw(st.one_of(hnp.arrays(st.sampled_from([np.uint8, np.float32, np.float64, np.int16, bool]),
                                               hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=6)),
                                    MESSY))
        size = data.draw(st.one_of(st.none(), st.tuples(st.integers(0, 6), st.integers(0, 6)), st.tuples(MESSY, MESSY)))
        expect_typed(lambda: as_gray(image, *(size or (None, None))), allowed, f"as_gray({_short(image)}, {_short(size)})")
    else:
        from pydrake.math import RigidTransform

        from perception import TagSpec
        from perception.tags import check_layout

        specs = [TagSpec(tag_id=data.draw(st.one_of(st.integers(-2, 600), NEAR_NUMBERS, MESSY)),
                         object_name=data.draw(st.one_of(st.sampled_from(["carton", "goal"]), MESSY)),
                         body="milk_carton::carton", X_OT=RigidTransform(),
                         size=data.draw(st.one_of(st.floats(), NEAR_NUMBERS, MESSY)))
                 for _ in range(data.draw(st.integers(1, 3)))]
        expect_typed(lambda: check_layout(specs), allowed, f"check_layout({_short(specs, 300)})")


TARGETS = {
    "frame": case_frame,
    "demonstration": case_demonstration,
    "demo_file": case_demo_file,
    "pbdlib_file": case_pbdlib_file,
    "skill_file": case_skill_file,
    "tpgp_options": case_tpgp_options,
    "tpgmm_options": case_tpgmm_options,
    "preset": case_preset,
    "overrides": case_overrides,
    "scenario": case_scenario,
    "reshelving_skill": case_reshelving_skill,
    "cli": case_cli,
    "perception": case_perception,
}


def fuzz_settings(max_examples: int, derandomize: bool = False, **kw) -> settings:
    """Hypothesis settings of a fuzz run: no deadline, no example database (a run depends on its
    seed only), no health checks (the inputs are large and slow on purpose)."""
    return settings(max_examples=max_examples, deadline=None, database=None, derandomize=derandomize,
                    suppress_health_check=list(HealthCheck), **kw)


def run_target(name: str, cases: int, seed: int = 0, n_examples: int = 5) -> dict:
    """`cases` drawn inputs for target `name`; returns {"cases", "unhandled", "examples"}."""
    fn = TARGETS[name]
    stats = {"cases": 0, "unhandled": 0, "examples": []}

    @hypothesis_seed(seed)
    @fuzz_settings(cases, phases=(Phase.generate,))
    @given(st.data())
    def run(data):
        stats["cases"] += 1
        try:
            fn(data)
        except Unhandled as e:
            stats["unhandled"] += 1
            if len(stats["examples"]) < n_examples:
                stats["examples"].append(str(e)[:400])
        except AssertionError as e:
            stats["unhandled"] += 1
            if len(stats["examples"]) < n_examples:
                stats["examples"].append(f"invariant: {str(e)[:300]}")

    if cases > 0:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # numerical and deprecation warnings are not findings
            run()
    return stats


def run_fuzz(cases: int = 5000, seed: int = 0, targets=None, progress=None, n_examples: int = 5) -> dict:
    """`cases` fuzz cases spread evenly over the targets (seeded: the same seed draws the same
    cases). Returns {"cases": n, "unhandled": k, "by_target": {name: {"cases", "unhandled",
    "examples"}}}; n counts the cases run (a target whose inputs run out runs fewer)."""
    names = list(targets or TARGETS)
    unknown = [n for n in names if n not in TARGETS]
    if unknown:
        raise ValueError(f"unknown fuzz target(s) {unknown}; choose from {sorted(TARGETS)}")
    share, rest = divmod(int(cases), len(names))
    by_target = {}
    for i, name in enumerate(names):
        by_target[name] = run_target(name, share + (i < rest), seed, n_examples)
        if progress:
            progress(name, by_target[name])
    return {"cases": sum(t["cases"] for t in by_target.values()),
            "unhandled": sum(t["unhandled"] for t in by_target.values()), "by_target": by_target}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.fuzz", description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=5000, help="cases over all targets (default 5000)")
    p.add_argument("--seed", type=int, default=0, help="hypothesis seed (default 0)")
    p.add_argument("--targets", default=",".join(TARGETS), help=f"comma-separated subset of {','.join(TARGETS)}")
    p.add_argument("--quiet", action="store_true", help="no per-target lines on stderr")
    a = p.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import time

    t0 = time.perf_counter()

    def progress(name, s):
        if not a.quiet:
            print(f"{name}: {s['cases']} cases, {s['unhandled']} unhandled ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr, flush=True)
    out = run_fuzz(a.cases, a.seed, [t.strip() for t in a.targets.split(",") if t.strip()], progress)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
