"""`tpgp` command line. Each subcommand lives in `tpgp.commands.<module>` and is
imported only when it runs, so `tpgp demo2d` never loads Drake."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# name -> (module in tpgp.commands, one-line help)
COMMANDS = {
    "reshelve": ("reshelve", "record demos, train TPGP and re-shelve a milk carton with a simulated Panda"),
    "demo2d": ("demo2d", "train TPGP on a generated 2-D task and roll it out on new configurations"),
    "bench2d": ("bench2d", "the paper's 2-D comparison (Tables I-III): TPGP vs TPGMM"),
    "bench-pbdlib": ("bench_pbdlib", "TPGP vs TPGMM on pbdlib's reach_target demonstrations"),
    "suite": ("suite", "every method on every task family: TPGP's defaults against tuned TPGMM"),
    "scene": ("scene", "a scripted pick-and-place in the Drake re-shelving scene"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tpgp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        try:
            mod = importlib.import_module(f"tpgp.commands.{module}")
        except ModuleNotFoundError as e:
            if e.name != f"tpgp.commands.{module}":
                raise
            p.set_defaults(_missing=True)
            continue
        mod.add_arguments(p)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_missing", False):
        parser.error(f"'{args.command}' is not available in this build yet")
    mod = importlib.import_module(f"tpgp.commands.{args._module}")
    from skills.errors import SkillError

    try:
        return int(mod.run(args) or 0)
    except SkillError as e:
        # the skill library's typed errors are about the input: its message says what to fix, so
        # print that, not a traceback (other exceptions are bugs and keep theirs); TPGP_TRACEBACK=1
        # keeps the traceback of these too
        if os.environ.get("TPGP_TRACEBACK"):
            raise
        print(f"tpgp {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
