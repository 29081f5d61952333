"""`tpgp teach`: teach re-shelving demonstrations in the browser (Meshcat sliders, buttons and keys).

    tpgp teach [--scenario NAME|FILE.yaml] [--out FILE.npz] [--append] [--port N] [--seed S]

Serves the station live on localhost; the controls are `robot.teleop.Teacher`'s. Every ended
demonstration is saved to ``--out`` at once; `tpgp reshelve --demos-file FILE` trains on them.
Scene k is configuration ``configuration_seed(S, "demo", k)``: the scenes `tpgp reshelve --seed S`
records its demos in, never its trials'.
"""

from __future__ import annotations

import sys


def add_arguments(parser) -> None:
    parser.add_argument("--scenario", default=None, metavar="NAME|FILE.yaml",
                        help="a scenario of models/scenarios by name, or a YAML file (default: default)")
    parser.add_argument("--out", default="out/teach/demos.npz", metavar="FILE.npz",
                        help="where the demonstrations are saved (default out/teach/demos.npz)")
    parser.add_argument("--append", action="store_true",
                        help="add to the demonstrations already in --out (without it an existing --out is refused)")
    parser.add_argument("--port", type=int, default=None,
                        help="Meshcat's port on localhost (default: the first free one from 7000)")
    parser.add_argument("--seed", type=int, default=0, help="seeds the scenes' configurations (default 0)")


def run(args) -> int:
    import os

    from perception.errors import PerceptionError
    from robot.scenario import ScenarioError, load_scenario
    from robot.teleop import BUTTONS, SLIDER_KEYS, TeachError, Teacher, check_demo_file
    from robot.visualization import VisualizationError, start_meshcat
    from skills import SkillError, load_demonstrations
    from tpgp.cli import check_seed, check_whole
    from tpgp.reshelving import FRAME_CHOICES, configuration_seed

    try:
        # every check before any work: a bad value ends the command at once, with what to fix
        check_seed(args.seed)
        if args.port is not None:
            check_whole(args.port, "--port", 1024, 65535, " (a port Meshcat may listen on)")
        out = check_demo_file(args.out)
        before = []
        if os.path.exists(out):
            if not args.append:
                raise TeachError(f"--out {out} exists; pass --append to add to its demonstrations or another --out")
            before, names = load_demonstrations(out, return_names=True)
            if (names is not None and tuple(names) != FRAME_CHOICES) or before[0].n_frames != len(FRAME_CHOICES):
                raise TeachError(f"--out {out} holds demonstrations over the frames {names}; tpgp teach records "
                                 f"{list(FRAME_CHOICES)}: pass another --out")
        scenario = load_scenario(args.scenario)  # a shipped scenario's name or a YAML file
        meshcat = start_meshcat(args.port)
        print(f"Meshcat: {meshcat.web_url()}  (building the station...)", flush=True)
        teacher = Teacher(scenario, meshcat, out=out, seed=configuration_seed(args.seed, "demo", 0),
                          demonstrations=before, log=lambda line: print(line, flush=True))
    except (TeachError, ScenarioError, VisualizationError, SkillError) as e:
        print(f"tpgp teach: {e}", file=sys.stderr)
        return 2
    keys = ", ".join(f"{name} {lo}/{hi}" for name, (lo, hi) in SLIDER_KEYS.items())
    print(f"Open {meshcat.web_url()}: the sliders (keys {keys}) move the hand; buttons: "
          + "; ".join(label for label, _ in BUTTONS.values()), flush=True)
    if before:
        print(f"{len(before)} demonstrations already in {out}; new ones are added", flush=True)
    try:
        teacher.run()
    except KeyboardInterrupt:
        teacher.quit()
    except PerceptionError as e:  # not one the Teacher turns into a refusal: a broken scene
        print(f"tpgp teach: {e}", file=sys.stderr)
        return 2
    n = len(teacher.demonstrations) - len(before)
    saved = f"; {len(teacher.demonstrations)} in {out}" if teacher.demonstrations else ""
    print(f"taught {n} demonstrations{saved}")
    if teacher.demonstrations:
        print(f"train on them: tpgp reshelve --demos-file {out}")
    return 0
