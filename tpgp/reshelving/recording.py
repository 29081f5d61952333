"""Recorded demonstrations of the simulated demonstrator, serially or in worker processes."""

from __future__ import annotations

from .base import configuration_seed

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


def record_policy_and_relevance(demonstrator, n_policy: int, n_relevance: int, seed: int, *, jobs: int = 1,
                                workdir: str | None = None, progress: bool = True):
    """(policy demos, relevance demos) recorded serially, or by `jobs` worker processes in `workdir`."""
    if jobs > 1:
        from .workers import record_parallel

        return (record_parallel(n_policy, seed, "demo", workdir, jobs, progress, "recording policy demos"),
                record_parallel(n_relevance, seed, "relevance", workdir, jobs, progress, "recording relevance demos"))
    return (record_demonstrations(demonstrator, n_policy, seed, "demo", progress=progress,
                                  desc="recording policy demos"),
            record_demonstrations(demonstrator, n_relevance, seed, "relevance", progress=progress,
                                  desc="recording relevance demos"))

class StoredDemo:
    """A recorded demo read back from a worker's files: the demo, its summary, its attempts."""

    def __init__(self, demo, summary: dict):
        self.demo = demo
        self._summary = summary
        self.attempts = int(summary.get("attempts", 1))

    def summary(self) -> dict:
        return self._summary
