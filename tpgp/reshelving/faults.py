"""`tpgp faults`: the re-shelving success rate under each fault a real cell meets.

Every fault class runs the same fresh trial configurations (trial indices from
`FAULT_INDEX`, unused by `tpgp reshelve`), with the same skill, beside a fault-free run
of them. A class is camera faults applied before perception (`perception.faults`), or a
disturbance during execution (`robot.disturbances`). Results go to OUT/faults.jsonl as each
trial finishes (`--resume` continues), then to OUT/faults.json and OUT/faults.md.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from tpgp.report import write_json

from .base import ReshelvingError, configuration_seed
from .parallel import WorkerPool, failed_trial, run_tasks, trial_task
from .runlog import ResultLog, file_digest
from .skill import ReshelvingSkill

FAULT_INDEX = 1000
FAULT_CLASSES = {
    "fault_free": {},
    "pixel_noise_blur": {"camera": {"noise_sigma": 4.0, "blur_sigma": 1.5}},
    "shot_noise_exposure_jpeg": {"camera": {"photons": 1000.0, "exposure": 0.6, "gamma": 1.2, "jpeg_quality": 40}},
    "motion_blur": {"camera": {"motion_blur_px": 4.0}},
    "tag_occlusion": {"camera": {"occlusion": 0.4}},
    "camera_calibration": {"camera": {"calibration_m": 0.01, "calibration_deg": 1.0}},
    "hand_push": {"push": {"force": 15.0, "duration": 0.3, "body": "panda_hand", "phase": "carry"}},
    "carton_push": {"push": {"force": 4.0, "duration": 0.3, "body": "carton", "phase": "approach"}},
    "carton_moved": {"move_carton": 0.05},
}


@dataclass
class FaultOptions:
    """What `run_faults` does (the flags of `tpgp faults`)."""

    skill: str | None = None
    trials: int = 20
    classes: tuple = tuple(FAULT_CLASSES)
    seed: int = 0
    out: str = "out/faults"
    demos: int = 10
    relevance_demos: int = 3
    jobs: int | None = 2
    address: str | None = None
    resume: bool = False
    fuzz_cases: int = 5000
    progress: bool = True


def _digest(spec: dict) -> str:
    import hashlib
    import json

    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:8]


def _median(values) -> float | None:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else None


def run_faults(o: FaultOptions, log=print) -> dict:
    """Run every fault class on the same configurations; returns the JSON report."""
    unknown = sorted(set(o.classes) - set(FAULT_CLASSES))
    if unknown:
        raise ReshelvingError(f"fault classes {unknown} are unknown; choose among {list(FAULT_CLASSES)}")
    if o.trials < 1:
        raise ReshelvingError(f"--trials {o.trials}: pass 1 or more trials per class")
    t_start = time.perf_counter()
    os.makedirs(o.out, exist_ok=True)
    skill_path = o.skill
    if skill_path is None:
        from .pipeline import PipelineOptions, run_pipeline

        log(f"no --skill: recording {o.demos} + {o.relevance_demos} demos and training (tpgp reshelve --trials 0)")
        report = run_pipeline(PipelineOptions(demos=o.demos, relevance_demos=o.relevance_demos, trials=0, seed=o.seed,
                                              out=os.path.join(o.out, "skill"), jobs=o.jobs, address=o.address,
                                              progress=o.progress, resume=o.resume), log=log)
        skill_path = report["files"]["skill"]
    skill = ReshelvingSkill.load(skill_path)  # checks the file before any worker starts
    classes = ["fault_free"] + [c for c in o.classes if c != "fault_free"]
    header = {"command": "faults", "skill": file_digest(skill_path, skill_path + ".reshelve.json"), "seed": o.seed}
    runs = ResultLog(os.path.join(o.out, "faults.jsonl"), header, o.resume)
    # a result is keyed by its class and the class's settings: a resumed run with more trials adds
    # to it, and a class whose settings changed runs again
    tasks = [trial_task(f"{c}@{_digest(FAULT_CLASSES[c])}", os.path.abspath(skill_path), k,
                        configuration_seed(o.seed, "trial", FAULT_INDEX + k), {"faults": FAULT_CLASSES[c]})
             for c in classes for k in range(o.trials)]
    with WorkerPool(o.jobs, o.address) as pool:
        results = run_tasks(pool, tasks, runs, failed=failed_trial, desc="fault trials", progress=o.progress,
                            unit="trial")
    by_class: dict = {c: [] for c in classes}
    for task, r in zip(tasks, results):
        by_class[task.key[0].split("@")[0]].append(r)
    out: dict = {"classes": {}, "skill": skill_path, "trials_per_class": o.trials,
                 "configurations": [t.key[3] for t in tasks[:o.trials]]}
    for c in classes:
        rs = by_class[c]
        entry = {"success_rate": float(np.mean([bool(r["success"]) for r in rs])), "trials": len(rs),
                 "spec": FAULT_CLASSES[c],
                 "failures": [{"seed": r["seed"], "cause": r.get("failure_reason") or "failed"}
                              for r in rs if not r["success"]]}
        if c == "fault_free":
            out["fault_free"] = entry
        else:
            out["classes"][c] = entry
    noisy = by_class.get("pixel_noise_blur", by_class["fault_free"])
    out["perception"] = {
        "under": "pixel_noise_blur" if "pixel_noise_blur" in by_class else "fault_free",
        "position_error_mm": {"median": _median([e for r in noisy for e in (r.get("perception_error_mm") or [])])},
        "rotation_error_deg": {"median": _median([e for r in noisy for e in (r.get("perception_error_deg") or [])])}}
    if o.fuzz_cases > 0:
        try:
            from benchmarks.fuzz import run_fuzz
        except ModuleNotFoundError as e:  # outside the repository, or without the test extra's hypothesis
            out["fuzz"] = {"skipped": f"{e}: run `python -m benchmarks.faults` from the repository with "
                                      "the test extra installed (pip install -e '.[test]')"}
        else:
            t0 = time.perf_counter()
            fuzz = run_fuzz(o.fuzz_cases, seed=o.seed)
            out["fuzz"] = {"cases": fuzz["cases"], "unhandled": fuzz["unhandled"], "wall_s": time.perf_counter() - t0}
    out["wall_s"] = time.perf_counter() - t_start
    out["files"] = {"json": os.path.join(o.out, "faults.json"), "markdown": os.path.join(o.out, "faults.md"),
                    "log": runs.path}
    write_json(out["files"]["json"], out)
    with open(out["files"]["markdown"], "w") as f:
        f.write(format_faults(out) + "\n")
    return out


def format_faults(report: dict) -> str:
    """A markdown table: success per class against the fault-free run, and the failures' causes."""
    ff = report["fault_free"]
    lines = [f"| fault class | success | failures (seed: cause) |", "|---|---|---|",
             f"| fault_free | {100 * ff['success_rate']:.0f}% of {ff['trials']} | "
             + "; ".join(f"{x['seed']}: {x['cause']}" for x in ff["failures"]) + " |"]
    for name, e in report["classes"].items():
        causes = "; ".join(f"{x['seed']}: {x['cause'][:120]}" for x in e["failures"][:5])
        if len(e["failures"]) > 5:
            causes += f"; ... ({len(e['failures'])} in all)"
        lines.append(f"| {name} | {100 * e['success_rate']:.0f}% of {e['trials']} | {causes} |")
    p = report["perception"]
    lines.append("")
    lines.append(f"perception under {p['under']}: median position error "
                 f"{_fmt(p['position_error_mm']['median'])} mm, rotation error {_fmt(p['rotation_error_deg']['median'])} deg")
    fuzz = report.get("fuzz")
    if fuzz and "cases" in fuzz:
        lines.append(f"fuzzing: {fuzz['cases']} inputs, {fuzz['unhandled']} unhandled")
    elif fuzz:
        lines.append(f"fuzzing skipped: {fuzz['skipped']}")
    return "\n".join(lines)


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.2f}"
