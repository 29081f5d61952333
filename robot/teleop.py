"""Teaching in the browser: Meshcat sliders and keys drive the impedance controller's attractor.

As in the manipulation course's pose-slider teleoperation, Drake's `MeshcatPoseSliders` puts six
sliders (roll, pitch, yaw, x, y, z), each with a pair of keys, in Meshcat's control panel. A
`Teacher` reads them once per control period, moves the station's attractor towards that pose
(at most ``max_speed`` and ``max_angular_speed``, so a dragged slider does not yank the arm) and
simulates one period. Buttons, each with a key, open and close the gripper, start and end a
demonstration, discard one, sample a new scene and quit:

    teacher = Teacher(scenario, start_meshcat(), out="taught.npz", seed=0)
    teacher.run()                      # until Quit; each ended demonstration is saved at once

A demonstration records what `robot.demonstrator.Demonstrator` records: before it, the frames
[base, carton, goal] perceived from the AprilTags (`perceive_frames`); during it, at ``rate_hz``,
the TCP position and orientation, the measured gripper width and the gripper command. The file
is a `skills` demonstration set (`skills.save_demonstrations`), so `tpgp reshelve --demos-file`
and `skills.load_demonstrations` read it.

x, y, z are the attractor's position in the world (the robot base); roll, pitch, yaw turn the hand
from its home orientation (pointing down) about the world's x, y and z axes. A test drives the
same code path: `Meshcat.SetSliderValue` moves a slider, and a click reaches `step` through
Meshcat's button counts as a browser's does (or call the actions, e.g. `toggle_gripper`, directly).
"""

from __future__ import annotations

import math
import os

import numpy as np

from robot.attractors import GRIPPER_CLOSED, GRIPPER_OPEN, AttractorSequence
from robot.scenario import Configuration, Scenario, sample_configuration

__all__ = ["TeachError", "BUTTONS", "SLIDER_KEYS", "Teacher", "check_demo_file"]


class TeachError(ValueError):
    """A teaching action cannot be done now, or its input is unusable; the message says what to do."""


# action -> (the button's label in Meshcat, its key as a KeyboardEvent.code). Meshcat hears every key
# pressed in the page, those typed into a slider's box too: no key here is one a number is typed with
# (Enter, Backspace, digits, '.', '-').
BUTTONS = {
    "gripper": ("Open/close gripper [Space]", "Space"),
    "demonstration": ("Start/end demonstration [R]", "KeyR"),
    "discard": ("Discard demonstration [X]", "KeyX"),
    "new_scene": ("New scene [N]", "KeyN"),
    "quit": ("Quit [Escape]", "Escape"),
}
# slider -> (decrement key, increment key): MeshcatPoseSliders' defaults
SLIDER_KEYS = {"roll": ("Q", "E"), "pitch": ("S", "W"), "yaw": ("A", "D"), "x": ("J", "L"), "y": ("K", "I"),
               "z": ("U", "O")}

# Slider limits, roll pitch yaw (rad, from the home orientation) then x y z (m, world): the table top
# is z = 0, the shelf stands at y ~ 0.5.
_LOWER = np.array([-math.pi / 2, -math.pi / 2, -math.pi, 0.10, -0.60, 0.02])
_UPPER = np.array([math.pi / 2, math.pi / 2, math.pi, 0.85, 0.70, 0.90])
_STEP = np.array([0.01, 0.01, 0.01, 0.002, 0.002, 0.002])


class Teacher:
    """A live station that a person teaches through Meshcat (see the module docstring).

    Args:
        scenario: the `robot.scenario.Scenario` to teach in.
        meshcat: the Drake Meshcat whose controls are read (`robot.visualization.start_meshcat`).
        out: the `.npz` file every ended demonstration is saved to (all of them, rewritten at once);
            None keeps them in `demonstrations` only.
        seed: scene k is ``sample_configuration(seed + k)``; scene 0 is the first.
        demonstrations: demonstrations taught before (e.g. loaded from ``out``); new ones follow them.
        rate_hz: control and recording rate (the simulated demonstrator's 20 Hz by default).
        camera_configs: the cameras that perceive the frames (default: perception's).
        max_speed, max_angular_speed: how fast the attractor follows the sliders (m/s, rad/s).
        realtime: the simulator's target real-time rate (1: live; 0: as fast as it can).
        log: where status lines go (a callable taking one string).
    """

    def __init__(self, scenario: Scenario, meshcat, *, out=None, seed: int = 0, demonstrations=(),
                 rate_hz: float = 20.0, camera_configs=None, max_speed: float = 0.15,
                 max_angular_speed: float = 1.0, realtime: float = 1.0, log=print):
        from perception.cameras import camera_views, default_camera_configs
        from perception.detect import make_detector
        from pydrake.visualization import MeshcatPoseSliders

        from robot.station import build_station

        if meshcat is None:
            raise TeachError("Teacher needs a Meshcat (robot.visualization.start_meshcat()) to read its controls from")
        for name, value, lo, hi in (("rate_hz", rate_hz, 1.0, 1000.0), ("max_speed", max_speed, 1e-3, 2.0),
                                    ("max_angular_speed", max_angular_speed, 1e-3, 10.0), ("realtime", realtime, 0.0, 100.0)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
                raise TeachError(f"{name} = {value!r}; pass a number in [{lo:g}, {hi:g}]")
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise TeachError(f"seed = {seed!r}; pass a whole number >= 0")
        self.out = check_demo_file(out) if out is not None else None
        self.scenario = scenario
        self.meshcat = meshcat
        self.seed = int(seed)
        self.rate_hz = float(rate_hz)
        self.max_speed = float(max_speed)
        self.max_angular_speed = float(max_angular_speed)
        self.log = log
        self.demonstrations = list(demonstrations)
        self._n_before = len(self.demonstrations)
        self.camera_configs = list(camera_configs) if camera_configs is not None else default_camera_configs()
        self._views = camera_views(self.camera_configs)
        self._detector = make_detector()
        self.scene_index = 0
        self.station = build_station(scenario, self.configuration(0), camera_configs=self.camera_configs,
                                     meshcat=meshcat)
        self.station.simulator.set_target_realtime_rate(float(realtime))
        X_WT = self.station.X_WT()
        self._R_home = X_WT.rotation()
        self._p_home = X_WT.translation().copy()
        self.sliders = MeshcatPoseSliders(meshcat, initial_pose=self._slider_pose_home(), lower_limit=_LOWER,
                                          upper_limit=_UPPER, step=_STEP)
        self._slider_context = self.sliders.CreateDefaultContext()
        self._clicks = {}
        for action, (label, key) in BUTTONS.items():
            meshcat.AddButton(label, key)
            self._clicks[action] = meshcat.GetButtonClicks(label)
        self.quit_requested = False
        self._home()

    # ------------------------------------------------------------------ state
    def configuration(self, k: int) -> Configuration:
        """The configuration of scene ``k`` (``sample_configuration(seed + k)``)."""
        return sample_configuration(self.seed + int(k), self.scenario)

    @property
    def recording(self) -> bool:
        """Whether a demonstration is running."""
        return self._samples is not None

    @property
    def gripper_command(self) -> float:
        """The commanded finger opening (m): `GRIPPER_OPEN` or `GRIPPER_CLOSED`."""
        return self._gripper

    @property
    def attractor(self) -> tuple[np.ndarray, np.ndarray]:
        """The attractor now streamed: position (3,) and quaternion (4, w x y z) in the world."""
        return self._p.copy(), self._R.ToQuaternion().wxyz()

    def target_pose(self):
        """The pose the sliders command now (`RigidTransform` of the TCP in the world)."""
        from pydrake.math import RigidTransform

        X = self.sliders.get_output_port().Eval(self._slider_context)
        return RigidTransform(X.rotation() @ self._R_home, X.translation())

    def _slider_pose_home(self):
        from pydrake.math import RigidTransform

        return RigidTransform(self._p_home)

    def _home(self) -> None:
        """Attractor and sliders at the TCP's home pose, gripper open, no demonstration running."""
        self._p, self._R = self._p_home.copy(), self._R_home
        self._gripper = GRIPPER_OPEN
        self._samples = None
        self._frames = None
        self.sliders.SetPose(self._slider_pose_home())
        self.meshcat.Delete("/teach")
        self._stream()

    # ------------------------------------------------------------------ the loop
    def run(self, max_steps: int | None = None) -> None:
        """Step until Quit is pressed (or ``max_steps`` periods); a refused action is logged, not raised."""
        n = 0
        while not self.quit_requested and (max_steps is None or n < max_steps):
            try:
                self.step()
            except TeachError as e:
                self.log(f"refused: {e}")
            n += 1

    def step(self) -> None:
        """One control period: act on new button clicks, move the attractor towards the sliders'
        pose, record a sample if a demonstration runs, simulate 1 / rate_hz s.

        Raises `TeachError` when a clicked action cannot be done now (the clicks after it are
        acted on in the next step).
        """
        self.poll()
        if self.quit_requested:
            return
        self._follow(self.target_pose(), 1.0 / self.rate_hz)
        self._stream()
        if self._samples is not None:
            self._record_sample()
        self.station.simulator.AdvanceTo(self.station.time + 1.0 / self.rate_hz)

    def poll(self) -> None:
        """Act on the buttons clicked (or their keys pressed) since the last poll, in a fixed order."""
        for action, (label, _) in BUTTONS.items():
            clicks = self.meshcat.GetButtonClicks(label)
            while self._clicks[action] < clicks:
                self._clicks[action] += 1
                self._act(action)

    def _act(self, action: str) -> None:
        {"gripper": self.toggle_gripper, "demonstration": self.toggle_demonstration,
         "discard": self.discard, "new_scene": self.new_scene, "quit": self.quit}[action]()

    def _follow(self, X_target, dt: float) -> None:
        """Move the attractor towards ``X_target`` by at most max_speed * dt and max_angular_speed * dt."""
        from pydrake.math import RotationMatrix
        from pydrake.common.eigen_geometry import AngleAxis

        dp = X_target.translation() - self._p
        dist = float(np.linalg.norm(dp))
        reach = self.max_speed * dt
        self._p = self._p + (dp if dist <= reach else dp * (reach / dist))
        R_AT = self._R.inverse() @ X_target.rotation()
        aa = R_AT.ToAngleAxis()
        turn = self.max_angular_speed * dt
        if aa.angle() <= turn:
            self._R = X_target.rotation()
        else:
            self._R = self._R @ RotationMatrix(AngleAxis(turn, aa.axis()))

    def _stream(self) -> None:
        seq = AttractorSequence.hold(self._p, self._R.ToQuaternion().wxyz(), self._gripper, rate_hz=self.rate_hz)
        self.station.load_attractors(seq)
        self._draw_attractor()

    # ------------------------------------------------------------------ actions
    def toggle_gripper(self) -> None:
        """Close the open gripper, open the closed one (the hand then carries the carton's load)."""
        self._gripper = GRIPPER_CLOSED if self._gripper > 0.5 * GRIPPER_OPEN else GRIPPER_OPEN
        self._stream()
        self.log(f"gripper {'closing' if self._gripper == GRIPPER_CLOSED else 'opening'}")

    def toggle_demonstration(self):
        """Start a demonstration, or end the running one (returns it then)."""
        return self.end_demonstration() if self.recording else self.start_demonstration()

    def start_demonstration(self) -> list:
        """Perceive the frames from the AprilTags and start recording; returns [base, carton, goal]."""
        from perception.errors import PerceptionError

        from robot.demonstrator import perceive_frames

        if self.recording:
            raise TeachError("a demonstration is already running; end it (R) or discard it (X) first")
        faults = self.scenario.camera_faults if self.scenario.camera_faults.any_fault else None
        try:
            frames, _ = perceive_frames(self.station, self.camera_configs, self._views, self._detector, faults=faults,
                                        rng=np.random.default_rng([self.seed + self.scene_index, len(self.demonstrations), 31]))
        except PerceptionError as e:
            raise TeachError(f"the frames could not be perceived ({e}); move the hand away from the carton and the "
                             "goal so the cameras see their tags, then start again") from None
        # the cameras took wall time; pace real time from here, not by catching up
        self.station.simulator.ResetStatistics()
        self._frames, self._samples = frames, []
        self.meshcat.Delete("/teach/path")
        n = len(self.demonstrations) + 1
        c, g = frames[1].origin, frames[2].origin
        self.log(f"demonstration {n} started: carton perceived at ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m, "
                 f"goal at ({g[0]:.3f}, {g[1]:.3f}, {g[2]:.3f}) m")
        return frames

    def end_demonstration(self):
        """Stop recording; returns the `skills.Demonstration` (saved to ``out`` if given).

        Raises `TeachError` if none is running, or if it is too short to learn from (it is then
        discarded).
        """
        from robot.demonstrator import _continuous_quaternions
        from skills import Demonstration
        from skills.demos import MIN_SAMPLES

        if not self.recording:
            raise TeachError("no demonstration is running; start one (R) first")
        samples, frames = self._samples, self._frames
        self._samples, self._frames = None, None
        if len(samples) < MIN_SAMPLES:
            raise TeachError(f"the demonstration has {len(samples)} samples; a demonstration needs at least "
                             f"{MIN_SAMPLES} ({MIN_SAMPLES / self.rate_hz:.1f} s), so it was discarded: start again")
        p, q, width, command = (np.array(c, float) for c in zip(*samples))
        demo = Demonstration(p, frames, extras={"orientation": _continuous_quaternions(q), "gripper": width[:, None],
                                                "gripper_command": command[:, None]}, dt=1.0 / self.rate_hz)
        self.demonstrations.append(demo)
        closed = "" if (command < 0.5 * GRIPPER_OPEN).any() else " (the gripper never closed)"
        where = f"; saved to {self.save()}" if self.out is not None else ""
        self.log(f"demonstration {len(self.demonstrations)} ended: {len(p)} samples, {len(p) / self.rate_hz:.1f} s"
                 f"{closed}{where}")
        return demo

    def discard(self) -> None:
        """Drop the running demonstration, or else the last one taught in this session."""
        if self.recording:
            self._samples, self._frames = None, None
            self.meshcat.Delete("/teach/path")
            self.log("the running demonstration was discarded")
            return
        if len(self.demonstrations) <= self._n_before:
            raise TeachError("no demonstration of this session to discard")
        self.demonstrations.pop()
        if self.out is not None:
            if self.demonstrations:
                self.save()
            elif os.path.exists(self.out):
                os.remove(self.out)
        self.log(f"demonstration {len(self.demonstrations) + 1} discarded; {len(self.demonstrations)} left")

    def new_scene(self) -> Configuration:
        """Reset the station to the next sampled configuration, the arm at home; returns it."""
        if self.recording:
            raise TeachError("a demonstration is running; end it (R) or discard it (X) first")
        self.scene_index += 1
        configuration = self.configuration(self.scene_index)
        self.station.reset(configuration)
        self._home()
        self.station.simulator.ResetStatistics()
        self.log(f"scene {self.scene_index}: configuration seed {configuration.seed}")
        return configuration

    def quit(self) -> None:
        """End the session (a running demonstration is discarded)."""
        if self.recording:
            self._samples, self._frames = None, None
            self.log("quitting: the running demonstration was discarded")
        self.quit_requested = True

    def close(self) -> None:
        """Take the sliders, buttons and drawings out of Meshcat (the station stays)."""
        self.sliders.Delete()
        for label, _ in BUTTONS.values():
            self.meshcat.DeleteButton(label)
        self.meshcat.Delete("/teach")

    # ------------------------------------------------------------------ recording
    def _record_sample(self) -> None:
        p, q = self.station.tcp_pose()
        self._samples.append((p, q, self.station.gripper_width(), self._gripper))
        if len(self._samples) % 5 == 1:
            self._draw_path()

    def save(self, path=None) -> str:
        """Write every demonstration to ``path`` (default ``out``) at once; returns the path."""
        from robot.demonstrator import FRAME_NAMES
        from skills import save_demonstrations

        path = check_demo_file(path if path is not None else self.out)
        if not self.demonstrations:
            raise TeachError("there is no demonstration to save yet; teach one first")
        folder, name = os.path.split(os.path.abspath(path))
        os.makedirs(folder, exist_ok=True)
        tmp = os.path.join(folder, f".{name}.part.npz")  # numpy adds .npz to a name without it
        try:
            save_demonstrations(tmp, self.demonstrations, frame_names=FRAME_NAMES)
            os.replace(tmp, path)
        except OSError as e:
            raise TeachError(f"{path} could not be written ({e.strerror or e}); pass another --out") from None
        return path

    # ------------------------------------------------------------------ drawing
    def _draw_attractor(self) -> None:
        from pydrake.geometry import Rgba, Sphere
        from pydrake.math import RigidTransform

        if not self.meshcat.HasPath("/teach/attractor"):
            self.meshcat.SetObject("/teach/attractor", Sphere(0.012), Rgba(0.1, 0.8, 0.2, 0.6))
        self.meshcat.SetTransform("/teach/attractor", RigidTransform(self._R, self._p))

    def _draw_path(self) -> None:
        from pydrake.geometry import Rgba

        P = np.array([s[0] for s in self._samples]).T
        if P.shape[1] > 1:
            self.meshcat.SetLine("/teach/path", P, 2.0, Rgba(0.9, 0.4, 0.1, 1.0))


def check_demo_file(path) -> str:
    """``path`` as a string if a demonstration set can be written there, else `TeachError`."""
    try:
        text = os.fspath(path)
    except TypeError:
        raise TeachError(f"output path {path!r} is not a path; pass a FILE.npz") from None
    if not text or "\0" in text:
        raise TeachError(f"output path {text!r}: pass the path of a FILE.npz")
    if os.path.isdir(text):
        raise TeachError(f"{text} is a folder; pass the path of a FILE.npz to save the demonstrations in")
    if not text.endswith(".npz"):
        raise TeachError(f"{text}: a demonstration set is an .npz file; pass a path ending in .npz")
    from skills.paths import unwritable_reason

    why = unwritable_reason(os.path.dirname(os.path.abspath(text)))
    if why:
        raise TeachError(f"{text}: {why}; pass another path")
    return text
