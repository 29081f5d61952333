"""Rotation helpers of the re-shelving skill: quaternions (w, x, y, z) and yaw."""

from __future__ import annotations

import math

import numpy as np

# ------------------------------------------------------------------------------------------ rotations
def _quat_to_matrix(q) -> np.ndarray:
    """(..., 4) w x y z -> (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q, float)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]].reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))


def _matrix_to_quat(R) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, float)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()[:, [3, 0, 1, 2]]
    return q.reshape(R.shape[:-2] + (4,))


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _angle_between(R1, R2) -> np.ndarray:
    """Rotation angle of R1^T R2, batched (..., 3, 3)."""
    tr = np.einsum("...ji,...ji->...", R1, R2)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def continuous_quaternions(q) -> np.ndarray:
    """Unit quaternions (T, 4) with signs flipped so neighbours lie in one hemisphere."""
    q = np.array(q, float)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for k in range(1, len(q)):
        if np.dot(q[k], q[k - 1]) < 0:
            q[k] = -q[k]
    return q


def smooth_quaternions(q, window: int = 5) -> np.ndarray:
    """Moving average of sign-aligned quaternions (T, 4), renormalised: removes step-to-step jitter."""
    q = continuous_quaternions(q)
    if window <= 1 or len(q) < 3:
        return q
    k = np.ones(window) / window
    pad = window // 2
    padded = np.concatenate([np.repeat(q[:1], pad, 0), q, np.repeat(q[-1:], pad, 0)])
    out = np.stack([np.convolve(padded[:, i], k, mode="valid") for i in range(4)], axis=1)[:len(q)]
    return out / np.linalg.norm(out, axis=1, keepdims=True)
