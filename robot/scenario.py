"""The re-shelving scene as data: a `Scenario` loaded from YAML, sampled `Configuration`s.

As in Drake's manipulation course, a scene is a dataclass read with
``yaml_load_typed``: model directives (``models/scene/reshelving.dmd.yaml``),
the plant's configuration, cameras, and the region the sampler draws from.
A `Configuration` (carton position and yaw on the table, goal position along
the top shelf board) changes the data, not the code: `configured_directives`
rewrites the carton's default pose and the goal marker's weld, and
`robot.station.build_station` builds whatever directives it is given.

Coordinates: the world frame is the Panda's base frame (``panda_link0``
stands at the origin on the table top, z up), so the task's global frame
(frame 0 of TPGP) is the identity.

    scenario = load_scenario()                      # models/scenarios/default.yaml
    scenario = load_scenario("cereal_box")          # a shipped scenario by name (shipped_scenarios())
    config = sample_configuration(seed=3, scenario=scenario)
    frames = configuration_frames(scenario, config) # [base, carton, goal] as skills.Frame

The object the robot re-shelves is `Scenario.object` (an `ObjectSpec`: its model, shape, size
and mass); the skill's frame of it keeps the name "carton" whatever it is.
"""

import copy
import dataclasses
import math
import pathlib
from dataclasses import dataclass, field

import numpy as np

import models
from pydrake.multibody.parsing import ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from perception.faults import CameraFaults

__all__ = [
    "ScenarioError",
    "CARTON_SIZE",
    "CARTON_MASS",
    "DEFAULT_SCENARIO",
    "SCENARIOS_DIR",
    "ObjectSpec",
    "SamplingRegion",
    "Scenario",
    "shipped_scenarios",
    "scenario_path",
    "scenario_name",
    "obstacle_boxes",
    "Configuration",
    "load_scenario",
    "sample_configuration",
    "configured_directives",
    "package_map",
    "add_scene",
    "task_frames",
    "configuration_frames",
]

# Geometry of models/scene/milk_carton.sdf (x, y, z in m; the body frame is at its centre): the
# default scenario's object (`ObjectSpec()`); a scenario's own is `Scenario.object`.
CARTON_SIZE = (0.068, 0.068, 0.20)
CARTON_MASS = 0.6

SCENARIOS_DIR = models.MODELS_DIR / "scenarios"
DEFAULT_SCENARIO = SCENARIOS_DIR / "default.yaml"

# Model instance / body / frame names others rely on.
CARTON_INSTANCE, CARTON_BODY = "milk_carton", "carton"
GOAL_INSTANCE, GOAL_BODY = "goal", "goal_marker"
GOAL_CHILD = f"{GOAL_INSTANCE}::{GOAL_BODY}"


class ScenarioError(ValueError):
    """A scenario file, its model files or a configuration is malformed; the message says which and how to fix it."""


SHAPES = ("box", "cylinder")
MAX_GRASP_WIDTH = 0.075  # m: the Panda hand opens 8 cm; the fingers need 2.5 mm a side to go down around it


@dataclass
class ObjectSpec:
    """The object the robot re-shelves (the skill's "carton" frame), as the scenario's model files have it.

    model, body: the ``add_model`` name of the object in `Scenario.directives` and its free body,
        whose frame lies at the object's geometric centre, z up; the configuration places it.
    shape: "box" or "cylinder" (about its z axis): how `robot.object_tags` lays out its AprilTags.
    size: its extent along its x, y and z (m): a box's edges; a cylinder's diameter, diameter, height.
        The hand grasps it from above, the fingers closing along its y: size[1] is the grasp width.
    mass: kg; the controller compensates it while the hand holds it (a Franka's configured load).
    first_tag_id: the tag36h11 id of its first tag (a box has five, a cylinder one; see
        `robot.object_tags`); every object of the shipped scenarios has its own ids.
    visual_margin: how far its outermost side visuals stand out of `size` (m; the milk carton's
        colour band, 0.5 mm), so that the side decals lie on them.
    """

    model: str = CARTON_INSTANCE
    body: str = CARTON_BODY
    shape: str = "box"
    size: list[float] = field(default_factory=lambda: list(CARTON_SIZE))
    mass: float = CARTON_MASS
    first_tag_id: int = 0
    visual_margin: float = 0.0005

    @property
    def height(self) -> float:
        return float(self.size[2])

    @property
    def grasp_width(self) -> float:
        """The width the fingers close on (m): the object's extent along its y."""
        return float(self.size[1])

    @property
    def yaw_symmetry(self) -> float:
        """The turn (rad) about z after which the object offers the hand the same grasp: a quarter
        turn for a square box and a cylinder, half a turn for an oblong box."""
        if self.shape == "box" and self.size[0] != self.size[1]:
            return math.pi
        return math.pi / 2

    def resting_position(self, configuration: "Configuration") -> np.ndarray:
        """(3,) the object's centre in the world, standing on the table top where ``configuration`` puts it."""
        return np.array([configuration.carton_xy[0], configuration.carton_xy[1], self.height / 2])

    def validate(self, where: str = "object") -> None:
        for name in ("model", "body"):
            v = getattr(self, name)
            if not isinstance(v, str) or not v or "::" in v:
                raise ScenarioError(f"{where}.{name} = {v!r}; name the object's add_model ({name}) in the directives")
        if self.shape not in SHAPES:
            raise ScenarioError(f"{where}.shape = {self.shape!r}; choose one of {list(SHAPES)}")
        size = list(self.size)
        if len(size) != 3 or not all(math.isfinite(x) and x > 0 for x in size):
            raise ScenarioError(f"{where}.size = {size}; give the object's extent along x, y, z: three lengths > 0 (m)")
        if self.shape == "cylinder" and size[0] != size[1]:
            raise ScenarioError(f"{where}.size = {size}; a cylinder's x and y extents are both its diameter")
        if not 0.02 <= size[1] <= MAX_GRASP_WIDTH:
            raise ScenarioError(
                f"{where}.size[1] = {size[1]} m is the grasp width (the fingers close along the object's y); the "
                f"Panda hand grasps 0.02 to {MAX_GRASP_WIDTH} m: turn the object so its thin side is y, or pick "
                "another")
        if not 0.06 <= size[2] <= 0.35:
            raise ScenarioError(f"{where}.size[2] = {size[2]} m; the hand grasps objects 0.06 to 0.35 m tall "
                                "from above (a few cm below their top)")
        if not (math.isfinite(self.mass) and 0 < self.mass <= 3.0):
            raise ScenarioError(f"{where}.mass = {self.mass}; pass the object's mass in (0, 3] kg (the Panda's payload)")
        if not isinstance(self.first_tag_id, int) or isinstance(self.first_tag_id, bool) \
                or not 0 <= self.first_tag_id <= 580:
            raise ScenarioError(f"{where}.first_tag_id = {self.first_tag_id!r}; pass a tag36h11 id in [0, 580] "
                                "(the object's tags take the ids from it on)")
        from perception.tags import GOAL_TAGS

        ids = range(self.first_tag_id, self.first_tag_id + (5 if self.shape == "box" else 1))
        taken = sorted({t.tag_id for t in GOAL_TAGS} & set(ids))
        if taken:
            raise ScenarioError(f"{where}.first_tag_id = {self.first_tag_id}: its tags {list(ids)} take the goal "
                                f"marker's id {taken[0]}; start them elsewhere (e.g. 20)")
        if not (math.isfinite(self.visual_margin) and 0 <= self.visual_margin <= 0.01):
            raise ScenarioError(f"{where}.visual_margin = {self.visual_margin}; pass 0 to 0.01 m")


@dataclass
class SamplingRegion:
    """Where `sample_configuration` draws from (uniformly, bounds inclusive).

    carton_x, carton_y: [lo, hi] of the carton centre on the table (m, world frame).
    carton_yaw_deg: [lo, hi] of the carton's yaw about world z (degrees).
    goal_along_board: [lo, hi] of the goal along the board's x axis (m, from the
        board's centre, in the frame named by `Scenario.goal_board_frame`).
    goal_into_board: the goal's fixed offset along the board's y axis (m; negative
        is towards the open front).
    """

    carton_x: list[float] = field(default_factory=lambda: [0.35, 0.65])
    carton_y: list[float] = field(default_factory=lambda: [-0.20, 0.10])
    carton_yaw_deg: list[float] = field(default_factory=lambda: [-45.0, 45.0])
    goal_along_board: list[float] = field(default_factory=lambda: [-0.25, 0.15])
    goal_into_board: float = -0.03

    def validate(self, where: str = "sampling") -> None:
        for name in ("carton_x", "carton_y", "carton_yaw_deg", "goal_along_board"):
            v = getattr(self, name)
            if len(v) != 2 or not all(math.isfinite(x) for x in v) or v[0] > v[1]:
                raise ScenarioError(f"{where}.{name} = {list(v)}; it must be [lo, hi] with finite lo <= hi")
        if not math.isfinite(self.goal_into_board):
            raise ScenarioError(f"{where}.goal_into_board = {self.goal_into_board}; it must be finite")


def _default_plant_config() -> MultibodyPlantConfig:
    # 1 kHz, SAP, point contact (the fingers' mimic coupling needs SAP anyway).
    return MultibodyPlantConfig(time_step=0.001, contact_model="point", discrete_contact_approximation="sap")


@dataclass
class Scenario:
    """Everything that defines the simulated scene; loaded with `load_scenario`.

    directives: Drake model directives (``add_model``, ``add_weld``, ``add_directives``)
        for everything but the Panda, which `robot.panda.add_panda` adds.
    plant_config: the MultibodyPlant's configuration (time step, contact model).
    cameras: named Drake ``CameraConfig``s applied with ``ApplyCameraConfig``.
    sampling: the region configurations are sampled from.
    goal_board_frame: the frame (``model::frame``) of the board surface the goal lies on.
    q0: the Panda's initial joint positions (7; the fingers start open).
    camera_faults: what the cameras do to their images (`perception.faults.CameraFaults`; none
        by default), applied wherever the scene's frames are perceived.
    object: the object to re-shelve (`ObjectSpec`; default: the milk carton). Its model and its
        tag decals must be among the directives.
    obstacles: model instances (``add_model`` names) the demonstrator carries the object over:
        where the carry passes above one of their collision boxes, it clears its top
        (`obstacle_boxes`). The goal board needs no entry.
    """

    directives: list[ModelDirective] = field(default_factory=list)
    plant_config: MultibodyPlantConfig = field(default_factory=_default_plant_config)
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    sampling: SamplingRegion = field(default_factory=SamplingRegion)
    goal_board_frame: str = "shelf::top_board_surface"
    q0: list[float] = field(default_factory=lambda: [0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
    camera_faults: CameraFaults = field(default_factory=CameraFaults)
    object: ObjectSpec = field(default_factory=ObjectSpec)
    obstacles: list[str] = field(default_factory=list)


def shipped_scenarios() -> list[str]:
    """The names of the scenarios in models/scenarios/ (``default`` among them)."""
    return sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml"))


def scenario_path(scenario: "str | pathlib.Path | None") -> pathlib.Path:
    """The YAML file of a shipped scenario's name (``cereal_box``), or ``scenario`` itself as a path.

    A name that is no shipped scenario and no file raises `ScenarioError` listing the shipped ones.
    """
    if scenario is None:
        return DEFAULT_SCENARIO
    try:
        p = pathlib.Path(scenario)
    except TypeError:
        raise ScenarioError(f"scenario {scenario!r} is not a name or a path; pass one of {shipped_scenarios()} "
                            "or a YAML file") from None
    text = str(scenario)
    try:
        if p.exists() or not text or "/" in text or p.suffix in (".yaml", ".yml"):
            return p
        shipped = (SCENARIOS_DIR / f"{text}.yaml").is_file()
    except (OSError, ValueError):  # a name too long, or with a NUL: load_scenario says it cannot be read
        return p
    if shipped:
        return SCENARIOS_DIR / f"{text}.yaml"
    raise ScenarioError(f"scenario {text!r} is no shipped scenario and no file; pass one of "
                        f"{', '.join(shipped_scenarios())} or the path of a YAML file")


def scenario_name(scenario: "str | pathlib.Path | None") -> str:
    """What a run records of its scenario: a shipped scenario's name, else the file's absolute path."""
    p = scenario_path(scenario)
    try:
        if p.resolve().parent == SCENARIOS_DIR.resolve() and p.suffix == ".yaml":
            return p.stem
    except OSError:
        pass
    return str(p.absolute())


def load_scenario(path: "str | pathlib.Path | None" = None, *, data: "str | None" = None) -> "Scenario":
    """Load a `Scenario` from a YAML file (default: ``models/scenarios/default.yaml``), a shipped
    scenario's name (`shipped_scenarios`) or a YAML string.

    Raises `ScenarioError` naming the file when it is missing, is not valid YAML, or has
    unknown or mistyped fields.
    """
    from pydrake.common.yaml import yaml_load_typed

    if data is None and isinstance(path, (str, pathlib.Path)):
        path = scenario_path(path)
    where = "<string>" if data is not None else str(path or DEFAULT_SCENARIO)
    if data is None:
        try:
            p = pathlib.Path(path) if path is not None else DEFAULT_SCENARIO
            if not p.is_file():
                what = "is a folder" if p.is_dir() else "does not exist"
                raise ScenarioError(f"scenario file {p} {what}; pass a YAML file or one of the shipped scenarios "
                                    f"{', '.join(shipped_scenarios())} (see {DEFAULT_SCENARIO})")
            data = p.read_bytes().decode("utf-8")
        except TypeError:
            raise ScenarioError(f"scenario path {path!r} is not a path; pass a YAML file (see {DEFAULT_SCENARIO})") from None
        except OSError as e:
            raise ScenarioError(f"scenario file {where} could not be read ({e.strerror or e}); pass a YAML file "
                                f"(see {DEFAULT_SCENARIO})") from None
        except UnicodeDecodeError:
            raise ScenarioError(f"scenario file {where} is not UTF-8 text; pass a YAML file (see {DEFAULT_SCENARIO})") from None
    if not isinstance(data, str):
        raise ScenarioError(f"scenario data is a {type(data).__name__}; pass the YAML text")
    import yaml

    try:
        scenario = yaml_load_typed(schema=Scenario, data=data, defaults=Scenario())
    except (RuntimeError, ValueError, TypeError, KeyError, AssertionError, AttributeError, IndexError, OverflowError,
            RecursionError, yaml.YAMLError) as e:
        # (yaml_load_typed meets a mapping where it expects a scalar, or the reverse, with any of these)
        raise ScenarioError(
            f"scenario {where} could not be read: {type(e).__name__}: {e}. Fix the YAML (fields: "
            f"{', '.join(f.name for f in dataclasses.fields(Scenario))}) or start from {DEFAULT_SCENARIO}") from None
    scenario.sampling.validate(f"scenario {where}: sampling")
    scenario.object.validate(f"scenario {where}: object")
    if not all(isinstance(n, str) and n for n in scenario.obstacles):
        raise ScenarioError(f"scenario {where}: obstacles = {scenario.obstacles}; list add_model names")
    from perception.errors import PerceptionError

    try:
        scenario.camera_faults.__post_init__()  # yaml_load_typed sets the fields after construction
    except PerceptionError as e:
        raise ScenarioError(f"scenario {where}: camera_faults: {e}") from None
    step = scenario.plant_config.time_step
    if not (math.isfinite(step) and step >= 0):
        raise ScenarioError(f"scenario {where}: plant_config.time_step = {step}; pass a period >= 0 s (0: continuous)")
    if len(scenario.q0) != 7 or not all(math.isfinite(x) for x in scenario.q0):
        raise ScenarioError(f"scenario {where}: q0 has {len(scenario.q0)} entries; it needs the Panda's 7 finite joint positions")
    return scenario


# ----------------------------------------------------------------------------- configurations
@dataclass(frozen=True)
class Configuration:
    """One sampled task configuration (the task parameters of a re-shelving episode).

    carton_xy: (2,) carton centre on the table, world frame (m).
    carton_yaw: the carton's yaw about world z (rad).
    goal_along_board: the goal's position along the goal board's x axis (m).
    seed: the seed it was drawn with (None when built by hand).
    goal_into_board: the goal's position along the board's y axis (m; None: the scenario's
        ``sampling.goal_into_board``, where sampled configurations put it).
    goal_yaw: the goal's yaw on its board (rad; 0: square to the board, as sampled).
    """

    carton_xy: tuple[float, float]
    carton_yaw: float
    goal_along_board: float
    seed: int | None = None
    goal_into_board: float | None = None
    goal_yaw: float = 0.0

    def __post_init__(self):
        vals = [*self.carton_xy, self.carton_yaw, self.goal_along_board, self.goal_yaw,
                0.0 if self.goal_into_board is None else self.goal_into_board]
        if len(self.carton_xy) != 2 or not all(math.isfinite(float(v)) for v in vals):
            raise ScenarioError(f"configuration {self} must have a finite (x, y) carton position, yaw and goal position")

    @property
    def carton_position(self) -> np.ndarray:
        """(3,) the milk carton's centre in the world frame, resting on the table top (a scenario's
        own object: `ObjectSpec.resting_position`)."""
        return np.array([self.carton_xy[0], self.carton_xy[1], CARTON_SIZE[2] / 2])

    def to_dict(self) -> dict:
        return {"carton_xy": [float(v) for v in self.carton_xy], "carton_yaw": float(self.carton_yaw),
                "goal_along_board": float(self.goal_along_board), "seed": self.seed,
                **({} if self.goal_into_board is None else {"goal_into_board": float(self.goal_into_board)}),
                **({} if self.goal_yaw == 0.0 else {"goal_yaw": float(self.goal_yaw)})}

    def goal_on_board(self, scenario: "Scenario") -> tuple[float, float, float]:
        """(x, y, yaw) of the goal in its board's surface frame."""
        into = scenario.sampling.goal_into_board if self.goal_into_board is None else self.goal_into_board
        return float(self.goal_along_board), float(into), float(self.goal_yaw)


def sample_configuration(seed: int, scenario: Scenario | None = None) -> Configuration:
    """Draw a configuration uniformly from ``scenario.sampling``; the same seed gives the same configuration."""
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise ScenarioError(f"seed must be an integer, got {seed!r}")
    region = (scenario or Scenario()).sampling
    rng = np.random.default_rng(int(seed))
    x = rng.uniform(*region.carton_x)
    y = rng.uniform(*region.carton_y)
    yaw = math.radians(rng.uniform(*region.carton_yaw_deg))
    s = rng.uniform(*region.goal_along_board)
    return Configuration((float(x), float(y)), float(yaw), float(s), int(seed))


def package_map():
    """A Drake PackageMap that knows ``package://tpgp_models``."""
    from pydrake.multibody.parsing import PackageMap

    pm = PackageMap()
    pm.AddPackageXml(str(models.PACKAGE_XML))
    return pm


def configured_directives(scenario: Scenario, configuration: Configuration | None = None, extra=()) -> list:
    """The scenario's directives, flattened, with the carton and goal placed as ``configuration`` says.

    ``extra`` directives (e.g. tag decals from perception) are appended before flattening.
    Raises `ScenarioError` when a directive file is missing or malformed, or when the
    scenario has no model of its object or no goal weld to reposition.
    """
    from pydrake.common.schema import Transform
    from pydrake.multibody.parsing import AddWeld, FlattenModelDirectives, ModelDirective, ModelDirectives

    d = ModelDirectives()
    d.directives = list(scenario.directives) + list(extra)
    try:
        flat = list(FlattenModelDirectives(d, package_map()).directives)
    except RuntimeError as e:
        raise ScenarioError(f"the scenario's model directives could not be loaded: {e}. "
                            "Check each add_directives file and its package:// URI") from e
    if configuration is None:
        return flat
    obj = scenario.object
    out, found_carton, found_goal = [], False, False
    for directive in flat:
        directive = copy.deepcopy(directive)
        if directive.add_model is not None and directive.add_model.name == obj.model:
            X = Transform()
            X.translation = obj.resting_position(configuration)
            X.set_rotation_rpy_deg([0.0, 0.0, math.degrees(configuration.carton_yaw)])
            directive.add_model.default_free_body_pose = {obj.body: X}
            found_carton = True
        if directive.add_weld is not None and directive.add_weld.child == GOAL_CHILD:
            X = Transform()
            x, y, yaw = configuration.goal_on_board(scenario)
            X.translation = [x, y, 0.0]
            if yaw:
                X.set_rotation_rpy_deg([0.0, 0.0, math.degrees(yaw)])
            directive = ModelDirective(add_weld=AddWeld(parent=scenario.goal_board_frame, child=GOAL_CHILD, X_PC=X))
            found_goal = True
        out.append(directive)
    if not found_carton:
        raise ScenarioError(f"the scenario has no add_model named '{obj.model}' (its object.model); the "
                            "configuration cannot place the object")
    if not found_goal:
        raise ScenarioError(f"the scenario has no add_weld with child '{GOAL_CHILD}'; the configuration cannot place the goal")
    return out


def add_scene(plant, directives, parser=None):
    """Add flattened ``directives`` (from `configured_directives`) to an unfinalized ``plant``.

    Returns the Parser used (it knows ``package://tpgp_models``). A model file that is
    missing or malformed raises `ScenarioError` naming it.
    """
    from pydrake.multibody.parsing import ModelDirectives, Parser, ProcessModelDirectives

    if parser is None:
        parser = Parser(plant)
    if "tpgp_models" not in parser.package_map().GetPackageNames():
        parser.package_map().AddPackageXml(str(models.PACKAGE_XML))
    d = ModelDirectives()
    d.directives = list(directives)
    try:
        ProcessModelDirectives(d, plant, parser)
    except RuntimeError as e:
        raise ScenarioError(f"a scene model could not be loaded: {e}. "
                            "Fix or restore the model file named above (models/scene/ holds the originals)") from e
    return parser


# ----------------------------------------------------------------------------- task frames
def _yaw_of(R: np.ndarray) -> float:
    return math.atan2(R[1, 0], R[0, 0])


def task_frames(plant, plant_context, base_frame: str = "panda_link0", object_spec: "ObjectSpec | None" = None):
    """Ground-truth task frames ``[base, carton, goal]`` as 3-D `skills.Frame`, in the robot base frame.

    Frame 0 is the Panda's base (the global frame: the identity). Frame 1 is the
    carton (``object_spec``'s body; default the milk carton): its centre and its yaw (rotation
    about the base's z axis only). Frame 2 is the goal: the goal point on the board and the
    board's yaw. Perception replaces this at run time with frames estimated from the AprilTags.
    """
    from skills import Frame

    obj = object_spec or ObjectSpec()

    def frame_of(body) -> Frame:
        X_BX = plant.CalcRelativeTransform(plant_context, plant.GetFrameByName(base_frame), body.body_frame())
        return Frame.from_yaw(X_BX.translation(), _yaw_of(X_BX.rotation().matrix()))

    carton = plant.GetBodyByName(obj.body, plant.GetModelInstanceByName(obj.model))
    return [Frame.identity(3), frame_of(carton), frame_of(plant.GetBodyByName(GOAL_BODY))]


def configuration_frames(scenario: Scenario, configuration: Configuration):
    """`task_frames` of a configuration without simulating: builds the scene plant (no Panda) once."""
    from pydrake.multibody.plant import MultibodyPlant
    from skills import Frame

    plant = MultibodyPlant(0.0)
    add_scene(plant, configured_directives(scenario, configuration))
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    W = plant.world_frame()

    def frame_of(body) -> Frame:
        X = plant.CalcRelativeTransform(ctx, W, body.body_frame())
        return Frame.from_yaw(X.translation(), _yaw_of(X.rotation().matrix()))

    # The Panda's base is welded at the world origin (robot.station), so world = base.
    obj = scenario.object
    carton = plant.GetBodyByName(obj.body, plant.GetModelInstanceByName(obj.model))
    return [Frame.identity(3), frame_of(carton), frame_of(plant.GetBodyByName(GOAL_BODY))]


def obstacle_boxes(scenario: Scenario) -> list[np.ndarray]:
    """The world-aligned bounding boxes, ``[[x_lo, y_lo, z_lo], [x_hi, y_hi, z_hi]]`` (m), of the
    collision geometry of the scenario's `obstacles` (boxes, cylinders, spheres), as they stand.

    Raises `ScenarioError` naming an obstacle that is no model of the scene.
    """
    from pydrake.geometry import Box, Cylinder, SceneGraph, Sphere
    from pydrake.multibody.plant import MultibodyPlant

    if not scenario.obstacles:
        return []
    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    add_scene(plant, configured_directives(scenario))
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    inspector = scene_graph.model_inspector()
    boxes = []
    for name in scenario.obstacles:
        if not plant.HasModelInstanceNamed(name):
            raise ScenarioError(f"obstacle {name!r} is no model of the scenario; list add_model names of its directives")
        for index in plant.GetBodyIndices(plant.GetModelInstanceByName(name)):
            body = plant.get_body(index)
            X_WB = plant.EvalBodyPoseInWorld(ctx, body)
            for g in plant.GetCollisionGeometriesForBody(body):
                shape = inspector.GetShape(g)
                if isinstance(shape, Box):
                    half = 0.5 * np.array([shape.width(), shape.depth(), shape.height()])
                elif isinstance(shape, Cylinder):
                    half = np.array([shape.radius(), shape.radius(), 0.5 * shape.length()])
                elif isinstance(shape, Sphere):
                    half = np.full(3, shape.radius())
                else:
                    continue
                X_WG = X_WB @ inspector.GetPoseInFrame(g)
                R = np.abs(X_WG.rotation().matrix())
                c, e = X_WG.translation(), R @ half
                boxes.append(np.array([c - e, c + e]))
    return boxes
