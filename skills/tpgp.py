"""Task-Parameterised Gaussian Processes (TPGP), Sec. III of the paper.

    skill = TPGP(seed=0).fit(demos)                    # relevance cross-fitted over the demos
    skill = TPGP(seed=0).fit(policy_demos, relevance_demos)   # the paper's split
    out = skill.rollout(start, frames)                 # one RolloutResult
    outs = skill.rollout(starts, frame_lists)          # (B, d), B lists -> list of B results
    skill.save("skill.pt"); skill = TPGP.load("skill.pt")

The pipeline, one module a stage: keypoint alignment (`skills.alignment`, eq. 3-5) -> one local
GP policy per frame on ``[xi_local, phi] -> [Delta xi_local, Delta phi]`` with corrective data
augmentation (`skills.policy`, eq. 6-10) -> the frame relevance GP trained on demos the policies
did not see (`skills.relevance`, eq. 11-15) -> rollouts that fuse the frames' predictions with
the variance minimisation term (`skills.rollout`), optionally bridging the stretches between
keypoints (`skills.transit`).
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import replace

import numpy as np
import torch

from .alignment import align_keypoints
from .augmentation import policy_data
from .demos import Demonstration, validate_demonstrations
from .errors import DemonstrationError, SkillError, SkillFileError
from .frames import Frame, check_frame_list
from .metrics import frechet_distances
from .options import FLAT, TPGPConfig, make_config  # noqa: F401  (TPGPConfig and FLAT read from here too)
from .policy import DTYPE, LocalPolicy, PolicyPosterior, StackedPolicies, transitions
from .relevance import FrameRelevance
from .rollout import FUSIONS, RolloutModel, windowed_relevance_data
from .skillfile import FORMAT, FORMAT_VERSION, load_parts, read_skill_file, write_skill_file  # noqa: F401
from .transit import learn_bridges

# relevance_delay="auto": the delays (fractions of progress) tried on held-out demos
RELEVANCE_DELAYS = tuple(round(float(v), 2) for v in np.arange(-0.04, 0.2001, 0.02))
#: the relevance windows ``relevance_window="auto"`` chooses from (shares of progress; 0: single steps)
RELEVANCE_WINDOWS = (0.0, 0.05)


class TPGP:
    """A multi-frame skill learned from demonstrations (Sec. III).

    ``TPGP(seed=0, variance_minimisation=True, beta=2.0, **options)``: every option by its flat
    name (`FLAT`; the stage dataclasses `PolicyConfig`, `AugmentationConfig`, `RelevanceConfig`
    and `RolloutConfig` say what each does, its units and its default). The presets in
    ``skills/presets`` (`skills.config`) name the paper's configuration.
    """

    def __init__(self, seed: int = 0, variance_minimisation: bool = True, beta: float = 2.0, **options):
        self.config = make_config(seed=seed, variance_minimisation=variance_minimisation, beta=beta, **options)
        # whether the rollouts follow the bridges (with "auto": chosen by `fit`)
        self.transit_bridge_ = self.config.rollout.transit_bridge is True
        self._fitted = False

    @property
    def fusion(self):
        return FUSIONS[self.config.rollout.fusion]

    # ---------------------------------------------------------------------------------
    # training
    # ---------------------------------------------------------------------------------
    def fit(self, policy_demos, relevance_demos=None) -> "TPGP":
        """Train on `policy_demos` (local policies) and `relevance_demos` (the frame relevance,
        demos the policies do not see). Returns self; stage times in ``self.timings``.

        With ``relevance_demos=None`` the relevance is cross-fitted: the policies train on all the
        demos, and the relevance on every one of them as predicted by policies conditioned on the
        other `relevance_folds` - 1 folds alone (so, as in the paper, on demos those policies did not
        see): the trained policies' kernels, noise and inducing points, q(u) optimal on those folds."""
        c = self.config
        # a refit starts afresh: until it succeeds the object is untrained
        self._fitted = False
        self.__dict__.pop("_trees", None)
        policy_demos = validate_demonstrations(policy_demos, what="policy demonstrations", min_count=2)
        p0 = policy_demos[0]
        if relevance_demos is not None:
            relevance_demos = validate_demonstrations(relevance_demos, what="relevance demonstrations", min_count=1)
            r0 = relevance_demos[0]
            if (p0.dim, p0.n_frames, sorted(p0.extras)) != (r0.dim, r0.n_frames, sorted(r0.extras)):
                raise DemonstrationError(
                    f"relevance demos ({r0.dim}-D, {r0.n_frames} frames, extras {sorted(r0.extras)}) differ from the "
                    f"policy demos ({p0.dim}-D, {p0.n_frames} frames, extras {sorted(p0.extras)}); record both sets alike")
        elif fold_policy_demos(len(policy_demos), c.relevance_folds) < 2:
            k = c.relevance_folds
            raise DemonstrationError(
                f"cross-fitting the relevance over {k} folds of {len(policy_demos)} demonstrations leaves fewer than "
                f"2 demos to train a fold's policies on; pass at least {_min_demos_for_folds(k)} demos, fewer "
                "relevance_folds, or separate relevance_demos")
        self.dim, self.n_frames = p0.dim, p0.n_frames
        progress = _progress if c.progress else None
        t0 = time.perf_counter()
        self.alignment = align_keypoints(policy_demos, tolerance=c.keypoint_tolerance)
        aligned = self.alignment.demos
        self.common_keypoints = np.asarray(self.alignment.common, dtype=float)
        self.bridges = learn_bridges(aligned, self.common_keypoints) if self._learns_bridges() else []
        self.mean_steps = float(np.mean([dm.n_samples for dm in aligned]))
        t1 = time.perf_counter()
        train_states = self._fit_policies(aligned, progress)
        t2 = time.perf_counter()
        if relevance_demos is not None:
            held = align_keypoints(relevance_demos, reference=policy_demos, common=self.alignment.common,
                                   tolerance=c.keypoint_tolerance).demos
            data, self.relevance_folds_ = self.fusion.relevance_data(self, held), None
            cases = [(self, relevance_demos)]
        else:
            data, self.relevance_folds_, cases = self._cross_fitted_relevance_data(policy_demos, progress)
        t3 = time.perf_counter()
        t_relevance, t_select = self._fit_relevance(data, cases, progress)
        del cases   # the fold models, if any
        self.timings = {"alignment_s": t1 - t0, "local_policies_s": t2 - t1, "relevance_s": t_relevance,
                        "relevance_delay_s": t_select}
        if relevance_demos is None:
            self.timings["relevance_folds_s"] = t3 - t2
        # training points for the extras (Sec. V): states per frame, extras rows
        self.extra_names = sorted(p0.extras)
        self.extra_widths = [p0.extras[n].shape[1] for n in self.extra_names]
        self.train_states = [torch.as_tensor(s, dtype=DTYPE) for s in train_states]
        self.train_extras = torch.as_tensor(np.concatenate(
            [np.concatenate([dm.extras[n] for n in self.extra_names], axis=1) for dm in aligned]), dtype=DTYPE) \
            if self.extra_names else torch.zeros((len(train_states[0]), 0), dtype=DTYPE)
        self._fitted = True
        return self

    def _fit_relevance(self, data, cases, progress=None) -> tuple[float, float]:
        """The relevance GP on `data` (eq. 12-15; the step fusion's compared over `relevance_window`,
        with "auto" one GP per window of `RELEVANCE_WINDOWS`), then the delay, bridges and window
        whose rollouts of `cases` come closest to their held-out demos. Returns the seconds spent
        training the relevance and choosing."""
        c = self.config
        window = c.relevance.window if self.fusion.name == "step" else 0.0   # the position fusion compares positions
        fits, t_relevance, t_select = [], 0.0, 0.0
        for w in (RELEVANCE_WINDOWS if window == "auto" else (float(window),)):
            t = time.perf_counter()
            phases, mus, covs, targets = windowed_relevance_data(data, w)
            model = FrameRelevance(self.n_frames, c.relevance, seed=c.seed)
            model.fit(np.concatenate(phases), np.concatenate(mus), np.concatenate(covs), np.concatenate(targets),
                      progress=(lambda it: progress(it, "frame relevance")) if progress else None)
            export = model.export()
            t_relevance += time.perf_counter() - t
            t = time.perf_counter()
            if self._selects():
                with torch.inference_mode():
                    chosen = self._select_rollout(cases, export)
            else:
                chosen = (self.transit_bridge_, float(c.rollout.relevance_delay), None, None, None)
            t_select += time.perf_counter() - t
            fits.append((w, model, export, chosen))
        scores = [chosen[4] for *_, chosen in fits]
        k = int(np.argmin(scores)) if window == "auto" else 0   # ties: the first (single steps)
        self.relevance_window_scores = dict(zip(RELEVANCE_WINDOWS, scores)) if window == "auto" else None
        self.relevance_window_, self.relevance_model, self.relevance_export, chosen = fits[k]
        self.transit_bridge_, self.relevance_delay_, self.relevance_delay_scores, self.bridge_scores = chosen[:4]
        return t_relevance, t_select

    def _learns_bridges(self) -> bool:
        """Bridges are learned where the rollout may follow them (the step fusion only)."""
        ro = self.config.rollout
        return ro.transit_bridge is not False and ro.fusion == "step"

    def _fit_policies(self, aligned, progress=None, condition_on=None) -> list[np.ndarray]:
        """Eq. (6)-(10) on aligned demos: per frame, the demos' transitions and augmentation
        (`skills.augmentation.policy_data`) -> one `LocalPolicy`, all frames trained together
        (with `condition_on`, another skill's trained policies conditioned on these data instead).
        Returns each frame's real states (for the extras)."""
        c = self.config
        torch.manual_seed(c.seed)
        rng = np.random.default_rng(c.seed)
        M = self.n_frames
        # where the demos begin in each frame, and the frame in which they begin most consistently
        starts = np.stack([[dm.local_positions(m)[0] for m in range(M)] for dm in aligned])       # (N, M, d)
        self.local_start_means = starts.mean(0)
        self.start_frame = int(np.argmin(np.linalg.norm(starts - self.local_start_means, axis=-1).mean(0)))
        self.policies, train_states, data = [], [], []
        for m in range(M):
            local = [dm.local_positions(m) for dm in aligned]
            X, Y = policy_data(local, [dm.phase for dm in aligned], c.augmentation, rng)
            data.append((X, Y))
            train_states.append(np.concatenate([np.concatenate([loc, dm.phase[:, None]], axis=1)
                                                for loc, dm in zip(local, aligned)]))
        if condition_on is not None:
            self.policies = None
            self.posteriors = LocalPolicy.condition_many(condition_on, data)
        else:
            for m, (X, Y) in enumerate(data):
                policy = LocalPolicy(c.policy, seed=c.seed + 101 * m)
                policy._prepare(X, Y)
                self.policies.append(policy)
            # all frames in one batched model: one ELBO step trains every frame's policy
            LocalPolicy.fit_many(self.policies, progress=(lambda it: progress(it, f"local policies ({M} frames)"))
                                 if progress else None)
            self.posteriors = [p.posterior() for p in self.policies]
        self.stacked = StackedPolicies(self.posteriors, self.dim)
        return train_states

    def _cross_fitted_relevance_data(self, demos, progress=None):
        """Relevance data for ``fit(demos)``: the demos in `relevance_folds` seeded folds, each
        predicted by this skill's policies conditioned on the other folds' data alone (same options;
        no second training), all aligned on this skill's common keypoints. Returns the data, the
        folds (demo indices) and, where `fit` chooses the rollout's variant, (fold model, held-out
        demos) pairs (else an empty list)."""
        c = self.config
        common = self.alignment.common
        order = np.random.default_rng([c.seed, 3]).permutation(len(demos))
        folds = [sorted(f.tolist()) for f in np.array_split(order, min(c.relevance_folds, len(demos)))]
        data, cases = ([], [], [], []), []
        for held in (folds if progress is None else progress(folds, f"relevance folds ({len(folds)})")):
            train = [demos[i] for i in range(len(demos)) if i not in held]
            sub = TPGP(**{**self.config.flat(), "progress": False})
            sub.dim, sub.n_frames, sub.mean_steps = self.dim, self.n_frames, self.mean_steps
            sub.common_keypoints = common
            sub_aligned = align_keypoints(train, common=common, tolerance=c.keypoint_tolerance).demos
            sub.bridges = learn_bridges(sub_aligned, common) if self._learns_bridges() else []
            sub._fit_policies(sub_aligned, condition_on=self.policies)
            held_aligned = align_keypoints([demos[i] for i in held], reference=train, common=common,
                                           tolerance=c.keypoint_tolerance).demos
            for acc, part in zip(data, self.fusion.relevance_data(sub, held_aligned)):
                acc.extend(part)
            if self._selects():   # kept to choose the rollout's variant on held-out demos
                sub.policies = None   # (only the posteriors roll out: drop the training data)
                cases.append((sub, [demos[i] for i in held]))
        return data, folds, cases

    def _selects(self) -> bool:
        """Whether `fit` chooses the relevance delay, the bridges or the relevance window by rollouts
        on held-out demos."""
        ro = self.config.rollout
        return ro.relevance_delay == "auto" or ro.transit_bridge == "auto" or self.config.relevance.window == "auto"

    def _select_rollout(self, cases, relevance=None):
        """The bridges (``transit_bridge="auto"``: on or off) and the relevance delay
        (``relevance_delay="auto"``: one of `RELEVANCE_DELAYS`) whose rollouts come closest (mean
        discrete Frechet distance) to demos the rolling-out policies did not see: each fold's held-out
        demos under its policies, or the relevance demos under this skill's. The rollouts take the
        variance minimisation term whatever `variance_minimisation` says, so the choice is the same
        for the ablation. Ties keep the bridges off and the smallest |delay|. `relevance`: the
        relevance GP's export to roll out with (default this skill's). Returns (bridges on, delay,
        {delay: score} or None, {bridges on: score} or None, the chosen pair's score)."""
        ro = self.config.rollout
        relevance = self.relevance_export if relevance is None else relevance
        choose = ro.transit_bridge == "auto" and ro.fusion == "step"   # the position fusion has no bridges
        options = (False, True) if choose else (ro.transit_bridge is True,)
        delays = sorted(RELEVANCE_DELAYS if ro.relevance_delay == "auto" else (float(ro.relevance_delay),), key=abs)
        setups = [(np.stack([dm.positions[0] for dm in demos]), [list(dm.frames) for dm in demos])
                  for _, demos in cases]
        table = {}
        for on in options:
            models = [model._rollout_model(relevance=relevance, delay=0.0, bridges_on=on)
                      for model, _ in cases]
            # the position fusion's local rollouts do not depend on the relevance: made once
            local = [model.fusion.local(model, rm, starts, frames, None, True)
                     for (model, _), rm, (starts, frames) in zip(cases, models, setups)]
            dists = {delay: [] for delay in delays}
            for (model, demos), rm, (starts, frames), loc in zip(cases, models, setups, local):
                if ro.fusion == "step":   # every delay in one batched rollout
                    n = len(demos)
                    rm.delay = torch.as_tensor(np.repeat(delays, n), dtype=DTYPE)
                    res = model.fusion.rollout(model, rm, np.tile(starts, (len(delays), 1)), frames * len(delays),
                                               None, True)
                    d_all = frechet_distances([dm.positions for dm in demos] * len(delays), [r.positions for r in res])
                    for k, delay in enumerate(delays):
                        dists[delay] += d_all[k * n:(k + 1) * n].tolist()
                    continue
                for delay in delays:
                    rm.delay = delay
                    res = model.fusion.rollout(model, rm, starts, frames, None, True, local=loc)
                    dists[delay] += frechet_distances([dm.positions for dm in demos],
                                                      [r.positions for r in res]).tolist()
            scores = {delay: float(np.mean(v)) for delay, v in dists.items()}
            best = min(scores, key=scores.get)   # dicts keep order: the first minimum is the smallest delay
            table[on] = (best, scores)
        on = min(table, key=lambda k: table[k][1][table[k][0]])   # False first: ties keep the bridges off
        delay, scores = table[on]
        return (on, delay, scores if ro.relevance_delay == "auto" else None,
                {k: sc[d] for k, (d, sc) in table.items()} if choose else None, scores[delay])

    def _global_predictions(self, demo: Demonstration):
        """Each frame's predicted transition and covariance at the demo's states, in the global
        frame: mu (T-1, M, d) (eq. 13 terms) and cov (T-1, M, d, d) (eq. 14, latent plus noise)."""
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

    def _rollout_model(self, relevance=None, delay=None, bridges_on=None) -> RolloutModel:
        """This skill's rollout: its relevance, delay and bridges unless others are given (the
        stacked policies' buffers are shared: one rollout at a time)."""
        relevance = getattr(self, "relevance_export", None) if relevance is None else relevance
        delay = getattr(self, "relevance_delay_", 0.0) if delay is None else delay
        on = self.transit_bridge_ if bridges_on is None else bridges_on
        return RolloutModel(self.stacked, relevance, float(delay), self.bridges if on else [], self.mean_steps,
                            self.config.rollout)

    def relevance(self, phase) -> np.ndarray:
        """Frame relevance weights alpha(phi) (eq. 11) as the rollouts use them (delayed by
        ``relevance_delay_``): phase (N,) -> (N, M)."""
        self._check()
        with torch.no_grad():
            return self._rollout_model().alpha(torch.as_tensor(np.asarray(phase, float).reshape(-1),
                                                               dtype=DTYPE)).numpy()

    def step_field(self, positions, phase, frames, variance_minimisation=None):
        """The rollout's step at given states for one configuration (the field; with bridges the
        rollout follows ``self.bridges`` between keypoints instead). positions (N, d), phase (N,),
        frames: M Frames -> dict with the global step ``dxi`` (N, d), ``dphi`` (N,), the per-frame
        local ``mu`` (M, N, d) and ``risk`` (M, N, d) terms, and ``alpha`` (N, M)."""
        self._check()
        frames = self._check_frames(frames, "frames")
        n = len(positions)
        O = torch.as_tensor(np.stack([f.origin for f in frames]), dtype=DTYPE)[None].expand(n, -1, -1)
        R = torch.as_tensor(np.stack([f.rotation for f in frames]), dtype=DTYPE)[None].expand(n, -1, -1, -1)
        vm = self.config.rollout.variance_minimisation if variance_minimisation is None else variance_minimisation
        dxi, dphi, alpha, mu, risk, _ = self._rollout_model().step(
            torch.as_tensor(np.asarray(positions, float), dtype=DTYPE),
            torch.as_tensor(np.asarray(phase, float), dtype=DTYPE), O, R, vm)
        return {"dxi": dxi.numpy(), "dphi": dphi.numpy(), "alpha": alpha.numpy(), "mu": mu.numpy(),
                "risk": risk.numpy()}

    def local_step(self, frame: int, local_positions, phase, variance_minimisation: bool | None = None) -> np.ndarray:
        """Frame `frame`'s own step ``mu + risk`` (local coordinates) at local positions (N, d) and
        progress (N,) or a scalar: (N, d). Used for Fig. 4."""
        self._check()
        if not 0 <= int(frame) < self.n_frames:
            raise SkillError(f"frame {frame} does not exist; this skill has frames 0..{self.n_frames - 1}")
        pos = np.asarray(local_positions, float)
        phase = np.array(np.broadcast_to(np.asarray(phase, float), (len(pos),)))
        field = self.step_field(pos, phase, [Frame.identity(self.dim)] * self.n_frames, variance_minimisation)
        return field["mu"][frame] + field["risk"][frame]

    def _check_frames(self, frames, what):
        return check_frame_list(frames, self.n_frames, self.dim, what)

    def with_variance_minimisation(self, enabled: bool) -> "TPGP":
        """The same trained skill rolled out with (True) or without (False) the variance
        minimisation term: the paper's ablation without a second fit. Only with the step fusion,
        whose training never uses the term (with ``fusion="position"`` the relevance is trained on
        local rollouts made with it: fit again)."""
        self._check()
        if not isinstance(enabled, (bool, np.bool_)):
            raise SkillError(f"enabled = {enabled!r}; pass True or False")
        if self.config.rollout.fusion != "step":
            raise SkillError(f"with_variance_minimisation needs fusion='step'; with fusion="
                             f"{self.config.rollout.fusion!r} the relevance depends on the term: fit "
                             "TPGP(variance_minimisation=...) again")
        twin = copy.copy(self)
        twin.__dict__.pop("_trees", None)
        twin.stacked = StackedPolicies(self.posteriors, self.dim)   # its own buffers
        twin.config = replace(self.config, rollout=replace(self.config.rollout, variance_minimisation=bool(enabled)))
        return twin

    def rollout(self, start, frames, max_steps: int | None = None, variance_minimisation: bool | None = None,
                start_phase=0.0):
        """Generate the skill from `start` under `frames` (Sec. III, rollout): steps
        ``x <- x + sum_m alpha_m(phi) [R_m (mu_m + risk_m); Delta phi_m]`` until phi reaches 1 (the
        last step clamped to phi = 1), many configurations at once (`skills.rollout`).

        Args:
            start: (d,) start position, or (B, d) for B configurations.
            frames: list of M `Frame`, or for batched starts a list of B such lists.
            max_steps: step limit (default: `max_steps_factor` x mean demo length).
            variance_minimisation: override the skill's setting for this call.
            start_phase: the progress phi (0-1; one per start, or one for all) to go on from: the
                rest of the skill from a state reached part-way (re-planning after a frame moved).

        Returns a `RolloutResult` (or a list of B): positions (T, d), phase (T,), relevance (T, M),
        std (T, d), the extras of the most correlated training point at each step, `reached_end`.
        """
        self._check()
        start = np.asarray(start, dtype=float)
        single = start.ndim == 1
        starts, frame_lists = (start[None], [frames]) if single else (start, list(frames))
        if starts.ndim != 2 or starts.shape[1] != self.dim:
            raise SkillError(f"start has shape {start.shape}; pass ({self.dim},) or (B, {self.dim})")
        if not np.all(np.isfinite(starts)):
            raise SkillError("start contains NaN or inf")
        if len(frame_lists) != len(starts):
            raise SkillError(f"{len(starts)} starts but {len(frame_lists)} frame lists; pass one list of frames per start")
        frame_lists = [self._check_frames(fl, f"configuration {b}") for b, fl in enumerate(frame_lists)]
        if max_steps is not None and int(max_steps) < 1:
            raise SkillError(f"max_steps = {max_steps}; pass at least 1 (or None for the default)")
        vm = self.config.rollout.variance_minimisation if variance_minimisation is None else bool(variance_minimisation)
        try:
            phase0 = np.broadcast_to(np.asarray(start_phase, dtype=float), (len(starts),))
        except (TypeError, ValueError):
            phase0 = None
        if phase0 is None or not np.all((phase0 >= 0.0) & (phase0 < 1.0)):
            raise SkillError(f"start_phase = {start_phase!r}; pass a progress in [0, 1), one for all starts or one each")
        with torch.inference_mode():  # no autograd bookkeeping per step: the same numbers, ~15 % faster
            results = self.fusion.rollout(self, self._rollout_model(), starts, frame_lists, max_steps, vm,
                                          phase0=phase0 if phase0.any() else None)
        for b, res in enumerate(results):
            if not np.all(np.isfinite(res.positions)):
                # only a skill whose numbers are far out of range (or such a start or frame) overflows
                raise SkillError(f"configuration {b}: the rollout reached a non-finite position (an overflow); the "
                                 "skill's numbers, or the start and frames, are far out of range: train the skill "
                                 "again or pass a start and frames in the demos' range")
        self._attach_extras(results, frame_lists)
        return results[0] if single else results

    def _local_rollouts(self, starts, frame_lists, phases, max_steps=None, vm=None):
        """Each frame's own rollout (`skills.rollout.PositionFusion.local_rollouts`)."""
        return FUSIONS["position"].local_rollouts(self, self._rollout_model(), starts, frame_lists, phases,
                                                  max_steps, vm)

    def _position_grid(self) -> np.ndarray:
        """The progress values at which ``fusion="position"`` blends the local rollouts."""
        return np.linspace(0.0, 1.0, max(2, int(round(self.mean_steps))))

    def _attach_extras(self, results, frame_lists):
        """Sec. V: at each step, the extras of the training point most correlated (Matern-5/2
        correlation of the position outputs' kernels, lengthscales averaged geometrically) with the
        state under the most relevant frame's local policy; also records which point that was."""
        d = self.dim
        for res, frames in zip(results, frame_lists):
            best = np.argmax(res.relevance, axis=1)
            matched = np.zeros(len(res), dtype=np.int64)
            for m in np.unique(best):
                sel = np.flatnonzero(best == m)
                post = self.posteriors[m]
                ell = torch.exp(torch.log(post.lengthscale[:d]).mean(0)) * post.x_scale     # (D,) physical
                q = np.concatenate([frames[m].to_local(res.positions[sel]), res.phase[sel, None]], axis=1) / ell.numpy()
                # the Matern correlation falls monotonically with the scaled distance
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

    @property
    def keypoints(self) -> np.ndarray:
        """Common keypoint progress of each frame (M,)."""
        self._check()
        return self.common_keypoints

    # ---------------------------------------------------------------------------------
    # persistence (`skills.skillfile`: safetensors + one JSON header, no pickle)
    # ---------------------------------------------------------------------------------
    def save(self, path) -> None:
        """Write the trained skill to `path`: a safetensors file of its plain tensors with a JSON
        header (format version 4, `skills.skillfile`)."""
        self._check()
        tensors = {f"policy.{k}": v for k, v in self.stacked.S.items()}
        tensors.update({f"relevance.{k}": v for k, v in self.relevance_export.items()})
        tensors.update({f"train_states.{m}": s for m, s in enumerate(self.train_states)})
        tensors["train_extras"] = self.train_extras
        meta = {"format": FORMAT, "version": FORMAT_VERSION, "config": self.config.flat(), "dim": self.dim,
                "n_frames": self.n_frames, "mean_steps": self.mean_steps, "extra_names": self.extra_names,
                "extra_widths": self.extra_widths, "common_keypoints": self.keypoints.tolist(),
                "local_start_means": self.local_start_means.tolist(), "start_frame": self.start_frame,
                "relevance_delay": self.relevance_delay_, "transit_bridge": bool(self.transit_bridge_),
                "bridges": [b.to_json() for b in self.bridges],
                "relevance_delay_scores": None if self.relevance_delay_scores is None
                else [[k, v] for k, v in self.relevance_delay_scores.items()],
                "bridge_scores": None if self.bridge_scores is None
                else [[bool(k), v] for k, v in self.bridge_scores.items()],
                "relevance_window": self.relevance_window_,
                "relevance_window_scores": None if self.relevance_window_scores is None
                else [[k, v] for k, v in self.relevance_window_scores.items()],
                "timings": getattr(self, "timings", {})}
        write_skill_file(path, json.dumps(meta, default=_json_scalar), tensors)

    @classmethod
    def load(cls, path) -> "TPGP":
        """Read a skill written by `save`; it gives the same rollouts. Refuses anything else, an
        earlier format version included, with a `SkillFileError` that says what it found: every
        entry is checked before the skill is built, and nothing in the file is ever run."""
        meta, v = load_parts(path)
        config = meta.get("config")
        if not isinstance(config, dict) or not all(isinstance(k, str) for k in config):
            raise SkillFileError(f"{path} holds a malformed skill ('config' is {type(config).__name__}, not an "
                                 "object of TPGP options); train the skill again from its demonstrations and save it")
        try:
            self = cls(**config)
        except SkillError as e:
            raise SkillFileError(f"{path} holds a malformed skill ({e}); train the skill again from its "
                                 "demonstrations and save it") from None
        self.dim, self.n_frames, self.mean_steps = v["dim"], v["n_frames"], v["mean_steps"]
        self.extra_names, self.extra_widths = v["extra_names"], v["extra_widths"]
        self.common_keypoints = v["common_keypoints"]
        self.bridges = v["bridges"]
        self.transit_bridge_ = v["transit_bridge"]
        self.timings = v["timings"]
        self.relevance_delay_ = v["relevance_delay"]
        self.relevance_delay_scores, self.bridge_scores = v["relevance_delay_scores"], v["bridge_scores"]
        self.relevance_window_, self.relevance_window_scores = v["relevance_window"], v["relevance_window_scores"]
        self.local_start_means = v["local_start_means"]
        self.start_frame = v["start_frame"]
        t = {k: x.to(DTYPE) for k, x in v["tensors"].items()}
        self.posteriors = [PolicyPosterior(**{k: t[f"policy.{k}"][m] for k in PolicyPosterior.FIELDS})
                           for m in range(self.n_frames)]
        self.relevance_export = {k: t[f"relevance.{k}"] for k in ("Z", "lengthscale", "outputscale", "a")}
        self.train_states = [t[f"train_states.{m}"] for m in range(self.n_frames)]
        self.train_extras = t["train_extras"]
        self.stacked = StackedPolicies(self.posteriors, self.dim)
        self._fitted = True
        return self


def _json_scalar(value):
    """A NumPy scalar as the plain Python number JSON can hold (`json.dumps` default)."""
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def fold_policy_demos(n_demos: int, folds: int) -> int:
    """How many demos the smallest fold model of ``fit(demos)`` trains its policies on when
    `n_demos` are cross-fitted over `folds` folds, at most one per demo (it needs at least 2)."""
    return n_demos - math.ceil(n_demos / max(1, min(folds, n_demos)))


def _min_demos_for_folds(k: int) -> int:
    n = 2
    while fold_policy_demos(n, k) < 2:
        n += 1
    return n


def _progress(iterable, desc):
    from tqdm import tqdm
    return tqdm(iterable, desc=desc, leave=False)
