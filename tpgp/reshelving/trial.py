"""One trial: perceive a new configuration, roll the skill out, IK-check and execute it, judge it."""

from __future__ import annotations

import math
import os
import time
import traceback
from dataclasses import asdict, dataclass

import numpy as np

from .base import GRIPPER_THRESHOLD, SUCCESS_POSITION_TOL, SUCCESS_TILT_TOL_DEG
from .skill import ReshelvingSkill, goals_global

# ------------------------------------------------------------------------------------------ trials
@dataclass
class TrialResult:
    """One execution of the skill in a new configuration (JSON-ready through `to_dict`)."""

    index: int
    seed: int
    configuration: dict
    success: bool = False
    position_error: float | None = None
    tilt_deg: float | None = None
    failure_reason: str | None = None
    placement: dict | None = None
    frames_source: str = "perception"
    perceived_frames: list | None = None
    perception_error_mm: list | None = None
    perception_error_deg: list | None = None
    ik_checked: bool = False
    n_attractors: int = 0
    goal_distance: list | None = None
    frechet: float | None = None
    sim_time: float = 0.0
    wall_time: float = 0.0
    recording: str | None = None
    perception: dict | None = None
    disturbances: list | None = None
    events: list | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def _failure_reason(p) -> str | None:
    if p.success:
        return None
    parts = []
    if not p.released:
        parts.append("not released")
    if not p.on_board:
        parts.append(f"not resting on the goal board (height error {100 * p.height_error:.1f} cm, "
                     f"speed {p.speed:.3f} m/s)")
    if not p.upright:
        parts.append(f"tilted {p.tilt_deg:.0f} deg (limit {p.tilt_tol_deg:.0f})")
    if p.position_error > p.position_tol:
        parts.append(f"{100 * p.position_error:.1f} cm from the goal (limit {100 * p.position_tol:.0f})")
    if not p.robot_clear:
        parts.append(f"robot not clear of the carton ({1000 * p.clearance:.0f} mm)")
    return "; ".join(parts) or "placement failed"


def frames_to_json(frames) -> list:
    return [{"origin": f.origin.tolist(), "yaw_deg": float(np.degrees(math.atan2(f.rotation[1, 0], f.rotation[0, 0])))}
            for f in frames]


def perceive_configuration(scenario, configuration, camera_configs=None, views=None, detector=None, demonstrator=None):
    """Perceived [base, carton, goal], ground-truth frames and the home TCP pose for a configuration.

    demonstrator: perceive with its cameras in its one station (reset), instead of a new one.
    """
    from perception.cameras import default_camera_configs
    from robot.demonstrator import perceive_frames
    from robot.station import build_station

    if demonstrator is not None and demonstrator.scenario is scenario:
        camera_configs, views, detector = demonstrator.camera_configs, demonstrator.views, demonstrator.detector
        station = demonstrator.station_for(configuration)
    else:
        camera_configs = camera_configs if camera_configs is not None else default_camera_configs()
        station = build_station(scenario, configuration, camera_configs=camera_configs)
    frames, _ = perceive_frames(station, camera_configs, views, detector)
    p, q = station.tcp_pose()
    return frames, station.task_frames(), p, q


def run_trial(skill: ReshelvingSkill, scenario, index: int, seed: int, *, demonstrator=None, perceived=None,
              meshcat=None, record_path=None, execute_kwargs=None, faults: dict | None = None,
              closed_loop: bool = True, station=None, configuration=None, cameras=None) -> TrialResult:
    """Sample configuration `seed`, perceive, generate, IK-check, execute, judge. Never raises.

    perceived: optional (frames3, true_frames3) from an earlier `perceive_configuration` of the
    same configuration (a study shares them between settings); otherwise perceived here.
    meshcat: show the trial in this Meshcat (attractors drawn); with `record_path`, the
    episode is also written there as a standalone HTML (`robot.visualization`).
    faults: {"camera": `perception.faults.CameraFaults` fields, "push": `robot.disturbances.Push`
    fields, "move_carton": m}, drawn from a generator seeded by the trial's seed.
    closed_loop: when it perceives itself, re-perceive at the hover before the grasp and re-plan
    if a frame moved, and retry a grasp that closed on nothing (`execute_closed_loop`).
    station, configuration, cameras: run in this built station (reset; its Meshcat, if any, shows
    and records the trial), in this configuration instead of sampling one, with these cameras.
    """
    from robot.scenario import sample_configuration

    t_wall = time.perf_counter()
    config = configuration if configuration is not None else sample_configuration(int(seed), scenario)
    result = TrialResult(index=int(index), seed=int(seed), configuration=config.to_dict())
    disturbance = None
    try:
        from robot.execution import evaluate_placement, execute
        from robot.station import build_station

        cams = cameras if cameras is not None else (demonstrator.camera_configs if demonstrator is not None else None)
        reuse = demonstrator is not None and meshcat is None and demonstrator.scenario is scenario
        if station is not None:
            station.reset(config)
            meshcat, reuse = station.meshcat, True
        elif reuse:
            station = demonstrator.station_for(config)  # one station per demonstrator, reset per trial
        if perceived is None:
            if not reuse:
                station = build_station(scenario, config, camera_configs=cams or _default_cams(), meshcat=meshcat)
            from robot.demonstrator import perceive_frames

            fault_rng = np.random.default_rng([int(seed), 31])
            camera_faults = scenario.camera_faults if scenario.camera_faults.any_fault else None
            if faults and faults.get("camera"):
                from perception.faults import CameraFaults

                camera_faults = CameraFaults(**faults["camera"])
            result.perception = {}

            def perceive(report=None):
                return perceive_frames(station, cams or _default_cams(), getattr(demonstrator, "views", None),
                                       getattr(demonstrator, "detector", None), faults=camera_faults, rng=fault_rng,
                                       report=report)[0]

            frames3 = perceive(result.perception)
            true3 = station.task_frames()
        else:
            perceive = None
            frames3, true3 = perceived
            if not reuse:
                station = build_station(scenario, config, meshcat=meshcat)
        result.perceived_frames = frames_to_json(frames3)
        errors = [_moved(a, b) for a, b in zip(frames3[1:], true3[1:])]
        result.perception_error_mm = [1e3 * d for d, _ in errors]
        result.perception_error_deg = [angle for _, angle in errors]
        p0, q0 = station.tcp_pose()
        seq, out = skill.attractors(p0, q0, frames3)
        result.n_attractors = len(seq)
        goals = goals_global(skill.goals_local, frames3)
        from skills.metrics import frechet_distance, goal_distances

        result.goal_distance = [float(100 * v) for v in goal_distances(out.positions, goals)]
        if demonstrator is not None:
            expert = demonstrator.expert_positions(config, p0, q0, frames=true3)
            result.frechet = float(100 * frechet_distance(out.positions, expert))
        result.ik_checked = check_attractors_ik(station, seq)
        kw = dict(timeout=seq.duration + 3.0, check=False, log_rate=20.0)
        kw.update(execute_kwargs or {})
        if faults and (faults.get("push") or faults.get("move_carton")):
            from robot.disturbances import Disturbances, Push

            disturbance = Disturbances(station, seq, np.random.default_rng([int(seed), 47]),
                                       push=Push(**faults["push"]) if faults.get("push") else None,
                                       move_carton=float(faults.get("move_carton") or 0.0))
            kw["on_sample"] = disturbance
        if meshcat is not None:
            from robot.visualization import EpisodeRecording, draw_attractors, draw_goal

            draw_attractors(meshcat, seq)
            draw_goal(meshcat, station)

        def run():
            if closed_loop and perceive is not None:
                return execute_closed_loop(station, skill, seq, out, frames3, perceive,
                                           lambda s: check_attractors_ik(station, s), kw)
            return execute(station, seq, **kw).sim_time, []

        if meshcat is not None:
            with EpisodeRecording(station) as rec:
                sim_time, result.events = run()
            if record_path is not None:
                result.recording = str(rec.save(record_path))
            else:
                rec.publish()
        else:
            sim_time, result.events = run()
        result.sim_time = float(sim_time)
        if disturbance is not None:
            disturbance.finish()
            result.disturbances = disturbance.events
        placement = evaluate_placement(station, position_tol=SUCCESS_POSITION_TOL, tilt_tol_deg=SUCCESS_TILT_TOL_DEG,
                                       require_clear=True)
        result.placement = placement.to_dict()
        result.success = bool(placement.success)
        result.position_error = float(placement.position_error)
        result.tilt_deg = float(placement.tilt_deg)
        result.failure_reason = _failure_reason(placement)
    except Exception as e:  # a crashed trial is a failure with its reason; the run goes on
        if disturbance is not None:
            disturbance.finish()
        result.success = False
        result.failure_reason = f"{type(e).__name__}: {e}"
        result.placement = result.placement or None
        if os.environ.get("TPGP_DEBUG"):
            traceback.print_exc()
        if station is not None and result.position_error is None:
            try:
                from robot.execution import evaluate_placement

                p = evaluate_placement(station, position_tol=SUCCESS_POSITION_TOL, tilt_tol_deg=SUCCESS_TILT_TOL_DEG)
                result.position_error, result.tilt_deg = float(p.position_error), float(p.tilt_deg)
            except Exception:  # noqa: BLE001 - the measurement is best effort after a crash
                pass
    result.wall_time = float(time.perf_counter() - t_wall)
    return result


REPLAN_TOLERANCE = (0.01, 5.0)  # m, deg: a frame moved more than this since it was perceived
EMPTY_GRASP_BELOW = 0.01  # m: fingers closed this far closed on nothing
GRASP_RETRIES = 2


def _part(seq, lo: int, hi: int | None = None):
    from robot.attractors import AttractorSequence

    hi = len(seq) if hi is None else hi
    return AttractorSequence(seq.positions[lo:hi], seq.quaternions[lo:hi], seq.gripper[lo:hi], seq.rate_hz)


def _moved(a, b) -> tuple[float, float]:
    """Distance (m) and angle (deg) between two `skills.Frame`s."""
    angle = float(np.degrees(np.arccos(np.clip((np.trace(a.rotation.T @ b.rotation) - 1) / 2, -1.0, 1.0))))
    return float(np.linalg.norm(a.origin - b.origin)), angle


def execute_closed_loop(station, skill, seq, out, frames3, perceive, check, kw) -> tuple[float, list]:
    """Execute `seq` as a cell that watches: on the way to the hover before the grasp (at two
    thirds and at the hover itself) perceive again and, if the carton or the goal moved beyond
    `REPLAN_TOLERANCE`, roll the skill out again from the TCP's pose at that progress (the policies
    are a dynamical system: the rest of the skill, not a new plan from the start); after the grasp, a
    hand closed on nothing opens, rises, re-perceives and goes again from the hover's progress (at
    most `GRASP_RETRIES` times). A carton seen fallen over ends the trial (`NotUprightError`).
    Returns (simulated seconds, events)."""
    from perception.errors import NotUprightError, PerceptionError
    from robot.attractors import GRIPPER_OPEN, AttractorSequence
    from robot.execution import execute

    events, sim = [], 0.0

    def run(part, through: bool = False):
        """Execute `part`; `through`: return as soon as its last attractor is streamed (no settling:
        the next part goes on from the same motion)."""
        nonlocal sim
        args = {**kw, "timeout": min(kw.get("timeout", math.inf), part.duration + 3.0)}
        if through:
            args.update(settle_tol=1e3, settle_velocity=1e3, settle_time=0.0)
        log = execute(station, part, **args)
        sim += log.sim_time

    def look(what):
        try:
            return perceive()
        except NotUprightError:  # the carton fell over: no skill re-shelves it from there
            raise
        except PerceptionError as e:  # e.g. the hand hides the tags: go on with what was perceived
            events.append({"t": station.time, "event": f"re-perception {what} failed ({type(e).__name__}); kept the plan"})
            return None

    for attempt in range(GRASP_RETRIES + 1):
        k = out.hover_attractor
        if k is None or k < 2:
            run(seq)
            return sim, events
        hover_phase = float(out.attractor_phase[k])
        done, stops = 0, [(2 * k) // 3, k]
        while stops:
            stop = stops.pop(0)
            if stop <= done:
                continue
            run(_part(seq, done, stop + 1), through=True)
            done = stop
            now = look("on the approach")
            shifts = [] if now is None else [_moved(a, b) for a, b in zip(frames3[1:], now[1:])]
            if not any(d > REPLAN_TOLERANCE[0] or ang > REPLAN_TOLERANCE[1] for d, ang in shifts):
                continue
            p, q = station.tcp_pose()
            phase = float(out.attractor_phase[stop])
            seq, out = skill.attractors(p, q, now, start_phase=phase)
            check(seq)
            events.append({"t": station.time, "event": "re-planned on the approach: carton moved "
                           f"{1e3 * shifts[0][0]:.0f} mm / {shifts[0][1]:.1f} deg, goal {1e3 * shifts[1][0]:.0f} mm",
                           "phase": phase})
            frames3, done = now, 0
            if out.hover_attractor is None:
                break
            hover_phase = float(out.attractor_phase[out.hover_attractor])
            stops = [out.hover_attractor]  # look once more above the carton of the new plan
        rest = _part(seq, done)
        closed = np.flatnonzero(rest.gripper < GRIPPER_THRESHOLD)
        if closed.size == 0:
            run(rest)
            return sim, events
        c = int(closed[0])
        moving = np.flatnonzero(np.any(rest.positions[c:] != rest.positions[c], axis=1))
        lift = c + int(moving[0]) if moving.size else len(rest)
        run(_part(rest, 0, lift), through=True)
        width = station.gripper_width()
        if width >= EMPTY_GRASP_BELOW or attempt == GRASP_RETRIES:
            if width < EMPTY_GRASP_BELOW:
                events.append({"t": station.time, "event": f"grasp closed on nothing ({1e3 * width:.0f} mm); "
                               "no retries left"})
            if lift < len(rest):
                run(_part(rest, lift))
            return sim, events
        events.append({"t": station.time, "event": f"grasp closed on nothing ({1e3 * width:.0f} mm): opening and "
                       f"rising, retry {attempt + 1} of {GRASP_RETRIES}"})
        p, q = station.tcp_pose()  # open for 0.6 s, then rise 10 cm in 1 s
        path = np.vstack([np.tile(p, (int(round(0.6 * seq.rate_hz)), 1)),
                          np.linspace(p, p + [0.0, 0.0, 0.10], int(round(seq.rate_hz)))])
        run(AttractorSequence(path, np.tile(q, (len(path), 1)), np.full(len(path), GRIPPER_OPEN), seq.rate_hz))
        frames3 = look("after an empty grasp") or frames3
        p, q = station.tcp_pose()
        seq, out = skill.attractors(p, q, frames3, start_phase=hover_phase)
        check(seq)
    return sim, events


def _default_cams():
    from perception.cameras import default_camera_configs

    return default_camera_configs()


def check_attractors_ik(station, sequence) -> bool:
    """Every attractor reachable, within joint limits, clear of table and shelf (`robot.ik`).

    Raises `robot.ik.UnreachableAttractorError` naming the first bad attractor. Returns
    False (unchecked) only while `robot.ik` is not installed in this checkout.
    """
    try:
        from robot.ik import check_attractors
    except ModuleNotFoundError as e:
        if e.name != "robot.ik":
            raise
        return False
    check_attractors(sequence, station)
    return True
