"""`tpgp inspect`: a trained re-shelving skill live in Meshcat, with sliders for the carton and the goal.

    tpgp inspect [--skill out/reshelve/skill.pt] [--demos FILE] [--scenario NAME] [--seed 0]
                 [--port N] [--out out/inspect] [--snapshot FILE.html]

Serves on localhost until the "Quit" button (Q) or Ctrl-C; "Execute" (E) runs the skill in the
configuration the sliders show and writes its recording to OUT. `--snapshot` writes the view as a
standalone HTML file and exits. The view is `tpgp.reshelving.inspect.Inspector`.
"""

from __future__ import annotations

import pathlib
import sys

DEFAULT_SKILL = "out/reshelve/skill.pt"


def add_arguments(parser) -> None:
    parser.add_argument("--skill", default=DEFAULT_SKILL, metavar="FILE",
                        help=f"a skill written by `tpgp reshelve` (default {DEFAULT_SKILL})")
    parser.add_argument("--demos", default=None, metavar="FILE.npz",
                        help="demonstrations to draw in the current frames (default: the ones the skill was "
                             "trained on, when their file is still there); 'none' draws none")
    parser.add_argument("--scenario", default=None, metavar="NAME",
                        help="scenario: a name in models/scenarios/ or a YAML file (default: the one the skill "
                             "was trained in)")
    parser.add_argument("--seed", type=int, default=0, help="the configuration the sliders start at (default 0)")
    parser.add_argument("--port", type=int, default=None, help="Meshcat's port on localhost (default: the first free "
                                                                 "one from 7000)")
    parser.add_argument("--out", default="out/inspect", help="where Execute writes recordings (default out/inspect)")
    parser.add_argument("--snapshot", default=None, metavar="FILE.html",
                        help="write the view as a standalone HTML file and exit instead of serving")


def run(args) -> int:
    import os

    from robot.scenario import ScenarioError, load_scenario
    from robot.visualization import VisualizationError, start_meshcat
    from skills import SkillError, load_demonstrations
    from tpgp.cli import check_output, check_seed
    from tpgp.reshelving import ReshelvingError
    from tpgp.reshelving.inspect import Inspector
    from tpgp.reshelving.skill import ReshelvingSkill

    try:
        check_seed(args.seed)
        check_output(args.out, "--out", folder=True)
        check_output(args.snapshot, "--snapshot")
        if args.port is not None and not 1024 <= args.port <= 65535:
            raise SkillError(f"--port {args.port}: pass a port in [1024, 65535]")
        if not os.path.isfile(args.skill):
            raise SkillError(f"--skill {args.skill}: no such file; train one with `tpgp reshelve` "
                             f"(it writes {DEFAULT_SKILL}) or pass the path of one")
        scenario = load_scenario(args.scenario) if args.scenario is not None else None
        skill = ReshelvingSkill.load(args.skill)
        if scenario is None:  # the scene the skill was trained in
            scenario = load_scenario(skill.info.get("scenario"))
        demos_file = args.demos if args.demos is not None else skill.info.get("demos_file")
        demos = []
        if demos_file and demos_file != "none":
            if os.path.isfile(demos_file):
                demos = load_demonstrations(demos_file)
            elif args.demos is not None:
                raise SkillError(f"--demos {demos_file}: no such file; pass a demos .npz or 'none'")
            else:
                print(f"tpgp inspect: the skill's demonstrations ({demos_file}) are gone; drawing none "
                      "(pass --demos FILE)", file=sys.stderr)
        meshcat = start_meshcat(args.port)
        inspector = Inspector(skill, scenario, demos, meshcat=meshcat, out=args.out, seed=args.seed)
    except (SkillError, ScenarioError, ReshelvingError, VisualizationError) as e:
        print(f"tpgp inspect: {e}", file=sys.stderr)
        return 2
    t = inspector.view.timings
    print(f"rollout redrawn in {1e3 * t['total']:.0f} ms ({len(inspector.view.attractors)} attractors, "
          f"{len(demos)} demos)", flush=True)
    if args.snapshot:
        path = pathlib.Path(args.snapshot)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(meshcat.StaticHtml())
        print(f"wrote {path}")
        return 0
    print(f"Meshcat: {meshcat.web_url()}  (sliders move the carton and the goal; E executes and records, "
          "Q quits)", flush=True)
    inspector.serve()
    return 0
