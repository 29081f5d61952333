import copy
import json

import numpy as np
import pytest
import torch

from skills import TPGP, Demonstration, DemonstrationError, Frame, SkillError, SkillFileError, tasks
from skills.alignment import align_keypoints
from skills.metrics import goal_distances

from conftest import TPGP_FAST as FAST


@pytest.fixture(scope="module")
def skill(demos):
    torch.set_num_threads(1)
    return TPGP(seed=0, **FAST).fit(demos[:6], demos[6:])


@pytest.fixture(scope="module")
def paper_skill(demos):
    """The fixture's skill with the paper's risk term (no variance floor): same training."""
    torch.set_num_threads(1)
    return TPGP(seed=0, risk_variance_floor=0.0, **FAST).fit(demos[:6], demos[6:])


def _edit_file(src, dst, edit):
    """Copy a saved skill with its metadata changed by ``edit(meta)``."""
    from skills.skillfile import read_skill_file, write_skill_file

    meta, tensors = read_skill_file(src)
    edit(meta)
    write_skill_file(dst, json.dumps(meta), tensors)


def _batch(skill, configs, **kw):
    return skill.rollout(np.stack([c.start for c in configs]), [c.frames for c in configs], **kw)


def test_relevance_switches_at_the_frame_one_keypoint(skill):
    k1 = skill.keypoints[0]
    before = skill.relevance(np.linspace(0.1, k1 - 0.05, 20))
    after = skill.relevance(np.linspace(k1 + 0.2, 1.0, 20))
    assert np.all(before[:, 0] > 0.5), before[:, 0]
    assert np.all(after[:, 1] > 0.5), after[:, 1]
    np.testing.assert_allclose(skill.relevance(np.linspace(0, 1, 50)).sum(1), 1.0)


def test_default_relevance_has_the_outlier_density(skill, demos):
    """TPGP's default relevance_outlier_weight (0.3) reaches the relevance GP; 0 is the paper's eq. 15
    and trains other weights."""
    assert skill.config.relevance_outlier_weight == 0.3 and skill.relevance_model.outlier_weight == 0.3
    paper = TPGP(seed=0, relevance_outlier_weight=0.0, **FAST).fit(demos[:6], demos[6:])
    assert paper.relevance_model.outlier_weight == 0.0
    phase = np.linspace(0, 1, 50)
    assert not np.allclose(paper.relevance(phase), skill.relevance(phase))


def test_relevance_window_compares_displacements(skill, demos):
    """A relevance window turns the step data into displacements over that share of progress: the
    recorded ones against each frame's step predictions summed along them (fewer at the end)."""
    from skills.rollout import StepFusion, _windowed, windowed_relevance_data

    a = np.arange(10.0)[:, None]
    np.testing.assert_allclose(_windowed(a, 3)[:, 0], [3, 6, 9, 12, 15, 18, 21, 24, 17, 9])
    aligned = align_keypoints(demos[6:8], reference=demos[:6], common=skill.alignment.common).demos
    data = StepFusion().relevance_data(skill, aligned)
    assert windowed_relevance_data(data, 0.0) is data
    phase, mu, cov, target = windowed_relevance_data(data, 0.1)
    for n, dm in enumerate(aligned):
        T = len(data[3][n])
        k = round(0.1 * T)
        assert k > 1 and len(target[n]) == len(phase[n]) == T
        np.testing.assert_allclose(target[n][0], dm.positions[k] - dm.positions[0])
        np.testing.assert_allclose(mu[n][0], data[1][n][:k].sum(0))
        np.testing.assert_allclose(cov[n][-1], data[2][n][-1])


def test_an_auto_relevance_window_is_chosen_on_held_out_demos(demos, tmp_path):
    """``relevance_window="auto"`` trains one relevance per window of `RELEVANCE_WINDOWS` and keeps
    the one whose held-out rollouts score lowest; the skill file keeps the choice."""
    from skills.tpgp import RELEVANCE_WINDOWS

    sk = TPGP(seed=0, **{**FAST, "relevance_window": "auto"}).fit(demos[:6], demos[6:])
    assert set(sk.relevance_window_scores) == set(RELEVANCE_WINDOWS)
    assert sk.relevance_window_scores[sk.relevance_window_] == min(sk.relevance_window_scores.values())
    fixed = TPGP(seed=0, **{**FAST, "relevance_window": sk.relevance_window_}).fit(demos[:6], demos[6:])
    assert fixed.relevance_window_scores is None and fixed.relevance_window_ == sk.relevance_window_
    phase = np.linspace(0, 1, 40)
    np.testing.assert_allclose(sk.relevance(phase), fixed.relevance(phase), atol=1e-12)
    sk.save(tmp_path / "auto.skill")
    loaded = TPGP.load(tmp_path / "auto.skill")
    assert loaded.relevance_window_ == sk.relevance_window_
    assert loaded.relevance_window_scores == sk.relevance_window_scores
    with pytest.raises(SkillError, match="needs fusion='step'"):
        TPGP(fusion="position", relevance_window=0.1)


def test_rollout_result(skill, configs):
    c = configs[0]
    out = skill.rollout(c.start, c.frames)
    T = len(out)
    assert out.positions.shape == (T, 2) and out.phase.shape == (T,)
    assert out.relevance.shape == (T, 2) and out.std.shape == (T, 2)
    np.testing.assert_allclose(out.positions[0], c.start)
    assert out.phase[0] == 0.0 and out.phase[-1] == 1.0 and np.all(np.diff(out.phase) >= 0)
    assert out.reached_end
    assert np.all(out.std > 0)
    assert out.extras["gripper"].shape == (T, 1)
    assert out.most_relevant_frame.shape == (T,)
    assert set(np.unique(out.most_relevant_frame)) == {0, 1}
    # the gripper extra follows the skill: open at the start, closed between frame 1 and frame 2
    g = out.extras["gripper"][:, 0]
    mid = np.argmin(np.abs(out.phase - 0.5 * (skill.keypoints[0] + 1.0)))
    assert g[0] == 1 and g[mid] == 0
    assert out.matched_sample.shape == (T,)


def test_batched_equals_single(skill, configs):
    outs = _batch(skill, configs[:3])
    for out, c in zip(outs, configs[:3]):
        one = skill.rollout(c.start, c.frames)
        np.testing.assert_allclose(out.positions, one.positions, atol=1e-10)
        np.testing.assert_allclose(out.relevance, one.relevance, atol=1e-10)


def test_rollouts_approach_the_goals(skill, configs):
    outs = _batch(skill, configs)
    gd = np.array([goal_distances(o.positions, c.goals) for o, c in zip(outs, configs)])
    assert np.median(gd) < 0.3, gd  # the fast fixture; the full model is checked in the slow test


def test_risk_term_points_towards_the_demos(paper_skill):
    skill = paper_skill
    demo = skill.alignment.demos[0]
    local = demo.local_positions(0)
    # 22 offset states per scale; a random direction would point towards the demos half the time
    # (P(>= 70 % of 22) = 0.03). With 7 states one state decided the outcome: the fixture with
    # augment_horizon 5 had 6 / 7 and 6 / 7, with 3 6 / 7 and 5 / 7; with 22 states 2, 3 and 5
    # give 77-91 %, 91-100 % and 77-95 %.
    idx = np.arange(20, int(0.4 * len(local)), 3)
    rng = np.random.default_rng(0)
    for scale in (0.5, 1.0):
        offset = rng.normal(size=(len(idx), 2))
        offset *= scale / np.linalg.norm(offset, axis=1, keepdims=True)
        pts = local[idx] + offset
        with_risk = skill.local_step(0, pts, demo.phase[idx], variance_minimisation=True)
        without = skill.local_step(0, pts, demo.phase[idx], variance_minimisation=False)
        risk = with_risk - without
        # towards the nearest demonstrated state of similar progress (any demo: an offset
        # point can lie closer to another demo than to the one it was taken from)
        towards = []
        for p, ph in zip(pts, demo.phase[idx]):
            near = np.concatenate([dm.local_positions(0)[np.abs(dm.phase - ph) < 0.1]
                                   for dm in skill.alignment.demos])
            towards.append(near[np.argmin(np.linalg.norm(near - p, axis=1))] - p)
        towards = np.asarray(towards)
        cos = (risk * towards).sum(1) / (np.linalg.norm(risk, axis=1) * np.linalg.norm(towards, axis=1))
        assert np.mean(cos > 0) >= 0.7, cos
    off = skill.rollout(np.zeros(2), skill.alignment.demos[0].frames, variance_minimisation=False)
    on = skill.rollout(np.zeros(2), skill.alignment.demos[0].frames)
    assert not np.allclose(off.positions[:len(on)][:50], on.positions[:50])


def test_risk_variance_floor_silences_the_pull_on_the_demos_only(skill, paper_skill):
    # the floor acts in the rollout only: training is the same
    assert skill.config.risk_variance_floor > 0 and paper_skill.config.risk_variance_floor == 0
    np.testing.assert_array_equal(skill.posteriors[0].a, paper_skill.posteriors[0].a)
    demo = skill.alignment.demos[0]
    local = demo.local_positions(0)
    idx = np.arange(10, len(local) - 10, 10)
    ph = demo.phase[idx]

    def risk(s, pts):
        return s.local_step(0, pts, ph, variance_minimisation=True) - s.local_step(0, pts, ph, variance_minimisation=False)

    on_f, on_p = np.linalg.norm(risk(skill, local[idx]), axis=1), np.linalg.norm(risk(paper_skill, local[idx]), axis=1)
    assert np.all(on_p > 0) and np.mean(on_f == 0) >= 0.8, (on_f, on_p)
    rng = np.random.default_rng(1)
    offset = rng.normal(size=(len(idx), 2))
    offset /= np.linalg.norm(offset, axis=1, keepdims=True)
    acting = 0
    for scale in (3.0, 5.0, 8.0):
        far = local[idx] + scale * offset
        far_f, far_p = risk(skill, far), risk(paper_skill, far)
        nf, np_ = np.linalg.norm(far_f, axis=1), np.linalg.norm(far_p, axis=1)
        # per axis, the floored term is the paper's, shortened: same sign, no larger
        assert np.all(far_f * far_p >= 0) and np.all(np.abs(far_f) <= np.abs(far_p) + 1e-12)
        acting += int((nf > 0).sum())
    assert acting >= 5, acting


def test_end_rest_teaches_the_policies_to_stop_at_the_demos_end(demos, configs, tmp_path):
    # the policies' step at the demos' last state (phi = 1) in the last frame, where the demos end at its
    # origin: with rest samples it is well below the demos' own last step (0.042 here), and the
    # rollouts, whose phase now slows at its end, still reach phi = 1 in about the demos' length
    torch.set_num_threads(1)
    sk = TPGP(seed=0, end_rest=np.int64(20), **{**FAST, "augment_copies": np.int64(2)}).fit(demos[:6], demos[6:])
    assert sk.config.end_rest == 20 and type(sk.config.end_rest) is int
    aligned = [d.local_positions(1) for d in align_keypoints(demos[:6]).demos]
    ends = torch.as_tensor(np.array([np.append(p[-1], 1.0) for p in aligned]))
    step = np.linalg.norm(sk.posteriors[1].predict(ends)[0].numpy()[:, :2], axis=1).mean()
    demo_step = np.mean([np.linalg.norm(p[-1] - p[-2]) for p in aligned])
    assert step < 0.5 * demo_step, (step, demo_step)
    outs = _batch(sk, configs)
    assert all(o.reached_end for o in outs)
    assert max(len(o.positions) for o in outs) < 1.2 * sk.mean_steps
    for bad in (-1, 2.5, True):
        with pytest.raises(SkillError, match="end_rest"):
            TPGP(end_rest=bad)
    # options given as NumPy integers save and load
    sk.save(tmp_path / "s.pt")
    assert TPGP.load(tmp_path / "s.pt").config.augment_copies == 2


def test_horizon_to_go_caps_the_correction_before_the_closest_approach():
    """A straight demo onto a frame's origin and on past it: the distance rule alone gives the far
    horizon everywhere far from the origin; with `augment_horizon_to_go` f, a state k samples
    before the closest approach gets at most max(augment_horizon, f k), and from the closest
    approach on the distance rule is unchanged."""
    from skills.augmentation import AugmentationConfig, correction_horizons

    loc = np.stack([np.linspace(-6.0, 3.0, 91), np.zeros(91)], axis=1)   # origin at sample 60
    base = AugmentationConfig(horizon=2, horizon_far=25, far_distance=0.5, horizon_to_go=0.0)
    capped = AugmentationConfig(horizon=2, horizon_far=25, far_distance=0.5, horizon_to_go=0.5)
    h0, h = correction_horizons(loc, 2.0, base), correction_horizons(loc, 2.0, capped)
    assert h0.shape == h.shape == (90,)
    assert h0[0] == 25 and h0[60] == 2                   # the distance rule
    to_go = 60 - np.arange(90)
    before = to_go > 0
    np.testing.assert_array_equal(h[before], np.minimum(h0[before], np.maximum(2, np.rint(0.5 * to_go[before]))))
    assert h[0] == 25 and h[50] == 5 and h[59] == 2    # 0.5 x 60 = 30 capped at 25; 0.5 x 10; the floor of 2
    np.testing.assert_array_equal(h[~before], h0[~before])
    np.testing.assert_array_equal(correction_horizons(loc, 2.0, AugmentationConfig(horizon_to_go=0.0)), h0)


def test_horizon_to_go_is_validated_and_saved(demos, tmp_path):
    for bad in (-0.1, float("nan"), float("inf"), True, "0.5", 10**400, np.complex128(0.5)):
        with pytest.raises(SkillError, match="augment_horizon_to_go"):
            TPGP(augment_horizon_to_go=bad)
    sk = TPGP(seed=0, augment_horizon_to_go=np.float32(0.5), n_inducing=16, iterations=5,
              relevance_iterations=5).fit(demos[:3], demos[3:4])
    assert sk.config.augment_horizon_to_go == 0.5 and type(sk.config.augment_horizon_to_go) is float
    # the option reaches the policies' training data
    uncapped = TPGP(seed=0, n_inducing=16, iterations=5, relevance_iterations=5).fit(demos[:3], demos[3:4])
    assert not torch.equal(sk.posteriors[1].a, uncapped.posteriors[1].a)
    sk.save(tmp_path / "s.pt")
    loaded = TPGP.load(tmp_path / "s.pt")
    assert loaded.config.augment_horizon_to_go == 0.5
    np.testing.assert_array_equal(loaded.rollout(np.zeros(2), demos[0].frames).positions,
                                  sk.rollout(np.zeros(2), demos[0].frames).positions)
    # a file of an earlier format version is refused with what to do
    _edit_file(tmp_path / "s.pt", tmp_path / "old.pt", lambda meta: meta.update(version=1))
    with pytest.raises(SkillFileError, match="format version 1; this tpgp reads version 4: train the skill again"):
        TPGP.load(tmp_path / "old.pt")
    _edit_file(tmp_path / "s.pt", tmp_path / "odd.pt", lambda meta: meta["config"].update(beta="steep"))
    with pytest.raises(SkillFileError, match="malformed skill"):
        TPGP.load(tmp_path / "odd.pt")
    # a skill file whose header length begins with the byte a pickle begins with (0x80) still loads
    for n in range(256):
        _edit_file(tmp_path / "s.pt", tmp_path / "pad.pt", lambda meta: meta["timings"].update(pad="x" * n))
        if (tmp_path / "pad.pt").read_bytes()[:1] == b"\x80":
            break
    assert (tmp_path / "pad.pt").read_bytes()[:1] == b"\x80"
    np.testing.assert_array_equal(TPGP.load(tmp_path / "pad.pt").rollout(np.zeros(2), demos[0].frames).positions,
                                  sk.rollout(np.zeros(2), demos[0].frames).positions)


def _with_config(skill, **options):
    """The trained skill with other rollout options (its tensors shared, its own rollout buffers)."""
    from skills.tpgp import make_config

    twin = copy.copy(skill)
    for buffers in ("_model", "_trees"):
        twin.__dict__.pop(buffers, None)
    twin.config = make_config(**{**skill.config.flat(), **options})
    return twin


def test_relevance_delay_delays_the_trained_weights(skill, demos, configs):
    """A fixed delay leaves training alone and reads the relevance off at clip(phi - delay)."""
    torch.set_num_threads(1)
    late = TPGP(**{**FAST, "seed": 0, "relevance_delay": 0.1}).fit(demos[:6], demos[6:])
    assert late.relevance_delay_ == 0.1 and late.relevance_delay_scores is None
    phi = np.linspace(0.0, 1.0, 41)
    np.testing.assert_allclose(late.relevance(phi), skill.relevance(np.clip(phi - 0.1, 0.0, 1.0)))
    # the rollout uses the delayed weights: frame 1 keeps the lead for longer
    out, base = late.rollout(configs[0].start, configs[0].frames), skill.rollout(configs[0].start, configs[0].frames)
    handover = lambda r: r.phase[np.argmax(r.relevance[:, 1] > 0.5)]
    assert handover(out) > handover(base)
    np.testing.assert_allclose(out.relevance, late.relevance(out.phase), atol=1e-12)


def test_auto_relevance_delay_is_the_lowest_held_out_frechet(demos):
    """relevance_delay="auto": the delay whose rollouts come closest to the relevance demos, and
    the recorded score of each delay is that mean Frechet distance."""
    from skills.metrics import frechet_distance
    from skills.tpgp import RELEVANCE_DELAYS

    torch.set_num_threads(1)
    sk = TPGP(**{**FAST, "seed": 0, "relevance_delay": "auto"}).fit(demos[:6], demos[6:])
    scores = sk.relevance_delay_scores
    assert sorted(scores) == sorted(RELEVANCE_DELAYS) and sk.config.relevance_delay == "auto"
    assert scores[sk.relevance_delay_] == min(scores.values())
    held = demos[6:]
    for delay in (0.0, sk.relevance_delay_, 0.2):
        sk.relevance_delay_ = delay
        outs = sk.rollout(np.stack([d.positions[0] for d in held]), [d.frames for d in held])
        mean = np.mean([frechet_distance(d.positions, o.positions) for d, o in zip(held, outs)])
        assert mean == pytest.approx(scores[delay], rel=1e-9)
    assert "relevance_delay_s" in sk.timings


def test_auto_relevance_delay_with_cross_fitting(demos, monkeypatch):
    """Cross-fitted: each fold's policies roll out in the configurations of the demos they did not see."""
    torch.set_num_threads(1)
    from skills.rollout import StepFusion

    rolled = []
    results = StepFusion.rollout

    def spy(self, skill, model, starts, frame_lists, max_steps, vm, local=None):
        rolled.append((id(skill), np.array(starts), vm))
        return results(self, skill, model, starts, frame_lists, max_steps, vm, local)

    monkeypatch.setattr(StepFusion, "rollout", spy)
    sk = TPGP(**{**FAST, "seed": 0, "relevance_folds": 3, "relevance_delay": "auto"}).fit(demos[:9])
    models = {m for m, _, _ in rolled}
    assert len(models) == 3 and id(sk) not in models       # the three fold models, not the skill
    n_bridge_options = 2 if sk.bridge_scores else 1
    assert len(rolled) == 3 * n_bridge_options and all(vm for _, _, vm in rolled)
    # each fold model rolls out, once per bridge option, from the starts of exactly the demos it
    # did not see, repeated for every candidate delay (one batched rollout)
    n_delays = len(sk.relevance_delay_scores)
    held = sorted(tuple(np.stack([demos[i].positions[0] for i in f]).ravel()) for f in sk.relevance_folds_)
    by_model = {}
    for m, starts, _ in rolled:
        k = len(starts) // n_delays
        assert len(starts) == k * n_delays and np.array_equal(starts, np.tile(starts[:k], (n_delays, 1)))
        by_model.setdefault(m, set()).add(tuple(starts[:k].ravel()))
    assert all(len(v) == 1 for v in by_model.values())
    assert sorted(v.pop() for v in by_model.values()) == held


def test_relevance_delay_is_validated_and_saved(demos, tmp_path):
    for bad in (0.6, -0.51, float("nan"), float("inf"), True, np.bool_(True), "later", "0.1",
                np.complex128(0.1), 0.1j, 10**400):
        with pytest.raises(SkillError, match="relevance_delay"):
            TPGP(relevance_delay=bad)
    assert type(TPGP(relevance_delay=np.str_("auto")).config.relevance_delay) is str
    sk = TPGP(seed=0, relevance_delay=np.float32(0.25), n_inducing=16, iterations=5,
              relevance_iterations=5).fit(demos[:3], demos[3:4])
    assert type(sk.config.relevance_delay) is float and sk.relevance_delay_ == 0.25
    sk.save(tmp_path / "s.pt")
    loaded = TPGP.load(tmp_path / "s.pt")
    assert loaded.relevance_delay_ == 0.25 and loaded.relevance_delay_scores is None
    np.testing.assert_array_equal(loaded.rollout(np.zeros(2), demos[0].frames).positions,
                                  sk.rollout(np.zeros(2), demos[0].frames).positions)


def test_auto_relevance_delay_is_saved_and_independent_of_the_ablation(demos, tmp_path, monkeypatch):
    """The chosen delay and its scores survive save/load; the choice is made with the variance
    minimisation term either way, so the ablation twin is the model a fit without the term gives;
    equal scores go to the smallest delay in magnitude."""
    torch.set_num_threads(1)
    opts = dict(seed=0, relevance_delay="auto", n_inducing=16, iterations=5, relevance_iterations=5)
    sk = TPGP(**opts).fit(demos[:3], demos[3:5])
    off = TPGP(variance_minimisation=False, **opts).fit(demos[:3], demos[3:5])
    assert off.relevance_delay_scores == sk.relevance_delay_scores
    assert sk.with_variance_minimisation(False).relevance_delay_ == off.relevance_delay_
    assert all(type(k) is float for k in sk.relevance_delay_scores)
    sk.save(tmp_path / "a.pt")
    loaded = TPGP.load(tmp_path / "a.pt")
    assert loaded.relevance_delay_ == sk.relevance_delay_ and loaded.relevance_delay_scores == sk.relevance_delay_scores
    import skills.tpgp as tpgp_module
    monkeypatch.setattr(tpgp_module, "frechet_distances", lambda a, b: np.ones(len(a)))
    assert copy.copy(sk)._select_rollout([(copy.copy(sk), demos[3:5])])[1] == 0.0


def test_save_load_identical_rollouts(skill, configs, tmp_path):
    path = tmp_path / "skill.pt"
    skill.save(path)
    loaded = TPGP.load(path)
    for a, b in zip(_batch(skill, configs[:3]), _batch(loaded, configs[:3])):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.relevance, b.relevance)
        np.testing.assert_array_equal(a.std, b.std)
        np.testing.assert_array_equal(a.extras["gripper"], b.extras["gripper"])
    np.testing.assert_array_equal(loaded.keypoints, skill.keypoints)
    # a loaded skill saves again (it has no alignment, only the keypoints) and reloads the same
    loaded.save(tmp_path / "again.pt")
    again = TPGP.load(tmp_path / "again.pt")
    np.testing.assert_array_equal(_batch(again, configs[:1])[0].positions, _batch(skill, configs[:1])[0].positions)
    np.testing.assert_array_equal(again.keypoints, skill.keypoints)
    # the file is safetensors with one JSON header: no pickle anywhere
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as f:
        assert set(f.metadata()) == {"tpgp"} and json.loads(f.metadata()["tpgp"])["version"] == 4
        assert "policy.Z" in f.keys()


def test_seeded_training(demos):
    a = TPGP(seed=1, n_inducing=16, iterations=5, relevance_iterations=5).fit(demos[:3], demos[3:4])
    b = TPGP(seed=1, n_inducing=16, iterations=5, relevance_iterations=5).fit(demos[:3], demos[3:4])
    np.testing.assert_array_equal(a.rollout(np.zeros(2), demos[0].frames).positions,
                                  b.rollout(np.zeros(2), demos[0].frames).positions)


def test_refit_is_a_fresh_fit(demos):
    """Fitting a trained object again gives what a new object gives (extras matched against the new
    training points, not the old ones); a refit that fails leaves the object untrained."""
    opts = dict(seed=1, n_inducing=16, iterations=5, relevance_iterations=5)
    sk = TPGP(**opts).fit(demos[:3], demos[3:4])
    sk.rollout(np.zeros(2), demos[0].frames)                  # builds the rollout buffers and search trees
    sk.fit(demos[4:7], demos[7:8])
    fresh = TPGP(**opts).fit(demos[4:7], demos[7:8])
    a, b = sk.rollout(np.zeros(2), demos[0].frames), fresh.rollout(np.zeros(2), demos[0].frames)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.matched_sample, b.matched_sample)
    one_frame = Demonstration(np.cumsum(np.full((30, 2), 0.1), axis=0), [Frame.identity(2)])
    with pytest.raises(DemonstrationError, match="relevance demos"):
        sk.fit(demos[:3], [one_frame])
    with pytest.raises(SkillError, match="not trained"):
        sk.rollout(np.zeros(2), demos[0].frames)


def test_the_ablation_needs_no_second_fit(skill, demos, configs):
    """With the step fusion training never uses the risk term: the trained skill with the term
    switched off rolls out exactly as a skill trained with variance_minimisation=False."""
    torch.set_num_threads(1)
    fresh = TPGP(seed=0, variance_minimisation=False, **FAST).fit(demos[:6], demos[6:])
    off = skill.with_variance_minimisation(False)
    assert off.config.variance_minimisation is False and skill.config.variance_minimisation is True
    on, without = _batch(skill, configs[:3]), _batch(off, configs[:3])
    # the term does change these rollouts, so the comparisons below mean something
    assert any(a.positions.shape != b.positions.shape or not np.array_equal(a.positions, b.positions)
               for a, b in zip(on, without))
    for a, b in zip(without, _batch(fresh, configs[:3])):
        np.testing.assert_array_equal(a.positions, b.positions)
    for a, b in zip(_batch(fresh.with_variance_minimisation(True), configs[:3]), on):
        np.testing.assert_array_equal(a.positions, b.positions)
    with pytest.raises(SkillError, match="not trained"):
        TPGP().with_variance_minimisation(False)
    with pytest.raises(SkillError, match="True or False"):
        skill.with_variance_minimisation("False")
    position = TPGP(seed=0, fusion="position", **FAST)
    position.__dict__.update(skill.__dict__, config=position.config)   # a trained skill, position fusion
    with pytest.raises(SkillError, match="fusion='step'"):
        position.with_variance_minimisation(False)


def test_bad_inputs(skill, demos, configs, tmp_path):
    c = configs[0]
    with pytest.raises(SkillError, match="not trained"):
        TPGP().rollout(c.start, c.frames)
    with pytest.raises(SkillError, match="unknown TPGP option"):
        TPGP(inducing=3)
    with pytest.raises(SkillError, match="beta"):
        TPGP(beta=-1)
    with pytest.raises(SkillError, match="keypoint_tolerance"):
        TPGP(keypoint_tolerance=-0.01)
    with pytest.raises(SkillError, match="relevance_outlier_weight"):
        TPGP(relevance_outlier_weight=1.0)
    for bad in (-0.1, 0.6, float("nan"), "wide", True):
        with pytest.raises(SkillError, match="relevance_window"):
            TPGP(relevance_window=bad)
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(SkillError, match="risk_variance_floor"):
            TPGP(risk_variance_floor=bad)
    with pytest.raises(SkillError, match="1 frames given"):
        skill.rollout(c.start, c.frames[:1])
    with pytest.raises(SkillError, match="is 3-D"):
        skill.rollout(c.start, [Frame.identity(3)] * 2)
    with pytest.raises(SkillError, match="start has shape"):
        skill.rollout(np.zeros(3), c.frames)
    with pytest.raises(SkillError, match="2 starts but 1 frame lists"):
        skill.rollout(np.zeros((2, 2)), [c.frames])
    with pytest.raises(SkillError, match="NaN"):
        skill.rollout(np.array([np.nan, 0.0]), c.frames)
    with pytest.raises(SkillError, match="pass skills.Frame"):
        skill.rollout(c.start, [c.frames[0], "frame"])
    with pytest.raises(DemonstrationError, match="at least 2"):
        TPGP().fit(demos[:1], demos[1:2])
    one_frame = [Demonstration(d.positions, d.frames[:1], d.extras) for d in demos[6:]]
    with pytest.raises(DemonstrationError, match="differ from the policy demos"):
        TPGP().fit(demos[:3], one_frame)
    with pytest.raises(SkillFileError, match="does not exist"):
        TPGP.load(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    with pytest.raises(SkillFileError, match="could not be read"):
        TPGP.load(bad)
    other = tmp_path / "other.pt"
    from skills.skillfile import write_skill_file

    write_skill_file(other, '{"format": "something else"}', {"x": torch.zeros(1)})
    with pytest.raises(SkillFileError, match="not a tpgp skill"):
        TPGP.load(other)
    # a skill of format version 2 (torch.save) is refused unread, with what to do
    torch.save({"meta": '{"format": "tpgp.skill", "version": 2}', "tensors": {}}, tmp_path / "v2.pt")
    with pytest.raises(SkillFileError, match="version 2 or earlier.*train the skill again"):
        TPGP.load(tmp_path / "v2.pt")
    with pytest.raises(SkillError, match="max_steps"):
        skill.rollout(c.start, c.frames, max_steps=0)
    short = skill.rollout(c.start, c.frames, max_steps=5)
    assert len(short) == 6 and not short.reached_end and short.phase[-1] < 1
    with pytest.raises(SkillError, match="frame 5 does not exist"):
        skill.local_step(5, np.zeros((1, 2)), 0.5)


@pytest.mark.slow
def test_full_model_reaches_both_goals():
    torch.set_num_threads(1)
    demos = tasks.two_frame(15, seed=0)
    skill = TPGP(seed=0).fit(demos[:10], demos[10:])
    configs = tasks.sample_configurations("two-frame", 20, seed=5)
    outs = _batch(skill, configs)
    gd = np.array([goal_distances(o.positions, c.goals) for o, c in zip(outs, configs)])
    assert np.mean(np.all(gd < 0.2, axis=1)) >= 0.85, gd


def test_three_dimensional_skill(demos):
    def lift(d):
        z = 0.3 * np.sin(np.pi * d.phase)[:, None]
        frames = [Frame.from_yaw(np.append(f.origin, 0.0), np.arctan2(f.rotation[1, 0], f.rotation[0, 0]))
                  for f in d.frames]
        return Demonstration(np.concatenate([d.positions, z], axis=1), frames, d.extras)
    demos3 = [lift(d) for d in demos[:5]]
    skill = TPGP(seed=0, n_inducing=16, iterations=10, relevance_iterations=10).fit(demos3[:3], demos3[3:])
    out = skill.rollout(demos3[0].positions[0], demos3[0].frames)
    assert out.positions.shape[1] == 3 and out.std.shape[1] == 3 and out.relevance.shape[1] == 2
    assert np.all(np.isfinite(out.positions))
    with pytest.raises(SkillError, match="is 2-D"):
        skill.rollout(np.zeros(3), demos[0].frames)


def test_stacked_predictor_matches_each_frames_posterior(skill, configs):
    # the rollout's fused predictor (reused buffers, capped distances) against each
    # frame's plain PolicyPosterior.predict, twice with different batch sizes so that a
    # stale buffer would show
    rng = np.random.default_rng(5)
    for n in (7, 30, 7):
        states = torch.as_tensor(np.concatenate([rng.uniform(-3, 3, (2, n, 2)), rng.uniform(0, 1, (2, n, 1))], -1))
        mean, var, _ = skill.stacked.predict(states)
        for m, post in enumerate(skill.posteriors):
            ref_mean, ref_var = post.predict(states[m])
            torch.testing.assert_close(mean[m], ref_mean, rtol=1e-9, atol=1e-12)
            torch.testing.assert_close(var[m], ref_var[:, :2], rtol=1e-9, atol=1e-12)


def test_analytic_gradient_matches_autograd(skill, configs):
    c = configs[1]
    rng = np.random.default_rng(3)
    pos = c.start + rng.uniform(-1, 9, size=(30, 2))
    phase = rng.uniform(0, 1, 30)
    O = torch.as_tensor(np.stack([f.origin for f in c.frames]))[None].expand(30, -1, -1)
    R = torch.as_tensor(np.stack([f.rotation for f in c.frames]))[None].expand(30, -1, -1, -1)
    local = torch.einsum("bmji,bmj->mbi", R, torch.as_tensor(pos)[:, None, :] - O)
    states = torch.cat([local, torch.as_tensor(phase)[None, :, None].expand(2, -1, 1)], dim=-1)
    _, _, g = skill.stacked.predict(states, grad=True)
    torch.testing.assert_close(g, skill.stacked.variance_gradient_autograd(states), rtol=1e-7, atol=1e-12)


def test_cross_fitted_relevance(demos, configs, monkeypatch):
    """fit(demos) without relevance demos: the policies see every demo, and the
    relevance is trained on each demo as predicted by policies that did not."""
    torch.set_num_threads(1)
    seen = []  # (demos a model's policies were fitted on, demos its relevance data came from, conditioned)
    skill_policies = [None]
    from skills.rollout import StepFusion

    fit_policies, relevance_data = TPGP._fit_policies, StepFusion.relevance_data

    def spy_fit(self, aligned, progress=None, condition_on=None):
        # the fold models condition the skill's own trained policies (no second training)
        seen.append([len(aligned), 0, condition_on is not None and condition_on is skill_policies[0]])
        out = fit_policies(self, aligned, progress, condition_on)
        if skill_policies[0] is None:
            skill_policies[0] = self.policies
        return out

    def spy_data(self, skill, aligned):
        seen[-1][1] += len(aligned)
        return relevance_data(self, skill, aligned)

    monkeypatch.setattr(TPGP, "_fit_policies", spy_fit)
    monkeypatch.setattr(StepFusion, "relevance_data", spy_data)
    skill = TPGP(seed=0, relevance_folds=3, **FAST).fit(demos[:9])
    folds = skill.relevance_folds_
    assert sorted(i for f in folds for i in f) == list(range(9)) and [len(f) for f in folds] == [3, 3, 3]
    # the skill's own policies on all 9 demos, then one model per fold on the other 6, each
    # predicting only its 3 held-out demos
    assert seen == [[9, 0, False], [6, 3, True], [6, 3, True], [6, 3, True]]
    assert "relevance_folds_s" in skill.timings
    k1 = skill.keypoints[0]
    assert np.all(skill.relevance(np.linspace(0.1, k1 - 0.05, 20))[:, 0] > 0.5)
    assert np.all(skill.relevance(np.linspace(k1 + 0.2, 1.0, 20))[:, 1] > 0.5)
    outs = _batch(skill, configs)
    gd = np.array([goal_distances(o.positions, c.goals) for o, c in zip(outs, configs)])
    assert np.median(gd) < 0.3, gd
    again = TPGP(seed=0, relevance_folds=3, **FAST).fit(demos[:9])
    np.testing.assert_array_equal(again.relevance(np.linspace(0, 1, 30)), skill.relevance(np.linspace(0, 1, 30)))


def test_cross_fitting_needs_enough_demos(demos):
    with pytest.raises(SkillError, match="relevance_folds"):
        TPGP(relevance_folds=1)
    # each fold's policies need 2 demos: 3 folds of 2 demos leave 1, 2 folds of 3 leave 1
    with pytest.raises(DemonstrationError, match="pass at least 3 demos"):
        TPGP(relevance_folds=3).fit(demos[:2])
    with pytest.raises(DemonstrationError, match="pass at least 4 demos"):
        TPGP(relevance_folds=2).fit(demos[:3])
