"""`tpgp reshelve`: record demos, train TPGP in 3-D, re-shelve a milk carton with the simulated Panda.

    tpgp reshelve [--demos 10] [--trials 10] [--seed 0] [--meshcat] [--record FILE.html]
                  [--json FILE] [--out DIR] [--skill FILE] [--demos-file FILE.npz] [--study] [--jobs N] [--address ADDR] [--resume]
                  [--scenario NAME]

The pipeline is `tpgp.reshelving.run_pipeline`; `--study` runs the paper's robot
tables (IV-VI) with `tpgp.study.run_study`.
"""

from __future__ import annotations

import sys


def add_arguments(parser) -> None:
    parser.add_argument("--demos", type=int, default=10, help="policy demonstrations to record (default 10)")
    parser.add_argument("--relevance-demos", type=int, default=3,
                        help="further demonstrations for the frame relevance GP, unseen by the policies (default 3)")
    parser.add_argument("--trials", type=int, default=None,
                        help="executions on new configurations (default 10; with --study 20 per setting)")
    parser.add_argument("--seed", type=int, default=0, help="seeds configurations, demonstrator and training")
    parser.add_argument("--out", default=None, help="output folder (default out/reshelve, with --study out/reshelve-study)")
    parser.add_argument("--json", default=None, metavar="FILE", help="also write the JSON report here")
    parser.add_argument("--skill", default=None, metavar="FILE",
                        help="reuse a saved skill (e.g. out/reshelve/skill.pt): skip recording and training")
    parser.add_argument("--demos-file", default=None, metavar="FILE.npz",
                        help="train on these demonstrations (e.g. tpgp teach's) instead of recording: the last "
                             "--relevance-demos of them train the frame relevance, the others the policies")
    parser.add_argument("--relevance-demos-file", default=None, metavar="FILE.npz",
                        help="with --demos-file: the frame relevance's demonstrations (then every demo of "
                             "--demos-file trains the policies)")
    parser.add_argument("--meshcat", action="store_true", help="show the first trial in Meshcat (localhost) and keep serving")
    parser.add_argument("--record", default=None, metavar="FILE.html",
                        help="write the first trial's Meshcat recording here (default OUT/trial_0.html)")
    parser.add_argument("--frames", default="base,carton,goal",
                        help="TPGP frames among base, carton, goal (default all three)")
    parser.add_argument("--orientation", choices=("frame", "global"), default="frame",
                        help="orientation from the matched point in the most relevant frame (default) or global")
    parser.add_argument("--no-variance-minimisation", action="store_true", help="the paper's ablation")
    parser.add_argument("--study", action="store_true", help="the paper's robot study: Tables IV, V and VI")
    parser.add_argument("--reuse-demos", default=None, metavar="DIR",
                        help="with --study: use DIR/demos.npz and DIR/relevance_demos.npz instead of recording")
    parser.add_argument("--jobs", type=int, default=None,
                        help="worker processes (Ray actors) for recording and execution; 1 runs everything in this "
                             "process (default: 2, or 1 on a 1-core machine; with --address one per cluster CPU)")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="run the workers on the Ray cluster at ADDR (`ray start --head` prints it) instead of a "
                             "local one; every node needs this project installed and the output folder at the same path")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its demos.jsonl and trials.jsonl, redoing nothing "
                             "they hold (the settings must be the same)")
    parser.add_argument("--scenario", default="default", metavar="NAME",
                        help="the scene: a scenario of models/scenarios/ by name (default, cereal_box, can, "
                             "two_boards, obstacle) or a scenario YAML file (docs/scenarios.md)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _jobs(args) -> int:
    import os

    from tpgp.reshelving import ReshelvingError

    if args.jobs is not None:
        if args.jobs < 1:
            raise ReshelvingError(f"--jobs {args.jobs}: pass 1 or more worker processes")
        return args.jobs
    if args.address:
        return None
    return max(1, min(2, os.cpu_count() or 1))


def run(args) -> int:
    from tpgp.reshelving import PipelineOptions, ReshelvingError, format_summary, run_pipeline, write_json
    from skills import SkillError

    try:
        if args.study and (args.demos_file or args.relevance_demos_file):
            raise ReshelvingError("--study reads demos with --reuse-demos DIR (DIR/demos.npz, DIR/relevance_demos.npz), "
                                  "not --demos-file")
        if args.study:
            from tpgp.reshelving.study import StudyOptions, format_study, run_study

            if args.scenario != "default":
                raise ReshelvingError(f"--scenario {args.scenario}: the study (--study) runs the default scenario; "
                                      "drop --scenario, or run the pipeline without --study")

            report = run_study(StudyOptions(trials=args.trials if args.trials is not None else 20, seed=args.seed,
                                            out=args.out or "out/reshelve-study",
                                            relevance_demos=args.relevance_demos, progress=not args.quiet,
                                            jobs=_jobs(args), address=args.address, resume=args.resume,
                                            reuse_demos=args.reuse_demos))
            print(format_study(report))
            if args.json:
                write_json(args.json, report)
                print(f"wrote {args.json}")
            return 0
        options = PipelineOptions(
            demos=args.demos, relevance_demos=args.relevance_demos,
            trials=args.trials if args.trials is not None else 10, seed=args.seed, out=args.out or "out/reshelve",
            skill=args.skill, demos_file=args.demos_file, relevance_demos_file=args.relevance_demos_file,
            frames=tuple(f.strip() for f in args.frames.split(",") if f.strip()),
            orientation=args.orientation, variance_minimisation=not args.no_variance_minimisation,
            meshcat=args.meshcat, record=args.record, progress=not args.quiet, jobs=_jobs(args),
            address=args.address, resume=args.resume, scenario=args.scenario)
        report = run_pipeline(options)
    except (ReshelvingError, SkillError) as e:
        print(f"tpgp reshelve: {e}", file=sys.stderr)
        return 2
    print(format_summary(report))
    if args.json:
        write_json(args.json, report)
        print(f"wrote {args.json}")
    meshcat = report.get("_meshcat")
    if args.meshcat and meshcat is not None:
        print(f"Meshcat serving at {meshcat.web_url()} (the first trial's recording); Ctrl-C to stop")
        try:
            import time

            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0
