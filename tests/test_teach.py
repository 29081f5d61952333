"""Teaching in the browser (`robot.teleop.Teacher`, `tpgp teach`) and training on taught demos.

The tests drive the code path a browser drives: slider values through `Meshcat.SetSliderValue`,
clicks through Meshcat's websocket handler (the message a browser sends), read by `Teacher.step`.
The simulation runs as fast as it can (``realtime=0``), not at the live loop's real time.
"""

import numpy as np
import pytest

from robot.teleop import BUTTONS, TeachError, Teacher, check_demo_file
from tpgp.reshelving import PipelineOptions, ReshelvingError, run_pipeline

# a tiny TPGP: the mechanics of training on a file, not the skill
TINY = dict(iterations=20, n_inducing=16, relevance_iterations=20, relevance_inducing=8, relevance_delay=0.0,
            transit_bridge=False)


def click(meshcat, action: str) -> None:
    """Click the button of ``action`` as a browser does (its websocket message)."""
    msgpack = pytest.importorskip("msgpack")
    meshcat._InjectWebsocketMessage(msgpack.packb({"type": "button", "name": BUTTONS[action][0]}))


def command(meshcat, **pose) -> None:
    """Set sliders (x, y, z in m; roll, pitch, yaw in rad)."""
    for name, value in pose.items():
        meshcat.SetSliderValue(name, float(value))


def steps(teacher, seconds: float) -> None:
    for _ in range(round(seconds * teacher.rate_hz)):
        teacher.step()


@pytest.fixture(scope="module")
def teacher():
    """One live station for the module's tests; each test starts on a new scene."""
    from robot.scenario import load_scenario
    from robot.visualization import start_meshcat

    lines = []
    t = Teacher(load_scenario(), start_meshcat(), realtime=0.0, log=lines.append)
    t.lines = lines
    return t


@pytest.fixture
def fresh(teacher):
    if teacher.recording:
        teacher.discard()
    teacher.out = None
    teacher.demonstrations.clear()
    teacher.new_scene()
    return teacher


@pytest.mark.slow
def test_sliders_move_the_tcp_to_the_commanded_pose(fresh):
    t = fresh
    p0, _ = t.station.tcp_pose()
    target = p0 + np.array([0.10, -0.08, -0.12])
    command(t.meshcat, x=target[0], y=target[1], z=target[2], yaw=0.5)
    t.step()
    # the attractor follows the sliders at a bounded speed, not in one jump
    p_a, _ = t.attractor
    assert np.linalg.norm(p_a - p0) <= t.max_speed / t.rate_hz + 1e-9
    steps(t, 2.0)
    p, q = t.station.tcp_pose()
    assert np.linalg.norm(p - t.target_pose().translation()) < 0.015
    assert np.linalg.norm(t.target_pose().translation() - target) < 0.003  # slider steps of 5 mm
    # yaw turns the downward hand about the world's z axis
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RotationMatrix

    R = RotationMatrix(Quaternion(q / np.linalg.norm(q)))
    angle = (t.target_pose().rotation().inverse() @ R).ToAngleAxis().angle()
    assert angle < np.radians(5)
    assert R.matrix()[2, 2] < -0.98  # still pointing down


@pytest.mark.slow
def test_a_scripted_demonstration_is_saved_and_loads_back_with_the_perceived_frames(fresh, tmp_path):
    from robot.demonstrator import FRAME_NAMES
    from skills import Demonstration, load_demonstrations

    t = fresh
    t.out = str(tmp_path / "taught" / "demos.npz")
    click(t.meshcat, "demonstration")
    t.step()
    assert t.recording
    carton = t.station.X_WC().translation()
    command(t.meshcat, x=carton[0], y=carton[1], z=carton[2] + 0.22)  # above the carton
    steps(t, 2.0)
    click(t.meshcat, "gripper")
    steps(t, 0.5)
    assert t.gripper_command == 0.0 and t.station.gripper_width() < 0.01
    command(t.meshcat, z=carton[2] + 0.35)  # lift
    steps(t, 1.0)
    click(t.meshcat, "demonstration")
    t.step()
    assert not t.recording

    demos, names = load_demonstrations(t.out, return_names=True)
    assert tuple(names) == FRAME_NAMES and len(demos) == 1
    demo = demos[0]
    assert isinstance(demo, Demonstration) and demo.dt == pytest.approx(1 / 20)
    assert demo.n_samples == pytest.approx(3.5 * 20 + 1, abs=2)
    assert set(demo.extras) == {"orientation", "gripper", "gripper_command"}
    command_ = demo.extras["gripper_command"][:, 0]
    assert command_[0] == pytest.approx(0.08) and command_[-1] == 0.0
    # the frames are perceived from the tags, close to (not equal to) the truth
    truth = t.station.task_frames()
    for got, want in zip(demo.frames[1:], truth[1:]):
        assert 0 < np.linalg.norm(got.origin - want.origin) < 0.01
    assert demo.positions[-1, 2] > carton[2] + 0.3
    assert np.linalg.norm(demo.positions[-1, :2] - carton[:2]) < 0.02


@pytest.mark.slow
def test_refused_actions_raise_typed_errors_and_the_live_loop_goes_on(fresh):
    t = fresh
    with pytest.raises(TeachError, match="no demonstration is running"):
        t.end_demonstration()
    with pytest.raises(TeachError, match="no demonstration of this session"):
        t.discard()
    t.start_demonstration()
    with pytest.raises(TeachError, match="already running"):
        t.start_demonstration()
    with pytest.raises(TeachError, match="end it"):
        t.new_scene()
    steps(t, 0.2)  # 4 samples
    with pytest.raises(TeachError, match="at least 10"):
        t.end_demonstration()
    assert not t.recording
    # a click that cannot be done is reported and the loop continues
    t.start_demonstration()
    n = len(t.lines)
    click(t.meshcat, "new_scene")
    t.run(max_steps=3)
    assert any(line.startswith("refused:") for line in t.lines[n:]) and t.recording
    click(t.meshcat, "quit")
    t.run()
    assert t.quit_requested and not t.recording
    t.quit_requested = False


@pytest.mark.slow
def test_a_new_scene_moves_the_carton_and_homes_the_arm(fresh):
    t = fresh
    k = t.scene_index
    command(t.meshcat, x=0.5)
    click(t.meshcat, "gripper")
    click(t.meshcat, "new_scene")
    t.step()
    assert t.scene_index == k + 1
    config = t.configuration(k + 1)
    assert np.allclose(t.station.X_WC().translation()[:2], config.carton_xy, atol=1e-3)
    assert t.gripper_command == pytest.approx(0.08)
    assert abs(t.target_pose().translation()[0] - t.station.tcp_pose()[0][0]) < 0.005


def test_output_paths_are_checked_before_any_work(tmp_path):
    with pytest.raises(TeachError, match="is a folder"):
        check_demo_file(tmp_path)
    with pytest.raises(TeachError, match="ending in .npz"):
        check_demo_file(tmp_path / "demos.txt")
    (tmp_path / "file").write_text("")
    with pytest.raises(TeachError, match="is a file"):
        check_demo_file(tmp_path / "file" / "demos.npz")
    with pytest.raises(TeachError, match="folder"):
        Teacher(None, object(), out=tmp_path)  # refused before a station is built
    assert check_demo_file(tmp_path / "new" / "demos.npz") == str(tmp_path / "new" / "demos.npz")


def test_teach_command_refuses_bad_arguments(tmp_path, capsys):
    from tpgp.cli import main

    assert main(["teach", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    (tmp_path / "demos.npz").write_bytes(b"")
    assert main(["teach", "--out", str(tmp_path / "demos.npz")]) == 2
    assert "--append" in capsys.readouterr().err
    assert main(["teach", "--port", "80", "--out", str(tmp_path / "b.npz")]) == 2
    assert main(["teach", "--scenario", "no-such-scenario", "--out", str(tmp_path / "b.npz")]) == 2
    assert "no-such-scenario" in capsys.readouterr().err


# ------------------------------------------------------------------------------ --demos-file
@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """Three planned demos (no physics) in one file, as `tpgp teach` writes them."""
    from robot.demonstrator import FRAME_NAMES, planned_demonstration
    from robot.scenario import load_scenario, sample_configuration
    from skills import save_demonstrations

    scenario = load_scenario()
    demos = [planned_demonstration(scenario, sample_configuration(100 + i, scenario), seed=i) for i in range(3)]
    path = tmp_path_factory.mktemp("taught") / "demos.npz"
    save_demonstrations(path, demos, frame_names=FRAME_NAMES)
    return path, demos


@pytest.mark.slow
def test_reshelve_trains_on_a_demos_file(planned, tmp_path):
    from skills import load_demonstrations

    path, demos = planned
    out = tmp_path / "run"
    report = run_pipeline(PipelineOptions(demos_file=str(path), relevance_demos=1, trials=0, out=str(out), jobs=1,
                                          progress=False, tpgp_options=TINY), log=lambda *_: None)
    policy = load_demonstrations(out / "demos.npz")
    relevance = load_demonstrations(out / "relevance_demos.npz")
    assert len(policy) == 2 and len(relevance) == 1  # the file's last demo trains the relevance
    assert np.array_equal(relevance[0].positions, demos[2].positions)
    assert (out / "skill.pt").exists() and report["skill"]["n_policy_demos"] == 2


def test_demos_files_that_cannot_train_are_refused(planned, tmp_path):
    from skills import save_demonstrations, tasks
    from tpgp.reshelving.recording import demonstrations_from_files

    path, demos = planned
    with pytest.raises(ReshelvingError, match="leave the policies 1"):
        demonstrations_from_files(str(path), None, 2)
    policy, relevance = demonstrations_from_files(str(path), str(path), 3)
    assert len(policy) == 3 and len(relevance) == 3
    two_d = tmp_path / "two_d.npz"
    save_demonstrations(two_d, tasks.two_frame(3, seed=0), frame_names=["a", "b"])
    with pytest.raises(ReshelvingError, match="its frames are"):
        demonstrations_from_files(str(two_d))
    for options in (dict(demos_file=str(path), skill=str(path)), dict(relevance_demos_file=str(path)),
                    dict(demos_file=str(tmp_path / "run" / "demos.npz"))):
        with pytest.raises(ReshelvingError):
            run_pipeline(PipelineOptions(out=str(tmp_path / "run"), **options))
