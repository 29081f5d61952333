"""The QP-filtered Cartesian impedance controller holds, tracks, and keeps the torque inside the limits."""
import numpy as np
import pytest

from robot.attractors import AttractorSequence, AttractorSource
from robot.controller import CartesianImpedanceController, ControllerError, QpStatus, connect_panda_control
from robot.panda import Q_HOME, Q_UPPER, TCP_FRAME, TORQUE_LIMIT, V_LIMIT

# A posture away from the nullspace target Q_HOME, so the posture term is active.
Q0 = Q_HOME + np.array([0.2, 0.1, -0.15, 0.2, 0.1, -0.1, 0.3])


def _tcp_pose(q):
    from pydrake.multibody.plant import MultibodyPlant

    from robot.panda import add_panda

    plant = MultibodyPlant(time_step=0.0)
    add_panda(plant, arm_only=True)
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    X = plant.CalcRelativeTransform(ctx, plant.world_frame(), plant.GetFrameByName(TCP_FRAME))
    return X.translation().copy(), X.rotation().ToQuaternion().wxyz().copy()


def _run(sequence, q0, seconds, payload_mass=None, X_WB=None, **controller_kwargs):
    """Simulate the Panda (discrete SAP, 1 ms) under the controller; returns logs as dict of (n, T) arrays."""
    from pydrake.all import AddMultibodyPlantSceneGraph, DiagramBuilder, LogVectorOutput, Simulator

    from robot.panda import add_panda

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    panda = add_panda(plant, X_PB=X_WB)
    plant.Finalize()
    source = builder.AddSystem(AttractorSource(sequence))
    controller = builder.AddSystem(CartesianImpedanceController(X_WB=X_WB, **controller_kwargs))
    connect_panda_control(builder, plant, panda, controller, None, source)
    if payload_mass is not None:
        from pydrake.systems.primitives import ConstantVectorSource

        m = builder.AddSystem(ConstantVectorSource([payload_mass]))
        builder.Connect(m.get_output_port(), controller.GetInputPort("payload_mass"))
    ports = {n: controller.GetOutputPort(n) for n in ("torque", "impedance_torque", "tcp_pose", "diagnostics")}
    ports["state"] = plant.get_state_output_port(panda)
    logs = {n: LogVectorOutput(p, builder, publish_period=1e-3) for n, p in ports.items()}
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.SetPositions(plant.GetMyContextFromRoot(context), panda, np.r_[q0, 0.04, 0.04])
    Simulator(diagram, context).AdvanceTo(seconds)
    out = {n: l.FindLog(context).data() for n, l in logs.items()}
    out["t"] = logs["torque"].FindLog(context).sample_times()
    return out


def test_holds_pose_under_gravity():
    p0, quat0 = _tcp_pose(Q0)
    log = _run(AttractorSequence.hold(p0, quat0, 0.08), Q0, 2.0)
    drift = np.linalg.norm(log["tcp_pose"][:3] - p0[:, None], axis=0)
    assert drift.max() < 1e-3
    # The hold must come from gravity compensation: the torque is far from zero.
    assert np.abs(log["torque"][:, -1]).max() > 5.0


def test_tracks_in_the_world_frame_with_a_moved_base():
    """With the base elsewhere (X_WB), attractors are world poses and the step still converges."""
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RigidTransform, RotationMatrix

    X_WB = RigidTransform(RotationMatrix.MakeZRotation(0.7), [0.4, -0.3, 0.2])
    p0_B, quat0_B = _tcp_pose(Q0)
    X_BT = RigidTransform(RotationMatrix(Quaternion(quat0_B)), p0_B)
    X_WT = X_WB @ X_BT
    p0, quat0 = X_WT.translation(), X_WT.rotation().ToQuaternion().wxyz()
    target = p0 + [0.05, 0.0, 0.0]
    seq = AttractorSequence(np.array([p0, target]), np.array([quat0, quat0]), np.full(2, 0.08), rate_hz=10.0)
    log = _run(seq, Q0, 2.0, X_WB=X_WB)
    assert np.linalg.norm(log["tcp_pose"][:3, 0] - p0) < 1e-6
    assert np.linalg.norm(log["tcp_pose"][:3, -1] - target) < 2e-3


def test_wrong_gravity_model_breaks_the_hold():
    """The hold above can fail: compensating a 1 kg payload that is not there lifts the hand."""
    p0, quat0 = _tcp_pose(Q0)
    log = _run(AttractorSequence.hold(p0, quat0, 0.08), Q0, 1.0, payload_mass=1.0)
    assert log["tcp_pose"][2, -1] - p0[2] > 0.01


def test_ten_centimetre_step_converges():
    p0, quat0 = _tcp_pose(Q0)
    target = p0 + np.array([0.0, 0.1, 0.0])
    seq = AttractorSequence(np.array([p0, target]), np.array([quat0, quat0]), np.full(2, 0.08), rate_hz=10.0)
    log = _run(seq, Q0, 3.1)
    err = np.linalg.norm(log["tcp_pose"][:3] - target[:, None], axis=0)
    assert err[np.searchsorted(log["t"], 0.15)] > 0.05  # it really started away from the target
    assert err[np.searchsorted(log["t"], 3.1) - 1] < 2e-3
    # The clipped error bounds the force, hence the speed, of the 10 cm jump. (D = 2 sqrt(K) is
    # critical damping for a unit mass only, so franka's law overshoots the arm's few kg slightly.)
    speed = np.linalg.norm(np.diff(log["tcp_pose"][:3], axis=1), axis=0) / 1e-3
    assert speed.max() < 0.5
    assert (log["tcp_pose"][1] - target[1]).max() < 0.025


def test_rotation_step_converges():
    from pydrake.math import RollPitchYaw, RotationMatrix
    from pydrake.common.eigen_geometry import Quaternion

    p0, quat0 = _tcp_pose(Q0)
    R_target = RotationMatrix(Quaternion(quat0)) @ RotationMatrix(RollPitchYaw(0.0, 0.0, 0.5))
    q_target = R_target.ToQuaternion().wxyz()
    seq = AttractorSequence(np.array([p0, p0]), np.array([quat0, q_target]), np.full(2, 0.08), rate_hz=10.0)
    # At the default 10 Nm/rad (on the quaternion vector, i.e. 5 Nm/rad) with D = 2 sqrt(K) the wrist
    # relaxes with a time constant of about 1.3 s; a carrying-like 30 Nm/rad settles within 3 s.
    log = _run(seq, Q0, 3.0, rotational_stiffness=30.0)
    assert log["diagnostics"][5, np.searchsorted(log["t"], 0.15)] > 0.4
    assert log["diagnostics"][5, -1] < 0.02  # rad
    assert np.linalg.norm(log["tcp_pose"][:3, -1] - p0) < 2e-3


def test_qp_keeps_torque_inside_limits_when_impedance_torque_exceeds_them():
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RollPitchYaw, RotationMatrix

    p0, quat0 = _tcp_pose(Q0)
    R_target = RotationMatrix(Quaternion(quat0)) @ RotationMatrix(RollPitchYaw(0.5, -0.3, 0.5))
    seq = AttractorSequence(
        np.array([p0, p0 + [0.1, -0.1, -0.1]]), np.array([quat0, R_target.ToQuaternion().wxyz()]), np.full(2, 0.08), rate_hz=20.0
    )
    # Carrying-like gains: the clipped wrist error alone asks for 100 Nm/rad * 0.15 = 15 Nm > 12 Nm.
    log = _run(seq, Q0, 1.5, translational_stiffness=2000.0, rotational_stiffness=100.0)
    tau, tau_imp = log["torque"], log["impedance_torque"]
    status = log["diagnostics"][0]
    over = np.abs(tau_imp) > TORQUE_LIMIT[:, None] + 1e-9
    assert over[4:].any(), "the test must drive the impedance torque beyond a wrist limit"
    assert np.all(np.abs(tau) <= TORQUE_LIMIT[:, None] + 1e-9)
    assert np.all(np.abs(np.diff(tau, axis=1)) <= 1.0 + 1e-9)  # 1 Nm per 1 ms tick
    assert np.any(status == QpStatus.SOLVED) and not np.any(status == QpStatus.FAILED)
    # Where the QP had to act, its torque differs from the impedance torque; elsewhere it is equal.
    assert log["diagnostics"][3][status == QpStatus.SOLVED].max() > 1.0
    assert log["diagnostics"][3][status == QpStatus.UNCONSTRAINED].max() == 0.0
    # And the arm still gets there.
    assert np.linalg.norm(log["tcp_pose"][:3, -1] - (p0 + [0.1, -0.1, -0.1])) < 2e-3


def test_unconstrained_shortcut_equals_the_qp_solution(capfd):
    """When tau_imp is feasible, skipping OSQP gives the same torque as solving the QP; OSQP is silent."""
    p0, quat0 = _tcp_pose(Q0)
    seq = AttractorSequence(np.array([p0, p0 + [0.02, 0.0, 0.0]]), np.array([quat0, quat0]), np.full(2, 0.08), rate_hz=10.0)
    fast = _run(seq, Q0, 0.3)
    full = _run(seq, Q0, 0.3, always_solve_qp=True)
    assert np.all(fast["diagnostics"][0] == QpStatus.UNCONSTRAINED)
    assert np.all(full["diagnostics"][0] == QpStatus.SOLVED)
    np.testing.assert_allclose(full["torque"], fast["torque"], atol=1e-5)
    # OSQP 1.0 prints "Polishing not needed ..." for such QPs even when not verbose; the controller mutes it.
    out, err = capfd.readouterr()
    assert "olish" not in out and "OSQP" not in out and "olish" not in err


def _controller_at(x, target, **kw):
    c = CartesianImpedanceController(**kw)
    ctx = c.CreateDefaultContext()
    c.GetInputPort("arm_state").FixValue(ctx, x)
    c.GetInputPort("attractor").FixValue(ctx, target)
    return c, ctx


def _dynamics(c, x):
    plant = c.plant()
    pc = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(pc, x)
    M = plant.CalcMassMatrix(pc)
    bias = plant.CalcBiasTerm(pc) - plant.CalcGravityGeneralizedForces(pc)
    return M, bias


def _qp_step(x, qdd_wanted, tau_prev=None, **kw):
    """The QP filter alone: a torque tau_imp asking for ``qdd_wanted`` in state x; returns (tau_imp, tau, status, M, bias)."""
    c = CartesianImpedanceController(**kw)
    M, bias = _dynamics(c, x)
    tau_imp = M @ qdd_wanted + bias
    tau, status, _ = c._filter(tau_imp.copy(), M, bias, x, tau_prev)
    return tau_imp, tau, status, M, bias


def test_velocity_limit_through_one_step_dynamics():
    """A joint just below its velocity limit, accelerated further, is held at the limit: v+ = v + h qdd."""
    v = np.zeros(7)
    v[0] = V_LIMIT[0] - 0.01
    x = np.r_[Q0, v]
    qdd = np.zeros(7)
    qdd[0] = 40.0  # would give v+ = v + 0.04 rad/s
    tau_imp, tau, status, M, bias = _qp_step(x, qdd)
    v_next = v + 1e-3 * np.linalg.solve(M, tau - bias)
    assert status == QpStatus.SOLVED
    assert np.all(np.abs(v_next) <= V_LIMIT + 1e-6)
    assert v_next[0] == pytest.approx(V_LIMIT[0], abs=1e-5)  # the closest torque brakes just to the limit
    assert np.all(np.abs(tau) <= TORQUE_LIMIT)


def test_position_limit_through_one_step_dynamics():
    q = Q0.copy()
    q[3] = Q_UPPER[3] - 0.01  # elbow 10 mrad below its upper limit, moving up
    v = np.zeros(7)
    v[3] = 0.4
    x = np.r_[q, v]
    for horizon in (None, 0.02):  # None: the one-step q+ = q + h v+
        T_h = 1e-3 if horizon is None else horizon
        qdd = np.zeros(7)
        qdd[3] = (0.02 / T_h - v[3]) / 1e-3  # asks for q + T_h v+ = limit + 10 mrad
        tau_imp, tau, status, M, bias = _qp_step(x, qdd, position_horizon=horizon, torque_rate_limit=1e3)
        v_next = v + 1e-3 * np.linalg.solve(M, tau - bias)
        assert status in (QpStatus.SOLVED, QpStatus.RELAXED)
        assert q[3] + T_h * v_next[3] <= Q_UPPER[3] + 1e-6
        assert np.all(np.abs(tau) <= TORQUE_LIMIT)


def test_rate_limit_beats_joint_limits_when_they_conflict():
    """Braking needs more torque change than 1 Nm per tick allows: the QP keeps the torque and rate
    limits and relaxes the velocity limit as little as it can (RELAXED)."""
    v = np.zeros(7)
    v[0] = V_LIMIT[0]
    x = np.r_[Q0, v]
    c = CartesianImpedanceController()
    M, bias = _dynamics(c, x)
    tau_prev = bias + M @ np.r_[30.0, np.zeros(6)]  # last tick accelerated joint 1 hard
    tau_imp, tau, status, M, bias = _qp_step(x, np.r_[30.0, np.zeros(6)], tau_prev=tau_prev)
    assert status == QpStatus.RELAXED
    assert np.all(np.abs(tau - tau_prev) <= 1.0 + 1e-9)
    v_next = v + 1e-3 * np.linalg.solve(M, tau - bias)
    v_imp = v + 1e-3 * np.linalg.solve(M, tau_imp - bias)
    assert v_next[0] < v_imp[0]  # it brakes as hard as the rate limit allows


def _one_tick(c, ctx, port="impedance_torque"):
    """Run one forced controller tick in ``ctx`` and read an output port."""
    state = c.AllocateDiscreteVariables()
    c.CalcForcedDiscreteVariableUpdate(ctx, state)
    ctx.SetDiscreteState(state)
    return c.GetOutputPort(port).Eval(ctx)


def test_stiffness_port_changes_gains():
    p0, quat0 = _tcp_pose(Q0)
    target = np.r_[p0 + [0.0, 0.0, 0.01], quat0]
    x = np.r_[Q0, np.zeros(7)]
    soft, ctx_s = _controller_at(x, target, q_nullspace=Q0)
    stiff, ctx_k = _controller_at(x, target, q_nullspace=Q0)
    stiff.GetInputPort("stiffness").FixValue(ctx_k, [2000.0] * 3 + [10.0] * 3)
    at_target, ctx_0 = _controller_at(x, np.r_[p0, quat0], q_nullspace=Q0)
    tau0 = _one_tick(at_target, ctx_0)
    tau_soft = _one_tick(soft, ctx_s)
    tau_stiff = _one_tick(stiff, ctx_k)
    assert np.abs(tau_soft - tau0).max() > 0.1
    np.testing.assert_allclose(tau_stiff - tau0, 10.0 * (tau_soft - tau0), rtol=1e-6, atol=1e-9)
    assert _one_tick(soft, ctx_s, "tcp_pose")[:3] == pytest.approx(p0, abs=1e-9)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"translational_stiffness": -1.0}, "translational_stiffness"),
        ({"rotational_stiffness": float("nan")}, "rotational_stiffness"),
        ({"time_step": 0.0}, "time_step"),
        ({"q_nullspace": np.zeros(6)}, "q_nullspace"),
        ({"position_horizon": 1e-4}, "position_horizon"),
    ],
)
def test_bad_configuration_is_refused(kwargs, match):
    with pytest.raises(ControllerError, match=match):
        CartesianImpedanceController(**kwargs)


def test_bad_stiffness_input_is_refused():
    p0, quat0 = _tcp_pose(Q0)
    c, ctx = _controller_at(np.r_[Q0, np.zeros(7)], np.r_[p0, quat0])
    c.GetInputPort("stiffness").FixValue(ctx, [200.0, -1.0, 200.0, 10.0, 10.0, 10.0])
    with pytest.raises(ControllerError, match="stiffness input"):
        _one_tick(c, ctx)
