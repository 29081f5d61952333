"""The transit bridge between keypoints (`skills.transit`, `TPGP(transit_bridge=True)`)."""

import copy
import json

import numpy as np
import pytest
import torch

from skills import TPGP, SkillError, SkillFileError, tasks
from skills.alignment import align_keypoints
from skills.transit import (BRIDGE_CLOSE_BEFORE, BRIDGE_OPEN_AFTER, MIN_BRIDGE, TransitBridge, fit_tangent_scales,
                            heading, hermite, learn_bridges)

from conftest import TPGP_FAST as FAST


@pytest.fixture(scope="module")
def bridged(demos):
    torch.set_num_threads(1)
    return TPGP(**{**FAST, "seed": 0, "transit_bridge": True}).fit(demos[:6], demos[6:])


def _plain(skill):
    """The trained skill rolled out with the fields' own steps everywhere (same policies and relevance)."""
    twin = copy.copy(skill)
    for buffers in ("_model", "_trees"):
        twin.__dict__.pop(buffers, None)
    twin.transit_bridge_ = False
    return twin


def test_hermite_meets_its_end_states():
    p0, p1, m0, m1 = np.array([0.0, 0.0]), np.array([3.0, 1.0]), np.array([2.0, 0.0]), np.array([0.0, 4.0])
    s = np.array([0.0, 1.0])
    np.testing.assert_allclose(hermite(s, p0, p1, m0, m1), [p0, p1])
    eps = 1e-6   # the end tangents are the derivatives in s
    np.testing.assert_allclose((hermite(np.array([eps]), p0, p1, m0, m1)[0] - p0) / eps, m0, atol=1e-4)
    np.testing.assert_allclose((p1 - hermite(np.array([1 - eps]), p0, p1, m0, m1)[0]) / eps, m1, atol=1e-4)
    # torch tensors give the same curve (the rollout's)
    t = hermite(torch.tensor([0.3]), *(torch.tensor(v) for v in (p0, p1, m0, m1)))
    np.testing.assert_allclose(t.numpy(), hermite(np.array([0.3]), p0, p1, m0, m1))


def test_fit_tangent_scales_recovers_the_scales_of_curves_drawn_at_any_speed():
    rng = np.random.default_rng(4)
    stretches = []
    for _ in range(6):
        x0, x1 = rng.uniform(-3, 3, 2), rng.uniform(4, 8, 2)
        u0, u1 = (v / np.linalg.norm(v) for v in rng.normal(size=(2, 2)))
        L = np.linalg.norm(x1 - x0)
        s = np.linspace(0, 1, 60) ** 1.4   # the shape matters, not the timing along it
        pts = hermite(s, x0, x1, 0.8 * L * u0, 1.45 * L * u1) + rng.normal(0, 0.005, (60, 2))
        stretches.append((x0, u0, x1, u1, pts))
    k0, k1, err = fit_tangent_scales(stretches)
    assert k0 == pytest.approx(0.8, abs=0.051) and k1 == pytest.approx(1.45, abs=0.051)
    assert err < 0.02


def test_heading_is_the_unit_chord_around_a_sample():
    x = np.stack([np.arange(10.0), 2.0 * np.arange(10.0)], 1)
    np.testing.assert_allclose(heading(x, 5), [1 / np.sqrt(5), 2 / np.sqrt(5)])
    np.testing.assert_allclose(heading(x, 0), heading(x, 9))


def test_learn_bridges_ends_on_the_next_frames_approach(demos):
    al = align_keypoints(demos)
    (b,) = learn_bridges(al.demos, al.common)
    k1, k2 = np.sort(al.common)
    assert b.start_phase == pytest.approx(k1 + BRIDGE_OPEN_AFTER) and b.end_phase == pytest.approx(k2 - BRIDGE_CLOSE_BEFORE)
    assert b.frame == int(np.argmax(al.common))
    # the demos reach frame 2 along its x-axis: the end state lies before its origin, heading along +x
    assert b.end_position[0] < 0 and abs(b.end_position[1]) < 0.3
    assert np.linalg.norm(b.end_heading) == pytest.approx(1.0) and b.end_heading[0] > 0.9
    assert 0 <= min(b.tangent_scales) and max(b.tangent_scales) <= 4.2 and b.fit_error < 0.5
    # keypoints closer than the two margins plus MIN_BRIDGE leave nothing to bridge
    close = [0.5, 0.5 + BRIDGE_OPEN_AFTER + BRIDGE_CLOSE_BEFORE + 0.5 * MIN_BRIDGE]
    assert learn_bridges(al.demos, close) == []
    assert TransitBridge.from_json(json.loads(json.dumps(b.to_json()))).to_json() == b.to_json()


def test_bridged_rollout_follows_the_curve_between_keypoints_only(bridged, demos, configs):
    """Before the stretch the rollout is the plain one; inside, the cubic from its state where it entered
    (with the heading of the fields' step there) to the learned end state in the next frame; after it the
    fields' own steps again."""
    (b,) = bridged.bridges
    ref = learn_bridges(align_keypoints(demos[:6]).demos, bridged.keypoints)
    assert [r.to_json() for r in ref] == [b.to_json()]
    c = configs[0]
    out, plain = bridged.rollout(c.start, c.frames), _plain(bridged).rollout(c.start, c.frames)
    before = out.phase < b.start_phase
    n = int(before.sum())
    np.testing.assert_allclose(out.positions[:n], plain.positions[:n], atol=1e-12)
    assert not np.allclose(out.positions[n:n + 20], plain.positions[n:n + 20])
    # inside: the curve
    x0, phi0 = out.positions[n - 1], out.phase[n - 1]
    step = bridged.step_field(x0[None], np.array([phi0]), c.frames)["dxi"][0]
    f = c.frames[b.frame]
    x1, u1 = f.origin + f.rotation @ b.end_position, f.rotation @ b.end_heading
    L = np.linalg.norm(x1 - x0)
    k0, k1 = b.tangent_scales
    inside = (out.phase >= b.start_phase) & (np.r_[0.0, out.phase[:-1]] < b.end_phase)
    s = np.clip((out.phase[inside] - phi0) / (b.end_phase - phi0), 0, 1)
    curve = hermite(s, x0, x1, k0 * L * step / np.linalg.norm(step), k1 * L * u1)
    np.testing.assert_allclose(out.positions[inside], curve, atol=1e-9)
    assert out.phase[inside][-1] >= b.end_phase   # it reaches the end state ...
    np.testing.assert_allclose(out.positions[inside][-1], x1, atol=1e-9)
    # ... and then moves by the fields' steps
    t = int(np.flatnonzero(inside)[-1]) + 5
    field = bridged.step_field(out.positions[t][None], out.phase[t:t + 1], c.frames)
    np.testing.assert_allclose(out.positions[t + 1] - out.positions[t], field["dxi"][0], atol=1e-9)
    # batched rollouts bridge each configuration on its own
    batch = bridged.rollout(np.stack([k.start for k in configs[:3]]), [k.frames for k in configs[:3]])
    np.testing.assert_allclose(batch[0].positions, out.positions, atol=1e-9)


def test_transit_bridge_is_validated_saved_and_reaches_the_delay_search(demos, tmp_path):
    for bad in ("yes", 1, None):
        with pytest.raises(SkillError, match="transit_bridge"):
            TPGP(transit_bridge=bad)
    with pytest.raises(SkillError, match="fusion='step'"):
        TPGP(transit_bridge=True, fusion="position")
    assert TPGP(transit_bridge=np.bool_(True)).config.transit_bridge is True
    assert TPGP(transit_bridge="auto").config.transit_bridge == "auto"
    # cross-fitted with the delay chosen on rollouts: every fold model bridges its held-out rollouts
    sk = TPGP(seed=0, transit_bridge=True, relevance_delay="auto", n_inducing=16, iterations=5,
              relevance_iterations=5).fit(demos[:6])
    _, _, cases = sk._cross_fitted_relevance_data(demos[:6])
    assert len(cases) == sk.config.relevance_folds == 5 and all(len(model.bridges) == 1 for model, _ in cases)
    sk.save(tmp_path / "s.pt")
    loaded = TPGP.load(tmp_path / "s.pt")
    assert loaded.config.transit_bridge and [b.to_json() for b in loaded.bridges] == [b.to_json() for b in sk.bridges]
    np.testing.assert_array_equal(loaded.rollout(np.zeros(2), demos[0].frames).positions,
                                  sk.rollout(np.zeros(2), demos[0].frames).positions)
    # a file without the bridges is incomplete, and says so
    from skills.skillfile import read_skill_file, write_skill_file

    meta, tensors = read_skill_file(tmp_path / "s.pt")
    meta.pop("bridges")
    write_skill_file(tmp_path / "old.pt", json.dumps(meta), tensors)
    with pytest.raises(SkillFileError, match="lacks 'bridges'"):
        TPGP.load(tmp_path / "old.pt")
    # the ablation twin keeps the bridges
    assert sk.with_variance_minimisation(False).bridges == sk.bridges


def test_auto_bridges_are_chosen_by_held_out_rollouts(demos, tmp_path):
    """``transit_bridge="auto"``: the fold models roll their held-out demos out with and without the
    bridges, and the skill keeps the variant whose rollouts come closer (the scores are saved)."""
    sk = TPGP(seed=0, transit_bridge="auto", relevance_delay=0.0, n_inducing=16, iterations=5,
              relevance_iterations=5).fit(demos[:6])
    assert set(sk.bridge_scores) == {False, True} and len(sk.bridges) == 1
    assert sk.transit_bridge_ == (sk.bridge_scores[True] < sk.bridge_scores[False])
    assert sk.relevance_delay_ == 0.0 and sk.relevance_delay_scores is None   # the delay is not searched
    sk.save(tmp_path / "s.pt")
    loaded = TPGP.load(tmp_path / "s.pt")
    assert loaded.transit_bridge_ == sk.transit_bridge_ and loaded.bridge_scores == sk.bridge_scores
    # forcing the other variant changes the rollout between the keypoints only
    c = demos[7]
    other = _plain(sk) if sk.transit_bridge_ else copy.copy(sk)
    other.__dict__.pop("_model", None)
    other.transit_bridge_ = not sk.transit_bridge_
    a, b = sk.rollout(c.positions[0], c.frames), other.rollout(c.positions[0], c.frames)
    assert not np.allclose(a.positions[:len(b.positions)][-20:], b.positions[-20:]) or len(a) != len(b)
