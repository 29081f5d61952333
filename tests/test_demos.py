import numpy as np
import pytest

from skills import (Demonstration, DemonstrationError, Frame, SkillFileError, load_demonstrations,
                    save_demonstrations, validate_demonstrations)


def _demo(T=20, d=2, M=2, extras=None):
    frames = [Frame(np.full(d, float(m)), np.eye(d)) for m in range(M)]
    return Demonstration(np.linspace(0, 1, T)[:, None] * np.ones(d), frames, extras)


def test_phase_and_local():
    demo = _demo(T=11)
    np.testing.assert_allclose(demo.phase, np.arange(11) / 10)
    np.testing.assert_allclose(demo.local_positions(1), demo.positions - 1.0)


@pytest.mark.parametrize("make, match", [
    (lambda: _demo(T=9), "at least 10"),
    (lambda: Demonstration(np.full((12, 2), np.nan), [Frame.identity(2)]), "non-finite"),
    (lambda: Demonstration(np.zeros((12, 4)), [Frame(np.zeros(3), np.eye(3))]), "2-D or 3-D"),
    (lambda: Demonstration(np.zeros(12), [Frame.identity(2)]), r"\(T, d\)"),
    (lambda: Demonstration(np.zeros((12, 2)), []), "no reference frames"),
    (lambda: Demonstration(np.zeros((12, 2)), [Frame.identity(3)]), "3-D but the positions are 2-D"),
    (lambda: _demo(extras={"gripper": np.zeros((5, 1))}), "one row per sample"),
    (lambda: _demo(extras={"gripper": np.full((20, 1), np.inf)}), "NaN or inf"),
])
def test_demonstration_errors(make, match):
    with pytest.raises(DemonstrationError, match=match):
        make()


def test_set_validation_errors():
    with pytest.raises(DemonstrationError, match="3-D but demo 0 is 2-D"):
        validate_demonstrations([_demo(d=2), _demo(d=3)])
    with pytest.raises(DemonstrationError, match="has 3 frames but demo 0 has 2"):
        validate_demonstrations([_demo(M=2), _demo(M=3)])
    with pytest.raises(DemonstrationError, match="extras"):
        validate_demonstrations([_demo(extras={"g": np.zeros(20)}), _demo()])
    with pytest.raises(DemonstrationError, match="at least 2"):
        validate_demonstrations([_demo()], min_count=2)


def test_npz_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    demos = [Demonstration(rng.normal(size=(15 + i, 3)), [Frame.from_yaw(rng.normal(size=3), 0.3 * i)],
                           {"gripper": rng.uniform(size=(15 + i, 1)), "quat": rng.normal(size=(15 + i, 4))}, dt=0.05)
             for i in range(3)]
    path = tmp_path / "set.npz"
    save_demonstrations(path, demos, frame_names=["carton"])
    loaded, names = load_demonstrations(path, return_names=True)
    assert names == ["carton"]
    for a, b in zip(demos, loaded):
        np.testing.assert_array_equal(a.positions, b.positions)
        assert a.frames == b.frames
        assert sorted(a.extras) == sorted(b.extras)
        for k in a.extras:
            np.testing.assert_array_equal(a.extras[k], b.extras[k])
        assert b.dt == 0.05
    with np.load(path, allow_pickle=False) as data:  # readable without pickle
        assert str(data["schema"]) == "tpgp.demonstrations"


def test_load_errors(tmp_path):
    with pytest.raises(SkillFileError, match="does not exist"):
        load_demonstrations(tmp_path / "nope.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(SkillFileError, match="could not be read"):
        load_demonstrations(bad)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(SkillFileError, match="n_demos"):
        load_demonstrations(other)
    trunc = tmp_path / "trunc.npz"
    np.savez(trunc, n_demos=np.array(1), schema_version=np.array(1))
    with pytest.raises(SkillFileError, match="positions_0"):
        load_demonstrations(trunc)
    ver = tmp_path / "ver.npz"
    np.savez(ver, n_demos=np.array(0), schema_version=np.array(99))
    with pytest.raises(SkillFileError, match="version 99"):
        load_demonstrations(ver)
