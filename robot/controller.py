"""Cartesian impedance control of the Panda, made safe by a small QP each tick.

The law is franka_ros' ``cartesian_impedance_example_controller`` (the
controller the paper executes its attractors with, Sec. V), run at 1 kHz:

    e_p = p_WT - p_WT*                                  (clipped per axis, 0.05 m)
    e_r = -R_WT vec(q_WT^-1 q_WT*)                      (clipped per axis, 0.15)
    tau_task = J^T (-K e - D J v),  D = 2 sqrt(K)
    tau_null = (I - J^T J^T#) (k_n (q_n - q) - 2 sqrt(k_n) v)   (J^T# damped pseudo-inverse)
    tau_imp  = tau_task + tau_null + C(q, v) v + g(q) [+ J_v^T m_payload g]

with the gravity compensation added here (the real robot adds it itself) and
the clipping of Franzese's variable impedance controller, so jumps between
attractors stay safe. Each tick a QP then finds the torque closest to
``tau_imp`` that the robot can apply safely:

    min_tau ||tau - tau_imp||^2
    s.t. |tau| <= tau_max (87/12 Nm)
         |tau - tau_prev| <= 1 Nm per 1 ms tick (franka_ros' torque-rate limit; here on the
                                   whole torque, gravity compensation included, which changes slowly)
         M qdd = tau - (C v + g)  (one-step dynamics),  v+ = v + h qdd,  |v+| <= v_max
         q_min <= q + T_h v+ <= q_max   (T_h = h gives q+ = q + h v+)

The QP (Drake MathematicalProgram, OSQP) is built once; each tick only its
coefficients change (``UpdateCoefficients`` / ``set_bounds`` on the kept
bindings). When ``tau_imp`` already satisfies every constraint it is the QP's
unique optimum, and it is used as is without calling OSQP
(``always_solve_qp=True`` calls OSQP anyway, e.g. to time it; a test checks
both give the same torque). When the hard QP has no solution (the torque and
rate limits cannot brake a joint in time), a second QP, also built once,
keeps the torque and rate limits hard and relaxes the joint-limit rows with a
heavily weighted slack (status ``RELAXED``).
"""
from __future__ import annotations

import enum
import math
import os
import sys
from time import perf_counter

import numpy as np

from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, JointIndex, MultibodyForces
from pydrake.solvers import MathematicalProgram, MathematicalProgramResult, OsqpSolver, SolverOptions
from pydrake.systems.framework import LeafSystem

from robot._law import feasible_with_mass_matrix, feasible_without_mass_matrix, tick
from robot.panda import Q_HOME, Q_LOWER, Q_UPPER, TCP_FRAME, TORQUE_LIMIT, V_LIMIT, add_panda

_KV = JacobianWrtVariable.kV

__all__ = [
    "ControllerError",
    "QpStatus",
    "CartesianImpedanceController",
    "DIAGNOSTICS",
    "connect_panda_control",
    "impedance_gains",
]


class ControllerError(ValueError):
    """The controller was configured with values it cannot use."""


class QpStatus(enum.IntEnum):
    """What produced the commanded torque of a tick (the ``qp_status`` output)."""

    UNCONSTRAINED = 0  # tau_imp satisfies every constraint: it is the QP's optimum, OSQP not called
    SOLVED = 1  # OSQP solved the QP, every limit met (some constraint active, or always_solve_qp)
    RELAXED = 2  # solved, but the torque and rate limits left no torque that meets the joint
    #              velocity/position limits: those were relaxed (slack); torque and rate limits hold
    FAILED = 3  # OSQP failed: tau_imp clipped to the torque and rate box
    INITIAL = 4  # before the first tick


# Names of the entries of the ``diagnostics`` output port.
DIAGNOSTICS = (
    "qp_status",  # QpStatus
    "qp_solve_time",  # s, wall time of the OSQP call (0 when not called)
    "tick_time",  # s, wall time of the whole tick (including evaluating upstream input ports)
    "correction",  # Nm, max |tau - tau_imp|: how much the QP changed the impedance torque
    "position_error",  # m, |p_WT - p_WT*| before clipping
    "rotation_error",  # rad, angle between R_WT and R_WT* before clipping
)


def impedance_gains(translational: float = 200.0, rotational: float = 10.0) -> np.ndarray:
    """Stiffness 6-vector ``[kx, ky, kz, krx, kry, krz]`` (N/m, Nm/rad) for the ``stiffness`` input port."""
    return np.array([translational] * 3 + [rotational] * 3, dtype=float)


class CartesianImpedanceController(LeafSystem):
    """franka_ros Cartesian impedance law at 1 kHz, filtered by a torque/velocity/position-limit QP.

    Input ports:
        ``arm_state`` (14): q (7, rad), v (7, rad/s) of panda_joint1..7.
        ``attractor`` (7): p_WT* (3, m, world frame) and R_WT* as a unit quaternion (w, x, y, z).
            T is the TCP frame ``panda_hand_tcp``.
        ``stiffness`` (6, optional): Cartesian stiffness [kx, ky, kz, krx, kry, krz] (N/m, Nm/rad,
            world axes); damping follows as 2 sqrt(K). Unconnected: the constructor's gains.
        ``payload_mass`` (1, optional): kg held at the TCP, gravity-compensated. Unconnected: 0.
    Output ports (discrete state, updated every ``time_step``; one tick of delay, as on the robot):
        ``torque`` (7): commanded joint torque, Nm, gravity compensation included.
        ``qp_status`` (1): a :class:`QpStatus` code.
        ``diagnostics`` (6): see :data:`DIAGNOSTICS`.
        ``tcp_pose`` (7): measured p_WT (3) and R_WT quaternion (w, x, y, z) at the last tick.
        ``impedance_torque`` (7): tau_imp before the QP, Nm.

    Args:
        X_WB: pose of the Panda base ``panda_link0`` in the world (must match the simulated plant).
        translational_stiffness, rotational_stiffness: default gains (N/m, Nm/rad).
        nullspace_stiffness: k_n (Nm/rad) pulling the elbow towards ``q_nullspace``.
        q_nullspace: posture of the nullspace term; None (default) takes the arm's configuration at
            initialization, as franka_ros does.
        position_clip, rotation_clip: per-axis clip of the attractor error (m; quaternion-vector units,
            about half the angle in rad, as in franka_ros' error).
        torque_rate_limit: Nm per ``time_step`` tick on the commanded torque (not on the first tick,
            which the initialization event computes from the initial state).
        position_horizon: T_h (s) of the joint position constraint q + T_h v+ in limits;
            ``None`` means one step (T_h = time_step, i.e. q+ = q + h v+).
        pinv_damping: lambda of the damped pseudo-inverse in the nullspace projector. franka_ros uses
            0.2, which leaks the posture torque into the task (an 8 mm offset after a 10 cm step at
            200 N/m here); 0.01 keeps the projector nearly exact away from singularities.
        use_qp: False applies only the torque box (for comparison).
        always_solve_qp: call OSQP even when tau_imp is feasible (timing, checks).
        plant: an optional 7-dof MultibodyPlant of the arm (finalized) to use as the model;
            by default the arm-only Panda (fingers welded) welded at ``X_WB``.
    """

    def __init__(
        self,
        *,
        X_WB: RigidTransform | None = None,
        translational_stiffness: float = 200.0,
        rotational_stiffness: float = 10.0,
        nullspace_stiffness: float = 10.0,
        q_nullspace=None,
        time_step: float = 1e-3,
        position_clip: float = 0.05,
        rotation_clip: float = 0.15,
        torque_rate_limit: float = 1.0,
        position_horizon: float | None = 0.02,
        pinv_damping: float = 0.01,
        use_qp: bool = True,
        always_solve_qp: bool = False,
        plant: MultibodyPlant | None = None,
    ):
        super().__init__()
        for name, val in (
            ("translational_stiffness", translational_stiffness),
            ("rotational_stiffness", rotational_stiffness),
            ("nullspace_stiffness", nullspace_stiffness),
            ("time_step", time_step),
            ("position_clip", position_clip),
            ("rotation_clip", rotation_clip),
            ("torque_rate_limit", torque_rate_limit),
            ("pinv_damping", pinv_damping),
        ):
            if not np.isfinite(val) or val <= 0:
                raise ControllerError(f"{name} must be a finite number > 0, got {val}")
        if q_nullspace is not None:
            q_nullspace = np.asarray(q_nullspace, dtype=float)
            if q_nullspace.shape != (7,) or not np.all(np.isfinite(q_nullspace)):
                raise ControllerError(f"q_nullspace must be 7 finite joint angles or None, got {q_nullspace}")
        if position_horizon is not None and (not np.isfinite(position_horizon) or position_horizon < time_step):
            raise ControllerError(f"position_horizon must be >= time_step ({time_step} s) or None, got {position_horizon}")

        if plant is None:
            plant = MultibodyPlant(time_step=0.0)
            add_panda(plant, arm_only=True, X_PB=X_WB)
            plant.Finalize()
        if plant.num_positions() != 7 or plant.num_velocities() != 7:
            raise ControllerError(f"the controller's model plant must have 7 positions and velocities, has {plant.num_positions()}")
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        # bias = C(q, v) v - tau_g(q) in one inverse-dynamics call, with gravity entering as the
        # force elements' contribution; the model's joint damping (a force element too) is zeroed
        # in this context, as the law's bias has none.
        for j in range(plant.num_joints()):
            joint = plant.get_joint(JointIndex(j))
            if joint.num_velocities():
                joint.SetDampingVector(self._plant_context, np.zeros(joint.num_velocities()))
        self._forces = MultibodyForces(plant)
        self._zero7 = np.zeros(7)
        # M = M_links(q) + diag(reflected rotor inertia) with M_links positive semi-definite, so
        # |M^-1 u| <= |u| / min(reflected inertia): a bound on qdd that lets the feasibility check
        # skip the mass matrix while the arm is far from its velocity and position limits.
        rho = [plant.get_joint_actuator(a).default_reflected_inertia() for a in plant.GetJointActuatorIndices()]
        self._inv_rho = 1.0 / min(rho) if len(rho) == 7 and min(rho) > 0.0 else math.inf
        self._W = plant.world_frame()
        self._T = plant.GetFrameByName(TCP_FRAME)

        self._h = float(time_step)
        self._K_default = impedance_gains(translational_stiffness, rotational_stiffness)
        self._kn = float(nullspace_stiffness)
        self._qn = None if q_nullspace is None else q_nullspace.copy()
        self._rate = float(torque_rate_limit)
        self._Th = self._h if position_horizon is None else float(position_horizon)
        self._lambda2 = float(pinv_damping) ** 2
        self._use_qp = bool(use_qp)
        self._always_qp = bool(always_solve_qp)
        self._tau_max = TORQUE_LIMIT.copy()
        self._v_max = V_LIMIT.copy()
        self._q_lo, self._q_hi = Q_LOWER.copy(), Q_UPPER.copy()
        self._set_gains(self._K_default)
        self._zero3 = np.zeros(3)
        self._pclip, self._rclip = float(position_clip), float(rotation_clip)
        self._dn = 2.0 * math.sqrt(self._kn)
        self._law_params = np.array([self._rclip, self._pclip, self._kn, self._dn, self._lambda2])
        self._limit_rows = np.array([self._tau_max, self._v_max, self._q_lo, self._q_hi])
        self._limit_scalars = np.array([self._rate, self._h, self._Th, self._inv_rho])
        self._inv_Th = 1.0 / self._Th
        self._quiet = _QuietStdout()
        self._slack_weight = 1e6  # Nm^2 per (rad/s)^2 of joint-velocity-limit violation
        self._build_qp()

        self._state_in = self.DeclareVectorInputPort("arm_state", 14)
        self._attractor_in = self.DeclareVectorInputPort("attractor", 7)
        self._stiffness_in = self.DeclareVectorInputPort("stiffness", 6)
        self._payload_in = self.DeclareVectorInputPort("payload_mass", 1)

        # Discrete state: the torque (read by the plant every step: a state output port, no Python
        # call), the nullspace posture, and one auxiliary group [diagnostics (6) | tcp pose (7) |
        # tau_imp (7)] that the other output ports slice when someone reads them (loggers).
        aux0 = np.zeros(20)
        aux0[0] = float(QpStatus.INITIAL)
        aux0[9] = 1.0  # identity quaternion
        self._g_tau = self.DeclareDiscreteState(7)
        self._g_qn = self.DeclareDiscreteState(Q_HOME.copy() if self._qn is None else self._qn)
        self._g_aux = self.DeclareDiscreteState(aux0)
        self._i_tau, self._i_qn, self._i_aux = int(self._g_tau), int(self._g_qn), int(self._g_aux)
        self._aux = aux0.copy()
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclareForcedDiscreteUpdateEvent(self._update)  # one tick on demand (tests, stepping by hand)
        self.DeclareStateOutputPort("torque", self._g_tau)
        aux = {self.discrete_state_ticket(self._g_aux)}
        for name, lo, hi in (("qp_status", 0, 1), ("diagnostics", 0, 6), ("tcp_pose", 6, 13), ("impedance_torque", 13, 20)):
            self.DeclareVectorOutputPort(name, hi - lo, self._aux_slice(lo, hi), aux)

    def _aux_slice(self, lo, hi):
        g = self._g_aux

        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(g).value()[lo:hi])

        return calc

    # ------------------------------------------------------------------ set-up
    def _set_gains(self, K: np.ndarray) -> None:
        self._K = K
        self._K_list = K.tolist()
        # Gains as floats in Drake's spatial order (angular, then linear), the rows of its Jacobian.
        kx, ky, kz, krx, kry, krz = self._K_list
        self._KD = tuple((k, 2.0 * math.sqrt(k)) for k in (krx, kry, krz, kx, ky, kz))
        self._gains = np.array(self._KD, dtype=float)  # (6, 2) for the compiled law

    def _build_qp(self) -> None:
        # The hard QP: tau (7) in the torque/rate box, the joint-limit rows h Minv tau (the velocity
        # change of the tick, rad/s) between bounds.
        hard = MathematicalProgram()
        tau = hard.NewContinuousVariables(7, "tau")
        hard.AddQuadraticCost(2.0 * np.eye(7), np.zeros(7), tau, is_convex=True)
        self._cost = hard.AddLinearCost(np.zeros(7), 0.0, tau).evaluator()
        self._box = hard.AddBoundingBoxConstraint(-self._tau_max, self._tau_max, tau).evaluator()
        self._inf7 = np.full(7, np.inf)
        self._dyn = hard.AddLinearConstraint(np.eye(7), -self._inf7, self._inf7, tau).evaluator()
        # The relaxed QP, solved only when the hard one has no solution (the torque and rate limits
        # cannot brake a joint in time): slack s >= 0 (rad/s) on the joint-limit rows.
        soft = MathematicalProgram()
        tau = soft.NewContinuousVariables(7, "tau")
        slack = soft.NewContinuousVariables(7, "s")
        z = np.concatenate([tau, slack])
        soft.AddQuadraticCost(np.diag([2.0] * 7 + [2.0 * self._slack_weight] * 7), np.zeros(14), z, is_convex=True)
        self._soft_cost = soft.AddLinearCost(np.zeros(7), 0.0, tau).evaluator()
        self._soft_box = soft.AddBoundingBoxConstraint(-self._tau_max, self._tau_max, tau).evaluator()
        soft.AddBoundingBoxConstraint(np.zeros(7), self._inf7, slack)
        self._A_hi = np.hstack([np.eye(7), -np.eye(7)])  # h Minv tau - s <= dv_hi
        self._A_lo = np.hstack([np.eye(7), np.eye(7)])  # h Minv tau + s >= dv_lo
        self._dyn_hi = soft.AddLinearConstraint(self._A_hi, -self._inf7, self._inf7, z).evaluator()
        self._dyn_lo = soft.AddLinearConstraint(self._A_lo, -self._inf7, self._inf7, z).evaluator()
        self._z0 = np.zeros(14)
        self._prog, self._soft = hard, soft
        self._solver = OsqpSolver()
        if not self._solver.available():
            raise ControllerError("Drake's OSQP solver is not available in this build of pydrake")
        opts = SolverOptions()
        for k, v in (("verbose", 0), ("polishing", 1), ("eps_abs", 1e-6), ("eps_rel", 1e-6), ("max_iter", 200), ("warm_starting", 1)):
            opts.SetOption(OsqpSolver.id(), k, v)
        self._opts = opts
        self._result = MathematicalProgramResult()

    # ------------------------------------------------------------------ the law
    def plant(self) -> MultibodyPlant:
        """The controller's own model of the arm."""
        return self._plant

    def _initialize(self, context, discrete_state):
        self._tick(context, discrete_state, first=True)

    def _update(self, context, discrete_state):
        self._tick(context, discrete_state, first=False)

    def _tick(self, context, discrete_state, first: bool):
        # Lean on purpose: this runs every 1 ms tick, between plant steps that evict the caches.
        # Four Drake calls give the kinematics; the arithmetic is one compiled call (`robot._law`).
        t0 = perf_counter()
        x = self._state_in.Eval(context)
        target = self._attractor_in.Eval(context)
        if self._stiffness_in.HasValue(context):
            K = self._stiffness_in.Eval(context)
            if K.tolist() != self._K_list:
                if not np.all(np.isfinite(K)) or np.any(K < 0):
                    raise ControllerError(f"stiffness input must be 6 finite values >= 0, got {K}")
                self._set_gains(np.array(K, dtype=float))
        elif self._K is not self._K_default:
            self._set_gains(self._K_default)
        payload = self._payload_in.Eval(context)[0] if self._payload_in.HasValue(context) else 0.0

        if first and self._qn is None:
            # franka_ros: the nullspace posture is the configuration the controller starts from.
            discrete_state.set_value(self._i_qn, x[:7])
            qn = x[:7]
        else:
            qn = context.get_discrete_state(self._g_qn).value()
        X, J, bias = self._kinematics(x)
        tau_prev = self._zero7 if first else context.get_discrete_state(self._g_tau).value()
        aux = self._aux
        verdict = tick(x, target, X, J, bias, qn, tau_prev, first, self._gains, payload, self._law_params,
                       self._limit_rows, self._limit_scalars, aux)
        tau_imp = aux[13:20].copy()
        tau, status, t_qp = self._filter(tau_imp, None, bias, x, None if first else tau_prev, verdict)
        discrete_state.set_value(self._i_tau, tau)
        aux[0], aux[1] = float(status), t_qp
        aux[3] = 0.0 if tau is tau_imp else float(np.abs(tau - tau_imp).max())
        aux[2] = perf_counter() - t0
        discrete_state.set_value(self._i_aux, aux)

    def _kinematics(self, x):
        """At state x (14,), in the model context: the TCP pose [R_WT | p_WT] (3, 4), its spatial
        Jacobian (6, 7; angular rows first) and bias = C(q, v) v - tau_g(q) (M qdd = tau - bias)."""
        plant, ctx, W, T = self._plant, self._plant_context, self._W, self._T
        plant.SetPositionsAndVelocities(ctx, x)
        X = plant.CalcRelativeTransform(ctx, W, T).GetAsMatrix34()
        J = plant.CalcJacobianSpatialVelocity(ctx, _KV, T, self._zero3, W, W)
        plant.CalcForceElementsContribution(ctx, self._forces)
        return X, J, plant.CalcInverseDynamics(ctx, self._zero7, self._forces)

    def _filter(self, tau_imp, M, bias, x, tau_prev, verdict=None):
        """The QP of the module docstring; returns (tau, status, OSQP wall time).

        M is the mass matrix at x, or None: then it is computed from the model context (which
        `_kinematics` left at x) only if needed. ``verdict``: `robot._law.feasible_without_mass_matrix`'s,
        if the tick computed it already.
        """
        tau_max = self._tau_max
        if not self._use_qp:
            return np.minimum(np.maximum(tau_imp, -tau_max), tau_max), QpStatus.UNCONSTRAINED, 0.0
        # Closed-form check: tau_imp feasible => it is the QP's (unique) optimum.
        if not self._always_qp:
            if verdict is None:
                ok, M = self._feasible(tau_imp, M, bias, x, tau_prev)
            else:
                ok, M = self._feasible_given(verdict, M, tau_imp, bias, x)
            if ok:
                return tau_imp, QpStatus.UNCONSTRAINED, 0.0
        if M is None:
            M = self._plant.CalcMassMatrix(self._plant_context)
        q, v = x[:7], x[7:]
        Minv = _inv(M)
        if tau_prev is not None:
            lb = np.maximum(-tau_max, tau_prev - self._rate)
            ub = np.minimum(tau_max, tau_prev + self._rate)
        else:
            lb, ub = -tau_max, tau_max
        # Bounds on the tick's velocity change dv = h qdd = h Minv (tau - bias) from the velocity
        # limits (v+ = v + dv) and the position limits (q + T_h v+).
        dv_lo = np.maximum(-self._v_max, (self._q_lo - q) * self._inv_Th) - v
        dv_hi = np.minimum(self._v_max, (self._q_hi - q) * self._inv_Th) - v
        hMinv = Minv * self._h
        mb = hMinv @ bias
        dv_lo += mb
        dv_hi += mb
        guess = np.minimum(np.maximum(tau_imp, lb), ub)
        lin = -2.0 * tau_imp
        t = perf_counter()
        if (dv_lo <= dv_hi).all():
            self._cost.UpdateCoefficients(lin, 0.0)
            self._box.set_bounds(lb, ub)
            self._dyn.UpdateCoefficients(hMinv, dv_lo, dv_hi)
            with self._quiet:
                self._solver.Solve(self._prog, guess, self._opts, self._result)
            if self._result.is_success():
                tau = self._result.GetSolution()
                # OSQP meets constraints to its tolerance; the torque box must hold exactly.
                np.maximum(tau, lb, out=tau)
                np.minimum(tau, ub, out=tau)
                return tau, QpStatus.SOLVED, perf_counter() - t
        self._soft_cost.UpdateCoefficients(lin, 0.0)
        self._soft_box.set_bounds(lb, ub)
        self._A_hi[:, :7] = hMinv
        self._A_lo[:, :7] = hMinv
        self._dyn_hi.UpdateCoefficients(self._A_hi, -self._inf7, dv_hi)
        self._dyn_lo.UpdateCoefficients(self._A_lo, dv_lo, self._inf7)
        z0 = self._z0
        z0[:7] = guess
        with self._quiet:
            self._solver.Solve(self._soft, z0, self._opts, self._result)
        t_qp = perf_counter() - t
        if not self._result.is_success():
            return guess, QpStatus.FAILED, t_qp
        tau = self._result.GetSolution()[:7]
        np.maximum(tau, lb, out=tau)
        np.minimum(tau, ub, out=tau)
        return tau, QpStatus.RELAXED, t_qp

    def _feasible(self, tau_imp, M, bias, x, tau_prev):
        """Whether tau_imp meets every constraint of the QP: torque box, rate, and the joint velocity
        and position limits through the one-step dynamics v+ = v + h qdd, q + T_h v+.

        Returns (feasible, M), M computed here if it was None and needed.
        """
        first = tau_prev is None
        verdict = feasible_without_mass_matrix(tau_imp, self._zero7 if first else tau_prev, first, bias, x,
                                               self._limit_rows, self._limit_scalars)
        return self._feasible_given(verdict, M, tau_imp, bias, x)

    def _feasible_given(self, verdict, M, tau_imp, bias, x):
        if verdict != 2:
            return verdict == 1, M
        if M is None:
            M = self._plant.CalcMassMatrix(self._plant_context)
        return bool(feasible_with_mass_matrix(M, tau_imp, bias, x, self._limit_rows, self._limit_scalars)), M


class _QuietStdout:
    """Redirects the C-level stdout to /dev/null: OSQP 1.0 prints "Polishing not needed" even when not verbose.

    If the process has no usable stdout (fd 1 closed), it does nothing.
    """

    def __init__(self):
        self._null = None
        self._saved = None

    def __enter__(self):
        try:
            if self._null is None:
                self._null = os.open(os.devnull, os.O_WRONLY)
            try:
                sys.stdout.flush()
            except (AttributeError, ValueError, OSError):
                pass
            self._saved = os.dup(1)
            os.dup2(self._null, 1)
        except OSError:
            self._saved = None
        return self

    def __exit__(self, *exc):
        if self._saved is not None:
            os.dup2(self._saved, 1)
            os.close(self._saved)
            self._saved = None
        return False


try:  # numpy's gufunc without the Python wrapper: 2-3x faster for 7x7 matrices
    from numpy.linalg import _umath_linalg

    def _inv(a):
        return _umath_linalg.inv(a, signature="d->d")

    _inv(np.eye(2))  # fail here, not in the first tick, if the private API moved

except (ImportError, AttributeError, TypeError):  # pragma: no cover - other numpy versions
    _inv = np.linalg.inv


def connect_panda_control(builder, plant, panda_instance, controller, gripper=None, attractor_source=None):
    """Wire the controller (and gripper, attractor source) to a plant holding the 9-joint Panda.

    Adds the selector that takes the arm's ``arm_state`` (14) from the Panda's state (q 9, v 9)
    and a multiplexer that stacks the arm torque (7) and zero feed-forward finger forces (2) into
    the Panda's actuation input (9). A `robot.gripper.PandaGripper` (configured on the plant
    before Finalize) drives the fingers through the plant's PD actuation.
    With ``attractor_source`` its ``attractor`` (and ``gripper``) outputs are connected too.
    Returns a dict of the added systems.
    """
    from pydrake.systems.primitives import ConstantVectorSource, MatrixGain, Multiplexer

    nq = plant.num_positions(panda_instance)
    nv = plant.num_velocities(panda_instance)
    if nq != 9 or nv != 9:
        raise ControllerError(f"connect_panda_control needs the 9-joint Panda (panda.urdf), the instance has {nq} positions")
    S_arm = np.zeros((14, 18))
    S_arm[:7, :7] = np.eye(7)
    S_arm[7:, 9:16] = np.eye(7)
    arm_sel = builder.AddNamedSystem("panda_arm_state", MatrixGain(S_arm))
    builder.Connect(plant.get_state_output_port(panda_instance), arm_sel.get_input_port())
    builder.Connect(arm_sel.get_output_port(), controller.GetInputPort("arm_state"))
    mux = builder.AddNamedSystem("panda_actuation", Multiplexer([7, 2]))
    builder.Connect(controller.GetOutputPort("torque"), mux.get_input_port(0))
    zero = builder.AddNamedSystem("panda_finger_feedforward", ConstantVectorSource(np.zeros(2)))
    builder.Connect(zero.get_output_port(), mux.get_input_port(1))
    systems = {"arm_state": arm_sel, "actuation": mux}
    if gripper is not None:
        gripper.connect(builder, plant, panda_instance)
    builder.Connect(mux.get_output_port(), plant.get_actuation_input_port(panda_instance))
    if attractor_source is not None:
        builder.Connect(attractor_source.GetOutputPort("attractor"), controller.GetInputPort("attractor"))
        if gripper is not None:
            builder.Connect(attractor_source.GetOutputPort("gripper"), gripper.GetInputPort("command"))
    return systems
