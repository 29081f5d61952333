"""Every attractor is checked with inverse kinematics before execution; bad ones are named by index."""
import types

import numpy as np
import pytest

from robot.attractors import AttractorError, AttractorSequence
from robot.ik import UnreachableAttractorError, check_attractors
from robot.panda import Q_HOME, Q_LOWER, Q_UPPER, TCP_FRAME


def _home_pose():
    from pydrake.multibody.plant import MultibodyPlant

    from robot.panda import add_panda

    plant = MultibodyPlant(time_step=0.0)
    add_panda(plant, arm_only=True)
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, Q_HOME)
    X = plant.CalcRelativeTransform(ctx, plant.world_frame(), plant.GetFrameByName(TCP_FRAME))
    return plant, ctx, X.translation().copy(), X.rotation().ToQuaternion().wxyz().copy()


def _sweep(p0, quat0, T=40):
    s = np.linspace(0, 1, T)
    P = p0 + np.column_stack([0.15 * s, 0.25 * np.sin(np.pi * s), -0.1 * s])
    return AttractorSequence(P, np.tile(quat0, (T, 1)), np.full(T, 0.08))


def test_reachable_sequence_returns_joint_solutions_within_limits():
    plant, ctx, p0, quat0 = _home_pose()
    seq = _sweep(p0, quat0)
    Q = check_attractors(seq, position_tolerance=1e-3)
    assert Q.shape == (len(seq), 7)
    assert np.all(Q >= Q_LOWER - 1e-6) and np.all(Q <= Q_UPPER + 1e-6)
    for k in (0, 17, len(seq) - 1):
        plant.SetPositions(ctx, Q[k])
        X = plant.CalcRelativeTransform(ctx, plant.world_frame(), plant.GetFrameByName(TCP_FRAME))
        assert np.all(np.abs(X.translation() - seq.positions[k]) <= 1e-3 + 1e-6)
    # Warm starts keep consecutive solutions close (no jumps between IK branches).
    assert np.abs(np.diff(Q, axis=0)).max() < 0.3


def test_out_of_reach_attractor_is_named_by_index():
    _, _, p0, quat0 = _home_pose()
    seq = _sweep(p0, quat0, T=12)
    P = seq.positions.copy()
    P[7] = [1.4, 0.0, 0.4]  # beyond the Panda's 0.855 m reach
    bad = AttractorSequence(P, seq.quaternions, seq.gripper)
    with pytest.raises(UnreachableAttractorError, match="attractor 7 of 12.*unreachable") as info:
        check_attractors(bad)
    assert info.value.index == 7
    # The message says how far out it is: 1.4 m lies > 0.5 m past the reach.
    far = float(str(info.value).split("the nearest pose the arm reaches is ")[1].split(" mm")[0])
    assert 400 < far < 700


# A carry attractor of a real re-shelving rollout (far carton, high lift): the fully stretched arm
# reaches it only 1.2 deg off in orientation with the position exact.
_EDGE_P = [0.6937, 0.0788, 0.5035]
_EDGE_Q = [-0.0033, 0.9757, 0.2188, -0.0106]


def test_attractor_a_hair_outside_the_workspace_passes_within_the_tracking_tolerance():
    seq = AttractorSequence(np.array([_EDGE_P] * 2), np.array([_EDGE_Q] * 2), np.zeros(2))
    q_seed = [-0.006, 0.748, 0.334, -0.51, -0.234, 1.227, 0.512]
    Q = check_attractors(seq, q_seed=q_seed)  # defaults: 5 mm, 0.05 rad, below the controller's tracking error
    assert Q.shape == (2, 7)
    with pytest.raises(UnreachableAttractorError, match="attractor 0 of 2") as info:
        check_attractors(seq, q_seed=q_seed, position_tolerance=1e-3, orientation_tolerance=0.01)
    assert "nearest pose the arm reaches" in str(info.value)


def test_nan_attractor_is_refused_before_any_check():
    _, _, p0, quat0 = _home_pose()
    P = np.tile(p0, (3, 1))
    P[1, 2] = np.nan
    with pytest.raises(AttractorError, match="positions of attractor 1 is not finite"):
        check_attractors(AttractorSequence(P, np.tile(quat0, (3, 1)), np.full(3, 0.08)))
    with pytest.raises(AttractorError, match="needs an AttractorSequence"):
        check_attractors(P)


def _scene():
    """The Panda on a table top (z = 0 at its base), a free carton standing on the table."""
    from pydrake.all import (
        AddMultibodyPlantSceneGraph,
        Box,
        CoulombFriction,
        DiagramBuilder,
        RigidTransform,
        SpatialInertia,
    )

    from robot.panda import add_panda

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    panda = add_panda(plant)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.4, 0, -0.02]), Box(1.2, 1.2, 0.04), "table", CoulombFriction(0.5, 0.5))
    carton = plant.AddRigidBody("carton", plant.AddModelInstance("carton"), SpatialInertia.SolidBoxWithMass(0.5, 0.07, 0.07, 0.2))
    plant.RegisterCollisionGeometry(carton, RigidTransform(), Box(0.07, 0.07, 0.2), "carton", CoulombFriction(0.5, 0.5))
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(context)
    plant.SetPositions(pc, panda, np.r_[Q_HOME, 0.04, 0.04])
    plant.SetFreeBodyPose(pc, carton, RigidTransform([0.5, 0.0, 0.1]))
    return types.SimpleNamespace(diagram=diagram, plant=plant, panda=panda, context=context), pc


def test_attractor_inside_the_table_is_refused_with_a_scene():
    scene, pc = _scene()
    _, _, p0, quat0 = _home_pose()
    P = np.array([p0, [0.5, 0.25, 0.15], [0.5, 0.25, 0.005]])  # the last has the fingertips in the table
    seq = AttractorSequence(P, np.tile(quat0, (3, 1)), np.full(3, 0.08))
    q_before = scene.plant.GetPositions(pc).copy()
    with pytest.raises(UnreachableAttractorError, match="attractor 2 of 3.*table") as info:
        check_attractors(seq, scene)
    assert info.value.index == 2
    # Without the scene the same attractor is reachable: the clearance is what refused it.
    check_attractors(seq)
    # The scene's context is not changed by the check.
    np.testing.assert_array_equal(scene.plant.GetPositions(pc), q_before)


def test_grasping_the_carton_is_not_a_collision():
    """The fingers around the free carton are allowed (only static geometry is an obstacle)."""
    scene, _ = _scene()
    _, _, p0, quat0 = _home_pose()
    P = np.array([[0.5, 0.0, 0.25], [0.5, 0.0, 0.1]])  # TCP at the carton's centre
    seq = AttractorSequence(P, np.tile(quat0, (2, 1)), np.array([0.08, 0.0]))
    Q = check_attractors(scene, seq)  # (scene, sequence) order is accepted too
    assert Q.shape == (2, 7)
