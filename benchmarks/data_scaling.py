"""Benchmark: TPGP and TPGMM test Frechet distance against the number of demonstrations, printed as JSON.

    .venv/bin/python benchmarks/data_scaling.py --task two-frame [--demos 15,45,135] [--seed 5] [--test 100]

`tpgp bench2d` compares the methods at one data size (10 + 5 demos). This
script asks how each method's error falls with more demonstrations of the
same generated task, which separates what more data fixes from what the
model's structure keeps:

* TPGP as bench2d fits it: local policies on all N demos, the frame relevance
  cross-fitted over 3 folds of them (`TPGP.fit(demos)`), TPGP's defaults (bench2d itself now adds
  `end_rest` 20, `augment_horizon_to_go` 0.4, `relevance_delay` "auto" and `transit_bridge` True; the
  figures here were measured without them);
* TPGMM, both sequence variants, on the same N demos with bench2d's tuned
  settings (`TPGMM_SETTINGS`, tuned at 15 demos; more data can only favour more
  states, so these settings do not flatter TPGMM at the larger sizes).

Scores are on validation configurations (``sample_configurations(task, n,
seed + 20000)``, the rule of the sessions' validation sweeps), not on bench2d's
test configurations, and against the expert trajectory as in bench2d. Each
entry has the mean and median Frechet distance, the mean distance to each
goal and the training time. It takes a few minutes per size on one thread
(TPGP's cross-fitted fit trains 4 sets of local policies: about 2 min at 45
two_frame demos, 8 min at 135).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from skills import tasks  # noqa: E402
from skills.benchmark import run_method  # noqa: E402
from skills.tpgp import TPGP, TPGPConfig, _min_demos_for_folds, fold_policy_demos  # noqa: E402
from tpgp.commands.bench2d import TPGMM_SETTINGS, make_cases, tpgmm_factory  # noqa: E402

VALIDATION_OFFSET = 20000


def score(skill, cases) -> dict:
    s = run_method(skill, cases, progress=False)
    return {"frechet_mean": float(s.frechet.mean()), "frechet_median": float(np.median(s.frechet)),
            "goal_distance_mean": [float(v) for v in s.goal_distance.mean(axis=0)]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", required=True, choices=sorted(tasks.TASKS))
    p.add_argument("--demos", default="15,45,135", help="comma-separated demo counts N (default 15,45,135)")
    p.add_argument("--seed", type=int, default=5, help="seed of the demos, the fits and the configurations")
    p.add_argument("--test", type=int, default=100, help="validation configurations (default 100)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = p.parse_args(argv)
    try:
        sizes = [int(s) for s in args.demos.split(",") if s.strip()]
    except ValueError:
        p.error(f"--demos {args.demos!r}: pass comma-separated integers such as 15,45,135")
    folds = TPGPConfig.relevance_folds
    if not sizes or any(fold_policy_demos(n, folds) < 2 for n in sizes):
        p.error(f"--demos {args.demos!r}: TPGP cross-fits its relevance over {folds} folds, which needs at least "
                f"{_min_demos_for_folds(folds)} demos per size")
    if args.test < 1:
        p.error("--test must be at least 1")
    import torch

    torch.set_num_threads(args.threads)
    cases = make_cases(args.task, configs=tasks.sample_configurations(args.task, args.test,
                                                                      args.seed + VALIDATION_OFFSET))
    out = {"benchmark": "test Frechet against the number of demonstrations", "task": args.task, "seed": args.seed,
           "n_test": args.test,
           "tpgmm_settings": {k: list(v) for k, v in TPGMM_SETTINGS[args.task].items()}, "sizes": []}
    for n in sizes:
        demos = tasks.generate(args.task, n, args.seed)
        entry = {"demos": n, "methods": {}}
        t = time.perf_counter()
        skill = TPGP(seed=args.seed).fit(demos)
        entry["methods"]["tpgp"] = {**score(skill, cases), "fit_s": time.perf_counter() - t}
        for seq, settings in TPGMM_SETTINGS[args.task].items():
            t = time.perf_counter()
            model = tpgmm_factory(seq, settings, args.seed)(demos)
            entry["methods"][f"tpgmm-{seq}"] = {**score(model, cases), "fit_s": time.perf_counter() - t}
        tp = entry["methods"]["tpgp"]["frechet_mean"]
        entry["tpgp_over_tpgmm"] = {m: tp / v["frechet_mean"] for m, v in entry["methods"].items() if m != "tpgp"}
        out["sizes"].append(entry)
        print(f"N = {n}: " + ", ".join(f"{m} {v['frechet_mean']:.3f}" for m, v in entry["methods"].items()),
              file=sys.stderr, flush=True)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
