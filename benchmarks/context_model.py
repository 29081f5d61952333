"""Benchmark: a trajectory model that sees every frame's pose at once, against the number of demos, printed as JSON.

    .venv/bin/python benchmarks/context_model.py --task two-frame [--demos 15,45,135] [--seeds 3,4,5] [--test 100]

TPGP's local policies each see one frame; the transit between two frames is
set by both frames' poses (`skills.tasks`: a Hermite curve from one frame's
exit to the next frame's entry), and that is where its Frechet distance is set
(the sessions' notes on issue 3). This script asks what a model gains that
sees all poses at once, in its simplest form, a linear task parameterisation:

* align the N demos with TPGP's keypoint alignment (`align_keypoints`) and
  resample each frame's local positions on a grid of 401 progress values;
* per frame m and grid point, ridge-regress (`--ridge` on standardised
  features, default 1) the local position on the start in frame m's
  coordinates and every other frame's pose in frame m's coordinates (origin
  and x-axis), i.e. ``xi_m(phi) = a_m(phi) + B_m(phi) c_m``;
* in a new configuration each frame predicts its local path; the rollout
  follows frame m's prediction (mapped to the global frame) between the
  midpoints of consecutive common keypoints, a hard switch like TPGP's learned
  relevance.

It is scored like `benchmarks/data_scaling.py`: mean and median Frechet
distance to the expert trajectory and mean distance to each goal on the
validation configurations ``sample_configurations(task, n, seed + 20000)``,
so the figures sit beside that script's TPGP and TPGMM figures for the same
seed and N. It is a diagnostic, not a method of the library: it needs no
training beyond least squares and runs in seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from data_scaling import VALIDATION_OFFSET, score  # noqa: E402
from skills import tasks  # noqa: E402
from skills.alignment import align_keypoints  # noqa: E402
from skills.result import RolloutResult  # noqa: E402
from tpgp.commands.bench2d import make_cases  # noqa: E402

GRID = np.linspace(0.0, 1.0, 401)


def context(start, frames, m: int) -> np.ndarray:
    """Features of frame m: the start and the other frames' origins and x-axes, in m's coordinates."""
    f = frames[m]
    feats = [f.to_local(np.asarray(start, float)[None])[0]]
    for k, g in enumerate(frames):
        if k != m:
            feats += [f.to_local(g.origin[None])[0], f.vector_to_local(g.rotation[:, 0])]
    return np.concatenate(feats)


class LinearContextModel:
    """Per frame and progress value, local position = a(phi) + B(phi) c (ridge, standardised c)."""

    def __init__(self, demos, ridge: float):
        al = align_keypoints(demos)
        self.common = al.common
        A = al.demos
        self.M = A[0].n_frames
        self.fits = []
        for m in range(self.M):
            Y = np.stack([np.stack([np.interp(GRID, dm.phase, dm.local_positions(m)[:, j]) for j in range(dm.dim)], 1)
                          for dm in A])                                                    # (N, G, d)
            C = np.stack([context(dm.positions[0], dm.frames, m) for dm in A])
            c_mean, c_std = C.mean(0), np.maximum(C.std(0), 1e-9)
            Cn = (C - c_mean) / c_std
            y_mean = Y.mean(0)
            B = np.linalg.solve(Cn.T @ Cn + ridge * np.eye(Cn.shape[1]), Cn.T @ (Y - y_mean).reshape(len(A), -1))
            self.fits.append((y_mean, B.reshape(Cn.shape[1], *y_mean.shape), c_mean, c_std))

    def rollout(self, start, frames):
        """The path from `start` (d,) under `frames` as a `RolloutResult`; batched like
        TPGP's (starts (B, d) and B frame lists give a list), for `run_method`."""
        start = np.asarray(start, float)
        if start.ndim == 2:
            return [self.rollout(s, f) for s, f in zip(start, frames)]
        switch = 0.5 * (self.common[:-1] + self.common[1:])
        owner = np.searchsorted(switch, GRID)                                              # frame followed at each phi
        path = np.empty((len(GRID), len(start)))
        for m, (y_mean, B, c_mean, c_std) in enumerate(self.fits):
            sel = owner == m
            local = y_mean[sel] + np.einsum("c,cgd->gd", (context(start, frames, m) - c_mean) / c_std, B[:, sel])
            path[sel] = frames[m].to_global(local)
        return RolloutResult(positions=path, phase=GRID.copy(), relevance=np.eye(self.M)[owner],
                             std=np.zeros_like(path))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", required=True, choices=sorted(tasks.TASKS))
    p.add_argument("--demos", default="15,45,135", help="comma-separated demo counts N (default 15,45,135)")
    p.add_argument("--seeds", default="3,4,5", help="comma-separated seeds of the demos and configurations")
    p.add_argument("--test", type=int, default=100, help="validation configurations per seed (default 100)")
    p.add_argument("--ridge", type=float, default=1.0, help="ridge penalty on standardised features (default 1)")
    args = p.parse_args(argv)
    try:
        sizes = [int(s) for s in args.demos.split(",") if s.strip()]
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        p.error("--demos and --seeds take comma-separated integers such as 15,45,135")
    if not sizes or min(sizes) < 2 or not seeds:
        p.error("pass at least one seed and demo counts of at least 2 (the alignment compares demos pairwise)")
    if args.test < 1:
        p.error("--test must be at least 1")
    if not (args.ridge > 0 and np.isfinite(args.ridge)):
        p.error(f"--ridge {args.ridge}: pass a finite penalty > 0 (with few demos the features outnumber them)")
    out = {"benchmark": "linear context model against the number of demonstrations", "task": args.task,
           "ridge": args.ridge, "n_test": args.test, "runs": []}
    for seed in seeds:
        cases = make_cases(args.task, configs=tasks.sample_configurations(args.task, args.test,
                                                                          seed + VALIDATION_OFFSET))
        for n in sizes:
            model = LinearContextModel(tasks.generate(args.task, n, seed), args.ridge)
            run = {"seed": seed, "demos": n, **score(model, cases)}
            out["runs"].append(run)
            print(f"seed {seed}, N = {n}: Frechet {run['frechet_mean']:.3f}", file=sys.stderr, flush=True)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
