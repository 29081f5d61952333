"""Worker processes for recording and trials (`python -m tpgp.reshelving record|trial ...`)."""

from __future__ import annotations

import json
import os

from tpgp.report import write_json

from .base import ReshelvingError, configuration_seed
from .recording import StoredDemo
from .skill import ReshelvingSkill
from .trial import TrialResult, run_trial

# ------------------------------------------------------------------------------------------ parallel workers
# Recording and execution are independent per configuration, so `--jobs N` spreads them over
# N worker processes (`python -m tpgp.reshelving record|trial ...`). Workers exchange files only
# (npz demos, JSON trial records, the saved skill): no pickle crosses a process boundary.

def _split(indices, jobs: int) -> list:
    groups = [list(indices[j::jobs]) for j in range(jobs)]
    return [g for g in groups if g]


def _run_workers(commands, total: int, desc: str, progress: bool) -> None:
    """Run worker command lines; each prints 'done <i>' per finished item (drives one tqdm bar)."""
    import selectors
    import subprocess
    import sys

    from tqdm import tqdm

    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    procs = [subprocess.Popen([sys.executable, "-m", "tpgp.reshelving", *c], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env) for c in commands]
    sel = selectors.DefaultSelector()
    for p in procs:
        sel.register(p.stdout, selectors.EVENT_READ, p)
    errors: dict = {}
    with tqdm(total=total, desc=desc, disable=not progress, unit="item") as bar:
        open_ = len(procs)
        while open_:
            for key, _ in sel.select():
                line = key.fileobj.readline()
                if not line:
                    sel.unregister(key.fileobj)
                    open_ -= 1
                elif line.startswith("done "):
                    bar.update(1)
    for p, c in zip(procs, commands):
        err = p.stderr.read()
        if p.wait() != 0:
            errors[" ".join(c[:3])] = err.strip().splitlines()[-5:]
    if errors:
        raise ReshelvingError(f"{len(errors)} worker(s) failed: {errors}")


def record_parallel(n: int, seed: int, kind: str, workdir: str, jobs: int, progress: bool = True, desc: str = ""):
    """`record_demonstrations` in `jobs` worker processes; returns `StoredDemo`s in index order."""
    from skills import load_demonstrations

    if n == 0:
        return []
    os.makedirs(workdir, exist_ok=True)
    cmds = [["record", "--kind", kind, "--seed", str(seed), "--indices", ",".join(map(str, g)), "--dir", workdir]
            for g in _split(list(range(n)), jobs)]
    _run_workers(cmds, n, desc or f"recording {kind} demos", progress)
    out = []
    for i in range(n):
        (demo,) = load_demonstrations(os.path.join(workdir, f"{kind}_{i}.npz"))
        with open(os.path.join(workdir, f"{kind}_{i}.json")) as f:
            out.append(StoredDemo(demo, json.load(f)))
    return out


def trials_parallel(skill_path: str, seeds, workdir: str, jobs: int, progress: bool = True, record_path=None,
                    orientation: str | None = None, variance_minimisation: bool | None = None, desc: str = "trials"):
    """`run_trial` for every seed in `jobs` worker processes; returns `TrialResult`s in order."""
    os.makedirs(workdir, exist_ok=True)
    cmds = []
    for g in _split(list(range(len(seeds))), jobs):
        c = ["trial", "--skill", skill_path, "--indices", ",".join(map(str, g)),
             "--seeds", ",".join(str(seeds[k]) for k in g), "--dir", workdir]
        if record_path is not None and 0 in g:
            c += ["--record", record_path]
        if orientation is not None:
            c += ["--orientation", orientation]
        if variance_minimisation is not None:
            c += ["--variance-minimisation", str(int(variance_minimisation))]
        cmds.append(c)
    _run_workers(cmds, len(seeds), desc, progress)
    out = []
    for k in range(len(seeds)):
        with open(os.path.join(workdir, f"trial_{k}.json")) as f:
            out.append(TrialResult(**json.load(f)))
    return out


def _worker_main(argv=None) -> int:
    import argparse

    import torch

    from robot.demonstrator import FRAME_NAMES, Demonstrator
    from robot.scenario import load_scenario, sample_configuration
    from skills import save_demonstrations

    torch.set_num_threads(1)
    p = argparse.ArgumentParser(prog="python -m tpgp.reshelving", description="re-shelving worker process")
    p.add_argument("task", choices=("record", "trial"))
    p.add_argument("--kind", default="demo")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--indices", required=True)
    p.add_argument("--seeds", default=None)
    p.add_argument("--skill", default=None)
    p.add_argument("--record", default=None)
    p.add_argument("--orientation", default=None)
    p.add_argument("--variance-minimisation", type=int, default=None)
    p.add_argument("--dir", required=True)
    a = p.parse_args(argv)
    indices = [int(i) for i in a.indices.split(",")]
    scenario = load_scenario()
    demonstrator = Demonstrator(scenario)
    if a.task == "record":
        for i in indices:
            s = configuration_seed(a.seed, a.kind, i)
            rec = demonstrator.record(sample_configuration(s, scenario), seed=s)
            save_demonstrations(os.path.join(a.dir, f"{a.kind}_{i}.npz"), [rec.demo], frame_names=FRAME_NAMES)
            write_json(os.path.join(a.dir, f"{a.kind}_{i}.json"), rec.summary())
            print(f"done {i}", flush=True)
        return 0
    skill = ReshelvingSkill.load(a.skill)
    changes = {}
    if a.orientation:
        changes["orientation"] = a.orientation
    if a.variance_minimisation is not None:
        changes["variance_minimisation"] = bool(a.variance_minimisation)
    if changes:
        skill = skill.with_settings(**changes)
    seeds = [int(s) for s in a.seeds.split(",")]
    meshcat = None
    for k, s in zip(indices, seeds):
        record = a.record if (k == 0 and a.record) else None
        if record is not None and meshcat is None:
            from robot.visualization import start_meshcat

            meshcat = start_meshcat()
        tr = run_trial(skill, scenario, k, s, demonstrator=demonstrator, meshcat=meshcat if record else None,
                       record_path=record)
        write_json(os.path.join(a.dir, f"trial_{k}.json"), tr.to_dict())
        print(f"done {k}", flush=True)
    return 0
