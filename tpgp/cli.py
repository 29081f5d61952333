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
    "faults": ("faults", "re-shelving success under camera faults and disturbances, against fault-free"),
    "inspect": ("inspect", "a trained skill live in Meshcat: frames, demos, rollout and its std, relevance; sliders"),
    "teach": ("teach", "teach re-shelving demonstrations in the browser: Meshcat sliders drive the Panda"),
}


MAX_SEED = 2**32 - 1


def check_whole(value, flag: str, low: int, high: int, why: str = "") -> int:
    """A command-line count in [low, high], else a SkillError that names the flag (`why`: what
    the bound is for)."""
    from skills.errors import SkillError

    if not low <= value <= high:
        raise SkillError(f"{flag} {value}: pass a whole number in [{low}, {high}]{why}")
    return value


def check_seed(value, flag: str = "--seed") -> int:
    return check_whole(value, flag, 0, MAX_SEED)


def check_output(path, flag: str, folder: bool = False):
    """`path` if a command can write it at the end of its run (a file, or with `folder` a folder it
    creates), else a SkillError before any work: a path that names a file where a folder is needed
    (or the reverse), lies below a file, is too long, holds a NUL or lies in a folder that cannot be
    written."""
    from skills.errors import SkillError

    if path is None:
        return None
    text = os.fspath(path)
    kind = "folder" if folder else "file"
    if not text or "\0" in text:
        raise SkillError(f"{flag} {text!r}: pass the path of a {kind}")
    full = os.path.abspath(text)
    if len(os.fsencode(full)) >= 4096 or any(len(os.fsencode(part)) > 255 for part in full.split(os.sep)):
        raise SkillError(f"{flag} {text[:60]}...: the path is too long; pass a shorter one")
    if os.path.isdir(full) != folder and os.path.exists(full):
        raise SkillError(f"{flag} {text}: it is a {'file' if folder else 'folder'}; pass the path of a {kind}")
    from skills.paths import unwritable_reason

    why = unwritable_reason(full if folder and os.path.isdir(full) else os.path.dirname(full))
    if why:
        raise SkillError(f"{flag} {text}: {why}; pass another path")
    return path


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
