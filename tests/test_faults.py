"""Camera faults, disturbances and `tpgp faults`: each does what it says, and bad settings are refused."""
import json

import numpy as np
import pytest

from perception.errors import PerceptionError
from perception.faults import CameraFaults, apply_image_faults, degrade, miscalibrated_views, occlude_tag


def _image(seed=0):
    rng = np.random.default_rng(seed)
    img = np.full((60, 80, 4), 255, np.uint8)
    img[..., :3] = rng.integers(0, 256, (60, 80, 3))
    img[20:40, 30:50, :3] = 0
    return img


def test_no_faults_leave_the_image_alone():
    img = _image()
    out = apply_image_faults({"cam": img}, CameraFaults(), np.random.default_rng(0))
    assert np.array_equal(out["cam"], img)


def test_pixel_noise_has_the_asked_sigma_and_the_same_seed_repeats():
    flat = np.full((200, 200, 4), 128, np.uint8)
    a = degrade(flat, CameraFaults(noise_sigma=4.0), np.random.default_rng(1))
    b = degrade(flat, CameraFaults(noise_sigma=4.0), np.random.default_rng(1))
    assert np.array_equal(a, b)
    assert np.std(a[..., :3].astype(float)) == pytest.approx(4.0, rel=0.05)
    assert np.all(a[..., 3] == 128)  # alpha is kept


def test_blur_exposure_and_jpeg_change_the_image_as_expected():
    img = _image()
    blurred = degrade(img, CameraFaults(blur_sigma=1.5), np.random.default_rng(0))
    assert np.abs(np.diff(blurred[..., 0].astype(float), axis=1)).mean() < np.abs(np.diff(img[..., 0].astype(float), axis=1)).mean()
    dark = degrade(img, CameraFaults(exposure=0.5), np.random.default_rng(0))
    assert dark[..., :3].mean() == pytest.approx(img[..., :3].mean() / 2, rel=0.02)
    jpeg = degrade(img, CameraFaults(jpeg_quality=20), np.random.default_rng(0))
    assert jpeg.shape == img.shape and not np.array_equal(jpeg, img)
    moved = degrade(img, CameraFaults(motion_blur_px=5.0), np.random.default_rng(0))
    assert not np.array_equal(moved, img)


def test_occlusion_covers_part_of_a_tag():
    img = _image()
    corners = np.array([[30, 20], [50, 20], [50, 40], [30, 40]], float)
    out = occlude_tag(img, corners, 0.5, np.random.default_rng(0))
    changed = np.any(out != img, axis=2)
    assert 50 < changed.sum() < 600


def test_miscalibration_moves_one_camera_by_the_asked_amount():
    from perception import camera_views, default_camera_configs

    views = camera_views(default_camera_configs())
    bad = miscalibrated_views(views, CameraFaults(calibration_m=0.01, calibration_deg=1.0), np.random.default_rng(0))
    moved = [n for n in views if not np.allclose(views[n].X_WC.GetAsMatrix4(), bad[n].X_WC.GetAsMatrix4())]
    assert len(moved) == 1
    dX = views[moved[0]].X_WC.inverse() @ bad[moved[0]].X_WC
    assert np.linalg.norm(dX.translation()) == pytest.approx(0.01)
    assert np.degrees(dX.rotation().ToAngleAxis().angle()) == pytest.approx(1.0)


@pytest.mark.parametrize("bad", [dict(noise_sigma=-1.0), dict(blur_sigma=float("nan")), dict(exposure=0.0),
                                 dict(jpeg_quality=101), dict(jpeg_quality=2.5), dict(occlusion=1.5),
                                 dict(calibration_deg="1")])
def test_bad_camera_faults_are_refused(bad):
    with pytest.raises(PerceptionError, match="camera fault"):
        CameraFaults(**bad)


def test_a_push_applies_its_force_only_during_its_window_and_is_taken_off():
    from robot.attractors import AttractorSequence
    from robot.disturbances import Disturbances, Push
    from robot.scenario import load_scenario, sample_configuration
    from robot.station import build_station

    scenario = load_scenario()
    st = build_station(scenario, sample_configuration(0, scenario))
    p, q = st.tcp_pose()
    n = 200  # 10 s at 20 Hz: open for 2 s, then closed
    seq = AttractorSequence(np.tile(p, (n, 1)), np.tile(q, (n, 1)), np.r_[np.full(40, 0.08), np.zeros(n - 40)], rate_hz=20.0)
    d = Disturbances(st, seq, np.random.default_rng(0), push=Push(force=15.0, duration=0.3, phase="carry"))
    port = st.plant.get_applied_spatial_force_input_port()
    start, end, f = d._push_window
    assert 3.0 <= start and end <= 9.5 and np.linalg.norm(f) == pytest.approx(15.0) and f[2] == 0.0
    d(st, start - 0.01)
    assert port.Eval(st.plant_context()) == []
    d(st, start)
    (force,) = port.Eval(st.plant_context())
    assert np.allclose(force.F_Bq_W.translational(), f)
    d(st, end)
    assert port.Eval(st.plant_context()) == []
    assert [e["event"] for e in d.events] == ["push 15 N on panda_hand"]


def test_bad_disturbances_are_refused():
    from robot.disturbances import DisturbanceError, Push

    for kw in (dict(force=-1.0), dict(duration=0.0), dict(phase="lift"), dict(body="table")):
        with pytest.raises(DisturbanceError):
            Push(**kw)


def test_unknown_fault_class_is_refused(tmp_path):
    from tpgp.reshelving import ReshelvingError
    from tpgp.reshelving.faults import FaultOptions, run_faults

    with pytest.raises(ReshelvingError, match="unknown"):
        run_faults(FaultOptions(skill="x.pt", classes=("earthquake",), out=str(tmp_path)))


@pytest.mark.slow
def test_tpgp_faults_end_to_end_and_resume(tmp_path):
    """A small skill, one trial per class: the report's shape, the paired fault-free run, and a
    resumed run that redoes nothing."""
    from tpgp.cli import main
    from tpgp.reshelving import PipelineOptions, run_pipeline

    small = dict(iterations=60, n_inducing=32, relevance_iterations=80, relevance_inducing=12)
    skill = run_pipeline(PipelineOptions(demos=2, relevance_demos=1, trials=0, seed=0, out=str(tmp_path / "skill"),
                                         jobs=1, progress=False, tpgp_options=small), log=lambda *_: None)["files"]["skill"]
    args = ["faults", "--skill", skill, "--trials", "1", "--classes", "pixel_noise_blur,hand_push", "--jobs", "1",
            "--fuzz-cases", "0", "--out", str(tmp_path / "faults"), "--quiet"]
    assert main(args) == 0
    with open(tmp_path / "faults" / "faults.json") as f:
        report = json.load(f)
    assert set(report["classes"]) == {"pixel_noise_blur", "hand_push"}
    assert report["fault_free"]["trials"] == 1
    for entry in report["classes"].values():
        assert entry["trials"] == 1 and 0.0 <= entry["success_rate"] <= 1.0
        assert all(set(x) == {"seed", "cause"} for x in entry["failures"])
    assert report["perception"]["under"] == "pixel_noise_blur"
    assert report["perception"]["position_error_mm"]["median"] < 5.0
    log = tmp_path / "faults" / "faults.jsonl"
    lines = log.read_text().splitlines()
    assert len(lines) == 1 + 3  # the header and one trial per class
    assert main(args + ["--resume"]) == 0
    assert log.read_text().splitlines() == lines


def test_camera_faults_in_the_scenario_yaml():
    from robot.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario

    base = DEFAULT_SCENARIO.read_text()
    s = load_scenario(data=base + "\ncamera_faults:\n  noise_sigma: 4.0\n  blur_sigma: 1.5\n")
    assert s.camera_faults == CameraFaults(noise_sigma=4.0, blur_sigma=1.5) and s.camera_faults.any_fault
    assert not load_scenario().camera_faults.any_fault
    for bad in ("noise_sigma: -1.0", "jpeg_quality: 200", "bogus: 1"):
        with pytest.raises(ScenarioError, match="camera_faults|bogus"):
            load_scenario(data=base + f"\ncamera_faults:\n  {bad}\n")


def test_a_scenario_with_camera_faults_perceives_through_them():
    """The noise of the scenario's cameras reaches the perceived frames (seeded: the same twice)."""
    from robot.demonstrator import Demonstrator, perceive_frames
    from robot.scenario import DEFAULT_SCENARIO, load_scenario, sample_configuration

    noisy = load_scenario(data=DEFAULT_SCENARIO.read_text() + "\ncamera_faults:\n  noise_sigma: 8.0\n")
    dem = Demonstrator(noisy)
    st = dem.station_for(sample_configuration(3, noisy))
    runs = [perceive_frames(st, views=dem.views, detector=dem.detector, faults=noisy.camera_faults,
                            rng=np.random.default_rng(seed))[0][1].origin for seed in (0, 0, 1)]
    clean = perceive_frames(st, views=dem.views, detector=dem.detector)[0][1].origin
    assert np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])
    assert not np.array_equal(runs[0], clean) and np.linalg.norm(runs[0] - clean) < 3e-3


@pytest.mark.parametrize("args, message", [(["--seed", "-1"], "--seed -1"), (["--classes", "quake"], "unknown"),
                                           (["--trials", "0"], "--trials 0"), (["--fuzz-cases", "-5"], "--fuzz-cases")])
def test_tpgp_faults_refuses_bad_arguments_before_any_work(tmp_path, capsys, args, message):
    from tpgp.cli import main

    assert main(["faults", "--skill", str(tmp_path / "none.pt"), "--out", str(tmp_path), *args]) == 2
    assert message in capsys.readouterr().err
