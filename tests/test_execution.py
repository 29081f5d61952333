"""execute(), its log, placement judgement, and the scripted attractors."""

import math

import numpy as np
import pytest

from robot import scenario as sc
from robot.attractors import AttractorError, AttractorSequence, GRIPPER_OPEN
from robot.execution import ExecutionError, ExecutionLog, evaluate_placement, execute
from robot.ik import UnreachableAttractorError
from robot.scripted import ScriptError, ScriptVariation, grasp_yaw, scripted_attractors, top_down_quaternion
from robot.station import build_station
from skills import Frame


@pytest.fixture(scope="module")
def scenario():
    return sc.load_scenario()


# ----------------------------------------------------------------------------- scripted attractors (no simulation)
def _plan(config_seed=3, **kw):
    s = sc.load_scenario()
    c = sc.sample_configuration(config_seed, s)
    _, carton, goal = sc.configuration_frames(s, c)
    return scripted_attractors([0.307, 0.0, 0.487], [0.0, 1.0, 0.0, 0.0], carton, goal, **kw), carton, goal


def test_script_phases_and_gripper():
    plan, carton, goal = _plan()
    names = [p[0] for p in plan.phases]
    assert names == ["approach", "descend", "grasp", "lift", "carry", "place", "release", "retreat"]
    seq = plan.sequence
    assert plan.phases[-1][2] == len(seq)
    closed = seq.gripper < 0.02
    grasp_start = dict((n, a) for n, a, _ in plan.phases)["grasp"]
    release_start = dict((n, a) for n, a, _ in plan.phases)["release"]
    assert not closed[:grasp_start].any() and closed[grasp_start:release_start].all() and not closed[release_start:].any()
    # Grasp at the carton, place above the goal by the carton's height less the grasp depth.
    p_grasp = seq.positions[grasp_start]
    assert np.allclose(p_grasp[:2], carton.origin[:2]) and p_grasp[2] == pytest.approx(0.2 - 0.03)
    p_place = seq.positions[release_start]
    assert np.allclose(p_place[:2], goal.origin[:2])
    assert p_place[2] == pytest.approx(goal.origin[2] + 0.2 - 0.03 - 0.005)
    # The fingers close along a face normal of the carton: hand yaw = carton yaw mod 90 deg.
    yaw_c = math.atan2(carton.rotation[1, 0], carton.rotation[0, 0])
    assert math.remainder(plan.grasp_yaw - yaw_c, math.pi / 2) == pytest.approx(0.0, abs=1e-9)
    # Successive attractors never jump more than the controller's 5 cm clip.
    assert np.max(np.linalg.norm(np.diff(seq.positions, axis=0), axis=1)) < 0.05


def test_variation_is_seeded_and_changes_the_plan():
    a, b = ScriptVariation.sample(1), ScriptVariation.sample(1)
    assert a == b and a != ScriptVariation.sample(2)
    p1, _, _ = _plan(variation=a)
    p2, _, _ = _plan(variation=ScriptVariation.sample(2))
    assert len(p1.sequence) != len(p2.sequence) or not np.allclose(p1.sequence.positions, p2.sequence.positions)
    p3, _, _ = _plan(seed=1)
    assert np.array_equal(p3.sequence.positions, p1.sequence.positions)


def test_script_rejects_bad_input():
    with pytest.raises(ScriptError, match="speed"):
        ScriptVariation(speed=5.0)
    with pytest.raises(ScriptError, match="either variation or seed"):
        _plan(variation=ScriptVariation(), seed=1)
    with pytest.raises(ScriptError, match="3-D skills.Frame"):
        scripted_attractors([0, 0, 0.5], [0, 1, 0, 0], Frame.identity(2), Frame.identity(3))
    with pytest.raises(ScriptError, match="finite"):
        scripted_attractors([0, np.nan, 0.5], [0, 1, 0, 0], Frame.identity(3), Frame.identity(3))


def test_grasp_yaw_and_quaternion():
    assert grasp_yaw(math.radians(40), 0.0) == pytest.approx(math.radians(40))
    assert grasp_yaw(math.radians(50), 0.0) == pytest.approx(math.radians(-40))
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RotationMatrix

    R = RotationMatrix(Quaternion(top_down_quaternion(0.3))).matrix()
    assert np.allclose(R[:, 2], [0, 0, -1]) and math.atan2(R[1, 0], R[0, 0]) == pytest.approx(0.3)


# ----------------------------------------------------------------------------- execute and its log
def test_log_fields_and_settling(scenario, tmp_path):
    st = build_station(scenario, sc.sample_configuration(2, scenario))
    p, q = st.tcp_pose()
    seq = AttractorSequence.hold(p + [0.0, 0.0, 0.01], q, GRIPPER_OPEN, n=6)
    log = execute(st, seq, log_rate=50.0, timeout=3.0)
    n = len(log)
    assert n >= 15
    for name, shape in (("q", (n, 7)), ("v", (n, 7)), ("fingers", (n, 2)), ("tcp_position", (n, 3)),
                        ("tcp_quaternion", (n, 4)), ("torque", (n, 7)), ("qp_status", (n,)),
                        ("attractor_index", (n,)), ("attractor_position", (n, 3)), ("carton_position", (n, 3)),
                        ("carton_quaternion", (n, 4)), ("gripper_width", (n,))):
        assert getattr(log, name).shape == shape, name
    assert np.allclose(np.diff(log.times), 0.02)
    assert log.settled and not log.timed_out
    assert log.sim_time == pytest.approx(log.times[-1] - log.times[0])
    assert np.linalg.norm(log.tcp_position[-1] - seq.positions[-1]) < 0.005
    assert log.attractor_index[-1] == len(seq) - 1
    back = ExecutionLog.load(log.save(tmp_path / "log.npz"))
    assert np.array_equal(back.q, log.q) and back.settled == log.settled
    # The carton is on the table, not on the goal: no success.
    r = evaluate_placement(st)
    assert not r.success and not r.on_board and r.upright and r.position_error > 0.2
    with pytest.raises(ExecutionError, match="position_tol"):
        evaluate_placement(st, position_tol=-1)


def test_timeout_is_reported(scenario):
    st = build_station(scenario, sc.sample_configuration(2, scenario))
    p, q = st.tcp_pose()
    log = execute(st, AttractorSequence.hold(p + [0.04, 0.0, 0.0], q, GRIPPER_OPEN, n=2), timeout=0.2)
    assert log.timed_out and not log.settled
    assert log.sim_time == pytest.approx(0.2)


def test_bad_attractors_fail_before_execution(scenario):
    st = build_station(scenario, sc.sample_configuration(2, scenario))
    p, q = st.tcp_pose()
    with pytest.raises(AttractorError, match="not finite"):
        AttractorSequence.hold([np.nan, 0, 0.4], q, GRIPPER_OPEN)
    far = np.vstack([p, p, [2.0, 0.0, 0.4]])
    seq = AttractorSequence(far, np.tile(q, (3, 1)), np.full(3, GRIPPER_OPEN))
    with pytest.raises(UnreachableAttractorError) as err:
        execute(st, seq)
    assert err.value.index == 2
    assert st.time == 0.0  # nothing was simulated
    with pytest.raises(ExecutionError, match="settle_tol"):
        execute(st, AttractorSequence.hold(p, q, GRIPPER_OPEN), settle_tol=0.0)
    with pytest.raises(AttractorError, match="AttractorSequence"):
        execute(st, far)


@pytest.mark.slow
def test_grasp_lift_hold_keeps_the_carton(scenario):
    """Grasp, lift to carrying height, hold 2 s: the carton moves with the hand (slip < 5 mm)."""
    st = build_station(scenario, sc.sample_configuration(6, scenario))
    _, carton, goal = st.task_frames()
    p, q = st.tcp_pose()
    plan = scripted_attractors(p, q, carton, goal)
    end = dict((n, b) for n, _, b in plan.phases)["lift"]
    s = plan.sequence
    hold = 40  # 2 s at 20 Hz
    seq = AttractorSequence(np.vstack([s.positions[:end], np.tile(s.positions[end - 1], (hold, 1))]),
                            np.vstack([s.quaternions[:end], np.tile(s.quaternions[end - 1], (hold, 1))]),
                            np.concatenate([s.gripper[:end], np.full(hold, s.gripper[end - 1])]))
    log = execute(st, seq, check=False)
    lifted = log.attractor_index >= end - 1
    # Carton position in the hand's frame, from the end of the lift to the end of the hold.
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RotationMatrix

    rel = np.array([RotationMatrix(Quaternion(qt)).matrix().T @ (pc - pt) for qt, pc, pt in
                    zip(log.tcp_quaternion[lifted], log.carton_position[lifted], log.tcp_position[lifted])])
    assert log.carton_position[-1][2] > 0.25  # off the table
    slip = np.max(np.linalg.norm(rel - rel[0], axis=1))
    assert slip < 0.005, f"the carton slipped {1000 * slip:.1f} mm in the hand"
    assert 0.066 < log.gripper_width[-1] < 0.072  # closed on the 6.8 cm carton (pads protrude 1 mm each)
