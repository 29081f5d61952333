"""TPGP(fusion="position"): the frames' own rollouts blended in position by the relevance."""

import json

import numpy as np
import pytest
import torch

from skills import TPGP, SkillError
from skills.errors import SkillFileError
from skills.metrics import goal_distances

from conftest import TPGP_FAST as FAST


@pytest.fixture(scope="module")
def skill(demos):
    torch.set_num_threads(1)
    return TPGP(seed=0, fusion="position", **FAST).fit(demos[:6], demos[6:])


def _batch(skill, configs):
    return skill.rollout(np.stack([c.start for c in configs]), [c.frames for c in configs])


def test_rollout_is_the_relevance_weighted_sum_of_the_frames_own_rollouts(skill, configs):
    c = configs[0]
    out = skill.rollout(c.start, c.frames)
    n = len(out)
    assert n == round(skill.mean_steps)
    np.testing.assert_allclose(out.phase, np.linspace(0, 1, n))
    np.testing.assert_allclose(out.relevance, skill.relevance(out.phase))
    np.testing.assert_allclose(out.relevance.sum(1), 1.0)
    local, _, _, reached = skill._local_rollouts(c.start[None], [c.frames], [out.phase])[0]
    assert reached and out.reached_end
    # each frame's own rollout starts at the start, so the blend does too
    np.testing.assert_allclose(local[:, 0], np.stack([c.start, c.start]), atol=1e-12)
    np.testing.assert_allclose(out.positions, np.einsum("tm,mtd->td", out.relevance, local), atol=1e-10)
    # a frame's own rollout is a step-fused rollout whose relevance is one-hot on it
    one_hot = skill._rollout_model().integrate(torch.as_tensor(c.start[None]), torch.as_tensor(np.array([[f.origin for f in c.frames]])),
                               torch.as_tensor(np.array([[f.rotation for f in c.frames]])), None, True,
                               torch.tensor([[0.0, 1.0]], dtype=torch.float64))
    X, P, length = one_hot[0][0].numpy(), one_hot[1][0].numpy(), int(one_hot[4][0])
    ph, keep = np.unique(P[:length], return_index=True)
    np.testing.assert_allclose(local[1, :, 0], np.interp(out.phase, ph, X[keep, 0]), atol=1e-10)
    assert np.all(out.std > 0) and out.extras["gripper"].shape == (n, 1)


def test_position_fusion_hands_over_and_reaches_both_goals(skill, configs):
    k1 = skill.keypoints[0]
    assert np.all(skill.relevance(np.linspace(0.05, k1 - 0.1, 10))[:, 0] > 0.5)
    assert np.all(skill.relevance(np.linspace(0.9, 1.0, 10))[:, 1] > 0.5)
    outs = _batch(skill, configs)
    gd = np.array([goal_distances(o.positions, c.goals) for o, c in zip(outs, configs)])
    assert np.median(gd) < 0.3, gd


def test_batched_equals_single(skill, configs):
    for out, c in zip(_batch(skill, configs[:3]), configs[:3]):
        np.testing.assert_allclose(out.positions, skill.rollout(c.start, c.frames).positions, atol=1e-10)


def test_save_load_keeps_the_fusion(skill, configs, tmp_path):
    path = tmp_path / "skill.pt"
    skill.save(path)
    loaded = TPGP.load(path)
    assert loaded.config.fusion == "position"
    c = configs[1]
    np.testing.assert_allclose(loaded.rollout(c.start, c.frames).positions, skill.rollout(c.start, c.frames).positions,
                               atol=1e-10)


def _rewrite_meta(path, out, edit):
    """A copy of the skill file `path` at `out`, its metadata changed by `edit(meta)`."""
    from skills.skillfile import read_skill_file, write_skill_file

    meta, tensors = read_skill_file(path)
    edit(meta)
    write_skill_file(out, json.dumps(meta), tensors)


def test_unknown_fusion_is_refused():
    with pytest.raises(SkillError, match="fusion = 'sum'; choose 'step'"):
        TPGP(fusion="sum")


def _with_local_starts(skill, value):
    import copy

    from skills.tpgp import make_config

    other = copy.copy(skill)
    other.__dict__.pop("_model", None)
    other.config = make_config(**{**skill.config.flat(), "local_starts": value})
    return other


def test_frames_local_starts_begin_where_the_frames_demos_began(skill, configs):
    # the start frame: the one in which the aligned demos' first positions spread least
    starts = np.stack([[dm.local_positions(m)[0] for m in range(2)] for dm in skill.alignment.demos])
    np.testing.assert_allclose(skill.local_start_means, starts.mean(0))
    spread = np.linalg.norm(starts - starts.mean(0), axis=-1).mean(0)
    assert skill.start_frame == int(np.argmin(spread))
    s, o = skill.start_frame, 1 - skill.start_frame
    other = _with_local_starts(skill, "frames")
    c, grid = configs[0], np.linspace(0, 1, 50)
    local = other._local_rollouts(c.start[None], [c.frames], [grid])[0][0]
    np.testing.assert_allclose(local[s, 0], c.start, atol=1e-12)
    np.testing.assert_allclose(local[o, 0], c.frames[o].to_global(skill.local_start_means[o][None])[0], atol=1e-10)
    # the start frame's own rollout is unchanged; the other frame's differs
    before = skill._local_rollouts(c.start[None], [c.frames], [grid])[0][0]
    np.testing.assert_allclose(local[s], before[s], atol=1e-10)
    assert np.abs(local[o] - before[o]).max() > 1e-3
    out = other.rollout(c.start, c.frames)
    np.testing.assert_allclose(out.positions, np.einsum(
        "tm,mtd->td", out.relevance, other._local_rollouts(c.start[None], [c.frames], [out.phase])[0][0]), atol=1e-10)


def test_save_load_keeps_the_local_starts(skill, configs, tmp_path):
    other = _with_local_starts(skill, "frames")
    path = tmp_path / "skill.pt"
    other.save(path)
    loaded = TPGP.load(path)
    assert loaded.config.local_starts == "frames" and loaded.start_frame == skill.start_frame
    c = configs[2]
    np.testing.assert_allclose(loaded.rollout(c.start, c.frames).positions, other.rollout(c.start, c.frames).positions,
                               atol=1e-10)
    # the means are needed to roll out with "frames"
    _rewrite_meta(path, tmp_path / "incomplete.pt", lambda meta: meta.pop("local_start_means"))
    with pytest.raises(SkillFileError, match="lacks 'local_start_means'"):
        TPGP.load(tmp_path / "incomplete.pt")


def test_bad_local_starts_are_refused():
    with pytest.raises(SkillError, match="local_starts = 'demo'; choose one of"):
        TPGP(fusion="position", local_starts="demo")
    with pytest.raises(SkillError, match="needs fusion='position'"):
        TPGP(local_starts="frames")


def test_relevance_delay_with_position_fusion(demos, configs):
    """The blend uses the delayed weights; "auto" scores each delay by the blended rollouts'
    mean Frechet distance to the relevance demos (the local rollouts made once)."""
    from skills.metrics import frechet_distance

    from skills.relevance import relevance_weights

    torch.set_num_threads(1)
    calls = []
    from skills.rollout import PositionFusion

    local_rollouts = PositionFusion.local_rollouts

    def spy(skill, model, starts, *args, **kw):
        calls.append(len(starts))
        return local_rollouts(skill, model, starts, *args, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(PositionFusion, "local_rollouts", staticmethod(spy))
        # without the term in the skill: the delay's search rolls out with it all the same
        sk = TPGP(**{**FAST, "seed": 0, "fusion": "position", "relevance_delay": "auto",
                     "variance_minimisation": False}).fit(demos[:6], demos[6:])
    assert calls == [len(demos[6:])] * 2      # the relevance data, then the search: once, not once per delay
    c = configs[0]
    local = sk._local_rollouts(c.start[None], [c.frames], [sk._position_grid()], vm=True)[0][0]
    held = demos[6:]
    for delay in (0.1, sk.relevance_delay_):
        sk.relevance_delay_ = delay
        out = sk.rollout(c.start, c.frames, variance_minimisation=True)
        np.testing.assert_allclose(out.relevance, relevance_weights(
            sk.relevance_export, np.clip(out.phase - delay, 0.0, 1.0)).numpy())
        np.testing.assert_allclose(out.positions, np.einsum("tm,mtd->td", out.relevance, local), atol=1e-10)
        outs = sk.rollout(np.stack([d.positions[0] for d in held]), [d.frames for d in held],
                          variance_minimisation=True)
        mean = np.mean([frechet_distance(d.positions, o.positions) for d, o in zip(held, outs)])
        assert mean == pytest.approx(sk.relevance_delay_scores[delay], rel=1e-9)
    assert sk.relevance_delay_scores[sk.relevance_delay_] == min(sk.relevance_delay_scores.values())
