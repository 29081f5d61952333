"""Training and rollout cost of `TPGP().fit(demos)` on the suite's 2-D families; prints JSON.

    .venv/bin/python -m benchmarks.train_rollout [--families two-frame,four-frame] [--threads 1] [--repeats 3]

For each family: its first validation problem's demos (15 for the synthetic families), fitted
as a user would (`TPGP(seed=0).fit(demos)`, the relevance cross-fitted), on `--threads` torch
threads (the target, <= 60 s for 15 2-D demos, is for one). Reports the wall and process CPU
time of the fit and of each of its stages (`TPGP.timings`), and the time of one batched rollout
of the problem's cases (best of `--repeats`) with its cost per step. Wall times depend on what
else runs; with one thread the CPU times are the cost itself.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--families", default="two-frame,three-frame,pass-by,dwell,corner,four-frame")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)

    import numpy as np
    import torch

    from skills import TPGP
    from skills.families import family

    torch.set_num_threads(args.threads)
    out = {"threads": args.threads, "families": {}}
    for name in args.families.split(","):
        problem = family(name).problems("validation")[0]
        t0, c0 = time.perf_counter(), time.process_time()
        skill = TPGP(seed=args.seed).fit(problem.demos)
        fit_s, fit_cpu_s = time.perf_counter() - t0, time.process_time() - c0
        starts = np.stack([c.start for c in problem.cases])
        frames = [c.frames for c in problem.cases]
        times = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            outs = skill.rollout(starts, frames)
            times.append(time.perf_counter() - t)
        steps = max(len(o) for o in outs) - 1
        out["families"][name] = {
            "demos": len(problem.demos), "frames": skill.n_frames, "fit_s": fit_s, "fit_cpu_s": fit_cpu_s,
            "stages_s": skill.timings, "rollout_cases": len(starts), "rollout_batch_s": min(times),
            "rollout_per_step_ms": 1000 * min(times) / steps}
        print(name, f"fit {fit_s:.1f} s (CPU {fit_cpu_s:.1f} s)", file=sys.stderr, flush=True)
    fits = [v["fit_cpu_s"] for v in out["families"].values()]
    out["fit_cpu_s"] = {"median": float(np.median(fits)), "max": float(np.max(fits))}
    out["load_average"] = os.getloadavg()[0]
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
