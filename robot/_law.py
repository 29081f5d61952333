"""The impedance controller's per-tick arithmetic, compiled with numba (see `robot.controller`).

`tick` computes tau_imp from the arm's state and the kinematics Drake returns (TCP pose,
Jacobian, bias) and checks it against the QP's constraints, in one call per 1 kHz tick, on
preallocated arrays, with the loops written out for the 6 x 7 sizes.

``limits`` rows: torque limit, velocity limit, lower and upper position limit (4, 7);
``scalars``: torque rate limit, h, T_h, 1 / min(reflected inertia).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def quaternion_of(R):
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Drake's ``RotationMatrix::ToQuaternion``)."""
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    trace = r00 + r11 + r22
    if trace >= r00 and trace >= r11 and trace >= r22:
        w, x, y, z = 1.0 + trace, r21 - r12, r02 - r20, r10 - r01
    elif r00 >= r11 and r00 >= r22:
        w, x, y, z = r21 - r12, 1.0 - (trace - 2.0 * r00), r01 + r10, r02 + r20
    elif r11 >= r22:
        w, x, y, z = r02 - r20, r01 + r10, 1.0 - (trace - 2.0 * r11), r12 + r21
    else:
        w, x, y, z = r10 - r01, r02 + r20, r12 + r21, 1.0 - (trace - 2.0 * r22)
    scale = (-1.0 if w < 0.0 else 1.0) / math.sqrt(w * w + x * x + y * y + z * z)
    return w * scale, x * scale, y * scale, z * scale


@njit(cache=True)
def impedance_torque(x, target, X, J, bias, qn, gains, payload, params, tau, measured):
    """tau_imp of `robot.controller`'s law into ``tau`` (7,); [|e_p|, angle, p_WT, quaternion] into ``measured`` (9,).

    x (14,) arm state; target (7,) attractor; X (3, 4) measured [R_WT | p_WT]; J (6, 7) spatial
    Jacobian (angular rows first); bias (7,) C v - tau_g; qn (7,) posture; gains (6, 2) stiffness
    and damping per spatial axis (angular first); params (rotation clip, position clip, k_n, d_n, lambda^2).
    """
    rc, pc, kn, dn, l2 = params[0], params[1], params[2], params[3], params[4]
    w, qx, qy, qz = quaternion_of(X)
    px, py, pz = X[0, 3], X[1, 3], X[2, 3]
    measured[2], measured[3], measured[4] = px, py, pz
    measured[5], measured[6], measured[7], measured[8] = w, qx, qy, qz
    # Errors as in franka_ros: e_p = p - p_d; orientation from the quaternion q^-1 q_d.
    dw, dx, dy, dz = target[3], target[4], target[5], target[6]
    ex, ey, ez = px - target[0], py - target[1], pz - target[2]
    if w * dw + qx * dx + qy * dy + qz * dz < 0.0:
        w, qx, qy, qz = -w, -qx, -qy, -qz
    # vector part of conj(q) * q_d, rotated into the world frame and negated (franka_ros)
    a = -(w * dx - qx * dw - (qy * dz - qz * dy))
    b = -(w * dy - qy * dw - (qz * dx - qx * dz))
    c = -(w * dz - qz * dw - (qx * dy - qy * dx))
    measured[0] = math.sqrt(ex * ex + ey * ey + ez * ez)
    s = math.sqrt(a * a + b * b + c * c)
    measured[1] = 2.0 * math.asin(s if s < 1.0 else 1.0)
    e = np.empty(6)
    for i in range(3):
        e[i] = X[i, 0] * a + X[i, 1] * b + X[i, 2] * c
    e[3], e[4], e[5] = ex, ey, ez
    # F = -(K e + D J v) (+ the payload's weight), e clipped per axis (NaN stays NaN).
    F = np.empty(6)
    for i in range(6):
        cl = rc if i < 3 else pc
        ei = e[i]
        if ei > cl:
            ei = cl
        elif ei < -cl:
            ei = -cl
        jv = 0.0
        for j in range(7):
            jv += J[i, j] * x[7 + j]
        F[i] = -(gains[i, 0] * ei + gains[i, 1] * jv)
    F[5] += payload * 9.81
    # Nullspace term through the push-through identity: l^2 (J^T J + l^2 I)^-1 y.
    B = np.empty((7, 7))
    y = np.empty(7)
    for r in range(7):
        y[r] = l2 * (kn * (qn[r] - x[r]) - dn * x[7 + r])
        for k in range(7):
            acc = 0.0
            for i in range(6):
                acc += J[i, r] * J[i, k]
            B[r, k] = acc
        B[r, r] += l2
    if np.all(np.isfinite(B)) and np.all(np.isfinite(y)):
        n = np.linalg.solve(B, y)
    else:  # a NaN state or attractor gives a NaN torque, which the QP's checks refuse
        n = np.full(7, np.nan)
    for r in range(7):
        acc = 0.0
        for i in range(6):
            acc += J[i, r] * F[i]
        tau[r] = acc + n[r] + bias[r]


@njit(cache=True)
def tick(x, target, X, J, bias, qn, tau_prev, first, gains, payload, params, limits, scalars, aux):
    """One tick: tau_imp into ``aux[13:20]``, the measured pose into ``aux[6:13]``, the errors
    into ``aux[4:6]`` (the controller's auxiliary state); returns `feasible_without_mass_matrix`."""
    impedance_torque(x, target, X, J, bias, qn, gains, payload, params, aux[13:20], aux[4:13])
    return feasible_without_mass_matrix(aux[13:20], tau_prev, first, bias, x, limits, scalars)


@njit(cache=True)
def feasible_without_mass_matrix(tau, tau_prev, first, bias, x, limits, scalars):
    """Whether tau meets the QP's constraints, from a bound on qdd: 1 yes, 0 no (torque or rate), 2 ask M.

    Every test is written so that NaN fails it.
    """
    tau_max, v_max, q_lo, q_hi = limits[0], limits[1], limits[2], limits[3]
    rate, h, Th, inv_rho = scalars[0], scalars[1], scalars[2], scalars[3]
    for i in range(7):
        t = tau[i]
        if not (-tau_max[i] <= t <= tau_max[i]):
            return 0
        if not first and not (-rate <= t - tau_prev[i] <= rate):
            return 0
    # |h qdd_i| <= h |u| / min(reflected inertia) =: b for every joint (with a margin far above
    # rounding); if every v_i +- b meets the limits, so does the exact v+.
    uu = 0.0
    for i in range(7):
        u = tau[i] - bias[i]
        uu += u * u
    b = h * math.sqrt(uu) * inv_rho * (1.0 + 1e-9) + 1e-12
    for i in range(7):
        q, v = x[i], x[7 + i]
        if not (abs(v) + b <= v_max[i] and q_lo[i] <= Th * (v - b) + q and Th * (v + b) + q <= q_hi[i]):
            return 2
    return 1


@njit(cache=True)
def feasible_with_mass_matrix(M, tau, bias, x, limits, scalars):
    """Whether v+ = v + h M^-1 (tau - bias) meets the velocity and position limits."""
    v_max, q_lo, q_hi, h, Th = limits[1], limits[2], limits[3], scalars[1], scalars[2]
    u = tau - bias
    if not (np.all(np.isfinite(M)) and np.all(np.isfinite(u))):
        return False
    qdd = np.linalg.solve(M, u)
    for i in range(7):
        vp = h * qdd[i] + x[7 + i]
        if not (-v_max[i] <= vp <= v_max[i] and q_lo[i] <= Th * vp + x[i] <= q_hi[i]):
            return False
    return True
