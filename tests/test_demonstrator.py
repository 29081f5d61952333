"""The simulated demonstrator: what it records, and that demonstration files round-trip."""

import numpy as np
import pytest

from robot.demonstrator import (EXTRA_NAMES, FRAME_NAMES, DemonstratorError, DemonstratorStyle, Demonstrator,
                                planned_demonstration, trim_recording)
from robot.scenario import load_scenario, sample_configuration
from robot.scripted import ScriptVariation
from skills import load_demonstrations, save_demonstrations


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


def test_style_variation_is_seeded_and_inside_the_script_ranges():
    style = DemonstratorStyle()
    a, b, c = style.variation(3), style.variation(3), style.variation(4)
    assert a == b
    assert a != c
    for seed in range(20):
        v = style.variation(seed)
        v.validate()  # raises outside the script's ranges
        lo, hi = ScriptVariation.RANGES["speed"]
        assert lo + 0.6 * (hi - lo) - 1e-12 <= v.speed <= hi + 1e-12


@pytest.mark.parametrize("style", [DemonstratorStyle(), DemonstratorStyle(spread=0.3, speed=(0.2, 0.5), pause_scale=0.8)])
def test_mean_variation_is_the_average_demo(style):
    mean = style.mean_variation().to_dict()
    samples = [style.variation(s).to_dict() for s in range(3000)]
    for name, (lo, hi) in ScriptVariation.RANGES.items():
        avg = np.mean([v[name] for v in samples])
        assert abs(avg - mean[name]) < 0.03 * (hi - lo), name


def test_expert_reference_is_the_average_demo_path(scenario):
    """The test reference lies among the demos, not at the edge of their spread (the calm default)."""
    from robot.scenario import configuration_frames
    from robot.scripted import scripted_attractors
    from skills.metrics import frechet_distance

    config = sample_configuration(5, scenario)
    dem = Demonstrator(scenario)
    p0, q0 = np.array([0.3, 0.0, 0.5]), np.array([0.0, 1.0, 0.0, 0.0])
    expert = dem.expert_positions(config, p0, q0)
    frames = configuration_frames(scenario, config)
    calm = scripted_attractors(p0, q0, frames[1], frames[2], variation=ScriptVariation()).sequence.positions
    demos = [dem.expert_positions(config, p0, q0, seed=s) for s in range(20)]
    to_expert = np.median([frechet_distance(expert, d) for d in demos])
    to_calm = np.median([frechet_distance(calm, d) for d in demos])
    assert to_expert < 0.8 * to_calm, (to_expert, to_calm)


def test_demonstrations_vary_like_a_person(scenario):
    config = sample_configuration(5, scenario)
    demos = [planned_demonstration(scenario, config, seed=s) for s in range(4)]
    lengths = {d.n_samples for d in demos}
    assert len(lengths) > 1, "speed and pauses should change the demo's duration"
    tops = [d.positions[:, 2].max() for d in demos]
    assert np.ptp(tops) > 0.005, "approach height and path bulge should change the path"


def test_trim_recording_keeps_a_short_tail():
    times = np.arange(0, 10, 0.05)
    n = trim_recording(times, sequence_end=5.0, rate_hz=20.0, tail=0.25)
    assert times[n - 1] == pytest.approx(5.25)
    assert trim_recording(times, 100.0, 20.0) == len(times)


def test_bad_recorder_settings_raise(scenario):
    with pytest.raises(DemonstratorError, match="rate_hz"):
        Demonstrator(scenario, rate_hz=0.0)
    with pytest.raises(DemonstratorError, match="max_attempts"):
        Demonstrator(scenario, max_attempts=0)


def test_planned_demo_file_round_trips(tmp_path, scenario):
    demos = [planned_demonstration(scenario, sample_configuration(s, scenario), seed=s) for s in range(2)]
    path = tmp_path / "demos.npz"
    save_demonstrations(path, demos, frame_names=FRAME_NAMES)
    back, names = load_demonstrations(path, return_names=True)
    assert tuple(names) == FRAME_NAMES
    for a, b in zip(demos, back):
        np.testing.assert_array_equal(a.positions, b.positions)
        assert sorted(b.extras) == sorted(EXTRA_NAMES)
        for k in EXTRA_NAMES:
            np.testing.assert_array_equal(a.extras[k], b.extras[k])
        for fa, fb in zip(a.frames, b.frames):
            assert fa == fb
        assert b.dt == pytest.approx(0.05)


@pytest.mark.slow
def test_recorded_demo_is_what_a_real_setup_records(tmp_path, scenario):
    """One simulated kinesthetic demo: frames from perception (close to, not equal to, the truth),
    TCP pose and gripper at 20 Hz, the carton placed; the file round-trips."""
    demonstrator = Demonstrator(scenario)
    config = sample_configuration(1, scenario)
    rec = demonstrator.record(config, seed=1)
    demo = rec.demo
    assert rec.placement.success
    assert demo.dt == pytest.approx(0.05)
    assert [f.dim for f in demo.frames] == [3, 3, 3]
    np.testing.assert_allclose(demo.frames[0].origin, 0.0)
    for perceived, true in zip(demo.frames[1:], rec.true_frames[1:]):
        err = np.linalg.norm(perceived.origin - true.origin)
        assert 0.0 < err < 0.005, "frames come from the tags: close to the truth but not the truth itself"
    q = demo.extras["orientation"]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    cmd = demo.extras["gripper_command"][:, 0]
    width = demo.extras["gripper"][:, 0]
    assert cmd.min() == 0.0 and cmd.max() == pytest.approx(0.08)
    held = cmd < 0.04
    # while the hand is closed on the carton the fingers stop at its width
    assert np.median(width[held][5:-5]) == pytest.approx(0.068, abs=0.004)
    # the TCP goes down to the carton and up onto the shelf
    assert demo.positions[:, 2].min() < 0.2 < demo.positions[:, 2].max()
    path = tmp_path / "one.npz"
    save_demonstrations(path, [demo], frame_names=FRAME_NAMES)
    (back,) = load_demonstrations(path)
    np.testing.assert_array_equal(back.positions, demo.positions)
    np.testing.assert_array_equal(back.extras["orientation"], q)
