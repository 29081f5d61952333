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

from tpgp.report import write_json

from .base import MAX_INDEX, META_SUFFIX, ReshelvingError, configuration_seed
from .parallel import Task, WorkerPool, failed_trial, frame_from_json, run_tasks, trial_task
from .recording import StoredDemo, record_policy_and_relevance
from .report import summarise_metrics, train_metrics
from .runlog import ResultLog, file_digest
from .skill import ReshelvingSkill, goals_global
from .trial import TrialResult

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
    # worker processes (1: in this process; None with `address`: one per CPU of the cluster)
    jobs: int | None = 2
    # a running Ray cluster to join (`ray start --head` prints it); None: a local one on this machine
    address: str | None = None
    # continue the study in `out` from its demos.jsonl and trials.jsonl, skipping what they hold
    resume: bool = False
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


def study_header(o: StudyOptions) -> dict:
    """The settings that change a study's results: a resumed study must have the same."""
    return {k: v for k, v in asdict(o).items() if k not in ("trials", "out", "progress", "jobs", "address", "resume")}


def _check_study(o: StudyOptions) -> None:
    for flag, n, kind in (("--demos", o.demos, "demo"), ("--relevance-demos", o.relevance_demos, "relevance"),
                          ("--trials", o.trials, "trial")):
        if not 0 <= n <= MAX_INDEX[kind]:
            raise ReshelvingError(f"{flag} {n}: pass 0 to {MAX_INDEX[kind]}; the configuration seeds of more would "
                                  "repeat those of another kind or run seed (`configuration_seed`)")
    if o.jobs is not None and o.jobs < 1:
        raise ReshelvingError(f"--jobs {o.jobs}: pass 1 or more worker processes")


def run_study(o: StudyOptions, log=print) -> dict:
    """The study (see the module docstring); returns its JSON report, also written to OUT/study.json.

    Demos, the perceived trial configurations and the trials run in `o.jobs` workers
    (`parallel.WorkerPool`), written to OUT/demos.jsonl and OUT/trials.jsonl as each finishes;
    `o.resume` continues from them and reuses the skills saved in OUT/skills/.
    """
    import torch

    from robot.demonstrator import FRAME_NAMES
    from robot.scenario import load_scenario, sample_configuration
    from skills import save_demonstrations
    from skills.metrics import frechet_distance, goal_distances

    _check_study(o)
    torch.set_num_threads(1)
    t_start = time.perf_counter()
    os.makedirs(o.out, exist_ok=True)
    header = study_header(o)
    demos_log = None if o.reuse_demos else ResultLog(os.path.join(o.out, "demos.jsonl"), header, o.resume)
    trials_log = ResultLog(os.path.join(o.out, "trials.jsonl"), header, o.resume)
    timings = {}

    with WorkerPool(o.jobs, o.address) as pool:
        t0 = time.perf_counter()
        if o.reuse_demos:
            recorded, relevance = _reused_demos(o)
        else:
            recorded, relevance = record_policy_and_relevance(pool, o.demos, o.relevance_demos, o.seed, demos_log,
                                                              os.path.join(o.out, "work", "demos"),
                                                              progress=o.progress, warn=log)
        timings["record_s"] = time.perf_counter() - t0
        if not o.reuse_demos or os.path.abspath(o.reuse_demos) != os.path.abspath(o.out):
            save_demonstrations(os.path.join(o.out, "demos.npz"), [r.demo for r in recorded], frame_names=FRAME_NAMES)
            save_demonstrations(os.path.join(o.out, "relevance_demos.npz"), [r.demo for r in relevance],
                                frame_names=FRAME_NAMES)

        # shared trial configurations, perceived once
        t0 = time.perf_counter()
        seeds = [configuration_seed(o.seed, "trial", k) for k in range(o.trials)]
        tasks = [Task(("perception", "trial", k, s), "perceive", (s, k)) for k, s in enumerate(seeds)]
        perceived = run_tasks(pool, tasks, trials_log, failed=lambda task, reason: {"error": reason},
                              desc="perceiving trial configurations", progress=o.progress, unit="configuration")
        configs = [_configuration(s, p) for s, p in zip(seeds, perceived)]
        timings["perceive_s"] = time.perf_counter() - t0

        # the TPGMM row always uses every policy demo (a count >= the total draws nothing,
        # so the other subsets do not change)
        subsets = demo_subsets(len(recorded), tuple(o.demo_counts) + (len(recorded),), o.seed)
        t0 = time.perf_counter()
        models, paths = _fit_models(o, recorded, relevance, subsets, trials_log, log)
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

        # executions: every TPGP setting on the same configurations, in one batch over the workers
        t0 = time.perf_counter()
        executed = [m for m in models if m.startswith("tpgp")]
        tasks = [trial_task(name, paths[name], k, c["seed"],
                            {"variance_minimisation": models[name].settings.variance_minimisation,
                             "perceived": c["json"]})
                 for name in executed for k, c in enumerate(configs) if "error" not in c]
        done = dict(zip((t.key for t in tasks),
                        run_tasks(pool, tasks, trials_log, failed=failed_trial, desc=f"executing {len(executed)} settings",
                                  progress=o.progress, unit="trial")))
        scenario = load_scenario()
        for name in executed:
            trials = [done[(name, "trial", k, c["seed"])] if "error" not in c else
                      TrialResult(index=k, seed=c["seed"], configuration=sample_configuration(c["seed"], scenario).to_dict(),
                                  failure_reason=c["error"]).to_dict()
                      for k, c in enumerate(configs)]
            results[name]["success_rate"] = float(np.mean([t["success"] for t in trials])) if trials else None
            results[name]["n_success"] = int(sum(t["success"] for t in trials))
            results[name]["trials"] = trials
        timings["execute_s"] = time.perf_counter() - t0

    tables = study_tables(results)
    timings["total_s"] = time.perf_counter() - t_start
    report = {"options": asdict(o), "n_trials": o.trials, "results": results, "tables": tables,
              "success_p_values": success_p_values(results), "timings": timings,
              "demonstrations": {"policy": [r.summary() for r in recorded],
                                 "relevance": [r.summary() for r in relevance]},
              "files": {"demos": os.path.join(o.out, "demos.npz"),
                        "relevance_demos": os.path.join(o.out, "relevance_demos.npz"),
                        "trials_log": trials_log.path,
                        "markdown": os.path.join(o.out, "study.md"), "json": os.path.join(o.out, "study.json")}}
    with open(report["files"]["markdown"], "w") as f:
        f.write(format_study(report) + "\n")
    write_json(report["files"]["json"], report)
    return report


def _reused_demos(o: StudyOptions):
    from skills import load_demonstrations

    recorded = [StoredDemo(d, {"reused_from": o.reuse_demos})
                for d in load_demonstrations(os.path.join(o.reuse_demos, "demos.npz"))][:o.demos]
    relevance = [StoredDemo(d, {"reused_from": o.reuse_demos})
                 for d in load_demonstrations(os.path.join(o.reuse_demos, "relevance_demos.npz"))][:o.relevance_demos]
    if len(recorded) < o.demos or len(relevance) < o.relevance_demos:
        raise ReshelvingError(f"{o.reuse_demos} holds {len(recorded)} + {len(relevance)} demos; the study needs "
                              f"{o.demos} + {o.relevance_demos}")
    return recorded, relevance


def _configuration(seed: int, perceived: dict) -> dict:
    """A perceived trial configuration (`parallel.Worker.perceive`) with frames and arrays for the rollouts."""
    if "error" in perceived:
        return {"seed": seed, "error": perceived["error"]}
    return {"seed": seed, "json": {"frames": perceived["frames"], "true": perceived["true"]},
            "frames": [frame_from_json(f) for f in perceived["frames"]], "p0": np.asarray(perceived["p0"], float),
            "expert": np.asarray(perceived["expert"], float)}


def _fit_models(o: StudyOptions, recorded, relevance, subsets: dict, trials_log, log):
    """Every setting's skill, and the file each TPGP setting's trials load (OUT/skills/<name>.pt).

    Resuming, a skill whose file is the one the resumed study saved (its digest is in
    trials.jsonl) is loaded instead of trained again.
    """
    from tqdm import tqdm

    from skills.config import load_preset

    rel = [r.demo for r in relevance]
    fits = {f"tpgp-{n}": ([recorded[i].demo for i in subsets[n]], o.tpgp_options or {}) for n in o.demo_counts}
    if o.paper_policies and 4 in o.demo_counts:
        fits["tpgp-4-paper"] = ([recorded[i].demo for i in subsets[4]], {**(o.tpgp_options or {}), **load_preset("paper")})
    models, paths = {}, {}
    for name, (demos, options) in tqdm(fits.items(), desc="training TPGP", disable=not o.progress):
        path = os.path.abspath(os.path.join(o.out, "skills", f"{name}.pt"))
        key = (name, "fit", 0, int(o.seed))
        saved = trials_log.done.get(key)
        if saved and os.path.exists(path + META_SUFFIX) and file_digest(path, path + META_SUFFIX) == saved["sha256"]:
            models[name] = ReshelvingSkill.load(path)
        else:
            models[name] = ReshelvingSkill.fit(demos, rel, seed=o.seed, **options)
            trials_log.add(key, {"sha256": file_digest(*models[name].save(path))})
        paths[name] = path
    # the risk term acts only at rollout time: the ablations reuse the trained models
    for name in [m for m in ("tpgp-4", "tpgp-10", "tpgp-4-paper") if m in models]:
        models[f"{name}-no-varmin"] = models[name].with_settings(variance_minimisation=False)
        paths[f"{name}-no-varmin"] = paths[name]
    models["tpgmm-10"] = ReshelvingSkill.fit([r.demo for r in recorded], [], method="tpgmm", seed=o.seed,
                                             n_states=o.tpgmm_states)
    return models, paths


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
