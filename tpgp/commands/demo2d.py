"""`tpgp demo2d`: train TPGP on a generated 2-D task (Sec. IV) and roll it out
on new configurations.

Trains on ``--demos`` policy demonstrations plus ``--relevance-demos`` held-out
demonstrations, rolls out on ``--test`` random configurations (batched), and
reports the fraction reaching every goal within 0.2 (``both_goals_rate``), the
mean minimum distance to each goal (``goal_distance``) and the mean discrete
Frechet distance to the expert trajectories (``frechet``). Writes the figures
(Fig. 3, 4, 5/6, 7), the demonstrations (.npz) and the skill to ``--out``.
"""

from __future__ import annotations

import json
import os
import time

from tpgp.cli import check_output, check_seed, check_whole
from tpgp.commands import add_config_arguments, config_options

GOAL_TOLERANCE = 0.2
MAX_COUNT = 100_000   # demonstrations or test configurations
MAX_THREADS = 1024


def add_arguments(parser):
    parser.add_argument("--task", choices=["two-frame", "three-frame"], default="two-frame")
    parser.add_argument("--out", required=True, help="folder for figures, demos and the trained skill")
    parser.add_argument("--json", default=None, help="also write the metrics to this JSON file")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--demos", type=int, default=10, help="demonstrations for the local policies")
    parser.add_argument("--relevance-demos", type=int, default=5, help="held-out demonstrations for the relevance")
    parser.add_argument("--test", type=int, default=100, help="number of new test configurations")
    parser.add_argument("--no-variance-minimisation", action="store_true", help="the paper's ablation")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    add_config_arguments(parser)


def run(args) -> int:
    import numpy as np
    import torch
    from tqdm import tqdm

    from skills import TPGP, save_demonstrations, tasks
    from skills.errors import SkillError
    from skills.metrics import frechet_distance, goal_distances
    from skills import plots

    # every check before any work: a bad value ends the command at once, with what to fix
    if args.demos < 2 or args.relevance_demos < 1 or args.test < 1 or args.threads < 1:
        raise SkillError("need --demos >= 2, --relevance-demos >= 1, --test >= 1 and --threads >= 1")
    for flag, value in (("--demos", args.demos), ("--relevance-demos", args.relevance_demos), ("--test", args.test)):
        check_whole(value, flag, 1, MAX_COUNT)
    check_whole(args.threads, "--threads", 1, MAX_THREADS)
    check_seed(args.seed)
    check_output(args.out, "--out", folder=True)
    check_output(args.json, "--json")
    options = config_options(args)   # TPGP's defaults unless --config / --set
    # small tensors: one thread is fastest, and it does not spin against other processes
    torch.set_num_threads(args.threads)
    os.makedirs(args.out, exist_ok=True)
    demos = tasks.generate(args.task, args.demos + args.relevance_demos, args.seed)
    policy_demos, relevance_demos = demos[:args.demos], demos[args.demos:]
    save_demonstrations(os.path.join(args.out, "demos.npz"), demos)

    t0 = time.perf_counter()
    skill = TPGP(seed=args.seed, variance_minimisation=not args.no_variance_minimisation, progress=True, **options)
    skill.fit(policy_demos, relevance_demos)
    train_s = time.perf_counter() - t0
    skill.save(os.path.join(args.out, "skill.pt"))

    configs = tasks.sample_configurations(args.task, args.test, args.seed + 10_000)
    results, chunk = [], 25
    t1 = time.perf_counter()
    for k in tqdm(range(0, len(configs), chunk), desc="rollouts", unit="batch"):
        part = configs[k:k + chunk]
        results += skill.rollout(np.stack([c.start for c in part]), [c.frames for c in part])
    rollout_s = time.perf_counter() - t1

    experts = [tasks.expert_trajectory(args.task, c.start, c.frames) for c in configs]
    gd, fr = [], []
    for res, cfg, ex in tqdm(list(zip(results, configs, experts)), desc="metrics"):
        gd.append(goal_distances(res.positions, cfg.goals))
        fr.append(frechet_distance(res.positions, ex))
    gd, fr = np.array(gd), np.array(fr)
    train_results = skill.rollout(np.stack([d.positions[0] for d in policy_demos]), [d.frames for d in policy_demos])
    train_fr = [frechet_distance(r.positions, d.positions) for r, d in zip(train_results, policy_demos)]

    figures = {
        "fig3_alignment": plots.plot_alignment(skill.alignment, policy_demos, os.path.join(args.out, "fig3_alignment.png")),
        "fig4_policy_field": plots.plot_policy_field(skill, 0, os.path.join(args.out, "fig4_policy_field.png")),
        "fig5_train_rollouts": plots.plot_rollouts(train_results, [tasks.configuration_of(d) for d in policy_demos],
                                                   os.path.join(args.out, "fig5_train_rollouts.png"),
                                                   demos=policy_demos, title="training configuration"),
        "fig6_test_rollouts": plots.plot_rollouts(results, configs, os.path.join(args.out, "fig6_test_rollouts.png"),
                                                  experts=experts, title="test configuration"),
        "fig7_relevance": plots.plot_relevance(skill, os.path.join(args.out, "fig7_relevance.png")),
    }
    metrics = {
        "task": args.task, "seed": args.seed, "demos": args.demos, "relevance_demos": args.relevance_demos,
        "test": args.test, "variance_minimisation": not args.no_variance_minimisation,
        # fraction of test configurations whose rollout passes within 0.2 of every goal
        # (both goals for two-frame, all three for three-frame; the same number twice)
        "both_goals_rate": float(np.mean(np.all(gd < GOAL_TOLERANCE, axis=1))),
        "all_goals_rate": float(np.mean(np.all(gd < GOAL_TOLERANCE, axis=1))),
        "goal_distance": gd.mean(0).tolist(),
        "frechet": float(fr.mean()),
        "frechet_median": float(np.median(fr)),
        "train_frechet": float(np.mean(train_fr)),
        "reached_end_rate": float(np.mean([r.reached_end for r in results])),
        "keypoints": [float(k) for k in skill.keypoints],
        "train_s": train_s, "alignment_s": skill.timings["alignment_s"],
        "local_policies_s": skill.timings["local_policies_s"],
        "relevance_s": skill.timings["relevance_s"], "rollout_s": rollout_s,
    }
    text = json.dumps(metrics, indent=2)
    print(text)
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            f.write(text + "\n")
        print(f"wrote metrics to {args.json}")
    for name, path in figures.items():
        print(f"wrote {name}: {path}")
    print(f"wrote demonstrations: {os.path.join(args.out, 'demos.npz')}")
    print(f"wrote skill: {os.path.join(args.out, 'skill.pt')}")
    return 0
