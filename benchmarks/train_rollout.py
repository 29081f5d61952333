"""Training and rollout cost of TPGP on a 2-D task; prints JSON.

    .venv/bin/python -m benchmarks.train_rollout [--task two-frame] [--seed 0] [--threads 2] [--repeats 5]

The targets are for this machine's 2 cores, so torch uses 2 threads by default
(capped at the machine's CPU count). Wall-clock times depend on what else runs
on the machine; with --threads 1 the *_cpu_s fields (process CPU time) are the
cost itself.
Reports the training time of the local policies and of the frame relevance,
the time of 100 batched rollouts (best of --repeats), the number of steps and
the cost per step, and the single-rollout time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time



def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="two-frame", choices=["two-frame", "three-frame"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--demos", type=int, default=10)
    p.add_argument("--relevance-demos", type=int, default=5)
    p.add_argument("--rollouts", type=int, default=100)
    p.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)

    import numpy as np
    import torch

    from skills import TPGP, tasks

    torch.set_num_threads(args.threads)
    demos = tasks.generate(args.task, args.demos + args.relevance_demos, args.seed)
    t0, c0 = time.perf_counter(), time.process_time()
    skill = TPGP(seed=args.seed).fit(demos[:args.demos], demos[args.demos:])
    train_s, train_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    configs = tasks.sample_configurations(args.task, args.rollouts, args.seed + 10_000)
    starts, frames = np.stack([c.start for c in configs]), [c.frames for c in configs]
    times, cpu = [], []
    for _ in range(args.repeats):
        t, c = time.perf_counter(), time.process_time()
        outs = skill.rollout(starts, frames)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    steps = max(len(o) for o in outs) - 1
    t = time.perf_counter()
    skill.rollout(starts[0], frames[0])
    single_s = time.perf_counter() - t
    print(json.dumps({
        "task": args.task, "threads": args.threads, "demos": args.demos, "relevance_demos": args.relevance_demos,
        "train_s": train_s,
        "train_cpu_s": train_cpu_s,
        "train_alignment_s": skill.timings["alignment_s"],
        "train_local_policies_s": skill.timings["local_policies_s"],
        "train_relevance_s": skill.timings["relevance_s"],
        "rollouts": args.rollouts,
        "rollout_batch_s": min(times),
        "rollout_batch_s_all": times,
        "rollout_batch_cpu_s": min(cpu),
        "steps": steps,
        "per_step_ms": 1000 * min(times) / steps,
        "single_rollout_s": single_s,
        "load_average": os.getloadavg()[0],
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
