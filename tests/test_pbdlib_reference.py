"""benchmarks/pbdlib_reference.py: the non-learned references of bench-pbdlib."""


import numpy as np

from conftest import load_benchmark
from skills import Demonstration
from skills.frames import Frame
from skills.metrics import frechet_distance


def _demo(origin, angle, n):
    """One curve from frame 0 to frame 1, both frames and the curve moved rigidly by (origin, angle)."""
    pose = Frame.from_angle(origin, angle)
    s = np.linspace(0.0, 1.0, n)
    curve = np.stack([10.0 * s, 3.0 * np.sin(np.pi * s)], 1)
    frames = [Frame.from_angle(pose.to_global(np.zeros((1, 2)))[0], angle),
              Frame.from_angle(pose.to_global(np.array([[10.0, 0.0]]))[0], angle + 0.5)]
    return Demonstration(pose.to_global(curve), frames)


def test_transport_reproduces_rigidly_moved_copies():
    ref = load_benchmark("pbdlib_reference")
    train = [_demo([0.0, 0.0], 0.0, 80), _demo([5.0, -2.0], 1.0, 90)]
    held = _demo([-3.0, 4.0], -0.7, 85)
    for blend in ref.BLENDS.values():
        copies = ref.blended_copies(train, held, blend)
        assert copies.shape == (2, ref.SAMPLES, 2)
        for c in copies:
            assert frechet_distance(c, held.positions) < 0.1
    scores = ref.references(train + [held], [([0, 1], [2])], warp_scale=4.0)
    for vals in scores.values():
        assert vals["frechet"][0] < 0.1 and vals["fde"][0] < 1e-6


def test_transport_blends_the_frames_over_time():
    ref = load_benchmark("pbdlib_reference")
    # the held-out target frame moved away from where the curve ends: the start-frame copy ends at the
    # curve's end, the target-frame copy starts off the start, and the blend goes from one to the other
    train = [_demo([0.0, 0.0], 0.0, 50)]
    held = _demo([0.0, 0.0], 0.0, 50)
    held.frames[1] = Frame.from_angle(held.frames[1].origin + np.array([0.0, 2.0]), 0.5)
    c = ref.blended_copies(train, held, ref.BLENDS["linear"])[0]
    np.testing.assert_allclose(c[0], held.positions[0], atol=1e-9)
    np.testing.assert_allclose(c[-1], held.frames[1].origin, atol=1e-9)
