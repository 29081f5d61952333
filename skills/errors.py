"""Typed errors of the skill library. Each message says what is wrong and what to do."""


class SkillError(ValueError):
    """Base class of every error the skill library raises for bad input."""


class FrameError(SkillError):
    """A reference frame is malformed (wrong shape, not a rotation, non-finite)."""


class DemonstrationError(SkillError):
    """A demonstration or a demonstration set cannot be learned from as given."""


class SkillFileError(SkillError):
    """A saved skill or demonstration file is missing, corrupt or of another version."""


class NumericalTrainingWarning(UserWarning):
    """A training failed numerically and was redone in higher precision (a warning, not an
    error: the result is valid, only slower to get)."""
