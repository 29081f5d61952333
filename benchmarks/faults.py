"""Re-shelving success under each fault class against the fault-free run; prints JSON.

    .venv/bin/python -m benchmarks.faults [--skill FILE] [--trials 20] [--jobs 2] [--out out/faults]

The same run as `tpgp faults` (`tpgp.reshelving.faults.run_faults`), JSON on stdout.
"""

from __future__ import annotations

import argparse
import json


def main(argv=None) -> int:
    from tpgp.reshelving.faults import FAULT_CLASSES, FaultOptions, run_faults

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--skill", default=None)
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--classes", default=",".join(FAULT_CLASSES))
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", default="out/faults")
    p.add_argument("--fuzz-cases", type=int, default=5000)
    p.add_argument("--resume", action="store_true")
    a = p.parse_args(argv)
    report = run_faults(FaultOptions(skill=a.skill, trials=a.trials, jobs=a.jobs, out=a.out, fuzz_cases=a.fuzz_cases,
                                     resume=a.resume, classes=tuple(c for c in a.classes.split(",") if c),
                                     progress=False), log=lambda *_: None)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
