"""Recordings and trials over worker processes (`tpgp.reshelving.parallel`), the run log and --resume.

Trials here are cheap: a tiny skill fitted on planned demos, and (where only the machinery is
under test) an execution cut off after 1 s of simulated time, so the carton stays on the table
and each trial takes about a second. The study tests run whole trials.
"""

import json
import os
import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from tpgp.reshelving import (LocalPool, RayPool, ReshelvingError, ResultLog, Task, WorkerPool, configuration_seed,
                             run_tasks, trial_task)
from tpgp.reshelving.parallel import CRASH_ONCE_ENV, Worker, failed_trial
from tpgp.reshelving.runlog import normalised

SMALL = dict(iterations=30, n_inducing=24, relevance_iterations=40, relevance_inducing=8)
CUT_SHORT = {"execute": {"timeout": 1.0}}  # 1 s of simulated execution: the machinery, not the skill


def approx_tree(x):
    """`x` with its numbers compared to 1e-9 (pytest.approx, through dicts and lists).

    Not bit for bit: what a worker ran before changes the last bits of a simulation (a carton
    speed of 7.5e-5 m/s differed by 6e-18 between a trial run first and second in a worker).
    """
    if isinstance(x, dict):
        return {k: approx_tree(v) for k, v in x.items()}
    if isinstance(x, list):
        return [approx_tree(v) for v in x]
    if isinstance(x, float):
        return pytest.approx(x, rel=1e-9, abs=1e-12, nan_ok=True)
    return x


def strip(trial: dict) -> dict:
    """A trial result without what depends on the machine's load (its wall time)."""
    return {k: v for k, v in trial.items() if k not in ("wall_time", "recording")}


def assert_same_trials(got, want):
    """Equal trial results but for their wall times (numbers to 1e-9, `approx_tree`)."""
    assert [strip(t) for t in got] == [approx_tree(strip(t)) for t in want]


@pytest.fixture(scope="module")
def planned_dir(tmp_path_factory):
    """A folder with demos.npz (3) and relevance_demos.npz (1): the demonstrator's plans, no physics."""
    from robot.demonstrator import FRAME_NAMES, planned_demonstration
    from robot.scenario import load_scenario, sample_configuration
    from skills import save_demonstrations

    scenario = load_scenario()
    demos = [planned_demonstration(scenario, sample_configuration(100 + i, scenario), seed=i) for i in range(4)]
    d = tmp_path_factory.mktemp("planned")
    save_demonstrations(d / "demos.npz", demos[:3], frame_names=FRAME_NAMES)
    save_demonstrations(d / "relevance_demos.npz", demos[3:], frame_names=FRAME_NAMES)
    return d


@pytest.fixture(scope="module")
def tiny_skill(planned_dir):
    """A small TPGP re-shelving skill saved to a file (what workers are handed)."""
    from skills import load_demonstrations
    from tpgp.reshelving import ReshelvingSkill

    skill = ReshelvingSkill.fit(load_demonstrations(planned_dir / "demos.npz"),
                                load_demonstrations(planned_dir / "relevance_demos.npz"), seed=0, **SMALL)
    path = str(planned_dir / "skill.pt")
    skill.save(path)
    return path


def cheap_tasks(skill_path, n, setting="trials"):
    return [trial_task(setting, skill_path, k, configuration_seed(0, "trial", k), CUT_SHORT) for k in range(n)]


def run(pool, tasks, path, header=None, resume=False):
    log = ResultLog(path, header or {"run": "test"}, resume)
    return run_tasks(pool, tasks, log, failed=failed_trial, progress=False, unit="trial")


# ------------------------------------------------------------------------------------------ the run log
def test_result_log_resumes_and_refuses_other_settings(tmp_path):
    path = tmp_path / "trials.jsonl"
    log = ResultLog(path, {"seed": 0, "frames": ("base", "goal")})
    log.add(("a", "trial", 0, 7), {"success": True, "x": np.float64(0.5)})
    log.add(("a", "trial", 1, 8), {"success": False})
    with open(path, "a") as f:
        f.write('{"key": ["a", "trial", 2, 9], "resu')  # the run stopped while writing this line
    back = ResultLog(path, {"seed": 0, "frames": ["base", "goal"]}, resume=True)
    assert back.done == {("a", "trial", 0, 7): {"success": True, "x": 0.5}, ("a", "trial", 1, 8): {"success": False}}
    back.add(("a", "trial", 2, 9), {"success": True})
    assert len(ResultLog(path, {"seed": 0, "frames": ["base", "goal"]}, resume=True).done) == 3
    with pytest.raises(ReshelvingError, match=r"seed: 0 there, 1 now"):
        ResultLog(path, {"seed": 1, "frames": ["base", "goal"]}, resume=True)
    # without --resume a run starts afresh
    assert ResultLog(path, {"seed": 1}).done == {}
    assert json.loads(path.read_text().splitlines()[0]) == {"header": {"seed": 1}}


def test_pipeline_resume_with_other_settings_is_refused_before_any_work(tmp_path, tiny_skill):
    from tpgp.reshelving import PipelineOptions, run_pipeline
    from tpgp.reshelving.pipeline import run_header

    o = PipelineOptions(skill=tiny_skill, trials=1, out=str(tmp_path), jobs=1, progress=False, resume=True)
    ResultLog(tmp_path / "trials.jsonl", {**run_header(o), "seed": 3})
    t0 = time.perf_counter()
    with pytest.raises(ReshelvingError, match=r"--resume: .*trials.jsonl was written with other settings \(seed: 3"):
        run_pipeline(o, log=lambda *_: None)
    assert time.perf_counter() - t0 < 5.0


def test_absurd_counts_are_refused_where_the_configuration_seeds_run_out(tmp_path):
    from tpgp.reshelving import MAX_INDEX, PipelineOptions, run_pipeline

    with pytest.raises(ReshelvingError, match="--demos 100000: at most 20000"):
        run_pipeline(PipelineOptions(demos=100_000, out=str(tmp_path)))
    with pytest.raises(ReshelvingError, match="trial configuration 50000"):
        configuration_seed(0, "trial", MAX_INDEX["trial"])
    assert configuration_seed(0, "demo", MAX_INDEX["demo"] - 1) < configuration_seed(0, "relevance", 0)


# ------------------------------------------------------------------------------------------ in this process
def test_a_task_that_raises_is_retried_once_then_recorded_as_failed(tmp_path, monkeypatch):
    calls = []

    def trial(self, skill_path, index, seed, settings):
        calls.append(index)
        if index == 1 and calls.count(1) == 1:
            raise RuntimeError("flaky")
        if index == 2:
            raise RuntimeError("always")
        return {"index": index, "seed": seed, "success": True}

    monkeypatch.setattr(Worker, "trial", trial)
    results = run(LocalPool(), cheap_tasks("unused.pt", 4), tmp_path / "t.jsonl")
    assert calls == [0, 1, 1, 2, 2, 3]
    assert [r["success"] for r in results] == [True, True, False, True]
    assert results[2]["failure_reason"] == "RuntimeError: always" and results[2]["configuration"]
    lines = (tmp_path / "t.jsonl").read_text().splitlines()
    assert len(lines) == 5 and json.loads(lines[3])["key"] == ["trials", "trial", 2, configuration_seed(0, "trial", 2)]


def test_resume_redoes_nothing_and_equals_an_uninterrupted_run(tmp_path, tiny_skill, monkeypatch):
    tasks = cheap_tasks(tiny_skill, 2)
    full = run(LocalPool(), tasks, tmp_path / "full.jsonl")
    # a run stopped after its first result (and in the middle of writing the second)
    lines = (tmp_path / "full.jsonl").read_text().splitlines()
    (tmp_path / "cut.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][:40])
    ran = []
    original = Worker.trial
    monkeypatch.setattr(Worker, "trial", lambda self, *a: ran.append(a[1]) or original(self, *a))
    resumed = run(LocalPool(), tasks, tmp_path / "cut.jsonl", resume=True)
    assert ran == [1]
    assert resumed[0] == full[0]  # read back, wall time and all
    assert_same_trials(resumed, full)
    assert not full[0]["success"] and full[0]["position_error"] > 0.1  # cut short: the carton is still on the table


# ------------------------------------------------------------------------------------------ Ray workers
@pytest.mark.slow
def test_a_dying_worker_is_replaced_and_its_trial_retried(tmp_path, tiny_skill, monkeypatch):
    tasks = cheap_tasks(tiny_skill, 3)
    tasks.insert(1, trial_task("trials", str(tmp_path / "missing.pt"), 7, configuration_seed(0, "trial", 7), CUT_SHORT))
    alone = run(LocalPool(), tasks, tmp_path / "alone.jsonl")
    marker = tmp_path / "crashed"
    monkeypatch.setenv(CRASH_ONCE_ENV, f"trial:2:{marker}")
    pool = RayPool(jobs=2)
    try:
        pids = [pool.actors[0].pid.remote(), pool.actors[1].pid.remote()]
        import ray

        pids = set(ray.get(pids))
        results = run(pool, tasks, tmp_path / "ray.jsonl")
        assert set(ray.get([a.pid.remote() for a in pool.actors])) != pids  # one worker was replaced
    finally:
        pool.close()
    assert marker.exists(), "the worker running trial 2 exited"
    assert_same_trials(results, alone)
    assert results[1]["failure_reason"].startswith("SkillFileError: ")  # raised twice, recorded, the run went on
    assert len((tmp_path / "ray.jsonl").read_text().splitlines()) == 1 + len(tasks)


@pytest.mark.slow
def test_worker_memory_stays_flat_over_20_trials(tmp_path, tiny_skill):
    """One station per worker, reset between configurations: the RSS after 20 trials is within
    10 % of that after the first."""
    import ray

    pool = RayPool(jobs=1)
    try:
        tasks = cheap_tasks(tiny_skill, 20)
        log = ResultLog(tmp_path / "t.jsonl", {"run": "memory"})
        run_tasks(pool, tasks[:1], log, failed=failed_trial, progress=False)
        first = ray.get(pool.actors[0].rss_mb.remote())
        results = run_tasks(pool, tasks, log, failed=failed_trial, progress=False)
        last = ray.get(pool.actors[0].rss_mb.remote())
    finally:
        pool.close()
    assert all(r["position_error"] is not None for r in results)
    assert last <= 1.10 * first, f"worker RSS {first:.0f} MB after trial 1, {last:.0f} MB after trial 20"


# ------------------------------------------------------------------------------------------ the study
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def two_node_cluster():
    """A Ray cluster of two 1-CPU nodes on this machine; its address. Each `ray start --block`
    stops the processes it started when it is terminated."""
    ray_cli = os.path.join(os.path.dirname(sys.executable), "ray")
    port = _free_port()
    address = f"127.0.0.1:{port}"
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", OMP_NUM_THREADS="1")
    common = ["--num-cpus=1", "--node-ip-address=127.0.0.1", "--object-store-memory=100000000", "--block"]
    nodes = [subprocess.Popen([ray_cli, "start", "--head", f"--port={port}", "--include-dashboard=false", *common],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        _wait_for(lambda: socket.create_connection(("127.0.0.1", port), timeout=1).close() or True, "the head node")
        nodes.append(subprocess.Popen([ray_cli, "start", f"--address={address}", *common], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        _wait_for(lambda: "0.0/2.0 CPU" in subprocess.run([ray_cli, "status", f"--address={address}"], env=env,
                                                          capture_output=True, text=True).stdout, "the second node")
        yield address
    finally:
        for node in reversed(nodes):
            node.terminate()
        for node in nodes:
            try:
                node.wait(timeout=30)
            except subprocess.TimeoutExpired:
                node.kill()


def _wait_for(ready, what, timeout=60.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            if ready():
                return
        except OSError:
            pass
        time.sleep(1.0)
    raise RuntimeError(f"{what} of the test cluster did not come up in {timeout:.0f} s")


def tiny_study(out, planned_dir, **kw):
    from tpgp.reshelving.study import StudyOptions, run_study

    o = StudyOptions(trials=2, demos=3, relevance_demos=1, demo_counts=(3,), paper_policies=False, tpgmm_states=3,
                     reuse_demos=str(planned_dir), tpgp_options=SMALL, progress=False, out=str(out), **kw)
    return run_study(o, log=lambda *_: None)


@pytest.fixture(scope="module")
def study_alone(tmp_path_factory, planned_dir):
    """The tiny study in this process (jobs=1): its folder and report."""
    out = tmp_path_factory.mktemp("study") / "alone"
    return out, tiny_study(out, planned_dir, jobs=1)


@pytest.mark.slow
def test_study_on_a_two_node_cluster_equals_one_process(tmp_path, planned_dir, study_alone, two_node_cluster):
    import ray

    report = tiny_study(tmp_path / "cluster", planned_dir, jobs=None, address=two_node_cluster)
    assert not ray.is_initialized()
    alone = study_alone[1]["results"]["tpgp-3"]
    got = report["results"]["tpgp-3"]
    assert len(got["trials"]) == 2 and all(t["position_error"] is not None for t in got["trials"])
    assert_same_trials(got["trials"], alone["trials"])
    assert normalised(got["metrics"]) == approx_tree(normalised(alone["metrics"])) and got["success_rate"] == alone["success_rate"]


@pytest.mark.slow
def test_study_resume_runs_only_what_is_missing(tmp_path, planned_dir, study_alone, monkeypatch):
    out, alone = study_alone
    shutil.copytree(out, tmp_path / "study")
    log = tmp_path / "study" / "trials.jsonl"
    lines = log.read_text().splitlines()
    last_trial = max(i for i, line in enumerate(lines) if json.loads(line).get("key", [""])[0] == "tpgp-3")
    log.write_text("\n".join(lines[:last_trial] + lines[last_trial + 1:]) + "\n")
    ran, fitted = [], []
    original = Worker.trial
    monkeypatch.setattr(Worker, "trial", lambda self, *a: ran.append(a[1]) or original(self, *a))
    from tpgp.reshelving import ReshelvingSkill

    fit = ReshelvingSkill.fit.__func__
    monkeypatch.setattr(ReshelvingSkill, "fit", classmethod(lambda cls, *a, **k: fitted.append(k.get("method"))
                                                            or fit(cls, *a, **k)))
    report = tiny_study(tmp_path / "study", planned_dir, jobs=1, resume=True)
    dropped = json.loads(lines[last_trial])["key"][2]
    assert ran == [dropped]
    assert fitted == ["tpgmm"]  # the TPGP skill is the one the resumed study saved
    got, want = report["results"]["tpgp-3"]["trials"], alone["results"]["tpgp-3"]["trials"]
    assert_same_trials(got, want)
    assert [t["wall_time"] for t in got if t["index"] != dropped] == [t["wall_time"] for t in want
                                                                     if t["index"] != dropped]
