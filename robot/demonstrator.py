"""A simulated kinesthetic demonstrator: it stands in for a person teaching the Panda.

For a sampled configuration the demonstrator plans a pick-and-place from the
*true* carton and goal poses (`robot.scripted.scripted_attractors`, with a
human-like `ScriptVariation` per demo: speed, path bulge, approach height,
pauses at grasp and release, grasp depth, wrist yaw) and guides the robot
through the Cartesian impedance controller, as a person dragging the arm would.

What it *records* is only what a real setup records (Sec. III-A and V of the
paper):

- before the demo, the frame poses from perception: the AprilTags seen by the
  cameras (`perception.frames.estimate_frames`), never the simulator's ground
  truth; the robot base is the global frame (the identity);
- during the demo, at a fixed rate: the TCP position and orientation (what
  franka_ros reports as ``O_T_EE``) and the measured gripper width, plus the
  gripper command the teacher gave (the button a person presses to close or
  open the hand), since the measured width alone (6.8 cm holding the carton,
  8 cm open) is not a command the force-limited gripper can reproduce.

A demo whose placement fails (the carton slipped or toppled) is discarded and
recorded again with a fresh variation, as a person would redo it; the attempts
are counted.

    demonstrator = Demonstrator(scenario)
    recorded = demonstrator.record(configuration, seed=0)
    recorded.demo            # skills.Demonstration: positions (T, 3), frames [base, carton, goal], extras
    save_demonstrations("demos.npz", [recorded.demo], frame_names=FRAME_NAMES)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.scenario import Configuration, Scenario
from robot.scripted import ScriptVariation, scripted_attractors

__all__ = ["DemonstratorError", "FRAME_NAMES", "EXTRA_NAMES", "DemonstratorStyle", "RecordedDemo",
           "Demonstrator", "perceive_frames", "trim_recording"]

# The demonstration set's frames, in order: frame 0 is the robot base (the global frame).
FRAME_NAMES = ("base", "carton", "goal")
# Per-sample extras of a recorded demo: orientation (w, x, y, z) of the TCP, measured
# width (m), the teacher's gripper command (m: 0 close, 0.08 open).
EXTRA_NAMES = ("orientation", "gripper", "gripper_command")


class DemonstratorError(RuntimeError):
    """A demonstration could not be recorded (every attempt failed); the message says why."""


@dataclass(frozen=True)
class DemonstratorStyle:
    """How much a demonstrator varies from demo to demo, within `ScriptVariation.RANGES`.

    spread: how far each knob is drawn from the calm default towards its range (0..1).
    speed: [lo, hi] of the mean transit speed, as fractions of the script's speed range
        (`ScriptVariation.RANGES["speed"]`): a person teaching a carton is brisk but
        careful, and shorter demos keep the pipeline fast.
    pause_scale: how far the pauses (hover, settle, grasp, release) reach from the
        shortest the script allows towards their sampled value (0..1).
    """

    spread: float = 1.0
    speed: tuple[float, float] = (0.6, 1.0)
    pause_scale: float = 0.4

    def mean_variation(self) -> ScriptVariation:
        """The expected value of `variation` over seeds: this demonstrator's average demo.

        Every knob is drawn uniformly (``default + spread * (U(lo, hi) - default)``, which stays
        inside the range), so its mean is ``default + spread * (mid - default)``; the speed and the
        pauses follow the same affine maps as in `variation`.
        """
        default = ScriptVariation()
        values = {}
        for name, (lo, hi) in ScriptVariation.RANGES.items():
            d = getattr(default, name)
            values[name] = float(d + self.spread * (0.5 * (lo + hi) - d))
        lo, hi = ScriptVariation.RANGES["speed"]
        values["speed"] = float(lo + (hi - lo) * 0.5 * (self.speed[0] + self.speed[1]))
        for name in ("pause_hover", "pause_settle", "pause_grasp", "pause_release"):
            lo, hi = ScriptVariation.RANGES[name]
            values[name] = float(lo + self.pause_scale * (values[name] - lo))
        return ScriptVariation(**values)

    def variation(self, seed: int) -> ScriptVariation:
        """The `ScriptVariation` of demo ``seed`` (same seed, same variation)."""
        base = ScriptVariation.sample(int(seed), spread=self.spread)
        rng = np.random.default_rng([int(seed), 7])
        values = base.to_dict()
        lo, hi = ScriptVariation.RANGES["speed"]
        values["speed"] = float(lo + (hi - lo) * rng.uniform(*self.speed))
        for name in ("pause_hover", "pause_settle", "pause_grasp", "pause_release"):
            lo, hi = ScriptVariation.RANGES[name]
            values[name] = float(np.clip(lo + self.pause_scale * (values[name] - lo), lo, hi))
        return ScriptVariation(**values)


@dataclass
class RecordedDemo:
    """One recorded demonstration and how it went.

    demo: the `skills.Demonstration` (what a real recorder writes).
    configuration: the configuration it was recorded in.
    true_frames: ground-truth [base, carton, goal] (for evaluation only; never learned from).
    planned: (N, 3) the demonstrator's planned attractor positions.
    variation: the variation the demonstrator used.
    placement: `robot.execution.PlacementResult` of the recorded attempt.
    attempts: how many attempts it took (failed ones are discarded).
    seed: the variation seed of the recorded attempt.
    sim_time, wall_time: of the recorded attempt (s).
    """

    demo: object
    configuration: Configuration
    true_frames: list
    planned: np.ndarray
    variation: ScriptVariation
    placement: object
    attempts: int
    seed: int
    sim_time: float
    wall_time: float

    def summary(self) -> dict:
        return {"configuration": self.configuration.to_dict(), "seed": self.seed, "attempts": self.attempts,
                "samples": int(self.demo.n_samples), "sim_time": self.sim_time, "wall_time": self.wall_time,
                "placement": self.placement.to_dict(), "variation": self.variation.to_dict(),
                "perception_error_mm": [float(1e3 * np.linalg.norm(a.origin - b.origin))
                                        for a, b in zip(self.demo.frames[1:], self.true_frames[1:])]}


def perceive_frames(station, camera_configs=None, views=None, detector=None, *, faults=None, rng=None, report=None):
    """[base, carton, goal] from the station's cameras in its current state.

    Renders every camera of the station (`perception.capture_images`; build it with
    ``build_station(camera_configs=...)``), detects the AprilTags of the station's scenario
    (`robot.object_tags.tag_layout`) and fuses them (`perception.estimate_object_poses`). The base is the world frame. Raises
    perception's errors (e.g. `TagNotFoundError`), never a default pose.

    faults: `perception.faults.CameraFaults` applied to the images (and the cameras'
        believed poses) before detection, drawing from ``rng``.
    report: a dict to fill with what each frame came from: {object: {"tags", "cameras",
        "reprojection_px", "spread_mm", "spread_deg", "rejected_cameras": {camera: why}}}.
    """
    from perception import camera_views, capture_images, estimate_object_poses, upright_frame
    from perception.frames import UPRIGHT_CAMERA_DEG
    from perception.detect import detect_in_views
    from robot.object_tags import tag_layout
    from skills import Frame

    layout = tag_layout(station.scenario)

    if views is None:
        if camera_configs is None:
            raise DemonstratorError("perceive_frames needs the cameras' configs or views")
        views = camera_views(camera_configs)
    images = capture_images(station, cameras=list(views))
    if faults is not None:
        from perception.faults import apply_image_faults, miscalibrated_views

        if rng is None:
            raise DemonstratorError("perceive_frames with faults needs rng, a numpy Generator (seeded)")
        corners = None
        if faults.occlusion > 0:
            corners = {}
            for d in detect_in_views(images, views, layout=layout, detector=detector):
                corners.setdefault(d.camera, []).append(d.corners_px)
        images = apply_image_faults(images, faults, rng, tag_corners=corners)
        views = miscalibrated_views(views, faults, rng)
    # both objects stand upright: a camera that disagrees and alone sees one tilted is left out
    poses, detections = estimate_object_poses(images, views, objects=("carton", "goal"), layout=layout,
                                              detector=detector, upright_camera_deg=UPRIGHT_CAMERA_DEG)
    if report is not None:
        for name, pose in poses.items():
            report[name] = {"tags": list(pose.tag_ids), "cameras": list(pose.cameras),
                            "reprojection_px": pose.reprojection_px, "spread_mm": pose.spread_mm,
                            "spread_deg": pose.spread_deg, "rejected_cameras": dict(pose.rejected)}
    frames = [Frame.identity(3)] + [upright_frame(poses[n].X_WO, name=n) for n in ("carton", "goal")]
    return frames, detections


def trim_recording(times, sequence_end: float, rate_hz: float, tail: float = 0.25) -> int:
    """Number of leading samples to keep: up to ``tail`` s after the attractors end."""
    keep = np.flatnonzero(np.asarray(times) <= sequence_end + tail + 0.5 / rate_hz)
    return int(keep[-1] + 1) if keep.size else len(times)


class Demonstrator:
    """Records demonstrations in simulation (see the module docstring).

    Args:
        scenario: the `robot.scenario.Scenario`.
        rate_hz: recording rate of TCP pose and gripper (the attractors are streamed
            at the same rate, as the paper's ~20 Hz controller).
        style: the demonstrator's variation (`DemonstratorStyle`).
        camera_configs: cameras for perception (default `perception.cameras.default_camera_configs()`).
        max_attempts: attempts per demo before `DemonstratorError`.
        position_tol, tilt_tol_deg: when the demonstrator judges its own placement good.
    """

    def __init__(self, scenario: Scenario, *, rate_hz: float = 20.0, style: DemonstratorStyle | None = None,
                 camera_configs=None, max_attempts: int = 3, position_tol: float = 0.02,
                 tilt_tol_deg: float = 10.0):
        if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= 1000.0):
            raise DemonstratorError(f"rate_hz = {rate_hz}; record at 1-1000 Hz (the paper streams ~20 Hz)")
        if max_attempts < 1:
            raise DemonstratorError(f"max_attempts = {max_attempts}; at least one attempt is needed")
        from perception.cameras import camera_views, default_camera_configs
        from perception.detect import make_detector

        self.scenario = scenario
        self.rate_hz = float(rate_hz)
        self.style = style or DemonstratorStyle()
        self.camera_configs = list(camera_configs) if camera_configs is not None else default_camera_configs()
        self.views = camera_views(self.camera_configs)
        self.detector = make_detector()
        self.max_attempts = int(max_attempts)
        self.position_tol = float(position_tol)
        self.tilt_tol_deg = float(tilt_tol_deg)
        self._station = None
        self._plan_kwargs = None

    @property
    def plan_kwargs(self) -> dict:
        """The scenario's object and obstacles as the script takes them (`robot.scripted.object_plan_kwargs`)."""
        if self._plan_kwargs is None:
            from robot.scripted import object_plan_kwargs

            self._plan_kwargs = object_plan_kwargs(self.scenario)
        return self._plan_kwargs

    def build(self, configuration: Configuration, meshcat=None):
        """A station for ``configuration`` with this demonstrator's cameras."""
        from robot.station import build_station

        return build_station(self.scenario, configuration, camera_configs=self.camera_configs, meshcat=meshcat)

    def station_for(self, configuration: Configuration, meshcat=None):
        """This demonstrator's one station, reset to ``configuration`` (a new one with ``meshcat``).

        Built on first use and reset afterwards (`robot.station.Station.reset`), so recording
        or running many configurations does not rebuild the diagram or its renderers.
        """
        if meshcat is not None:
            return self.build(configuration, meshcat=meshcat)
        if self._station is None:
            self._station = self.build(configuration)
        else:
            self._station.reset(configuration)
        return self._station

    def plan(self, station, seed: int):
        """The demonstrator's plan from the station's *true* poses: (`ScriptedPlan`, variation)."""
        p, q = station.tcp_pose()
        _, carton, goal = station.task_frames()
        variation = self.style.variation(seed)
        return scripted_attractors(p, q, carton, goal, variation=variation, rate_hz=self.rate_hz,
                                   **self.plan_kwargs), variation

    def record(self, configuration: Configuration, seed: int, *, meshcat=None) -> RecordedDemo:
        """Record one demonstration in ``configuration``; variation seeds ``seed``, ``seed + 1000``, ..."""
        from robot.execution import evaluate_placement, execute
        from skills import Demonstration

        failures = []
        for attempt in range(self.max_attempts):
            s = int(seed) + 1000 * attempt
            station = self.station_for(configuration, meshcat=meshcat)
            faults = self.scenario.camera_faults if self.scenario.camera_faults.any_fault else None
            frames, _ = perceive_frames(station, self.camera_configs, self.views, self.detector, faults=faults,
                                        rng=np.random.default_rng([s, 31]))
            true_frames = station.task_frames()
            plan, variation = self.plan(station, s)
            log = execute(station, plan.sequence, log_rate=self.rate_hz, check=False)
            placement = evaluate_placement(station, position_tol=self.position_tol, tilt_tol_deg=self.tilt_tol_deg)
            if not placement.success:
                failures.append(f"attempt {attempt + 1} (seed {s}): error {100 * placement.position_error:.1f} cm, "
                                f"tilt {placement.tilt_deg:.0f} deg, released {placement.released}")
                continue
            n = trim_recording(log.times, plan.sequence.duration, self.rate_hz)
            command = np.array([plan.sequence.gripper[plan.sequence.index_at(t)] for t in log.times[:n]])
            demo = Demonstration(
                log.tcp_position[:n], frames,
                extras={"orientation": _continuous_quaternions(log.tcp_quaternion[:n]),
                        "gripper": log.gripper_width[:n, None], "gripper_command": command[:, None]},
                dt=1.0 / self.rate_hz)
            return RecordedDemo(demo=demo, configuration=configuration, true_frames=true_frames,
                                planned=np.array(plan.sequence.positions), variation=variation, placement=placement,
                                attempts=attempt + 1, seed=s, sim_time=log.sim_time, wall_time=log.wall_time)
        raise DemonstratorError(f"no successful demonstration in configuration {configuration.to_dict()} after "
                                f"{self.max_attempts} attempts: " + "; ".join(failures))

    def expert_positions(self, configuration: Configuration, start_position, start_quaternion, frames=None,
                         seed: int | None = None) -> np.ndarray:
        """The demonstrator's planned TCP path for a configuration, without simulating.

        The reference the paper compares test rollouts with ("automatically generated
        expert trajectories"): this demonstrator's average demo (`DemonstratorStyle.mean_variation`)
        unless ``seed`` is given. Not the calm `ScriptVariation()` default: with the default
        style its carry path lies ~4.5 cm below the demos' average (no vertical bulge, the least
        of its range), so a method that learns the demos' average would be scored for the gap.
        ``frames`` are [base, carton, goal] (default: the configuration's ground truth).
        """
        from robot.scenario import configuration_frames

        frames = frames if frames is not None else configuration_frames(self.scenario, configuration)
        variation = self.style.variation(seed) if seed is not None else self.style.mean_variation()
        plan = scripted_attractors(start_position, start_quaternion, frames[1], frames[2], variation=variation,
                                   rate_hz=self.rate_hz, **self.plan_kwargs)
        return np.array(plan.sequence.positions)


def _continuous_quaternions(q) -> np.ndarray:
    """Flip signs so consecutive quaternions (w, x, y, z) lie in one hemisphere (q and -q are one rotation)."""
    q = np.array(q, dtype=float)
    for k in range(1, len(q)):
        if np.dot(q[k], q[k - 1]) < 0:
            q[k] = -q[k]
    return q


def planned_demonstration(scenario: Scenario, configuration: Configuration, seed: int, *, rate_hz: float = 20.0,
                          style: DemonstratorStyle | None = None, start_position=None, start_quaternion=None):
    """A demonstration made from the demonstrator's *plan* alone (no physics, ground-truth frames).

    For tests and quick experiments: the planned attractor positions stand in for the
    recorded TCP positions, their orientations and gripper commands for the recorded
    extras (the measured width is the command, clipped to the object's grasp width while
    closed). Recorded demos (`Demonstrator.record`) are what the pipeline learns from.
    """
    from robot.scenario import configuration_frames
    from robot.scripted import object_plan_kwargs
    from skills import Demonstration

    style = style or DemonstratorStyle()
    frames = configuration_frames(scenario, configuration)
    if start_position is None:
        start_position, start_quaternion = home_tcp_pose(scenario)
    plan = scripted_attractors(start_position, start_quaternion, frames[1], frames[2],
                               variation=style.variation(seed), rate_hz=rate_hz, **object_plan_kwargs(scenario))
    s = plan.sequence
    width = np.maximum(np.asarray(s.gripper, float), scenario.object.grasp_width)
    return Demonstration(np.array(s.positions), frames,
                         extras={"orientation": _continuous_quaternions(s.quaternions), "gripper": width[:, None],
                                 "gripper_command": np.array(s.gripper)[:, None]}, dt=1.0 / rate_hz)


_HOME: dict = {}


def home_tcp_pose(scenario: Scenario):
    """TCP position (3,) and quaternion (4, w x y z) at the scenario's home joint positions ``q0``."""
    key = tuple(scenario.q0)
    if key not in _HOME:
        from pydrake.multibody.plant import MultibodyPlant

        from robot.panda import TCP_FRAME, add_panda

        plant = MultibodyPlant(time_step=0.0)
        add_panda(plant, arm_only=True)
        plant.Finalize()
        ctx = plant.CreateDefaultContext()
        plant.SetPositions(ctx, np.asarray(scenario.q0, float))
        X = plant.CalcRelativeTransform(ctx, plant.world_frame(), plant.GetFrameByName(TCP_FRAME))
        _HOME[key] = (X.translation().copy(), X.rotation().ToQuaternion().wxyz())
    return _HOME[key]
