"""`tpgp bench2d`: the paper's 2-D comparison (Sec. IV, Tables I-III).

Generates `--demos` + `--relevance-demos` demonstrations of a task; trains TPGP
(with and without variance minimisation) with its local policies on all of them
and its frame relevance cross-fitted over `--relevance-folds` folds (0: the
paper's split, policies on `--demos`, relevance on the others), and the TPGMM
baseline (Viterbi and HSMM-forward sequences) on all of them; evaluates every
method on the training configurations (against the demonstrations) and on `--test` new configurations
(against the expert trajectories); prints the tables as markdown, and writes
JSON and Fig. 5/6 style plots when asked.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from skills.benchmark import METHOD_NAMES, Case, markdown_table, plot_cases, results_json, run_method
from skills.options import TPGPConfig
from tpgp.cli import check_output, check_seed, check_whole
from tpgp.commands import add_config_arguments, config_options, tpgmm_overrides

MAX_COUNT = 100_000   # demonstrations, configurations, folds or inducing points

# TPGMM settings per task and sequence variant: (n_states, reg, control_cost),
# chosen by `--tune-tpgmm` (grid search on 20 validation configurations drawn
# with another seed than the test ones, scored by mean Frechet distance to the
# expert trajectories plus mean goal distance).
TPGMM_SETTINGS = {
    "two-frame": {"viterbi": (15, 1e-4, 1e1), "forward": (8, 1e-4, 1e3)},
    "three-frame": {"viterbi": (12, 1e-4, 1e1), "forward": (12, 1e-4, 1e1)},
}
TUNE_GRID = {"n_states": (4, 6, 8, 10, 12, 15, 20), "reg": (1e-4, 1e-3, 1e-2), "control_cost": (1e1, 1e3, 1e5)}
VALIDATION_SEED_OFFSET = 1_000_003
# TPGP's relevance is cross-fitted over this many folds of all the demos (`TPGP.fit(demos)`), so that
# its local policies see every demo, as TPGMM does; 0 gives the paper's split.
RELEVANCE_FOLDS = TPGPConfig().relevance_folds


def add_arguments(p):
    p.add_argument("--task", required=True, choices=["two-frame", "three-frame"])
    p.add_argument("--demos", type=int, default=10, help="policy demonstrations (default 10)")
    p.add_argument("--relevance-demos", type=int, default=5, help="relevance demonstrations (default 5)")
    p.add_argument("--relevance-folds", type=int, default=RELEVANCE_FOLDS,
                   help="TPGP trains its local policies on all --demos + --relevance-demos demonstrations and "
                        f"cross-fits its relevance over this many folds of them (default {RELEVANCE_FOLDS}); 0: the "
                        "paper's split, policies on --demos, relevance on the --relevance-demos others")
    p.add_argument("--tpgp-inducing", type=int,
                   help="TPGP's inducing points per local policy (default: TPGP's own, 128); more fit the demos "
                        "closer at a higher training and rollout cost")
    add_config_arguments(p)
    p.add_argument("--test", type=int, default=100, help="new test configurations (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--plots", metavar="DIR", help="write Fig. 5/6 style plots into DIR")
    p.add_argument("--methods", default=",".join(METHOD_NAMES),
                   help=f"comma-separated subset of {','.join(METHOD_NAMES)} (default all)")
    p.add_argument("--tpgmm-states", type=int, help="override the TPGMM number of states")
    p.add_argument("--tpgmm-reg", type=float, help="override the TPGMM covariance regularisation")
    p.add_argument("--tpgmm-control-cost", type=float, help="override the TPGMM control cost")
    p.add_argument("--tune-tpgmm", action="store_true",
                   help="grid-search the TPGMM settings on validation configurations (another seed) first")
    p.add_argument("--validation", type=int, default=20, help="validation configurations for --tune-tpgmm")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _fail(msg: str) -> int:
    print(f"tpgp bench2d: error: {msg}", file=sys.stderr)
    return 2


def make_cases(task, demos=None, configs=None):
    from skills import tasks

    if demos is not None:
        return [Case(d.positions[0].copy(), list(d.frames), d.positions, np.stack([f.origin for f in d.frames]))
                for d in demos]
    return [Case(c.start, list(c.frames), tasks.expert_trajectory(task, c.start, c.frames), c.goals) for c in configs]


def tpgmm_factory(sequence, settings, seed):
    from skills.tpgmm import TPGMM

    K, reg, r = settings
    return lambda demos: TPGMM(n_states=K, seed=seed, sequence=sequence, reg=reg, control_cost=r).fit(demos)


def tuning_score(row) -> float:
    return row["frechet"] + float(np.mean(row["goal_distance"]))


def tune_tpgmm(demos, cases, sequence, seed, grid=TUNE_GRID, progress=True):
    """Grid search of (n_states, reg, control_cost) on `cases`; the score is the
    mean Frechet distance plus the mean distance to the goals (both metrics of
    the paper, so that the baseline is tuned for both); returns the best
    settings and every score."""
    import itertools

    from tqdm import tqdm

    from skills.errors import SkillError

    rows = []
    combos = list(itertools.product(grid["n_states"], grid["reg"], grid["control_cost"]))
    for K, reg, r in tqdm(combos, desc=f"tune tpgmm-{sequence}", disable=not progress):
        try:
            skill = tpgmm_factory(sequence, (K, reg, r), seed)(demos)
            s = run_method(skill, cases, progress=False)
            rows.append({"n_states": K, "reg": reg, "control_cost": r, "frechet": float(s.frechet.mean()),
                         "goal_distance": [float(v) for v in s.goal_distance.mean(axis=0)]})
        except (SkillError, np.linalg.LinAlgError) as e:
            rows.append({"n_states": K, "reg": reg, "control_cost": r, "error": str(e)})
    ok = [row for row in rows if "frechet" in row]
    best = min(ok, key=tuning_score)
    return (best["n_states"], best["reg"], best["control_cost"]), rows


def run(args) -> int:
    from skills import tasks
    from skills.tpgp import fold_policy_demos

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHOD_NAMES]
    if unknown:
        return _fail(f"unknown method(s) {unknown}; choose from {list(METHOD_NAMES)}")
    if args.demos < 1 or args.relevance_demos < 1:
        return _fail("--demos and --relevance-demos must be at least 1")
    if args.relevance_folds < 0 or args.relevance_folds == 1:
        return _fail("--relevance-folds must be 0 (the paper's split) or at least 2")
    n_all = args.demos + args.relevance_demos
    if args.relevance_folds and fold_policy_demos(n_all, args.relevance_folds) < 2:
        return _fail(f"--relevance-folds {args.relevance_folds} leaves fewer than 2 of the {n_all} demos to a fold's "
                     "policies; pass fewer folds or more demos")
    if args.test < 2:
        return _fail("--test must be at least 2 (the significance test needs samples)")
    if args.tune_tpgmm and args.validation < 2:
        return _fail(f"--validation {args.validation}: --tune-tpgmm needs at least 2 validation configurations")
    if args.tpgp_inducing is not None and args.tpgp_inducing < 2:
        return _fail("--tpgp-inducing must be at least 2")
    if not methods:
        return _fail(f"--methods {args.methods!r} names no method; choose from {list(METHOD_NAMES)}")
    for flag, value in (("--demos", args.demos), ("--relevance-demos", args.relevance_demos), ("--test", args.test),
                        ("--validation", args.validation), ("--relevance-folds", args.relevance_folds)):
        check_whole(value, flag, min(value, 0), MAX_COUNT)   # the lower bounds are checked above
    if args.tpgp_inducing is not None:
        check_whole(args.tpgp_inducing, "--tpgp-inducing", 2, MAX_COUNT)
    check_seed(args.seed)
    check_output(args.json, "--json")
    check_output(args.plots, "--plots", folder=True)
    overrides = tpgmm_overrides(args)   # a bad value: SkillError, printed by `tpgp.cli.main` (exit code 2)
    tpgp_options = config_options(args)   # TPGP's defaults unless --config / --set
    from skills import TPGP

    if args.tpgp_inducing is not None:
        tpgp_options["n_inducing"] = args.tpgp_inducing
    progress = not args.quiet
    t_start = time.perf_counter()

    all_demos = tasks.generate(args.task, args.demos + args.relevance_demos, args.seed)
    policy, relevance = all_demos[: args.demos], all_demos[args.demos:]
    test_seed = int(np.random.default_rng([args.seed, 2]).integers(0, 2**31 - 1))
    cases = {"train": make_cases(args.task, demos=all_demos),
             "test": make_cases(args.task, configs=tasks.sample_configurations(args.task, args.test, test_seed))}

    settings, tuning = {}, {}
    for seq in ("viterbi", "forward"):
        if f"tpgmm-{seq}" not in methods:
            continue
        K, reg, r = TPGMM_SETTINGS[args.task][seq]
        if args.tune_tpgmm:
            val_seed = int(np.random.default_rng([args.seed, 3]).integers(0, 2**31 - 1))
            val_cases = make_cases(args.task, configs=tasks.sample_configurations(args.task, args.validation, val_seed))
            (K, reg, r), rows = tune_tpgmm(all_demos, val_cases, seq, args.seed, progress=progress)
            tuning[f"tpgmm-{seq}"] = rows
            best = min((row for row in rows if "frechet" in row), key=tuning_score)
            print(f"tuned tpgmm-{seq}: n_states={K} reg={reg:g} control_cost={r:g} (validation Frechet "
                  f"{best['frechet']:.3f}, goal distances {', '.join(f'{v:.3f}' for v in best['goal_distance'])})")
        K, reg, r = (overrides.get("n_states", K), overrides.get("reg", reg),
                     overrides.get("control_cost", r))
        settings[f"tpgmm-{seq}"] = {"n_states": K, "reg": reg, "control_cost": r}

    def factory(name):
        if name.startswith("tpgp"):
            varmin = name == "tpgp"
            if args.relevance_folds:
                return lambda: TPGP(seed=args.seed, variance_minimisation=varmin,
                                    relevance_folds=args.relevance_folds, **tpgp_options).fit(all_demos)
            return lambda: TPGP(seed=args.seed, variance_minimisation=varmin, **tpgp_options).fit(policy, relevance)
        s = settings[name]
        return lambda: tpgmm_factory(name.split("-")[1], (s["n_states"], s["reg"], s["control_cost"]), args.seed)(
            all_demos)

    scores, timings, fitted = {}, {}, {}
    for name in methods:
        t0 = time.perf_counter()
        twin = {"tpgp": "tpgp-no-varmin", "tpgp-no-varmin": "tpgp"}.get(name)
        shared = twin in fitted and fitted[twin].config.fusion == "step"
        # Table I's ablation is the same trained model rolled out without (or with) the term: the step
        # fusion's training never uses it (nor does the relevance delay's choice, made with the term
        # either way), so a second fit would give the same model again
        skill = fitted[twin].with_variance_minimisation(name == "tpgp") if shared else factory(name)()
        fitted[name] = skill
        t_fit = time.perf_counter() - t0
        scores[name] = {}
        for split in ("train", "test"):
            scores[name][split] = run_method(skill, cases[split], desc=f"{name} {split}", progress=progress)
        timings[name] = {"fit_s": t_fit, "total_s": time.perf_counter() - t0}
        if shared:
            timings[name]["fit_shared_with"] = twin

    G = len(cases["train"][0].goals)
    split = (f"{n_all} demos, TPGP's relevance cross-fitted over {args.relevance_folds} folds"
             if args.relevance_folds else f"{args.demos} policy + {args.relevance_demos} relevance demos")
    if args.tpgp_inducing is not None:
        split += f", TPGP with {args.tpgp_inducing} inducing points per local policy"
    split += f", TPGP options {tpgp_options or 'the defaults'}"
    print(f"\n## bench2d: {args.task}, {split}, "
          f"{len(cases['train'])} training and {args.test} test configurations, seed {args.seed}\n")
    if "tpgp" in scores and "tpgp-no-varmin" in scores:
        print(markdown_table(scores, ["tpgp-no-varmin", "tpgp"],
                             title="Table I: TPGP with and without variance minimisation"))
        print()
    tpgmm_rows = [m for m in ("tpgmm-viterbi", "tpgmm-forward") if m in scores]
    if tpgmm_rows:
        number = "II" if G == 2 else "III"
        print(markdown_table(scores, tpgmm_rows + ["tpgp"], title=f"Table {number}: TPGP vs TPGMM"))
        print()
    print("Bold: significantly lower than every other row (one-sided Mann-Whitney U, p < 0.05).")
    extra = {"task": args.task, "seed": args.seed, "n_policy_demos": args.demos,
             "n_relevance_demos": args.relevance_demos, "tpgp_relevance_folds": args.relevance_folds,
             "tpgp_options": tpgp_options, "n_test": args.test, "test_seed": test_seed,
             "tpgmm_settings": settings, "timings_s": timings}
    if tuning:
        extra["tpgmm_tuning"] = tuning
    tpgp_skill = fitted.get("tpgp") or fitted.get("tpgp-no-varmin")
    if tpgp_skill is not None:
        extra["tpgp_relevance_delay"] = tpgp_skill.relevance_delay_
        extra["tpgp_relevance_delay_scores"] = tpgp_skill.relevance_delay_scores
        print(f"TPGP relevance delay {tpgp_skill.relevance_delay_:g}"
              + (" (chosen on held-out demos)" if tpgp_skill.relevance_delay_scores else ""))
    result = results_json(scores, extra=extra)
    if "tpgp" in scores:
        ratios = {}
        for other in tpgmm_rows:
            ratio = scores["tpgp"]["test"].frechet.mean() / scores[other]["test"].frechet.mean()
            p = result["p_values"][other]["frechet"]["test"]
            ratios[other] = ratio
            print(f"TPGP / {other} test Frechet = {ratio:.3f} (one-sided p = {p:.3g})")
        for other, pv in result["p_values"].items():
            print(f"p(TPGP < {other}) test: goals " + ", ".join(f"{v:.3g}" for v in pv["goal_distance"]["test"])
                  + f"; Frechet {pv['frechet']['test']:.3g}; FDE {pv['fde']['test']:.3g}")
        result["frechet_ratio_test"] = ratios
    print(f"(took {time.perf_counter() - t_start:.0f} s)")

    if args.json:
        from tpgp.report import write_json

        print(f"wrote {write_json(args.json, result)}")
    if args.plots:
        order = [m for m in ("tpgmm-viterbi", "tpgmm-forward", "tpgp-no-varmin", "tpgp") if m in scores]
        for split, fig, ref in (("train", "fig5_train", "demonstration"), ("test", "fig6_test", "expert")):
            path = plot_cases(os.path.join(args.plots, f"{args.task}_{fig}.png"), cases[split],
                              {m: scores[m][split].rollouts for m in order},
                              f"{args.task}: {'training' if split == 'train' else 'test'} configurations", ref)
            print(f"wrote {path}")
    return 0
