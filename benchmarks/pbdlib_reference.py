"""Benchmark: non-learned references for pbdlib's reach_target protocol, printed as JSON.

    .venv/bin/python benchmarks/pbdlib_reference.py [--seeds 0,1,2,3] [--repeats 20] [--warp-scale 10] [--data PATH]

`tpgp bench-pbdlib` scores each method by the median Frechet distance (and FDE)
of its reproduction to each held-out demonstration. References that learn
nothing put those figures in context, on the very same splits:

* ``transport-<blend>``: every training demo, resampled to 100 points, is carried
  into the held-out configuration twice, through the start frame and through the
  target frame (``R' R^T (x - o) + o'``); the two copies are blended with a fixed
  weight of normalised time (``linear``: s, ``smoothstep``: 3s^2 - 2s^3), and the
  reproduction is the mean of the blended copies. It knows which frame matters
  when, which TPGP and TPGMM have to learn.
* ``oracle-best-demo``: the one blended (smoothstep) training demo closest to the
  held-out demo, chosen by looking at the held-out demo: no method that sees only
  the training demos can be expected to beat it by much.

Each seed's medians come with the 95 % bootstrap interval over whole splits
(`skills.metrics.median_interval`), as in `tpgp bench-pbdlib`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from skills.benchmark import frame_keypoints, smoothstep, transport_blend, transport_warp  # noqa: E402
from skills.errors import SkillError  # noqa: E402
from skills.metrics import final_displacement_error, frechet_distance, median_interval  # noqa: E402
from tpgp.commands.bench_pbdlib import DEFAULT_DATA, TARGET_FRAME, load_reach_target, protocol_splits  # noqa: E402

BLENDS = {"linear": lambda s: s, "smoothstep": smoothstep}
SAMPLES = 100
WARP_SCALE = 10.0


def _resampled(d) -> np.ndarray:
    """A demo's positions at SAMPLES even values of normalised time (SAMPLES, d)."""
    s, t = np.linspace(0.0, 1.0, SAMPLES), np.linspace(0.0, 1.0, d.n_samples)
    return np.stack([np.interp(s, t, d.positions[:, j]) for j in range(d.dim)], 1)


def blended_copies(train, held, blend) -> np.ndarray:
    """Every training demo carried into `held`'s frames through frame 0 and frame 1,
    blended by `blend(s)` of normalised time s: (n_train, SAMPLES, d)."""
    s = np.linspace(0.0, 1.0, SAMPLES)
    return np.stack([transport_blend(_resampled(d), s, [0.0, 1.0], d.frames[:2], held.frames[:2], blend)
                     for d in train])


def warped_copies(train, held, scale: float = WARP_SCALE) -> np.ndarray:
    """Every training demo carried into `held`'s frames by a thin-plate spline through
    both frames' keypoints: (n_train, SAMPLES, d)."""
    to = frame_keypoints(held.frames[:2], scale)
    return np.stack([transport_warp(_resampled(d), frame_keypoints(d.frames[:2], scale), to) for d in train])


def _score(res, name, reproduction, held):
    """Append the Frechet distance and FDE of `reproduction` to `held` under `res[name]`."""
    res[name]["frechet"].append(frechet_distance(reproduction, held.positions))
    res[name]["fde"].append(final_displacement_error(reproduction, held.positions, held.frames[TARGET_FRAME]))


def references(demos, splits, warp_scale: float = WARP_SCALE) -> dict[str, dict[str, list[float]]]:
    """Per reference, the Frechet distance and FDE of each held-out reproduction."""
    names = [f"transport-{b}" for b in BLENDS] + ["oracle-best-demo", "transport-warp", "oracle-best-warp"]
    res = {name: {"frechet": [], "fde": []} for name in names}
    for train_idx, test_idx in splits:
        train = [demos[i] for i in train_idx]
        for h in test_idx:
            held = demos[h]
            # (mean's name, oracle's name or None, the carried copies)
            carried = [(f"transport-{b}", "oracle-best-demo" if b == "smoothstep" else None,
                        blended_copies(train, held, blend)) for b, blend in BLENDS.items()]
            carried.append(("transport-warp", "oracle-best-warp", warped_copies(train, held, warp_scale)))
            for mean_name, oracle_name, copies in carried:
                _score(res, mean_name, copies.mean(0), held)
                if oracle_name:
                    best = int(np.argmin([frechet_distance(c, held.positions) for c in copies]))
                    _score(res, oracle_name, copies[best], held)
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(DEFAULT_DATA))
    p.add_argument("--seeds", default="0,1,2,3", help="protocol seeds, comma-separated (bench-pbdlib's --seed)")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--warp-scale", type=float, default=WARP_SCALE,
                   help=f"distance of the axis tips the warps move from each frame's origin (default {WARP_SCALE:g})")
    args = p.parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        p.error(f"--seeds {args.seeds!r}: pass comma-separated integers, e.g. 0,1,2,3")
    if not seeds:
        p.error("--seeds is empty; pass at least one seed")
    if args.repeats < 2:
        p.error("--repeats must be at least 2 (the intervals resample whole splits)")
    if not (np.isfinite(args.warp_scale) and args.warp_scale > 0):
        p.error(f"--warp-scale {args.warp_scale}: pass a positive distance in the data's units")
    demos = load_reach_target(args.data)
    out = {"benchmark": "pbdlib reach_target, non-learned references", "repeats": args.repeats,
           "warp_scale": args.warp_scale, "seeds": {}}
    for seed in seeds:
        splits = protocol_splits(len(demos), args.repeats, seed)
        groups = [k for k, (_, test) in enumerate(splits) for _ in test]
        entry = {}
        try:
            scores = references(demos, splits, args.warp_scale)
        except SkillError as err:   # e.g. an axis tip on another frame's keypoint at this scale
            p.error(f"--warp-scale {args.warp_scale:g}: {err}")
        for name, vals in scores.items():
            entry[name] = {key: {"median": float(np.median(v)), "ci95": list(median_interval(v, groups, seed=seed))}
                           for key, v in vals.items()}
        out["seeds"][str(seed)] = entry
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
