"""The reference rollouts of `test_tpgp_reference.py`: a small seeded fit per variant, rolled out in
seeded configurations. `python tests/reference_rollouts.py` writes tests/data/reference_rollouts.npz;
rerun it only when a change of TPGP's behaviour is meant (and say so in the commit)."""

import os

import numpy as np

from skills import tasks

SMALL = {"n_inducing": 16, "iterations": 25, "relevance_inducing": 8, "relevance_iterations": 25}
VARIANTS = {
    "defaults": {},
    "paper": "paper",
    "auto": {"end_rest": 5, "augment_horizon_to_go": 0.4, "relevance_delay": "auto", "transit_bridge": "auto"},
    "bridge": {"transit_bridge": True},
    "position": {"fusion": "position", "local_starts": "frames", "relevance_delay": "auto"},
}
PATH = os.path.join(os.path.dirname(__file__), "data", "reference_rollouts.npz")


def rollouts() -> dict:
    import torch

    from skills import TPGP
    from skills.config import load_preset

    torch.set_num_threads(1)
    demos = tasks.generate("two-frame", 6, seed=3)
    configs = tasks.sample_configurations("two-frame", 3, seed=4)
    out = {}
    for name, options in VARIANTS.items():
        options = load_preset(options) if isinstance(options, str) else options
        skill = TPGP(seed=1, **{**options, **SMALL}).fit(demos)
        for k, res in enumerate(skill.rollout(np.stack([c.start for c in configs]), [c.frames for c in configs])):
            out[f"{name}_{k}_positions"] = res.positions
            out[f"{name}_{k}_relevance"] = res.relevance
    return out


if __name__ == "__main__":
    np.savez(PATH, **rollouts())
    print(f"wrote {PATH}")
