"""TPGP's rollout (Sec. III-C and III-D): the frames' local steps, the variance minimisation term,
their relevance-weighted sum in the global frame, integrated over progress for many
configurations at once; and the two ways of fusing the frames (`StepFusion`, the paper's eq. 13,
and `PositionFusion`, each frame's own rollout blended in position).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .policy import DTYPE, StackedPolicies
from .relevance import relevance_weights
from .result import RolloutResult
from .transit import TransitBridge, hermite


@dataclass(frozen=True)
class RolloutConfig:
    """How a trained skill generates motion."""

    variance_minimisation: bool = True  # the variance minimisation term (Sec. III-C); False: the paper's ablation
    beta: float = 2.0                   # its gain
    # beyond the paper (0 is its term): the term acts on the latent variance above this fraction of
    # each position output's prior; a sparse GP's variance does not vanish on its own demos
    risk_variance_floor: float = 0.3
    gradient_floor: float = 0.05        # smooth normalisation of the term's direction where the variance is flat
    max_steps_factor: float = 3.0       # a rollout stops after this many times the mean demo length
    # beyond the paper: delay of the learned relevance in progress, or "auto" (the delay whose
    # rollouts come closest to held-out demos)
    relevance_delay: float | str = "auto"
    # beyond the paper: between consecutive keypoints follow cubic bridges to end states learned in
    # the next keypoint's frame (`skills.transit`); "auto": only where held-out rollouts come closer
    transit_bridge: bool | str = "auto"
    fusion: str = "step"                # "step" (eq. 13) or "position" (each frame's own rollout, blended)
    local_starts: str = "start"         # position fusion: every frame's rollout from the start, or "frames"


@dataclass
class RolloutModel:
    """What a rollout needs of a trained skill: the stacked policies, the exported relevance and its
    delay (a number, or a tensor of one per configuration), the bridges it follows (none: the
    fields' own steps) and the mean demo length."""

    policies: StackedPolicies
    relevance: dict
    delay: float | torch.Tensor
    bridges: list
    mean_steps: float
    config: RolloutConfig

    def __post_init__(self):
        c, d = self.config, self.policies.dim
        floor = c.risk_variance_floor
        self.var_floor = None if floor == 0 else (floor * self.policies.prior)[:, None, :]     # (M, 1, d)
        self.n_frames = len(self.policies.posteriors)
        self.dim = d

    def alpha(self, phi: torch.Tensor) -> torch.Tensor:
        """The relevance weights at progress phi (N,), delayed by `delay` (a number, or one per
        configuration (N,)) -> (N, M)."""
        delay = self.delay
        if isinstance(delay, torch.Tensor) or delay:
            phi = (phi - delay).clamp(0.0, 1.0)
        return relevance_weights(self.relevance, phi)

    def step(self, x, phi, O, R, variance_minimisation, weights=None):
        """One step for B configurations: x (B, d), phi (B,), O (B, M, d), R (B, M, d, d); `weights`
        (B, M) replaces the relevance (one-hot for one frame's own rollout). Returns dxi (B, d), dphi
        (B,), alpha (B, M), local mu (M, B, d), local risk (M, B, d), global std (B, d).

        Per frame m: the local state ``[R_m^T (x - o_m), phi]``, the posterior mean and latent
        variance (eq. 10), the variance minimisation term
        ``-beta sigma_i grad sigma^2 / ||grad sigma^2||`` (sigma_i^2 above the floor), then the
        relevance-weighted sum of ``R_m (mu_m + risk_m)`` (eq. 13) and of the progress steps."""
        d, c = self.dim, self.config
        Rm = R.transpose(0, 1)                                                     # (M, B, d, d)
        local = (Rm * (x[None, :, :] - O.transpose(0, 1))[..., :, None]).sum(-2)  # R^T (x - o), (M, B, d)
        states = torch.cat([local, phi[None, :, None].expand(self.n_frames, -1, 1)], dim=-1)
        mean, var_xi, grad = self.policies.predict(states, grad=variance_minimisation)
        mu = mean[..., :d]
        if variance_minimisation:
            floor = (c.gradient_floor * self.policies.grad_scale)[:, None, None]
            direction = grad / torch.sqrt((grad * grad).sum(-1, keepdim=True) + floor**2)
            var_risk = var_xi if self.var_floor is None else (var_xi - self.var_floor).clamp_min(0.0)
            risk = -c.beta * var_risk.sqrt() * direction                            # (M, B, d)
        else:
            risk = torch.zeros_like(mu)
        alpha = self.alpha(phi) if weights is None else weights                     # (B, M)
        w = alpha.T[..., None]                                                     # (M, B, 1)
        dxi = (w * (Rm * (mu + risk)[..., None, :]).sum(-1)).sum(0)
        dphi = (alpha * mean[..., d].T).sum(1)
        std = torch.sqrt((w * (Rm * Rm * var_xi[..., None, :]).sum(-1)).sum(0))  # diag of sum alpha R var R^T
        return dxi, dphi, alpha, mu, risk, std

    def integrate(self, x, O, R, max_steps, vm, weights=None, phase0=None):
        """Step B configurations until phi reaches 1 or `max_steps` (None: `max_steps_factor` x the
        mean demo length), from progress `phase0` (B,; default 0). Returns positions (B, T, d),
        phases (B, T), weights (B, T, M), stds (B, T, d), each configuration's length (B,) and
        whether it reached phi = 1 (B,)."""
        max_steps = int(max_steps or math.ceil(self.config.max_steps_factor * self.mean_steps))
        B = x.shape[0]
        phi = torch.zeros(B, dtype=DTYPE) if phase0 is None else torch.tensor(np.array(phase0, dtype=float), dtype=DTYPE)
        xs, phis, alphas, stds = [x.clone()], [phi.clone()], [], []
        done = torch.zeros(B, dtype=torch.bool)
        length = torch.full((B,), max_steps + 1, dtype=torch.long)
        bridges = [BridgeState(b, O, R) for b in self.bridges] if weights is None else []
        for step in range(max_steps):
            dxi, dphi, alpha, _, _, std = self.step(x, phi, O, R, vm, weights)
            alphas.append(alpha), stds.append(std)
            active = ~done
            new_phi = torch.clamp(phi + dphi.clamp_min(0.0), max=1.0)
            # the last step is shortened so phi lands exactly on 1
            frac = torch.where(new_phi >= 1.0, (1.0 - phi) / (dphi.clamp_min(1e-12)), torch.ones_like(phi)).clamp(0, 1)
            x_new = x + frac[:, None] * dxi
            for bridge in bridges:
                x_new = bridge.advance(x, phi, new_phi, dxi, active, x_new)
            x = torch.where(active[:, None], x_new, x)
            phi = torch.where(active, new_phi, phi)
            xs.append(x.clone()), phis.append(phi.clone())
            finished = active & (phi >= 1.0)
            length[finished] = step + 2
            done = done | finished
            if bool(done.all()):
                break
        last = self.step(x, phi, O, R, False, weights)  # relevance and std at the final state
        alphas.append(last[2]), stds.append(last[5])
        return (torch.stack(xs, 1), torch.stack(phis, 1), torch.stack(alphas, 1), torch.stack(stds, 1),
                length, done)


class BridgeState:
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


def _frames_tensors(frame_lists):
    O = torch.as_tensor(np.array([[f.origin for f in fl] for fl in frame_lists]), dtype=DTYPE)
    R = torch.as_tensor(np.array([[f.rotation for f in fl] for fl in frame_lists]), dtype=DTYPE)
    return O, R


def _windowed(a: np.ndarray, k: int) -> np.ndarray:
    """Sums of `k` consecutive rows of `a` from each row on (fewer where the demo ends)."""
    c = np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a, axis=0)])
    n = len(a)
    return c[np.minimum(np.arange(n) + k, n)] - c[:n]


def windowed_relevance_data(data, window: float):
    """The step fusion's relevance data (per demo: phases, mu, cov, targets) compared over `window`
    of progress: each transition's recorded displacement over the next ``round(window * T)`` steps
    of its demo (T its transitions) against each frame's step predictions summed along them."""
    if window == 0:
        return data
    phases, mus, covs, targets = data
    out = ([], [], [], [])
    for ph, mu, cov, target in zip(phases, mus, covs, targets):
        k = max(1, round(window * len(target)))
        for lst, a in zip(out, (ph, _windowed(mu, k), _windowed(cov, k), _windowed(target, k))):
            lst.append(a)
    return out


class StepFusion:
    """The paper's eq. (13): one rollout whose step is the relevance-weighted sum of the frames'."""

    name = "step"

    def relevance_data(self, skill, aligned):
        """Each frame's frozen step predictions on aligned held-out demos and their recorded steps
        (eq. 12-14): lists of phases, mu (T-1, M, d), cov (T-1, M, d, d) and targets."""
        phases, mus, covs, targets = [], [], [], []
        for dm in aligned:
            mu, cov = skill._global_predictions(dm)
            phases.append(dm.phase[:-1]), mus.append(mu), covs.append(cov)
            targets.append(np.diff(dm.positions, axis=0))
        return phases, mus, covs, targets

    def local(self, skill, model, starts, frame_lists, max_steps, vm):
        return None   # nothing to make once for every relevance delay

    def rollout(self, skill, model: RolloutModel, starts, frame_lists, max_steps, vm, local=None, phase0=None):
        O, R = _frames_tensors(frame_lists)
        X, P, A, S, length, done = model.integrate(torch.as_tensor(starts, dtype=DTYPE), O, R, max_steps, vm,
                                                   phase0=phase0)
        results = []
        for b in range(len(starts)):
            n = int(min(length[b], X.shape[1]))
            results.append(RolloutResult(positions=X[b, :n].numpy().copy(), phase=P[b, :n].numpy().copy(),
                                         relevance=A[b, :n].numpy().copy(), std=S[b, :n].numpy().copy(),
                                         reached_end=bool(done[b])))
        return results


class PositionFusion:
    """Beyond the paper (after Sun et al. 2023, the paper's [17]): each frame's policy, with its
    variance minimisation term, rolled out on its own, and the rollout the relevance-weighted sum of
    those local rollouts' positions at each progress value; the relevance is trained on held-out
    demos' positions against the local rollouts from their starts."""

    name = "position"

    def relevance_data(self, skill, aligned):
        model = skill._rollout_model()
        local = self.local_rollouts(skill, model, np.stack([dm.positions[0] for dm in aligned]),
                                    [dm.frames for dm in aligned], [dm.phase for dm in aligned])
        phases, mus, covs, targets = [], [], [], []
        for dm, (pos, _, var, _) in zip(aligned, local):   # the start itself is left out: every rollout begins there
            phases.append(dm.phase[1:]), mus.append(pos[:, 1:].transpose(1, 0, 2))
            covs.append(np.einsum("mtd,de->tmde", var[:, 1:], np.eye(skill.dim)))
            targets.append(dm.positions[1:])
        return phases, mus, covs, targets

    def local(self, skill, model, starts, frame_lists, max_steps, vm):
        """The local rollouts on the blend's progress grid (they do not depend on the relevance)."""
        return self.local_rollouts(skill, model, starts, frame_lists, [skill._position_grid()] * len(starts),
                                   max_steps, vm)

    def rollout(self, skill, model: RolloutModel, starts, frame_lists, max_steps, vm, local=None, phase0=None):
        if phase0 is not None and np.any(np.asarray(phase0) != 0):
            from .errors import SkillError

            raise SkillError("a rollout from a progress other than 0 needs fusion='step' (the position fusion "
                             "blends whole local rollouts from the start)")
        grid = skill._position_grid()
        if local is None:
            local = self.local(skill, model, starts, frame_lists, max_steps, vm)
        with torch.no_grad():
            alpha = model.alpha(torch.as_tensor(grid, dtype=DTYPE)).numpy()              # (n, M)
        return [RolloutResult(positions=np.einsum("tm,mtd->td", alpha, pos), phase=grid.copy(),
                              relevance=alpha.copy(), std=np.sqrt(np.einsum("tm,mtd->td", alpha, std ** 2)),
                              reached_end=reached) for pos, std, _, reached in local]

    @staticmethod
    def local_rollouts(skill, model, starts, frame_lists, phases, max_steps=None, vm=None):
        """Each frame's policy rolled out on its own (relevance one-hot on it) from each start (B, d)
        (with ``local_starts="frames"`` every frame but the start's own from its demos' mean local
        start), read off at the progress values `phases[b]`. Returns per configuration global
        positions (M, T_b, d), step stds (M, T_b, d), position variances (M, T_b, d) (the steps'
        latent variances summed along the rollout) and whether every frame's rollout reached phi = 1."""
        M, B, d = skill.n_frames, len(starts), skill.dim
        vm = model.config.variance_minimisation if vm is None else vm
        O = np.array([[f.origin for f in fl] for fl in frame_lists])                  # (B, M, d)
        R = np.array([[f.rotation for f in fl] for fl in frame_lists])
        rep = np.repeat(np.arange(B), M)                                              # config of each replica
        weights = torch.eye(M, dtype=DTYPE).repeat(B, 1)                              # replica b*M + m: frame m
        x0 = np.asarray(starts, float)[rep].copy()
        if model.config.local_starts == "frames":
            for m in range(M):
                if m != skill.start_frame:
                    x0[m::M] = np.einsum("bij,j->bi", R[:, m], skill.local_start_means[m]) + O[:, m]
        X, P, _, S, length, done = model.integrate(
            torch.as_tensor(x0, dtype=DTYPE), torch.as_tensor(O[rep], dtype=DTYPE),
            torch.as_tensor(R[rep], dtype=DTYPE), max_steps, vm, weights)
        X, P, S, length = X.numpy(), P.numpy(), S.numpy(), length.numpy()
        out = []
        for b in range(B):
            rows = []
            for r in range(b * M, (b + 1) * M):
                n = int(min(length[r], X.shape[1]))
                ph, keep = np.unique(P[r, :n], return_index=True)    # phi never decreases; drop repeats
                acc = np.concatenate([np.zeros((1, d)), np.cumsum(S[r, :n - 1] ** 2, axis=0)])
                V = np.concatenate([X[r, :n], S[r, :n], acc], axis=1)[keep]            # (n', 3d)
                rows.append(np.stack([np.interp(phases[b], ph, V[:, k]) for k in range(3 * d)], 1))
            rows = np.stack(rows)                                                       # (M, T_b, 3d)
            out.append((rows[..., :d], rows[..., d:2 * d], rows[..., 2 * d:], bool(done[b * M:(b + 1) * M].all())))
        return out


FUSIONS = {"step": StepFusion(), "position": PositionFusion()}
