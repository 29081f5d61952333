"""The simulated re-shelving station: plant, scene, Panda, impedance controller, gripper, attractors.

`build_station` assembles one diagram for one configuration (the goal's weld
and the carton's start pose are part of the plant, so a new configuration is a
new station):

    AttractorPlayer --attractor--> CartesianImpedanceController --torque--> MultibodyPlant (SAP, 1 ms)
          |  \\--stiffness/payload_mass--^                                  ^   | state
          +--gripper--> gripper_command (width -> finger desired state) ----+   SceneGraph --> cameras, Meshcat
          ^                                  (the fingers: the plant's own PD actuation)
          +-- `Station.load_attractors(sequence)` swaps the streamed sequence

The station owns a Simulator and its root context, so perception can render
from the same state that `robot.execution.execute` later advances.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from robot.attractors import GRIPPER_OPEN, AttractorError, AttractorSequence, AttractorSource
from robot.controller import CartesianImpedanceController, connect_panda_control, impedance_gains
from robot.gripper import PandaGripper
from robot.panda import FINGER_UPPER, TCP_FRAME, add_panda
from robot.scenario import GOAL_BODY, Configuration, Scenario, add_scene, configured_directives, task_frames

__all__ = ["StationError", "AttractorPlayer", "Station", "build_station"]


class StationError(ValueError):
    """The station was asked for something it cannot build or do."""


class AttractorPlayer:
    """Streams whichever attractor sequence is loaded; swap it with `load` between executions.

    The stream is a C++ ``TrajectorySource`` of a zero-order-hold trajectory (no Python
    call per 1 ms tick) whose 15 rows are split into the output ports of `ports`:
    ``attractor`` (7: p_WT, quaternion w x y z), ``gripper`` (1: width, m), ``stiffness``
    (6: Cartesian gains, N/m and Nm/rad) and ``payload_mass`` (1: kg held). While the
    gripper is commanded closed (width below ``closed_below``) the stiffness is
    ``carry_gains`` and the payload ``carry_mass``. The bookkeeping (which attractor is
    current, when the sequence is done) is `robot.attractors.AttractorSource`'s, with the
    same zero-order hold: `source`.
    """

    SIZES = {"attractor": 7, "gripper": 1, "stiffness": 6, "payload_mass": 1}

    def __init__(self, builder, initial: AttractorSequence, free_gains, carry_gains, carry_mass: float,
                 closed_below: float = 0.02):
        from pydrake.systems.primitives import Demultiplexer, TrajectorySource

        self._free = np.asarray(free_gains, float)
        self._carry = np.asarray(carry_gains, float)
        self._carry_mass = float(carry_mass)
        self._closed_below = float(closed_below)
        self._source = AttractorSource(initial)
        self.initial = initial
        self.trajectory_source = builder.AddNamedSystem(
            "attractor_stream", TrajectorySource(self._trajectory(initial, 0.0), 0, True))
        demux = builder.AddNamedSystem("attractor_split", Demultiplexer(list(self.SIZES.values())))
        builder.Connect(self.trajectory_source.get_output_port(), demux.get_input_port())
        self.ports = {name: demux.get_output_port(i) for i, name in enumerate(self.SIZES)}

    @property
    def source(self) -> AttractorSource:
        return self._source

    def GetOutputPort(self, name):
        return self.ports[name]

    def _trajectory(self, sequence: AttractorSequence, start_time: float):
        from pydrake.trajectories import PiecewisePolynomial

        T = len(sequence)
        closed = sequence.gripper < self._closed_below
        rows = np.empty((15, T + 1))
        rows[0:3, :T] = sequence.positions.T
        rows[3:7, :T] = sequence.quaternions.T
        rows[7, :T] = sequence.gripper
        rows[8:14, :T] = np.where(closed[None, :], self._carry[:, None], self._free[:, None])
        rows[14, :T] = np.where(closed, self._carry_mass, 0.0)
        rows[:, T] = rows[:, T - 1]  # the last attractor is held
        breaks = start_time + np.arange(T + 1) / sequence.rate_hz
        return PiecewisePolynomial.ZeroOrderHold(breaks, rows)

    def load(self, sequence: AttractorSequence, start_time: float) -> AttractorSource:
        source = AttractorSource(sequence, start_time)  # validates
        self.trajectory_source.UpdateTrajectory(self._trajectory(sequence, float(start_time)))
        self._source = source
        return source


@dataclass
class Station:
    """One built station. Attributes are the Drake objects; methods read the current state.

    ``context`` is the simulator's root context; the ``*_now`` helpers read from it.
    """

    diagram: object
    plant: object
    scene_graph: object
    controller: CartesianImpedanceController
    gripper: PandaGripper
    player: AttractorPlayer
    simulator: Simulator
    scenario: Scenario
    configuration: Configuration | None
    panda: object  # ModelInstanceIndex
    camera_names: list = field(default_factory=list)
    meshcat: object = None
    visualizer: object = None
    goal_slide: object = None  # the goal's locked PlanarJoint on its board (x, y, yaw)

    def reset(self, configuration: Configuration) -> None:
        """Start over at time 0 in ``configuration``: the arm at q0, fingers open, carton and goal placed.

        Every state and parameter returns to its default (the controller is initialised again), so
        a reset station gives the same episode as one built for ``configuration``.
        """
        if not isinstance(configuration, Configuration):
            raise StationError(f"reset needs a robot.scenario.Configuration, got {type(configuration).__name__}")
        context = self.simulator.get_mutable_context()
        context.SetTime(0.0)
        self.diagram.SetDefaultContext(context)
        self.place(configuration)
        self.player.load(self.player.initial, 0.0)
        self.simulator.Initialize()

    def place(self, configuration: Configuration) -> None:
        """Put the object and the goal marker where ``configuration`` says, in the current state
        (nothing else changes; `reset` also starts the episode over)."""
        from pydrake.math import RollPitchYaw

        pc = self.plant.GetMyMutableContextFromRoot(self.context)
        X_WC = RigidTransform(RollPitchYaw(0.0, 0.0, configuration.carton_yaw),
                              self.scenario.object.resting_position(configuration))
        self.plant.SetFreeBodyPose(pc, self.carton_body, X_WC)
        x, y, yaw = configuration.goal_on_board(self.scenario)
        self.goal_slide.set_translation(pc, [x, y])
        self.goal_slide.set_rotation(pc, yaw)
        self.goal_slide.Lock(pc)
        self.configuration = configuration

    # ----------------------------------------------------------- contexts
    @property
    def context(self):
        return self.simulator.get_mutable_context()

    @property
    def time(self) -> float:
        return self.context.get_time()

    def plant_context(self, root=None):
        return self.plant.GetMyContextFromRoot(root if root is not None else self.context)

    def controller_context(self, root=None):
        return self.controller.GetMyContextFromRoot(root if root is not None else self.context)

    # ----------------------------------------------------------- state read-outs
    def arm_state(self, root=None) -> np.ndarray:
        """(14,) q, v of panda_joint1..7."""
        pc = self.plant_context(root)
        q = self.plant.GetPositions(pc, self.panda)
        v = self.plant.GetVelocities(pc, self.panda)
        return np.concatenate([q[:7], v[:7]])

    def finger_positions(self, root=None) -> np.ndarray:
        return self.plant.GetPositions(self.plant_context(root), self.panda)[7:9].copy()

    def gripper_width(self, root=None) -> float:
        return float(self.finger_positions(root).sum())

    def X_WT(self, root=None) -> RigidTransform:
        """Pose of the TCP ``panda_hand_tcp`` in the world."""
        return self.plant.CalcRelativeTransform(self.plant_context(root), self.plant.world_frame(),
                                                self.plant.GetFrameByName(TCP_FRAME, self.panda))

    def tcp_pose(self, root=None) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and quaternion (4, w x y z) in the world."""
        X = self.X_WT(root)
        return X.translation().copy(), X.rotation().ToQuaternion().wxyz()

    def X_WC(self, root=None) -> RigidTransform:
        """Pose of the carton (its centre) in the world."""
        return self.plant.EvalBodyPoseInWorld(self.plant_context(root), self.carton_body)

    def X_WGoal(self, root=None) -> RigidTransform:
        return self.plant.EvalBodyPoseInWorld(self.plant_context(root), self.plant.GetBodyByName(GOAL_BODY))

    @property
    def carton_body(self):
        """The body of the scenario's object (`Scenario.object`; the milk carton by default)."""
        obj = self.scenario.object
        return self.plant.GetBodyByName(obj.body, self.plant.GetModelInstanceByName(obj.model))

    def task_frames(self, root=None):
        """Ground-truth ``[base, carton, goal]`` `skills.Frame`s (see `robot.scenario.task_frames`)."""
        return task_frames(self.plant, self.plant_context(root), object_spec=self.scenario.object)

    # ----------------------------------------------------------- attractors
    def load_attractors(self, sequence: AttractorSequence, start_time: float | None = None) -> AttractorSource:
        """Stream ``sequence`` from ``start_time`` (default: now)."""
        if not isinstance(sequence, AttractorSequence):
            raise AttractorError(f"load_attractors needs an AttractorSequence, got {type(sequence).__name__}")
        return self.player.load(sequence, self.time if start_time is None else start_time)

    def hold_current_pose(self, gripper: float | None = None) -> AttractorSource:
        """Stream one attractor at the TCP's current pose (gripper as now unless given)."""
        p, q = self.tcp_pose()
        g = self.player.source.sequence.gripper[-1] if gripper is None else gripper
        return self.load_attractors(AttractorSequence.hold(p, q, g))

    def camera_image_port(self, camera: str, kind: str = "color_image"):
        """An exported image output port of camera ``camera`` (kind: color_image, depth_image_32f, label_image)."""
        name = f"{camera}.{kind}"
        if not self.diagram.HasOutputPort(name):
            raise StationError(f"the station has no output port {name!r}; cameras: {self.camera_names}")
        return self.diagram.GetOutputPort(name)


VISUAL_ROLES = ("light", "illustration", "proximity")


def _without_goal_weld(directives):
    """The directives without the goal's weld, and that weld (a station slides the goal instead)."""
    from robot.scenario import GOAL_CHILD

    welds = [d for d in directives if d.add_weld is not None and d.add_weld.child == GOAL_CHILD]
    if len(welds) != 1:
        raise StationError(f"the scenario must weld '{GOAL_CHILD}' exactly once, found {len(welds)} welds")
    return [d for d in directives if d is not welds[0]], welds[0].add_weld


def _light_robot_illustration(plant, scene_graph, model) -> None:
    """Show ``model``'s collision hulls, in its visuals' colours, in place of its visual meshes.

    Only the illustration role changes (what Meshcat draws); the cameras still render the visuals.
    """
    from pydrake.geometry import IllustrationProperties, Rgba, Role

    inspector = scene_graph.model_inspector()
    source = plant.get_source_id()
    for index in plant.GetBodyIndices(model):
        body = plant.get_body(index)
        rgba = Rgba(0.92, 0.92, 0.92, 1.0)
        for gid in plant.GetVisualGeometriesForBody(body):
            props = inspector.GetIllustrationProperties(gid)
            if props is not None and props.HasProperty("phong", "diffuse"):
                rgba = props.GetProperty("phong", "diffuse")
            scene_graph.RemoveRole(source, gid, Role.kIllustration)
        for gid in plant.GetCollisionGeometriesForBody(body):
            props = IllustrationProperties()
            props.AddProperty("phong", "diffuse", rgba)
            scene_graph.AssignRole(source, gid, props)


def _add_goal_slide(plant, weld):
    """The goal on a locked planar joint in its board's surface frame, where ``weld`` would put it.

    The goal marker is visual only; the joint lets `Station.reset` move it (x, y, yaw) without a rebuild.
    """
    from pydrake.math import RollPitchYaw
    from pydrake.multibody.tree import FixedOffsetFrame, PlanarJoint

    X_PC = weld.X_PC.GetDeterministicValue()
    p = X_PC.translation()

    def scoped(name):
        model, local = name.split("::")
        return local, plant.GetModelInstanceByName(model)

    parent = plant.GetFrameByName(*scoped(weld.parent)) if "::" in weld.parent else plant.world_frame()
    child = plant.GetBodyByName(*scoped(weld.child))
    # the joint's plane is the board surface's x-y plane, raised by the weld's height above it
    F = plant.AddFrame(FixedOffsetFrame("goal_slide_origin", parent, RigidTransform([0.0, 0.0, float(p[2])])))
    joint = plant.AddJoint(PlanarJoint("goal_slide", F, child.body_frame()))
    joint.set_default_translation([float(p[0]), float(p[1])])
    joint.set_default_rotation(float(RollPitchYaw(X_PC.rotation()).yaw_angle()))
    return joint


def _apply_cameras(builder, plant, scene_graph, configs) -> list[str]:
    from pydrake.systems.lcm import ApplyLcmBusConfig
    from pydrake.systems.sensors import ApplyCameraConfig

    if not configs:
        return []
    # A bus mapped to None publishes nothing: no LCM traffic leaves the process.
    buses = ApplyLcmBusConfig(lcm_buses={"default": None}, builder=builder)
    names = []
    for config in configs:
        if config.name in names:
            raise StationError(f"two cameras are named {config.name!r}; camera names must be unique")
        try:
            ApplyCameraConfig(config=config, builder=builder, lcm_buses=buses, plant=plant, scene_graph=scene_graph)
        except RuntimeError as e:
            raise StationError(f"camera {config.name!r} could not be added: {e}") from e
        names.append(config.name)
    return names


def build_station(scenario: Scenario, configuration: Configuration | None = None, *, meshcat=None,
                  camera_configs=(), extra_directives=(), stiffness: float = 500.0,
                  rotational_stiffness: float = 30.0, carry_stiffness: float | None = None,
                  carry_payload_mass: float | None = None, grasp_force: float = 50.0,
                  visual_role: str = "light", visual_rate: float = 30.0, use_qp: bool = True, controller_kwargs=None) -> Station:
    """Build the station for ``configuration`` (None: the directives' default carton and goal).

    Args:
        scenario: the `Scenario` (directives, plant config, cameras, q0).
        configuration: where the carton starts and where the goal lies.
        meshcat: a Drake Meshcat to visualise in (see `robot.visualization`), or None.
        camera_configs: extra Drake ``CameraConfig``s (e.g. perception's), added after the
            scenario's own ``cameras``; each camera's images are exported as
            ``<name>.color_image``, ``<name>.depth_image_32f``, ``<name>.label_image``.
        extra_directives: extra model directives (e.g. tag decals) processed with the scene's.
        stiffness, rotational_stiffness: the impedance gains (N/m, Nm/rad). The defaults,
            500 and 30, are stiffer than franka_ros' 200 and 10 (the controller's defaults,
            selectable here): the carton leaves 5 mm per side between the open fingers, and
            at 200/10 the hand lags up to 1 cm while it descends onto the carton.
        carry_stiffness: translational gain while the gripper is commanded closed (default: ``stiffness``).
        carry_payload_mass: kg gravity-compensated at the TCP while the gripper is commanded
            closed, as a Franka's configured load (None: the mass of the scenario's object,
            `Scenario.object`); 0 disables it.
        grasp_force: N each finger presses with.
        visual_role: what Meshcat shows: "light" (the scene's own colours and tag textures, the
            Panda as its coloured collision hulls: a few MB per recording), "illustration" (every
            visual mesh, the Panda's ~30 MB) or "proximity" (collision geometry, all one colour).
        visual_rate: Meshcat publishes per simulated second (and frames per second of a recording).
        use_qp: False bypasses the controller's QP (torque box only), for comparison.
        controller_kwargs: further keyword arguments of `CartesianImpedanceController`.
    """
    if visual_role not in VISUAL_ROLES:
        raise StationError(f"visual_role must be one of {', '.join(map(repr, VISUAL_ROLES))}, got {visual_role!r}")
    for name, val in (("stiffness", stiffness), ("rotational_stiffness", rotational_stiffness)):
        if not (math.isfinite(val) and val > 0):
            raise StationError(f"{name} must be a finite number > 0, got {val}")
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    directives = configured_directives(scenario, configuration, extra=extra_directives)
    directives, goal_weld = _without_goal_weld(directives)
    parser = add_scene(plant, directives)
    goal_slide = _add_goal_slide(plant, goal_weld)
    panda = add_panda(plant, parser)
    gripper = PandaGripper(grasp_force=grasp_force)
    gripper.configure(plant, panda)
    plant.Finalize()
    if meshcat is not None and visual_role == "light":
        _light_robot_illustration(plant, scene_graph, panda)

    q0 = np.asarray(scenario.q0, dtype=float)
    plant.SetDefaultPositions(panda, np.concatenate([q0, [FINGER_UPPER, FINGER_UPPER]]))

    X_WB = plant.CalcRelativeTransform(plant.CreateDefaultContext(), plant.world_frame(),
                                       plant.GetFrameByName("panda_link0", panda))
    kwargs = dict(controller_kwargs or {})
    kwargs.setdefault("q_nullspace", q0)
    controller = builder.AddNamedSystem("impedance_controller", CartesianImpedanceController(
        X_WB=X_WB, translational_stiffness=stiffness, rotational_stiffness=rotational_stiffness,
        time_step=scenario.plant_config.time_step, use_qp=use_qp, **kwargs))

    # Until a sequence is loaded, hold the TCP where q0 puts it.
    ctx = controller.plant().CreateDefaultContext()
    controller.plant().SetPositions(ctx, q0)
    X_WT0 = controller.plant().CalcRelativeTransform(ctx, controller.plant().world_frame(),
                                                     controller.plant().GetFrameByName(TCP_FRAME))
    initial = AttractorSequence.hold(X_WT0.translation(), X_WT0.rotation().ToQuaternion().wxyz(), GRIPPER_OPEN)
    free = impedance_gains(stiffness, rotational_stiffness)
    carry = impedance_gains(carry_stiffness if carry_stiffness is not None else stiffness, rotational_stiffness)
    if carry_payload_mass is None:
        carry_payload_mass = scenario.object.mass
    player = AttractorPlayer(builder, initial, free, carry, float(carry_payload_mass))
    connect_panda_control(builder, plant, panda, controller, gripper, attractor_source=player)
    builder.Connect(player.GetOutputPort("stiffness"), controller.GetInputPort("stiffness"))
    builder.Connect(player.GetOutputPort("payload_mass"), controller.GetInputPort("payload_mass"))

    named = []
    for key, config in scenario.cameras.items():
        config = copy.copy(config)
        config.name = key  # as in the manipulation course, the scenario's key names the camera
        named.append(config)
    cameras = _apply_cameras(builder, plant, scene_graph, [*named, *camera_configs])

    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role

        params = MeshcatVisualizerParams()
        params.role = Role.kProximity if visual_role == "proximity" else Role.kIllustration
        params.prefix = "scene"
        params.publish_period = 1.0 / visual_rate
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
        from robot.visualization import frame_workspace

        frame_workspace(meshcat)

    # Exported ports, for whoever wires the station into a larger diagram.
    builder.ExportOutput(plant.get_state_output_port(panda), "panda_state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    for port in ("torque", "qp_status", "diagnostics", "tcp_pose"):
        builder.ExportOutput(controller.GetOutputPort(port), port)
    builder.ExportOutput(gripper.GetOutputPort("width"), "gripper_width")
    for name in cameras:
        sensor = builder.GetSubsystemByName(f"rgbd_sensor_{name}")
        for kind in ("color_image", "depth_image_32f", "label_image"):
            builder.ExportOutput(sensor.GetOutputPort(kind), f"{name}.{kind}")

    diagram = builder.Build()
    diagram.set_name("reshelving_station")
    simulator = Simulator(diagram)
    goal_slide.Lock(plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()))
    simulator.Initialize()
    return Station(diagram=diagram, plant=plant, scene_graph=scene_graph, controller=controller, gripper=gripper,
                   player=player, simulator=simulator, scenario=scenario, configuration=configuration, panda=panda,
                   camera_names=cameras, meshcat=meshcat, visualizer=visualizer, goal_slide=goal_slide)
