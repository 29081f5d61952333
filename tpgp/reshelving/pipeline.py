"""`tpgp reshelve`'s pipeline: record, fit, execute trials, report."""

from __future__ import annotations

import contextlib
import functools
import math
import os
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from tpgp.report import write_json

from .base import MAX_INDEX, META_SUFFIX, ORIENTATIONS, ReshelvingError, configuration_seed
from .parallel import WorkerPool, failed_trial, run_tasks, trial_task
from .recording import demonstrations_from_files, record_policy_and_relevance
from .report import plot_relevance, plot_trajectories, summarise_metrics, train_metrics
from .runlog import ResultLog, file_digest
from .skill import ReshelvingSkill, training_demonstrations
from .trial import TrialResult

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
    # train on these demonstration sets (e.g. `tpgp teach`'s) instead of recording; without the second, the
    # last `relevance_demos` of the first train the relevance (`recording.demonstrations_from_files`)
    demos_file: str | None = None
    relevance_demos_file: str | None = None
    frames: tuple = ("base", "carton", "goal")
    orientation: str = "frame"
    variance_minimisation: bool = True
    meshcat: bool = False
    record: str | None = None
    record_trial: bool = True
    progress: bool = True
    # worker processes for recording and trials (1: in this process; None with `address`: one per CPU)
    jobs: int | None = 2
    # a running Ray cluster to join (`ray start --head` prints it); None: a local one on this machine
    address: str | None = None
    # continue the run in `out` from its demos.jsonl and trials.jsonl, skipping what they hold
    resume: bool = False
    tpgp_options: dict = field(default_factory=dict)
    # the scene: a shipped scenario's name (models/scenarios/NAME.yaml) or a scenario YAML file
    scenario: str = "default"


def load_run_scenario(o: PipelineOptions):
    """(the scenario, its recorded name) of the run; a bad name or file is a `ReshelvingError`."""
    from robot.scenario import ScenarioError, load_scenario, scenario_name

    try:
        return load_scenario(o.scenario), scenario_name(o.scenario)
    except ScenarioError as e:
        raise ReshelvingError(f"--scenario {o.scenario}: {e}") from None


def _check_options(o: PipelineOptions) -> None:
    if o.skill is None and o.demos < 2:
        raise ReshelvingError(f"--demos {o.demos}: TPGP's local policies need at least 2 demonstrations")
    if o.skill is None and o.relevance_demos < 1:
        raise ReshelvingError(f"--relevance-demos {o.relevance_demos}: the relevance GP needs at least 1 demo "
                              "the local policies did not see")
    if o.demos_file is not None and o.skill is not None:
        raise ReshelvingError("--demos-file and --skill exclude each other: a saved skill is trained already")
    if o.relevance_demos_file is not None and o.demos_file is None:
        raise ReshelvingError("--relevance-demos-file needs --demos-file, the policies' demonstrations")
    for flag, given in (("--demos-file", o.demos_file), ("--relevance-demos-file", o.relevance_demos_file)):
        written = [os.path.abspath(os.path.join(o.out, n)) for n in ("demos.npz", "relevance_demos.npz")]
        if given is not None and os.path.abspath(given) in written:
            raise ReshelvingError(f"{flag} {given}: this run writes its demos there; copy the file elsewhere or pass "
                                  "another --out")
    if o.trials < 0:
        raise ReshelvingError(f"--trials {o.trials}: pass 0 or more trials")
    for flag, n, kind in (("--demos", o.demos, "demo"), ("--relevance-demos", o.relevance_demos, "relevance"),
                          ("--trials", o.trials, "trial")):
        if n > MAX_INDEX[kind]:
            raise ReshelvingError(f"{flag} {n}: at most {MAX_INDEX[kind]}; the configuration seeds of more would "
                                  "repeat those of another kind or run seed (`configuration_seed`)")
    if o.jobs is not None and o.jobs < 1:
        raise ReshelvingError(f"--jobs {o.jobs}: pass 1 or more worker processes")
    if o.orientation not in ORIENTATIONS:
        raise ReshelvingError(f"--orientation {o.orientation!r}: choose one of {ORIENTATIONS}")
    training_demonstrations([], o.frames)  # validates the frame names


def run_header(o: PipelineOptions) -> dict:
    """The settings that change a run's results: a resumed run must have the same."""
    header = {k: v for k, v in asdict(o).items()
              if k not in ("trials", "out", "meshcat", "record", "record_trial", "progress", "jobs", "address",
                           "resume", "scenario")}
    from robot.scenario import scenario_name, scenario_path

    name = scenario_name(o.scenario)
    if name != "default":  # (the default's runs keep the header they had before scenarios)
        header["scenario"] = name
        header["scenario_sha256"] = file_digest(scenario_path(o.scenario))
    if o.skill is not None:
        header["skill"] = os.path.abspath(o.skill)
        if os.path.exists(o.skill) and os.path.exists(o.skill + META_SUFFIX):  # else loading it says what is missing
            header["skill_sha256"] = file_digest(o.skill, o.skill + META_SUFFIX)
    for key in ("demos_file", "relevance_demos_file"):
        if getattr(o, key) is not None and os.path.isfile(getattr(o, key)):  # else loading it says what is wrong
            header[key + "_sha256"] = file_digest(getattr(o, key))
    return header


def run_pipeline(options: PipelineOptions, log=print) -> dict:
    """Record, train, execute, evaluate (see the module docstring). Returns the JSON report.

    Demos and trials run in `options.jobs` workers (`parallel.WorkerPool`) and are written to
    OUT/demos.jsonl and OUT/trials.jsonl as each finishes; `options.resume` continues from them.
    """
    import torch

    from robot.demonstrator import FRAME_NAMES
    from skills import load_demonstrations, save_demonstrations

    o = options
    _check_options(o)
    scenario, scenario_name = load_run_scenario(o)
    torch.set_num_threads(1)
    t_start = time.perf_counter()
    os.makedirs(o.out, exist_ok=True)
    header = run_header(o)
    demos_log = ResultLog(os.path.join(o.out, "demos.jsonl"), header, o.resume) if o.skill is None and o.demos_file is None else None
    trials_log = ResultLog(os.path.join(o.out, "trials.jsonl"), header, o.resume)
    files: dict = {"demos_log": demos_log.path} if demos_log else {}
    files["trials_log"] = trials_log.path
    timings: dict = {}
    report: dict = {"settings": {k: v for k, v in asdict(o).items() if k != "tpgp_options"}}
    report["settings"]["frames"] = list(o.frames)
    report["settings"]["scenario"] = scenario_name
    worker_scenario = None if scenario_name == "default" else scenario_name

    with WorkerPool(o.jobs, o.address, scenario=worker_scenario) as pool:
        recorded, relevance = None, None
        if o.skill is not None:
            skill = ReshelvingSkill.load(o.skill)
            files["skill"] = o.skill
            demos_file = skill.info.get("demos_file")
            if demos_file and os.path.exists(demos_file):
                recorded = [_Loaded(d) for d in load_demonstrations(demos_file)]
            log(f"loaded skill {o.skill} ({skill.settings.method}, frames {list(skill.frame_names)}, "
                f"trained on {skill.info.get('n_policy_demos')} + {skill.info.get('n_relevance_demos')} demos)")
            trained_on = skill.info.get("scenario", "default")
            if trained_on != scenario_name:
                log(f"note: the skill was trained in the scenario {trained_on}; this run executes it in {scenario_name}")
        else:
            t0 = time.perf_counter()
            if o.demos_file is not None:
                recorded, relevance = demonstrations_from_files(o.demos_file, o.relevance_demos_file, o.relevance_demos)
            else:
                recorded, relevance = record_policy_and_relevance(pool, o.demos, o.relevance_demos, o.seed, demos_log,
                                                                  os.path.join(o.out, "work", "demos"),
                                                                  progress=o.progress, warn=log)
            timings["record_s"] = time.perf_counter() - t0
            files["demos"] = os.path.join(o.out, "demos.npz")
            files["relevance_demos"] = os.path.join(o.out, "relevance_demos.npz")
            save_demonstrations(files["demos"], [r.demo for r in recorded], frame_names=FRAME_NAMES)
            save_demonstrations(files["relevance_demos"], [r.demo for r in relevance], frame_names=FRAME_NAMES)
            report["demonstrations"] = {"policy": [r.summary() for r in recorded],
                                        "relevance": [r.summary() for r in relevance],
                                        "attempts": int(sum(r.attempts for r in recorded + relevance))}
            log(f"read {len(recorded)} policy + {len(relevance)} relevance demos from {o.demos_file}" if o.demos_file else
                f"recorded {len(recorded)} policy + {len(relevance)} relevance demos in {timings['record_s']:.0f} s "
                f"({report['demonstrations']['attempts']} attempts)")
            skill, files["skill"], files["skill_settings"] = _fit_or_resume(o, recorded, relevance, files,
                                                                             trials_log, timings, log, scenario,
                                                                             scenario_name)
        if o.orientation != skill.settings.orientation or o.variance_minimisation != skill.settings.variance_minimisation:
            skill = skill.with_settings(orientation=o.orientation, variance_minimisation=o.variance_minimisation)

        train = train_metrics(skill, recorded) if recorded else None

        meshcat = None
        if o.meshcat and o.trials > 0:
            from robot.visualization import start_meshcat

            meshcat = start_meshcat()
            log(f"Meshcat: {meshcat.web_url()}")
        record_path = o.record or (os.path.join(o.out, "trial_0.html") if o.record_trial else None)

        t0 = time.perf_counter()
        tasks = []
        for k in range(o.trials):
            settings = {"orientation": o.orientation, "variance_minimisation": o.variance_minimisation}
            if k == 0 and record_path:
                settings["record"] = os.path.abspath(record_path)
            if k == 0 and meshcat is not None:
                settings["show"] = True
            tasks.append(trial_task("trials", os.path.abspath(files["skill"]), k, configuration_seed(o.seed, "trial", k),
                                    settings))
        # a live Meshcat is this process's: the trials run here then
        failed = functools.partial(failed_trial, scenario=worker_scenario)
        with (WorkerPool(1, meshcat=meshcat, scenario=worker_scenario) if meshcat is not None
              else contextlib.nullcontext(pool)) as trial_pool:
            trials = [TrialResult(**r) for r in run_tasks(trial_pool, tasks, trials_log, failed=failed,
                                                          desc="trials", progress=o.progress, unit="trial")]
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
    if meshcat is not None:
        report["meshcat_url"] = meshcat.web_url()
    report["_meshcat"] = meshcat
    return report


def _fit_or_resume(o: PipelineOptions, recorded, relevance, files: dict, trials_log: ResultLog, timings: dict, log,
                   scenario, scenario_name: str):
    """The skill trained on the demos and saved to OUT/skill.pt, or, resuming, the one saved there
    by the run being resumed (its digest is in trials.jsonl). Returns (skill, path, settings path)."""
    path = os.path.join(o.out, "skill.pt")
    key = ("skill", "fit", 0, int(o.seed))
    saved = trials_log.done.get(key)
    if saved and os.path.exists(path + META_SUFFIX) and file_digest(path, path + META_SUFFIX) == saved["sha256"]:
        log(f"resumed: reusing the skill {path}")
        return ReshelvingSkill.load(path), path, path + META_SUFFIX
    t0 = time.perf_counter()
    skill = ReshelvingSkill.fit([r.demo for r in recorded], [r.demo for r in relevance], frames=o.frames,
                                orientation=o.orientation, variance_minimisation=o.variance_minimisation,
                                seed=o.seed, rate_hz=1.0 / recorded[0].demo.dt, progress=o.progress,
                                yaw_symmetry_deg=math.degrees(scenario.object.yaw_symmetry), **o.tpgp_options)
    timings["fit_s"] = time.perf_counter() - t0
    skill.info["scenario"] = scenario_name
    skill.info["demos_file"] = os.path.abspath(files["demos"])
    skill.info["relevance_demos_file"] = os.path.abspath(files["relevance_demos"])
    paths = skill.save(path)
    trials_log.add(key, {"sha256": file_digest(*paths)})
    log(f"trained TPGP (frames {list(o.frames)}) in {timings['fit_s']:.0f} s")
    return skill, paths[0], paths[1]


class _Loaded:
    """A demo loaded from a file, shaped like a `RecordedDemo` for the metrics."""

    def __init__(self, demo):
        self.demo = demo
