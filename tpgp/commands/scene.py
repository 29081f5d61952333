"""`tpgp scene`: a scripted pick-and-place in the Drake re-shelving scene.

Samples a configuration (``--seed``), scripts attractors from the true carton
and goal poses (approach, grasp, lift, carry, place, release, retreat),
executes them on the simulated Panda under Cartesian impedance control and
reports whether the carton rests on the goal board within 2 cm of the goal,
upright within 10 degrees, released. Exit status 0 on success, 1 on failure.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=0, help="configuration seed (default 0)")
    parser.add_argument("--meshcat", action="store_true",
                        help="show the episode in Meshcat on localhost (real-time), then keep serving until Ctrl-C")
    parser.add_argument("--record", metavar="FILE.html", type=pathlib.Path,
                        help="write a standalone HTML recording of the episode")
    parser.add_argument("--json", metavar="FILE", type=pathlib.Path,
                        help="write success, position_error (m), tilt_deg, sim_time, wall_time, real_time_factor")
    parser.add_argument("--scenario", metavar="NAME", type=pathlib.Path, default=None,
                        help="a scenario of models/scenarios/ by name (default, cereal_box, can, two_boards, "
                             "obstacle) or a scenario YAML file (default: default)")
    parser.add_argument("--visuals", choices=("light", "collision", "visual"), default="light",
                        help="what Meshcat shows: the scene's colours and tags with the Panda's hulls (default, "
                             "a few MB), collision geometry only, or every visual mesh (~30 MB)")
    parser.add_argument("--record-fps", type=float, default=20.0, help="frames per second of the recording (default 20)")


def run(args) -> int:
    from robot.execution import ExecutionError
    from robot.scenario import ScenarioError, load_scenario
    from robot.scripted import run_scripted_episode

    import math

    from skills.errors import SkillError
    from tpgp.cli import check_output, check_seed

    meshcat = None
    try:
        # every check before any work: a bad value ends the command at once, with what to fix
        check_seed(args.seed)
        if not (math.isfinite(args.record_fps) and 0 < args.record_fps <= 1000):
            raise SkillError(f"--record-fps {args.record_fps}: pass a frame rate in (0, 1000] frames per second")
        check_output(args.record, "--record")
        check_output(args.json, "--json")
        scenario = load_scenario(args.scenario)
        if args.meshcat or args.record is not None:
            from robot.visualization import start_meshcat

            meshcat = start_meshcat()
            if args.meshcat:
                print(f"Meshcat: {meshcat.web_url()}", flush=True)
        wall0 = time.perf_counter()
        result, log, plan, station = run_scripted_episode(
            scenario, args.seed, meshcat=meshcat, record=args.record if args.record is not None else args.meshcat, record_fps=args.record_fps,
            realtime=args.meshcat, progress=True,
            station_kwargs={"visual_role": {"light": "light", "collision": "proximity",
                                            "visual": "illustration"}[args.visuals]})
        wall = time.perf_counter() - wall0
    except (ScenarioError, ExecutionError, ValueError) as e:
        print(f"tpgp scene: {e}", file=sys.stderr)
        return 2
    report = {
        "success": result.success,
        "position_error": result.position_error,
        "tilt_deg": result.tilt_deg,
        "sim_time": log.sim_time,
        "wall_time": log.wall_time,
        "real_time_factor": log.real_time_factor,
        "seed": args.seed,
        "configuration": station.configuration.to_dict(),
        "released": result.released,
        "on_board": result.on_board,
        "settled": log.settled,
        "episode_wall_time": wall,
    }
    verdict = "success" if result.success else "FAILED"
    print(f"seed {args.seed}: {verdict}: position error {100 * result.position_error:.2f} cm, "
          f"tilt {result.tilt_deg:.1f} deg, released {result.released}, on board {result.on_board}; "
          f"{log.sim_time:.1f} s simulated in {log.wall_time:.1f} s (real-time factor {log.real_time_factor:.2f})")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.record is not None:
        size = args.record.stat().st_size
        print(f"wrote {args.record} ({size / 1e6:.1f} MB)")
    if args.meshcat:
        # The episode's recording is published: the viewer's animation controls replay it.
        print(f"Meshcat is serving at {meshcat.web_url()}; press Ctrl-C to stop.", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            print()
    return 0 if result.success else 1
