"""Attractor sequences are validated on construction and streamed with a zero-order hold."""
import numpy as np
import pytest

from robot.attractors import GRIPPER_OPEN, AttractorError, AttractorSequence, AttractorSource


def _seq(T=5, rate_hz=20.0):
    p = np.column_stack([np.linspace(0.3, 0.5, T), np.zeros(T), np.full(T, 0.4)])
    q = np.tile([0.0, 1.0, 0.0, 0.0], (T, 1))
    g = np.where(np.arange(T) < T // 2, GRIPPER_OPEN, 0.0)
    return p, q, g, rate_hz


def test_valid_sequence_is_stored_read_only():
    s = AttractorSequence(*_seq())
    assert len(s) == 5 and s.duration == pytest.approx(0.25)
    with pytest.raises(ValueError):
        s.positions[0, 0] = 1.0


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda p, q, g, r: (p[:, :2], q, g, r), r"positions must have shape \(T, 3\)"),
        (lambda p, q, g, r: (p, q[:4], g, r), r"quaternions must have shape \(5, 4\)"),
        (lambda p, q, g, r: (p, q, g[:3], r), r"gripper must have shape \(5,\)"),
        (lambda p, q, g, r: (np.where(np.arange(5)[:, None] == 3, np.nan, p), q, g, r), "positions of attractor 3 is not finite"),
        (lambda p, q, g, r: (p, np.where(np.arange(5)[:, None] == 1, np.inf, q), g, r), "quaternions of attractor 1 is not finite"),
        (lambda p, q, g, r: (p, q * np.where(np.arange(5)[:, None] == 2, 1.1, 1.0), g, r), "quaternion of attractor 2 has norm 1.1"),
        (lambda p, q, g, r: (p, q, g + 0.5, r), "gripper command of attractor 0"),
        (lambda p, q, g, r: (p, q, g, 0.0), "rate_hz"),
        (lambda p, q, g, r: (p, q, g, float("nan")), "rate_hz"),
        (lambda p, q, g, r: (p[:0], q[:0], g[:0], r), "T >= 1"),
        (lambda p, q, g, r: ([["a", "b", "c"]] * 5, q, g, r), "positions must be numeric"),
    ],
)
def test_malformed_sequence_raises_typed_error(change, match):
    with pytest.raises(AttractorError, match=match):
        AttractorSequence(*change(*_seq()))


def test_quaternions_are_renormalised_within_tolerance():
    p, q, g, r = _seq()
    s = AttractorSequence(p, q * (1 + 5e-4), g, r)
    np.testing.assert_allclose(np.linalg.norm(s.quaternions, axis=1), 1.0, atol=1e-12)


def test_source_holds_each_attractor_for_one_period_then_the_last():
    s = AttractorSequence(*_seq(T=4, rate_hz=10.0))
    src = AttractorSource(s, start_time=0.5)
    ctx = src.CreateDefaultContext()
    expected = [(0.0, 0), (0.55, 0), (0.6, 1), (0.69, 1), (0.8, 3), (5.0, 3)]
    for t, k in expected:
        ctx.SetTime(t)
        pose = src.GetOutputPort("attractor").Eval(ctx)
        np.testing.assert_allclose(pose[:3], s.positions[k])
        np.testing.assert_allclose(pose[3:], s.quaternions[k])
        assert src.GetOutputPort("gripper").Eval(ctx)[0] == s.gripper[k]
        assert src.GetOutputPort("index").Eval(ctx)[0] == k
    ctx.SetTime(0.89)
    assert src.GetOutputPort("done").Eval(ctx)[0] == 0.0
    ctx.SetTime(0.9)
    assert src.GetOutputPort("done").Eval(ctx)[0] == 1.0
    assert src.end_time == pytest.approx(0.9)


def test_source_refuses_what_is_not_a_sequence():
    with pytest.raises(AttractorError, match="needs an AttractorSequence"):
        AttractorSource(np.zeros((3, 7)))
    with pytest.raises(AttractorError, match="start_time"):
        AttractorSource(AttractorSequence(*_seq()), start_time=-1.0)
