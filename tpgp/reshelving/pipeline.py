"""`tpgp reshelve`'s pipeline: record, fit, execute trials, report."""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from tpgp.report import write_json

from .base import ORIENTATIONS, ReshelvingError, configuration_seed
from .recording import record_policy_and_relevance
from .report import plot_relevance, plot_trajectories, summarise_metrics, train_metrics
from .skill import ReshelvingSkill, training_demonstrations
from .trial import run_trial
from .workers import trials_parallel

# ------------------------------------------------------------------------------------------ the run
@dataclass
class PipelineOptions:
    """What `run_pipeline` does (the flags of `tpgp reshelve`)."""

    demos: int = 10
    relevance_demos: int = 3
    trials: int = 10
    seed: int = 0
    out: str = "out/reshelve"
    skill: str | None = None
    frames: tuple = ("base", "carton", "goal")
    orientation: str = "frame"
    variance_minimisation: bool = True
    meshcat: bool = False
    record: str | None = None
    record_trial: bool = True
    progress: bool = True
    jobs: int = 2
    tpgp_options: dict = field(default_factory=dict)


def _check_options(o: PipelineOptions) -> None:
    if o.skill is None and o.demos < 2:
        raise ReshelvingError(f"--demos {o.demos}: TPGP's local policies need at least 2 demonstrations")
    if o.skill is None and o.relevance_demos < 1:
        raise ReshelvingError(f"--relevance-demos {o.relevance_demos}: the relevance GP needs at least 1 demo "
                              "the local policies did not see")
    if o.trials < 0:
        raise ReshelvingError(f"--trials {o.trials}: pass 0 or more trials")
    if o.orientation not in ORIENTATIONS:
        raise ReshelvingError(f"--orientation {o.orientation!r}: choose one of {ORIENTATIONS}")
    training_demonstrations([], o.frames)  # validates the frame names


def run_pipeline(options: PipelineOptions, log=print) -> dict:
    """Record, train, execute, evaluate (see the module docstring). Returns the JSON report."""
    import torch

    from robot.demonstrator import FRAME_NAMES, Demonstrator
    from robot.scenario import load_scenario
    from skills import load_demonstrations, save_demonstrations

    o = options
    _check_options(o)
    torch.set_num_threads(1)
    t_start = time.perf_counter()
    os.makedirs(o.out, exist_ok=True)
    scenario = load_scenario()
    demonstrator = Demonstrator(scenario)
    files: dict = {}
    timings: dict = {}
    report: dict = {"settings": {k: v for k, v in asdict(o).items() if k != "tpgp_options"}}
    report["settings"]["frames"] = list(o.frames)

    recorded, relevance = None, None
    if o.skill is not None:
        skill = ReshelvingSkill.load(o.skill)
        files["skill"] = o.skill
        demos_file = skill.info.get("demos_file")
        if demos_file and os.path.exists(demos_file):
            recorded = [_Loaded(d) for d in load_demonstrations(demos_file)]
        log(f"loaded skill {o.skill} ({skill.settings.method}, frames {list(skill.frame_names)}, "
            f"trained on {skill.info.get('n_policy_demos')} + {skill.info.get('n_relevance_demos')} demos)")
    else:
        t0 = time.perf_counter()
        recorded, relevance = record_policy_and_relevance(demonstrator, o.demos, o.relevance_demos, o.seed,
                                                          jobs=o.jobs, workdir=os.path.join(o.out, "work"),
                                                          progress=o.progress)
        timings["record_s"] = time.perf_counter() - t0
        files["demos"] = os.path.join(o.out, "demos.npz")
        files["relevance_demos"] = os.path.join(o.out, "relevance_demos.npz")
        save_demonstrations(files["demos"], [r.demo for r in recorded], frame_names=FRAME_NAMES)
        save_demonstrations(files["relevance_demos"], [r.demo for r in relevance], frame_names=FRAME_NAMES)
        report["demonstrations"] = {"policy": [r.summary() for r in recorded],
                                    "relevance": [r.summary() for r in relevance],
                                    "attempts": int(sum(r.attempts for r in recorded + relevance))}
        log(f"recorded {len(recorded)} policy + {len(relevance)} relevance demos in {timings['record_s']:.0f} s "
            f"({report['demonstrations']['attempts']} attempts)")
        t0 = time.perf_counter()
        skill = ReshelvingSkill.fit([r.demo for r in recorded], [r.demo for r in relevance], frames=o.frames,
                                    orientation=o.orientation, variance_minimisation=o.variance_minimisation,
                                    seed=o.seed, rate_hz=demonstrator.rate_hz, progress=o.progress, **o.tpgp_options)
        timings["fit_s"] = time.perf_counter() - t0
        skill.info["demos_file"] = os.path.abspath(files["demos"])
        skill.info["relevance_demos_file"] = os.path.abspath(files["relevance_demos"])
        files["skill"] = os.path.join(o.out, "skill.pt")
        files["skill_settings"] = skill.save(files["skill"])[1]
        log(f"trained TPGP (frames {list(o.frames)}) in {timings['fit_s']:.0f} s")
    if o.orientation != skill.settings.orientation or o.variance_minimisation != skill.settings.variance_minimisation:
        skill = skill.with_settings(orientation=o.orientation, variance_minimisation=o.variance_minimisation)

    train = train_metrics(skill, recorded) if recorded else None

    meshcat = None
    if o.meshcat or ((o.record_trial or o.record) and o.trials > 0 and (o.jobs <= 1 or o.trials == 1)):
        from robot.visualization import start_meshcat

        meshcat = start_meshcat()
        if o.meshcat:
            log(f"Meshcat: {meshcat.web_url()}")
    record_path = o.record or (os.path.join(o.out, "trial_0.html") if o.record_trial else None)

    from tqdm import tqdm

    trials = []
    t0 = time.perf_counter()
    seeds = [configuration_seed(o.seed, "trial", k) for k in range(o.trials)]
    if o.jobs > 1 and not o.meshcat and o.trials > 1:
        trials = trials_parallel(files["skill"], seeds, os.path.join(o.out, "work"), o.jobs, o.progress,
                                 record_path=record_path, orientation=skill.settings.orientation,
                                 variance_minimisation=skill.settings.variance_minimisation)
    else:
        bar = tqdm(range(o.trials), desc="trials", unit="trial", disable=not o.progress)
        for k in bar:
            trials.append(run_trial(skill, scenario, k, seeds[k], demonstrator=demonstrator,
                                    meshcat=meshcat if k == 0 else None, record_path=record_path if k == 0 else None))
            bar.set_postfix(success=f"{sum(t.success for t in trials)}/{len(trials)}")
    timings["trials_s"] = time.perf_counter() - t0
    if trials and trials[0].recording:
        files["recording"] = trials[0].recording

    metrics = summarise_metrics(train, trials)
    success_rate = float(np.mean([t.success for t in trials])) if trials else None
    # plots: train rollouts + trial rollouts coloured by relevance, relevance over phi
    if skill.settings.method == "tpgp":
        files["relevance_plot"] = plot_relevance(os.path.join(o.out, "relevance.png"), skill)
        if train is not None:
            files["trajectories_plot"] = plot_trajectories(
                os.path.join(o.out, "trajectories.png"), skill, recorded, train["rollouts"],
                [r.demo.frames for r in recorded], title="training configurations: demos (grey) and TPGP rollouts")
    timings["total_s"] = time.perf_counter() - t_start
    report.update({"success_rate": success_rate, "n_trials": len(trials), "n_success": int(sum(t.success for t in trials)),
                   "trials": [t.to_dict() for t in trials], "metrics": metrics, "files": files, "timings": timings,
                   "skill": {"method": skill.settings.method, "frames": list(skill.frame_names),
                             "orientation": skill.settings.orientation,
                             "variance_minimisation": skill.settings.variance_minimisation,
                             "keypoints": np.asarray(skill.model.keypoints).tolist(), **skill.info}})
    files["json"] = os.path.join(o.out, "results.json")
    write_json(files["json"], report)
    if meshcat is not None and o.meshcat:
        report["meshcat_url"] = meshcat.web_url()
    report["_meshcat"] = meshcat
    return report


class _Loaded:
    """A demo loaded from a file, shaped like a `RecordedDemo` for the metrics."""

    def __init__(self, demo):
        self.demo = demo
