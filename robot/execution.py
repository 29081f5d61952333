"""Execute an attractor sequence on the station and judge the placement.

`execute` streams the attractors to the impedance controller (the paper's
"offline" execution: the trajectory is generated first, then tracked as a
sequence of attractors, Sec. V) and simulates until the sequence is done and
the robot has settled, or until the timeout. It logs at a decimated rate.

`evaluate_placement` says whether the carton rests upright on the goal board,
close enough to the goal, released (and, if asked, with the robot clear of it).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time
from dataclasses import dataclass

import numpy as np

from robot.attractors import AttractorError, AttractorSequence

__all__ = ["ExecutionError", "ExecutionLog", "PlacementResult", "execute", "evaluate_placement"]


class ExecutionError(ValueError):
    """An execution was asked for with arguments it cannot use."""


@dataclass
class ExecutionLog:
    """What happened during one `execute` call, sampled at ``log_rate`` Hz (N samples).

    times (N,) s; q, v (N, 7) arm joints; fingers (N, 2) finger positions (m);
    tcp_position (N, 3), tcp_quaternion (N, 4, w x y z) of ``panda_hand_tcp`` in the world;
    torque (N, 7) commanded (Nm); qp_status (N,) `robot.controller.QpStatus` codes;
    qp_solve_time, tick_time (N,) s of the controller's last tick;
    attractor_index (N,); attractor_position (N, 3);
    carton_position (N, 3), carton_quaternion (N, 4); gripper_width (N,) m;
    sim_time, wall_time (s) of the whole call; settled, timed_out.
    """

    times: np.ndarray
    q: np.ndarray
    v: np.ndarray
    fingers: np.ndarray
    tcp_position: np.ndarray
    tcp_quaternion: np.ndarray
    torque: np.ndarray
    qp_status: np.ndarray
    qp_solve_time: np.ndarray
    tick_time: np.ndarray
    attractor_index: np.ndarray
    attractor_position: np.ndarray
    carton_position: np.ndarray
    carton_quaternion: np.ndarray
    gripper_width: np.ndarray
    sim_time: float
    wall_time: float
    settled: bool
    timed_out: bool

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / self.wall_time if self.wall_time > 0 else float("inf")

    def __len__(self) -> int:
        return len(self.times)

    def save(self, path) -> pathlib.Path:
        """Write the log as an npz (no pickle)."""
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {f.name: np.asarray(getattr(self, f.name)) for f in dataclasses.fields(self)}
        np.savez_compressed(path, **arrays)
        return path

    @classmethod
    def load(cls, path) -> "ExecutionLog":
        with np.load(path, allow_pickle=False) as d:
            kw = {}
            for f in dataclasses.fields(cls):
                if f.name not in d:
                    raise ExecutionError(f"{path} is not an execution log: field {f.name!r} is missing")
                a = d[f.name]
                kw[f.name] = a.item() if a.ndim == 0 else a
        kw["settled"], kw["timed_out"] = bool(kw["settled"]), bool(kw["timed_out"])
        return cls(**kw)


def _check(station, attractors) -> None:
    from robot.ik import check_attractors

    check_attractors(attractors, station)


def execute(station, attractors: AttractorSequence, *, timeout: float | None = None, settle_tol: float = 0.005,
            settle_velocity: float = 0.05, settle_time: float = 0.2, log_rate: float = 50.0, check: bool = True,
            progress: bool = False, on_sample=None) -> ExecutionLog:
    """Track ``attractors`` on ``station`` from its current state; return the log.

    Args:
        station: a `robot.station.Station`.
        attractors: the sequence (streamed from now on at its ``rate_hz``).
        timeout: simulated seconds after which execution stops (default: the sequence's
            duration + 5 s). A timeout is reported in the log (``timed_out``), not raised.
        settle_tol: the TCP must be within this distance (m) of the last attractor ...
        settle_velocity: ... and every arm joint slower than this (rad/s) ...
        settle_time: ... for this long (s) after the sequence is done.
        log_rate: samples per simulated second in the log (the plant runs at 1 kHz).
        check: check every attractor with `robot.ik.check_attractors` first (reachable,
            within joint limits, clear of table and shelf); raises its error naming the index.
        progress: show a tqdm bar over simulated time.
        on_sample: optional callable ``(station, t)`` run at every log sample (e.g. drawing).
    """
    if not isinstance(attractors, AttractorSequence):
        raise AttractorError(f"execute needs an AttractorSequence, got {type(attractors).__name__}")
    for name, val, lo in (("settle_tol", settle_tol, 0.0), ("settle_velocity", settle_velocity, 0.0),
                          ("settle_time", settle_time, -1e-12), ("log_rate", log_rate, 0.0)):
        if not (math.isfinite(val) and val > lo):
            raise ExecutionError(f"{name} must be a finite number > {max(lo, 0)}, got {val}")
    if timeout is None:
        timeout = attractors.duration + 5.0
    if not (math.isfinite(timeout) and timeout > 0):
        raise ExecutionError(f"timeout must be a finite number of seconds > 0, got {timeout}")
    if check:
        _check(station, attractors)

    sim = station.simulator
    ctrl = station.controller
    t0 = station.time
    source = station.load_attractors(attractors, t0)
    t_end = t0 + timeout
    dt = 1.0 / log_rate
    p_last = attractors.positions[-1]
    rows = []
    settled_since = None
    settled = False
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(timeout, 2), desc="executing", leave=False, mininterval=0.5,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")
    wall0 = time.perf_counter()
    n = 0
    while True:
        t = station.time
        root = station.context
        pc = station.plant_context(root)
        cc = ctrl.GetMyContextFromRoot(root)
        qall = station.plant.GetPositions(pc, station.panda)
        vall = station.plant.GetVelocities(pc, station.panda)
        p_T, q_T = station.tcp_pose(root)
        X_WC = station.X_WC(root)
        k = source.index_at(t)
        diag = ctrl.GetOutputPort("diagnostics").Eval(cc)
        rows.append((t, qall[:7].copy(), vall[:7].copy(), qall[7:9].copy(), p_T, q_T,
                     ctrl.GetOutputPort("torque").Eval(cc).copy(), diag[0], diag[1], diag[2], k,
                     attractors.positions[k], X_WC.translation().copy(), X_WC.rotation().ToQuaternion().wxyz(),
                     float(qall[7] + qall[8])))
        if on_sample is not None:
            on_sample(station, t)
        if source.done_at(t):
            calm = np.linalg.norm(p_T - p_last) < settle_tol and np.max(np.abs(vall[:7])) < settle_velocity
            if calm:
                settled_since = t if settled_since is None else settled_since
                if t - settled_since >= settle_time - 1e-9:
                    settled = True
                    break
            else:
                settled_since = None
        if t >= t_end - 1e-9:
            break
        n += 1
        sim.AdvanceTo(min(t0 + n * dt, t_end))
        if bar is not None:
            bar.update(round(station.time - t, 6))
    wall = time.perf_counter() - wall0
    if bar is not None:
        bar.close()
    cols = list(zip(*rows))
    arr = [np.array(c) for c in cols]
    return ExecutionLog(times=arr[0], q=arr[1], v=arr[2], fingers=arr[3], tcp_position=arr[4], tcp_quaternion=arr[5],
                        torque=arr[6], qp_status=arr[7].astype(int), qp_solve_time=arr[8], tick_time=arr[9],
                        attractor_index=arr[10].astype(int), attractor_position=arr[11], carton_position=arr[12],
                        carton_quaternion=arr[13], gripper_width=arr[14], sim_time=float(station.time - t0),
                        wall_time=float(wall), settled=settled, timed_out=not settled)


# ----------------------------------------------------------------------------- placement
@dataclass(frozen=True)
class PlacementResult:
    """Whether a placement succeeded, and the measurements behind the verdict.

    position_error: distance (m) from the centre of the carton's bottom face to the goal point.
    tilt_deg: angle between the carton's long axis and the vertical.
    height_error: height (m) of the carton's bottom above the goal board's top surface.
    speed: the carton's speed (m/s); resting means below `evaluate_placement`'s rest_speed.
    released: no finger touches the carton and the gripper is open wider than the carton.
    robot_clear: every Panda geometry is at least `clearance` from the carton.
    """

    success: bool
    position_error: float
    tilt_deg: float
    height_error: float
    speed: float
    on_board: bool
    upright: bool
    released: bool
    robot_clear: bool
    clearance: float
    position_tol: float
    tilt_tol_deg: float

    def to_dict(self) -> dict:
        return {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v)) for k, v in dataclasses.asdict(self).items()}


def _panda_carton_contact(station, root) -> bool:
    plant = station.plant
    results = plant.get_contact_results_output_port().Eval(station.plant_context(root))
    carton = station.carton_body.index()
    panda_bodies = set(plant.GetBodyIndices(station.panda))
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        a, b = info.bodyA_index(), info.bodyB_index()
        if (a == carton and b in panda_bodies) or (b == carton and a in panda_bodies):
            return True
    return False


def _robot_carton_distance(station, root, max_distance: float) -> float:
    """Smallest signed distance (m) between a Panda collision geometry and the carton's, capped at max_distance."""
    plant, sg = station.plant, station.scene_graph
    query = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(root))
    inspector = query.inspector()
    carton_geoms = set(plant.GetCollisionGeometriesForBody(station.carton_body))
    panda_geoms = {g for b in plant.GetBodyIndices(station.panda) for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))}
    best = max_distance
    for pair in query.ComputeSignedDistancePairwiseClosestPoints(max_distance):
        a, b = pair.id_A, pair.id_B
        if (a in carton_geoms and b in panda_geoms) or (b in carton_geoms and a in panda_geoms):
            best = min(best, pair.distance)
    del inspector
    return float(best)


def evaluate_placement(station, *, position_tol: float = 0.02, tilt_tol_deg: float = 10.0, require_clear: bool = False,
                       clearance: float = 0.01, board_tol: float = 0.01, rest_speed: float = 0.02,
                       root=None, carton_size=None) -> PlacementResult:
    """Judge the carton's placement on the goal in the station's current state.

    The carton is the station's scenario's object; ``carton_size`` (x, y, z in m) overrides its size.

    Success: the carton's bottom lies on the goal board (within ``board_tol``), at rest,
    its bottom centre within ``position_tol`` (m) of the goal point, tilted at most
    ``tilt_tol_deg``, released by the gripper, and, with ``require_clear``, every Panda
    geometry at least ``clearance`` (m) from it. ``tpgp scene`` uses 2 cm / 10 deg; the
    re-shelving pipeline 3 cm / 15 deg with ``require_clear=True``.
    """
    for name, val in (("position_tol", position_tol), ("tilt_tol_deg", tilt_tol_deg), ("clearance", clearance),
                      ("board_tol", board_tol), ("rest_speed", rest_speed)):
        if not (math.isfinite(val) and val > 0):
            raise ExecutionError(f"{name} must be a finite number > 0, got {val}")
    root = station.context if root is None else root
    carton_size = tuple(station.scenario.object.size) if carton_size is None else carton_size
    X_WC = station.X_WC(root)
    R = X_WC.rotation().matrix()
    p_bottom = X_WC.translation() - R[:, 2] * carton_size[2] / 2
    p_goal = station.X_WGoal(root).translation()
    position_error = float(np.linalg.norm(p_bottom - p_goal))
    tilt = float(np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0))))
    height_error = float(p_bottom[2] - p_goal[2])
    V = station.plant.EvalBodySpatialVelocityInWorld(station.plant_context(root), station.carton_body)
    speed = float(np.linalg.norm(V.translational()))
    on_board = abs(height_error) <= board_tol and speed <= rest_speed
    upright = tilt <= tilt_tol_deg
    released = (not _panda_carton_contact(station, root)) and station.gripper_width(root) > min(carton_size[:2]) + 0.002
    distance = _robot_carton_distance(station, root, max(clearance, 0.05))
    robot_clear = distance >= clearance
    success = position_error <= position_tol and upright and on_board and released and (robot_clear or not require_clear)
    return PlacementResult(success=bool(success), position_error=position_error, tilt_deg=tilt, height_error=height_error,
                           speed=speed, on_board=bool(on_board), upright=bool(upright), released=bool(released),
                           robot_clear=bool(robot_clear), clearance=distance, position_tol=position_tol,
                           tilt_tol_deg=tilt_tol_deg)
