"""TPGP's settings: the stage configs composed into one `TPGPConfig`, their flat names (what
`TPGP(**options)`, presets and skill files use) and the checks of their values."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from .augmentation import AugmentationConfig
from .errors import SkillError
from .policy import PolicyConfig
from .relevance import RelevanceConfig
from .rollout import FUSIONS, RolloutConfig

LOCAL_STARTS = ("start", "frames")


@dataclass(frozen=True)
class TPGPConfig:
    """Every setting of a TPGP, by stage. `TPGP` takes them flat (``TPGP(n_inducing=64,
    augment_copies=0)``: see `FLAT`)."""

    seed: int = 0
    keypoint_tolerance: float = 0.0     # alignment (eq. 3): near-tie tolerance of the closest point, a
    #                                     fraction of each frame's spread (0: the paper's argmin)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    augmentation: AugmentationConfig = field(default_factory=AugmentationConfig)
    relevance: RelevanceConfig = field(default_factory=RelevanceConfig)
    relevance_folds: int = 5            # folds of the cross-fitted relevance of ``fit(demos)`` (at most one per demo)
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    progress: bool = False              # tqdm progress bars while training

    def __getattr__(self, name):
        # the flat names read through, e.g. ``config.fusion`` is ``config.rollout.fusion``
        if name in FLAT and FLAT[name][0]:
            stage, attr = FLAT[name]
            return getattr(object.__getattribute__(self, stage), attr)
        raise AttributeError(f"'TPGPConfig' object has no attribute '{name}'")

    def flat(self) -> dict:
        """The settings by their flat names (what `TPGP(**...)`, presets and skill files use)."""
        return {name: getattr(getattr(self, stage), attr) if stage else getattr(self, attr)
                for name, (stage, attr) in FLAT.items()}


def _flat_names() -> dict:
    names = {"seed": (None, "seed"), "keypoint_tolerance": (None, "keypoint_tolerance"),
             "relevance_folds": (None, "relevance_folds"), "progress": (None, "progress")}
    for f in fields(PolicyConfig):
        names[f.name] = ("policy", f.name)
    for f in fields(AugmentationConfig):
        names[f.name if f.name == "end_rest" else f"augment_{f.name}"] = ("augmentation", f.name)
    for f in fields(RelevanceConfig):
        names[f"relevance_{f.name.replace('n_inducing', 'inducing')}"] = ("relevance", f.name)
    for f in fields(RolloutConfig):
        names[f.name] = ("rollout", f.name)
    return names


#: flat option name -> (stage, field): ``relevance_inducing`` is ``relevance.n_inducing``
FLAT = _flat_names()


def make_config(**options) -> TPGPConfig:
    """A `TPGPConfig` from flat option names, each checked (a `SkillError` says what to pass)."""
    unknown = set(options) - set(FLAT)
    if unknown:
        raise SkillError(f"unknown TPGP option(s) {sorted(map(str, unknown))}; known: {sorted(FLAT)}")
    staged: dict = {}
    top = {}
    for name, value in options.items():
        stage, attr = FLAT[name]
        if stage:
            staged.setdefault(stage, {})[attr] = value
        else:
            top[attr] = value
    base = TPGPConfig()
    c = replace(base, **top, **{s: replace(getattr(base, s), **v) for s, v in staged.items()})
    return _checked(c)


def _real(value) -> float:
    """`value` as a float if it is a real number (not a bool, str or complex) that fits one, else NaN."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return math.nan
    try:
        return float(value)
    except OverflowError:
        return math.nan


#: whole-number options: flat name -> (least value, the message's advice)
WHOLE = {
    "seed": (0, "pass a whole number in [0, 2**62]"),
    "n_inducing": (2, "use at least 2 inducing points"),
    "iterations": (0, "pass a whole number of Adam steps >= 0"),
    "batch_size": (1, "pass a whole number of states >= 1"),
    "relevance_inducing": (2, "use at least 2 inducing points"),
    "relevance_iterations": (0, "pass a whole number of Adam steps >= 0"),
    "relevance_samples": (1, "pass a whole number of Monte-Carlo draws >= 1"),
    "relevance_folds": (2, "cross-fitting needs at least 2 folds"),
    "augment_copies": (0, "pass a whole number of copies >= 0 (0: the paper's data)"),
    "augment_horizon": (1, "pass a whole number of samples >= 1"),
    "augment_horizon_far": (1, "pass a whole number of samples >= augment_horizon"),
    "end_rest": (0, "pass a whole number of samples >= 0 (0: the paper's policies, which see no state at rest)"),
}
MAX_WHOLE = 2**62
#: real options: flat name -> (least value, whether the least value itself is refused, greatest value, advice)
REAL = {
    "keypoint_tolerance": (0.0, False, None, "pass a finite fraction >= 0"),
    "lr": (0.0, True, None, "pass a finite learning rate > 0"),
    "min_lengthscale": (0.0, False, None, "pass a finite lengthscale >= 0"),
    "relevance_lr": (0.0, True, None, "pass a finite learning rate > 0"),
    "relevance_min_lengthscale": (0.0, False, None, "pass a finite lengthscale >= 0"),
    "relevance_outlier_weight": (0.0, False, math.nextafter(1.0, 0.0), "pass a value in [0, 1)"),
    "relevance_entropy_weight": (0.0, False, None, "pass a finite weight >= 0"),
    "augment_std": (0.0, False, None, "pass a finite fraction >= 0"),
    "augment_far_distance": (0.0, True, None, "pass a finite fraction > 0"),
    "augment_horizon_to_go": (0.0, False, None, "pass a finite fraction >= 0 of the samples a demo still needs to "
                                                "reach its closest approach to the frame's origin (0 turns the cap off)"),
    "beta": (0.0, False, None, "pass a non-negative gain"),
    "risk_variance_floor": (0.0, False, math.nextafter(1.0, 0.0),
                            "pass a fraction in [0, 1) (the latent variance never exceeds the prior; "
                            "variance_minimisation=False turns the term off)"),
    "gradient_floor": (0.0, False, None, "pass a finite fraction >= 0"),
    "max_steps_factor": (0.0, True, 1000.0, "pass a finite factor in (0, 1000]"),
}
#: True/False options
FLAGS = ("progress", "variance_minimisation", "relevance_learn_mismatch", "relevance_evidence_init")


def _checked(c: TPGPConfig) -> TPGPConfig:
    """`c` with every value checked and made a plain Python value (so a skill saves as JSON): a
    `SkillError` names the first bad option and says what to pass."""
    flat = c.flat()
    values = {}
    for name, (low, hint) in WHOLE.items():
        v = flat[name]
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or not low <= v <= MAX_WHOLE:
            raise SkillError(f"{name} = {v!r}; {hint}")
        values[name] = int(v)
    if values["augment_horizon_far"] < values["augment_horizon"]:
        raise SkillError(f"augment_horizon_far = {values['augment_horizon_far']} is below augment_horizon = "
                         f"{values['augment_horizon']}; pass 1 <= augment_horizon <= augment_horizon_far")
    for name, (low, open_low, high, hint) in REAL.items():
        v = _real(flat[name])
        if not (math.isfinite(v) and (v > low if open_low else v >= low) and (high is None or v <= high)):
            raise SkillError(f"{name} = {flat[name]!r}; {hint}")
        values[name] = v
    for name in FLAGS:
        v = flat[name]
        if not isinstance(v, (bool, np.bool_)):
            raise SkillError(f"{name} = {v!r}; pass True or False")
        values[name] = bool(v)
    fusion, local_starts = flat["fusion"], flat["local_starts"]
    if not isinstance(fusion, str) or fusion not in FUSIONS:
        raise SkillError(f"fusion = {fusion!r}; choose 'step' (the paper's eq. 13) or 'position'")
    if not isinstance(local_starts, str) or local_starts not in LOCAL_STARTS:
        raise SkillError(f"local_starts = {local_starts!r}; choose one of {LOCAL_STARTS}")
    if local_starts != "start" and fusion != "position":
        raise SkillError(f"local_starts = {local_starts!r} needs fusion='position' (the step fusion has one "
                         "rollout, from the start)")
    values["fusion"], values["local_starts"] = str(fusion), str(local_starts)
    delay = flat["relevance_delay"]
    delay = "auto" if isinstance(delay, str) and delay == "auto" else _real(delay)
    if delay != "auto" and not (math.isfinite(delay) and abs(delay) <= 0.5):
        raise SkillError(f"relevance_delay = {flat['relevance_delay']!r}; pass a delay in [-0.5, 0.5] of progress "
                         "(0: the relevance as trained) or 'auto' (chosen by rollouts on held-out demos)")
    values["relevance_delay"] = delay
    window = flat["relevance_window"]
    window = "auto" if isinstance(window, str) and window == "auto" else _real(window)
    if window != "auto" and not (math.isfinite(window) and 0.0 <= window <= 0.5):
        raise SkillError(f"relevance_window = {flat['relevance_window']!r}; pass a share of progress in [0, 0.5] "
                         "(0: single steps, the paper's eq. 12) or 'auto' (chosen by rollouts on held-out demos)")
    if window not in (0.0, RelevanceConfig().window) and fusion != "step":   # the default is the step fusion's
        raise SkillError(f"relevance_window = {flat['relevance_window']!r} needs fusion='step' (the position "
                         "fusion's relevance compares positions, not steps); leave relevance_window out")
    values["relevance_window"] = window
    bridge = flat["transit_bridge"]
    if isinstance(bridge, str) and bridge == "auto":
        bridge = "auto"
    elif isinstance(bridge, (bool, np.bool_)):
        bridge = bool(bridge)
    else:
        raise SkillError(f"transit_bridge = {flat['transit_bridge']!r}; pass True, False or 'auto' (chosen by "
                         "rollouts on held-out demos)")
    if bridge is True and fusion != "step":
        raise SkillError("transit_bridge=True needs fusion='step' (it replaces the fused steps between keypoints; "
                         "the position fusion blends whole local rollouts)")
    values["transit_bridge"] = bridge
    return _from_flat(values)


def _from_flat(values: dict) -> TPGPConfig:
    """A `TPGPConfig` from every flat option's (checked) value."""
    top, staged = {}, {}
    for name, value in values.items():
        stage, attr = FLAT[name]
        (staged.setdefault(stage, {}) if stage else top)[attr] = value
    base = TPGPConfig()
    return replace(base, **top, **{s: replace(getattr(base, s), **v) for s, v in staged.items()})
