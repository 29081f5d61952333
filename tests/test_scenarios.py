"""The shipped re-shelving scenarios: each loads, builds a station and is perceived; the object spec,
scenario names and `--scenario` refuse bad input; the slow test records a demo and runs a trial in each."""

import math

import numpy as np
import pytest

from conftest import assert_generated_files_current
from robot import scenario as sc

NEW = ["cereal_box", "can", "two_boards", "obstacle"]
SMALL = dict(iterations=60, n_inducing=32, relevance_iterations=80, relevance_inducing=12)  # as test_reshelve_e2e


def test_the_shipped_scenarios_are_listed():
    assert set(NEW) | {"default"} <= set(sc.shipped_scenarios())
    assert sc.scenario_path("can") == sc.SCENARIOS_DIR / "can.yaml"
    assert sc.scenario_name("cereal_box") == "cereal_box"
    assert sc.scenario_name(sc.SCENARIOS_DIR / "obstacle.yaml") == "obstacle"
    assert sc.scenario_name(None) == "default"


def test_the_default_scenario_keeps_the_milk_carton():
    from perception.tags import TAG_LAYOUT
    from robot.object_tags import tag_layout

    s = sc.load_scenario("default")
    assert s.object == sc.ObjectSpec() and s.obstacles == []
    assert tuple(s.object.size) == sc.CARTON_SIZE and s.object.mass == sc.CARTON_MASS
    assert s.object.yaw_symmetry == pytest.approx(math.pi / 2)
    layout = tag_layout(s)
    assert [t.tag_id for t in layout] == [t.tag_id for t in TAG_LAYOUT]
    for a, b in zip(layout, TAG_LAYOUT):
        assert (a.body, a.size, a.object_name) == (b.body, b.size, b.object_name)
        assert np.array_equal(a.X_OT.GetAsMatrix4(), b.X_OT.GetAsMatrix4())


@pytest.mark.parametrize("name", NEW)
def test_each_scenario_builds_a_station_with_its_object(name):
    from pydrake.geometry import Box, Cylinder

    from robot.station import build_station

    s = sc.load_scenario(name)
    config = sc.sample_configuration(3, s)
    st = build_station(s, config)
    obj = s.object
    assert np.allclose(st.X_WC().translation(), obj.resting_position(config))
    assert st.carton_body.default_mass() == pytest.approx(obj.mass)
    inspector = st.scene_graph.model_inspector()
    shapes = [inspector.GetShape(g) for g in st.plant.GetCollisionGeometriesForBody(st.carton_body)]
    main = [s_ for s_ in shapes if isinstance(s_, (Box, Cylinder))]
    assert len(main) == 1
    if obj.shape == "box":
        assert np.allclose([main[0].width(), main[0].depth(), main[0].height()], obj.size)
    else:
        assert np.allclose([2 * main[0].radius(), 2 * main[0].radius(), main[0].length()], obj.size)
    # the frames: the object on the table, the goal on the scenario's board
    _, carton, goal = st.task_frames()
    assert carton.origin[2] == pytest.approx(obj.height / 2, abs=1e-9)
    board = st.plant.CalcRelativeTransform(st.plant_context(), st.plant.world_frame(),
                                           _frame(st.plant, s.goal_board_frame))
    assert goal.origin[2] == pytest.approx(board.translation()[2])
    # the tag decals of the object are welded to it
    from robot.object_tags import tag_layout

    for spec in tag_layout(s):
        model, body = spec.body.split("::")
        assert st.plant.HasBodyNamed(body, st.plant.GetModelInstanceByName(model))


def _frame(plant, scoped):
    model, name = scoped.split("::")
    return plant.GetFrameByName(name, plant.GetModelInstanceByName(model))


@pytest.mark.parametrize("name", [n for n in NEW if sc.load_scenario(n).object != sc.ObjectSpec()])
def test_object_decal_files_match_the_object(name):
    from perception.tags import TAGS_DIR
    from robot.object_tags import object_decal_files

    assert_generated_files_current(object_decal_files(sc.load_scenario(name).object), TAGS_DIR,
                                   "python -m robot.object_tags")


def test_shipped_objects_have_their_own_tag_ids():
    from robot.object_tags import object_tags

    seen = {}
    for name in sc.shipped_scenarios():
        obj = sc.load_scenario(name).object
        ids = [t.tag_id for t in object_tags(obj)]
        assert 10 not in ids, name  # the goal's
        for other, (other_obj, other_ids) in seen.items():
            if other_obj != obj:
                assert not set(ids) & set(other_ids), (name, other)
        seen[name] = (obj, ids)


@pytest.mark.parametrize("name", NEW)
def test_each_scenario_is_perceived_from_its_tags(name):
    from perception import default_camera_configs
    from robot.demonstrator import perceive_frames
    from robot.station import build_station

    s = sc.load_scenario(name)
    cams = default_camera_configs()
    st = build_station(s, sc.sample_configuration(5, s), camera_configs=cams)
    frames, _ = perceive_frames(st, cams)
    for seen, true in zip(frames[1:], st.task_frames()[1:]):
        assert np.linalg.norm(seen.origin - true.origin) < 2e-3
        assert abs(math.remainder(math.atan2(seen.rotation[1, 0], seen.rotation[0, 0])
                                  - math.atan2(true.rotation[1, 0], true.rotation[0, 0]), 2 * math.pi)) < math.radians(1)


def test_the_obstacle_raises_the_demonstrators_carry():
    from robot.demonstrator import home_tcp_pose
    from robot.scripted import ScriptVariation, object_plan_kwargs, scripted_attractors

    s = sc.load_scenario("obstacle")
    kw = object_plan_kwargs(s)
    (box,) = kw["obstacles"]
    assert np.allclose(box, [[0.39, 0.17, 0.0], [0.55, 0.25, 0.26]])
    _, carton, goal = sc.configuration_frames(s, sc.Configuration((0.55, -0.05), 0.0, 0.0))
    p, q = home_tcp_pose(s)
    v = ScriptVariation()
    over = scripted_attractors(p, q, carton, goal, variation=v, **kw)
    plain = scripted_attractors(p, q, carton, goal, variation=v)
    z_over, z_plain = (plan.sequence.positions[next(b for n, a, b in plan.phases if n == "lift") - 1, 2]
                       for plan in (over, plain))
    # the carton's bottom clears the box's top by the carry clearance
    assert z_over - (s.object.height - v.grasp_depth) == pytest.approx(box[1][2] + v.carry_clearance)
    assert z_plain < z_over - 0.04


def test_grasp_yaw_of_an_oblong_box_repeats_every_half_turn():
    from robot.scripted import grasp_yaw

    assert grasp_yaw(math.radians(40), 0.0, math.pi) == pytest.approx(math.radians(40))
    assert grasp_yaw(math.radians(170), 0.0, math.pi) == pytest.approx(math.radians(-10))
    assert sc.load_scenario("cereal_box").object.yaw_symmetry == pytest.approx(math.pi)
    assert sc.load_scenario("can").object.yaw_symmetry == pytest.approx(math.pi / 2)


OBJECT = """object:
  model: milk_carton
  body: carton
  shape: {shape}
  size: {size}
  mass: {mass}
"""


@pytest.mark.parametrize("fields, match", [
    (dict(shape="sphere"), r"shape = 'sphere'; choose one of \['box', 'cylinder'\]"),
    (dict(size="[0.05, 0.05]"), "three lengths > 0"),
    (dict(size="[0.05, -0.05, 0.2]"), "three lengths > 0"),
    (dict(shape="cylinder", size="[0.06, 0.05, 0.12]"), "both its diameter"),
    (dict(size="[0.09, 0.09, 0.2]"), r"grasp width .* 0.02 to 0.075"),
    (dict(size="[0.06, 0.06, 0.04]"), "0.06 to 0.35 m tall"),
    (dict(mass="0.0"), r"mass in \(0, 3\] kg"),
    (dict(mass="12"), r"mass in \(0, 3\] kg"),
])
def test_a_bad_object_spec_says_what_to_fix(fields, match):
    values = dict(shape="box", size="[0.068, 0.068, 0.2]", mass="0.6")
    values.update(fields)
    with pytest.raises(sc.ScenarioError, match=match):
        sc.load_scenario(data=OBJECT.format(**values))


@pytest.mark.parametrize("text, match", [
    ("object:\n  colour: red\n", "could not be read"),
    ("object:\n  first_tag_id: 600\n", r"first_tag_id = 600"),
    ("object:\n  first_tag_id: 8\n", r"take the goal marker's id 10"),
    ("object:\n  model: 'a::b'\n", r"object.model = 'a::b'"),
    ("obstacles: [nope]\n", None),
])
def test_other_object_fields_are_checked(text, match):
    if match is None:  # an unknown obstacle is named when its boxes are looked up
        with pytest.raises(sc.ScenarioError, match="obstacle 'nope' is no model"):
            sc.obstacle_boxes(sc.load_scenario(data=text))
        return
    with pytest.raises(sc.ScenarioError, match=match):
        sc.load_scenario(data=text)


def test_a_missing_object_model_is_named():
    s = sc.load_scenario(data="object:\n  model: cereal_box\n  body: box\n")
    with pytest.raises(sc.ScenarioError, match="no add_model named 'cereal_box'"):
        sc.configured_directives(s, sc.sample_configuration(0, s))


def test_a_bad_scenario_name_lists_the_shipped_ones():
    with pytest.raises(sc.ScenarioError, match=r"'cerial_box' is no shipped scenario.*can, cereal_box, default"):
        sc.load_scenario("cerial_box")
    with pytest.raises(sc.ScenarioError, match="does not exist.*cereal_box"):
        sc.load_scenario("missing/scenario.yaml")


def test_reshelve_refuses_a_bad_scenario_at_once(capsys):
    from tpgp.cli import main

    assert main(["reshelve", "--scenario", "cerial_box", "--out", "/nonexistent/never"]) == 2
    err = capsys.readouterr().err
    assert "--scenario cerial_box" in err and "cereal_box" in err and "two_boards" in err
    assert main(["scene", "--scenario", "cerial_box"]) == 2
    assert "cereal_box" in capsys.readouterr().err


def test_a_run_of_another_scenario_is_not_resumed(tmp_path):
    from tpgp.reshelving import ReshelvingError, ResultLog
    from tpgp.reshelving.pipeline import PipelineOptions, run_header

    default = run_header(PipelineOptions())
    assert "scenario" not in default  # the default's runs resume as before
    can = run_header(PipelineOptions(scenario="can"))
    assert can["scenario"] == "can" and len(can["scenario_sha256"]) == 64
    ResultLog(tmp_path / "trials.jsonl", can)
    with pytest.raises(ReshelvingError, match="scenario: 'can' there, 'cereal_box' now"):
        ResultLog(tmp_path / "trials.jsonl", run_header(PipelineOptions(scenario="cereal_box")), resume=True)
    # an edited scenario file is another scenario
    mine = tmp_path / "mine.yaml"
    mine.write_text(sc.scenario_path("can").read_text())
    header = run_header(PipelineOptions(scenario=str(mine)))
    ResultLog(tmp_path / "mine.jsonl", header)
    mine.write_text(mine.read_text().replace("mass: 0.35", "mass: 0.3"))
    with pytest.raises(ReshelvingError, match="scenario_sha256"):
        ResultLog(tmp_path / "mine.jsonl", run_header(PipelineOptions(scenario=str(mine))), resume=True)


def test_the_skill_keeps_its_objects_yaw_symmetry(tmp_path):
    from skills import SkillFileError
    from tpgp.reshelving.skill import _settings_from_file

    assert _settings_from_file({"yaw_symmetry_deg": 180}, "x.json").yaw_symmetry_deg == 180.0
    assert _settings_from_file({}, "x.json").yaw_symmetry_deg == 90.0  # files written before scenarios
    with pytest.raises(SkillFileError, match="yaw_symmetry_deg .* 90 or 180"):
        _settings_from_file({"yaw_symmetry_deg": 45}, "x.json")


@pytest.mark.slow
@pytest.mark.parametrize("name", NEW)
def test_a_demo_and_a_trial_in_each_scenario(name, tmp_path):
    """One demo recorded by a worker of the scenario (by name, as Ray workers get it), a small skill
    from planned demos, one closed-loop trial through the same worker: the contracts, not the rate."""
    from robot.demonstrator import FRAME_NAMES, planned_demonstration
    from skills import load_demonstrations
    from tpgp.reshelving import ReshelvingSkill, Worker

    worker = Worker(scenario=name)
    s = worker.scenario
    rec = worker.record("demo", 0, 0)
    assert "npz" in rec, rec.get("failure_reason")
    assert rec["summary"]["placement"]["success"]
    assert max(rec["summary"]["perception_error_mm"]) < 3.0
    path = tmp_path / "demo.npz"
    path.write_bytes(rec["npz"])
    (recorded,) = load_demonstrations(path)
    policy = [recorded] + [planned_demonstration(s, sc.sample_configuration(100 + i, s), seed=i) for i in range(2)]
    relevance = [planned_demonstration(s, sc.sample_configuration(200, s), seed=9)]
    skill = ReshelvingSkill.fit(policy, relevance, seed=0, yaw_symmetry_deg=math.degrees(s.object.yaw_symmetry),
                                **SMALL)
    skill_path = str(tmp_path / "skill.pt")
    skill.save(skill_path)
    assert ReshelvingSkill.load(skill_path).settings.yaw_symmetry_deg == math.degrees(s.object.yaw_symmetry)
    trial = worker.trial(skill_path, 0, 123, {})
    assert trial["frames_source"] == "perception" and max(trial["perception_error_mm"]) < 3.0
    assert trial["ik_checked"] or "Unreachable" in (trial["failure_reason"] or "")
    assert (trial["failure_reason"] is None) == trial["success"]
    assert FRAME_NAMES == ("base", "carton", "goal")


def _fake_rollout(T, carton_yaw, hand_yaw_global, goal_yaw_local, lead):
    """A rollout's extras and relevance as `ReshelvingSkill.orientations` reads them: top-down hand
    orientations, the carton frame's local yaw 0 (the demos grasped square to the faces)."""
    from types import SimpleNamespace

    from robot.scripted import top_down_quaternion

    q = lambda yaw: np.tile(top_down_quaternion(yaw), (T, 1))  # noqa: E731
    relevance = np.zeros((T, 3))
    relevance[np.arange(T), lead] = 1.0
    extras = {"orientation": q(hand_yaw_global), "orientation_in_base": q(hand_yaw_global),
              "orientation_in_carton": q(0.0), "orientation_in_goal": q(goal_yaw_local)}
    return SimpleNamespace(extras=extras, relevance=relevance)


def _yaws(q):
    from tpgp.reshelving.rotations import _quat_to_matrix

    R = _quat_to_matrix(q)
    return np.degrees(np.arctan2(R[:, 1, 0], R[:, 0, 0]))


@pytest.mark.parametrize("symmetry, expected", [(180.0, 40.0), (90.0, -50.0)])
def test_an_oblong_box_is_grasped_square_to_its_thin_side(symmetry, expected):
    """Matched points that held a box turned by -40 deg: a box at +40 is grasped at +40 (its thin
    side) with the half-turn symmetry; the carton's quarter turn would pick -50 (its wide side)."""
    from skills import Frame
    from tpgp.reshelving.skill import ReshelvingSkill, SkillSettings

    skill = ReshelvingSkill(None, SkillSettings(yaw_symmetry_deg=symmetry), {"carton": np.zeros(3), "goal": np.zeros(3)})
    frames = [Frame.identity(3), Frame.from_yaw([0.5, 0.0, 0.1], math.radians(40)), Frame.from_yaw([0.3, 0.5, 0.2], 0.0)]
    out = _fake_rollout(20, math.radians(40), math.radians(-40), 0.0, lead=np.ones(20, int))
    assert _yaws(skill.orientations(out, frames)) == pytest.approx(np.full(20, expected), abs=1e-6)


def test_near_the_grasp_the_hand_keeps_the_carton_frames_orientation():
    from skills import Frame
    from tpgp.reshelving.skill import ReshelvingSkill, SkillSettings

    skill = ReshelvingSkill(None, SkillSettings(yaw_symmetry_deg=180.0), {"carton": np.zeros(3), "goal": np.zeros(3)})
    frames = [Frame.identity(3), Frame.from_yaw([0.5, 0.0, 0.1], math.radians(-30)), Frame.from_yaw([0.3, 0.5, 0.2], 0.0)]
    lead = np.ones(30, int)
    lead[10:20] = 2  # the goal frame leads at the hover
    out = _fake_rollout(30, math.radians(-30), math.radians(40), math.radians(40), lead)
    free = _yaws(skill.orientations(out, frames))
    assert free[15] == pytest.approx(40.0, abs=1e-6)  # the goal frame's: 70 deg off the box's faces
    hold = np.zeros(30, bool)
    hold[5:25] = True
    held = _yaws(skill.orientations(out, frames, hold=hold))
    assert held[15] == pytest.approx(-30.0, abs=1e-6)
    # where the carton frame leads anyway, holding changes nothing, bit for bit
    only_carton = _fake_rollout(30, math.radians(-30), math.radians(40), math.radians(40), np.ones(30, int))
    assert np.array_equal(skill.orientations(only_carton, frames), skill.orientations(only_carton, frames, hold=hold))
