"""The paper's robot study (Sec. V, Tables IV-VI) on shared configurations: `tpgp reshelve --study`.

One set of demonstrations is recorded (10 policy demos and `relevance_demos`
relevance demos, as in `tpgp reshelve`); every setting is evaluated on the
*same* N trial configurations, each perceived once (the robot starts at its
home pose, so every setting sees the same perceived frames):

- Table IV: TPGP trained on 4, 6, 8 and 10 of the policy demos (seeded random
  subsets, the relevance demos shared), with variance minimisation;
- Table V: the 4- and 10-demo models without variance minimisation (the risk
  term acts only at rollout time, so these reuse the Table IV models);
- Table V-b: the same ablation at 4 demos with the paper's configuration (the
  ``paper`` preset: no corrective augmentation, the paper's risk term and
  relevance likelihood): the augmentation already pulls rollouts back to the
  demos, which is what the risk term does in the paper, so this is where its
  effect shows;
- Table VI: TPGP against the TPGMM baseline on 10 demos (trajectory metrics,
  as in the paper; TPGMM generates positions only, so it is not executed).

Metrics (cm): average minimum distance to each goal (grasp, place) and average
discrete Frechet distance to the demonstrator (train: the recorded demos;
test: the demonstrator's planned path in each trial configuration), and the
task success rate of executing each TPGP setting on the N configurations.
Bold values are significantly lower than every other row of the same table
(one-sided Mann-Whitney U, p < 0.05, `skills.benchmark.markdown_table`);
success rates are compared with a one-sided Fisher exact test, reported in
the JSON (``success_p_values``).
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass

import numpy as np

from tpgp.reshelving import (ReshelvingSkill, configuration_seed, goals_global, perceive_configuration,
                             record_policy_and_relevance, run_trial, summarise_metrics, train_metrics,
                             trials_parallel, write_json)

TABLE_IV = ("tpgp-4", "tpgp-6", "tpgp-8", "tpgp-10")
TABLE_V = ("tpgp-4-no-varmin", "tpgp-10-no-varmin")
TABLE_VB = ("tpgp-4-paper", "tpgp-4-paper-no-varmin")
TABLE_VI = ("tpgmm-10", "tpgp-10")
LABELS = {"tpgp-4": "4 Demos", "tpgp-6": "6 Demos", "tpgp-8": "8 Demos", "tpgp-10": "10 Demos",
          "tpgp-4-no-varmin": "4 Demos w/o var. min.", "tpgp-10-no-varmin": "10 Demos w/o var. min.",
          "tpgp-4-paper": "4 Demos, paper's policies", "tpgp-4-paper-no-varmin": "4 Demos, paper's policies w/o var. min.",
          "tpgmm-10": "TPGMM", "tpgp-10@vi": "TPGP (Ours)"}


@dataclass
class StudyOptions:
    trials: int = 20
    seed: int = 0
    out: str = "out/reshelve-study"
    demos: int = 10
    relevance_demos: int = 3
    demo_counts: tuple = (4, 6, 8, 10)
    tpgmm_states: int = 10
    progress: bool = True
    jobs: int = 2
    reuse_demos: str | None = None
    tpgp_options: dict | None = None
    paper_policies: bool = True


def demo_subsets(n_total: int, counts, seed: int) -> dict:
    """Seeded random subsets of the policy demos, one per count (all of them for n_total)."""
    rng = np.random.default_rng([int(seed), 4242])
    return {n: (list(range(n_total)) if n >= n_total else sorted(rng.choice(n_total, n, replace=False).tolist()))
            for n in counts}


def _scores(metrics: dict, split: str):
    from skills.benchmark import Scores

    raw = metrics["raw"][split]
    gd = np.asarray(raw["goal_distance"], float)
    fr = np.asarray(raw["frechet"], float)
    return Scores(gd, fr, np.zeros(len(fr)))


def fisher_less(successes_a: int, n_a: int, successes_b: int, n_b: int) -> float:
    """One-sided Fisher exact p that setting a succeeds *more* often than b."""
    from scipy.stats import fisher_exact

    return float(fisher_exact([[successes_a, n_a - successes_a], [successes_b, n_b - successes_b]],
                              alternative="greater").pvalue)


def run_study(o: StudyOptions, log=print) -> dict:
    import torch

    from skills.config import load_preset
    from tqdm import tqdm

    from robot.demonstrator import FRAME_NAMES, Demonstrator
    from robot.scenario import load_scenario
    from skills import save_demonstrations
    from skills.metrics import frechet_distance, goal_distances

    torch.set_num_threads(1)
    t_start = time.perf_counter()
    os.makedirs(o.out, exist_ok=True)
    scenario = load_scenario()
    demonstrator = Demonstrator(scenario)
    timings = {}

    t0 = time.perf_counter()
    work = os.path.join(o.out, "work")
    if o.reuse_demos:
        from skills import load_demonstrations

        from tpgp.reshelving import StoredDemo

        recorded = [StoredDemo(d, {"reused_from": o.reuse_demos})
                    for d in load_demonstrations(os.path.join(o.reuse_demos, "demos.npz"))][:o.demos]
        relevance = [StoredDemo(d, {"reused_from": o.reuse_demos})
                     for d in load_demonstrations(os.path.join(o.reuse_demos, "relevance_demos.npz"))][:o.relevance_demos]
        if len(recorded) < o.demos or len(relevance) < o.relevance_demos:
            from tpgp.reshelving import ReshelvingError

            raise ReshelvingError(f"{o.reuse_demos} holds {len(recorded)} + {len(relevance)} demos; the study needs "
                                  f"{o.demos} + {o.relevance_demos}")
    else:
        recorded, relevance = record_policy_and_relevance(demonstrator, o.demos, o.relevance_demos, o.seed,
                                                          jobs=o.jobs, workdir=work, progress=o.progress)
    timings["record_s"] = time.perf_counter() - t0
    if not o.reuse_demos or os.path.abspath(o.reuse_demos) != os.path.abspath(o.out):
        save_demonstrations(os.path.join(o.out, "demos.npz"), [r.demo for r in recorded], frame_names=FRAME_NAMES)
        save_demonstrations(os.path.join(o.out, "relevance_demos.npz"), [r.demo for r in relevance],
                            frame_names=FRAME_NAMES)

    # shared trial configurations, perceived once
    t0 = time.perf_counter()
    configs = []
    for k in tqdm(range(o.trials), desc="perceiving trial configurations", disable=not o.progress):
        seed = configuration_seed(o.seed, "trial", k)
        from robot.scenario import sample_configuration

        cfg = sample_configuration(seed, scenario)
        try:
            frames3, true3, p0, q0 = perceive_configuration(scenario, cfg, demonstrator.camera_configs,
                                                            demonstrator.views, demonstrator.detector)
            expert = demonstrator.expert_positions(cfg, p0, q0, frames=true3)
            configs.append({"seed": seed, "frames": frames3, "true": true3, "p0": p0, "q0": q0, "expert": expert})
        except Exception as e:  # noqa: BLE001 - a configuration perception fails on is a failure for every setting
            configs.append({"seed": seed, "error": f"{type(e).__name__}: {e}"})
    timings["perceive_s"] = time.perf_counter() - t0

    # the TPGMM row always uses every policy demo (a count >= the total draws nothing,
    # so the other subsets do not change)
    subsets = demo_subsets(len(recorded), tuple(o.demo_counts) + (len(recorded),), o.seed)
    models: dict = {}
    t0 = time.perf_counter()
    for n in tqdm(o.demo_counts, desc="training TPGP", disable=not o.progress):
        models[f"tpgp-{n}"] = ReshelvingSkill.fit([recorded[i].demo for i in subsets[n]], [r.demo for r in relevance],
                                                  seed=o.seed, **(o.tpgp_options or {}))
    for n in (4, 10):
        if f"tpgp-{n}" in models:
            models[f"tpgp-{n}-no-varmin"] = models[f"tpgp-{n}"].with_settings(variance_minimisation=False)
    if o.paper_policies and 4 in o.demo_counts:
        models["tpgp-4-paper"] = ReshelvingSkill.fit([recorded[i].demo for i in subsets[4]], [r.demo for r in relevance],
                                                     seed=o.seed, **{**(o.tpgp_options or {}), **load_preset("paper")})
        models["tpgp-4-paper-no-varmin"] = models["tpgp-4-paper"].with_settings(variance_minimisation=False)
    models["tpgmm-10"] = ReshelvingSkill.fit([r.demo for r in recorded], [], method="tpgmm", seed=o.seed,
                                             n_states=o.tpgmm_states)
    timings["fit_s"] = time.perf_counter() - t0

    results: dict = {}
    ok = [c for c in configs if "error" not in c]
    for name, skill in models.items():
        n = len(recorded) if name.startswith("tpgmm") else int(name.split("-")[1])
        train = train_metrics(skill, [recorded[i] for i in subsets[n]])
        outs = skill.rollout_many([c["p0"] for c in ok], [c["frames"] for c in ok]) if ok else []
        test_gd = [100 * goal_distances(out.positions, goals_global(skill.goals_local, c["frames"]))
                   for out, c in zip(outs, ok)]
        test_fr = [100 * frechet_distance(out.positions, c["expert"]) for out, c in zip(outs, ok)]
        metrics = summarise_metrics(train, [])
        metrics["goal_distance"]["test"] = np.mean(test_gd, axis=0).tolist() if test_gd else None
        metrics["frechet"]["test"] = float(np.mean(test_fr)) if test_fr else None
        metrics["raw"]["test"] = {"goal_distance": np.asarray(test_gd).tolist(), "frechet": test_fr}
        results[name] = {"demos": [int(i) for i in subsets[n]], "metrics": metrics,
                         "fit_s": skill.info.get("fit_s")}

    # executions: every TPGP setting on the same configurations
    t0 = time.perf_counter()
    executed = [m for m in models if m.startswith("tpgp")]
    for name in executed:
        trials = []
        if o.jobs > 1:
            base = name.replace("-no-varmin", "")
            path = os.path.join(o.out, "skills", f"{base}.pt")
            if not os.path.exists(path):
                models[base].save(path)
            trials = trials_parallel(path, [c["seed"] for c in configs], os.path.join(work, name), o.jobs, o.progress,
                                     variance_minimisation=models[name].settings.variance_minimisation,
                                     desc=f"executing {name}")
        bar = tqdm(configs if o.jobs <= 1 else [], desc=f"executing {name}", disable=not o.progress, unit="trial")
        for k, c in enumerate(bar):
            if "error" in c:
                from tpgp.reshelving import TrialResult
                from robot.scenario import sample_configuration

                tr = TrialResult(index=k, seed=c["seed"], configuration=sample_configuration(c["seed"], scenario).to_dict(),
                                 failure_reason=c["error"])
            else:
                tr = run_trial(models[name], scenario, k, c["seed"], demonstrator=demonstrator,
                               perceived=(c["frames"], c["true"]))
            trials.append(tr)
            bar.set_postfix(success=f"{sum(t.success for t in trials)}/{len(trials)}")
        results[name]["success_rate"] = float(np.mean([t.success for t in trials])) if trials else None
        results[name]["n_success"] = int(sum(t.success for t in trials))
        results[name]["trials"] = [t.to_dict() for t in trials]
        write_json(os.path.join(o.out, "study_partial.json"), {"results": results})
    timings["execute_s"] = time.perf_counter() - t0

    tables = study_tables(results)
    timings["total_s"] = time.perf_counter() - t_start
    report = {"options": asdict(o), "n_trials": o.trials, "results": results, "tables": tables,
              "success_p_values": success_p_values(results), "timings": timings,
              "demonstrations": {"policy": [r.summary() for r in recorded],
                                 "relevance": [r.summary() for r in relevance]},
              "files": {"demos": os.path.join(o.out, "demos.npz"),
                        "relevance_demos": os.path.join(o.out, "relevance_demos.npz"),
                        "markdown": os.path.join(o.out, "study.md"), "json": os.path.join(o.out, "study.json")}}
    with open(report["files"]["markdown"], "w") as f:
        f.write(format_study(report) + "\n")
    write_json(report["files"]["json"], report)
    return report


def success_p_values(results: dict) -> dict:
    """Fisher p that the setting with variance minimisation succeeds more often than without."""
    out = {}
    for base in ("tpgp-4", "tpgp-10", "tpgp-4-paper"):
        a, b = results.get(base), results.get(f"{base}-no-varmin")
        if a and b and a.get("trials") and b.get("trials"):
            out[f"{base} > {base}-no-varmin"] = fisher_less(a["n_success"], len(a["trials"]),
                                                            b["n_success"], len(b["trials"]))
    return out


def study_tables(results: dict) -> dict:
    """Markdown of Tables IV, V, VI (bold: Mann-Whitney p < 0.05 against every other row)."""
    from skills.benchmark import markdown_table

    tables = {}
    for key, rows, title in (("IV", TABLE_IV, "Table IV: TPGP trained with an increasing number of demonstrations"),
                             ("V", TABLE_V, "Table V: TPGP without variance minimisation"),
                             ("V-b", TABLE_VB, "Table V-b: variance minimisation with the paper's local "
                                               "policies (no corrective augmentation), 4 demos"),
                             ("VI", TABLE_VI, "Table VI: TPGP and TPGMM on the pick-and-place task")):
        rows = [r for r in rows if r in results]
        if not rows:
            continue
        scores = {(LABELS[r] if not (key == "VI" and r == "tpgp-10") else LABELS["tpgp-10@vi"]):
                  {s: _scores(results[r]["metrics"], s) for s in ("train", "test")} for r in rows}
        text = markdown_table(scores, list(scores), title=title + " [cm]", fde=False)
        if key != "VI":
            lines = text.split("\n")
            out = []
            for line in lines:
                if line.startswith("| method"):
                    line += " success rate |"
                elif line.startswith("|---"):
                    line += "---|"
                elif line.startswith("| "):
                    label = line.split("|")[1].strip()
                    r = next(r for r in rows if LABELS[r] == label)
                    sr = results[r].get("success_rate")
                    line += f" {'-' if sr is None else f'{100 * sr:.0f}%'} |"
                out.append(line)
            text = "\n".join(out)
        tables[key] = text
    return tables


def format_study(report: dict) -> str:
    parts = [report["tables"][k] for k in ("IV", "V", "V-b", "VI") if k in report["tables"]]
    n = report.get("n_trials")
    parts.append(f"success rates over {n} shared trial configurations; " +
                 ", ".join(f"{k}: p = {v:.3f}" for k, v in report.get("success_p_values", {}).items()))
    for key in ("markdown", "json", "demos"):
        if key in report.get("files", {}):
            parts.append(f"wrote {report['files'][key]}")
    parts.append(f"wall time: {report['timings']['total_s']:.0f} s")
    return "\n\n".join(parts)
