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
    relevance_folds: int = 3            # folds of the cross-fitted relevance of ``fit(demos)``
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
        raise SkillError(f"unknown TPGP option(s) {sorted(unknown)}; known: {sorted(FLAT)}")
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
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return math.nan
    try:
        return float(value)
    except OverflowError:
        return math.nan


def _whole(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, np.integer))


def _checked(c: TPGPConfig) -> TPGPConfig:
    """`c` with its values checked and NumPy scalars made plain numbers (so a skill saves as JSON)."""
    a, r, ro = c.augmentation, c.relevance, c.rollout
    if ro.fusion not in FUSIONS:
        raise SkillError(f"fusion = {ro.fusion!r}; choose 'step' (the paper's eq. 13) or 'position'")
    if ro.local_starts not in LOCAL_STARTS:
        raise SkillError(f"local_starts = {ro.local_starts!r}; choose one of {LOCAL_STARTS}")
    if ro.local_starts != "start" and ro.fusion != "position":
        raise SkillError(f"local_starts = {ro.local_starts!r} needs fusion='position' (the step fusion has one "
                         "rollout, from the start)")
    tol = _real(c.keypoint_tolerance)
    if not (math.isfinite(tol) and tol >= 0):
        raise SkillError(f"keypoint_tolerance = {c.keypoint_tolerance!r}; pass a finite fraction >= 0")
    if not 0.0 <= _real(r.outlier_weight) < 1.0:
        raise SkillError(f"relevance_outlier_weight = {r.outlier_weight}; pass a value in [0, 1)")
    if not _whole(c.relevance_folds) or c.relevance_folds < 2:
        raise SkillError(f"relevance_folds = {c.relevance_folds}; cross-fitting needs at least 2 folds")
    floor = _real(ro.risk_variance_floor)
    if not (math.isfinite(floor) and 0.0 <= floor < 1.0):
        raise SkillError(f"risk_variance_floor = {ro.risk_variance_floor}; pass a fraction in [0, 1) (the latent "
                         "variance never exceeds the prior; variance_minimisation=False turns the term off)")
    beta = _real(ro.beta)
    if not (math.isfinite(beta) and beta >= 0):
        raise SkillError(f"beta = {ro.beta}; pass a non-negative gain")
    if not _whole(a.end_rest) or a.end_rest < 0:
        raise SkillError(f"end_rest = {a.end_rest!r}; pass a whole number of samples >= 0 (0: the paper's "
                         "policies, which see no state at rest)")
    if (a.copies < 0 or a.std < 0 or a.horizon < 1 or a.horizon_far < a.horizon or a.far_distance <= 0):
        raise SkillError("augmentation needs augment_copies >= 0, augment_std >= 0, "
                         "1 <= augment_horizon <= augment_horizon_far and augment_far_distance > 0")
    to_go = _real(a.horizon_to_go)
    if not (math.isfinite(to_go) and to_go >= 0):
        raise SkillError(f"augment_horizon_to_go = {a.horizon_to_go!r}; pass a finite fraction >= 0 of the samples a "
                         "demo still needs to reach its closest approach to the frame's origin (0 turns the cap off)")
    delay = "auto" if isinstance(ro.relevance_delay, str) and ro.relevance_delay == "auto" else _real(ro.relevance_delay)
    if delay != "auto" and not (math.isfinite(delay) and abs(delay) <= 0.5):
        raise SkillError(f"relevance_delay = {ro.relevance_delay!r}; pass a delay in [-0.5, 0.5] of progress "
                         "(0: the relevance as trained) or 'auto' (chosen by rollouts on held-out demos)")
    bridge = "auto" if isinstance(ro.transit_bridge, str) and ro.transit_bridge == "auto" else ro.transit_bridge
    if not isinstance(bridge, (bool, np.bool_)) and bridge != "auto":
        raise SkillError(f"transit_bridge = {ro.transit_bridge!r}; pass True, False or 'auto' (chosen by rollouts "
                         "on held-out demos)")
    if bridge is True and ro.fusion != "step":
        raise SkillError("transit_bridge=True needs fusion='step' (it replaces the fused steps between keypoints; "
                         "the position fusion blends whole local rollouts)")
    return replace(c, seed=int(c.seed), keypoint_tolerance=tol, relevance_folds=int(c.relevance_folds),
                   augmentation=replace(a, end_rest=int(a.end_rest), horizon_to_go=to_go),
                   rollout=replace(ro, variance_minimisation=bool(ro.variance_minimisation), beta=beta,
                                   risk_variance_floor=floor, relevance_delay=delay,
                                   transit_bridge=bridge if bridge == "auto" else bool(bridge)))
