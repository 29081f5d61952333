"""Benchmark: where the time of `tpgp reshelve` goes, per stage, as JSON.

    .venv/bin/python -m benchmarks.reshelve [--demos-dir out/reshelve] [--trials 1] [--seed 0]

With `--demos-dir` (a `tpgp reshelve --out` folder) it reuses the recorded
demos; otherwise it records 2 + 1. Prints JSON: seconds to record one demo
(and its simulated time), to fit the skill, to generate one attractor sequence
(rollout + orientation + gripper), to IK-check it, and to execute one trial
(with its real-time factor). Wall-clock on this machine, shared with whatever
else runs on its cores.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demos-dir", default=None)
    p.add_argument("--trials", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()

    import torch

    torch.set_num_threads(1)
    from robot.demonstrator import Demonstrator
    from robot.scenario import load_scenario, sample_configuration
    from robot.station import build_station
    from skills import load_demonstrations
    from tpgp.reshelving import (ReshelvingSkill, check_attractors_ik, configuration_seed, perceive_configuration,
                                 run_trial)

    scenario = load_scenario()
    demonstrator = Demonstrator(scenario)
    out: dict = {"cpu_count": os.cpu_count()}
    t0 = time.perf_counter()
    rec = demonstrator.record(sample_configuration(configuration_seed(a.seed, "demo", 0), scenario),
                              seed=configuration_seed(a.seed, "demo", 0))
    out["record_one_demo"] = {"wall_s": time.perf_counter() - t0, "sim_s": rec.sim_time,
                              "samples": rec.demo.n_samples, "attempts": rec.attempts}
    if a.demos_dir:
        policy = load_demonstrations(os.path.join(a.demos_dir, "demos.npz"))
        relevance = load_demonstrations(os.path.join(a.demos_dir, "relevance_demos.npz"))
    else:
        policy = [rec.demo, demonstrator.record(sample_configuration(configuration_seed(a.seed, "demo", 1), scenario),
                                                seed=configuration_seed(a.seed, "demo", 1)).demo]
        relevance = [demonstrator.record(sample_configuration(configuration_seed(a.seed, "relevance", 0), scenario),
                                         seed=configuration_seed(a.seed, "relevance", 0)).demo]
    t0 = time.perf_counter()
    skill = ReshelvingSkill.fit(policy, relevance, seed=a.seed)
    out["fit"] = {"wall_s": time.perf_counter() - t0, "n_policy": len(policy), "n_relevance": len(relevance),
                  **{k: float(v) for k, v in getattr(skill.model, "timings", {}).items()}}
    config = sample_configuration(configuration_seed(a.seed, "trial", 0), scenario)
    t0 = time.perf_counter()
    frames, true, p, q = perceive_configuration(scenario, config, demonstrator.camera_configs, demonstrator.views,
                                                demonstrator.detector)
    out["build_and_perceive_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    seq, _ = skill.attractors(p, q, frames)
    out["generate"] = {"wall_s": time.perf_counter() - t0, "attractors": len(seq), "duration_s": seq.duration}
    station = build_station(scenario, config)
    t0 = time.perf_counter()
    check_attractors_ik(station, seq)
    out["ik_check_s"] = time.perf_counter() - t0
    trials = []
    for k in range(a.trials):
        seed = configuration_seed(a.seed, "trial", k)
        tr = run_trial(skill, scenario, k, seed, demonstrator=demonstrator)
        trials.append({"seed": seed, "success": tr.success, "wall_s": tr.wall_time, "sim_s": tr.sim_time,
                       "real_time_factor": tr.sim_time / tr.wall_time if tr.wall_time else None})
    out["trials"] = trials
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
