"""`tpgp suite`: every method on every task family (`skills.suite`), one table.

TPGP runs with its defaults (or `--config FILE` / `--set key=value`), the paper's configuration
beside it, TPGMM tuned per family on that family's validation problems, and two references that
learn nothing. Prints a markdown table (families x methods: mean test Frechet and goal rate,
TPGP's ratio to the better TPGMM and its one-sided Mann-Whitney p) and writes it, the JSON and a
plot to `--out`.
"""

from __future__ import annotations

import os


from tpgp.commands import add_config_arguments, config_options


def add_arguments(p):
    from skills.families import FAMILIES
    from skills.suite import METHODS

    names = [*FAMILIES, "reshelve"]
    p.add_argument("--families", default=",".join(names),
                   help=f"comma-separated subset of {','.join(names)} (default all; reshelve records its demos in "
                        "the simulator once and caches them)")
    p.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated subset of {','.join(METHODS)}")
    add_config_arguments(p)
    p.add_argument("--stage", choices=("test", "validation"), default="test",
                   help="score on the families' test problems (default) or their validation problems")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1; one torch thread each)")
    p.add_argument("--quick", action="store_true", help="one small problem per family (a smoke test)")
    p.add_argument("--seed", type=int, default=0, help="the methods' training seed (default 0)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON (default OUT/suite.json)")
    p.add_argument("--out", default="out/suite", help="folder for the table, the JSON and the plot")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    from skills.suite import check_suite_arguments, markdown_table, plot_suite, run_suite
    from tpgp.cli import check_output, check_seed
    from tpgp.report import write_json

    options = config_options(args)
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    if "reshelve" in families:
        from tpgp.reshelve_family import register

        register()
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    # every check before any work: a bad value ends the command at once, with what to fix
    check_suite_arguments(families, methods, stage=args.stage, jobs=args.jobs)
    check_seed(args.seed)
    check_output(args.out, "--out", folder=True)
    check_output(args.json, "--json")
    result = run_suite(families, methods, options, stage=args.stage, quick=args.quick, seed=args.seed,
                       jobs=args.jobs, progress=not args.quiet)
    table = markdown_table(result)
    print(f"\n## tpgp suite ({args.stage}{', quick' if args.quick else ''}; TPGP options "
          f"{options or 'the defaults'}); mean Frechet (goal rate)\n")
    print(table)
    print(f"\n(took {result['wall_s']:.0f} s)")
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "suite.md"), "w") as f:
        f.write(table + "\n")
    print(f"wrote {os.path.join(args.out, 'suite.md')}")
    print(f"wrote {write_json(args.json or os.path.join(args.out, 'suite.json'), result)}")
    print(f"wrote {plot_suite(os.path.join(args.out, 'suite.png'), result)}")
    return 0
