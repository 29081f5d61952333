"""The 3-D re-shelving task as a family of the evaluation suite (`skills.suite`).

A problem is the demonstration set `tpgp reshelve` records (10 policy + 3 relevance demos from the
simulated demonstrator, frames [base, carton, goal] from the AprilTags), scored offline as the
paper's Table VI is: each method's rollout from the robot's home pose in fresh trial
configurations (their true frames) against the demonstrator's planned path there (metres), and
the grasp and place points the demos define. Recorded demos and cases are cached in
``$TPGP_CACHE_DIR/suite`` (or the user cache), so a second run records nothing.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from skills.benchmark import Case
from skills.families import Problem


def _cache_dir() -> str:
    import platformdirs

    path = os.path.join(os.environ.get("TPGP_CACHE_DIR") or platformdirs.user_cache_dir("tpgp"), "suite")
    os.makedirs(path, exist_ok=True)
    return path


@dataclass(frozen=True)
class ReshelveFamily:
    name: str = "reshelve"
    description: str = "the 3-D re-shelving demos of the simulated demonstrator (10 + 3), scored offline"
    n_policy: int = 10
    n_relevance: int = 3
    goal_tolerance: float = 0.02   # m
    validation_seeds: tuple = (7,)
    test_seeds: tuple = (0,)
    validation_cases: int = 10
    test_cases: int = 20
    kind: str = "recorded (simulated, 3-D)"

    def problems(self, stage: str, quick: bool = False) -> list[Problem]:
        from skills.families import _stage

        seeds, n_cases = _stage(self, stage)
        n_pol, n_rel = (3, 1) if quick else (self.n_policy, self.n_relevance)
        n_cases = 2 if quick else n_cases
        return [self._problem(seed, n_pol, n_rel, n_cases) for seed in seeds[:1 if quick else None]]

    def _problem(self, seed, n_pol, n_rel, n_cases) -> Problem:
        from skills import load_demonstrations, save_demonstrations
        from tpgp.reshelving import FRAME_CHOICES, training_demonstrations

        path = os.path.join(_cache_dir(), f"reshelve_{seed}_{n_pol}_{n_rel}_{n_cases}")
        if not os.path.exists(path + "_cases.npz"):
            demos, cases = _record(seed, n_pol, n_rel, n_cases)
            save_demonstrations(path + "_demos.npz", demos, frame_names=FRAME_CHOICES)
            arrays = {}
            for k, c in enumerate(cases):
                arrays.update({f"start_{k}": c.start, f"reference_{k}": c.reference, f"goals_{k}": c.goals,
                               f"origins_{k}": np.stack([f.origin for f in c.frames]),
                               f"rotations_{k}": np.stack([f.rotation for f in c.frames])})
            np.savez(path + "_cases.npz", **arrays)
        demos = training_demonstrations(load_demonstrations(path + "_demos.npz"), FRAME_CHOICES)
        from skills import Frame

        cases = []
        with np.load(path + "_cases.npz", allow_pickle=False) as z:
            for k in range(n_cases):
                frames = [Frame(o, R) for o, R in zip(z[f"origins_{k}"], z[f"rotations_{k}"])]
                cases.append(Case(z[f"start_{k}"], frames, z[f"reference_{k}"], z[f"goals_{k}"]))
        return Problem(demos, n_rel, cases, name=f"reshelve seed {seed}")


def _record(seed, n_pol, n_rel, n_cases):
    """Recorded demos (policy then relevance) and the trial cases of run `seed`."""
    from robot.demonstrator import Demonstrator, home_tcp_pose
    from robot.scenario import configuration_frames, load_scenario, sample_configuration
    from tpgp.reshelving import configuration_seed, demo_goals_local, goals_global, record_demonstrations

    scenario = load_scenario()
    demonstrator = Demonstrator(scenario)
    recorded = (record_demonstrations(demonstrator, n_pol, seed, "demo", desc="recording re-shelving demos")
                + record_demonstrations(demonstrator, n_rel, seed, "relevance", desc="recording relevance demos"))
    demos = [r.demo for r in recorded]
    goals_local = demo_goals_local(demos[:n_pol], ("base", "carton", "goal"))
    p0, q0 = home_tcp_pose(scenario)
    cases = []
    for k in range(n_cases):
        cfg = sample_configuration(configuration_seed(seed, "trial", k), scenario)
        frames = configuration_frames(scenario, cfg)
        expert = demonstrator.expert_positions(cfg, p0, q0, frames=frames)
        cases.append(Case(np.asarray(p0, float), list(frames), expert, goals_global(goals_local, frames)))
    return demos, cases


def register() -> None:
    """Adds the family to `skills.families.FAMILIES` (it needs Drake, which `skills` never imports)."""
    from skills.families import FAMILIES

    FAMILIES.setdefault("reshelve", ReshelveFamily())
