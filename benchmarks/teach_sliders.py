"""Benchmark: demonstrations taught through `tpgp teach`'s sliders by a scripted person (default scenario).

    .venv/bin/python -m benchmarks.teach_sliders [--demos 8] [--out out/teach-sliders/demos.npz] [--seed 0]
    .venv/bin/tpgp reshelve --demos-file out/teach-sliders/demos.npz --relevance-demos 2

The person drives `robot.teleop.Teacher` as a browser would (slider values, the gripper and
demonstration actions the buttons call): in each scene it starts a demonstration, reads the
perceived carton and goal, and types the waypoints of the simulated demonstrator's calm plan into
the x, y, z and yaw sliders, going down onto the carton and the board at the keys' pace (2 mm a
press, 25 presses a second) and waiting for the hand to settle at each waypoint. Prints each
demonstration's placement, then the wall time. Simulated as fast as it can (not at real time).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def teach_one(teacher, meshcat) -> None:
    """One demonstration in the teacher's current scene, along the demonstrator's calm plan."""
    import numpy as np

    from robot.scripted import scripted_attractors

    def settled(p, tol=0.01):
        return (np.linalg.norm(teacher.station.tcp_pose()[0] - p) < tol
                and np.allclose(teacher.attractor[0], teacher.target_pose().translation()))

    def go(p, yaw, settle: float, max_s: float = 8.0):
        for name, value in (("x", p[0]), ("y", p[1]), ("z", p[2]), ("yaw", _wrap(yaw))):
            meshcat.SetSliderValue(name, float(value))
        t0 = teacher.station.time
        while teacher.station.time - t0 < max_s and not settled(teacher.target_pose().translation()):
            teacher.step()
        for _ in range(round(settle * teacher.rate_hz)):
            teacher.step()

    p0, q0 = teacher.station.tcp_pose()
    frames = teacher.start_demonstration()
    plan = scripted_attractors(p0, q0, frames[1], frames[2])
    for name, _, end in plan.phases:
        p, q = plan.sequence.positions[end - 1], plan.sequence.quaternions[end - 1]
        if name in ("grasp", "release"):
            teacher.toggle_gripper()
            for _ in range(round(0.8 * teacher.rate_hz)):
                teacher.step()
            continue
        if name in ("descend", "place"):  # key presses: 2 mm each, 25 a second
            z0 = teacher.target_pose().translation()[2]
            for k, z in enumerate(np.arange(z0, p[2], 0.002 if p[2] > z0 else -0.002)[1:]):
                meshcat.SetSliderValue("z", float(z))
                if k % 2:
                    teacher.step()
        go(p, 2 * math.atan2(q[2], q[1]), settle=1.0 if name in ("approach", "descend", "place") else 0.3)
    teacher.end_demonstration()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demos", type=int, default=8)
    p.add_argument("--out", default="out/teach-sliders/demos.npz")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()

    from robot.execution import evaluate_placement
    from robot.scenario import load_scenario
    from robot.teleop import Teacher
    from robot.visualization import start_meshcat
    from tpgp.reshelving import configuration_seed

    meshcat = start_meshcat()
    if os.path.exists(a.out):
        os.remove(a.out)
    teacher = Teacher(load_scenario(), meshcat, out=a.out, seed=configuration_seed(a.seed, "demo", 0),
                      realtime=0.0, log=lambda line: None)
    wall = time.perf_counter()
    for k in range(a.demos):
        if k:
            teacher.new_scene()
        teach_one(teacher, meshcat)
        r = evaluate_placement(teacher.station, position_tol=0.03, tilt_tol_deg=15)
        print(f"demo {k}: placed {r.success} (error {100 * r.position_error:.1f} cm, tilt {r.tilt_deg:.1f} deg), "
              f"{teacher.demonstrations[-1].n_samples} samples", flush=True)
    print(f"wrote {a.out}: {len(teacher.demonstrations)} demos in {time.perf_counter() - wall:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
