"""Benchmark: TPGP vs TPGMM on pbdlib's reach_target set, printed as JSON.

    .venv/bin/python benchmarks/pbdlib.py [--repeats 20] [--seed 0] [--data PATH] [--tpgp-fusion position] [--jobs 1]

Runs `tpgp bench-pbdlib` (the published protocol: 20 random splits of 5-7
training demos, held-out demos as references) and prints, per method, the
median Frechet distance and median FDE over all held-out reproductions with
their 95 % bootstrap intervals (whole splits resampled), the one-sided
Mann-Whitney p-values of TPGP against each other method, the median of TPGP's
per-case differences to each other method (with its interval), and the
targets of issue 3 (TPGP median Frechet < 9.6 and median FDE < 3.5, the best
published figures, by GP transportation).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from tpgp.commands.bench_pbdlib import DEFAULT_DATA, TPGP_FUSION  # noqa: E402
from tpgp.cli import main as tpgp_main  # noqa: E402
from skills.tpgp import FUSIONS  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(DEFAULT_DATA))
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--methods", default="tpgp,tpgmm-viterbi,tpgmm-forward")
    p.add_argument("--tpgp-fusion", choices=FUSIONS, default=TPGP_FUSION,
                   help=f"TPGP's fusion of the frames (default {TPGP_FUSION}; step is the paper's eq. 13)")
    p.add_argument("--jobs", type=int, default=1, help="processes that run the splits (bench-pbdlib's --jobs)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "r.json")
        log = io.StringIO()
        with contextlib.redirect_stdout(log):
            rc = tpgp_main(["bench-pbdlib", "--data", args.data, "--repeats", str(args.repeats), "--seed",
                            str(args.seed), "--methods", args.methods, "--tpgp-fusion", args.tpgp_fusion,
                            "--jobs", str(args.jobs), "--json", path])
        print(log.getvalue(), file=sys.stderr)
        if rc != 0:
            return rc
        with open(path) as f:
            res = json.load(f)
    out = {"benchmark": "pbdlib reach_target", "repeats": args.repeats, "seed": args.seed,
           "tpgp_fusion": args.tpgp_fusion,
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
