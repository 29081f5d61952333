"""Wall time of one batch of re-shelving trials with 1 and with 2 workers; prints JSON.

    .venv/bin/python -m benchmarks.study_scaling [--trials 12] [--skill FILE] [--jobs 1,2] [--seed 0]

The same trials (perceive, roll out, IK-check, execute, judge; `tpgp.reshelving.run_tasks`) run
once per worker count: 1 in this process, more as Ray actors on a local cluster. Each wall time
includes starting the workers (the cluster, the actors' imports, scenario and demonstrator).
Without `--skill` a small TPGP skill is fitted on the demonstrator's planned demos first (not
timed). Also reports whether the results are equal across worker counts (numbers to 1e-9).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

SMALL = dict(iterations=30, n_inducing=24, relevance_iterations=40, relevance_inducing=8)


def small_skill(path: str) -> str:
    """A small TPGP re-shelving skill fitted on 3 + 1 planned demos, saved to `path`."""
    from robot.demonstrator import planned_demonstration
    from robot.scenario import load_scenario, sample_configuration
    from tpgp.reshelving import ReshelvingSkill

    scenario = load_scenario()
    demos = [planned_demonstration(scenario, sample_configuration(100 + i, scenario), seed=i) for i in range(4)]
    ReshelvingSkill.fit(demos[:3], demos[3:], seed=0, **SMALL).save(path)
    return path


def same(a, b, rel=1e-9) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or math.isclose(a, b, rel_tol=rel, abs_tol=1e-12)
    return a == b


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=12)
    p.add_argument("--skill", default=None, help="a saved re-shelving skill (default: a small one fitted here)")
    p.add_argument("--jobs", default="1,2", help="worker counts to time, comma-separated")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)

    import torch

    from tpgp.reshelving import ResultLog, WorkerPool, configuration_seed, run_tasks, trial_task
    from tpgp.reshelving.parallel import failed_trial

    torch.set_num_threads(1)
    work = tempfile.mkdtemp(prefix="study_scaling_")
    skill = os.path.abspath(a.skill) if a.skill else small_skill(os.path.join(work, "skill.pt"))
    tasks = [trial_task("trials", skill, k, configuration_seed(a.seed, "trial", k), {}) for k in range(a.trials)]
    wall, results = {}, {}
    for jobs in [int(j) for j in a.jobs.split(",")]:
        log = ResultLog(os.path.join(work, f"trials_{jobs}.jsonl"), {"jobs": jobs})
        t0 = time.perf_counter()
        with WorkerPool(jobs) as pool:
            results[jobs] = run_tasks(pool, tasks, log, failed=failed_trial, desc=f"{jobs} worker(s)", unit="trial")
        wall[jobs] = time.perf_counter() - t0
    counts = sorted(wall)
    strip = [{k: v for k, v in r.items() if k != "wall_time"} for r in results[counts[0]]]
    out = {"wall_s": {str(j): round(wall[j], 1) for j in counts},
           "speedup": round(wall[counts[0]] / wall[counts[-1]], 2),
           "trials": a.trials, "cpu_count": os.cpu_count(),
           "mean_trial_wall_s": {str(j): round(sum(r["wall_time"] for r in results[j]) / max(1, a.trials), 1)
                                 for j in counts},
           "success": {str(j): int(sum(r["success"] for r in results[j])) for j in counts},
           "differing_trials": {str(j): [k for k, (x, r) in enumerate(zip(strip, results[j]))
                                         if not same(x, {f: v for f, v in r.items() if f != "wall_time"})]
                                for j in counts[1:]}}
    out["equal_results"] = not any(out["differing_trials"].values())
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
