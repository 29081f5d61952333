"""`tpgp inspect`: the Inspector's drawings, its sliders and its command line.

The skill is fitted on planned demonstrations (no physics) with small TPGP settings: the tests
check what is drawn and that it follows the sliders, not how well the skill re-shelves.
"""

import numpy as np
import pytest

from tests.conftest import TPGP_FAST

SMALL = dict(TPGP_FAST, n_inducing=24, iterations=40, relevance_iterations=40, relevance_inducing=8)


@pytest.fixture(scope="module")
def scenario():
    from robot.scenario import load_scenario

    return load_scenario()


@pytest.fixture(scope="module")
def demos(scenario):
    from robot.demonstrator import planned_demonstration
    from robot.scenario import sample_configuration

    return [planned_demonstration(scenario, sample_configuration(s, scenario), seed=s) for s in range(5)]


@pytest.fixture(scope="module")
def skill(demos):
    from tpgp.reshelving.skill import ReshelvingSkill

    return ReshelvingSkill.fit(demos[:4], demos[4:], seed=0, **SMALL)


@pytest.fixture(scope="module")
def inspector(skill, scenario, demos, tmp_path_factory):
    from robot.visualization import start_meshcat
    from tpgp.reshelving.inspect import Inspector

    return Inspector(skill, scenario, demos[:4], meshcat=start_meshcat(), out=str(tmp_path_factory.mktemp("inspect")))


def test_carried_demo_is_the_demo_in_its_own_frames(demos):
    from tpgp.reshelving.inspect import carried_demo

    d = demos[0]
    for m in range(d.n_frames):
        np.testing.assert_allclose(carried_demo(d, m, d.frames[m]), d.positions, atol=1e-12)


@pytest.mark.slow
def test_the_view_holds_frames_demos_rollout_tube_attractors_and_gripper(inspector):
    m = inspector.meshcat
    for name in ("base", "carton", "goal"):
        assert m.HasPath(f"/inspect/frames/{name}/axes/x") and m.HasPath(f"/inspect/frames/{name}/label")
        for k in range(4):
            assert m.HasPath(f"/inspect/demos/{name}/{k}")
    for path in ("/inspect/rollout/path", "/inspect/rollout/tube", "/inspect/attractors", "/inspect/gripper/close",
                 "/inspect/gripper/open", "/drake/scene/milk_carton"):
        assert m.HasPath(path), path
    view = inspector.view
    # the attractors' colours are their rollout step's relevance weights: rows sum to one
    assert view.attractor_relevance.shape == (len(view.attractors), 3)
    np.testing.assert_allclose(view.attractor_relevance.sum(axis=1), 1.0, atol=1e-6)
    assert view.gripper.any() and not view.gripper.all()
    assert np.all(view.std >= 0) and view.std.shape == view.positions.shape
    # the frames drawn are the scene's own: the carton frame sits at the carton
    X = inspector.station.X_WC()
    np.testing.assert_allclose(view.frames[1].origin, X.translation(), atol=1e-9)


@pytest.mark.slow
def test_sliders_move_the_scene_and_the_rollout_follows(inspector):
    before = inspector.view
    assert inspector.poll() is None  # nothing moved
    x, y = 0.45 if before.configuration.carton_xy[0] > 0.5 else 0.6, -0.08  # on the sliders' 5 mm grid
    inspector.set_sliders(carton_xy=(x, y), carton_yaw_deg=20.0, goal_along_board=0.05, goal_into_board=0.01,
                          goal_yaw_deg=15.0)
    assert inspector.poll() == "update"
    after = inspector.view
    np.testing.assert_allclose(inspector.station.X_WC().translation()[:2], (x, y), atol=1e-9)
    np.testing.assert_allclose(after.frames[1].origin[:2], (x, y), atol=1e-9)
    assert after.configuration.goal_along_board == pytest.approx(0.05)
    # the goal turned on its board (the shelf stands square to the world)
    R = after.frames[2].rotation
    assert np.degrees(np.arctan2(R[1, 0], R[0, 0])) == pytest.approx(15.0, abs=1e-6)
    assert not np.allclose(after.positions[-1], before.positions[-1])
    # the grasp follows the carton: the closing attractor lies within a few cm of its new centre
    k = int(np.flatnonzero(after.gripper)[0])
    assert np.linalg.norm(after.attractors[k, :2] - after.frames[1].origin[:2]) < 0.05
    assert set(after.timings) == {"scene", "rollout", "draw", "total"}


@pytest.mark.slow
def test_execute_runs_the_skill_in_the_slider_configuration_and_records_it(inspector):
    import os

    inspector.set_sliders(carton_xy=(0.5, -0.05), carton_yaw_deg=0.0, goal_along_board=-0.05)
    inspector.poll()
    result = inspector.execute()
    assert result.configuration["carton_xy"] == pytest.approx([0.5, -0.05])
    assert result.recording and os.path.getsize(result.recording) > 100_000
    assert result.position_error is not None
    # the view is drawn again for the sliders' configuration
    np.testing.assert_allclose(inspector.station.X_WC().translation()[:2], (0.5, -0.05), atol=1e-9)


def test_inspect_command_refuses_bad_input(tmp_path, capsys):
    from tpgp.cli import main

    assert main(["inspect", "--skill", str(tmp_path / "missing.pt")]) == 2
    assert "tpgp reshelve" in capsys.readouterr().err
    assert main(["inspect", "--port", "80"]) == 2
    assert "--port 80" in capsys.readouterr().err
    assert main(["inspect", "--out", str(tmp_path), "--snapshot", str(tmp_path)]) == 2
    assert "--snapshot" in capsys.readouterr().err
    assert main(["inspect", "--scenario", "no_such_scenario", "--skill", __file__]) == 2
    assert "no_such_scenario" in capsys.readouterr().err


@pytest.mark.slow
def test_inspect_command_writes_a_snapshot(skill, tmp_path, capsys):
    from tpgp.cli import main

    skill.save(tmp_path / "skill.pt")
    out = tmp_path / "view.html"
    assert main(["inspect", "--skill", str(tmp_path / "skill.pt"), "--demos", "none", "--snapshot", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out}" in printed and "rollout redrawn in" in printed
    assert out.stat().st_size > 100_000


@pytest.mark.slow
def test_inspect_shows_the_scenario_the_skill_was_trained_in(skill, tmp_path, monkeypatch):
    import tpgp.reshelving.inspect as inspect_module
    from tpgp.cli import main

    seen = {}

    class Captured(Exception):
        pass

    def fake_inspector(skill, scenario, demos, **kwargs):
        seen["object"] = scenario.object.model
        raise Captured

    trained = skill.with_settings()
    trained.info["scenario"] = "can"
    trained.save(tmp_path / "skill.pt")
    monkeypatch.setattr(inspect_module, "Inspector", fake_inspector)
    with pytest.raises(Captured):
        main(["inspect", "--skill", str(tmp_path / "skill.pt"), "--demos", "none"])
    assert seen["object"] == "can"
    with pytest.raises(Captured):
        main(["inspect", "--skill", str(tmp_path / "skill.pt"), "--demos", "none", "--scenario", "default"])
    assert seen["object"] == "milk_carton"
