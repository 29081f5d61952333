"""Benchmark: TPGP vs TPGMM on pbdlib's reach_target set, printed as JSON.

    .venv/bin/python -m benchmarks.pbdlib [--repeats 20] [--seed 0] [--data PATH] [--set KEY=VALUE] [--jobs 1]

Runs `tpgp bench-pbdlib` (the published protocol: 20 random splits of 5-7
training demos, held-out demos as references) and prints, per method, the
median Frechet distance and median FDE over all held-out reproductions with
their 95 % bootstrap intervals (whole splits resampled), the one-sided
Mann-Whitney p-values of TPGP against each other method, the median of TPGP's
per-case differences to each other method (with its interval), and the
targets (TPGP median Frechet < 9.6 and median FDE < 3.5, the best published
figures, by GP transportation).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile

from tpgp.cli import main as tpgp_main
from tpgp.commands.bench_pbdlib import DEFAULT_DATA


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(DEFAULT_DATA))
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--methods", default="tpgp,tpgmm-viterbi,tpgmm-forward")
    p.add_argument("--config", help="TPGP preset (bench-pbdlib's --config)")
    p.add_argument("--set", dest="overrides", action="append", default=[], help="TPGP option KEY=VALUE")
    p.add_argument("--jobs", type=int, default=1, help="processes that run the splits (bench-pbdlib's --jobs)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "r.json")
        log = io.StringIO()
        with contextlib.redirect_stdout(log):
            rc = tpgp_main(["bench-pbdlib", "--data", args.data, "--repeats", str(args.repeats), "--seed",
                            str(args.seed), "--methods", args.methods,
                            *(["--config", args.config] if args.config else []),
                            *[a for o in args.overrides for a in ("--set", o)],
                            "--jobs", str(args.jobs), "--json", path])
        print(log.getvalue(), file=sys.stderr)
        if rc != 0:
            return rc
        with open(path) as f:
            res = json.load(f)
    out = {"benchmark": "pbdlib reach_target", "repeats": args.repeats, "seed": args.seed,
           "tpgp_options": res.get("tpgp_options", {}),
           "n_reproductions": len(res["cases"]), "tpgmm_settings": res["tpgmm_settings"],
           "median_frechet": {m: v["median"]["test"]["frechet"] for m, v in res["methods"].items()},
           "median_fde": {m: v["median"]["test"]["fde"] for m, v in res["methods"].items()},
           "median_ci95": {m: v["median_ci95"]["test"] for m, v in res["methods"].items() if "median_ci95" in v},
           "p_tpgp_lower": {m: {"frechet": v["frechet"]["test"], "fde": v["fde"]["test"]}
                            for m, v in res["p_values"].items()},
           "tpgp_minus_other_per_case": {m: v["test"] for m, v in res.get("paired_differences", {}).items()}}
    if "tpgp" in res["methods"]:
        out["targets"] = {"tpgp_median_frechet_below_9.6": out["median_frechet"]["tpgp"] < 9.6,
                          "tpgp_median_fde_below_3.5": out["median_fde"]["tpgp"] < 3.5}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
