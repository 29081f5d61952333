"""Task-Parameterised Gaussian Processes (TPGP), Sec. III of the paper.

    skill = TPGP(seed=0).fit(policy_demos, relevance_demos)
    skill = TPGP(seed=0).fit(demos)                    # relevance cross-fitted over the demos
    out = skill.rollout(start, frames)                 # one RolloutResult
    outs = skill.rollout(starts, frame_lists)          # (B, d), B lists -> list of B results
    skill.save("skill.pt"); skill = TPGP.load("skill.pt")

Pipeline: keypoint alignment (eq. 3-5) -> one local GP policy per frame on
``[xi_local, phi] -> [Delta xi_local, Delta phi]`` (eq. 6-10), with corrective
data augmentation for input coverage -> the frame relevance GP over phi trained
on held-out demos (eq. 11-15) -> rollout that sums the frames' predictions
transformed to the global frame, weighted by relevance, with the variance
minimisation term added to each frame's step. With ``TPGP(fusion="position")``
each frame's policy is rolled out on its own instead and the relevance blends
those local rollouts' positions (see `TPGP`). With ``TPGP(transit_bridge=True)``
the stretches between keypoints follow cubic curves to end states learned in
the next keypoint's frame (`skills.transit`).
"""

from __future__ import annotations

import copy
import json
import math
import os
from dataclasses import asdict, dataclass, replace

import numpy as np
import torch

from .alignment import align_keypoints
from .demos import Demonstration, validate_demonstrations
from .errors import DemonstrationError, SkillError, SkillFileError
from .frames import Frame, check_frame_list
from .metrics import frechet_distance
from .policy import DTYPE, LocalPolicy, PolicyPosterior, corrective_augmentation, matern52_from_sq_dist_, transitions
from .relevance import FrameRelevance, relevance_weights
from .result import RolloutResult
from .transit import TransitBridge, hermite, learn_bridges

FORMAT = "tpgp.skill"
FUSIONS = ("step", "position", "precision")  # TPGPConfig.fusion: eq. 13, local rollouts blended, eq. 13 x precision
LOCAL_STARTS = ("start", "frames")  # TPGPConfig.local_starts: where position fusion's local rollouts begin
FORMAT_VERSION = 1
# `TPGPConfig.transit_inertia`: the filter is on between consecutive keypoints, from this much progress after
# one to this much before the next, with smoothstep ramps of this width (chosen with it; see the option)
TRANSIT_OPEN_AFTER, TRANSIT_CLOSE_BEFORE, TRANSIT_RAMP = 0.03, 0.08, 0.02
# TPGPConfig.relevance_delay="auto": the delays (fractions of progress) tried on held-out demos
RELEVANCE_DELAYS = tuple(round(float(v), 2) for v in np.arange(-0.04, 0.2001, 0.02))


def _json_scalar(value):
    """A NumPy scalar as the plain Python number JSON can hold (`json.dumps` default)."""
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


@dataclass
class TPGPConfig:
    seed: int = 0
    variance_minimisation: bool = True
    beta: float = 2.0
    keypoint_tolerance: float = 0.0
    n_inducing: int = 128
    iterations: int = 200
    lr: float = 0.03
    batch_size: int = 512
    min_lengthscale: float = 0.05
    augment_copies: int = 2
    augment_std: float = 0.25
    augment_horizon: int = 2
    augment_horizon_far: int = 25
    augment_far_distance: float = 0.5
    augment_horizon_to_go: float = 0.0
    augment_label: str = "velocity"
    end_rest: int = 0
    relevance_inducing: int = 24
    relevance_iterations: int = 150
    relevance_lr: float = 0.08
    relevance_min_lengthscale: float = 0.06
    relevance_entropy_weight: float = 0.5
    relevance_outlier_weight: float = 0.3
    relevance_folds: int = 3
    relevance_delay: float | str = 0.0
    transit_inertia: float = 0.0
    transit_bridge: bool | str = False
    gradient_floor: float = 0.05
    risk_variance_floor: float = 0.3
    gradient: str = "analytic"
    max_steps_factor: float = 3.0
    fusion: str = "step"
    local_starts: str = "start"
    progress: bool = False


class TPGP:
    """A multi-frame skill learned from demonstrations (Sec. III).

    Args:
        seed: seeds everything random in training.
        variance_minimisation: add the variance minimisation term (Sec. III-C);
            False gives the paper's ablation.
        beta: gain of the variance minimisation term (2: calibrated, see Sec. III-C).
        keypoint_tolerance: near-tie tolerance of the alignment's closest points
            (eq. 3), a fraction of each frame's spread; 0 is the paper's argmin
            (`skills.alignment.closest_point_progress`).
        n_inducing, iterations, lr, batch_size, min_lengthscale: local policy GPs.
        augment_copies, augment_std, augment_horizon, augment_horizon_far,
            augment_far_distance: corrective augmentation (`corrective_augmentation`),
            `augment_std` as a fraction of each frame's spread of local positions
            (0 copies turns it off). The correction horizon grows from
            `augment_horizon` samples at the frame's origin to
            `augment_horizon_far` at `augment_far_distance` x spread and beyond:
            hard correction where the frame's demos converge (the goal), mostly
            the demos' own velocity far away (the path's shape). `augment_horizon`
            5 (10 before 2026-12-17) brought three_frame rollouts through the
            intermediate goals without leaning on the risk term's pull (see
            `risk_variance_floor`). 2 (5 before the fourth session of
            2026-12-17) passes the first goals 2-4x closer for ~2.5 % more Frechet
            distance. Validation configurations (``seed + 20000``, seeds 3-5, 100
            each; 15 demos, relevance cross-fitted), mean Frechet with 2 / 5:
            three_frame 0.819 / 0.794, two_frame 0.602 / 0.596; mean goal distances
            three_frame 0.003-0.043 / 0.025-0.078, two_frame 0.005-0.027 /
            0.006-0.028. demo2d's 10 + 5 split (seeds 0-2): 0.644 / 0.622, goals
            0.009 / 0.021 against 0.016 / 0.033 on seed 0. Far horizons of 20, 15
            and 10 with 2 trade the tasks against each other (three_frame 0.793,
            0.767, 0.80; two_frame 0.601, 0.620, 0.695; demo2d 0.666 with 20).
        augment_horizon_to_go: beyond the paper, caps the correction horizon of a
            state k samples before its demo's closest approach to the frame's
            origin at max(augment_horizon, f k) (`correction_horizons`; 0, the
            default, no cap). Rollouts arrive off a frame's approach line in new
            configurations; with the distance rule alone the pull back is too
            slow there and they meet the line only at the origin, cutting the
            corner the demos turn onto it. `tpgp bench2d` uses 0.4
            (`--tpgp-horizon-to-go`; validation figures there): mean Frechet on
            validation configurations with 0.5, two_frame 0.586 against 0.610,
            three_frame 0.749 against 0.842 (seeds 3-6, lower on every seed); 0.2
            makes three_frame rollouts fail (1.33 / 1.78 on seeds 3 / 4). With
            ``relevance_delay="auto"`` 0.4 gave 0.444 / 0.682 against 0.467 / 0.703
            with 0.5 (lower on 7 of the 8 seeds and tasks).
        augment_label: "velocity" (the default: the demo's own step plus the
            correction, which keeps sharp turns such as a grasp's descent and
            lift, and the demos' speed along the path) or "horizon" (move to the
            demo's point `horizon` samples ahead). On `two_frame` validation
            configurations (10 + 5 demos, seeds 3-8, 100 configurations each) the
            mean Frechet distance was 0.650 with "velocity" and 0.687 with
            "horizon" (4 of 6 seeds lower).
        end_rest: beyond the paper, each demo's last state (phi = 1) is added this
            many times to every frame's policy data with a zero step (in position
            and in phi; 0, the default, is the paper's data). A person ends a
            demonstration at rest, but the transitions (eq. 6) never show a state
            whose step is zero, so the policies keep moving at phi = 1 and a
            rollout stops wherever the phase runs out: ~0.02 short of the last goal
            on three_frame, the same offset in every configuration. With rest
            samples the frame in which the demos end learns to stop there, and the
            phase slows at its end in every frame (the zeros also lower the phase
            output's mean, by ~3 % at 20), so the rollouts decelerate into the demos'
            end. `tpgp bench2d` uses 20 (`--tpgp-end-rest`; validation figures
            there): test last-goal distance three_frame 0.0075 against 0.0244,
            two_frame 0.0021 against 0.0033, mean Frechet 0.975 against 0.968 and
            0.479 against 0.482. It is not the default because the rest samples
            make the policies stop abruptly: on `tpgp bench-pbdlib`'s reach_target
            splits (position fusion, 5-7 demos) they brought two inducing points of
            one fold's phase output 0.006 lengthscales together, so that fold's
            float32 training failed its Cholesky (gpytorch's NotPSDError; such a
            training is now redone in float64, see `LocalPolicy.fit_many`), and
            seeds 0 and 1 gave median Frechet 8.75 / 9.81 against 8.64 / 9.88.
        relevance_inducing, relevance_iterations, relevance_lr,
            relevance_min_lengthscale, relevance_entropy_weight: the frame
            relevance GP (`FrameRelevance`).
        relevance_outlier_weight: beyond the paper, the weight of a broad density
            mixed into each step's likelihood when the relevance is trained
            (`FrameRelevance`; 0 is the paper's eq. 15), so a step no frame
            predicts, such as a demo that ends off the goal, cannot swing the
            weights. 0.3 (the default since 2026-12-18, session 19; 0 before) was
            chosen on `tpgp bench2d`'s tasks: on its seed-2 three_frame demos the
            weights without it crossed from frame 1 to frame 2 at frame 1's
            keypoint, and test rollouts stalled ~0.3 short of frame 1's origin,
            where the two frames' steps cancel (first-goal distance 0.129 against
            0.013, Frechet 1.261 against 1.106); on validation configurations (15
            demos, bench2d's settings, seeds 3-9) two_frame stayed within 0.009 and
            three_frame was never higher (0.555 against 0.606 on seed 7). `tpgp
            bench-pbdlib` names 0.2 (chosen on its reach_target splits before this
            default existed) and the re-shelving skill 0, the setting of its study.
        relevance_folds: folds of the cross-fitted relevance, used by
            ``fit(demos)`` without relevance demos (see `fit`). On pbdlib's
            reach_target set (5-7 demos per split, the seed-1 splits of
            `tpgp bench-pbdlib`) 3 folds gave median Frechet 12.51 / FDE 2.17
            against 12.46 / 2.51 with one held-out relevance demo. On the 2-D
            tasks' validation configurations (15 demos, seeds 3-5, with
            `augment_horizon` 5) against the 10 + 5 split: three_frame mean Frechet 0.795 against 0.902, all goals
            100 % against 96-99 %; two_frame 0.593 against 0.608. It costs 4x the
            training time (about 90-140 s on one thread for 15 demos).
        relevance_delay: beyond the paper, delays the learned relevance by this much
            progress: the rollouts use alpha(clip(phi - delay, 0, 1)) (0, the default,
            is the relevance as trained; a value in [-0.5, 0.5]). "auto" tries each of
            `RELEVANCE_DELAYS` (-0.04 to 0.2 in steps of 0.02) and keeps the one whose
            rollouts come closest (mean discrete Frechet distance) to demos the rolling-out
            policies did not see: the relevance demos under this skill's policies, or with
            cross-fitting each fold's held-out demos under that fold's policies (ties go to
            the smallest delay in magnitude; the rollouts take the variance minimisation term
            whatever `variance_minimisation` says; ``relevance_delay_scores`` keeps every delay's
            score, and is saved with the skill). Eq. 15
            judges each frame on one-step predictions of recorded states; a rollout's state
            is its own, and on the 2-D tasks the held-out rollouts come closer to their demos
            when the next frame takes over later than eq. 15 puts it (never earlier: negative
            delays scored worse on every seed tried). On two_frame (seed 0) the trained
            handover lies at phi 0.62, after the demos end their straight departure from frame
            1 (median 0.58) and on the curve into the transit, whose first heading is still
            frame 1's axis; "auto" moves it to 0.64. `tpgp bench2d` uses "auto" (`--tpgp-relevance-delay`):
            validation configurations (15 demos, `end_rest` 20, `augment_horizon_to_go` 0.5,
            seeds 3-6) two_frame mean Frechet 0.481 / 0.426 / 0.532 / 0.429 against
            0.497 / 0.667 / 0.625 / 0.557 with no delay (mean 0.467 against 0.586; delays
            chosen 0.04 / 0.08 / 0.06 / 0.08), three_frame 0.674 / 0.757 / 0.713 / 0.667
            against 0.756 / 0.773 / 0.738 / 0.728 (0.703 against 0.749; 0.02 on every seed).
            The same goal distances: the delay moves the handovers, not the goals. It is not the
            default because it helped only there: `tpgp reshelve` (delay 0.04) gave test Frechet
            6.1 cm against 5.8 on its 10 trials, `tpgp bench-pbdlib` (position fusion) median
            Frechet 9.02 / 9.66 against 8.64 / 9.88 on seeds 0 / 1. It costs one
            batch of rollouts per delay and fold (12-17 s on one thread for 15 demos).
        transit_inertia: beyond the paper, a time constant tau (progress, in [0, 1]; 0, the
            default, is the paper's rollout) of a low-pass filter on the rollout's step between
            consecutive keypoints: ``v <- k v + (1 - k) dxi`` with ``k = exp(-1 / (tau T))`` (T the
            mean demo length in samples), the rollout moving by ``v``. The filter is on from
            `TRANSIT_OPEN_AFTER` (0.03) progress after one keypoint to `TRANSIT_CLOSE_BEFORE` (0.08)
            before the next, with smoothstep ramps of `TRANSIT_RAMP` (0.02), and off at and near the
            keypoints, so the goals are reached as precisely as without it (`inertia_factor` gives
            k at each progress value). The phase step is not filtered. Between two frames the
            expert of the 2-D tasks sweeps wide: it leaves a frame along that frame's axis and
            turns for the next frame gradually, over a distance that grows with the distance
            between them. The fused step turns at once, as soon as the relevance hands over, since
            each frame's first-order field sees only its own frame. The filter keeps the heading
            the rollout leaves a frame with for about tau of progress. `tpgp bench2d` uses 0.07
            (`--tpgp-transit-inertia`; figures there). It is not the default because it suits only
            motions that curve gently between keypoints. The re-shelving skill with 0.07 succeeded in
            5 of 10 trials (10 of 10 without), with test Frechet 13.4 cm against 5.8: its carry from
            the grasp to the place turns sharply at the lift and at the descent, and the filter rounds
            those turns off. `tpgp bench-pbdlib` (seeds 0 / 1) gave median Frechet 9.38 / 9.47
            against 8.64 / 9.88.
        transit_bridge: beyond the paper, True bridges each stretch between consecutive keypoints
            (from `skills.transit.BRIDGE_OPEN_AFTER`, 0.05 of progress, after one to
            `BRIDGE_CLOSE_BEFORE`, 0.05, before the next) with a cubic Hermite curve instead of the
            fields' steps (False, the default: the paper's rollout). The curve runs from the rollout's
            own position and heading where the stretch begins to an end state learned in the next
            keypoint's frame (the demos' mean local position and heading there), its tangents the two
            headings times the chord times two scales fitted to the demos' own stretches
            (`skills.transit`; ``self.bridges`` holds them, saved with the skill). The phase still
            advances by the fields' progress steps, and the fields carry the rollout through each
            keypoint as before, so the goals are reached as precisely. Between frames the demos agree
            in no frame's coordinates and the fused first-order field turns for the next frame as
            soon as the relevance hands over, where a person sweeps round (see `transit_inertia`,
            which it replaces: pass one of the two). A cubic is the path of least squared
            acceleration between two states; the 2-D tasks' expert transits are cubic Hermite curves
            too (`skills.tasks`), so there the bridge is the right family of curves by construction,
            which `tpgp bench2d`'s figures with it (`--tpgp-transit-bridge`, its default) should be
            read with: validation configurations (15 demos, bench2d's settings, seeds 3-6) mean Frechet
            two-frame 0.291 against 0.396 with `transit_inertia` 0.07, three-frame 0.309 against 0.491,
            lower on all 8, goals as before; with the generator's curves replaced by quintic Hermite
            curves (seed 3) 0.381 against 0.474 and 0.467 against 0.648. On pbdlib's human reach_target
            demos with the step fusion (`tpgp bench-pbdlib --tpgp-fusion step`, seed 0) median Frechet
            9.43 / FDE 2.56 against 11.42 / 2.74 (paired Wilcoxon p 0.013 / 0.017; the position fusion
            that command uses gives 8.64 / 2.19). It is not the default because motions whose stretches
            between keypoints are not cubic lose their shape: the re-shelving skill with it succeeded
            in 9 of 10 trials with test Frechet 25.7 cm against 10 of 10 and 5.8 cm (its carry lifts,
            moves and descends, and the cubic cuts those turns). Only with ``fusion="step"``.
        risk_variance_floor: the risk term acts on the latent variance above this
            fraction of each position output's prior variance,
            ``-beta sqrt(max(sigma_i^2 - f sigma_prior,i^2, 0)) grad_i sigma^2 / ||grad sigma^2||``
            (0 is the paper's term). A sparse GP's latent variance does not vanish on
            its demonstrations (here 5-9 % of the prior), so the paper's term also pulls
            rollouts that lie on the data towards its densest part; the floor keeps
            the pull for rollouts off the data. Chosen with ``augment_horizon`` 5 on
            validation configurations (seeds 3-8, 100 each, ``seed + 20000``): two_frame
            mean Frechet 0.591 against 0.650 for (0, 10), all reaching both goals;
            three_frame (seeds 3-6) all goals 96 % against 93 %, Frechet 0.886 against 0.817.
        gradient_floor: smooth normalisation of the risk direction,
            ``g / sqrt(|g|^2 + (floor * s)^2)`` with s the typical gradient
            scale ``sigma_prior^2 / lengthscale``: the direction fades out
            smoothly where the variance is flat instead of chattering.
        gradient: "analytic" (closed-form derivative of the Matern-5/2
            posterior variance, the fast default) or "autograd" (torch autograd
            through eq. 10); both give the same gradient (tested).
        max_steps_factor: a rollout stops after this many times the mean demo
            length even if phi has not reached 1 (``reached_end`` False).
        fusion: how the frames' predictions are combined. "step" (the paper's
            eq. 13, the default): the relevance-weighted sum of the frames' steps
            at every state of one rollout. "position" (beyond the paper, after the
            position-level frame weighting of Sun et al. 2023, the paper's [17]):
            each frame's policy, with its variance minimisation, is rolled out on
            its own from the start, and the rollout is the relevance-weighted sum
            of those local rollouts' positions at each progress value; the
            relevance GP is then trained on the held-out demos' positions against
            the local rollouts from their starts (eq. 12-15 with positions for
            steps; a local position's variance is the sum of its steps' latent
            variances along the local rollout, plus the learned mismatch). A step
            blend of a frame the rollout is leaving and one it heads for moves
            along neither frame's path; the position blend moves from the first
            path onto the second. That needs every frame's path to run from the
            start to the end (a start and a target frame): on pbdlib's
            reach_target set (the seed-1 splits of `tpgp bench-pbdlib`, one torch
            thread) median Frechet 8.94 / FDE 1.84 against 11.87 / 2.12 with
            "step". On the 2-D tasks, whose frames are visited in turn, a frame's
            own rollout from the start misses the paths of the frames before it:
            validation configurations (15 demos, seed 5) two_frame mean Frechet
            1.10 against 0.617, three_frame 1.79 against 0.758.
        local_starts: where each frame's own rollout begins with
            ``fusion="position"``. "start" (the default): every frame's from the
            rollout's start. "frames": only the frame in which the demos start
            most consistently (the smallest spread of their local start
            positions: the start's own frame) begins at the start; every other
            frame begins at its demos' mean local start, so that its rollout
            follows its demos' path from where they began in it rather than
            converging onto that path from a start it never saw (the blend hands
            over to it later). On `tpgp bench-pbdlib`'s fresh splits (seeds 0, 2,
            3; one torch thread) median Frechet 8.64 / 8.41 / 9.11 against 9.66 /
            11.60 / 10.70 with "start" (paired Wilcoxon p 0.009 / 0.003 / 0.13);
            on the seed-1 splits, on which the other settings were chosen, 9.59
            against 8.94 (p 0.59). These were a prototype's figures; the command
            gives 8.32 / 9.40 on seeds 2 / 3 and 9.88 on seed 1.
        progress: show tqdm progress bars while training.
    """

    def __init__(self, seed: int = 0, variance_minimisation: bool = True, beta: float = 2.0, **options):
        unknown = set(options) - set(TPGPConfig.__dataclass_fields__)
        if unknown:
            raise SkillError(f"unknown TPGP option(s) {sorted(unknown)}; known: {sorted(TPGPConfig.__dataclass_fields__)}")
        self.config = TPGPConfig(seed=int(seed), variance_minimisation=bool(variance_minimisation),
                                 beta=float(beta), **options)
        c = self.config
        if c.fusion not in FUSIONS:
            raise SkillError(f"fusion = {c.fusion!r}; choose 'step' (the paper's eq. 13), 'position' or 'precision'")
        if c.local_starts not in LOCAL_STARTS:
            raise SkillError(f"local_starts = {c.local_starts!r}; choose one of {LOCAL_STARTS}")
        if c.local_starts != "start" and c.fusion != "position":
            raise SkillError(f"local_starts = {c.local_starts!r} needs fusion='position' (the step fusion has one "
                             "rollout, from the start)")
        if c.gradient not in ("analytic", "autograd"):
            raise SkillError(f"gradient = {c.gradient!r}; choose 'analytic' or 'autograd'")
        if c.augment_label not in ("horizon", "velocity"):
            raise SkillError(f"augment_label = {c.augment_label!r}; choose 'horizon' or 'velocity'")
        if c.keypoint_tolerance < 0 or not math.isfinite(c.keypoint_tolerance):
            raise SkillError(f"keypoint_tolerance = {c.keypoint_tolerance}; pass a finite fraction >= 0")
        if not 0.0 <= c.relevance_outlier_weight < 1.0:
            raise SkillError(f"relevance_outlier_weight = {c.relevance_outlier_weight}; pass a value in [0, 1)")
        if c.relevance_folds < 2:
            raise SkillError(f"relevance_folds = {c.relevance_folds}; cross-fitting needs at least 2 folds")
        if not (math.isfinite(c.risk_variance_floor) and 0.0 <= c.risk_variance_floor < 1.0):
            raise SkillError(f"risk_variance_floor = {c.risk_variance_floor}; pass a fraction in [0, 1) "
                             "(the latent variance never exceeds the prior; variance_minimisation=False "
                             "turns the term off)")
        if c.beta < 0 or not math.isfinite(c.beta):
            raise SkillError(f"beta = {c.beta}; pass a non-negative gain")
        if isinstance(c.end_rest, bool) or not isinstance(c.end_rest, (int, np.integer)) or c.end_rest < 0:
            raise SkillError(f"end_rest = {c.end_rest!r}; pass a whole number of samples >= 0 (0: the paper's "
                             "policies, which see no state at rest)")
        if (c.augment_copies < 0 or c.augment_std < 0 or c.augment_horizon < 1
                or c.augment_horizon_far < c.augment_horizon or c.augment_far_distance <= 0):
            raise SkillError("augmentation needs augment_copies >= 0, augment_std >= 0, "
                             "1 <= augment_horizon <= augment_horizon_far and augment_far_distance > 0")
        to_go = c.augment_horizon_to_go
        value = _real_number(to_go)
        if not (math.isfinite(value) and value >= 0):
            raise SkillError(f"augment_horizon_to_go = {to_go!r}; pass a finite fraction >= 0 of the samples a demo "
                             "still needs to reach its closest approach to the frame's origin (0 turns the cap off)")
        delay = "auto" if isinstance(c.relevance_delay, str) and c.relevance_delay == "auto" \
            else _real_number(c.relevance_delay)
        if delay != "auto" and not (math.isfinite(delay) and abs(delay) <= 0.5):
            raise SkillError(f"relevance_delay = {c.relevance_delay!r}; pass a delay in [-0.5, 0.5] of progress "
                             "(0: the relevance as trained) or 'auto' (chosen by rollouts on held-out demos)")
        inertia = _real_number(c.transit_inertia)
        if not (math.isfinite(inertia) and 0.0 <= inertia <= 1.0):
            raise SkillError(f"transit_inertia = {c.transit_inertia!r}; pass a time constant in [0, 1] of progress "
                             "(0: every step is the policies' own, the paper's rollout)")
        bridge = "auto" if isinstance(c.transit_bridge, str) and c.transit_bridge == "auto" else c.transit_bridge
        if not isinstance(bridge, (bool, np.bool_)) and bridge != "auto":
            raise SkillError(f"transit_bridge = {c.transit_bridge!r}; pass True, False or 'auto' (chosen by rollouts "
                             "on held-out demos)")
        if c.transit_bridge and c.fusion != "step":
            raise SkillError("transit_bridge=True needs fusion='step' (it replaces the fused steps between keypoints; "
                             "the position fusion blends whole local rollouts)")
        if c.transit_bridge and inertia > 0:
            raise SkillError(f"transit_bridge=True replaces the steps that transit_inertia = {inertia:g} would filter; "
                             "pass one of the two (transit_inertia=0 with the bridge)")
        # NumPy scalars are stored as plain numbers, so the skill saves as JSON
        self.config = c = replace(c, end_rest=int(c.end_rest), augment_horizon_to_go=value, relevance_delay=delay,
                                  transit_inertia=inertia,
                                  transit_bridge=bridge if bridge == "auto" else bool(bridge))
        # whether this skill's rollouts follow the bridges (with "auto": chosen by `fit`)
        self.transit_bridge_ = c.transit_bridge is True
        self._fitted = False

    # ---------------------------------------------------------------------------------
    # training
    # ---------------------------------------------------------------------------------
    def fit(self, policy_demos, relevance_demos=None) -> "TPGP":
        """Train on `policy_demos` (local policies) and `relevance_demos` (the
        frame relevance, demos the policies do not see). Returns self.

        Steps: align the policy demos (eq. 3-5) and the relevance demos against
        them; per frame, transitions of the aligned demos plus corrective
        augmentation -> `LocalPolicy` (eq. 6-10); frozen local predictions on
        the relevance demos -> `FrameRelevance` (eq. 11-15). Wall-clock times
        of the stages are left in ``self.timings``.

        With ``relevance_demos=None`` the relevance is cross-fitted: the local
        policies train on all `policy_demos`, and the relevance trains on every
        one of them, each predicted by local policies trained on the other
        `relevance_folds` - 1 folds (so, as in the paper, on demos those
        policies did not see). It costs `relevance_folds` more policy trainings
        and pays off when demos are few: no demo is kept from the policies."""
        import time

        c = self.config
        # a refit starts afresh: until it succeeds the object is untrained, and the rollout buffers and
        # the extras' search trees of an earlier fit are dropped
        self._fitted = False
        for cached in ("_ws", "_trees"):
            self.__dict__.pop(cached, None)
        policy_demos = validate_demonstrations(policy_demos, what="policy demonstrations", min_count=2)
        p0 = policy_demos[0]
        if relevance_demos is not None:
            relevance_demos = validate_demonstrations(relevance_demos, what="relevance demonstrations", min_count=1)
            r0 = relevance_demos[0]
            if (p0.dim, p0.n_frames, sorted(p0.extras)) != (r0.dim, r0.n_frames, sorted(r0.extras)):
                raise DemonstrationError(
                    f"relevance demos ({r0.dim}-D, {r0.n_frames} frames, extras {sorted(r0.extras)}) differ from the "
                    f"policy demos ({p0.dim}-D, {p0.n_frames} frames, extras {sorted(p0.extras)}); record both sets alike")
        else:
            n, k = len(policy_demos), c.relevance_folds
            if fold_policy_demos(n, k) < 2:
                raise DemonstrationError(
                    f"cross-fitting the relevance over {k} folds of {n} demonstrations leaves fewer than 2 demos to "
                    f"train a fold's policies on; pass at least {_min_demos_for_folds(k)} demos, fewer "
                    "relevance_folds, or separate relevance_demos")
        self.dim, self.n_frames = p0.dim, p0.n_frames
        M = self.n_frames
        t0 = time.perf_counter()
        self.alignment = align_keypoints(policy_demos, tolerance=c.keypoint_tolerance)
        self.relevance_alignment = None if relevance_demos is None else align_keypoints(
            relevance_demos, reference=policy_demos, common=self.alignment.common, tolerance=c.keypoint_tolerance)
        aligned = self.alignment.demos
        self.common_keypoints = np.asarray(self.alignment.common, dtype=float)
        self.bridges = learn_bridges(aligned, self.common_keypoints) if c.transit_bridge else []
        t_align = time.perf_counter()
        self.mean_steps = float(np.mean([dm.n_samples for dm in aligned]))
        progress = _progress if c.progress else None
        train_states = self._fit_policies(aligned, progress)
        t1 = time.perf_counter()

        # relevance data: frozen local predictions on held-out demos (eq. 12-14)
        if relevance_demos is not None:
            data, self.relevance_folds_ = self._relevance_data(self.relevance_alignment.demos), None
            cases = [(self, relevance_demos)]
        else:
            data, self.relevance_folds_, cases = self._cross_fitted_relevance_data(policy_demos, progress)
        t_folds = time.perf_counter()
        phases, mus, covs, targets = data
        self.relevance_model = FrameRelevance(M, n_inducing=c.relevance_inducing, iterations=c.relevance_iterations,
                                              lr=c.relevance_lr, min_lengthscale=c.relevance_min_lengthscale,
                                              entropy_weight=c.relevance_entropy_weight,
                                              outlier_weight=c.relevance_outlier_weight, seed=c.seed)
        self.relevance_model.fit(np.concatenate(phases), np.concatenate(mus), np.concatenate(covs),
                                 np.concatenate(targets),
                                 progress=(lambda it: progress(it, "frame relevance")) if progress else None)
        self.relevance_export = self.relevance_model.export()
        t2 = time.perf_counter()
        if self._selects():
            self.transit_bridge_, self.relevance_delay_, self.relevance_delay_scores, self.bridge_scores = \
                self._select_rollout(cases)
        else:
            self.relevance_delay_, self.relevance_delay_scores = float(c.relevance_delay), None
            self.bridge_scores = None
        del cases   # the fold models, if any
        t3 = time.perf_counter()
        self.timings = {"alignment_s": t_align - t0, "local_policies_s": t1 - t_align, "relevance_s": t2 - t_folds,
                        "relevance_delay_s": t3 - t2}
        if relevance_demos is None:
            self.timings["relevance_folds_s"] = t_folds - t1

        # training points for the extras (Sec. V): states per frame, extras rows
        self.extra_names = sorted(p0.extras)
        self.extra_widths = [p0.extras[n].shape[1] for n in self.extra_names]
        self.train_states = [torch.as_tensor(s, dtype=DTYPE) for s in train_states]
        if self.extra_names:
            self.train_extras = torch.as_tensor(np.concatenate(
                [np.concatenate([dm.extras[n] for n in self.extra_names], axis=1) for dm in aligned]), dtype=DTYPE)
        else:
            self.train_extras = torch.zeros((len(train_states[0]), 0), dtype=DTYPE)
        self._fitted = True
        return self

    def _fit_policies(self, aligned, progress=None) -> list[np.ndarray]:
        """Eq. (6)-(10) on aligned demos: per frame, the demos' transitions plus the
        corrective augmentation -> one `LocalPolicy`, all frames trained together.
        Sets the policies and their posteriors; returns each frame's real states."""
        c = self.config
        torch.manual_seed(c.seed)
        rng = np.random.default_rng(c.seed)
        M = self.n_frames
        self.policies, train_states = [], []
        # where the demos begin in each frame, and the frame in which they begin most consistently
        starts = np.stack([[dm.local_positions(m)[0] for m in range(M)] for dm in aligned])       # (N, M, d)
        self.local_start_means = starts.mean(0)
        self.start_frame = int(np.argmin(np.linalg.norm(starts - self.local_start_means, axis=-1).mean(0)))
        for m in range(M):
            Xs, Ys, real = [], [], []
            spread = np.concatenate([dm.local_positions(m) for dm in aligned]).std(0).mean()
            for dm in aligned:
                loc = dm.local_positions(m)
                X, Y = transitions(loc, dm.phase)
                Xs.append(X), Ys.append(Y), real.append(np.concatenate([loc, dm.phase[:, None]], axis=1))
                if c.end_rest:
                    rest = np.repeat(np.concatenate([loc[-1], dm.phase[-1:]])[None], c.end_rest, axis=0)
                    Xs.append(rest), Ys.append(np.zeros_like(rest))
                if c.augment_copies and c.augment_std > 0:
                    horizon = correction_horizons(loc, spread, c)
                    Xa, Ya = corrective_augmentation(loc, dm.phase, rng, c.augment_copies,
                                                     c.augment_std * spread, horizon, c.augment_label)
                    Xs.append(Xa), Ys.append(Ya)
            policy = LocalPolicy(n_inducing=c.n_inducing, iterations=c.iterations, lr=c.lr,
                                 seed=c.seed + 101 * m, min_lengthscale=c.min_lengthscale,
                                 batch_size=c.batch_size)
            policy._prepare(np.concatenate(Xs), np.concatenate(Ys))
            self.policies.append(policy)
            train_states.append(np.concatenate(real))
        # all frames in one batched model: one ELBO step trains every frame's policy
        LocalPolicy.fit_many(self.policies,
                             progress=(lambda it: progress(it, f"local policies ({M} frames)")) if progress else None)
        self.posteriors = [p.posterior() for p in self.policies]
        self._stack()
        return train_states

    def _relevance_data(self, aligned):
        """Each frame's frozen predictions on aligned demos the policies did not see,
        and the recorded transitions: lists of phases, mu, cov and targets (eq. 12-14)."""
        phases, mus, covs, targets = [], [], [], []
        if self.config.fusion == "position":
            # each frame's own rollout from the demo's start, at the demo's progress values
            local = self._local_rollouts(np.stack([dm.positions[0] for dm in aligned]),
                                         [dm.frames for dm in aligned], [dm.phase for dm in aligned])
            # (the start itself is left out: every local rollout begins there)
            for dm, (pos, _, var, _) in zip(aligned, local):
                phases.append(dm.phase[1:]), mus.append(pos[:, 1:].transpose(1, 0, 2))
                covs.append(np.einsum("mtd,de->tmde", var[:, 1:], np.eye(self.dim)))
                targets.append(dm.positions[1:])
            return phases, mus, covs, targets
        for dm in aligned:
            mu, cov = self._global_predictions(dm)
            phases.append(dm.phase[:-1]), mus.append(mu), covs.append(cov)
            targets.append(np.diff(dm.positions, axis=0))
        return phases, mus, covs, targets

    def _cross_fitted_relevance_data(self, demos, progress=None):
        """Relevance data for ``fit(demos, None)``: the demos in `relevance_folds`
        seeded folds; each fold predicted by local policies trained (same options) on
        the other folds. All alignments use this skill's common keypoints, so every
        fold's phases mean what this skill's phases mean. Returns the data, the folds
        (lists of demo indices) and, with ``relevance_delay="auto"``, (fold model, held-out
        demos) pairs for `_calibrate_delay` (else an empty list)."""
        c = self.config
        common = self.alignment.common
        order = np.random.default_rng([c.seed, 3]).permutation(len(demos))
        folds = [sorted(f.tolist()) for f in np.array_split(order, c.relevance_folds)]
        data, cases = ([], [], [], []), []
        it = folds if progress is None else progress(folds, f"relevance folds ({len(folds)})")
        for held in it:
            train = [demos[i] for i in range(len(demos)) if i not in held]
            sub = TPGP(**{**asdict(c), "progress": False})
            sub.dim, sub.n_frames, sub.mean_steps = self.dim, self.n_frames, self.mean_steps
            sub.common_keypoints = common
            sub_alignment = align_keypoints(train, common=common, tolerance=c.keypoint_tolerance)
            sub.bridges = learn_bridges(sub_alignment.demos, common) if c.transit_bridge else []
            sub._fit_policies(sub_alignment.demos)
            held_aligned = align_keypoints([demos[i] for i in held], reference=train, common=common,
                                           tolerance=c.keypoint_tolerance).demos
            for acc, part in zip(data, sub._relevance_data(held_aligned)):
                acc.extend(part)
            if self._selects():   # kept to choose the rollout's variant on held-out demos
                sub.policies = None           # (only the posteriors roll out: drop the training data)
                cases.append((sub, [demos[i] for i in held]))
        return data, folds, cases

    def _selects(self) -> bool:
        """Whether `fit` chooses the relevance delay or the bridges by rollouts on held-out demos."""
        return self.config.relevance_delay == "auto" or self.config.transit_bridge == "auto"

    def _select_rollout(self, cases):
        """The bridges (with ``transit_bridge="auto"``: on or off) and the relevance delay (with
        ``relevance_delay="auto"``: one of `RELEVANCE_DELAYS`) whose rollouts come closest to demos
        the rolling-out policies did not see (`_calibrate_delay`). Ties keep the bridges off.
        Returns (bridges on, delay, {delay: score} at that choice or None, {bridges on: score} or None)."""
        c = self.config
        options = (False, True) if c.transit_bridge == "auto" else (bool(c.transit_bridge),)
        delays = RELEVANCE_DELAYS if c.relevance_delay == "auto" else (float(c.relevance_delay),)
        best, table = None, {}
        for on in options:
            for model, _ in cases:
                model.transit_bridge_ = on
            delay, scores = self._calibrate_delay(cases, delays)
            table[on] = (delay, scores)
            if best is None or scores[delay] < table[best][1][table[best][0]]:
                best = on
        delay, scores = table[best]
        return (best, delay, scores if c.relevance_delay == "auto" else None,
                {on: sc[d] for on, (d, sc) in table.items()} if c.transit_bridge == "auto" else None)

    def _calibrate_delay(self, cases, delays=RELEVANCE_DELAYS):
        """``relevance_delay="auto"``: the delay of `RELEVANCE_DELAYS` whose rollouts come closest
        (mean discrete Frechet distance) to demos the rolling-out policies did not see. `cases` are
        (model, demos) pairs: each fold's policies and its held-out demos, or this skill and its
        relevance demos; every model uses this skill's relevance. The rollouts always take the
        variance minimisation term, so the choice does not depend on `variance_minimisation`
        (the ablation twin of `with_variance_minimisation` is the model a fit gives). Returns the
        delay and {delay: score}; of equal scores the smallest |delay| wins (then the earlier
        in `RELEVANCE_DELAYS`)."""
        scores = {}
        setups = [(np.stack([dm.positions[0] for dm in demos]), [list(dm.frames) for dm in demos]) for _, demos in cases]
        # the position fusion's local rollouts do not depend on the relevance: made once, blended per delay
        local = [model._local_rollouts(starts, frames, [model._position_grid()] * len(starts), None, True)
                 if self.config.fusion == "position" else None for (model, _), (starts, frames) in zip(cases, setups)]
        for delay in sorted(delays, key=abs):
            dists = []
            for (model, demos), (starts, frames), loc in zip(cases, setups, local):
                model.relevance_export, model.relevance_delay_ = self.relevance_export, delay
                res = model._rollout_results(starts, frames, None, True, local=loc)
                dists += [frechet_distance(dm.positions, r.positions) for dm, r in zip(demos, res)]
            scores[delay] = float(np.mean(dists))
        best = min(scores, key=scores.get)   # dicts keep order: the first minimum is the smallest delay
        return best, scores

    def _stack(self):
        P = self.posteriors
        self._S = {k: torch.stack([getattr(p, k) for p in P]) for k in PolicyPosterior.FIELDS}
        d = self.dim
        # typical gradient scale of sigma^2 per frame, for the smooth normalisation
        prior = torch.stack([p.outputscale[:d] * p.y_scale[:d] ** 2 for p in P])     # (M, d) prior variances
        length = torch.stack([(p.lengthscale[:d, :d] * p.x_scale[:d]).min() for p in P])
        self._grad_scale = prior.sum(-1) / length
        # the risk term acts on the latent variance above this fraction of each output's prior
        fl = self.config.risk_variance_floor
        self._var_floor = None if fl == 0 else (fl * prior)[:, None, :]                        # (M, 1, d)
        # constants of the stacked predictor: the kernels of all outputs (means), and
        # the position outputs' variances and their gradient
        S = self._S
        ell = S["lengthscale"][:, :, None, :]                                          # (M, K, 1, D)
        zs = S["Z"] / ell                                                              # (M, K, U, D)
        self._P = {
            "ell": ell.contiguous(),
            "zsT": zs.transpose(-1, -2).contiguous(),                                 # (M, K, D, U)
            "zz": (zs * zs).sum(-1).unsqueeze(-2).contiguous(),                        # (M, K, 1, U)
            "a": (S["outputscale"][..., None] * S["a"]).unsqueeze(-1).contiguous(),    # (M, K, U, 1)
            "B": S["B"][:, :d].contiguous(),                                           # (M, d, U, U)
            "Z": S["Z"][:, :d].contiguous(),                                           # (M, d, U, D)
            "os": S["outputscale"][:, :d],                                             # (M, d)
        }
        # d var / d Xn in physical units of sigma^2 per unit local position:
        # 2 os^2 y_scale^2 (-5/3) / (ell^2 x_scale)
        self._P["gscale"] = (-(10.0 / 3.0) * self._P["os"] ** 2 * S["y_scale"][:, :d] ** 2)[..., None, None] \
            / (ell[:, :d] ** 2 * S["x_scale"][:, None, None, :])

    def _global_predictions(self, demo: Demonstration):
        """Each frame's predicted transition and covariance at the demo's states,
        in the global frame: mu (T-1, M, d) (eq. 13 terms) and cov (T-1, M, d, d)
        (eq. 14 terms, latent plus noise variance)."""
        d = self.dim
        mus, covs = [], []
        for m, post in enumerate(self.posteriors):
            X, _ = transitions(demo.local_positions(m), demo.phase)
            with torch.no_grad():
                mean, var = post.predict(X)
            var = var + post.noise_variance()
            R = torch.tensor(np.array(demo.frames[m].rotation), dtype=DTYPE)
            mus.append(mean[:, :d] @ R.T)
            covs.append(R @ torch.diag_embed(var[:, :d]) @ R.T)
        return torch.stack(mus, 1).numpy(), torch.stack(covs, 1).numpy()

    # ---------------------------------------------------------------------------------
    # evaluation
    # ---------------------------------------------------------------------------------
    def _check(self):
        if not self._fitted:
            raise SkillError("the skill is not trained; call fit() or TPGP.load() first")

    def relevance(self, phase) -> np.ndarray:
        """Frame relevance weights alpha(phi) (eq. 11) as the rollouts use them, delayed by
        ``relevance_delay_`` (see `TPGPConfig.relevance_delay`): phase (N,) -> (N, M)."""
        self._check()
        with torch.no_grad():
            return self._alpha(torch.as_tensor(np.asarray(phase, float).reshape(-1), dtype=DTYPE)).numpy()

    def _alpha(self, phi: torch.Tensor) -> torch.Tensor:
        """The relevance weights at progress phi (N,), delayed by `relevance_delay_`."""
        delay = getattr(self, "relevance_delay_", 0.0)
        return relevance_weights(self.relevance_export, (phi - delay).clamp(0.0, 1.0) if delay else phi)

    def _workspace(self, M: int, K: int, n: int, U: int) -> dict[str, torch.Tensor]:
        """Buffers of the stacked predictor for batch size n, reused across rollout steps
        (so one skill object runs one rollout at a time; use one object per thread)."""
        ws = getattr(self, "_ws", None)
        if ws is None or ws["kc"].shape != (M, K, n, U):
            d = self.dim
            ws = {name: torch.empty(shape, dtype=DTYPE) for name, shape in (
                ("s5r", (M, K, n, U)), ("e", (M, K, n, U)), ("kc", (M, K, n, U)),
                ("kcp", (M, d, n, U)), ("kB", (M, d, n, U)))}
            self._ws = ws
        return ws

    def _predict_stacked(self, states: torch.Tensor, grad: bool = False):
        """All frames at once (eq. 10): states (M, B, D) -> mean (M, B, K), latent
        var of the position outputs (M, B, d) in physical units and, with `grad`,
        the closed-form gradient of sigma^2 = sum of the position outputs'
        variances w.r.t. the local position (M, B, d)."""
        S, P, d = self._S, self._P, self.dim
        Xn = (states - S["x_mean"][:, None, :]) / S["x_scale"][:, None, :]            # (M, B, D)
        xs = Xn[:, None] / P["ell"]                                                    # (M, K, B, D)
        M, K, n, D = xs.shape
        U = P["zz"].shape[-1]
        ws = self._workspace(M, K, n, U)
        # Matern-5/2 correlation kc of every output; the large (M, K, B, U) blocks live in
        # reused buffers: a fresh allocation of each block per step costs more than the
        # arithmetic on it.
        d2 = torch.baddbmm(P["zz"].flatten(0, 1), xs.flatten(0, 1), P["zsT"].flatten(0, 1), alpha=-2.0,
                           out=ws["s5r"].view(M * K, n, U))
        d2.add_((xs * xs).sum(-1, keepdim=True).flatten(0, 1))
        kc, s5r, e = matern52_from_sq_dist_(d2.view(M, K, n, U), e_out=ws["e"], k_out=ws["kc"])
        mean = (kc @ P["a"]).squeeze(-1)                                               # (M, K, B)
        kcp = ws["kcp"].copy_(kc[:, :d])
        kB = torch.matmul(kcp, P["B"], out=ws["kB"])                                   # (M, d, B, U)
        os_ = P["os"][..., None]
        var = (os_ + os_ ** 2 * kcp.mul_(kB).sum(-1)).clamp_min(1e-12)                 # (M, d, B)
        out_mean = mean.transpose(1, 2) * S["y_scale"][:, None, :] + S["y_mean"][:, None, :]
        out_var = var.transpose(1, 2) * (S["y_scale"][:, None, :d] ** 2)
        if not grad:
            return out_mean, out_var, None
        # k_u = os kc_u;  d k_u / d Xn = -5/3 os (1 + sqrt5 r) exp(-sqrt5 r) (Xn - Z_u) / ell^2, and
        # d var / d Xn = 2 sum_u (k B)_u d k_u / d Xn  =  c (Xn sum_u w_u - sum_u w_u Z_u)
        # with w = (kc B) (1 + sqrt5 r) exp(-sqrt5 r) and the constant c in gscale
        w = kB.mul_(kcp.copy_(s5r[:, :d]).add_(1.0).mul_(e[:, :d]))                   # (M, d, B, U)
        dvar = (Xn[:, None] * w.sum(-1, keepdim=True) - w @ P["Z"]) * P["gscale"]      # (M, d, B, D)
        return out_mean, out_var, dvar.sum(1)[..., :d]

    def _sigma2_gradient_autograd(self, states: torch.Tensor) -> torch.Tensor:
        """Reference: grad of sigma^2 w.r.t. the local position by autograd through
        each frame's `PolicyPosterior.predict` (M, B, d)."""
        d = self.dim
        pos = states[..., :d].detach().clone().requires_grad_(True)
        with torch.enable_grad():
            full = torch.cat([pos, states[..., d:]], dim=-1)
            total = sum(post.predict(full[m])[1][:, :d].sum() for m, post in enumerate(self.posteriors))
            (g,) = torch.autograd.grad(total, pos)
        return g

    def step_field(self, positions, phase, frames, variance_minimisation=None):
        """The rollout's step at given states for one configuration (the field itself: with
        `transit_inertia` the rollout moves by a low-passed sum of these steps, see `inertia_factor`;
        with `transit_bridge` it follows ``self.bridges`` between keypoints).

        positions (N, d), phase (N,), frames: M Frames -> dict with the global step
        ``dxi`` (N, d), ``dphi`` (N,), the per-frame local ``mu`` (M, N, d) and
        ``risk`` (M, N, d) terms, and ``alpha`` (N, M)."""
        self._check()
        frames = self._check_frames(frames, "frames")
        O = torch.as_tensor(np.stack([f.origin for f in frames]), dtype=DTYPE)[None].expand(len(positions), -1, -1)
        R = torch.as_tensor(np.stack([f.rotation for f in frames]), dtype=DTYPE)[None].expand(len(positions), -1, -1, -1)
        x = torch.as_tensor(np.asarray(positions, float), dtype=DTYPE)
        phi = torch.as_tensor(np.asarray(phase, float), dtype=DTYPE)
        vm = self.config.variance_minimisation if variance_minimisation is None else variance_minimisation
        dxi, dphi, alpha, mu, risk, _ = self._step(x, phi, O, R, vm)
        return {"dxi": dxi.numpy(), "dphi": dphi.numpy(), "alpha": alpha.numpy(),
                "mu": mu.numpy(), "risk": risk.numpy()}

    def local_step(self, frame: int, local_positions, phase, variance_minimisation: bool | None = None) -> np.ndarray:
        """Frame `frame`'s own step ``mu + risk`` (local coordinates) at local
        positions (N, d) and progress (N,) or a scalar: (N, d). Used for Fig. 4."""
        self._check()
        if not 0 <= int(frame) < self.n_frames:
            raise SkillError(f"frame {frame} does not exist; this skill has frames 0..{self.n_frames - 1}")
        pos = np.asarray(local_positions, float)
        phase = np.array(np.broadcast_to(np.asarray(phase, float), (len(pos),)))
        frames = [Frame.identity(self.dim)] * self.n_frames
        field = self.step_field(pos, phase, frames, variance_minimisation)
        return field["mu"][frame] + field["risk"][frame]

    def _step(self, x, phi, O, R, variance_minimisation, weights=None):
        """One rollout step for B configurations: x (B, d), phi (B,), O (B, M, d),
        R (B, M, d, d); `weights` (B, M) replaces the relevance (e.g. one-hot for one
        frame's own rollout). Returns dxi (B, d), dphi (B,), alpha (B, M), local mu (M, B, d),
        local risk (M, B, d), global std (B, d).

        Per frame m: the local state ``[R_m^T (x - o_m), phi]``, the posterior
        mean and latent variance (eq. 10), the variance minimisation term
        ``Delta xi_i^risk = -beta sigma_i grad_i sigma^2 / ||grad sigma^2||``
        (Sec. III-C, with sigma_i^2 taken above `risk_variance_floor` of the prior;
        exact gradient of sigma^2 w.r.t. the local position, in closed form or by
        autograd per `gradient`, with the smooth floor of `gradient_floor`), then
        the relevance-weighted sum of ``R_m (mu_m + risk_m)`` (eq. 13) and of the progress steps; the std is
        that of eq. (14) with the latent variances."""
        d, c = self.dim, self.config
        Rm = R.transpose(0, 1)                                                     # (M, B, d, d)
        local = (Rm * (x[None, :, :] - O.transpose(0, 1))[..., :, None]).sum(-2)  # R^T (x - o), (M, B, d)
        states = torch.cat([local, phi[None, :, None].expand(self.n_frames, -1, 1)], dim=-1)
        mean, var_xi, grad = self._predict_stacked(states, grad=variance_minimisation and c.gradient == "analytic")
        if variance_minimisation and c.gradient == "autograd":
            grad = self._sigma2_gradient_autograd(states)
        mu = mean[..., :d]
        if variance_minimisation:
            floor = (c.gradient_floor * self._grad_scale)[:, None, None]
            direction = grad / torch.sqrt((grad * grad).sum(-1, keepdim=True) + floor**2)
            var_risk = var_xi if self._var_floor is None else (var_xi - self._var_floor).clamp_min(0.0)
            risk = -c.beta * var_risk.sqrt() * direction                            # Delta xi^risk, (M, B, d)
        else:
            risk = torch.zeros_like(mu)
        alpha = self._alpha(phi) if weights is None else weights  # (B, M)
        if weights is None and c.fusion == "precision":
            # each frame's weight times its predictive precision (the trace of its latent covariance)
            alpha = alpha / var_xi.sum(-1).T
            alpha = alpha / alpha.sum(1, keepdim=True)
        local_step = mu + risk
        w = alpha.T[..., None]                                                     # (M, B, 1)
        dxi = (w * (Rm * local_step[..., None, :]).sum(-1)).sum(0)                 # sum_m alpha_m R_m (mu + risk)
        dphi = (alpha * mean[..., d].T).sum(1)
        # diagonal of sum_m alpha_m R_m diag(var_m) R_m^T
        std = torch.sqrt((w * (Rm * Rm * var_xi[..., None, :]).sum(-1)).sum(0))
        return dxi, dphi, alpha, mu, risk, std

    def _check_frames(self, frames, what):
        return check_frame_list(frames, self.n_frames, self.dim, what)

    def with_variance_minimisation(self, enabled: bool) -> "TPGP":
        """The same trained skill, rolled out with (True) or without (False) the
        variance minimisation term: the paper's ablation without a second fit.

        Only for ``fusion="step"``, whose training never uses the term, so the copy
        is the model a fit with that setting gives (tested). With
        ``fusion="position"`` the relevance is trained on local rollouts made with
        the term or without it, so a refit is needed there and this raises. The
        copy shares the trained (read-only) tensors with this skill and has its
        own rollout buffers."""
        self._check()
        if not isinstance(enabled, (bool, np.bool_)):
            raise SkillError(f"enabled = {enabled!r}; pass True or False")
        if self.config.fusion == "position":
            raise SkillError(f"with_variance_minimisation needs fusion='step' or 'precision'; with fusion={self.config.fusion!r} "
                             "the relevance depends on the term: fit TPGP(variance_minimisation=...) again")
        twin = copy.copy(self)
        for buffers in ("_ws", "_trees"):
            twin.__dict__.pop(buffers, None)
        twin.config = replace(self.config, variance_minimisation=bool(enabled))
        return twin

    def rollout(self, start, frames, max_steps: int | None = None, variance_minimisation: bool | None = None):
        """Generate the skill from `start` under `frames` (Sec. III, rollout).

        Steps ``x <- x + sum_m alpha_m(phi) [R_m (mu_m + risk_m); Delta phi_m]``
        until phi reaches 1 (the last step is clamped to phi = 1; phi never
        decreases). Many configurations advance together. With `transit_inertia`
        the position step is low-passed between keypoints, with `transit_bridge` the
        position follows the learned bridges there (see the options). With
        ``fusion="position"`` every frame's policy takes those steps on its own
        (alpha one-hot on it) and the result is ``sum_m alpha_m(phi) x_m(phi)`` on
        a uniform grid of phi with the mean demo length (each x_m read off at phi by
        linear interpolation); `std` is then ``sqrt(sum_m alpha_m std_m^2)``.

        Args:
            start: (d,) start position, or (B, d) for B configurations.
            frames: list of M `Frame`, or for batched starts a list of B such lists.
            max_steps: step limit (default: `max_steps_factor` x mean demo length).
            variance_minimisation: override the skill's setting for this call.

        Returns:
            A `RolloutResult` (or a list of B) with positions (T, d), phase (T,),
            relevance (T, M), std (T, d) (latent predictive std of the step), the
            extras of the most correlated training point at each step, and
            `reached_end`.
        """
        self._check()
        start = np.asarray(start, dtype=float)
        single = start.ndim == 1
        if single:
            starts, frame_lists = start[None], [frames]
        else:
            starts, frame_lists = start, list(frames)
        if starts.ndim != 2 or starts.shape[1] != self.dim:
            raise SkillError(f"start has shape {start.shape}; pass ({self.dim},) or (B, {self.dim})")
        if not np.all(np.isfinite(starts)):
            raise SkillError("start contains NaN or inf")
        if len(frame_lists) != len(starts):
            raise SkillError(f"{len(starts)} starts but {len(frame_lists)} frame lists; pass one list of frames per start")
        frame_lists = [self._check_frames(fl, f"configuration {b}") for b, fl in enumerate(frame_lists)]
        if max_steps is not None and int(max_steps) < 1:
            raise SkillError(f"max_steps = {max_steps}; pass at least 1 (or None for the default)")
        vm = self.config.variance_minimisation if variance_minimisation is None else bool(variance_minimisation)
        results = self._rollout_results(starts, frame_lists, max_steps, vm)
        self._attach_extras(results, frame_lists)
        return results[0] if single else results

    def _rollout_results(self, starts, frame_lists, max_steps, vm, local=None) -> list[RolloutResult]:
        """`rollout` without the checks and the extras: starts (B, d), B frame lists. With
        ``fusion="position"``, `local` may hold the local rollouts already made on `_position_grid`
        (with the same `max_steps` and `vm`, which are then not used again)."""
        B = len(starts)
        if self.config.fusion == "position":
            grid = self._position_grid()
            if local is None:
                local = self._local_rollouts(starts, frame_lists, [grid] * B, max_steps, vm)
            with torch.no_grad():
                alpha = self._alpha(torch.as_tensor(grid, dtype=DTYPE)).numpy()              # (n, M)
            results = []
            for pos, std, _, reached in local:                                        # (M, n, d) each
                results.append(RolloutResult(
                    positions=np.einsum("tm,mtd->td", alpha, pos), phase=grid.copy(), relevance=alpha.copy(),
                    std=np.sqrt(np.einsum("tm,mtd->td", alpha, std ** 2)), reached_end=reached))
            return results
        O = torch.as_tensor(np.array([[f.origin for f in fl] for fl in frame_lists]), dtype=DTYPE)
        R = torch.as_tensor(np.array([[f.rotation for f in fl] for fl in frame_lists]), dtype=DTYPE)
        X, P, A, S, length, done = self._integrate(torch.as_tensor(starts, dtype=DTYPE), O, R, max_steps, vm)
        results = []
        for b in range(B):
            n = int(min(length[b], X.shape[1]))
            res = RolloutResult(positions=X[b, :n].numpy().copy(), phase=P[b, :n].numpy().copy(),
                                relevance=A[b, :n].numpy().copy(), std=S[b, :n].numpy().copy(),
                                reached_end=bool(done[b]))
            results.append(res)
        return results

    def _position_grid(self) -> np.ndarray:
        """The progress values at which ``fusion="position"`` blends the local rollouts."""
        return np.linspace(0.0, 1.0, max(2, int(round(self.mean_steps))))

    def inertia_factor(self, phase) -> np.ndarray:
        """The share of the previous step a rollout keeps at each progress value (`transit_inertia`):
        phase (N,) -> (N,), 0 where the filter is off (at and near the keypoints, or without the option)."""
        self._check()
        phi = torch.as_tensor(np.asarray(phase, float).reshape(-1), dtype=DTYPE)
        factor = self._inertia_schedule()
        with torch.no_grad():
            return (torch.zeros_like(phi) if factor is None else factor(phi)).numpy()

    def _inertia_schedule(self):
        """`inertia_factor` as a function of a phi tensor, set up once per rollout; None without the option."""
        tau = self.config.transit_inertia
        if tau <= 0:
            return None
        keep = math.exp(-1.0 / (tau * self.mean_steps))   # per step: a time constant of tau progress
        knots = np.sort(np.asarray(self.common_keypoints, dtype=float))
        windows = [(lo + TRANSIT_OPEN_AFTER, hi - TRANSIT_CLOSE_BEFORE) for lo, hi in zip(knots[:-1], knots[1:])]

        def ramp(z):
            z = z.clamp(0.0, 1.0)
            return z * z * (3.0 - 2.0 * z)

        def factor(phi: torch.Tensor) -> torch.Tensor:
            gate = torch.zeros_like(phi)
            for start, end in windows:
                gate = gate + ramp((phi - start) / TRANSIT_RAMP) * ramp((end - phi) / TRANSIT_RAMP)
            return keep * gate.clamp(0.0, 1.0)

        return factor

    def _bridge_states(self, O, R) -> list["_BridgeState"]:
        """One `_BridgeState` per bridge for B configurations (O (B, M, d), R (B, M, d, d))."""
        return [_BridgeState(b, O, R) for b in self.bridges] if self.transit_bridge_ else []

    def _integrate(self, x, O, R, max_steps, vm, weights=None):
        """Step B configurations (x (B, d), O (B, M, d), R (B, M, d, d)) until phi
        reaches 1 or `max_steps` (None: `max_steps_factor` x the mean demo length).
        `weights` (B, M) replaces the relevance (see `_step`). Returns the stacked
        positions (B, T, d), phases (B, T), weights (B, T, M), stds (B, T, d), each
        configuration's length (B,) and whether it reached phi = 1 (B,)."""
        max_steps = int(max_steps or math.ceil(self.config.max_steps_factor * self.mean_steps))
        B = x.shape[0]
        phi = torch.zeros(B, dtype=DTYPE)
        xs, phis, alphas, stds = [x.clone()], [phi.clone()], [], []
        done = torch.zeros(B, dtype=torch.bool)
        length = torch.full((B,), max_steps + 1, dtype=torch.long)
        inertia, velocity = self._inertia_schedule(), None
        bridges = self._bridge_states(O, R) if weights is None else []
        for step in range(max_steps):
            dxi, dphi, alpha, _, _, std = self._step(x, phi, O, R, vm, weights)
            if inertia is not None:   # the step low-passed between keypoints (`transit_inertia`)
                keep = inertia(phi)[:, None]
                velocity = dxi if velocity is None else keep * velocity + (1.0 - keep) * dxi
                dxi = velocity
            alphas.append(alpha), stds.append(std)
            active = ~done
            new_phi = torch.clamp(phi + dphi.clamp_min(0.0), max=1.0)
            # the last step is shortened so phi lands exactly on 1
            frac = torch.where(new_phi >= 1.0, (1.0 - phi) / (dphi.clamp_min(1e-12)), torch.ones_like(phi)).clamp(0, 1)
            x_new = x + frac[:, None] * dxi
            for bridge in bridges:   # the stretches between keypoints bridged (`transit_bridge`)
                x_new = bridge.advance(x, phi, new_phi, dxi, active, x_new)
            x = torch.where(active[:, None], x_new, x)
            phi = torch.where(active, new_phi, phi)
            xs.append(x.clone()), phis.append(phi.clone())
            finished = active & (phi >= 1.0)
            length[finished] = step + 2
            done = done | finished
            if bool(done.all()):
                break
        last = self._step(x, phi, O, R, False, weights)  # relevance and std at the final state
        alphas.append(last[2]), stds.append(last[5])
        return (torch.stack(xs, 1), torch.stack(phis, 1), torch.stack(alphas, 1), torch.stack(stds, 1),
                length, done)

    def _local_rollouts(self, starts, frame_lists, phases, max_steps=None, vm=None):
        """Each frame's policy rolled out on its own (relevance one-hot on that frame,
        with the variance minimisation term when `vm`) from each start (B, d) under its
        frames (with ``local_starts="frames"``, every frame but `start_frame` from its
        demos' mean local start instead), read off at the progress values `phases[b]` (linear interpolation along
        the rollout's progress). Returns per configuration (global positions (M, T_b, d),
        step stds (M, T_b, d), position variances (M, T_b, d): the steps' latent variances
        summed along the rollout, whether every frame's rollout reached phi = 1)."""
        M, B = self.n_frames, len(starts)
        vm = self.config.variance_minimisation if vm is None else vm
        O = np.array([[f.origin for f in fl] for fl in frame_lists])                  # (B, M, d)
        R = np.array([[f.rotation for f in fl] for fl in frame_lists])
        rep = np.repeat(np.arange(B), M)                                              # config of each replica
        weights = torch.eye(M, dtype=DTYPE).repeat(B, 1)                              # replica b*M + m: frame m
        x0 = np.asarray(starts, float)[rep].copy()
        if self.config.local_starts == "frames":
            # every frame but the start's own begins where its demos began in it
            for m in range(M):
                if m != self.start_frame:
                    x0[m::M] = np.einsum("bij,j->bi", R[:, m], self.local_start_means[m]) + O[:, m]
        X, P, _, S, length, done = self._integrate(
            torch.as_tensor(x0, dtype=DTYPE), torch.as_tensor(O[rep], dtype=DTYPE),
            torch.as_tensor(R[rep], dtype=DTYPE), max_steps, vm, weights)
        X, P, S, length = X.numpy(), P.numpy(), S.numpy(), length.numpy()
        d, out = self.dim, []
        for b in range(B):
            rows = []
            for r in range(b * M, (b + 1) * M):
                n = int(min(length[r], X.shape[1]))
                ph, keep = np.unique(P[r, :n], return_index=True)    # phi never decreases; drop repeats
                # the position's variance as a random walk of the steps' latent variances
                acc = np.concatenate([np.zeros((1, d)), np.cumsum(S[r, :n - 1] ** 2, axis=0)])
                V = np.concatenate([X[r, :n], S[r, :n], acc], axis=1)[keep]            # (n', 3d)
                rows.append(np.stack([np.interp(phases[b], ph, V[:, k]) for k in range(3 * d)], 1))
            rows = np.stack(rows)                                                       # (M, T_b, 3d)
            out.append((rows[..., :d], rows[..., d:2 * d], rows[..., 2 * d:], bool(done[b * M:(b + 1) * M].all())))
        return out

    def _attach_extras(self, results, frame_lists):
        """Sec. V: at each step, the extras of the training point most correlated
        (Matern-5/2 correlation of the position outputs' kernels, lengthscales
        averaged geometrically) with the state under the most relevant frame's
        local policy; also records which frame that was and the matched point."""
        d = self.dim
        for res, frames in zip(results, frame_lists):
            best = np.argmax(res.relevance, axis=1)
            matched = np.zeros(len(res), dtype=np.int64)
            for m in np.unique(best):
                sel = np.flatnonzero(best == m)
                post = self.posteriors[m]
                ell = torch.exp(torch.log(post.lengthscale[:d]).mean(0)) * post.x_scale     # (D,) physical
                local = frames[m].to_local(res.positions[sel])
                q = np.concatenate([local, res.phase[sel, None]], axis=1) / ell.numpy()
                # the Matern correlation falls monotonically with the scaled distance:
                # the most correlated training point is the nearest one in x / ell
                matched[sel] = self._tree(m, ell).query(q)[1]
            res.matched_sample = matched
            ex = self.train_extras[matched].numpy()
            res.extras, o = {}, 0
            for name, w in zip(self.extra_names, self.extra_widths):
                res.extras[name] = ex[:, o:o + w].copy()
                o += w

    def _tree(self, m, ell):
        trees = self.__dict__.setdefault("_trees", {})
        if m not in trees:
            from scipy.spatial import cKDTree
            trees[m] = cKDTree(self.train_states[m].numpy() / ell.numpy())
        return trees[m]

    # ---------------------------------------------------------------------------------
    # persistence (no pickle: plain tensors + JSON, loaded with weights_only=True)
    # ---------------------------------------------------------------------------------
    def save(self, path) -> None:
        """Write the trained skill to `path` (torch.save of plain tensors and a JSON string)."""
        self._check()
        tensors = {f"policy.{k}": v for k, v in self._S.items()}
        tensors.update({f"relevance.{k}": v for k, v in self.relevance_export.items()})
        tensors.update({f"train_states.{m}": s for m, s in enumerate(self.train_states)})
        tensors["train_extras"] = self.train_extras
        meta = {"format": FORMAT, "version": FORMAT_VERSION, "config": asdict(self.config), "dim": self.dim,
                "n_frames": self.n_frames, "mean_steps": self.mean_steps, "extra_names": self.extra_names,
                "extra_widths": self.extra_widths, "common_keypoints": self.keypoints.tolist(),
                "local_start_means": self.local_start_means.tolist(), "start_frame": self.start_frame,
                "relevance_delay": self.relevance_delay_,
                "bridges": [b.to_json() for b in self.bridges], "transit_bridge": bool(self.transit_bridge_),
                "bridge_scores": None if getattr(self, "bridge_scores", None) is None
                else [[bool(k), v] for k, v in self.bridge_scores.items()],
                "relevance_delay_scores": None if self.relevance_delay_scores is None
                else [[k, v] for k, v in self.relevance_delay_scores.items()],
                "timings": getattr(self, "timings", {})}
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        # options given as NumPy scalars (np.int64(2) from an array of settings) are written as plain numbers
        torch.save({"meta": json.dumps(meta, default=_json_scalar),
                    "tensors": {k: v.detach().contiguous() for k, v in tensors.items()}}, path)

    @classmethod
    def load(cls, path) -> "TPGP":
        """Read a skill written by `save`; it gives the same rollouts."""
        if not os.path.exists(path):
            raise SkillFileError(f"skill file {path} does not exist")
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
            meta = json.loads(blob["meta"])
            tensors = blob["tensors"]
        except Exception as e:  # torch raises many types for corrupt files
            raise SkillFileError(f"{path} could not be read as a tpgp skill ({type(e).__name__}: {e})") from None
        if meta.get("format") != FORMAT:
            raise SkillFileError(f"{path} is not a tpgp skill file (format {meta.get('format')!r})")
        if meta.get("version") != FORMAT_VERSION:
            raise SkillFileError(f"{path} has skill format version {meta.get('version')}; this tpgp reads {FORMAT_VERSION}")
        cfg = dict(meta["config"])
        cfg.setdefault("risk_variance_floor", 0.0)  # files written before the option: the paper's term
        cfg.setdefault("fusion", "step")            # files written before the option: the paper's eq. 13
        cfg.setdefault("local_starts", "start")     # files written before the option
        cfg.setdefault("end_rest", 0)               # files written before the option: trained without rest samples
        cfg.setdefault("augment_horizon_to_go", 0.0)  # files written before the option: no cap
        self = cls(**cfg)
        self.dim, self.n_frames, self.mean_steps = meta["dim"], meta["n_frames"], meta["mean_steps"]
        self.extra_names, self.extra_widths = meta["extra_names"], meta["extra_widths"]
        self.common_keypoints = np.asarray(meta["common_keypoints"])
        self.bridges = [TransitBridge.from_json(b) for b in meta.get("bridges", [])]   # none in older files
        self.transit_bridge_ = bool(meta.get("transit_bridge", cfg.get("transit_bridge") is True))
        bscores = meta.get("bridge_scores")
        self.bridge_scores = None if bscores is None else {bool(k): float(v) for k, v in bscores}
        self.timings = meta.get("timings", {})
        self.relevance_delay_ = float(meta.get("relevance_delay", 0.0))   # files written before the option: none
        scores = meta.get("relevance_delay_scores")
        self.relevance_delay_scores = None if scores is None else {float(k): float(v) for k, v in scores}
        if "local_start_means" in meta:
            self.local_start_means = np.asarray(meta["local_start_means"], dtype=float)
            self.start_frame = int(meta["start_frame"])
        elif cfg["local_starts"] != "start":
            raise SkillFileError(f"{path} has local_starts={cfg['local_starts']!r} but no local start means; "
                                 "the file is incomplete")
        try:
            S = {k: tensors[f"policy.{k}"].to(DTYPE) for k in PolicyPosterior.FIELDS}
            self.posteriors = [PolicyPosterior(**{k: S[k][m] for k in PolicyPosterior.FIELDS})
                               for m in range(self.n_frames)]
            self.relevance_export = {k: tensors[f"relevance.{k}"].to(DTYPE) for k in ("Z", "lengthscale", "outputscale", "a")}
            self.train_states = [tensors[f"train_states.{m}"].to(DTYPE) for m in range(self.n_frames)]
            self.train_extras = tensors["train_extras"].to(DTYPE)
        except KeyError as e:
            raise SkillFileError(f"{path} lacks tensor {e}; the file is incomplete") from None
        self._stack()
        self._fitted = True
        return self

    @property
    def keypoints(self) -> np.ndarray:
        """Common keypoint progress of each frame (M,)."""
        self._check()
        return self.common_keypoints


class _BridgeState:
    """A `TransitBridge` during one batched rollout: its end state in each configuration's global
    coordinates, and each configuration's curve (start, tangents, start phase) once it has entered."""

    def __init__(self, bridge: TransitBridge, O, R):
        self.bridge = bridge
        Rb = R[:, bridge.frame]                                                  # (B, d, d)
        self.end = O[:, bridge.frame] + Rb @ torch.as_tensor(bridge.end_position, dtype=DTYPE)
        self.end_heading = Rb @ torch.as_tensor(bridge.end_heading, dtype=DTYPE)
        B, d = O.shape[0], O.shape[2]
        self.on = torch.zeros(B, dtype=torch.bool)
        self.start, self.m0, self.m1 = (torch.zeros(B, d, dtype=DTYPE) for _ in range(3))
        self.start_phase = torch.zeros(B, dtype=DTYPE)

    def advance(self, x, phi, new_phi, dxi, active, x_new):
        """The positions after a step from (x, phi) to `new_phi` (`x_new` the fields' own): a
        configuration whose phase enters the stretch starts the curve at x with the step's heading;
        inside it (and on the step that leaves it) the position is the curve at the stretch's
        share of progress."""
        b = self.bridge
        entering = active & (phi < b.start_phase) & (new_phi >= b.start_phase)
        if bool(entering.any()):   # the curve is fixed where a configuration enters
            heading = dxi / dxi.norm(dim=1, keepdim=True).clamp_min(1e-12)
            chord = (self.end - x).norm(dim=1, keepdim=True)
            k0, k1 = b.tangent_scales
            into = entering[:, None]
            self.start = torch.where(into, x, self.start)
            self.m0 = torch.where(into, k0 * chord * heading, self.m0)
            self.m1 = torch.where(into, k1 * chord * self.end_heading, self.m1)
            self.start_phase = torch.where(entering, phi, self.start_phase)
            self.on = self.on | entering
        inside = active & self.on
        if not bool(inside.any()):
            return x_new
        s = ((new_phi - self.start_phase) / (b.end_phase - self.start_phase)).clamp(0.0, 1.0)
        curve = hermite(s, self.start, self.end, self.m0, self.m1)
        self.on = self.on & ~(new_phi >= b.end_phase)
        return torch.where(inside[:, None], curve, x_new)


def correction_horizons(local_positions: np.ndarray, spread: float, config: TPGPConfig) -> np.ndarray:
    """The corrective augmentation's horizon (samples) for each transition of one demo in one
    frame (`corrective_augmentation`): `augment_horizon` at the frame's origin, growing to
    `augment_horizon_far` at `augment_far_distance` x `spread` and beyond. With
    `augment_horizon_to_go` f > 0, a state the demo passes before its closest approach to the
    origin, k samples ahead, gets at most max(augment_horizon, rint(f k)): a rollout pushed off the
    demo converges back onto it before the demo reaches the origin, rather than by the origin
    itself (the corner the demos turn onto a frame's approach line is kept, not cut)."""
    c = config
    near = np.minimum(1.0, np.linalg.norm(local_positions[:-1], axis=1) / (c.augment_far_distance * spread))
    horizon = np.rint(c.augment_horizon + (c.augment_horizon_far - c.augment_horizon) * near)
    if c.augment_horizon_to_go > 0:
        to_go = int(np.argmin(np.linalg.norm(local_positions, axis=1))) - np.arange(len(local_positions) - 1)
        capped = np.maximum(c.augment_horizon, np.rint(c.augment_horizon_to_go * to_go))
        horizon = np.where(to_go > 0, np.minimum(horizon, capped), horizon)
    return horizon


def _real_number(value) -> float:
    """`value` as a float if it is a real number (not a bool, str or complex) that fits one, else NaN."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return math.nan
    try:
        return float(value)
    except OverflowError:
        return math.nan


def fold_policy_demos(n_demos: int, folds: int) -> int:
    """How many demos the smallest fold model of ``fit(demos)`` trains its policies on
    when `n_demos` are cross-fitted over `folds` folds (it needs at least 2)."""
    return n_demos - math.ceil(n_demos / folds)


def _min_demos_for_folds(k: int) -> int:
    n = 2
    while fold_policy_demos(n, k) < 2:
        n += 1
    return n


def _progress(iterable, desc):
    from tqdm import tqdm
    return tqdm(iterable, desc=desc, leave=False)
