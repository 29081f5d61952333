"""A trained re-shelving skill, live in Meshcat: frames, demonstrations, rollout, relevance, gripper.

    inspector = Inspector(skill, scenario, demos, meshcat=start_meshcat())
    inspector.serve()            # until the "Quit" button; or drive it: set_sliders(...), poll()

The scene is the station of `robot.station` in a configuration the sliders set (carton x, y and
yaw on the table; the goal's x, y and yaw on its board). Every change rolls the skill out again from the
Panda's home pose and redraws, under ``/inspect``:

- ``frames/<name>``: each task frame as a labelled triad;
- ``demos/<frame>/<k>``: demonstration k carried into the current frames, once per frame: its
  positions local to that frame, placed at the frame's current pose (the spread of a frame's copies
  shows how much that frame explains the demos where they are tight);
- ``rollout/path``, ``rollout/tube``: the rollout and a tube of its predictive std: the radius is
  2 std of the predicted step over one second (2 std x the skill's steps per second), so a wide
  tube marks where the policies are unsure which way to go;
- ``attractors``: the attractors execution tracks, each coloured by the frame relevance of its
  rollout step (`FRAME_RGB` mixed by the weights);
- ``gripper/close``, ``gripper/open``: where the hand closes on the carton and opens over the goal.

The "Execute" button runs the skill in the scene as a trial (perceived frames, closed loop, as
`tpgp reshelve` does) and writes its Meshcat recording; "Quit" (or Ctrl-C) ends `serve`.
"""

from __future__ import annotations

import math
import pathlib
import time
from dataclasses import dataclass, field

import numpy as np

from .base import FRAME_CHOICES, GRIPPER_THRESHOLD, ReshelvingError

__all__ = ["Inspector", "InspectorView", "FRAME_RGB", "SLIDERS"]

ROOT = "/inspect"
# One colour per task frame: triad labels, demo copies and the relevance colouring of the attractors.
FRAME_RGB = {"base": (0.95, 0.55, 0.05), "carton": (0.10, 0.40, 1.00), "goal": (0.10, 0.75, 0.25)}
EXECUTE, QUIT = "Execute (E)", "Quit (Q)"
SLIDERS = ("carton x (m)", "carton y (m)", "carton yaw (deg)", "goal along board (m)", "goal into board (m)",
           "goal yaw (deg)")


@dataclass
class InspectorView:
    """What one redraw showed: the configuration, the rollout and how long each part took (s)."""

    configuration: object
    frames: list
    positions: np.ndarray
    std: np.ndarray
    relevance: np.ndarray
    attractors: np.ndarray
    attractor_relevance: np.ndarray
    gripper: np.ndarray
    timings: dict = field(default_factory=dict)


def carried_demo(demo, frame_index: int, frame) -> np.ndarray:
    """Demo positions local to its frame ``frame_index``, placed at ``frame`` (a `skills.Frame`)."""
    return frame.to_global(demo.frames[frame_index].to_local(demo.positions))


class Inspector:
    """Live Meshcat view of `skill` in `scenario`; sliders move the carton and the goal (x, y, yaw each).

    skill: a `ReshelvingSkill` (TPGP). demos: its policy demonstrations (frames [base, carton,
    goal]), drawn in the current frames; empty to draw none. configuration: where to start (the
    scenario's configuration of ``seed`` by default). out: where "Execute" writes recordings.
    """

    def __init__(self, skill, scenario, demos=(), *, meshcat, configuration=None, out="out/inspect",
                 cameras=None, seed: int = 0):
        from perception.cameras import default_camera_configs
        from robot.scenario import sample_configuration
        from robot.station import build_station

        if skill.settings.method != "tpgp":
            raise ReshelvingError("tpgp inspect needs a TPGP skill (it draws the rollout's std and frame relevance)")
        self.skill, self.scenario, self.meshcat = skill, scenario, meshcat
        self.demos = list(demos)
        self.out = pathlib.Path(out)
        self.seed = int(seed)
        config = configuration if configuration is not None else sample_configuration(self.seed, scenario)
        self.cameras = list(cameras) if cameras is not None else default_camera_configs()
        self.station = build_station(scenario, config, meshcat=meshcat, camera_configs=self.cameras)
        self.p0, self.q0 = self.station.tcp_pose()
        self.view: InspectorView | None = None
        self._drawn = {}  # frame name -> the pose (4x4) its triad and demo copies are drawn at
        self.executions = 0
        self.results = []  # the `TrialResult` of each execution, in order
        self._clicks = {EXECUTE: 0, QUIT: 0}
        self._add_controls(config)
        self._last = self._slider_values()
        self.update(config)

    # ------------------------------------------------------------------ controls
    def _add_controls(self, config) -> None:
        s = self.scenario.sampling
        m = self.meshcat
        # the sampling region with a margin: the sliders may leave what the demos covered, on purpose
        wide = lambda lo, hi, margin: (lo - margin, hi + margin)
        spec = {
            SLIDERS[0]: (*wide(*s.carton_x, 0.1), 0.005, config.carton_xy[0]),
            SLIDERS[1]: (*wide(*s.carton_y, 0.1), 0.005, config.carton_xy[1]),
            SLIDERS[2]: (-180.0, 180.0, 1.0, math.degrees(config.carton_yaw)),
            SLIDERS[3]: (*wide(*s.goal_along_board, 0.1), 0.005, config.goal_along_board),
            SLIDERS[4]: (-0.12, 0.12, 0.005, config.goal_on_board(self.scenario)[1]),
            SLIDERS[5]: (-90.0, 90.0, 1.0, math.degrees(config.goal_yaw)),
        }
        for name, (lo, hi, step, value) in spec.items():
            m.AddSlider(name, lo, hi, step, float(np.clip(value, lo, hi)))
        m.AddButton(EXECUTE, "KeyE")
        m.AddButton(QUIT, "KeyQ")

    def _slider_values(self) -> tuple:
        return tuple(round(self.meshcat.GetSliderValue(n), 6) for n in SLIDERS)

    def set_sliders(self, carton_xy=None, carton_yaw_deg=None, goal_along_board=None, goal_into_board=None,
                    goal_yaw_deg=None) -> None:
        """Move sliders as a user would (the next `poll` redraws)."""
        if carton_xy is not None:
            self.meshcat.SetSliderValue(SLIDERS[0], float(carton_xy[0]))
            self.meshcat.SetSliderValue(SLIDERS[1], float(carton_xy[1]))
        if carton_yaw_deg is not None:
            self.meshcat.SetSliderValue(SLIDERS[2], float(carton_yaw_deg))
        if goal_along_board is not None:
            self.meshcat.SetSliderValue(SLIDERS[3], float(goal_along_board))
        if goal_into_board is not None:
            self.meshcat.SetSliderValue(SLIDERS[4], float(goal_into_board))
        if goal_yaw_deg is not None:
            self.meshcat.SetSliderValue(SLIDERS[5], float(goal_yaw_deg))

    def configuration(self, values=None):
        """The `Configuration` the sliders (or ``values``, in `SLIDERS` order) describe."""
        from robot.scenario import Configuration

        x, y, yaw, along, into, goal_yaw = values if values is not None else self._slider_values()
        return Configuration((x, y), math.radians(yaw), along, goal_into_board=into, goal_yaw=math.radians(goal_yaw))

    def poll(self) -> str | None:
        """Act on the controls once: "update" after a slider moved, "execute", "quit" or None."""
        for name in (QUIT, EXECUTE):
            clicks = self.meshcat.GetButtonClicks(name)
            if clicks > self._clicks[name]:
                self._clicks[name] = clicks
                if name == QUIT:
                    return "quit"
                self.execute()
                return "execute"
        values = self._slider_values()
        if values != self._last:
            self._last = values
            self.update(self.configuration(values))
            return "update"
        return None

    def serve(self, period: float = 0.02) -> None:
        """Poll the controls every ``period`` s until "Quit" or Ctrl-C."""
        try:
            while self.poll() != "quit":
                time.sleep(period)
        except KeyboardInterrupt:
            pass

    # ------------------------------------------------------------------ drawing
    def update(self, configuration) -> InspectorView:
        """Place the scene in ``configuration``, roll the skill out and redraw everything."""
        from robot.visualization import draw_path, draw_points, draw_triad, draw_tube

        t0 = time.perf_counter()
        st = self.station
        st.place(configuration)  # no simulation: the scene is shown as placed
        st.visualizer.ForcedPublish(st.visualizer.GetMyContextFromRoot(st.context))
        frames3 = st.task_frames()
        t1 = time.perf_counter()
        seq, out = self.skill.attractors(self.p0, self.q0, frames3)
        t2 = time.perf_counter()
        m, names = self.meshcat, self.skill.frame_names
        for i, (name, frame) in enumerate(zip(FRAME_CHOICES, frames3)):
            X = np.eye(4)
            X[:3, :3], X[:3, 3] = frame.rotation, frame.origin
            if name in self._drawn and np.array_equal(self._drawn[name], X):
                continue  # this frame did not move: its triad and demo copies stay as they are
            self._drawn[name] = X
            draw_triad(m, f"{ROOT}/frames/{name}", X, length=0.1 if name != "base" else 0.15, label=name,
                       label_rgb=FRAME_RGB[name])
            if name in names:
                for k, demo in enumerate(self.demos):
                    draw_path(m, f"{ROOT}/demos/{name}/{k}", carried_demo(demo, i, frame), FRAME_RGB[name],
                              width=1.0, opacity=0.35)
        P, std = np.asarray(out.positions), np.asarray(out.std)
        radius = 2.0 * np.sqrt((std ** 2).mean(axis=1)) * self.skill.settings.rate_hz
        draw_tube(m, f"{ROOT}/rollout/path", P, 0.003, (0.1, 0.1, 0.1), opacity=1.0, sides=6)
        draw_tube(m, f"{ROOT}/rollout/tube", P, radius, (0.85, 0.1, 0.85), opacity=0.3)
        # each attractor takes the relevance of the rollout step it came from (dwells repeat a step)
        w = np.asarray(out.relevance, float)[out.attractor_step]
        rgb = w @ np.array([FRAME_RGB[n] for n in names])
        A = np.asarray(seq.positions, float)
        draw_points(m, f"{ROOT}/attractors", A, rgb, point_size=0.012)
        closed = np.asarray(seq.gripper) < GRIPPER_THRESHOLD
        self._draw_gripper(A, closed)
        t3 = time.perf_counter()
        self.view = InspectorView(configuration, frames3, P, std, np.asarray(out.relevance), A, w, closed,
                                  {"scene": t1 - t0, "rollout": t2 - t1, "draw": t3 - t2, "total": t3 - t0})
        return self.view

    def _draw_gripper(self, A, closed) -> None:
        from pydrake.geometry import Rgba, Sphere
        from pydrake.math import RigidTransform

        m = self.meshcat
        changes = np.flatnonzero(np.diff(closed.astype(int)))
        for name, rgba, k in (("close", Rgba(0.9, 0.15, 0.1, 0.9), next((c + 1 for c in changes if closed[c + 1]), None)),
                              ("open", Rgba(0.1, 0.8, 0.2, 0.9), next((c + 1 for c in changes if not closed[c + 1]), None))):
            path = f"{ROOT}/gripper/{name}"
            if k is None:
                m.Delete(path)
                continue
            m.SetObject(path, Sphere(0.015), rgba)
            m.SetTransform(path, RigidTransform(A[k]))

    # ------------------------------------------------------------------ execution
    def execute(self):
        """Run the skill in the current configuration as a trial and record it; returns the `TrialResult`."""
        from .trial import run_trial

        config = self.configuration()
        self.executions += 1
        path = self.out / f"inspect_{self.executions}.html"
        result = run_trial(self.skill, self.scenario, self.executions - 1, self.seed, station=self.station,
                           configuration=config, record_path=str(path), cameras=self.cameras)
        self.results.append(result)
        verdict = "success" if result.success else f"FAILED ({result.failure_reason})"
        print(f"execution {self.executions}: {verdict}; position error "
              f"{100 * (result.position_error or float('nan')):.2f} cm; recording {result.recording}", flush=True)
        # back to the configuration the sliders show, with the drawings of before
        self.update(config)
        return result
