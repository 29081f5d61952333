import numpy as np
import pytest

from skills import tasks
from skills.errors import SkillError


def test_seeded_and_different_seeds():
    a, b, c = tasks.two_frame(3, seed=4), tasks.two_frame(3, seed=4), tasks.two_frame(3, seed=5)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.positions, y.positions)
    assert not np.allclose(a[0].positions[:5], c[0].positions[:5])


@pytest.mark.parametrize("task, M", [("two-frame", 2), ("three-frame", 3)])
def test_configuration_constraints(task, M):
    configs = tasks.sample_configurations(task, 200, seed=0)
    starts = np.stack([c.start for c in configs])
    assert abs(starts.std() - tasks.START_STD) < 0.05
    for c in configs:
        o = c.goals
        assert o.shape == (M, 2) and np.all((o >= 1) & (o <= 9))
        dists = np.linalg.norm(o[:, None] - o[None], axis=-1)[np.triu_indices(M, 1)]
        assert dists.min() >= 3.0
        prev = c.start
        for f in c.frames:  # x-axis within 60 deg of the line of sight
            sight = (f.origin - prev) / np.linalg.norm(f.origin - prev)
            assert f.rotation[:, 0] @ sight >= np.cos(np.deg2rad(60)) - 1e-9
            prev = f.origin


@pytest.mark.parametrize("task", ["two-frame", "three-frame"])
def test_expert_visits_frames_along_their_x_axis(task):
    for c in tasks.sample_configurations(task, 10, seed=3):
        ex = tasks.expert_trajectory(task, c.start, c.frames, n_samples=800)
        np.testing.assert_allclose(ex[0], c.start)
        np.testing.assert_allclose(ex[-1], c.frames[-1].origin, atol=1e-9)
        for f in c.frames:
            local = f.to_local(ex)
            k = np.argmin(np.linalg.norm(local, axis=1))
            assert np.linalg.norm(local[k]) < 0.06
            # the samples just before the origin lie on the negative x-axis
            before = local[k - 10:k]  # ~0.4 of path just before the origin
            assert np.all(np.abs(before[:, 1]) < 1e-6) and np.all(before[:, 0] < 0.06)


def test_demonstrations_are_human_like():
    demos = tasks.two_frame(12, seed=1)
    lengths = [d.n_samples for d in demos]
    assert min(lengths) >= 180 and max(lengths) <= 220 and len(set(lengths)) > 3
    for d in demos:
        goals = np.stack([f.origin for f in d.frames])
        gd = np.linalg.norm(d.positions[:, None] - goals[None], axis=-1).min(0)
        assert np.all(gd < 0.1)
        ex = tasks.expert_trajectory("two-frame", d.positions[0], d.frames)
        dev = np.linalg.norm(d.positions[:, None] - ex[None], axis=-1).min(1)
        assert 0.0 < dev.max() < 1.5  # varied, but the same task
        g = d.extras["gripper"][:, 0]
        assert g[0] == 1 and g[-1] == 1 and g.min() == 0
        speed = np.linalg.norm(np.diff(d.positions, axis=0), axis=1)
        assert speed.std() / speed.mean() > 0.2  # random speed profile


def test_task_errors():
    with pytest.raises(SkillError, match="unknown task"):
        tasks.sample_configurations("four-frame", 3, 0)
    with pytest.raises(SkillError, match="2 frames but 3"):
        c = tasks.sample_configurations("three-frame", 1, 0)[0]
        tasks.expert_trajectory("two-frame", c.start, c.frames)
    with pytest.raises(SkillError, match="at least 1"):
        tasks.two_frame(0, seed=0)
