"""`tpgp faults`: re-shelving success under camera faults and disturbances, against fault-free.

    tpgp faults [--skill FILE] [--trials 20] [--classes a,b] [--json FILE] [--out DIR]
                [--jobs N] [--address ADDR] [--resume] [--fuzz-cases 5000]

The classes are `tpgp.reshelving.faults.FAULT_CLASSES`; without --skill the 10 + 3 demos are
recorded and a skill trained first (as `tpgp reshelve` does).
"""

from __future__ import annotations

import sys


def add_arguments(parser) -> None:
    from tpgp.reshelving.faults import FAULT_CLASSES

    parser.add_argument("--skill", default=None, metavar="FILE", help="the skill to run (default: record and train one)")
    parser.add_argument("--trials", type=int, default=20, help="trials per fault class (default 20)")
    parser.add_argument("--classes", default=",".join(FAULT_CLASSES),
                        help=f"comma-separated fault classes (default all: {', '.join(FAULT_CLASSES)})")
    parser.add_argument("--seed", type=int, default=0, help="seeds the configurations and the faults' draws")
    parser.add_argument("--out", default="out/faults", help="output folder (default out/faults)")
    parser.add_argument("--json", default=None, metavar="FILE", help="also write the JSON report here")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default 2, or 1 on a 1-core machine)")
    parser.add_argument("--address", default=None, metavar="ADDR", help="run the workers on the Ray cluster at ADDR")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out without redoing finished trials")
    parser.add_argument("--fuzz-cases", type=int, default=5000,
                        help="fuzzed inputs to the file loaders and constructors (0: none; default 5000)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    from skills import SkillError
    from tpgp.commands.reshelve import _jobs
    from tpgp.reshelving import ReshelvingError, write_json
    from tpgp.reshelving.faults import FaultOptions, format_faults, run_faults

    from tpgp.cli import check_seed

    try:
        check_seed(args.seed)
        if args.fuzz_cases < 0:
            raise ReshelvingError(f"--fuzz-cases {args.fuzz_cases}: pass 0 or more")
        report = run_faults(FaultOptions(
            skill=args.skill, trials=args.trials, seed=args.seed, out=args.out, jobs=_jobs(args), address=args.address,
            resume=args.resume, fuzz_cases=args.fuzz_cases, progress=not args.quiet,
            classes=tuple(c.strip() for c in args.classes.split(",") if c.strip())))
    except (ReshelvingError, SkillError) as e:
        print(f"tpgp faults: {e}", file=sys.stderr)
        return 2
    print(format_faults(report))
    for key in ("json", "markdown", "log"):
        print(f"wrote {report['files'][key]}")
    if args.json:
        write_json(args.json, report)
        print(f"wrote {args.json}")
    return 0
