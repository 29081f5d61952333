"""Recorded demonstrations of the simulated demonstrator, serially or by a pool of workers."""

from __future__ import annotations

import os

from .base import ReshelvingError, configuration_seed

# ------------------------------------------------------------------------------------------ recording
def record_demonstrations(demonstrator, n: int, seed: int, kind: str, *, progress: bool = True, desc: str = ""):
    """`n` recorded demos in the configurations `configuration_seed(seed, kind, i)`."""
    from tqdm import tqdm

    from robot.scenario import sample_configuration

    out = []
    for i in tqdm(range(n), desc=desc or f"recording {kind} demos", disable=not progress, unit="demo"):
        config = sample_configuration(configuration_seed(seed, kind, i), demonstrator.scenario)
        out.append(demonstrator.record(config, seed=configuration_seed(seed, kind, i)))
    return out


def record_policy_and_relevance(pool, n_policy: int, n_relevance: int, seed: int, log, demo_dir: str, *,
                                progress: bool = True, warn=print):
    """(policy demos, relevance demos) as `StoredDemo`s, recorded by `pool` (`parallel.WorkerPool`).

    Each demo is written to `demo_dir` (`<kind>_<i>.npz`) and `log` (`runlog.ResultLog`) as it
    finishes; demos `log` already holds are read back. A demo the demonstrator could not record
    is left out (with a warning); too few left raises `ReshelvingError`.
    """
    from skills import load_demonstrations

    from .parallel import Task, run_tasks

    tasks = [Task(("demos", kind, i, configuration_seed(seed, kind, i)), "record", (kind, seed, i))
             for kind, n in (("demo", n_policy), ("relevance", n_relevance)) for i in range(n)]

    def store(task, result):
        if "npz" not in result:
            return result
        name = f"{task.key[1]}_{task.key[2]}.npz"
        os.makedirs(demo_dir, exist_ok=True)
        tmp = os.path.join(demo_dir, f".{name}.part")
        with open(tmp, "wb") as f:
            f.write(result["npz"])
        os.replace(tmp, os.path.join(demo_dir, name))
        return {"file": name, "summary": result["summary"]}

    records = run_tasks(pool, tasks, log, failed=lambda task, reason: {"failure_reason": reason}, store=store,
                        desc="recording demos", progress=progress, unit="demo")
    out: dict = {"demo": [], "relevance": []}
    for task, record in zip(tasks, records):
        kind, i = task.key[1], task.key[2]
        if record.get("failure_reason"):
            warn(f"{kind} demo {i} (configuration {task.key[3]}) left out: {record['failure_reason']}")
            continue
        path = os.path.join(demo_dir, record["file"])
        if not os.path.exists(path):
            raise ReshelvingError(f"--resume: {log.path} lists {path}, which is gone; run without --resume")
        (demo,) = load_demonstrations(path)
        out[kind].append(StoredDemo(demo, record["summary"]))
    if len(out["demo"]) < min(2, n_policy) or len(out["relevance"]) < min(1, n_relevance):
        raise ReshelvingError(f"only {len(out['demo'])} of {n_policy} policy and {len(out['relevance'])} of "
                              f"{n_relevance} relevance demos could be recorded; TPGP needs at least 2 and 1")
    return out["demo"], out["relevance"]


class StoredDemo:
    """A recorded demo read back from its file: the demo, its summary, its attempts."""

    def __init__(self, demo, summary: dict):
        self.demo = demo
        self._summary = summary
        self.attempts = int(summary.get("attempts", 1))

    def summary(self) -> dict:
        return self._summary


def demonstrations_from_files(demos_file: str, relevance_file: str | None = None, n_relevance: int = 3):
    """(policy demos, relevance demos) as `StoredDemo`s read from demonstration sets (e.g. `tpgp teach`'s).

    With `relevance_file` the policies learn from every demo of `demos_file` and the relevance GP
    from those of `relevance_file`; without it, the last `n_relevance` demos of `demos_file` train
    the relevance GP and the others the policies. Each demo needs the frames [base, carton, goal],
    the extras orientation and gripper_command, and one sample period throughout.
    """
    from skills import load_demonstrations

    from .base import FRAME_CHOICES

    def read(path, flag):
        demos, names = load_demonstrations(path, return_names=True)
        if names is not None and tuple(names) != FRAME_CHOICES:
            raise ReshelvingError(f"{flag} {path}: its frames are {list(names)}; re-shelving demos record "
                                  f"{list(FRAME_CHOICES)} (tpgp teach and tpgp reshelve write such files)")
        for i, demo in enumerate(demos):
            if demo.dt is None:
                raise ReshelvingError(f"{flag} {path}: demo {i} has no sample period (dt_{i}); record it at a fixed rate")
        return [StoredDemo(d, {"file": os.path.abspath(path), "index": i}) for i, d in enumerate(demos)]

    policy = read(demos_file, "--demos-file")
    if relevance_file is not None:
        relevance = read(relevance_file, "--relevance-demos-file")
    else:
        if not 1 <= n_relevance <= len(policy) - 2:
            raise ReshelvingError(f"--demos-file {demos_file} holds {len(policy)} demos; its last --relevance-demos "
                                  f"{n_relevance} would leave the policies {len(policy) - n_relevance}, and TPGP needs "
                                  "at least 2 for them and 1 for the relevance: teach more, pass another "
                                  "--relevance-demos or a --relevance-demos-file")
        policy, relevance = policy[:-n_relevance], policy[-n_relevance:]
    if len(policy) < 2:
        raise ReshelvingError(f"--demos-file {demos_file} holds {len(policy)} demo(s); TPGP's local policies need at "
                              "least 2")
    periods = {round(r.demo.dt, 9) for r in policy + relevance}
    if len(periods) > 1:
        raise ReshelvingError(f"the demos were recorded at different rates (periods {sorted(periods)} s); "
                              "train on demos of one rate")
    return policy, relevance
