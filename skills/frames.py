"""Reference frames: the task parameters of TPGP.

A `Frame` is the pose of a reference frame in the global (0th) frame. With the
paper's notation (eq. 1-2), ``^mH = R.T`` and ``^mt = -R.T @ origin``, so a
global point ``x`` has local coordinates ``R.T @ (x - origin)``. Local
predictions go back to the global frame with ``R`` (eq. 13) and covariances
with ``R @ S @ R.T`` (eq. 14).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .checks import real_array, real_number, whole_number
from .errors import FrameError

ROTATION_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class Frame:
    """Pose of a reference frame in the global frame, 2-D or 3-D.

    Args:
        origin: (d,) position of the frame's origin in global coordinates.
        rotation: (d, d) rotation whose columns are the frame's axes in global
            coordinates. Must be orthonormal with determinant +1 (tolerance 1e-6).
    """

    origin: np.ndarray
    rotation: np.ndarray

    def __post_init__(self):
        # copies: the frame's arrays are made read-only, the caller's are left alone
        origin = np.array(real_array(self.origin, "frame origin", FrameError))
        rotation = np.array(real_array(self.rotation, "frame rotation", FrameError))
        if origin.ndim != 1 or origin.shape[0] not in (2, 3):
            raise FrameError(
                f"frame origin has shape {origin.shape}; it must be (2,) or (3,)")
        d = origin.shape[0]
        if rotation.shape != (d, d):
            raise FrameError(
                f"frame rotation has shape {rotation.shape}; a {d}-D origin needs a ({d}, {d}) rotation")
        if not (np.all(np.isfinite(origin)) and np.all(np.isfinite(rotation))):
            raise FrameError("frame origin or rotation contains NaN or inf; pass a measured pose")
        err = np.max(np.abs(rotation.T @ rotation - np.eye(d)))
        if err > ROTATION_TOLERANCE:
            raise FrameError(
                f"frame rotation is not orthonormal (max |R^T R - I| = {err:.2e} > {ROTATION_TOLERANCE}); "
                "re-orthonormalise it (e.g. scipy.spatial.transform.Rotation.from_matrix)")
        det = np.linalg.det(rotation)
        if abs(det - 1.0) > ROTATION_TOLERANCE:
            raise FrameError(
                f"frame rotation has determinant {det:.6f}; a rotation needs +1 (a reflection is not a pose)")
        origin.setflags(write=False)
        rotation.setflags(write=False)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "rotation", rotation)

    @property
    def dim(self) -> int:
        return self.origin.shape[0]

    @classmethod
    def from_angle(cls, origin, angle: float) -> "Frame":
        """2-D frame at `origin` whose x-axis points at `angle` (radians)."""
        angle = real_number(angle, "frame angle", FrameError)
        c, s = np.cos(angle), np.sin(angle)
        return cls(origin, np.array([[c, -s], [s, c]]))

    @classmethod
    def from_yaw(cls, origin, yaw: float) -> "Frame":
        """3-D frame at `origin` rotated by `yaw` (radians) about the global z-axis."""
        yaw = real_number(yaw, "frame yaw", FrameError)
        c, s = np.cos(yaw), np.sin(yaw)
        return cls(origin, np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))

    @classmethod
    def identity(cls, dim: int) -> "Frame":
        """The global frame itself, 2-D or 3-D."""
        dim = whole_number(dim, "frame dimension", FrameError, 2, 3, hint="pass 2 or 3")
        return cls(np.zeros(dim), np.eye(dim))

    # -- transforms (eq. 1-2 forward, eq. 13-14 back) -------------------------------
    def to_local(self, points) -> np.ndarray:
        """Global points (..., d) -> local coordinates ``R.T @ (x - origin)``."""
        return (np.asarray(points, dtype=float) - self.origin) @ self.rotation

    def to_global(self, points_local) -> np.ndarray:
        """Local points (..., d) -> global ``R @ x_local + origin``."""
        return np.asarray(points_local, dtype=float) @ self.rotation.T + self.origin

    def vector_to_local(self, vectors) -> np.ndarray:
        """Global vectors (..., d) -> ``R.T @ v``."""
        return np.asarray(vectors, dtype=float) @ self.rotation

    def vector_to_global(self, vectors_local) -> np.ndarray:
        """Local vectors (..., d) -> ``R @ v_local`` (eq. 13)."""
        return np.asarray(vectors_local, dtype=float) @ self.rotation.T

    def covariance_to_global(self, cov_local) -> np.ndarray:
        """Local covariances (..., d, d) -> ``R @ S @ R.T`` (eq. 14)."""
        R = self.rotation
        return R @ np.asarray(cov_local, dtype=float) @ R.T

    def __repr__(self) -> str:
        return f"Frame(origin={np.array2string(self.origin, precision=4)}, rotation={self.rotation.tolist()})"

    def __eq__(self, other) -> bool:
        return (isinstance(other, Frame) and np.array_equal(self.origin, other.origin)
                and np.array_equal(self.rotation, other.rotation))

    def __hash__(self):
        return hash((self.origin.tobytes(), self.rotation.tobytes()))


def check_frame_list(frames, n_frames: int, dim: int, what: str, model: str = "skill") -> list[Frame]:
    """Check that `frames` are `n_frames` skills.Frame objects of dimension `dim`; raise SkillError otherwise."""
    from .errors import SkillError

    frames = list(frames)
    if len(frames) != n_frames:
        raise SkillError(f"{what}: {len(frames)} frames given; this {model} was trained with {n_frames}")
    for m, f in enumerate(frames):
        if not isinstance(f, Frame):
            raise SkillError(f"{what}: frame {m} is a {type(f).__name__}; pass skills.Frame objects")
        if f.dim != dim:
            raise SkillError(f"{what}: frame {m} is {f.dim}-D; this {model} is {dim}-D")
    return frames


def stack_frames(frames: list[Frame]) -> tuple[np.ndarray, np.ndarray]:
    """List of M frames -> origins (M, d) and rotations (M, d, d)."""
    return (np.stack([f.origin for f in frames]), np.stack([f.rotation for f in frames]))
