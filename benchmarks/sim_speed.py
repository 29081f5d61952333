"""Simulation speed of the re-shelving station; prints JSON.

    .venv/bin/python -m benchmarks.sim_speed [--seed 0] [--qp-seconds 1.0]

Reports
- the real-time factor of one scripted pick-and-place with the QP controller
  (simulated seconds per wall-clock second, and per CPU second of this process,
  which is what the machine would give an unloaded core),
- ``rtf_ceiling_replay``: the same episode's plant inputs (arm torques, finger PD set
  points) replayed open loop into the same plant by C++ ``TrajectorySource``s (no Python
  in the loop), and ``rtf_over_ceiling``, the closed loop's CPU real-time factor over it;
- ``breakdown_cpu_ms_per_step``: per 1 ms step of that episode, the plant, the rest of the
  diagram with the Python event dispatch (a tick that replays the logged torques), and the
  controller's law,
- the controller's tick cost (median and 99th percentile of its own timing,
  sampled at the execution log's 50 Hz),
- the QP's OSQP solve time, from a short hold with ``always_solve_qp=True``
  (in the episode the impedance torque is usually feasible and OSQP is skipped;
  the fraction of ticks that needed it is reported too),
- the plant's own step cost with the arm resting (no controller, zero torque, no gravity),
  and the same with a do-nothing Python system ticking at 1 kHz.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np


def machine_reference() -> dict:
    """Seconds this machine takes for a fixed pure-Python loop (3 million additions, best of 3):
    the controller's tick and Drake's pybind calls scale with it, so real-time factors measured
    on different machines compare through it."""
    best = math.inf
    for _ in range(3):
        t = time.perf_counter()
        s = 0
        for i in range(3_000_000):
            s += i
        best = min(best, time.perf_counter() - t)
    return {"python_loop_3M_s": best}


def _percentiles(x) -> dict:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {"median": None, "p99": None, "n": 0}
    return {"median": float(np.median(x)), "p99": float(np.percentile(x, 99)), "n": int(x.size)}


def episode(seed: int) -> dict:
    from robot.scripted import run_scripted_episode

    cpu0 = time.process_time()
    wall0 = time.perf_counter()
    result, log, plan, station = run_scripted_episode(seed=seed, check=True)
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    # CPU seconds of execute() alone: the episode minus build and check, measured separately below.
    ticks = log.tick_time[log.tick_time > 0]
    return {
        "seed": seed,
        "success": result.success,
        "sim_time": log.sim_time,
        "execute_wall_time": log.wall_time,
        "real_time_factor": log.real_time_factor,
        "episode_wall_time": wall,
        "episode_cpu_time": cpu,
        "controller_tick_s": _percentiles(ticks),
        "qp_solved_fraction": float(np.mean(log.qp_status == 1)),
    }


def execute_cpu_rtf(seed: int) -> dict:
    """The same episode, timing execute() by this process's CPU time (insensitive to other load)."""
    from robot.execution import execute
    from robot.scenario import load_scenario, sample_configuration
    from robot.scripted import scripted_attractors
    from robot.station import build_station

    scenario = load_scenario()
    station = build_station(scenario, sample_configuration(seed, scenario))
    _, carton, goal = station.task_frames()
    p, q = station.tcp_pose()
    plan = scripted_attractors(p, q, carton, goal)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    log = execute(station, plan.sequence, check=False)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    return {"sim_time": log.sim_time, "wall_time": wall, "cpu_time": cpu,
            "real_time_factor_wall": log.sim_time / wall, "real_time_factor_cpu": log.sim_time / cpu,
            "cpu_ms_per_step": 1e3 * cpu / (log.sim_time / 1e-3)}


def qp_solve_time(seconds: float) -> dict:
    from robot.attractors import AttractorSequence
    from robot.execution import execute
    from robot.scenario import load_scenario, sample_configuration
    from robot.station import build_station

    scenario = load_scenario()
    station = build_station(scenario, sample_configuration(0, scenario), controller_kwargs={"always_solve_qp": True})
    p, q = station.tcp_pose()
    # A 5 cm step keeps some constraints (torque rate) active at first, then a hold.
    seq = AttractorSequence.hold(p + [0.05, 0.0, 0.0], q, 0.08, n=max(1, int(seconds * 20)))
    log = execute(station, seq, check=False, timeout=seconds, log_rate=1000.0)
    solves = log.qp_solve_time[log.qp_solve_time > 0]
    return {"osqp_solve_s": _percentiles(solves), "tick_with_osqp_s": _percentiles(log.tick_time[log.tick_time > 0])}


def tick_of(station):
    """The station's controller tick (the class's own, undoing a replacement)."""
    return type(station.controller)._tick.__get__(station.controller)


def replay_ceiling(seed: int, repeats: int = 2) -> dict:
    """The ceiling on the episode itself: the closed-loop episode's plant inputs (the arm torques
    and the fingers' PD set points, logged every 1 ms step) replayed open loop into the same plant
    by C++ ``TrajectorySource``s, no Python in the loop. Times each by this process's CPU, best of ``repeats`` runs."""
    from pydrake.multibody.plant import AddMultibodyPlant
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from robot.execution import execute
    from robot.gripper import PandaGripper
    from robot.panda import FINGER_UPPER, add_panda
    from robot.scenario import add_scene, configured_directives, load_scenario, sample_configuration
    from robot.scripted import scripted_attractors
    from robot.station import build_station

    scenario = load_scenario()
    config = sample_configuration(seed, scenario)
    h = scenario.plant_config.time_step

    # The closed-loop episode, timed.
    station = build_station(scenario, config)
    _, carton, goal = station.task_frames()
    p, q = station.tcp_pose()
    sequence = scripted_attractors(p, q, carton, goal).sequence
    closed_cpu = math.inf
    for _ in range(repeats):
        station.reset(config)
        cpu0 = time.process_time()
        log = execute(station, sequence, check=False)
        closed_cpu = min(closed_cpu, time.process_time() - cpu0)
    steps = int(round(log.sim_time / h))

    # The same episode stepped 1 ms at a time, logging what the plant reads at each step.
    logged = build_station(scenario, config)
    logged.load_attractors(sequence, 0.0)
    tick, torques = logged.controller._tick, []  # measurement only: record the controller's torques

    def record(context, discrete_state, first):
        tick(context, discrete_state, first)
        torques.append(discrete_state.get_vector(0).value().copy())

    logged.controller._tick = record
    plant, panda = logged.plant, logged.panda
    u_port, xd_port = plant.get_actuation_input_port(panda), plant.get_desired_state_input_port(panda)
    U, XD = np.empty((steps + 1, u_port.size())), np.empty((steps + 1, xd_port.size()))
    for k in range(steps + 1):
        if k:
            logged.simulator.AdvanceTo(k * h)
        pc = logged.plant_context()
        U[k], XD[k] = u_port.Eval(pc), xd_port.Eval(pc)

    builder = DiagramBuilder()
    replay_plant, _ = AddMultibodyPlant(scenario.plant_config, builder)
    replay_panda = add_panda(replay_plant, add_scene(replay_plant, configured_directives(scenario, config)))
    PandaGripper(grasp_force=logged.gripper.grasp_force).configure(replay_plant, replay_panda)
    replay_plant.Finalize()
    replay_plant.SetDefaultPositions(replay_panda, np.concatenate([scenario.q0, [FINGER_UPPER] * 2]))
    breaks = (np.arange(steps + 1) - 0.5) * h  # sample k holds on [k h - h/2, k h + h/2)
    for values, port in ((U, replay_plant.get_actuation_input_port(replay_panda)),
                         (XD, replay_plant.get_desired_state_input_port(replay_panda))):
        source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, values.T)))
        builder.Connect(source.get_output_port(), port)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    replay_cpu = math.inf
    for _ in range(repeats):
        simulator.get_mutable_context().SetTime(0.0)
        diagram.SetDefaultContext(simulator.get_mutable_context())
        simulator.Initialize()
        cpu0 = time.process_time()
        simulator.AdvanceTo(steps * h)
        replay_cpu = min(replay_cpu, time.process_time() - cpu0)
    q_replay = replay_plant.GetPositions(replay_plant.GetMyContextFromRoot(simulator.get_context()), replay_panda)

    # The station with a controller tick that only replays its torques: the diagram and the Python
    # event dispatch without the law (the difference to the closed loop is the tick's own work).
    replayer = build_station(scenario, config)
    replayer_cpu = math.inf
    for _ in range(repeats):
        replayer.reset(config)  # its initialization tick is the real one; the periodic ticks replay
        replayer.load_attractors(sequence, 0.0)
        replay = iter(torques)
        replayer.controller._tick = lambda context, discrete_state, first, r=replay: discrete_state.set_value(0, next(r))
        cpu0 = time.process_time()
        replayer.simulator.AdvanceTo(steps * h)
        replayer_cpu = min(replayer_cpu, time.process_time() - cpu0)
        replayer.controller._tick = tick_of(replayer)
    return {"sim_time": steps * h, "closed_loop_cpu_s": closed_cpu, "replay_cpu_s": replay_cpu,
            "station_without_law_cpu_ms_per_step": 1e3 * replayer_cpu / steps,
            "station_without_law_matches_episode": bool(np.array_equal(replayer.arm_state(), logged.arm_state())),
            "closed_loop_cpu_ms_per_step": 1e3 * closed_cpu / steps, "replay_cpu_ms_per_step": 1e3 * replay_cpu / steps,
            "rtf_closed_loop_cpu": log.sim_time / closed_cpu, "rtf_replay_cpu": steps * h / replay_cpu,
            "replay_matches_episode": bool(np.abs(q_replay - logged.plant.GetPositions(logged.plant_context(), panda)).max() < 1e-9)}


def plant_step_time(seconds: float = 1.0, repeats: int = 3) -> dict:
    """The plant's own step cost, and what one do-nothing Python system ticking at 1 kHz adds
    (the pybind crossing any Python controller pays): best of `repeats` runs of `seconds`
    after 0.2 s of warm-up. Their inverses are ceilings on the real-time factor of the station
    with its 1 ms plant: no controller at all, and a Python controller that costs nothing."""
    from pydrake.multibody.plant import AddMultibodyPlant
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder, LeafSystem

    from robot.panda import FINGER_UPPER, add_panda
    from robot.scenario import add_scene, configured_directives, load_scenario, sample_configuration

    scenario = load_scenario()
    h = scenario.plant_config.time_step

    class IdleTick(LeafSystem):
        """Zero torque from a discrete state, updated by a Python callback that does nothing."""

        def __init__(self, n: int):
            super().__init__()
            state = self.DeclareDiscreteState(n)
            self.DeclareStateOutputPort("u", state)
            self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._tick)

        def _tick(self, context, discrete_state):
            pass

    def cost(python_tick: bool) -> tuple[float, float]:
        builder = DiagramBuilder()
        plant, _ = AddMultibodyPlant(scenario.plant_config, builder)
        panda = add_panda(plant, add_scene(plant, configured_directives(scenario, sample_configuration(0, scenario))))
        # Without gravity the unactuated arm stays at q0: the cost of a free-motion step.
        plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
        plant.Finalize()
        plant.SetDefaultPositions(panda, np.concatenate([scenario.q0, [FINGER_UPPER] * 2]))
        n = plant.num_actuated_dofs(panda)
        if python_tick:
            tick = builder.AddSystem(IdleTick(n))
            builder.Connect(tick.get_output_port(0), plant.get_actuation_input_port(panda))
        else:
            builder.ExportInput(plant.get_actuation_input_port(panda), "u")
        diagram = builder.Build()
        sim = Simulator(diagram)
        if not python_tick:
            diagram.get_input_port(0).FixValue(sim.get_mutable_context(), np.zeros(n))
        sim.Initialize()
        sim.AdvanceTo(0.2)
        wall, cpu = math.inf, math.inf
        for _ in range(repeats):
            t = sim.get_context().get_time()
            cpu0, wall0 = time.process_time(), time.perf_counter()
            sim.AdvanceTo(t + seconds)
            wall = min(wall, time.perf_counter() - wall0)
            cpu = min(cpu, time.process_time() - cpu0)
        steps = seconds / h
        return wall / steps, cpu / steps

    wall, cpu = cost(False)
    wall_tick, cpu_tick = cost(True)
    return {"wall_s_per_step": wall, "cpu_s_per_step": cpu,
            "with_idle_python_tick_cpu_s_per_step": cpu_tick,
            "rtf_ceiling_no_controller": h / cpu, "rtf_ceiling_idle_python_controller": h / cpu_tick}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--qp-seconds", type=float, default=1.0)
    args = parser.parse_args(argv)
    out = {
        "machine": {"cpus": os.cpu_count(), "load_average_1min": os.getloadavg()[0], **machine_reference()},
        "episode": episode(args.seed),
        "execute_only": execute_cpu_rtf(args.seed),
        "qp": qp_solve_time(args.qp_seconds),
        "plant_step": plant_step_time(),
        "replay": replay_ceiling(args.seed),
    }
    out["rtf_ceiling_replay"] = out["replay"]["rtf_replay_cpu"]
    out["rtf_over_ceiling"] = out["replay"]["rtf_closed_loop_cpu"] / out["rtf_ceiling_replay"]
    r = out["replay"]
    out["breakdown_cpu_ms_per_step"] = {  # one episode, sequential runs of this process
        "plant": r["replay_cpu_ms_per_step"],
        "diagram_and_python_dispatch": r["station_without_law_cpu_ms_per_step"] - r["replay_cpu_ms_per_step"],
        "controller_law": r["closed_loop_cpu_ms_per_step"] - r["station_without_law_cpu_ms_per_step"],
        "closed_loop": r["closed_loop_cpu_ms_per_step"],
    }
    out["machine"]["load_average_1min_end"] = os.getloadavg()[0]
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
