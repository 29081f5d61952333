"""Benchmark: how far a human-like demonstration lies from the expert trajectory, printed as JSON.

    .venv/bin/python benchmarks/demo_floor.py [--seed 0] [--test 100] [--demos 15] [--bench2d TASK=FILE ...]

`tpgp bench2d` scores test rollouts by their Frechet distance to the expert
trajectory of each test configuration (constant speed, no path variation). A
demonstration drawn in that very configuration by the generator's simulated
person (+-20 % path variation, noise, pauses; `skills.tasks`) is not the expert
trajectory either: its Frechet distance to it is the spread of the demonstrator
itself, a floor that no imitation of such demos can be expected to beat by
much. This script draws one such demonstration in each of bench2d's test
configurations (the same configurations: same seed rule as the command) and
reports the distribution of that distance per task.

Two references that learn nothing put TPGP and TPGMM in context on the same
test configurations, from the demonstrations bench2d trains on (the same seed
rule, ``--demos`` of them: bench2d's ``--demos`` + ``--relevance-demos``, 15), after
TPGP's keypoint alignment (`skills.alignment.align_keypoints`):

* ``transport-smoothstep``: every demo carried into the test configuration
  through the start (a translation) and through each frame, blended from one
  frame's copy to the next between the common keypoints by a smoothstep of the
  segment's progress (`skills.benchmark.transport_blend`), then averaged;
* ``oracle-best-demo``: the one blended demo closest to the expert trajectory,
  chosen by looking at the answer;
* ``transport-warp``: every demo carried into the test configuration by one
  thin-plate spline of the plane through the start and each frame's origin and
  unit axis tips (`skills.benchmark.transport_warp`, in the spirit of GP
  transportation: where a point moves depends on where it is), then averaged;
* ``oracle-best-warp``: the one warped demo closest to the expert trajectory.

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
from skills.alignment import align_keypoints  # noqa: E402
from skills.benchmark import frame_keypoints, transport_blend, transport_warp  # noqa: E402
from skills.frames import Frame  # noqa: E402
from skills.metrics import frechet_distance  # noqa: E402

TARGET_RATIO = {"two-frame": 0.6, "three-frame": 0.45}


def demo_floor(task: str, seed: int, n_test: int) -> np.ndarray:
    """Frechet distance of a fresh demonstration to the expert trajectory in each
    of bench2d's test configurations for `seed` (n_test,)."""
    configs = bench2d_test_configurations(task, seed, n_test)
    demo_seeds = np.random.default_rng([seed, 4]).integers(0, 2**31 - 1, size=n_test)
    return np.array([frechet_distance(tasks.demonstrate(task, c.start, c.frames, int(s)).positions,
                                      tasks.expert_trajectory(task, c.start, c.frames))
                     for c, s in zip(configs, demo_seeds)])


def bench2d_test_configurations(task: str, seed: int, n_test: int):
    """bench2d's test configurations for `seed`."""
    test_seed = int(np.random.default_rng([seed, 2]).integers(0, 2**31 - 1))  # as `tpgp bench2d`
    return tasks.sample_configurations(task, n_test, test_seed)


def configuration_keypoints(start, frames) -> np.ndarray:
    """The start and every frame's origin and unit axis tips (the tasks' unit), the points a warp moves."""
    return np.vstack([np.asarray(start, dtype=float)[None], frame_keypoints(frames, 1.0)])


def _carried_demos(demos, configs, samples, carry) -> np.ndarray:
    """Every aligned demo, resampled at `samples` even values of its phase, carried into every
    configuration by ``carry(x, u, knots, demo, config)``: (n_configs, n_demos, samples, d)."""
    alignment = align_keypoints(demos)
    u = np.linspace(0.0, 1.0, samples)
    knots = np.concatenate([[0.0], alignment.common])
    paths = [np.stack([np.interp(u, d.phase, d.positions[:, j]) for j in range(d.dim)], 1) for d in alignment.demos]
    return np.array([[carry(x, u, knots, d, cfg) for d, x in zip(alignment.demos, paths)] for cfg in configs])


def _start_and_frames(start, frames):
    return [Frame(np.asarray(start, dtype=float), np.eye(len(start)))] + list(frames)


def transported_demos(demos, configs, samples: int = 200) -> np.ndarray:
    """Every demo carried into every configuration through the start and each frame,
    blended between the common keypoints: (n_configs, n_demos, samples, 2)."""
    return _carried_demos(demos, configs, samples, lambda x, u, knots, d, cfg: transport_blend(
        x, u, knots, _start_and_frames(d.positions[0], d.frames), _start_and_frames(cfg.start, cfg.frames)))


def warped_demos(demos, configs, samples: int = 200) -> np.ndarray:
    """Every demo carried into every configuration by a thin-plate spline through the
    start and the frames' keypoints: (n_configs, n_demos, samples, 2)."""
    return _carried_demos(demos, configs, samples, lambda x, u, knots, d, cfg: transport_warp(
        x, configuration_keypoints(d.positions[0], d.frames), configuration_keypoints(cfg.start, cfg.frames)))


def references(task: str, seed: int, n_test: int, n_demos: int) -> dict[str, np.ndarray]:
    """Frechet distance to the expert trajectory of every reference in each test configuration."""
    configs = bench2d_test_configurations(task, seed, n_test)
    demos = tasks.generate(task, n_demos, seed)
    experts = [tasks.expert_trajectory(task, cfg.start, cfg.frames) for cfg in configs]
    res = {}
    for mean_name, oracle_name, carry in (("transport-smoothstep", "oracle-best-demo", transported_demos),
                                          ("transport-warp", "oracle-best-warp", warped_demos)):
        copies = carry(demos, configs)
        res[mean_name] = np.array([frechet_distance(cc.mean(0), ex) for cc, ex in zip(copies, experts)])
        res[oracle_name] = np.array([min(frechet_distance(c, ex) for c in cc) for cc, ex in zip(copies, experts)])
    return res


def _stats(values: np.ndarray) -> dict:
    return {"mean": float(values.mean()), "median": float(np.median(values)), "p90": float(np.percentile(values, 90))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0, help="bench2d's --seed (default 0)")
    p.add_argument("--test", type=int, default=100, help="bench2d's --test (default 100)")
    p.add_argument("--demos", type=int, default=15,
                   help="demonstrations the references transport (bench2d's --demos + --relevance-demos; default 15)")
    p.add_argument("--bench2d", action="append", default=[], metavar="TASK=FILE",
                   help="a `tpgp bench2d --json` result for TASK, to set the targets beside the floor")
    args = p.parse_args(argv)
    if args.test < 1:
        p.error(f"--test {args.test}: pass at least 1 test configuration")
    if args.demos < 2:
        p.error(f"--demos {args.demos}: the keypoint alignment needs at least 2 demonstrations")
    results = {}
    for arg in args.bench2d:
        task, _, path = arg.partition("=")
        if task not in tasks.TASKS or not path:
            p.error(f"--bench2d {arg!r}: pass TASK=FILE with TASK one of {sorted(tasks.TASKS)}")
        with open(path) as f:
            res = json.load(f)
        # the figures set side by side must come from the same configurations and demos
        ran = {"task": res.get("task"), "seed": res.get("seed"), "test": res.get("n_test"),
               "demos": (res.get("n_policy_demos") or 0) + (res.get("n_relevance_demos") or 0)}
        asked = {"task": task, "seed": args.seed, "test": args.test, "demos": args.demos}
        differ = [k for k in asked if ran[k] != asked[k]]
        if differ:
            p.error(f"--bench2d {arg!r} was run with " + ", ".join(f"{k} {ran[k]}" for k in differ) + "; pass "
                    + " ".join(f"--{k} {ran[k]}" for k in differ if k != "task") + " (or that task's file) so "
                    "that the floor and the references use its configurations and demos")
        results[task] = res
    out = {"benchmark": "human-like demonstration vs expert trajectory (the Frechet floor of bench2d), and references that learn nothing",
           "seed": args.seed, "n_test": args.test, "n_demos": args.demos, "tasks": {}}
    for task in tasks.TASKS:
        fr = demo_floor(task, args.seed, args.test)
        entry = {"demo_frechet": _stats(fr),
                 "references": {k: _stats(v) for k, v in references(task, args.seed, args.test, args.demos).items()}}
        if task in results:
            methods = results[task]["methods"]
            test = {m: v["frechet"]["test"] for m, v in methods.items()}
            tpgmm = min(v for m, v in test.items() if m.startswith("tpgmm")) if any(
                m.startswith("tpgmm") for m in test) else None
            entry["bench2d_test_frechet"] = test
            if tpgmm is not None:
                target = TARGET_RATIO[task] * tpgmm
                entry["target_tpgp_frechet"] = {
                    "ratio_to_best_tpgmm": TARGET_RATIO[task], "value": target,
                    "over_demo_floor": target / float(fr.mean()),
                    "over_oracle_best_demo": target / entry["references"]["oracle-best-demo"]["mean"],
                    "over_oracle_best_warp": target / entry["references"]["oracle-best-warp"]["mean"]}
            has = "tpgp" in test
            entry["tpgp_over_demo_floor"] = test["tpgp"] / float(fr.mean()) if has else None
            for ref in ("oracle-best-demo", "oracle-best-warp"):
                entry["tpgp_over_" + ref.replace("-", "_")] = (
                    test["tpgp"] / entry["references"][ref]["mean"] if has else None)
        out["tasks"][task] = entry
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
