"""Benchmark: how far a human-like demonstration lies from the expert trajectory, printed as JSON.

    .venv/bin/python benchmarks/demo_floor.py [--seed 0] [--test 100] [--bench2d TASK=FILE ...]

`tpgp bench2d` scores test rollouts by their Frechet distance to the expert
trajectory of each test configuration (constant speed, no path variation). A
demonstration drawn in that very configuration by the generator's simulated
person (+-20 % path variation, noise, pauses; `skills.tasks`) is not the expert
trajectory either: its Frechet distance to it is the spread of the demonstrator
itself, a floor that no imitation of such demos can be expected to beat by
much. This script draws one such demonstration in each of bench2d's test
configurations (the same configurations: same seed rule as the command) and
reports the distribution of that distance per task.

With ``--bench2d two-frame=FILE`` (a `tpgp bench2d --json` result) it also
prints the test Frechet of every method there and the issue-3 targets in
absolute terms (0.6x TPGMM's on two-frame, 0.45x on three-frame), next to the floor.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from skills import tasks  # noqa: E402
from skills.metrics import frechet_distance  # noqa: E402

TARGET_RATIO = {"two-frame": 0.6, "three-frame": 0.45}


def demo_floor(task: str, seed: int, n_test: int) -> np.ndarray:
    """Frechet distance of a fresh demonstration to the expert trajectory in each
    of bench2d's test configurations for `seed` (n_test,)."""
    test_seed = int(np.random.default_rng([seed, 2]).integers(0, 2**31 - 1))  # as `tpgp bench2d`
    configs = tasks.sample_configurations(task, n_test, test_seed)
    demo_seeds = np.random.default_rng([seed, 4]).integers(0, 2**31 - 1, size=n_test)
    return np.array([frechet_distance(tasks.demonstrate(task, c.start, c.frames, int(s)).positions,
                                      tasks.expert_trajectory(task, c.start, c.frames))
                     for c, s in zip(configs, demo_seeds)])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0, help="bench2d's --seed (default 0)")
    p.add_argument("--test", type=int, default=100, help="bench2d's --test (default 100)")
    p.add_argument("--bench2d", action="append", default=[], metavar="TASK=FILE",
                   help="a `tpgp bench2d --json` result for TASK, to set the targets beside the floor")
    args = p.parse_args(argv)
    results = {}
    for arg in args.bench2d:
        task, _, path = arg.partition("=")
        if task not in tasks.TASKS or not path:
            p.error(f"--bench2d {arg!r}: pass TASK=FILE with TASK one of {sorted(tasks.TASKS)}")
        with open(path) as f:
            results[task] = json.load(f)
    out = {"benchmark": "human-like demonstration vs expert trajectory (the Frechet floor of bench2d)",
           "seed": args.seed, "n_test": args.test, "tasks": {}}
    for task in tasks.TASKS:
        fr = demo_floor(task, args.seed, args.test)
        entry = {"demo_frechet": {"mean": float(fr.mean()), "median": float(np.median(fr)),
                                  "p90": float(np.percentile(fr, 90))}}
        if task in results:
            methods = results[task]["methods"]
            test = {m: v["frechet"]["test"] for m, v in methods.items()}
            tpgmm = min(v for m, v in test.items() if m.startswith("tpgmm")) if any(
                m.startswith("tpgmm") for m in test) else None
            entry["bench2d_test_frechet"] = test
            if tpgmm is not None:
                target = TARGET_RATIO[task] * tpgmm
                entry["target_tpgp_frechet"] = {"ratio_to_best_tpgmm": TARGET_RATIO[task], "value": target,
                                                "over_demo_floor": target / float(fr.mean())}
            entry["tpgp_over_demo_floor"] = test["tpgp"] / float(fr.mean()) if "tpgp" in test else None
        out["tasks"][task] = entry
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
