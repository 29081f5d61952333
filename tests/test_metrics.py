import functools

import numpy as np
import pytest

from skills import Frame
from skills.errors import SkillError
from skills.metrics import (final_displacement_error, frechet_distance, frechet_distances, goal_distances,
                            mann_whitney_less, median_interval)


def frechet_reference(P, Q):
    """Eiter and Mannila's recursive definition, memoised; only for small curves."""
    P, Q = np.asarray(P, float), np.asarray(Q, float)

    @functools.lru_cache(maxsize=None)
    def c(i, j):
        d = float(np.linalg.norm(P[i] - Q[j]))
        if i == 0 and j == 0:
            return d
        if i == 0:
            return max(c(0, j - 1), d)
        if j == 0:
            return max(c(i - 1, 0), d)
        return max(min(c(i - 1, j), c(i - 1, j - 1), c(i, j - 1)), d)

    return c(len(P) - 1, len(Q) - 1)


@pytest.mark.parametrize("n,m,d", [(1, 1, 2), (1, 7, 2), (6, 1, 3), (5, 9, 2), (12, 8, 2), (15, 15, 3)])
def test_frechet_matches_recursive_reference(n, m, d):
    rng = np.random.default_rng(n * 100 + m)
    for _ in range(5):
        P = rng.normal(size=(n, d)).cumsum(0)
        Q = rng.normal(size=(m, d)).cumsum(0)
        assert frechet_distance(P, Q) == pytest.approx(frechet_reference(P, Q), abs=1e-12)
        assert frechet_distance(Q, P) == pytest.approx(frechet_reference(P, Q), abs=1e-12)


def test_frechet_distances_of_many_pairs_equal_each_pair_exactly():
    rng = np.random.default_rng(5)
    Ps = [rng.normal(size=(n, 2)).cumsum(0) for n in (1, 1, 4, 9, 13, 2)]
    Qs = [rng.normal(size=(m, 2)).cumsum(0) for m in (1, 6, 11, 3, 13, 1)]
    batch = frechet_distances(Ps, Qs)
    assert batch.shape == (6,)
    for P, Q, value in zip(Ps, Qs, batch):   # only max and min touch the distances: exact
        assert value == frechet_distance(P, Q) == pytest.approx(frechet_reference(P, Q), abs=1e-12)
    import skills.metrics as metrics   # in chunks of a few cells at a time: the same values

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(metrics, "_FRECHET_CELLS", 50)
        assert np.array_equal(frechet_distances(Ps, Qs), batch)
    with pytest.raises(SkillError, match="pairs"):
        frechet_distances(Ps, Qs[:-1])
    with pytest.raises(SkillError, match="one dimension"):
        frechet_distances([np.zeros((3, 2))], [np.zeros((3, 3))])


def test_frechet_known_values():
    line = np.stack([np.linspace(0, 1, 11), np.zeros(11)], 1)
    assert frechet_distance(line, line) == 0.0
    assert frechet_distance(line, line + [0.0, 2.0]) == pytest.approx(2.0)
    # Reversed curve: the leash must span the whole length at the start.
    assert frechet_distance(line, line[::-1]) == pytest.approx(1.0)
    # Resampling a straight line changes only by the sample spacing.
    fine = np.stack([np.linspace(0, 1, 101), np.zeros(101)], 1)
    assert frechet_distance(line, fine) <= 0.05 + 1e-12


def test_frechet_rejects_bad_input():
    with pytest.raises(SkillError, match="one dimension"):
        frechet_distance(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(SkillError, match=r"\(n, d\)"):
        frechet_distance(np.zeros(3), np.zeros((3, 1)))
    with pytest.raises(SkillError, match="NaN"):
        frechet_distance(np.array([[0.0, np.nan]]), np.zeros((2, 2)))


def test_goal_distances():
    traj = np.stack([np.linspace(0, 4, 41), np.zeros(41)], 1)
    goals = np.array([[2.0, 1.0], [5.0, 0.0], [0.0, -3.0]])
    np.testing.assert_allclose(goal_distances(traj, goals), [1.0, 1.0, 3.0])
    np.testing.assert_allclose(goal_distances(traj, np.array([4.0, 0.0])), [0.0])
    with pytest.raises(SkillError, match="3-D"):
        goal_distances(traj, np.zeros((1, 3)))


def test_final_displacement_error():
    traj = np.array([[0.0, 0.0], [1.0, 1.0], [3.0, 4.0]])
    ref = np.array([[0.0, 0.0], [0.0, 0.0]])
    assert final_displacement_error(traj, ref) == pytest.approx(5.0)
    assert final_displacement_error(traj, np.array([3.0, 0.0])) == pytest.approx(4.0)
    # Expressed in a rotated, shifted target frame the error length is unchanged.
    frame = Frame.from_angle([10.0, -2.0], 0.7)
    assert final_displacement_error(traj, ref, frame) == pytest.approx(5.0)
    with pytest.raises(SkillError, match="skills.Frame"):
        final_displacement_error(traj, ref, frame="target")
    with pytest.raises(SkillError, match="3-D"):
        final_displacement_error(traj, ref, Frame.identity(3))


def test_mann_whitney_less():
    rng = np.random.default_rng(0)
    low, high = rng.normal(0.0, 1.0, 30), rng.normal(2.0, 1.0, 30)
    assert mann_whitney_less(low, high) < 0.001
    assert mann_whitney_less(high, low) > 0.99
    assert mann_whitney_less([1.0, 1.0], [1.0, 1.0]) == 1.0
    with pytest.raises(SkillError, match="non-empty"):
        mann_whitney_less([], [1.0])
    with pytest.raises(SkillError, match="NaN"):
        mann_whitney_less([np.nan], [1.0])


def test_median_interval_resamples_whole_groups():
    rng = np.random.default_rng(3)
    # 20 groups of 3 cases; each group shares an offset, as a split's held-out demos share a training set
    groups = np.repeat(np.arange(20), 3)
    values = 10.0 + rng.normal(0.0, 2.0, 20)[groups] + rng.normal(0.0, 0.1, 60)
    lo, hi = median_interval(values, groups, seed=1)
    assert lo < np.median(values) < hi
    assert (lo, hi) == median_interval(values, groups, seed=1)   # seeded
    # the group offsets dominate: treating the 60 cases as independent gives a narrower interval
    lo_i, hi_i = median_interval(values, np.arange(60), seed=1)
    assert hi - lo > 1.3 * (hi_i - lo_i)
    # identical groups carry no uncertainty
    assert median_interval([1.0, 2.0, 1.0, 2.0], [0, 0, 1, 1]) == (1.5, 1.5)
    with pytest.raises(SkillError, match="at least 2 groups"):
        median_interval([1.0, 2.0], [0, 0])
    with pytest.raises(SkillError, match="one label per value"):
        median_interval([1.0, 2.0], [0])
    with pytest.raises(SkillError, match="NaN"):
        median_interval([np.nan, 1.0], [0, 1])
    with pytest.raises(SkillError, match="confidence"):
        median_interval([1.0, 2.0], [0, 1], confidence=95)
