"""Choose TPGP's defaults across the task families, leave one family out; prints JSON.

    .venv/bin/python -m benchmarks.choose_defaults [--jobs 2] [--out out/defaults] [--quick]

Every candidate configuration (a set of TPGP options on top of the defaults) is fitted and scored
on the *validation* problems of every family, the re-shelving demos included (`tpgp suite --stage
validation --methods tpgp`); a family a candidate's JSON in ``--out`` already holds is not run again.
A candidate's score on a family is its mean validation Frechet over the lowest of all candidates
there, plus the share of cases that miss a goal; for each family F, the candidate chosen for F is
the one with the lowest mean score over the *other* families, so no family's figure comes from a
setting chosen on it. The JSON lists every score, the choice per left-out family and the choice on
all families (the shipped default when every left-out family agrees with it).
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

CANDIDATES = {
    "defaults": {},
    "bench2d": {"end_rest": 20, "augment_horizon_to_go": 0.4, "relevance_delay": "auto", "transit_bridge": True},
    "rest-and-horizon": {"end_rest": 20, "augment_horizon_to_go": 0.4},
    "auto-plain": {"relevance_delay": "auto", "transit_bridge": "auto"},
    "auto": {"end_rest": 20, "augment_horizon_to_go": 0.4, "relevance_delay": "auto", "transit_bridge": "auto"},
    "bridge": {"transit_bridge": True},
    "folds-5": {"relevance_folds": 5},
    "inducing-192": {"n_inducing": 192},
    "iterations-300": {"iterations": 300},
    "folds-5-inducing-192": {"relevance_folds": 5, "n_inducing": 192},
    "window-0": {"relevance_window": 0.0},
    "window-0.1": {"relevance_window": 0.1},
    "window-0.2": {"relevance_window": 0.2},
    "window-auto": {"relevance_window": "auto"},
    "position-fusion": {"fusion": "position", "local_starts": "frames", "augment_horizon": 10,
                        "risk_variance_floor": 0.0, "relevance_outlier_weight": 0.2},
    "reshelving": {"keypoint_tolerance": 0.02, "augment_horizon": 10, "risk_variance_floor": 0.0,
                   "relevance_outlier_weight": 0.0},
}


def scores(results: dict) -> dict:
    """{candidate: {family: score}} from {candidate: suite result}."""
    fams = sorted(set.intersection(*(set(r["families"]) for r in results.values())))
    fr = {c: {f: r["families"][f]["methods"]["tpgp"]["frechet"] for f in fams} for c, r in results.items()}
    miss = {c: {f: 1.0 - r["families"][f]["methods"]["tpgp"]["goal_rate"] for f in fams} for c, r in results.items()}
    best = {f: min(fr[c][f] for c in results) for f in fams}
    return {c: {f: fr[c][f] / best[f] + miss[c][f] for f in fams} for c in results}


def choose(score: dict) -> dict:
    fams = sorted(next(iter(score.values())))
    pick = lambda keep: min(score, key=lambda c: np.mean([score[c][f] for f in keep]))  # noqa: E731
    return {"leave_one_family_out": {f: pick([g for g in fams if g != f]) for f in fams}, "all": pick(fams)}


def main(argv=None) -> int:
    from skills.suite import run_suite
    from tpgp.report import write_json

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", default="out/defaults")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--candidates", default=",".join(CANDIDATES))
    p.add_argument("--families", default=None)
    args = p.parse_args(argv)
    from skills.families import FAMILIES
    from tpgp.reshelve_family import register

    register()   # the re-shelving demos too (recorded once, then cached)
    os.makedirs(args.out, exist_ok=True)
    fams = args.families.split(",") if args.families else sorted(FAMILIES)
    results = {}
    for name in args.candidates.split(","):
        path = os.path.join(args.out, f"{name}.json")
        res = {"families": {}}
        if os.path.exists(path):   # a family a candidate was scored on is not run again
            with open(path) as f:
                res = json.load(f)
        missing = [f for f in fams if f not in res["families"]]
        if missing:
            new = run_suite(missing, ["tpgp"], CANDIDATES[name], stage="validation", quick=args.quick,
                            jobs=args.jobs, keep_rollouts=0)
            new.pop("_raw")
            res = {**new, "families": {**res["families"], **new["families"]},
                   "wall_s": res.get("wall_s", 0.0) + new["wall_s"]}
            write_json(path, res)
        results[name] = {**res, "families": {f: res["families"][f] for f in fams}}
    s = scores(results)
    out = {"candidates": {c: CANDIDATES[c] for c in results}, "scores": s, "choice": choose(s),
           "frechet": {c: {f: v["methods"]["tpgp"]["frechet"] for f, v in r["families"].items()}
                       for c, r in results.items()},
           "goal_rate": {c: {f: v["methods"]["tpgp"]["goal_rate"] for f, v in r["families"].items()}
                         for c, r in results.items()}}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
