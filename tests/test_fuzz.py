"""Property-based fuzzing of every loader and constructor a user reaches (issue 31, untrusted files).

The targets are those of ``benchmarks/fuzz.py`` (``python -m benchmarks.fuzz`` runs thousands of
cases), here with a few dozen cases each, derandomised, shrunk when one fails. Below them, one
regression example of each kind of input the fuzzing found unhandled, and the pickle payloads
that must be refused without being run.
"""

import json
import pickle
import zipfile

import numpy as np
import pytest
import torch
from hypothesis import Phase, given
from hypothesis import strategies as st

from conftest import load_benchmark
from skills import (TPGMM, TPGP, Demonstration, DemonstrationError, Frame, FrameError, SkillError, SkillFileError,
                    load_demonstrations, save_demonstrations, tasks)

fuzz = load_benchmark("fuzz")
EXAMPLES = 40
# targets whose fix belongs to other modules' owners: until it lands their cases fail
OPEN: dict = {}


@pytest.mark.parametrize("name", [n for n in fuzz.TARGETS if n not in OPEN])
@fuzz.fuzz_settings(EXAMPLES, derandomize=True)
@given(data=st.data())
def test_fuzz_target(name, data):
    fuzz.TARGETS[name](data)


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.xfail(reason=r, strict=False)) for n, r in OPEN.items()])
@fuzz.fuzz_settings(10, derandomize=True, phases=(Phase.generate,))
@given(data=st.data())
def test_fuzz_target_open(name, data):
    fuzz.TARGETS[name](data)


def test_run_fuzz_reports_cases_and_unhandled():
    out = fuzz.run_fuzz(12, seed=3, targets=["frame", "overrides"])
    assert set(out) == {"cases", "unhandled", "by_target"} and set(out["by_target"]) == {"frame", "overrides"}
    assert out["cases"] >= 12 and out["unhandled"] == 0
    assert all(set(t) == {"cases", "unhandled", "examples"} for t in out["by_target"].values())
    assert fuzz.run_fuzz(12, seed=3, targets=["frame", "overrides"]) == out   # seeded: the same cases


def _clean(e):
    msg = str(e.value)
    assert msg and not any(f in msg for f in fuzz.FORBIDDEN), msg
    return msg


# ------------------------------------------------------------------------------------ pickles
class _Payload:
    """Unpickling this creates `marker` (what a hostile file would do, harmlessly)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_pickle_in_a_demo_file_is_refused_unread(tmp_path):
    marker = tmp_path / "ran"
    path = tmp_path / "demos.npz"
    np.savez(path, n_demos=np.array(1), positions_0=np.array([_Payload(marker)], dtype=object),
             frame_origins_0=np.zeros((1, 2)), frame_rotations_0=np.eye(2)[None])
    with pytest.raises(SkillFileError, match="Python objects.*never unpickles") as e:
        load_demonstrations(path)
    _clean(e)
    assert not marker.exists()
    # a plain pickle, and a .npy of objects, as the whole file
    path.write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(SkillFileError) as e:
        load_demonstrations(path)
    _clean(e)
    np.save(tmp_path / "objects.npy", np.array([_Payload(marker)], dtype=object))
    with pytest.raises(SkillFileError):
        load_demonstrations(tmp_path / "objects.npy")
    assert not marker.exists()


def test_a_pickle_as_a_skill_file_is_refused_unread(tmp_path):
    marker = tmp_path / "ran"
    torch.save({"meta": _Payload(marker), "tensors": {}}, tmp_path / "torch.pt")
    (tmp_path / "raw.pt").write_bytes(pickle.dumps({"meta": _Payload(marker)}))
    for name in ("torch.pt", "raw.pt"):
        with pytest.raises(SkillFileError, match="version 2 or earlier.*train the skill again") as e:
            TPGP.load(tmp_path / name)
        _clean(e)
    assert not marker.exists()


# ------------------------------------------------------------------------------------ regressions
@pytest.mark.parametrize("make, match", [
    (lambda: Frame("abc", np.eye(2)), "frame origin is an array .* dtype <U3; pass real numbers"),
    (lambda: Frame([[1.0], [2.0, 3.0]], np.eye(2)), "not an array of numbers"),
    (lambda: Frame(np.array([1 + 1j, 0]), np.eye(2)), "complex"),
    (lambda: Frame.from_yaw(np.zeros(3), "0.3"), "frame yaw is str"),
    (lambda: Frame.from_angle(np.zeros(2), None), "frame angle"),
    (lambda: Frame.identity(-2), "pass 2 or 3"),
    (lambda: Frame.identity({"t": 1}), "pass 2 or 3"),
])
def test_frame_regressions(make, match):
    with pytest.raises(FrameError, match=match) as e:
        make()
    _clean(e)


def test_a_frame_leaves_the_callers_arrays_writable():
    origin = np.zeros(2)
    Frame(origin, np.eye(2))
    origin[0] = 1.0


@pytest.mark.parametrize("kwargs, match", [
    (dict(positions=[[0.0, 1.0], [1.0]]), "not an array of numbers"),
    (dict(positions=np.zeros((12, 2), complex)), "complex"),
    (dict(positions=np.zeros((12, 2)).astype(str)), "pass real numbers"),
    (dict(frames=Frame.identity(2)), "pass a list of skills.Frame"),
    (dict(frames=3), "pass a list of skills.Frame"),
    (dict(extras=[1, 2]), "pass a dict"),
    (dict(extras={3: np.zeros(12)}), "name each extra with a text"),
    (dict(extras={"g": np.array([None] * 12)}), "pass real numbers"),
    (dict(dt="0.1"), "dt is str"),
    (dict(dt=True), "dt is bool"),
    (dict(dt=np.array([0.1, 0.2])), "pass a real number"),
])
def test_demonstration_regressions(kwargs, match):
    args = dict(positions=np.zeros((12, 2)), frames=[Frame.identity(2)], extras={}, dt=None)
    args.update(kwargs)
    with pytest.raises(DemonstrationError, match=match) as e:
        Demonstration(**args)
    _clean(e)


def _demo_arrays(tmp_path):
    path = tmp_path / "valid.npz"
    save_demonstrations(path, tasks.two_frame(2, seed=0), frame_names=["a", "b"])
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("edit, match", [
    (lambda a: a.update(frame_names=np.array("ab")), "frame_names.*1-D array of texts"),   # was TypeError
    (lambda a: a.update(n_demos=np.array([2, 2])), "n_demos.*one whole number"),            # was TypeError
    (lambda a: a.update(n_demos=np.array(2 + 0j)), "n_demos.*one whole number"),            # was TypeError
    (lambda a: a.update(n_demos=np.array(0)), "at least one demo"),
    (lambda a: a.update(dt_0=np.zeros(3)), "dt_0.*one real number"),                       # was TypeError
    (lambda a: a.update(frame_origins_0=np.zeros((3, 2))), "3 frame origins but 2"),       # was silently cut
    (lambda a: a.update(frame_origins_0=np.zeros(2)), "frame_origins_0.*2-D"),
    (lambda a: a.update(positions_0=np.zeros((50, 2), complex)), "demo 0.*complex"),
    (lambda a: a.update(schema=np.array("something.else")), "not a tpgp demonstration set"),
    (lambda a: a.update(frame_names=np.array(["a", "b", "c"])), "names 3 frames"),
])
def test_demo_file_regressions(tmp_path, edit, match):
    arrays = _demo_arrays(tmp_path)
    edit(arrays)
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(SkillError, match=match) as e:
        load_demonstrations(tmp_path / "bad.npz")
    _clean(e)


def test_damaged_demo_files(tmp_path):
    raw = (tmp_path / "x.npz")
    np.savez_compressed(raw, **_demo_arrays(tmp_path))
    blob = raw.read_bytes()
    # a header that claims a huge array (was a MemoryError), a corrupt deflate stream (was a
    # zlib.error), a truncated archive, a folder, a non-path
    (tmp_path / "huge.npz").write_bytes(fuzz._crafted_npz("n_demos", (10**12,), "<c16"))
    damaged = bytearray(blob)
    damaged[200:260] = b"\xff" * 60
    (tmp_path / "zlib.npz").write_bytes(bytes(damaged))
    (tmp_path / "cut.npz").write_bytes(blob[: len(blob) // 2])
    for name, match in (("huge.npz", "claims shape"), ("zlib.npz", "could not be read"), ("cut.npz", "not a .npz")):
        with pytest.raises(SkillFileError, match=match) as e:
            load_demonstrations(tmp_path / name)
        _clean(e)
    with pytest.raises(SkillFileError, match="not a .npz"):
        load_demonstrations(tmp_path)
    with pytest.raises(SkillFileError, match="not a file path"):
        load_demonstrations(3.5)


def test_pbdlib_file_regressions(tmp_path):
    from skills.families import load_pbdlib

    x, A, b = np.cumsum(np.ones((20, 2)), 0), np.stack([np.eye(2)] * 2), np.zeros((2, 2))
    for arrays, match in ((dict(x_0=x, A_0=np.array(1.0), b_0=b), "A_0.*3-D"),        # was IndexError
                          (dict(x_0=x, A_0=A, b_0=b[:1]), "A_0 holds 2 frames but b_0 1"),  # was IndexError
                          (dict(x_0=x[:, :1], A_0=A, b_0=b), "demo 0")):
        np.savez(tmp_path / "p.npz", **arrays)
        with pytest.raises(SkillError, match=match) as e:
            load_pbdlib(tmp_path / "p.npz")
        _clean(e)
    np.savez(tmp_path / "p.npz", x_0=x, A_0=A, b_0=b)
    blob = bytearray((tmp_path / "p.npz").read_bytes())
    blob[-300] ^= 0xFF          # a flipped byte: a CRC error (was zipfile.BadZipFile)
    (tmp_path / "p.npz").write_bytes(bytes(blob))
    with pytest.raises(SkillFileError):
        load_pbdlib(tmp_path / "p.npz")


@pytest.fixture(scope="module")
def skill_parts():
    meta, tensors, _ = fuzz._valid_skill()
    return meta, tensors


@pytest.mark.parametrize("edit, match", [
    (lambda m, t: t.update({"policy.x_scale": np.array(1, np.int8)}), "policy.x_scale.*floating point"),  # IndexError
    (lambda m, t: t.update({"policy.x_scale": np.zeros((2, 3))}), "policy.x_scale.*<= 0"),
    (lambda m, t: t.update({"policy.a": np.full((2, 3, 12), np.nan)}), "policy.a.*NaN"),
    (lambda m, t: t.update({"train_states.1": np.zeros((5, 3))}), r"train_states.1.*shape \(5, 3\)"),
    (lambda m, t: t.pop("relevance.Z"), "lacks 'relevance.Z'"),
    (lambda m, t: m["config"].update(seed={}), "seed = {}"),                                           # TypeError
    (lambda m, t: m.update(config=[1]), "'config' is list"),
    (lambda m, t: m.update(n_frames=3), r"expected \(3,\) numbers"),
    (lambda m, t: m.update(dim=4), "'dim' = 4"),
    (lambda m, t: m.update(start_frame=7), "'start_frame' = 7"),
    (lambda m, t: m.update(extra_widths=[2]), r"train_extras.*shape"),
    (lambda m, t: m.update(common_keypoints=[0.2]), "common_keypoints"),
    (lambda m, t: m.update(bridges=[{"frame": 0}]), "lacks 'start_phase'"),
    (lambda m, t: m.update(version=2), "format version 2; this tpgp reads version 4: train the skill again"),
])
def test_skill_file_regressions(tmp_path, skill_parts, edit, match):
    import copy

    meta, tensors = copy.deepcopy(skill_parts[0]), dict(skill_parts[1])
    edit(meta, tensors)
    fuzz.write_skill_parts(tmp_path / "s.pt", meta, tensors)
    with pytest.raises(SkillFileError, match=match) as e:
        TPGP.load(tmp_path / "s.pt")
    _clean(e)


def test_a_valid_skill_file_still_loads_and_rolls_out(tmp_path, skill_parts):
    fuzz.write_skill_parts(tmp_path / "s.pt", *skill_parts)
    fuzz._roll(TPGP.load(tmp_path / "s.pt"))


@pytest.mark.parametrize("options, match", [
    (dict(augment_copies=[]), "augment_copies"), (dict(augment_copies=None), "augment_copies"),   # TypeError
    (dict(seed=-np.inf), "seed"), (dict(seed="3"), "seed"), (dict(seed=1.5), "seed"),            # Overflow/Value
    (dict(fusion=[1]), "fusion"), (dict(transit_bridge=np.array([1, 2])), "transit_bridge"),
    (dict(variance_minimisation="no"), "variance_minimisation = 'no'; pass True or False"),
    (dict(n_inducing=0), "n_inducing = 0; use at least 2 inducing points"), (dict(lr=float("nan")), "lr"),
    (dict(max_steps_factor=1e300), "max_steps_factor"), (dict(relevance_samples=0), "relevance_samples"),
])
def test_tpgp_option_regressions(options, match):
    with pytest.raises(SkillError, match=match) as e:
        TPGP(**options)
    _clean(e)


@pytest.mark.parametrize("options", [dict(min_duration_std="auto"), dict(tol="auto"), dict(control_cost=[[0.1], {}]),
                                     dict(n_states=2.0), dict(seed=-1), dict(start_frame="yes"), dict(sequence=[1])])
def test_tpgmm_option_regressions(options):
    with pytest.raises(SkillError) as e:
        TPGMM(**options)
    _clean(e)


def test_preset_and_override_regressions(tmp_path):
    from skills.config import apply_overrides, load_preset

    (tmp_path / "bin.yaml").write_bytes(b"\xb1\x00\xff")
    (tmp_path / "dir.yaml").mkdir()
    (tmp_path / "keys.yaml").write_text("1: 2\nx: 3\n")
    for arg, match in ((tmp_path / "bin.yaml", "not UTF-8"), (tmp_path / "dir.yaml", "is a folder"),
                       ("x" * 300, "could not be read"), (tmp_path / "keys.yaml", r"unknown TPGP option\(s\) \['1', 'x'\]"),
                       (3, "pass a preset name")):
        with pytest.raises(SkillFileError, match=match) as e:
            load_preset(arg)
        _clean(e)
    with pytest.raises(SkillError, match="augment_copies = None"):
        TPGP(**apply_overrides({}, ["augment_copies="]))
    with pytest.raises(SkillError, match="pass a list"):
        apply_overrides({}, -5)
    assert apply_overrides({}, "beta=1.5") == {"beta": 1.5}   # one text is one override


def test_scenario_regressions(tmp_path):
    from robot.scenario import ScenarioError, load_scenario

    for data in ("cameras: -2\n", "cameras: [1, 2]\n", "plant_config: {time_step: .nan}\n"):
        with pytest.raises(ScenarioError) as e:
            load_scenario(data=data)
        _clean(e)
    with pytest.raises(ScenarioError, match="not a path"):
        load_scenario(3)
    with pytest.raises(ScenarioError, match="could not be read"):
        load_scenario("x" * 300)
    with pytest.raises(ScenarioError, match="is a folder"):
        load_scenario(tmp_path)
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe")
    with pytest.raises(ScenarioError, match="not UTF-8"):
        load_scenario(tmp_path / "bin.yaml")


def _reshelving_demo(demo):
    """A 2-D three-frame demo lifted to 3-D, with the extras a recorded re-shelving demo has."""
    T = demo.n_samples
    frames = [Frame(np.append(f.origin, 0.0), np.pad(f.rotation, (0, 1)) + np.diag([0.0, 0.0, 1.0])) for f in demo.frames]
    closed = (np.arange(T) > T // 3) & (np.arange(T) < 2 * T // 3)
    return Demonstration(np.column_stack([demo.positions, np.linspace(0.3, 0.1, T)]), frames,
                         {"orientation": np.tile([1.0, 0.0, 0.0, 0.0], (T, 1)),
                          "gripper_command": np.where(closed, 0.0, 0.08)[:, None]}, dt=demo.dt)


@pytest.fixture(scope="module")
def reshelving_skill_file(tmp_path_factory):
    """A tiny re-shelving skill saved as `save` writes it: (skill path, its settings as a dict)."""
    from tpgp.reshelving.skill import ReshelvingSkill

    demos = [_reshelving_demo(d) for d in tasks.three_frame(4, seed=0)]
    path = str(tmp_path_factory.mktemp("reshelve") / "skill.pt")
    ReshelvingSkill.fit(demos[:3], demos[3:], **fuzz.TINY_TPGP).save(path)
    with open(path + ".reshelve.json") as f:
        return path, json.load(f)


def _load_reshelving(path, meta=None, raw=None):
    from tpgp.reshelving.skill import ReshelvingSkill

    with open(path + ".reshelve.json", "wb") as f:
        f.write(raw if raw is not None else json.dumps(meta).encode())
    return ReshelvingSkill.load(path)


@pytest.mark.parametrize("edit, match", [
    (lambda m: m["settings"].update(frames=3), r"settings.frames is int 3; expected a list of distinct names"),  # TypeError
    (lambda m: m["settings"].update(frames=["carton", "carton"]), "settings.frames.*distinct names"),
    (lambda m: m["settings"].update(frames=["base", "table"]), "settings.frames.*among"),
    (lambda m: m["settings"].update(frames=[]), "settings.frames"),
    (lambda m: m["settings"].update(shelf=1), r"unknown setting\(s\) \['shelf'\]"),                          # TypeError
    (lambda m: m["settings"].update(orientation=["frame"]), "settings.orientation.*one of"),
    (lambda m: m["settings"].update(method="tpgmm"), "settings.method.*'tpgp'"),
    (lambda m: m["settings"].update(variance_minimisation="yes"), "settings.variance_minimisation.*true or false"),
    (lambda m: m["settings"].update(rate_hz=0), "settings.rate_hz.*> 0"),
    (lambda m: m["settings"].update(rate_hz=float("nan")), "settings.rate_hz.*finite"),
    (lambda m: m["settings"].update(rate_hz=True), "settings.rate_hz is bool"),
    (lambda m: m["settings"].update(seed=1.5), "settings.seed.*whole number"),
    (lambda m: m["settings"].update(seed=False), "settings.seed is bool"),
    (lambda m: m["settings"].update(contact_refinement=-1.0), "settings.contact_refinement.*>= 0"),
    (lambda m: m["settings"].update(tpgp_options=[]), "settings.tpgp_options.*an object"),
    (lambda m: m.update(settings=[1]), "'settings' is list"),                                          # AttributeError
    (lambda m: m.pop("settings"), "'settings' is no entry"),                                           # KeyError
    (lambda m: m.update(goals_local=None), "'goals_local' is NoneType"),
    (lambda m: m["goals_local"].update(carton=[0.0, 0.1]), "goals_local.carton.*3 finite numbers"),
    (lambda m: m["goals_local"].update(goal=["0", "0", "0"]), "goals_local.goal.*3 finite numbers"),
    (lambda m: m["goals_local"].pop("goal"), "goals_local.goal is no entry"),
    (lambda m: m["goals_local"].update(shelf=[0, 0, 0]), r"unknown goal\(s\) \['shelf'\]"),
    (lambda m: m.update(info=[]), "'info' is list"),
    (lambda m: m.update(version=2), "'version' is int 2; expected 1"),
    (lambda m: m.update(version=True), "'version' is bool"),
    (lambda m: m.update(format="tpgp.skill"), "not a re-shelving skill settings file"),
    (lambda m: m["settings"].update(frames=["carton", "goal"]), r"over 3 frame\(s\).*frames \['carton', 'goal'\]"),
])
def test_reshelving_settings_regressions(reshelving_skill_file, edit, match):
    import copy

    path, meta = reshelving_skill_file
    meta = copy.deepcopy(meta)
    edit(meta)
    with pytest.raises(SkillFileError, match=match) as e:
        _load_reshelving(path, meta)
    _clean(e)


@pytest.mark.parametrize("raw, match", [(b"\xb1\x00\xff", "not UTF-8"), (b"[]", "not a re-shelving skill settings file"),
                                        (b"null", "not a re-shelving"), (b"{not json", "not valid JSON"),
                                        (b"1" * 5000, "not valid JSON")])   # was UnicodeDecodeError, AttributeError
def test_reshelving_settings_file_regressions(reshelving_skill_file, raw, match):
    with pytest.raises(SkillFileError, match=match) as e:
        _load_reshelving(reshelving_skill_file[0], raw=raw)
    _clean(e)


def test_reshelving_skill_file_regressions(tmp_path, reshelving_skill_file):
    import shutil

    from tpgp.reshelving.skill import ReshelvingSkill

    path, meta = reshelving_skill_file
    (tmp_path / "dir.pt.reshelve.json").mkdir()
    for name, match in (("missing.pt", "does not exist"), ("dir.pt", "is a folder")):
        with pytest.raises(SkillFileError, match=match) as e:
            ReshelvingSkill.load(tmp_path / name)
        _clean(e)
    # the settings beside a 2-D skill, and beside a skill without the orientation extra
    _, _, raw = fuzz._valid_skill()
    (tmp_path / "2d.pt").write_bytes(raw)
    with pytest.raises(SkillFileError, match="holds a 2-D skill over 2 frame"):
        _load_reshelving(str(tmp_path / "2d.pt"), meta)
    parts = fuzz.read_skill_parts(path)
    parts[0]["extra_names"] = [n.replace("orientation_in_goal", "heading") for n in parts[0]["extra_names"]]
    fuzz.write_skill_parts(tmp_path / "noextra.pt", *parts)
    with pytest.raises(SkillFileError, match=r"lacks the extra\(s\) \['orientation_in_goal \(4 wide\)'\]") as e:
        _load_reshelving(str(tmp_path / "noextra.pt"), meta)
    _clean(e)
    # what `save` writes loads, and a field the file lacks keeps its default
    shutil.copy(path, tmp_path / "ok.pt")
    back = _load_reshelving(str(tmp_path / "ok.pt"), meta)
    assert back.frame_names == ("base", "carton", "goal") and back.settings.rate_hz == 20.0
    lean = {**meta, "settings": {k: v for k, v in meta["settings"].items() if k != "contact_refinement"}}
    lean["settings"]["rate_hz"] = 10
    back = _load_reshelving(str(tmp_path / "ok.pt"), lean)
    assert back.settings.contact_refinement == 2.0 and back.settings.rate_hz == 10.0

@pytest.mark.parametrize("argv, message", [
    (["demo2d", "--out", "out", "--threads", str(10**21)], "--threads"),     # was ValueError from torch
    (["demo2d", "--out", "afile"], "it is a file"),                          # was FileExistsError
    (["demo2d", "--out", "x" * 300], "too long"),                            # was OSError
    (["demo2d", "--out", "y/" * 2100], "too long"),                          # was RecursionError
    (["demo2d", "--out", "out", "--seed", "-5"], "--seed -5"),
    (["bench2d", "--task", "two-frame", "--json", "afile/x"], "is a file"),
    (["bench2d", "--task", "two-frame", "--methods", ","], "names no method"),
    (["bench-pbdlib", "--data", "good.npz", "--seed", "-1"], "--seed -1"),   # was ValueError from numpy
    (["suite", "--jobs", "0"], "jobs = 0"),
    (["suite", "--families", ","], "no task family"),
    (["suite", "--out", "afile"], "it is a file"),
    (["scene", "--record-fps", "nan"], "--record-fps nan"),
    (["scene", "--scenario", "x" * 300], "could not be read"),                # was OSError
    (["scene", "--record", "afile/x.html"], "is a file"),
])
def test_command_line_regressions(argv, message):
    from tpgp.cli import main

    with fuzz.cli_sandbox(argv[0]) as err:
        rc = main(argv)
    lines = err.getvalue().strip().splitlines()
    assert rc == 2 and len(lines) == 1 and message in lines[0], lines


@pytest.mark.parametrize("call", [
    lambda: __import__("perception").look_at(None, [0, 0, 0]),
    lambda: __import__("perception").look_at([0, 0, 1], [0, 0, 0], up=[1, 2]),
    lambda: __import__("perception").camera_config("c", __import__("perception").look_at([1, 0, 1], [0, 0, 0]),
                                                   width=-6e-5),
    lambda: __import__("perception").camera_config([1], __import__("perception").look_at([1, 0, 1], [0, 0, 0])),
    lambda: __import__("perception").camera_config("c", None),
])
def test_perception_constructor_regressions(call):
    from perception import PerceptionError

    with pytest.raises(PerceptionError) as e:
        call()
    _clean(e)


def test_tag_layout_size_is_checked():
    from pydrake.math import RigidTransform

    from perception import TagLayoutError, TagSpec
    from perception.tags import check_layout

    with pytest.raises(TagLayoutError, match="positive length"):
        check_layout([TagSpec(1, "carton", "milk_carton::carton", RigidTransform(), "0.05")])


def test_safe_npz_reader_reads_what_numpy_writes(tmp_path):
    from skills.npz import NpzReader

    np.savez_compressed(tmp_path / "a.npz", x=np.arange(6.0).reshape(2, 3), s=np.array("text"), n=np.array(3))
    with NpzReader(tmp_path / "a.npz", "a test file") as z:
        assert z.files == {"x", "s", "n"}
        np.testing.assert_array_equal(z["x"], np.arange(6.0).reshape(2, 3))
        assert z.text("s") == "text" and z.whole("n") == 3
    with zipfile.ZipFile(tmp_path / "a.npz") as zf:
        assert sorted(zf.namelist()) == ["n.npy", "s.npy", "x.npy"]
    assert json.dumps(fuzz.FORBIDDEN)
