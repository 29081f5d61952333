"""The evaluation suite: every method on every task family (`skills.families`), scored alike.

Methods (the names of the JSON):

* ``tpgp``: ``TPGP(**options).fit(demos)`` with the options given (by default none: TPGP's own
  defaults, what a user gets), its relevance cross-fitted over the demos;
* ``tpgp-paper``: the ``paper`` preset (`skills.config`) on the paper's split, policies on the
  first demos and the relevance on the family's held-out relevance demos: the ablation;
* ``tpgmm-viterbi``, ``tpgmm-forward``: the TPGMM baseline, its (n_states, reg, control_cost)
  grid-searched per family on that family's validation problems;
* ``transport-blend``, ``transport-warp``: the demos carried into the new configuration and
  averaged, learning nothing (`skills.references`).

Per family: mean Frechet distance to the references over the test cases, the share of cases
whose every goal is reached within the family's tolerance, TPGP's ratio to the better TPGMM and
the one-sided Mann-Whitney p that TPGP's distances are lower.
"""

from __future__ import annotations

import copy
import itertools
import os
import time

import numpy as np

from .benchmark import score_rollouts
from .errors import SkillError
from .families import FAMILIES, family as get_family
from .metrics import mann_whitney_less

METHODS = ("tpgp", "tpgp-paper", "tpgmm-viterbi", "tpgmm-forward", "transport-blend", "transport-warp")
TPGMM_GRID = {"n_states": (4, 8, 12, 16), "reg": (1e-4, 1e-3), "control_cost": (1e0, 1e1, 1e2, 1e3)}
QUICK_TPGMM_GRID = {"n_states": (4, 8), "reg": (1e-3,), "control_cost": (1e1, 1e3)}


def _fit(method, problem, seed, tpgp_options, tpgmm_settings=None):
    demos = problem.demos
    if method == "tpgp":
        from .tpgp import TPGP

        return TPGP(**{"seed": seed, **tpgp_options}).fit(demos)
    if method == "tpgp-paper":
        from .config import load_preset
        from .tpgp import TPGP

        n_rel = max(1, min(problem.n_relevance, len(demos) - 2))
        return TPGP(**{**load_preset("paper"), "seed": seed}).fit(demos[:-n_rel], demos[-n_rel:])
    if method.startswith("tpgmm-"):
        from .tpgmm import TPGMM

        K, reg, cost = tpgmm_settings
        return TPGMM(n_states=K, reg=reg, control_cost=cost, sequence=method.split("-")[1], seed=seed).fit(demos)
    if method == "transport-blend":
        from .references import TransportedDemos

        return TransportedDemos().fit(demos)
    if method == "transport-warp":
        from .references import WarpedDemos

        return WarpedDemos().fit(demos)
    raise SkillError(f"unknown method {method!r}; choose from {list(METHODS)}")


def _score(skill, cases):
    outs = skill.rollout(np.stack([c.start for c in cases]), [c.frames for c in cases])
    return score_rollouts(outs, cases)


def _unit(fam_name, method, stage, index, quick, seed, tpgp_options, tpgmm_settings, keep):
    """One fit and its scores: per-case arrays, the fit time and `keep` rollouts' positions."""
    fam = get_family(fam_name)
    problem = fam.problems(stage, quick)[index]
    t0 = time.perf_counter()
    try:
        skill = _fit(method, problem, seed, tpgp_options, tpgmm_settings)
        fit_s = time.perf_counter() - t0
        s = _score(skill, problem.cases)
    except (SkillError, np.linalg.LinAlgError, ValueError) as e:   # recorded, and the suite goes on
        return {"error": f"{type(e).__name__}: {e}", "problem": problem.name}
    return {"frechet": s.frechet.tolist(), "goal_distance": s.goal_distance.tolist(), "fde": s.fde.tolist(),
            "fit_s": fit_s, "rollouts": [r.positions.tolist() for r in s.rollouts[:keep]]}


def tune_tpgmm(fam_name, quick=False, seed=0, grid=None):
    """Grid search of TPGMM's (n_states, reg, control_cost) per sequence on the family's validation
    problems, scored by mean Frechet plus mean goal distance. Returns {sequence: settings}, rows."""
    from .tpgmm import TPGMM

    grid = grid or (QUICK_TPGMM_GRID if quick else TPGMM_GRID)
    problems = get_family(fam_name).problems("validation", quick)
    rows = []
    for K, reg in itertools.product(grid["n_states"], grid["reg"]):
        fitted = []
        for p in problems:
            try:
                fitted.append(TPGMM(n_states=K, reg=reg, seed=seed).fit(p.demos))
            except (SkillError, np.linalg.LinAlgError, ValueError) as e:
                fitted = str(e)
                break
        for seq, cost in itertools.product(("viterbi", "forward"), grid["control_cost"]):
            row = {"sequence": seq, "n_states": K, "reg": reg, "control_cost": cost}
            if isinstance(fitted, str):
                rows.append({**row, "error": fitted})
                continue
            fr, gd = [], []
            try:
                for model, p in zip(fitted, problems):
                    m = copy.copy(model)
                    m.sequence, m.control_cost = seq, cost
                    s = _score(m, p.cases)
                    fr += s.frechet.tolist()
                    gd += s.goal_distance.mean(1).tolist()
            except (SkillError, np.linalg.LinAlgError, ValueError) as e:
                rows.append({**row, "error": str(e)})
                continue
            rows.append({**row, "frechet": float(np.mean(fr)), "goal_distance": float(np.mean(gd)),
                         "score": float(np.mean(fr) + np.mean(gd))})
    best = {}
    for seq in ("viterbi", "forward"):
        ok = [r for r in rows if r["sequence"] == seq and "score" in r]
        if not ok:
            raise SkillError(f"no TPGMM setting of the grid could be fitted on {fam_name}'s validation problems")
        b = min(ok, key=lambda r: r["score"])
        best[seq] = (b["n_states"], b["reg"], b["control_cost"])
    return best, rows


def _init_worker():
    os.environ["OMP_NUM_THREADS"] = "1"
    import torch

    torch.set_num_threads(1)


MAX_JOBS = 256


def check_suite_arguments(families, methods, stage="test", jobs=1) -> list[str]:
    """The families `run_suite` runs (all for None), each argument checked before any work: a
    SkillError names an unknown family, method or stage, a bad number of jobs or missing data."""
    families = list(FAMILIES if families is None else families)
    if not families:
        raise SkillError(f"no task family given; choose from {sorted(FAMILIES)}")
    for name in families:
        get_family(name)
    methods = list(methods)
    if not methods:
        raise SkillError(f"no method given; choose from {list(METHODS)}")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise SkillError(f"unknown method(s) {unknown}; choose from {list(METHODS)}")
    if stage not in ("test", "validation"):
        raise SkillError(f"stage {stage!r}; choose 'validation' or 'test'")
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or not 1 <= jobs <= MAX_JOBS:
        raise SkillError(f"jobs = {jobs!r}; pass a whole number of worker processes in [1, {MAX_JOBS}]")
    missing = [n for n in families if hasattr(get_family(n), "available") and not get_family(n).available()]
    if missing:
        raise SkillError(f"the data of {missing} is not there ({get_family(missing[0]).path()}); set TPGP_DATA_DIR "
                         "to pbdlib's folder or leave those families out with --families")
    return families


def run_suite(families=None, methods=METHODS, tpgp_options=None, stage="test", quick=False, seed=0, jobs=1,
              progress=True, keep_rollouts=2) -> dict:
    """Every method on every family's `stage` problems; returns the results dict (see `summarise`)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from tqdm import tqdm

    families = check_suite_arguments(families, methods, stage=stage, jobs=jobs)
    tpgp_options = dict(tpgp_options or {})
    counts = {n: len(get_family(n).problems(stage, quick)) for n in families}
    plain = [m for m in methods if not m.startswith("tpgmm-")]
    tpgmms = [m for m in methods if m.startswith("tpgmm-")]
    raw = {n: {m: [None] * counts[n] for m in methods} for n in families}
    tuned, tuning = {}, {}
    total = sum(counts[n] * len(methods) for n in families) + (len(families) if tpgmms else 0)
    executor = ProcessPoolExecutor(int(jobs), initializer=_init_worker) if int(jobs) > 1 else None

    def submit(fn, *args):
        if executor is None:
            class Done:
                def __init__(self, value):
                    self.value = value

                def result(self):
                    return self.value
            return Done(fn(*args))
        return executor.submit(fn, *args)

    t0 = time.perf_counter()
    with tqdm(total=total, desc="suite", disable=not progress) as bar:
        pending = {}
        if tpgmms:
            for n in families:
                pending[submit(tune_tpgmm, n, quick, seed)] = (n, "tune", None)
        for n in families:
            for m in plain:
                for i in range(counts[n]):
                    pending[submit(_unit, n, m, stage, i, quick, seed, tpgp_options, None,
                                   keep_rollouts if i == 0 else 0)] = (n, m, i)
        while pending:
            done = list(pending) if executor is None else [next(as_completed(pending))]
            for fut in done:
                n, m, i = pending.pop(fut)
                if m == "tune":
                    tuned[n], tuning[n] = fut.result()
                    for tm in tpgmms:
                        settings = tuned[n][tm.split("-")[1]]
                        for j in range(counts[n]):
                            pending[submit(_unit, n, tm, stage, j, quick, seed, tpgp_options, settings,
                                           keep_rollouts if j == 0 else 0)] = (n, tm, j)
                else:
                    raw[n][m][i] = fut.result()
                bar.update(1)
    if executor is not None:
        executor.shutdown()
    result = summarise(raw, tuned, stage)
    result.update({"stage": stage, "quick": bool(quick), "seed": int(seed), "tpgp_options": tpgp_options,
                   "wall_s": time.perf_counter() - t0, "tpgmm_tuning": tuning, "_raw": raw})
    return result


def summarise(raw, tuned, stage) -> dict:
    """``{"families": {NAME: {"methods": {METHOD: {"frechet", "goal_rate", ...}}, "ratio_to_best_tpgmm",
    "p_value", "best_tpgmm", "tpgmm_settings"}}}``: means over the cases of all problems."""
    out = {"families": {}}
    for n, by_method in raw.items():
        fam = get_family(n)
        entry, values = {"methods": {}, "description": fam.description, "kind": fam.kind}, {}
        for m, all_units in by_method.items():
            units = [u for u in all_units if "error" not in u]
            errors = [u for u in all_units if "error" in u]
            if not units:
                entry["methods"][m] = {"errors": errors}
                continue
            fr = np.concatenate([u["frechet"] for u in units])
            gd = np.concatenate([np.asarray(u["goal_distance"]).reshape(len(u["frechet"]), -1) for u in units])
            fde = np.concatenate([u["fde"] for u in units])
            values[m] = fr
            entry["methods"][m] = {"frechet": float(fr.mean()), "median_frechet": float(np.median(fr)),
                                   "goal_rate": float(np.mean(np.all(gd < fam.goal_tolerance, axis=1))),
                                   "goal_distance": gd.mean(0).tolist(), "fde": float(fde.mean()),
                                   "median_fde": float(np.median(fde)), "cases": int(len(fr)),
                                   "fit_s": float(np.mean([u["fit_s"] for u in units])), "errors": errors}
        tp = [m for m in by_method if m.startswith("tpgmm-") and "frechet" in entry["methods"][m]]
        if tp:
            best = min(tp, key=lambda m: entry["methods"][m]["frechet"])
            entry["best_tpgmm"] = best
            entry["tpgmm_settings"] = {m: dict(zip(("n_states", "reg", "control_cost"), tuned[n][m.split("-")[1]]))
                                       for m in tp}
            if "frechet" in entry["methods"].get("tpgp", {}):
                entry["ratio_to_best_tpgmm"] = entry["methods"]["tpgp"]["frechet"] / entry["methods"][best]["frechet"]
                entry["p_value"] = mann_whitney_less(values["tpgp"], values[best])
        out["families"][n] = entry
    return out


def markdown_table(result: dict) -> str:
    """Families x methods: mean Frechet (goal rate), TPGP over the best TPGMM and its p."""
    fams = result["families"]
    methods = [m for m in METHODS if any(m in f["methods"] for f in fams.values())]
    head = ["family"] + methods + ["tpgp / best tpgmm", "p"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for n, f in fams.items():
        cells = [n]
        for m in methods:
            v = f["methods"].get(m)
            cells.append("" if v is None else "failed" if "frechet" not in v
                         else f"{v['frechet']:.3g} ({100 * v['goal_rate']:.0f} %)")
        r, p = f.get("ratio_to_best_tpgmm"), f.get("p_value")
        cells += ["" if r is None else f"{r:.2f}x", "" if p is None else f"{p:.2g}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_suite(path, result) -> str:
    """One panel per family: the first test case's reference and every method's rollout."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = list(result["families"])
    cols = min(4, len(fams))
    rows = int(np.ceil(len(fams) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 4.2 * rows), squeeze=False)
    colors = {"tpgp": "tab:blue", "tpgp-paper": "tab:purple", "tpgmm-viterbi": "tab:orange",
              "tpgmm-forward": "tab:brown", "transport-blend": "tab:green", "transport-warp": "tab:olive"}
    for k, ax in enumerate(axes.flat):
        if k >= len(fams):
            ax.axis("off")
            continue
        n = fams[k]
        case = get_family(n).problems(result["stage"], result["quick"])[0].cases[0]
        # 3-D families are drawn from above (x, y)
        ax.plot(*case.reference[:, :2].T, color="0.6", lw=4, alpha=0.6, label="reference")
        for m, units in result["_raw"][n].items():
            if units[0].get("rollouts"):
                ax.plot(*np.asarray(units[0]["rollouts"][0])[:, :2].T, lw=1.3, color=colors.get(m), label=m)
        ax.plot(*case.goals[:, :2].T, "k+", ms=8)
        for f in case.frames:
            tip = f.origin + 0.08 * np.ptp(case.reference, 0).max() * f.rotation[:, 0]
            ax.annotate("", tip[:2], f.origin[:2], arrowprops=dict(arrowstyle="->", lw=1.2))
        ax.set_title(n + (" (from above)" if case.reference.shape[1] == 3 else ""))
        ax.set_aspect("equal")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
