"""A scripted pick-and-place: attractors from the true carton and goal poses.

`scripted_attractors` plans approach, grasp, lift, carry, place, release and
retreat as straight (or bulged) Cartesian segments with minimum-jerk timing,
sampled at the attractor rate. The grasp is top-down: the hand's z axis points
down, the fingers close on two opposite side faces of the carton a few
centimetres below its top. A top-down grasp hangs the carton below the grasp
axis, so gravity keeps it upright while it is carried, and it lets the carton
down onto the open top board of the shelf. Any other object of a scenario
(`robot.scenario.ObjectSpec`: its size and yaw symmetry) is grasped the same
way; where the carry passes above an obstacle's box, it clears its top.

`ScriptVariation` holds the knobs a human demonstrator would vary (speed,
approach height, carry clearance, path bulge, pauses, grasp depth, wrist yaw);
`ScriptVariation.sample(seed)` draws a human-like variation, so the re-shelving
demonstrator can generate varied demonstrations from the same script.

Orientation convention: ``R_WG(theta) = Rz(theta) @ Rx(pi)`` is the top-down
hand with yaw ``theta``; theta = 0 is the hand at the Panda's home posture
(hand x along world x, fingers closing along world y).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from robot.attractors import GRIPPER_CLOSED, GRIPPER_OPEN, AttractorSequence
from robot.scenario import CARTON_SIZE

__all__ = ["ScriptError", "ScriptVariation", "ScriptedPlan", "scripted_attractors", "object_plan_kwargs",
           "run_scripted_episode", "top_down_quaternion", "grasp_yaw"]


class ScriptError(ValueError):
    """The script's inputs (poses, variation) are malformed or out of the range it handles."""


@dataclass(frozen=True)
class ScriptVariation:
    """Parameters of one scripted pick-and-place (defaults: a calm, reliable expert).

    speed: mean Cartesian speed of transit segments (m/s); descents run at half of it.
    approach_height: height of the pre-grasp and pre-place poses above grasp and place (m).
    carry_clearance: how far the carton's bottom clears the goal board's top while carried (m).
    lateral_bulge: sideways bulge of the carry path at its middle (m; path shape, signed).
    vertical_bulge: extra height of the carry path at its middle (m; >= 0).
    grasp_depth: fingertip centre below the carton's top (m).
    place_press: the place attractor lies this far below the resting height (m), so
        the carton is pressed onto the board before release.
    wrist_yaw: extra hand yaw at the place pose (rad); the carton is placed turned by it.
    pause_hover: pause above the carton and above the goal (s). The impedance-controlled
        hand lags its attractors by ~2 cm in transit and rings for about a second after a
        move, and the open fingers leave only 5 mm per side around the carton, so it waits.
    pause_settle: pause at the grasp and place poses before the gripper acts (s).
    pause_grasp: time the gripper gets to close before lifting (s).
    pause_release: time the gripper gets to open before retreating (s).
    """

    speed: float = 0.12
    approach_height: float = 0.10
    carry_clearance: float = 0.08
    lateral_bulge: float = 0.0
    vertical_bulge: float = 0.0
    grasp_depth: float = 0.03
    place_press: float = 0.005
    wrist_yaw: float = 0.0
    pause_hover: float = 1.0
    pause_settle: float = 0.5
    pause_grasp: float = 0.7
    pause_release: float = 0.6

    # Ranges `sample` draws from and `validate` enforces (the script is reliable inside them).
    RANGES = {
        "speed": (0.08, 0.18),
        "approach_height": (0.06, 0.15),
        "carry_clearance": (0.05, 0.12),
        "lateral_bulge": (-0.10, 0.10),
        "vertical_bulge": (0.0, 0.08),
        "grasp_depth": (0.025, 0.045),
        "place_press": (0.0, 0.01),
        "wrist_yaw": (-math.radians(30), math.radians(30)),
        "pause_hover": (0.7, 1.6),
        "pause_settle": (0.4, 0.9),
        "pause_grasp": (0.6, 1.2),
        "pause_release": (0.5, 1.0),
    }

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        for name, (lo, hi) in self.RANGES.items():
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v) or not (lo - 1e-12 <= v <= hi + 1e-12):
                raise ScriptError(f"variation {name} = {v!r} is outside [{lo:.4g}, {hi:.4g}], the range the script handles")

    @classmethod
    def sample(cls, seed: int, spread: float = 1.0) -> "ScriptVariation":
        """A human-like variation: each knob drawn around its default, ``spread`` in [0, 1] scaling how far.

        The same seed gives the same variation.
        """
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
            raise ScriptError(f"seed must be an integer, got {seed!r}")
        if not (0.0 <= spread <= 1.0):
            raise ScriptError(f"spread must be in [0, 1], got {spread}")
        rng = np.random.default_rng(int(seed))
        default = cls()
        values = {}
        for name, (lo, hi) in cls.RANGES.items():
            d = getattr(default, name)
            values[name] = float(np.clip(d + spread * (rng.uniform(lo, hi) - d), lo, hi))
        return cls(**values)

    def to_dict(self) -> dict:
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}


@dataclass(frozen=True)
class ScriptedPlan:
    """The attractors of one scripted episode and where each phase starts.

    sequence: the attractors (positions, quaternions, gripper widths, rate).
    phases: ``(name, first index, end index)`` per phase, end exclusive, in order:
        approach, descend, grasp, lift, carry, place, release, retreat.
    grasp_yaw, place_yaw: the hand yaw (rad) at grasp and place.
    """

    sequence: AttractorSequence
    phases: tuple
    grasp_yaw: float
    place_yaw: float

    def phase_of(self, index: int) -> str:
        for name, a, b in self.phases:
            if a <= index < b:
                return name
        return self.phases[-1][0]


# --------------------------------------------------------------------------- orientation
def top_down_quaternion(theta: float) -> np.ndarray:
    """(w, x, y, z) of ``Rz(theta) @ Rx(pi)``: the hand pointing down with yaw theta."""
    # Rz(t) = (cos t/2, 0, 0, sin t/2); Rx(pi) = (0, 1, 0, 0); product:
    c, s = math.cos(theta / 2), math.sin(theta / 2)
    return np.array([0.0, c, s, 0.0])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def grasp_yaw(carton_yaw: float, nominal: float, symmetry: float = math.pi / 2) -> float:
    """The hand yaw closest to ``nominal`` whose fingers close on two opposite faces of the carton.

    At hand yaw = carton yaw the fingers close along the carton's y; the grasp repeats every
    ``symmetry`` (rad): 90 degrees for the carton's square section, 180 for an oblong box.
    """
    k = round(_wrap(nominal - carton_yaw) / symmetry)
    return carton_yaw + k * symmetry


def _slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0[None] + s[:, None] * (q1 - q0)[None]
    else:
        w = math.acos(d)
        q = (np.sin((1 - s) * w)[:, None] * q0 + np.sin(s * w)[:, None] * q1) / math.sin(w)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _min_jerk(n: int) -> np.ndarray:
    tau = np.arange(1, n + 1) / n
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


# --------------------------------------------------------------------------- the script
def _frame_parts(frame, name):
    origin = np.asarray(getattr(frame, "origin", None), dtype=float)
    R = np.asarray(getattr(frame, "rotation", None), dtype=float)
    if origin.shape != (3,) or R.shape != (3, 3) or not (np.all(np.isfinite(origin)) and np.all(np.isfinite(R))):
        raise ScriptError(f"{name} must be a 3-D skills.Frame with a finite origin and rotation")
    return origin, math.atan2(R[1, 0], R[0, 0])


def _carry_clearing(p_from, p_to, bulge, boxes, reach: float, n: int = 60) -> float:
    """The highest top (m) of the ``boxes`` ([lo, hi] corners) that the carry from ``p_from`` to
    ``p_to`` (xy; bulged sideways by ``bulge``) passes above, within ``reach`` sideways; -inf if none."""
    s = np.linspace(0.0, 1.0, n)
    xy = p_from[None, :2] + s[:, None] * (p_to - p_from)[None, :2] + np.sin(np.pi * s)[:, None] * bulge[None, :2]
    top = -math.inf
    for lo, hi in boxes:
        inside = np.all((xy >= lo[:2] - reach) & (xy <= hi[:2] + reach), axis=1)
        if inside.any():
            top = max(top, float(hi[2]))
    return top


def scripted_attractors(start_position, start_quaternion, carton, goal, *,
                        variation: ScriptVariation | None = None, seed: int | None = None,
                        rate_hz: float = 20.0, carton_size=CARTON_SIZE, yaw_symmetry: float = math.pi / 2,
                        obstacles=()) -> ScriptedPlan:
    """Attractors of a top-down pick-and-place of the carton onto the goal.

    Args:
        start_position: (3,) the TCP's position now (world frame; the first attractor starts there).
        start_quaternion: (4,) the TCP's orientation now (w, x, y, z).
        carton: `skills.Frame` of the carton (origin at its centre, yaw about z), world frame.
        goal: `skills.Frame` of the goal point on the board's top surface, world frame.
        variation: the script's knobs (default: `ScriptVariation()`).
        seed: draw the variation with `ScriptVariation.sample(seed)` instead (not both).
        rate_hz: attractor rate (the paper streamed at about 20 Hz).
        carton_size: (x, y, z) of the carton (m; the fingers close along its y).
        yaw_symmetry: the turn (rad) after which the carton offers the same grasp (`grasp_yaw`).
        obstacles: world-aligned boxes ([lo, hi] corners, `robot.scenario.obstacle_boxes`) the
            carried carton must clear: where the carry passes above one, its bottom clears the
            box's top by the variation's carry clearance.

    Returns a `ScriptedPlan`. Raises `ScriptError` for malformed input.
    """
    if variation is not None and seed is not None:
        raise ScriptError("pass either variation or seed, not both")
    v = ScriptVariation.sample(seed) if seed is not None else (variation or ScriptVariation())
    p_start = np.asarray(start_position, dtype=float)
    q_start = np.asarray(start_quaternion, dtype=float)
    if p_start.shape != (3,) or q_start.shape != (4,) or not (np.all(np.isfinite(p_start)) and np.all(np.isfinite(q_start))):
        raise ScriptError("start_position must be a finite (3,) and start_quaternion a finite (4,) (w, x, y, z)")
    q_start = q_start / np.linalg.norm(q_start)
    p_carton, yaw_carton = _frame_parts(carton, "carton")
    p_goal, _ = _frame_parts(goal, "goal")
    h = float(carton_size[2])

    # Hand yaws: the "comfortable" yaw at a place is the bearing from the base (joint 1 turns the hand).
    theta_grasp = grasp_yaw(yaw_carton, math.atan2(p_carton[1], p_carton[0]), yaw_symmetry)
    theta_place = math.atan2(p_goal[1], p_goal[0]) + v.wrist_yaw
    # Keep the place yaw the same face pair as the grasp (continuous), within half a turn.
    theta_place = theta_grasp + _wrap(theta_place - theta_grasp)
    q_grasp, q_place = top_down_quaternion(theta_grasp), top_down_quaternion(theta_place)

    tcp_below_top = v.grasp_depth
    p_grasp = p_carton + [0.0, 0.0, h / 2 - tcp_below_top]
    p_pregrasp = p_grasp + [0.0, 0.0, v.approach_height]
    p_place = p_goal + [0.0, 0.0, h - tcp_below_top - v.place_press]
    p_preplace = p_place + [0.0, 0.0, v.approach_height]
    carry_z = max(p_goal[2] + h - tcp_below_top + v.carry_clearance, p_pregrasp[2], p_preplace[2])
    d = p_goal[:2] - p_grasp[:2]
    side = np.array([-d[1], d[0], 0.0]) / (np.linalg.norm(d) + 1e-12)
    carry_bulge = v.lateral_bulge * side + [0.0, 0.0, v.vertical_bulge]
    if len(obstacles):
        # the carton's footprint and a margin for the hand's lag in transit
        top = _carry_clearing(p_grasp, p_goal, carry_bulge, obstacles, 0.5 * math.hypot(*carton_size[:2]) + 0.03)
        carry_z = max(carry_z, top + h - tcp_below_top + v.carry_clearance)
    p_lift = np.array([p_grasp[0], p_grasp[1], carry_z])
    p_over_goal = np.array([p_goal[0], p_goal[1], carry_z])
    p_retreat = p_place + [0.0, 0.0, v.approach_height + v.place_press]

    P, Q, G, phases = [], [], [], []

    def n_for(duration):
        return max(1, int(round(duration * rate_hz)))

    def move(p0, p1, q0, q1, g, *, min_time=0.6, bulge=None, slow=1.0):
        dist = float(np.linalg.norm(p1 - p0))
        ang = 2 * math.acos(min(1.0, abs(float(np.dot(q0, q1)))))
        duration = max(min_time, dist / (v.speed * slow), ang / 0.8)  # 0.8 rad/s mean wrist rate
        n = n_for(duration)
        s = _min_jerk(n)
        p = p0[None] + s[:, None] * (p1 - p0)[None]
        if bulge is not None:
            p = p + np.sin(np.pi * s)[:, None] * bulge[None]
        P.append(p)
        Q.append(_slerp(q0, q1, s))
        G.append(np.full(n, g))

    def hold(p, q, g, duration):
        n = n_for(duration) if duration > 0 else 0
        if n:
            P.append(np.tile(p, (n, 1)))
            Q.append(np.tile(q, (n, 1)))
            G.append(np.full(n, g))

    def phase(name, fn):
        a = sum(len(x) for x in P)
        fn()
        phases.append((name, a, sum(len(x) for x in P)))

    def approach():
        # Rise first if the hand starts below the pre-grasp height, then go over the carton.
        move(p_start, p_pregrasp, q_start, q_grasp, GRIPPER_OPEN)
        hold(p_pregrasp, q_grasp, GRIPPER_OPEN, v.pause_hover)

    def descend():
        move(p_pregrasp, p_grasp, q_grasp, q_grasp, GRIPPER_OPEN, slow=0.5)
        hold(p_grasp, q_grasp, GRIPPER_OPEN, v.pause_settle)

    def grasp():
        hold(p_grasp, q_grasp, GRIPPER_CLOSED, v.pause_grasp)

    def lift():
        move(p_grasp, p_lift, q_grasp, q_grasp, GRIPPER_CLOSED, min_time=1.0)

    def carry():
        d = p_over_goal - p_lift
        side = np.array([-d[1], d[0], 0.0])
        side = side / (np.linalg.norm(side) + 1e-12)
        bulge = v.lateral_bulge * side + [0.0, 0.0, v.vertical_bulge]
        move(p_lift, p_over_goal, q_grasp, q_place, GRIPPER_CLOSED, min_time=1.5, bulge=bulge)
        hold(p_over_goal, q_place, GRIPPER_CLOSED, v.pause_hover)

    def place():
        move(p_over_goal, p_place, q_place, q_place, GRIPPER_CLOSED, min_time=1.0, slow=0.5)
        hold(p_place, q_place, GRIPPER_CLOSED, v.pause_settle)

    def release():
        hold(p_place, q_place, GRIPPER_OPEN, v.pause_release)

    def retreat():
        move(p_place, p_retreat, q_place, q_place, GRIPPER_OPEN, min_time=0.8)

    for name, fn in (("approach", approach), ("descend", descend), ("grasp", grasp), ("lift", lift),
                     ("carry", carry), ("place", place), ("release", release), ("retreat", retreat)):
        phase(name, fn)
    seq = AttractorSequence(np.vstack(P), np.vstack(Q), np.concatenate(G), rate_hz)
    return ScriptedPlan(seq, tuple(phases), float(theta_grasp), float(theta_place))


def object_plan_kwargs(scenario) -> dict:
    """`scripted_attractors`' keyword arguments for the scenario's object and obstacles."""
    from robot.scenario import obstacle_boxes

    return {"carton_size": tuple(scenario.object.size), "yaw_symmetry": scenario.object.yaw_symmetry,
            "obstacles": obstacle_boxes(scenario)}


# --------------------------------------------------------------------------- one whole episode
def run_scripted_episode(scenario=None, seed: int = 0, *, variation: ScriptVariation | None = None,
                         variation_seed: int | None = None, meshcat=None, record=None, record_fps: float = 20.0,
                         position_tol: float = 0.02, tilt_tol_deg: float = 10.0, require_clear: bool = False,
                         realtime: bool = False, progress: bool = False, check: bool = True, station_kwargs=None):
    """Sample configuration ``seed``, build the station, script, execute and judge one pick-and-place.

    Args:
        scenario: a `robot.scenario.Scenario` (default: the default scenario file).
        seed: configuration seed (`robot.scenario.sample_configuration`).
        variation / variation_seed: the script's variation (default: the calm expert).
        meshcat: a Meshcat to draw in (live); ``record`` (a path) also needs one and writes
            a standalone HTML of the episode recorded at ``record_fps``; ``record=True``
            records and publishes the animation to the viewer (replay) without writing a file.
        position_tol, tilt_tol_deg, require_clear: success criteria (`robot.execution.evaluate_placement`).
        realtime: pace the simulation at real time (for watching live).
        check: check the attractors with inverse kinematics before executing.
        station_kwargs: further keyword arguments of `robot.station.build_station`.

    Returns ``(result, log, plan, station)``; ``result`` is a `robot.execution.PlacementResult`.
    """
    from robot.execution import evaluate_placement, execute
    from robot.scenario import load_scenario, sample_configuration
    from robot.station import build_station

    scenario = load_scenario() if scenario is None else scenario
    config = sample_configuration(seed, scenario)
    kwargs = dict(station_kwargs or {})
    if meshcat is not None:
        kwargs.setdefault("visual_rate", record_fps)
    station = build_station(scenario, config, meshcat=meshcat, **kwargs)
    _, carton, goal = station.task_frames()
    p, q = station.tcp_pose()
    plan = scripted_attractors(p, q, carton, goal, variation=variation, seed=variation_seed,
                               **object_plan_kwargs(scenario))
    if meshcat is not None:
        from robot.visualization import draw_attractors, draw_goal

        draw_attractors(meshcat, plan.sequence)
        draw_goal(meshcat, station)
    if realtime:
        station.simulator.set_target_realtime_rate(1.0)
    recording = None
    if record is not None and record is not False:
        from robot.visualization import EpisodeRecording

        recording = EpisodeRecording(station, fps=record_fps)
        recording.__enter__()
    try:
        log = execute(station, plan.sequence, check=check, progress=progress)
    finally:
        if recording is not None:
            recording.__exit__(None, None, None)
    if recording is not None:
        if record is True:
            recording.publish()
        else:
            recording.save(record)
    result = evaluate_placement(station, position_tol=position_tol, tilt_tol_deg=tilt_tol_deg, require_clear=require_clear)
    return result, log, plan, station
