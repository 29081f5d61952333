"""build_station: the diagram, its names and ports, holding still, cameras, extra directives, errors."""

import numpy as np
import pytest

from robot import scenario as sc
from robot.attractors import AttractorError
from robot.station import StationError, build_station


@pytest.fixture(scope="module")
def scenario():
    return sc.load_scenario()


@pytest.fixture(scope="module")
def station(scenario):
    return build_station(scenario, sc.sample_configuration(4, scenario))


def test_names_ports_and_plant_config(station, scenario):
    plant = station.plant
    for name in ("table", "shelf", "milk_carton", "goal", "panda"):
        assert plant.HasModelInstanceNamed(name), name
    assert plant.time_step() == 0.001
    assert plant.get_discrete_contact_approximation().name == "kSap"
    assert plant.get_contact_model().name == "kPoint"
    for port in ("panda_state", "body_poses", "contact_results", "torque", "qp_status", "diagnostics",
                 "tcp_pose", "gripper_width"):
        assert station.diagram.HasOutputPort(port), port
    # The carton starts where the configuration put it; the frames agree with configuration_frames.
    config = station.configuration
    assert np.allclose(station.X_WC().translation(), config.carton_position)
    for a, b in zip(station.task_frames(), sc.configuration_frames(scenario, config)):
        assert np.allclose(a.origin, b.origin, atol=1e-9) and np.allclose(a.rotation, b.rotation, atol=1e-9)
    assert np.allclose(station.arm_state()[:7], scenario.q0)
    assert station.gripper_width() == pytest.approx(0.08)


def test_holds_its_initial_pose(scenario):
    st = build_station(scenario, sc.sample_configuration(1, scenario))
    p0, _ = st.tcp_pose()
    st.simulator.AdvanceTo(1.0)
    p1, _ = st.tcp_pose()
    assert np.linalg.norm(p1 - p0) < 1e-3
    # The carton, untouched, stays put.
    assert np.allclose(st.X_WC().translation(), st.configuration.carton_position, atol=1e-3)


def test_extra_directives_and_cameras(scenario):
    from pydrake.common.schema import Transform
    from pydrake.multibody.parsing import AddModel, AddWeld, ModelDirective
    from pydrake.systems.sensors import CameraConfig

    X = Transform()
    X.translation = [0.5, -0.3, 0.0]
    extra = [ModelDirective(add_model=AddModel(name="second_goal", file="package://tpgp_models/scene/goal_marker.sdf")),
             ModelDirective(add_weld=AddWeld(parent="world", child="second_goal::goal_marker", X_PC=X))]
    cam = CameraConfig()
    cam.name = "test_cam"
    cam.width, cam.height = 64, 48
    cam.X_PB.translation = [1.2, 0.0, 0.6]
    cam.X_PB.set_rotation_rpy_deg([-120.0, 0.0, 90.0])
    st = build_station(scenario, None, extra_directives=extra, camera_configs=[cam])
    assert st.plant.HasModelInstanceNamed("second_goal")
    assert st.camera_names == ["test_cam"]
    image = st.camera_image_port("test_cam").Eval(st.context)
    assert (image.width(), image.height()) == (64, 48)
    with pytest.raises(StationError, match="no output port"):
        st.camera_image_port("nope")


def test_bad_arguments(scenario):
    from pydrake.systems.sensors import CameraConfig

    with pytest.raises(StationError, match="visual_role"):
        build_station(scenario, None, visual_role="wireframe")
    with pytest.raises(StationError, match="stiffness"):
        build_station(scenario, None, stiffness=float("nan"))
    a, b = CameraConfig(), CameraConfig()
    a.name = b.name = "same"
    with pytest.raises(StationError, match="unique"):
        build_station(scenario, None, camera_configs=[a, b])


def test_load_attractors_needs_a_sequence(station):
    with pytest.raises(AttractorError, match="AttractorSequence"):
        station.load_attractors(np.zeros((3, 7)))


def test_scenario_cameras_are_named_by_their_key():
    s = sc.load_scenario()
    yaml_cams = sc.load_scenario(data=(
        "cameras:\n  overhead:\n    width: 32\n    height: 24\n    X_PB:\n"
        "      translation: [0.4, 0.0, 1.5]\n      rotation: !Rpy {deg: [180.0, 0.0, 90.0]}\n"))
    s.cameras = yaml_cams.cameras
    st = build_station(s, None)
    assert st.camera_names == ["overhead"]
    assert st.camera_image_port("overhead", "depth_image_32f").Eval(st.context).width() == 32


def _short_episode(station, seconds=0.6):
    from robot.execution import execute
    from robot.scripted import scripted_attractors

    _, carton, goal = station.task_frames()
    p, q = station.tcp_pose()
    execute(station, scripted_attractors(p, q, carton, goal).sequence, timeout=seconds, check=False)
    return station.plant.GetPositionsAndVelocities(station.plant_context()).copy()


def test_a_reset_station_replays_a_fresh_one_exactly(scenario):
    """reset(configuration) gives bit for bit the episode of a station built for that configuration."""
    used = build_station(scenario, sc.sample_configuration(1, scenario))
    _short_episode(used)  # leave state, time, attractors and caches behind
    target = sc.sample_configuration(2, scenario)
    used.reset(target)
    assert used.time == 0.0 and used.configuration is target
    fresh = build_station(scenario, target)
    for a, b in zip(used.task_frames(), fresh.task_frames()):
        assert np.array_equal(a.origin, b.origin) and np.array_equal(a.rotation, b.rotation)
    assert np.array_equal(_short_episode(used), _short_episode(fresh))


def test_reset_needs_a_configuration(station):
    with pytest.raises(StationError, match="Configuration"):
        station.reset({"carton_xy": [0.5, 0.0]})


def test_the_goal_moves_on_its_board_in_x_y_and_yaw(scenario, station):
    """A reset puts the goal where a station built for the configuration (the weld) has it."""
    import dataclasses

    target = dataclasses.replace(sc.sample_configuration(9, scenario), goal_into_board=0.02, goal_yaw=0.4)
    station.reset(target)
    fresh = build_station(scenario, target)
    np.testing.assert_allclose(station.X_WGoal().GetAsMatrix4(), fresh.X_WGoal().GetAsMatrix4(), atol=1e-12)
    goal = station.task_frames()[2]
    board = fresh.plant.CalcRelativeTransform(fresh.plant_context(), fresh.plant.world_frame(),
                                              fresh.plant.GetFrameByName(scenario.goal_board_frame.split("::")[1]))
    np.testing.assert_allclose(board.inverse().multiply(goal.origin)[:2], [target.goal_along_board, 0.02], atol=1e-12)
    # a sampled configuration keeps the goal square to the board at the sampled offset
    plain = sc.sample_configuration(9, scenario)
    station.reset(plain)
    local = board.inverse().multiply(station.task_frames()[2].origin)
    np.testing.assert_allclose(local[:2], [plain.goal_along_board, scenario.sampling.goal_into_board], atol=1e-12)
    assert "goal_yaw" not in plain.to_dict() and target.to_dict()["goal_yaw"] == 0.4
