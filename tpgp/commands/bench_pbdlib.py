"""`tpgp bench-pbdlib`: TPGP vs TPGMM on pbdlib's reach_target demonstrations.

The published protocol for that set (../shared/data/pbdlib/README.md): in each
of `--repeats` repetitions, train on 5-7 random demonstrations and test on the
held-out ones; report the median discrete Frechet distance to each held-out
demonstration and the median final-point error in the target frame (FDE). TPGP
runs its defaults (or `--config` / `--set`), its local policies on all the
training demonstrations and its frame relevance cross-fitted over
`--relevance-folds` folds of them (`--relevance-demos N` holds N of them out for
the relevance instead, the paper's split); TPGMM trains on all of them.

The data file is read where it lies (it is GPL-3.0 and stays out of the
package).
"""

from __future__ import annotations

import os
import pathlib
import sys
import time

import numpy as np

from skills.benchmark import LABELS, METHOD_NAMES, Case, plot_cases, results_json, score_rollouts
from skills.metrics import median_interval
from skills.options import TPGPConfig
from tpgp.cli import check_output, check_seed, check_whole
from tpgp.commands import add_config_arguments, config_options, tpgmm_overrides

DEFAULT_DATA = pathlib.Path(__file__).resolve().parents[2].parent / "shared" / "data" / "pbdlib" / "reach_target.npz"
TRAIN_SIZES = (5, 6, 7)
MAX_REPEATS = 100_000
MAX_JOBS = 256
TARGET_FRAME = 1
# TPGMM settings per sequence variant (n_states, reg, control_cost), chosen by
# `--tune-tpgmm` (grid search over 10 splits of the protocol drawn with
# another seed, scored by median Frechet plus median FDE; the held-out demos are the same 9 demos, so
# this tuning can only favour the baseline).
TPGMM_SETTINGS = {"viterbi": (4, 1e-3, 1e0), "forward": (6, 1e-3, 1e2)}
TUNE_GRID = {"n_states": (3, 4, 6, 8, 10), "reg": (1e-4, 1e-3, 1e-2), "control_cost": (1e0, 1e2, 1e4)}
TUNE_SPLITS = 10
# TPGP's relevance: cross-fitted over this many folds of the training demos by default (0 relevance
# demos); `--relevance-demos N` holds N out instead (the paper's split).
RELEVANCE_DEMOS = 0
RELEVANCE_FOLDS = TPGPConfig().relevance_folds


def add_arguments(p):
    p.add_argument("--data", default=str(DEFAULT_DATA),
                   help="reach_target.npz (default: ../shared/data/pbdlib/reach_target.npz beside the checkout)")
    p.add_argument("--repeats", type=int, default=20, help="random train/test splits (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--relevance-demos", type=int, default=RELEVANCE_DEMOS,
                   help="of the 5-7 training demos, how many TPGP holds out as relevance demos; 0 (the "
                        "default) cross-fits the relevance over --relevance-folds folds of all of them")
    p.add_argument("--relevance-folds", type=int, default=RELEVANCE_FOLDS,
                   help=f"folds of the cross-fitted relevance (default {RELEVANCE_FOLDS})")
    add_config_arguments(p)
    p.add_argument("--methods", default="tpgp,tpgmm-viterbi,tpgmm-forward",
                   help=f"comma-separated subset of {','.join(METHOD_NAMES)}")
    p.add_argument("--tpgmm-states", type=int)
    p.add_argument("--tpgmm-reg", type=float)
    p.add_argument("--tpgmm-control-cost", type=float)
    p.add_argument("--tune-tpgmm", action="store_true",
                   help="grid-search the TPGMM settings on the protocol run with another seed first")
    p.add_argument("--jobs", type=int, default=1,
                   help="run the splits in this many processes (default 1; 2 on a 2-core machine roughly halves "
                        "the time)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--plots", metavar="DIR", help="write plots of held-out demos and rollouts into DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def load_reach_target(path):
    """The 9 reach_target demonstrations as `Demonstration`s (frame 0 at the start, frame 1 at the
    target), read by `skills.families.load_pbdlib` (keys described in the data README)."""
    from skills.families import load_pbdlib

    return load_pbdlib(path)


def protocol_splits(n_demos: int, repeats: int, seed: int):
    """`repeats` random (train indices, held-out indices), 5-7 training demos each."""
    rng = np.random.default_rng(seed)
    splits = []
    for _ in range(repeats):
        n_train = int(rng.choice(TRAIN_SIZES))
        perm = rng.permutation(n_demos)
        splits.append((sorted(perm[:n_train].tolist()), sorted(perm[n_train:].tolist())))
    return splits


def case_of(demo) -> Case:
    return Case(demo.positions[0].copy(), list(demo.frames), demo.positions,
                np.stack([f.origin for f in demo.frames]), target_frame=TARGET_FRAME)


def make_skill(name, train, n_relevance, settings, seed, options=None, folds=RELEVANCE_FOLDS):
    """A fitted skill of method `name` on the training demos `train`: TPGP with `options` and
    `n_relevance` held-out relevance demos, or with its relevance cross-fitted over `folds` folds
    when `n_relevance` is 0; TPGMM with `settings[name]` = (n_states, reg, control_cost)."""
    if name.startswith("tpgp"):
        from skills import TPGP

        skill = TPGP(**{**(options or {}), "seed": seed, "variance_minimisation": name == "tpgp",
                        "relevance_folds": folds})
        if n_relevance == 0:
            return skill.fit(train)
        return skill.fit(train[: len(train) - n_relevance], train[len(train) - n_relevance:])
    from skills.tpgmm import TPGMM

    K, reg, r = settings[name]
    return TPGMM(n_states=K, seed=seed, sequence=name.split("-")[1], reg=reg, control_cost=r).fit(train)


def _split_rollouts(demos, train_idx, test_idx, methods, n_relevance, settings, seed, options, folds):
    """One split: every method fitted on the training demos and rolled out on the held-out ones.
    Returns {method: [RolloutResult per held-out demo]}."""
    train = [demos[i] for i in train_idx]
    cases = [case_of(demos[i]) for i in test_idx]
    out = {}
    for m in methods:
        skill = make_skill(m, train, n_relevance, settings, seed, options, folds)
        out[m] = [skill.rollout(c.start, c.frames) for c in cases]
    return out


def _worker_threads(threads: int):
    """Each worker process of ``--jobs`` gets its share of the cores for torch."""
    import torch

    torch.set_num_threads(threads)


def run_protocol(demos, methods, splits, n_relevance, settings, seed, progress=True,
                 options=None, folds=RELEVANCE_FOLDS, jobs=1):
    """Every method on every split; returns {method: {"test": Scores}} with one
    case per (split, held-out demo), and the list of (split, demo) labels.

    With `jobs` > 1 the splits run in that many worker processes (spawned, at most
    one per split, each with its share of the usable cores as torch threads). Every
    split is seeded on its own, so the results do not depend on which worker ran
    it (up to float rounding where the thread count differs from a one-process
    run). A failed split raises its error as soon as it fails."""
    from tqdm import tqdm

    args = [(demos, tr, te, methods, n_relevance, settings, seed, options, folds) for tr, te in splits]
    jobs = min(jobs, len(splits))
    with tqdm(total=len(splits), desc="bench-pbdlib splits", disable=not progress) as bar:
        if jobs <= 1:
            per_split = []
            for a in args:
                per_split.append(_split_rollouts(*a))
                bar.update()
        else:
            import multiprocessing
            from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait

            cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
            pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                                       initializer=_worker_threads, initargs=(max(1, cores // jobs),))
            try:
                futures = [pool.submit(_split_rollouts, *a) for a in args]
                for f in futures:
                    f.add_done_callback(lambda _: bar.update())
                done, _ = wait(futures, return_when=FIRST_EXCEPTION)
                failed = [f for f in futures if f in done and f.exception() is not None]
                if failed:
                    raise failed[0].exception()
                per_split = [f.result() for f in futures]
            finally:
                # a failed split (or Ctrl-C) ends the run now: the splits not started are dropped
                pool.shutdown(wait=False, cancel_futures=True)
    cases = [case_of(demos[i]) for _, test_idx in splits for i in test_idx]
    labels = [(k, i) for k, (_, test_idx) in enumerate(splits) for i in test_idx]
    rollouts = {m: [r for split in per_split for r in split[m]] for m in methods}
    return {m: {"test": score_rollouts(rollouts[m], cases)} for m in methods}, cases, labels


def max_folds(n_demos: int) -> int:
    """The most relevance folds that leave 2 demos to each fold's policies."""
    from skills.tpgp import fold_policy_demos

    return max((k for k in range(2, n_demos + 1) if fold_policy_demos(n_demos, k) >= 2), default=1)


def _fail(msg: str) -> int:
    print(f"tpgp bench-pbdlib: error: {msg}", file=sys.stderr)
    return 2


def run(args) -> int:
    import itertools

    from tqdm import tqdm

    from skills.errors import SkillError

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHOD_NAMES]
    if unknown:
        return _fail(f"unknown method(s) {unknown}; choose from {list(METHOD_NAMES)}")
    if args.repeats < 1:
        return _fail("--repeats must be at least 1")
    if args.jobs < 1:
        return _fail(f"--jobs is {args.jobs}; pass at least 1 (the number of processes that run the splits)")
    if any(m.startswith("tpgp") for m in methods) and not 0 <= args.relevance_demos <= min(TRAIN_SIZES) - 2:
        return _fail(f"--relevance-demos must be between 0 (cross-fitted relevance) and {min(TRAIN_SIZES) - 2} "
                     f"(TPGP needs 2 policy demos out of the {min(TRAIN_SIZES)}-{max(TRAIN_SIZES)} training demos)")
    if any(m.startswith("tpgp") for m in methods) and args.relevance_demos == 0 and \
            not 2 <= args.relevance_folds <= max_folds(min(TRAIN_SIZES)):
        return _fail(f"--relevance-folds must be between 2 and {max_folds(min(TRAIN_SIZES))} (each fold's "
                     f"policies need 2 of the {min(TRAIN_SIZES)} demos of the smallest split)")
    if not methods:
        return _fail(f"--methods {args.methods!r} names no method; choose from {list(METHOD_NAMES)}")
    check_whole(args.repeats, "--repeats", 1, MAX_REPEATS)
    check_whole(args.jobs, "--jobs", 1, MAX_JOBS)
    check_seed(args.seed)
    check_output(args.json, "--json")
    check_output(args.plots, "--plots", folder=True)
    options = config_options(args)   # TPGP's defaults unless --config / --set
    overrides = tpgmm_overrides(args)   # a bad value: SkillError, printed by `tpgp.cli.main` (exit code 2)
    try:
        demos = load_reach_target(args.data)
    except SkillError as e:
        return _fail(str(e))
    progress = not args.quiet
    t_start = time.perf_counter()

    settings, tuning = {}, {}
    for name in methods:
        if not name.startswith("tpgmm"):
            continue
        seq = name.split("-")[1]
        K, reg, r = TPGMM_SETTINGS[seq]
        if args.tune_tpgmm:
            val_splits = protocol_splits(len(demos), min(args.repeats, TUNE_SPLITS), args.seed + 1_000_003)
            rows = []
            combos = list(itertools.product(TUNE_GRID["n_states"], TUNE_GRID["reg"], TUNE_GRID["control_cost"]))
            for combo in tqdm(combos, desc=f"tune {name}", disable=not progress):
                try:
                    sc, _, _ = run_protocol(demos, [name], val_splits, args.relevance_demos, {name: combo},
                                            args.seed, progress=False)
                    s = sc[name]["test"]
                    rows.append({"n_states": combo[0], "reg": combo[1], "control_cost": combo[2],
                                 "median_frechet": float(np.median(s.frechet)), "median_fde": float(np.median(s.fde))})
                except (SkillError, np.linalg.LinAlgError) as e:
                    rows.append({"n_states": combo[0], "reg": combo[1], "control_cost": combo[2], "error": str(e)})
            best = min((row for row in rows if "median_frechet" in row),
                       key=lambda row: row["median_frechet"] + row["median_fde"])
            K, reg, r = best["n_states"], best["reg"], best["control_cost"]
            tuning[name] = rows
            print(f"tuned {name}: n_states={K} reg={reg:g} control_cost={r:g} "
                  f"(validation median Frechet {best['median_frechet']:.2f}, FDE {best['median_fde']:.2f})")
        K, reg, r = (overrides.get("n_states", K), overrides.get("reg", reg),
                     overrides.get("control_cost", r))
        settings[name] = (K, reg, r)

    splits = protocol_splits(len(demos), args.repeats, args.seed)
    scores, cases, labels = run_protocol(demos, methods, splits, args.relevance_demos, settings, args.seed,
                                         progress=progress, options=options,
                                         folds=args.relevance_folds, jobs=args.jobs)

    print(f"\n## bench-pbdlib: reach_target, {len(demos)} demos, {args.repeats} splits of 5-7 training demos, "
          f"{len(cases)} held-out reproductions, seed {args.seed}\n")
    # 95 % intervals of the medians: a bootstrap over whole splits (a split's held-out demos share
    # its training set); none with a single split
    groups = [k for k, _ in labels]
    intervals = {m: {key: median_interval(getattr(scores[m]["test"], key), groups, seed=args.seed)
                     for key in ("frechet", "fde")} for m in methods} if args.repeats >= 2 else {}

    def cell(m, key):
        s = getattr(scores[m]["test"], key)
        if m not in intervals:
            return f"{np.median(s):.2f}"
        lo, hi = intervals[m][key]
        return f"{np.median(s):.2f} [{lo:.2f}, {hi:.2f}]"

    print("| method | median Frechet [95 % CI] | median FDE [95 % CI] | mean Frechet | mean FDE |")
    print("|---|---|---|---|---|")
    for m in methods:
        s = scores[m]["test"]
        print(f"| {LABELS.get(m, m)} | {cell(m, 'frechet')} | {cell(m, 'fde')} | "
              f"{s.frechet.mean():.2f} | {s.fde.mean():.2f} |")
    if intervals:
        print("\n(95 % CI: percentile bootstrap of the median over whole splits, "
              "`skills.metrics.median_interval`.)")
    print("\nPublished medians for this protocol: TP-HMM+LQR Frechet 15-17, FDE 8.6-11.3; "
          "TP-GMM Frechet 11.7-13.5, FDE 10-11.4; GP transportation Frechet 9.6, FDE 3.5.")
    extra = {"data": os.path.abspath(args.data), "repeats": args.repeats, "seed": args.seed, "jobs": args.jobs,
             "relevance_demos": args.relevance_demos, "relevance_folds": args.relevance_folds,
             "tpgp_options": options,
             "splits": splits, "cases": labels,
             "tpgmm_settings": {m: dict(zip(("n_states", "reg", "control_cost"), v)) for m, v in settings.items()}}
    if tuning:
        extra["tpgmm_tuning"] = tuning
    result = results_json(scores, extra=extra)
    for m, iv in intervals.items():
        result["methods"][m]["median_ci95"] = {"test": {key: list(v) for key, v in iv.items()}}
    for other, pv in result["p_values"].items():
        print(f"p(TPGP < {other}): Frechet {pv['frechet']['test']:.3g}, FDE {pv['fde']['test']:.3g}")
    # the methods meet the same held-out demos: the median of the per-case differences, with its interval
    paired = {}
    for other in (m for m in methods if m != "tpgp" and "tpgp" in methods):
        paired[other] = {}
        for key in ("frechet", "fde"):
            d = getattr(scores["tpgp"]["test"], key) - getattr(scores[other]["test"], key)
            entry = {"median": float(np.median(d))}
            if args.repeats >= 2:
                entry["ci95"] = list(median_interval(d, groups, seed=args.seed))
            paired[other][key] = entry
        parts = []
        for key, e in paired[other].items():
            ci = f" [{e['ci95'][0]:+.2f}, {e['ci95'][1]:+.2f}]" if "ci95" in e else ""
            parts.append(f"{key} {e['median']:+.2f}{ci}")
        print(f"TPGP - {other}, median per-case difference [95 % CI]: {', '.join(parts)}")
    if paired:
        result["paired_differences"] = {o: {"test": v} for o, v in paired.items()}
    print(f"(took {time.perf_counter() - t_start:.0f} s)")
    if args.json:
        from tpgp.report import write_json

        print(f"wrote {write_json(args.json, result)}")
    if args.plots:
        # the first held-out demo of each of the first splits
        first = [labels.index(lab) for lab in labels if lab[1] == min(i for k, i in labels if k == lab[0])][:4]
        path = plot_cases(os.path.join(args.plots, "reach_target_heldout.png"), [cases[i] for i in first],
                          {m: [scores[m]["test"].rollouts[i] for i in first] for m in methods},
                          "reach_target: held-out demonstrations", "held-out demo")
        print(f"wrote {path}")
    return 0
