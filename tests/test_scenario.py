"""Scenario YAML loading, the seeded configuration sampler and the task frames."""

import math

import numpy as np
import pytest

from robot import scenario as sc


def test_default_scenario_loads_with_the_issue_regions():
    s = sc.load_scenario()
    assert s.plant_config.time_step == 0.001
    assert s.plant_config.contact_model == "point"
    assert s.plant_config.discrete_contact_approximation == "sap"
    r = s.sampling
    assert r.carton_x[1] - r.carton_x[0] >= 0.30 and r.carton_y[1] - r.carton_y[0] >= 0.30
    assert r.carton_yaw_deg[0] <= -45 and r.carton_yaw_deg[1] >= 45
    assert r.goal_along_board[1] - r.goal_along_board[0] >= 0.40
    files = [d.add_directives.file for d in s.directives if d.add_directives is not None]
    assert "package://tpgp_models/scene/reshelving.dmd.yaml" in files
    assert "package://tpgp_models/tags/tags.dmd.yaml" in files


def test_sampler_is_seeded_and_inside_its_region():
    s = sc.load_scenario()
    a = [sc.sample_configuration(k, s) for k in range(200)]
    assert a[7] == sc.sample_configuration(7, s)
    assert a[7] != a[8]
    xy = np.array([c.carton_xy for c in a])
    yaw = np.degrees([c.carton_yaw for c in a])
    goal = np.array([c.goal_along_board for c in a])
    r = s.sampling
    assert np.all((xy[:, 0] >= r.carton_x[0]) & (xy[:, 0] <= r.carton_x[1]))
    assert np.all((xy[:, 1] >= r.carton_y[0]) & (xy[:, 1] <= r.carton_y[1]))
    assert np.all((yaw >= r.carton_yaw_deg[0]) & (yaw <= r.carton_yaw_deg[1]))
    assert np.all((goal >= r.goal_along_board[0]) & (goal <= r.goal_along_board[1]))
    # It covers the region rather than a corner of it.
    assert np.ptp(xy[:, 0]) > 0.25 and np.ptp(xy[:, 1]) > 0.25 and np.ptp(yaw) > 80 and np.ptp(goal) > 0.35


def test_sampler_rejects_a_non_integer_seed():
    with pytest.raises(sc.ScenarioError, match="seed"):
        sc.sample_configuration(1.5)


def test_configuration_places_carton_and_goal():
    s = sc.load_scenario()
    c = sc.Configuration((0.5, -0.1), math.radians(30), 0.1)
    base, carton, goal = sc.configuration_frames(s, c)
    assert np.allclose(base.origin, 0) and np.allclose(base.rotation, np.eye(3))
    assert np.allclose(carton.origin, [0.5, -0.1, sc.CARTON_SIZE[2] / 2])
    assert math.degrees(math.atan2(carton.rotation[1, 0], carton.rotation[0, 0])) == pytest.approx(30)
    # Goal: 0.1 m along the top board from its centre (world x 0.35), 3 cm in from the middle.
    assert np.allclose(goal.origin, [0.45, 0.47, 0.20])
    c2 = sc.Configuration((0.5, -0.1), math.radians(30), -0.2)
    assert sc.configuration_frames(s, c2)[2].origin[0] == pytest.approx(0.15)


def test_non_finite_configuration_is_rejected():
    with pytest.raises(sc.ScenarioError, match="finite"):
        sc.Configuration((0.5, float("nan")), 0.0, 0.0)


@pytest.mark.parametrize("text, match", [
    ("directives: [\n  - add_model: {name: x", "could not be read"),              # broken YAML
    ("no_such_field: 3\n", "could not be read"),                                   # unknown field
    ("sampling:\n  carton_x: [0.6, 0.3]\n", r"carton_x.*lo <= hi"),                # inverted bounds
    ("q0: [0, 0, 0]\n", "7 finite joint positions"),
])
def test_corrupt_scenario_gives_clear_error(tmp_path, text, match):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(sc.ScenarioError, match=match):
        sc.load_scenario(p)


def test_missing_scenario_file(tmp_path):
    with pytest.raises(sc.ScenarioError, match="does not exist"):
        sc.load_scenario(tmp_path / "none.yaml")


def test_scenario_without_goal_weld_cannot_be_configured():
    s = sc.load_scenario(data="directives:\n- add_model: {name: milk_carton, file: package://tpgp_models/scene/milk_carton.sdf}\n")
    with pytest.raises(sc.ScenarioError, match="goal"):
        sc.configured_directives(s, sc.sample_configuration(0, s))
