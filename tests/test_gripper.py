"""The fingers close on an object with the limited force, and open again."""
import numpy as np
import pytest

from robot.gripper import GripperError, PandaGripper


def _squeeze(grasp_force, width_cmd=0.0, seconds=0.6, fingers0=(0.04, 0.04), block=True):
    from pydrake.all import (
        AddMultibodyPlantSceneGraph,
        Box,
        CoulombFriction,
        DiagramBuilder,
        RigidTransform,
        Simulator,
        ConstantVectorSource,
    )

    from robot.attractors import AttractorSequence, AttractorSource
    from robot.controller import CartesianImpedanceController, connect_panda_control
    from robot.panda import Q_HOME, TCP_FRAME, add_panda

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    panda = add_panda(plant)
    gripper = PandaGripper(grasp_force=grasp_force)
    gripper.configure(plant, panda)
    # Where the TCP is at home: a 5 cm block fixed in the world there, between the open fingers.
    probe = plant.__class__(time_step=1e-3)
    add_panda(probe)
    probe.Finalize()
    pc = probe.CreateDefaultContext()
    probe.SetPositions(pc, np.r_[Q_HOME, 0.04, 0.04])
    X_WT = probe.CalcRelativeTransform(pc, probe.world_frame(), probe.GetFrameByName(TCP_FRAME))
    if block:
        plant.RegisterCollisionGeometry(plant.world_body(), X_WT, Box(0.02, 0.05, 0.02), "block", CoulombFriction(0.8, 0.8))
    plant.Finalize()
    quat = X_WT.rotation().ToQuaternion().wxyz()
    seq = AttractorSequence.hold(X_WT.translation(), quat, width_cmd)
    source = builder.AddSystem(AttractorSource(seq))
    controller = builder.AddSystem(CartesianImpedanceController())
    connect_panda_control(builder, plant, panda, controller, gripper, source)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(context)
    plant.SetPositions(plant_context, panda, np.r_[Q_HOME, fingers0])
    Simulator(diagram, context).AdvanceTo(seconds)
    contacts = plant.get_contact_results_output_port().Eval(plant_context)
    per_finger = {}
    for k in range(contacts.num_point_pair_contacts()):
        info = contacts.point_pair_contact_info(k)
        body = plant.get_body(info.bodyA_index()) if info.bodyA_index() != plant.world_body().index() else plant.get_body(info.bodyB_index())
        per_finger[body.name()] = per_finger.get(body.name(), 0.0) + abs(info.contact_force()[1])
    width = float(plant.GetPositions(plant_context, panda)[7:].sum())
    return per_finger, width, plant.GetPositions(plant_context, panda)[7:]


@pytest.mark.parametrize("grasp_force", [40.0, 50.0])
def test_fingers_squeeze_with_the_limited_force(grasp_force):
    per_finger, width, _ = _squeeze(grasp_force)
    assert set(per_finger) == {"panda_leftfinger", "panda_rightfinger"}
    for name, f in per_finger.items():
        assert f == pytest.approx(grasp_force, rel=0.1), (name, f)
    # The fingers rest on the 5 cm block (pads protrude 1 mm, contact penetration is small).
    assert 0.050 < width < 0.0525  # the pads protrude 1 mm from each fingertip


def test_gripper_opens_to_the_commanded_width():
    per_finger, width, _ = _squeeze(50.0, width_cmd=0.075)
    assert per_finger == {}
    assert width == pytest.approx(0.075, abs=1e-3)


def test_fingers_meet_symmetrically_from_an_uneven_start():
    _, width, q = _squeeze(50.0, width_cmd=0.03, seconds=0.5, fingers0=(0.038, 0.004), block=False)
    assert width == pytest.approx(0.03, abs=1e-3)
    assert q[0] == pytest.approx(q[1], abs=5e-4)


@pytest.mark.parametrize("bad", [0.0, -5.0, float("nan"), 150.0])
def test_bad_grasp_force_is_refused(bad):
    with pytest.raises(GripperError, match="grasp_force"):
        PandaGripper(grasp_force=bad)


def test_bad_width_command_is_refused():
    from robot.attractors import AttractorError, AttractorSequence

    with pytest.raises(AttractorError, match="width in"):
        AttractorSequence.hold([0.5, 0.0, 0.4], [1.0, 0.0, 0.0, 0.0], 0.2)


def test_configure_after_finalize_is_refused():
    from pydrake.multibody.plant import MultibodyPlant

    from robot.panda import add_panda

    plant = MultibodyPlant(time_step=1e-3)
    panda = add_panda(plant)
    plant.Finalize()
    with pytest.raises(GripperError, match="before plant.Finalize"):
        PandaGripper().configure(plant, panda)


def test_ports_before_connect_are_refused():
    with pytest.raises(GripperError, match="connect"):
        PandaGripper().GetOutputPort("width")
