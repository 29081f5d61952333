import numpy as np
import pytest

from skills import Frame, FrameError
from skills.frames import stack_frames


def _rot3(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_round_trip_2d():
    f = Frame.from_angle([2.0, -1.0], 0.7)
    x = np.array([[0.3, 4.0], [-2.0, 1.5]])
    local = f.to_local(x)
    np.testing.assert_allclose(local, (x - f.origin) @ f.rotation)
    np.testing.assert_allclose(f.to_global(local), x, atol=1e-12)
    v = np.array([1.0, 0.0])
    np.testing.assert_allclose(f.vector_to_global(f.vector_to_local(v)), v, atol=1e-12)
    # the frame's own x-axis is (1, 0) in its coordinates
    np.testing.assert_allclose(f.vector_to_local(f.rotation[:, 0]), [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(f.to_local(f.origin), [0.0, 0.0], atol=1e-12)


def test_round_trip_3d_and_covariance():
    rng = np.random.default_rng(0)
    R = _rot3(rng)
    f = Frame(rng.normal(size=3), R)
    x = rng.normal(size=(5, 3))
    np.testing.assert_allclose(f.to_global(f.to_local(x)), x, atol=1e-12)
    S = np.diag([1.0, 2.0, 3.0])
    G = f.covariance_to_global(S)
    np.testing.assert_allclose(G, R @ S @ R.T)
    np.testing.assert_allclose(np.linalg.eigvalsh(G), [1.0, 2.0, 3.0], atol=1e-12)
    origins, rotations = stack_frames([f, Frame.identity(3)])
    assert origins.shape == (2, 3) and rotations.shape == (2, 3, 3)


def test_yaw_frame_is_rotation():
    f = Frame.from_yaw([0, 0, 1], np.pi / 3)
    np.testing.assert_allclose(f.rotation[:, 2], [0, 0, 1])


@pytest.mark.parametrize("origin, rotation, match", [
    ([0, 0], [[1, 0], [0, 2]], "orthonormal"),
    ([0, 0], [[1, 0], [0, -1]], "determinant"),
    ([0, 0], np.eye(3), "shape"),
    ([0, 0, 0, 0], np.eye(4), "origin"),
    ([np.nan, 0], np.eye(2), "NaN"),
    ([0, 0], [[1, 1e-3], [0, 1]], "orthonormal"),
])
def test_frame_error(origin, rotation, match):
    with pytest.raises(FrameError, match=match):
        Frame(origin, rotation)


def test_tolerance_accepts_tiny_error():
    Frame([0, 0], [[1, 1e-8], [-1e-8, 1]])
