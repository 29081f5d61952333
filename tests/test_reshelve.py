"""The re-shelving pipeline's pieces: frames and orientations, gripper commands, goals, the skill file, the study tables."""

import json
import math

import numpy as np
import pytest

from robot.demonstrator import planned_demonstration
from robot.scenario import load_scenario, sample_configuration
from skills import Frame, SkillFileError
from skills.result import RolloutResult
from tpgp.reshelving import (ReshelvingError, ReshelvingSkill, SkillSettings, _matrix_to_quat, _quat_to_matrix, _rz,
                             configuration_seed, continuous_quaternions, demo_goals_local, goals_global,
                             smooth_quaternions, training_demonstrations)
from tpgp.reshelving.study import demo_subsets, fisher_less, study_tables

SMALL = dict(iterations=30, n_inducing=24, relevance_iterations=40, relevance_inducing=8)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


@pytest.fixture(scope="module")
def planned(scenario):
    return [planned_demonstration(scenario, sample_configuration(100 + i, scenario), seed=i) for i in range(4)]


def top_down(yaw):
    return _rz(yaw) @ np.diag([1.0, -1.0, -1.0])


def test_configuration_seeds_are_disjoint_and_checked():
    seeds = {configuration_seed(0, k, i) for k in ("demo", "relevance", "trial") for i in range(100)}
    assert len(seeds) == 300
    assert configuration_seed(1, "trial", 0) != configuration_seed(0, "trial", 0)
    with pytest.raises(ReshelvingError, match="kind"):
        configuration_seed(0, "test", 0)


def test_training_demos_carry_the_orientation_in_each_frame(planned):
    demos = training_demonstrations(planned, ("carton", "goal"))
    for raw, demo in zip(planned, demos):
        assert [f for f in demo.frames] == [raw.frames[1], raw.frames[2]]
        R_WT = _quat_to_matrix(raw.extras["orientation"])
        for name, frame in zip(("carton", "goal"), demo.frames):
            R_local = _quat_to_matrix(demo.extras[f"orientation_in_{name}"])
            np.testing.assert_allclose(np.einsum("ij,tjk->tik", frame.rotation, R_local), R_WT, atol=1e-9)


def test_bad_frame_choices_raise(planned):
    with pytest.raises(ReshelvingError, match="choose distinct names"):
        training_demonstrations(planned, ("carton", "shelf"))
    with pytest.raises(ReshelvingError, match="choose distinct names"):
        training_demonstrations(planned, ("goal", "goal"))
    stripped = [type(d)(d.positions, d.frames, {"gripper": d.extras["gripper"]}) for d in planned]
    with pytest.raises(ReshelvingError, match="orientation"):
        training_demonstrations(stripped, ("carton", "goal"))


def _skill(frames=("carton", "goal"), orientation="frame"):
    return ReshelvingSkill(None, SkillSettings(frames=frames, orientation=orientation), {"carton": np.zeros(3),
                                                                                        "goal": np.zeros(3)})


def _rollout(R_WT_train, frames_train, relevance, command=None):
    """A rollout whose matched training point has hand orientation R_WT_train under frames_train."""
    T = len(relevance)
    extras = {"orientation": np.tile(_matrix_to_quat(R_WT_train), (T, 1))}
    for name, f in zip(("carton", "goal"), frames_train):
        extras[f"orientation_in_{name}"] = np.tile(_matrix_to_quat(f.rotation.T @ R_WT_train), (T, 1))
    extras["gripper_command"] = (np.zeros((T, 1)) if command is None else np.asarray(command, float)[:, None])
    return RolloutResult(np.zeros((T, 3)), np.linspace(0, 1, T), np.asarray(relevance, float), np.zeros((T, 3)),
                         extras=extras)


def yaw_of(R):
    return math.atan2(R[1, 0], R[0, 0])


def test_frame_orientation_turns_the_hand_with_the_carton():
    """Trained with the carton at 0 deg and the hand on its faces; now the carton stands at 30 deg."""
    train = [Frame.from_yaw([0.5, 0.0, 0.1], 0.0), Frame.from_yaw([0.4, 0.47, 0.2], 0.0)]
    new = [Frame.identity(3), Frame.from_yaw([0.5, -0.1, 0.1], math.radians(30)), Frame.from_yaw([0.3, 0.47, 0.2], 0.0)]
    out = _rollout(top_down(0.0), train, [[1.0, 0.0]] * 10)
    q_frame = _skill().orientations(out, new, "frame")
    q_global = _skill().orientations(out, new, "global")
    assert math.degrees(yaw_of(_quat_to_matrix(q_frame[5]) @ np.diag([1.0, -1.0, -1.0]))) == pytest.approx(30, abs=1e-6)
    assert math.degrees(yaw_of(_quat_to_matrix(q_global[5]) @ np.diag([1.0, -1.0, -1.0]))) == pytest.approx(0, abs=1e-6)


def test_frame_orientation_uses_the_nearest_equivalent_face_pair():
    """Carton turned by 80 deg: its faces repeat every 90 deg, so the hand turns by -10, not 80."""
    train = [Frame.from_yaw([0.5, 0.0, 0.1], 0.0), Frame.from_yaw([0.4, 0.47, 0.2], 0.0)]
    new = [Frame.identity(3), Frame.from_yaw([0.5, -0.1, 0.1], math.radians(80)), Frame.from_yaw([0.3, 0.47, 0.2], 0.0)]
    out = _rollout(top_down(0.0), train, [[1.0, 0.0]] * 10)
    R = _quat_to_matrix(_skill().orientations(out, new, "frame")[5]) @ np.diag([1.0, -1.0, -1.0])
    assert math.degrees(yaw_of(R)) == pytest.approx(-10, abs=1e-6)


def test_frame_orientation_blends_with_the_relevance():
    train = [Frame.from_yaw([0.5, 0.0, 0.1], 0.0), Frame.from_yaw([0.4, 0.47, 0.2], 0.0)]
    new = [Frame.identity(3), Frame.from_yaw([0.5, -0.1, 0.1], math.radians(40)), Frame.from_yaw([0.3, 0.47, 0.2], 0.0)]
    alpha = np.linspace(1, 0, 41)
    out = _rollout(top_down(0.0), train, np.stack([alpha, 1 - alpha], 1))
    q = _skill().orientations(out, new, "frame")
    yaws = [math.degrees(yaw_of(R @ np.diag([1.0, -1.0, -1.0]))) for R in _quat_to_matrix(q)]
    assert yaws[0] == pytest.approx(40, abs=1.0) and yaws[-1] == pytest.approx(0, abs=1.0)
    assert np.all(np.diff(yaws) <= 1e-6), "the hand turns monotonically from the carton's yaw to the goal's"
    assert np.max(np.abs(np.diff(yaws))) < 3.0, "no jumps"


def test_unknown_orientation_mode_raises():
    out = _rollout(top_down(0.0), [Frame.identity(3)] * 2, [[1.0, 0.0]] * 3)
    with pytest.raises(ReshelvingError, match="orientation"):
        _skill().orientations(out, [Frame.identity(3)] * 3, "local")


def test_gripper_commands_are_binary_and_filter_blips():
    cmd = np.full(30, 0.08)
    cmd[10:20] = 0.0
    cmd[4] = 0.0     # a one-step blip from a stray match
    cmd[15] = 0.08
    out = _rollout(top_down(0.0), [Frame.identity(3)] * 2, [[1.0, 0.0]] * 30, command=cmd)
    g = _skill().gripper_commands(out)
    assert set(np.unique(g)) == {0.0, 0.08}
    assert g[4] == 0.08 and g[15] == 0.0
    np.testing.assert_array_equal(g[10:20], 0.0)


def test_quaternion_helpers():
    q = _matrix_to_quat(np.stack([top_down(a) for a in np.linspace(0, 1, 20)]))
    q[5::2] *= -1
    c = continuous_quaternions(q)
    assert np.all(np.einsum("ti,ti->t", c[1:], c[:-1]) > 0)
    s = smooth_quaternions(q, window=5)
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1.0)
    assert np.all(np.einsum("ti,ti->t", s, c) > 0.99)


def test_goals_are_where_the_teacher_closes_and_opens_the_hand(planned, scenario):
    goals = demo_goals_local(planned, ("carton", "goal"))
    # the TCP grasps a few cm below the carton's top (its centre is 10 cm below the top)
    assert goals["carton"][:2] == pytest.approx([0, 0], abs=1e-6)
    assert 0.05 < goals["carton"][2] < 0.08
    # and releases with the carton standing on the goal: the TCP 15-18 cm above the goal point
    assert goals["goal"][:2] == pytest.approx([0, 0], abs=1e-6)
    assert 0.14 < goals["goal"][2] < 0.18
    g = goals_global(goals, planned[0].frames)
    np.testing.assert_allclose(g[0], planned[0].frames[1].to_global(goals["carton"]))


def test_skill_saves_and_loads_with_identical_attractors(tmp_path, planned):
    # the paper's risk term (no floor), so that the ablation below visibly changes the rollout
    options = {**SMALL, "risk_variance_floor": 0.0}
    skill = ReshelvingSkill.fit(planned[:3], planned[3:], seed=0, **options)
    paths = skill.save(tmp_path / "skill.pt")
    assert all(p.startswith(str(tmp_path)) for p in paths)
    back = ReshelvingSkill.load(tmp_path / "skill.pt")
    assert back.frame_names == ("base", "carton", "goal") and back.settings.orientation == "frame"
    # TPGP's own defaults: the re-shelving skill has no settings of its own
    assert back.settings.tpgp_options == options and back.model.config.flat() == skill.model.config.flat()
    start_p = planned[0].positions[0]
    start_q = planned[0].extras["orientation"][0]
    a, out_a = skill.attractors(start_p, start_q, planned[1].frames)
    b, out_b = back.attractors(start_p, start_q, planned[1].frames)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.quaternions, b.quaternions)
    np.testing.assert_array_equal(a.gripper, b.gripper)
    assert a.rate_hz == 20.0
    np.testing.assert_allclose(a.quaternions[0], start_q / np.linalg.norm(start_q))
    # the ablation reuses the trained model, and changes the rollout
    c, _ = skill.with_settings(variance_minimisation=False).attractors(start_p, start_q, planned[1].frames)
    assert not np.array_equal(a.positions, c.positions)


def test_contact_refinement_covers_the_whole_final_descent():
    goals_local = {"carton": np.array([0.0, 0.0, 0.06]), "goal": np.array([0.0, 0.0, 0.16])}
    skill = ReshelvingSkill(None, SkillSettings(), goals_local)
    frames3 = [Frame(np.zeros(3), np.eye(3)), Frame(np.array([0.5, 0.0, 0.1]), np.eye(3)),
               Frame(np.array([0.5, 0.5, 0.3]), np.eye(3))]
    grasp = goals_global(goals_local, frames3)[0]
    T, kc, hover = 120, 90, 50
    z = grasp[2] + np.interp(np.arange(T), [0, hover, kc, T - 1], [0.3, 0.045, 0.0, 0.3])
    P = np.stack([np.full(T, grasp[0] + 0.008), np.full(T, grasp[1] - 0.006), z], axis=1)  # 1 cm off sideways
    window = 2.0  # s: 40 steps at 20 Hz, in full only within the last 20 before the grasp
    plain = skill.refine_contacts(P, (kc, None), frames3, window)
    full = skill.refine_contacts(P, (kc, None), frames3, window, descent_start=hover)
    np.testing.assert_allclose(full[hover:kc + 1, :2], np.tile(grasp[:2], (kc + 1 - hover, 1)), atol=1e-12)
    assert np.linalg.norm(plain[hover, :2] - grasp[:2]) > 0.005  # without it, the descent starts 1 cm off
    np.testing.assert_allclose(full[kc], grasp, atol=1e-12)
    np.testing.assert_array_equal(full[:hover - 20], P[:hover - 20])  # untouched before the ramp (n / 2 = 20 steps)
    assert np.all(np.diff(np.linalg.norm(full[hover - 20:hover + 1, :2] - grasp[:2], axis=1)) <= 1e-12)  # ramps in


def test_missing_skill_settings_raise(tmp_path):
    with pytest.raises(SkillFileError, match="reshelve.json"):
        ReshelvingSkill.load(tmp_path / "nothing.pt")
    (tmp_path / "bad.pt.reshelve.json").write_text("{not json")
    with pytest.raises(SkillFileError, match="not valid JSON"):
        ReshelvingSkill.load(tmp_path / "bad.pt")


def test_bad_pipeline_options_raise(tmp_path):
    from tpgp.reshelving import PipelineOptions, run_pipeline

    with pytest.raises(ReshelvingError, match="at least 2"):
        run_pipeline(PipelineOptions(demos=1, out=str(tmp_path)))
    with pytest.raises(ReshelvingError, match="relevance"):
        run_pipeline(PipelineOptions(relevance_demos=0, out=str(tmp_path)))
    with pytest.raises(ReshelvingError, match="distinct names"):
        run_pipeline(PipelineOptions(frames=("carton", "table"), out=str(tmp_path)))


def test_demo_subsets_are_seeded_and_nested_in_the_set():
    a, b = demo_subsets(10, (4, 6, 10), 0), demo_subsets(10, (4, 6, 10), 0)
    assert a == b
    assert len(a[4]) == 4 and len(set(a[4])) == 4 and a[10] == list(range(10))
    assert demo_subsets(10, (4,), 1)[4] != a[4] or demo_subsets(10, (4,), 2)[4] != a[4]
    # adding the full set (the TPGMM row of a study of fewer counts) draws nothing
    assert demo_subsets(10, (4, 10), 0)[4] == a[4]


def _fake_results(rng):
    def metrics(scale):
        raw = {s: {"goal_distance": (scale * rng.uniform(0.5, 1.5, (20, 2))).tolist(),
                   "frechet": (scale * rng.uniform(5, 10, 20)).tolist()} for s in ("train", "test")}
        return {"raw": raw}

    res = {name: {"metrics": metrics(scale), "success_rate": sr}
           for name, scale, sr in (("tpgp-4", 3.0, 0.5), ("tpgp-6", 1.0, 0.7), ("tpgp-8", 1.0, 0.8),
                                   ("tpgp-10", 1.0, 1.0), ("tpgp-4-no-varmin", 3.0, 0.1),
                                   ("tpgp-10-no-varmin", 1.0, 0.8), ("tpgp-4-paper", 3.0, 0.5),
                                   ("tpgp-4-paper-no-varmin", 9.0, 0.1))}
    res["tpgmm-10"] = {"metrics": metrics(4.0)}
    return res


def test_study_tables_mark_significance_and_success():
    tables = study_tables(_fake_results(np.random.default_rng(0)))
    assert set(tables) == {"IV", "V", "V-b", "VI"}
    # the paper-policy ablation: var. min. 3x lower Frechet -> bold, with its success rates
    vb = [line for line in tables["V-b"].splitlines() if line.startswith("| 4 Demos, paper's policies |")][0]
    assert "**" in vb and "50%" in vb
    assert "success rate" in tables["IV"] and "50%" in tables["IV"] and "100%" in tables["IV"]
    assert "success" not in tables["VI"]
    # TPGP's Frechet in Table VI is 4x lower than TPGMM's on 20 cases: bold
    vi = [line for line in tables["VI"].splitlines() if line.startswith("| TPGP")][0]
    assert "**" in vi
    tpgmm = [line for line in tables["VI"].splitlines() if line.startswith("| TPGMM")][0]
    assert "**" not in tpgmm


def test_fisher_test_is_one_sided():
    assert fisher_less(10, 20, 2, 20) < 0.05
    assert fisher_less(2, 20, 10, 20) > 0.9
    json.dumps(fisher_less(5, 10, 5, 10))


class _ExplodingSkill:
    """Stands in for a skill whose generation fails (e.g. a rollout outside the demos)."""

    goals_local = {"carton": np.zeros(3), "goal": np.zeros(3)}

    def attractors(self, *args, **kwargs):
        raise ReshelvingError("the rollout did not reach phi = 1")


def test_a_crashing_trial_is_a_failure_with_its_reason(scenario):
    from robot.scenario import configuration_frames
    from tpgp.reshelving import run_trial

    seed = configuration_seed(0, "trial", 0)
    frames = configuration_frames(scenario, sample_configuration(seed, scenario))
    result = run_trial(_ExplodingSkill(), scenario, 0, seed, perceived=(frames, frames))
    assert result.success is False
    assert result.failure_reason == "ReshelvingError: the rollout did not reach phi = 1"
    assert result.ik_checked is False
    # the carton was measured where it stands: on the table, far from the goal
    assert result.position_error > 0.1 and result.tilt_deg < 1.0
    json.dumps(result.to_dict())
