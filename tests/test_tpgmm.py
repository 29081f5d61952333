import numpy as np
import pytest

from skills import Demonstration, Frame, RolloutResult
from skills.errors import DemonstrationError, SkillError
from skills.metrics import frechet_distance
from skills.tpgmm import TPGMM


def base_curve(T=60):
    s = np.linspace(0.0, 1.0, T)
    # smooth start and stop, like a drawn reaching motion
    u = 0.5 - 0.5 * np.cos(np.pi * s)
    return np.stack([10.0 * u, 3.0 * np.sin(np.pi * u)], axis=1)


def rigid(angle, offset):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]]), np.asarray(offset, float)


def transformed_demo(curve, angle, offset):
    """The curve and both its frames (at the start, and at the end pointing
    along +x) moved by one rigid transform."""
    R, o = rigid(angle, offset)
    pts = curve @ R.T + o
    frames = [Frame(curve[0] @ R.T + o, R), Frame(curve[-1] @ R.T + o, R)]
    return Demonstration(pts, frames), pts


def training_set(n=4):
    curve = base_curve()
    rng = np.random.default_rng(1)
    return [transformed_demo(curve, rng.uniform(-np.pi, np.pi), rng.uniform(-20, 20, 2))[0] for _ in range(n)]


@pytest.mark.parametrize("sequence", ["viterbi", "forward"])
def test_reproduces_transformed_copies_of_one_curve(sequence):
    demos = training_set()
    model = TPGMM(n_states=8, sequence=sequence, control_cost=1e-3, reg=1e-3, n_iter=20).fit(demos)
    curve = base_curve()
    for angle, offset in [(0.9, [30.0, -5.0]), (-2.5, [-12.0, 8.0])]:
        new, expected = transformed_demo(curve, angle, offset)
        out = model.rollout(expected[0], new.frames)
        assert isinstance(out, RolloutResult)
        assert out.positions.shape[1] == 2 and len(out.phase) == len(out)
        np.testing.assert_allclose(out.positions[0], expected[0])
        err = frechet_distance(out.positions, expected)
        assert err < 0.5, f"{sequence}: Frechet {err:.3f} to the transformed curve (length ~12)"
        assert np.linalg.norm(out.positions[-1] - expected[-1]) < 0.5
        np.testing.assert_allclose(out.relevance.sum(axis=1), 1.0)
        assert out.std.shape == out.positions.shape


def test_wrong_frames_break_the_reproduction():
    """The check above can fail: with the target frame moved away from where
    the curve ends, the reproduction no longer matches the curve."""
    demos = training_set()
    model = TPGMM(n_states=8, control_cost=1e-3, n_iter=20).fit(demos)
    new, expected = transformed_demo(base_curve(), 0.9, [30.0, -5.0])
    moved = [new.frames[0], Frame(new.frames[1].origin + [0.0, 6.0], new.frames[1].rotation)]
    out = model.rollout(expected[0], moved)
    assert frechet_distance(out.positions, expected) > 2.0


def test_em_increases_likelihood_and_keeps_left_to_right():
    # Noisy copies and a negligible regulariser: plain EM must not lose likelihood.
    rng = np.random.default_rng(0)
    demos = [Demonstration(d.positions + rng.normal(0.0, 0.3, d.positions.shape), d.frames) for d in training_set(3)]
    model = TPGMM(n_states=5, n_iter=15, tol=0.0, reg=1e-8).fit(demos)
    ll = np.asarray(model.loglik_)
    assert ll[-1] > ll[0] + 1.0
    assert np.all(np.diff(ll) >= -1e-6 * np.abs(ll[:-1]))
    assert np.allclose(np.tril(model.trans_, -1), 0.0)
    assert np.allclose(np.triu(model.trans_, 2), 0.0)
    np.testing.assert_allclose(model.trans_.sum(axis=1), 1.0)


def test_forward_sequence_is_monotone_and_visits_states_in_order():
    model = TPGMM(n_states=6, sequence="forward", n_iter=10).fit(training_set(3))
    seq = model.forward_sequence(60)
    assert seq[0] == 0 and seq[-1] == 5
    assert np.all(np.diff(seq) >= 0)
    # durations learnt from the segmentation set the switching times
    first_switch = np.argmax(seq > 0)
    assert abs(first_switch - model.duration_mean_[0]) <= 2


def test_batched_rollout_equals_single_and_is_deterministic():
    demos = training_set()
    a = TPGMM(n_states=6, n_iter=10, seed=3).fit(demos)
    b = TPGMM(n_states=6, n_iter=10, seed=3).fit(demos)
    starts = np.stack([d.positions[0] for d in demos[:2]])
    outs = a.rollout(starts, [d.frames for d in demos[:2]])
    assert len(outs) == 2
    for out, d in zip(outs, demos[:2]):
        np.testing.assert_array_equal(out.positions, b.rollout(d.positions[0], d.frames).positions)


def test_bad_input_raises_typed_errors():
    demos = training_set(2)
    with pytest.raises(SkillError, match="before fit"):
        TPGMM().rollout(np.zeros(2), demos[0].frames)
    with pytest.raises(SkillError, match="sequence"):
        TPGMM(sequence="greedy")
    with pytest.raises(SkillError, match="n_states"):
        TPGMM(n_states=0)
    with pytest.raises(SkillError, match="control_cost"):
        TPGMM(control_cost=-1.0)
    with pytest.raises(SkillError, match="duration_model"):
        TPGMM(duration_model="poisson")
    with pytest.raises(SkillError, match="state_choice"):
        TPGMM(state_choice="mode")
    with pytest.raises(DemonstrationError, match="shortest demonstration"):
        TPGMM(n_states=100).fit(demos)
    model = TPGMM(n_states=4, n_iter=5).fit(demos)
    with pytest.raises(SkillError, match="trained with 2"):
        model.rollout(np.zeros(2), demos[0].frames[:1])
    with pytest.raises(SkillError, match="start has shape"):
        model.rollout(np.zeros(3), demos[0].frames)
    with pytest.raises(SkillError, match="one frame list per start"):
        model.rollout(np.zeros((2, 2)), [demos[0].frames])
    with pytest.raises(SkillError, match="sequence_demo"):
        model.rollout(np.zeros(2), demos[0].frames, sequence_demo=7)
    with pytest.raises(SkillError, match="3-D"):
        model.rollout(np.zeros(2), [Frame.identity(3), Frame.identity(3)])


@pytest.mark.parametrize("options", [dict(start_frame=True), dict(duration_model="gaussian", state_choice="argmax")])
def test_options_still_reproduce_the_curve(options):
    model = TPGMM(n_states=8, sequence="forward", control_cost=1e-3, n_iter=20, **options).fit(training_set())
    new, expected = transformed_demo(base_curve(), 0.9, [30.0, -5.0])
    out = model.rollout(expected[0], new.frames)
    assert out.relevance.shape == (len(out), 2)
    np.testing.assert_allclose(out.relevance.sum(axis=1), 1.0)
    assert frechet_distance(out.positions, expected) < 0.6
