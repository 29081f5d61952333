"""Recordings and trials spread over worker processes: Ray actors on this machine or a cluster.

Each worker (`Worker`, one Ray actor) builds the expensive things once, the scenario, a
demonstrator and the skills it is handed (by file path, loaded without pickle), and runs one task
at a time: a demonstration, a trial, or the perception of a trial configuration. What crosses a
process boundary is plain data: JSON-able dicts and the bytes of a demo's `.npz` file.

A task that raises, or whose worker process dies, is run once more (on a fresh worker if the
process died); if it fails again it is recorded as failed with its reason and the run goes on.
With one job and no cluster address the tasks run in this process, one after the other, through
the same `Worker`, so the results are the same.
"""

from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass

from .base import ReshelvingError, configuration_seed

OBJECT_STORE_BYTES = 256 * 1024 ** 2  # a local cluster's object store: the tasks exchange small results
RETRIES = 1  # runs of a failed task beyond the first
# A test hook: "KIND:INDEX:FILE" makes the worker process exit (os._exit(1)) at the start of task
# INDEX of KIND ("record", "trial", "perceive") while FILE does not exist; the worker creates FILE
# first, so the task runs normally when it is retried.
CRASH_ONCE_ENV = "TPGP_CRASH_ONCE"


@dataclass(frozen=True)
class Task:
    """One call of a `Worker` method: `method` ("record", "trial", "perceive") with `args`;
    `key` = (setting name, kind, index, seed) names its result in a `ResultLog`."""

    key: tuple
    method: str
    args: tuple


# ------------------------------------------------------------------------------------------ the worker
def frame_to_json(frame) -> dict:
    return {"origin": frame.origin.tolist(), "rotation": frame.rotation.tolist()}


def frame_from_json(d: dict):
    import numpy as np

    from skills import Frame

    return Frame(np.asarray(d["origin"], float), np.asarray(d["rotation"], float))


def _crash_if_asked(method: str, index: int) -> None:
    spec = os.environ.get(CRASH_ONCE_ENV)
    if not spec:
        return
    kind, at, marker = spec.split(":", 2)
    if kind == method and int(at) == int(index) and not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)


class Worker:
    """The scenario, a demonstrator and the loaded skills of one worker process, kept across tasks.

    meshcat: show trials that ask for it (``settings["record"]``) in this Meshcat; without it the
    worker starts its own, on localhost, the first time a trial asks.
    scenario: a shipped scenario's name or a scenario YAML file (default: the default scenario);
    workers load it themselves, so only its name crosses the process boundary.
    """

    def __init__(self, meshcat=None, scenario: str | None = None):
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        import torch

        from robot.demonstrator import Demonstrator
        from robot.scenario import load_scenario

        torch.set_num_threads(1)
        self.scenario = load_scenario(scenario)
        self.demonstrator = Demonstrator(self.scenario)
        self.meshcat = meshcat
        self._skills: dict = {}

    def record(self, kind: str, seed: int, index: int) -> dict:
        """Demo `index` of `kind` for run `seed`: {"npz": bytes of its demo set file, "summary": ...};
        {"failure_reason": ...} when every attempt of the demonstrator failed."""
        import tempfile

        from robot.demonstrator import FRAME_NAMES, DemonstratorError
        from robot.scenario import sample_configuration
        from skills import save_demonstrations
        from tpgp.report import jsonable

        _crash_if_asked("record", index)
        s = configuration_seed(seed, kind, index)
        try:
            rec = self.demonstrator.record(sample_configuration(s, self.scenario), seed=s)
        except DemonstratorError as e:  # the demonstrator's own retries are spent: retrying repeats them
            return {"failure_reason": f"{type(e).__name__}: {e}"}
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "demo.npz")
            save_demonstrations(path, [rec.demo], frame_names=FRAME_NAMES)
            with open(path, "rb") as f:
                data = f.read()
        return {"npz": data, "summary": jsonable(rec.summary())}

    def skill(self, path: str, orientation: str | None = None, variance_minimisation: bool | None = None):
        """The skill saved at `path` (loaded once per file version), with these generation settings."""
        from skills import SkillFileError

        from .skill import ReshelvingSkill

        try:
            stat = os.stat(path)
        except FileNotFoundError:
            raise SkillFileError(f"skill file {path} does not exist on this worker's machine (with --address every "
                                 "node needs the output folder at the same path)") from None
        key = (os.path.abspath(path), stat.st_mtime_ns, stat.st_size)
        if key not in self._skills:
            self._skills[key] = ReshelvingSkill.load(path)
        skill = self._skills[key]
        changes = {}
        if orientation is not None and orientation != skill.settings.orientation:
            changes["orientation"] = orientation
        if variance_minimisation is not None and variance_minimisation != skill.settings.variance_minimisation:
            changes["variance_minimisation"] = bool(variance_minimisation)
        return skill.with_settings(**changes) if changes else skill

    def trial(self, skill_path: str, index: int, seed: int, settings: dict) -> dict:
        """`run_trial` of the skill at `skill_path` in configuration `seed`; `TrialResult.to_dict()`.

        settings: "orientation", "variance_minimisation" (the skill's own when absent);
        "perceived": {"frames": [...], "true": [...]} (`frame_to_json`) to skip perception;
        "record": write this trial's Meshcat recording to this HTML file; "show": show it in Meshcat;
        "execute": keyword arguments of `robot.execution.execute` (e.g. {"timeout": 5.0});
        "faults": `run_trial`'s faults (camera faults, a push, a moved carton).
        """
        from .trial import run_trial

        _crash_if_asked("trial", index)
        skill = self.skill(skill_path, settings.get("orientation"), settings.get("variance_minimisation"))
        perceived = None
        if settings.get("perceived"):
            perceived = ([frame_from_json(f) for f in settings["perceived"]["frames"]],
                         [frame_from_json(f) for f in settings["perceived"]["true"]])
        meshcat = None
        if settings.get("record") or settings.get("show"):
            if self.meshcat is None:
                from robot.visualization import start_meshcat

                self.meshcat = start_meshcat()
            meshcat = self.meshcat
        return run_trial(skill, self.scenario, index, seed, demonstrator=self.demonstrator, perceived=perceived,
                         meshcat=meshcat, record_path=settings.get("record"),
                         execute_kwargs=settings.get("execute"), faults=settings.get("faults")).to_dict()

    def perceive(self, seed: int, index: int) -> dict:
        """Configuration `seed` perceived from the home pose: frames, true frames, the TCP pose and the
        demonstrator's planned path there; {"error": ...} when perception fails."""
        from robot.scenario import sample_configuration

        from .trial import perceive_configuration

        _crash_if_asked("perceive", index)
        config = sample_configuration(int(seed), self.scenario)
        d = self.demonstrator
        try:
            frames3, true3, p0, q0 = perceive_configuration(self.scenario, config, demonstrator=d)
            expert = d.expert_positions(config, p0, q0, frames=true3)
        except Exception as e:  # noqa: BLE001 - a configuration perception fails on fails for every setting
            return {"error": f"{type(e).__name__}: {e}"}
        return {"frames": [frame_to_json(f) for f in frames3], "true": [frame_to_json(f) for f in true3],
                "p0": p0.tolist(), "q0": q0.tolist(), "expert": expert.tolist()}

    def rss_mb(self) -> float:
        """This process's resident memory (MB, /proc/self/status)."""
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
        return float("nan")

    def pid(self) -> int:
        return os.getpid()


# ------------------------------------------------------------------------------------------ pools
def _reason(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}"


class LocalPool:
    """One `Worker` in this process; tasks run one at a time, in order."""

    size = 1

    def __init__(self, meshcat=None, scenario: str | None = None):
        self._meshcat = meshcat
        self._scenario = scenario
        self._worker = None

    def run(self, tasks):
        """Yield (task, result or None, failure reason or None) for each task, as it finishes."""
        for task in tasks:
            reason = None
            for _ in range(1 + RETRIES):
                try:
                    if self._worker is None:
                        self._worker = Worker(self._meshcat, self._scenario)
                    result = getattr(self._worker, task.method)(*task.args)
                    break
                except Exception as e:  # noqa: BLE001 - a failed task is recorded, the run goes on
                    reason = _reason(e)
            else:
                result = None
            yield task, result, (None if result is not None else reason)

    def close(self) -> None:
        self._worker = None


class RayPool:
    """`size` `Worker` actors on a Ray cluster: a local one of `jobs` CPUs, or the one at `address`.

    jobs: actors to start (with `address`, None: one per CPU of the cluster; never more).
    address: a running cluster's address (`ray start --head` prints it); None starts a local
        cluster on this machine (bound to 127.0.0.1, no dashboard) for the pool's lifetime.
    scenario: the workers' scenario (a shipped name, or a YAML file every node has at that path).
    """

    def __init__(self, jobs: int | None = 2, address: str | None = None, scenario: str | None = None):
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        import ray

        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            if address is None:
                ray.init(address="local", num_cpus=int(jobs or os.cpu_count() or 1), include_dashboard=False,
                         object_store_memory=OBJECT_STORE_BYTES, _node_ip_address="127.0.0.1",
                         log_to_driver=False, logging_level="warning")
            else:
                try:
                    ray.init(address=address, log_to_driver=False, logging_level="warning")
                except (ConnectionError, ValueError, RuntimeError) as e:
                    raise ReshelvingError(f"--address {address}: no Ray cluster there ({e}); start one with "
                                          "`ray start --head` and pass the address it prints") from None
            self._started = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.size = max(1, min(int(jobs), cpus) if jobs else cpus)
        env = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
               **{k: v for k, v in os.environ.items() if k.startswith("TPGP_")}}
        self._actor_class = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0,
                                       runtime_env={"env_vars": env})(Worker)
        self._scenario = scenario
        self.actors = [self._actor_class.remote(scenario=scenario) for _ in range(self.size)]

    def _replace(self, slot: int) -> None:
        try:
            self._ray.kill(self.actors[slot], no_restart=True)
        except Exception:  # noqa: BLE001 - it is already gone
            pass
        self.actors[slot] = self._actor_class.remote(scenario=self._scenario)

    def run(self, tasks):
        """Yield (task, result or None, failure reason or None) for each task, as it finishes."""
        from ray.exceptions import RayError, RayTaskError

        ray = self._ray
        pending, running, free, failures = deque(tasks), {}, list(range(self.size)), {}
        while pending or running:
            while free and pending:
                slot, task = free.pop(), pending.popleft()
                running[getattr(self.actors[slot], task.method).remote(*task.args)] = (slot, task)
            (ref,), _ = ray.wait(list(running), num_returns=1)
            slot, task = running.pop(ref)
            try:
                result = ray.get(ref)
            except RayTaskError as e:  # the task raised: the worker lives on
                reason = _reason(e.cause) if e.cause is not None else str(e).splitlines()[0]
            except RayError as e:  # the worker process died (RayActorError, WorkerCrashedError, ...)
                reason = f"the worker process died ({type(e).__name__})"
                self._replace(slot)
            else:
                free.append(slot)
                yield task, result, None
                continue
            free.append(slot)
            failures[task.key] = failures.get(task.key, 0) + 1
            if failures[task.key] <= RETRIES:
                pending.appendleft(task)
            else:
                yield task, None, reason

    def close(self) -> None:
        for actor in self.actors:
            try:
                self._ray.kill(actor, no_restart=True)
            except Exception:  # noqa: BLE001 - already gone
                pass
        self.actors = []
        if self._started:
            self._ray.shutdown()


class WorkerPool:
    """`with WorkerPool(jobs, address) as pool:` a `LocalPool` for one job and no address, else a
    `RayPool`; created on first use, so a run that has nothing to do starts no cluster."""

    def __init__(self, jobs: int | None = 1, address: str | None = None, meshcat=None, scenario: str | None = None):
        if jobs is not None and jobs < 1:
            raise ReshelvingError(f"--jobs {jobs}: pass 1 or more worker processes")
        self.jobs, self.address, self.meshcat, self.scenario = jobs, address, meshcat, scenario
        self._pool = None

    @property
    def pool(self):
        if self._pool is None:
            if self.address is None and (self.jobs or 1) <= 1:
                self._pool = LocalPool(self.meshcat, self.scenario)
            else:
                self._pool = RayPool(self.jobs, self.address, self.scenario)
        return self._pool

    def run(self, tasks):
        return self.pool.run(tasks)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ------------------------------------------------------------------------------------------ running tasks
def run_tasks(pool, tasks, log, *, failed, store=None, desc: str = "tasks", progress: bool = True,
              unit: str = "task") -> list[dict]:
    """The results of `tasks`, in order: those `log` holds (a resumed run), the others run by `pool`.

    Each result is written to `log` as it finishes. failed(task, reason) -> the record of a task
    that failed twice; store(task, result) -> the record to keep of a worker's result (e.g. a
    demo's bytes written to a file); a progress bar counts finished tasks and successes.
    """
    from tqdm import tqdm

    results = {t.key: log.done[t.key] for t in tasks if t.key in log.done}
    todo = [t for t in tasks if t.key not in results]
    n_success = sum(bool(r.get("success")) for r in results.values())
    n_failed = sum(bool(r.get("failure_reason")) for r in results.values())
    with tqdm(total=len(tasks), initial=len(results), desc=desc, unit=unit, disable=not progress) as bar:
        if todo:
            for task, result, reason in pool.run(todo):
                record = failed(task, reason) if result is None else (store(task, result) if store else result)
                results[task.key] = record = log.add(task.key, record)
                n_success += bool(record.get("success"))
                n_failed += bool(record.get("failure_reason"))
                bar.update(1)
                bar.set_postfix_str(f"success {n_success}/{len(results)}" if unit == "trial"
                                    else f"failed {n_failed}")
    return [results[t.key] for t in tasks]


def trial_task(setting: str, skill_path: str, index: int, seed: int, settings: dict) -> Task:
    """The task of trial `index` (configuration `seed`) of `setting` (`Worker.trial`'s settings)."""
    return Task((setting, "trial", int(index), int(seed)), "trial", (str(skill_path), int(index), int(seed), settings))


def failed_trial(task: Task, reason: str, scenario: str | None = None) -> dict:
    """The record of a trial that failed twice outside `run_trial` (its worker died, or loading the
    skill failed); `scenario` as the workers'."""
    from robot.scenario import load_scenario, sample_configuration

    from .trial import TrialResult

    _, _, index, seed = task.key
    config = sample_configuration(int(seed), load_scenario(scenario))
    return TrialResult(index=int(index), seed=int(seed), configuration=config.to_dict(),
                       failure_reason=reason).to_dict()
