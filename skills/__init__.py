"""tpgp.skills: learn multi-frame skills from demonstrations and generate them
in new frame configurations. Works on arrays; never imports Drake.

    from skills import Frame, Demonstration, TPGP
    skill = TPGP(seed=0).fit(policy_demos, relevance_demos)
    out = skill.rollout(start, frames)
"""

from importlib import import_module

from .demos import Demonstration, load_demonstrations, save_demonstrations, validate_demonstrations
from .errors import DemonstrationError, FrameError, NumericalTrainingWarning, SkillError, SkillFileError
from .frames import Frame
from .result import RolloutResult

# Heavier pieces (torch, gpytorch) load on first use.
_LAZY = {
    "TPGP": "skills.tpgp",
    "TPGMM": "skills.tpgmm",
    "align_keypoints": "skills.alignment",
    "LocalPolicy": "skills.policy",
    "FrameRelevance": "skills.relevance",
}


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'skills' has no attribute '{name}'")


__all__ = ["Frame", "Demonstration", "RolloutResult", "load_demonstrations", "save_demonstrations",
           "validate_demonstrations", "FrameError", "DemonstrationError", "SkillError", "SkillFileError",
           "NumericalTrainingWarning",
           *_LAZY]
