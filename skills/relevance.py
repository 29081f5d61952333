"""Frame relevance GP, trained self-supervised (Sec. III-D, eq. 11-15).

One latent GP over the progress phi per frame (eq. 11), mapped through a
softmax to relevance weights ``alpha_m(phi)`` that sum to one. It is trained on
demonstrations the local policies did not see: the frozen local policies
predict each recorded transition in their frame, the predictions go to the
global frame, and the weighted sum

    N( sum_m alpha_m R_m mu_m,  sum_m alpha_m R_m Sigma_m R_m^T )      (eq. 12-14)

must explain the recorded global transition (eq. 15). The objective is the
variational ELBO: the expected log-likelihood under q(g) (Monte-Carlo, with
fixed seeded draws) minus the KL of the inducing variables.

Flicker control (where no frame explains the data, e.g. at the start of a
new configuration, the local policies are all over-confident and wrong):

* the inducing points sit on a fixed grid over [0, 1] and the lengthscale has
  a lower bound (`min_lengthscale`, in units of phi), so the weights are
  smooth in phi and cannot switch back and forth within a short span;
* a shared, learned model-mismatch variance is added to eq. (14), so the
  comparison of frames rests on whose mean is right rather than on who is the
  vaguest;
* a small entropy penalty on the weights (`entropy_weight`) asks for one frame
  at a time: a blend of two predictors that are both wrong often fits a step
  better than either, and such blends were what made the weights wander;
* the exported weights are the softmax of the posterior *mean* (deterministic);
* the optimisation starts from each frame's own evidence per phase rather than from equal
  weights (`FrameRelevance._initialise_from_evidence`), so the smoothness and entropy terms
  cannot hold a frame that only wins the first steps of a phase for the whole phase.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .errors import DemonstrationError, SkillError
from .policy import DTYPE, JITTER, matern52


def mixture_log_likelihood(alpha: torch.Tensor, mu: torch.Tensor, cov: torch.Tensor, target: torch.Tensor,
                           mismatch: torch.Tensor | float = 0.0) -> torch.Tensor:
    """Eq. (12)-(15): log N(target | sum_m alpha_m mu_m, sum_m alpha_m cov_m + s2 I) per point.

    alpha (..., N, M), mu (N, M, d), cov (N, M, d, d), target (N, d) -> (..., N);
    `mismatch` s2 is an optional shared model-mismatch variance (0 = the paper's eq. 14)."""
    mean = (alpha.unsqueeze(-1) * mu).sum(-2)
    S = (alpha[..., None, None] * cov).sum(-3)
    S = S + mismatch * torch.eye(S.shape[-1], dtype=S.dtype)
    r = target - mean
    z2, logdet = _small_cholesky_quadratic(S, r)
    d = target.shape[-1]
    return -0.5 * z2 - 0.5 * logdet - 0.5 * d * math.log(2 * math.pi)


def _small_cholesky_quadratic(S: torch.Tensor, r: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``r^T S^-1 r`` and ``log det S`` for many small SPD matrices S (..., d, d), r (..., d).

    The Cholesky factor and the forward substitution are unrolled over the d <= 3
    entries as elementwise tensor operations: for millions of 2x2 or 3x3 blocks this is
    several times faster than the batched LAPACK calls (and their backward), and it is
    differentiable. Same result as ``torch.linalg.cholesky`` + ``solve_triangular``."""
    d = S.shape[-1]
    L = [[None] * d for _ in range(d)]
    for j in range(d):
        acc = S[..., j, j]
        for k in range(j):
            acc = acc - L[j][k] * L[j][k]
        L[j][j] = torch.sqrt(acc)
        for i in range(j + 1, d):
            acc = S[..., i, j]
            for k in range(j):
                acc = acc - L[i][k] * L[j][k]
            L[i][j] = acc / L[j][j]
    z2 = torch.zeros_like(r[..., 0])
    logdet = torch.zeros_like(r[..., 0])
    z = []
    for i in range(d):
        acc = r[..., i]
        for k in range(i):
            acc = acc - L[i][k] * z[k]
        z.append(acc / L[i][i])
        z2 = z2 + z[i] * z[i]
        logdet = logdet + 2.0 * torch.log(L[i][i])
    return z2, logdet


def _make_model(n_frames: int, n_inducing: int):
    import gpytorch

    class _RelevanceGP(gpytorch.models.ApproximateGP):
        def __init__(self):
            M = n_frames
            Z = torch.linspace(0, 1, n_inducing, dtype=DTYPE)[:, None].repeat(M, 1, 1)
            dist = gpytorch.variational.CholeskyVariationalDistribution(n_inducing, batch_shape=torch.Size([M]))
            base = gpytorch.variational.VariationalStrategy(self, Z, dist, learn_inducing_locations=False,
                                                            jitter_val=JITTER)
            # a batch of M independent GPs (one per frame), called on (M, N, 1) inputs
            super().__init__(base)
            self.mean_module = gpytorch.means.ZeroMean(batch_shape=torch.Size([M]))
            self.covar_module = gpytorch.kernels.ScaleKernel(
                gpytorch.kernels.MaternKernel(nu=2.5, batch_shape=torch.Size([M])), batch_shape=torch.Size([M]))

        def forward(self, x):
            return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))

    return _RelevanceGP()


@dataclass(frozen=True)
class RelevanceConfig:
    """The frame relevance GP (eq. 11-15)."""

    n_inducing: int = 24              # inducing points on a fixed grid over phi in [0, 1]
    iterations: int = 150             # Adam steps
    lr: float = 0.08                  # Adam's learning rate
    samples: int = 4                  # Monte-Carlo draws of q(g) for the expected log-likelihood
    min_lengthscale: float = 0.06     # lower bound of the latent GPs' lengthscale (phi units)
    # beyond the paper (0 is its eq. 15): weight w of a broad density in each step's likelihood,
    # (1 - w) eq. (12) + w N(0, (3 s)^2 I), s the steps' RMS: a step no frame predicts cannot swing the weights
    outlier_weight: float = 0.3
    # a shared, learned model-mismatch variance added to eq. (14): without it, on states unlike any
    # training state the comparison rewards the vaguest frame rather than the one whose mean is right
    learn_mismatch: bool = True
    entropy_weight: float = 0.5       # weight of the weights' mean entropy in the loss: one frame at a time
    evidence_init: bool = True        # start from each frame's evidence per phase, not equal weights
    # beyond the paper (0 is its eq. 12), the step fusion's: each transition compared over this share
    # of progress (the recorded displacement against each frame's step predictions summed along it),
    # which tells apart frames whose steps agree but whose positions do not; "auto" chooses from
    # `skills.tpgp.RELEVANCE_WINDOWS` by rollouts on held-out demos. The position fusion compares positions.
    window: float | str = 0.05


class FrameRelevance:
    """Softmax over per-frame latent GPs of phi (eq. 11), trained with eq. (12)-(15).

    ``FrameRelevance(n_frames, config, seed)`` or with `RelevanceConfig` fields by name; `seed`
    seeds the Monte-Carlo draws.
    """

    def __init__(self, n_frames: int, config: RelevanceConfig | None = None, seed: int = 0, **options):
        from .policy import _config

        c = self.config = _config(RelevanceConfig, config, options)
        n_inducing, iterations, lr, samples, min_lengthscale = (c.n_inducing, c.iterations, c.lr, c.samples,
                                                                c.min_lengthscale)
        outlier_weight, learn_mismatch, entropy_weight, evidence_init = (c.outlier_weight, c.learn_mismatch,
                                                                          c.entropy_weight, c.evidence_init)
        if n_frames < 1:
            raise SkillError(f"n_frames = {n_frames}; the relevance needs at least one frame")
        if n_inducing < 2:
            raise SkillError(f"n_inducing = {n_inducing}; use at least 2 inducing points")
        self.n_frames, self.n_inducing, self.iterations = int(n_frames), int(n_inducing), int(iterations)
        self.lr, self.samples, self.min_lengthscale, self.seed = float(lr), int(samples), float(min_lengthscale), int(seed)
        if not 0.0 <= outlier_weight < 1.0:
            raise SkillError(f"outlier_weight = {outlier_weight}; pass a value in [0, 1)")
        self.outlier_weight = float(outlier_weight)
        self.learn_mismatch = bool(learn_mismatch)
        self.entropy_weight = float(entropy_weight)
        self.evidence_init = bool(evidence_init)
        self.model = None
        self.losses: list[float] = []

    def fit(self, phase, mu, cov, target, progress=None) -> "FrameRelevance":
        """Train on N recorded transitions.

        Args:
            phase: (N,) progress of each transition's start state.
            mu: (N, M, d) each frame's predicted transition, in the global frame (eq. 13 terms).
            cov: (N, M, d, d) each frame's predictive covariance, global (eq. 14 terms).
            target: (N, d) the recorded global transitions.
        """
        import gpytorch

        phase = torch.as_tensor(np.asarray(phase, float), dtype=DTYPE)
        mu, cov = torch.as_tensor(mu, dtype=DTYPE), torch.as_tensor(cov, dtype=DTYPE)
        target = torch.as_tensor(target, dtype=DTYPE)
        N = phase.shape[0]
        if mu.shape[:2] != (N, self.n_frames) or cov.shape[:2] != (N, self.n_frames) or target.shape[0] != N:
            raise DemonstrationError(
                f"relevance data shapes disagree: phase {tuple(phase.shape)}, mu {tuple(mu.shape)}, "
                f"cov {tuple(cov.shape)}, target {tuple(target.shape)}; expected N={N}, M={self.n_frames}")
        torch.manual_seed(self.seed)
        model = _make_model(self.n_frames, self.n_inducing).to(DTYPE)
        model.covar_module.base_kernel.register_constraint(
            "raw_lengthscale", gpytorch.constraints.GreaterThan(self.min_lengthscale))
        model.covar_module.base_kernel.lengthscale = torch.full((self.n_frames, 1, 1), max(0.15, 1.5 * self.min_lengthscale), dtype=DTYPE)
        model.covar_module.outputscale = torch.full((self.n_frames,), 4.0, dtype=DTYPE)
        if self.evidence_init:
            self._initialise_from_evidence(model, phase, mu, cov, target)
        model.train()
        # shared mismatch variance, initialised at a tenth of the transitions' mean square
        raw_s2 = torch.log(0.1 * target.pow(2).sum(-1).mean() / target.shape[-1]).clone().requires_grad_(True)
        params = list(model.parameters()) + ([raw_s2] if self.learn_mismatch else [])
        opt = torch.optim.Adam(params, lr=self.lr)
        gen = torch.Generator().manual_seed(self.seed)
        eps = torch.randn(self.iterations, self.samples, N, self.n_frames, generator=gen, dtype=DTYPE)
        x = phase[None, :, None].expand(self.n_frames, -1, 1)
        w = self.outlier_weight
        if w > 0:
            s_out = 3.0 * target.pow(2).mean(0).sqrt().clamp_min(1e-9)
            log_out = (-0.5 * (target / s_out) ** 2 - torch.log(s_out) - 0.5 * math.log(2 * math.pi)).sum(-1)
        self.losses = []
        it = range(self.iterations) if progress is None else progress(range(self.iterations))
        for i in it:
            opt.zero_grad()
            f = model(x)                                           # batch MVN (M, N)
            f_mean, f_var = f.mean.T, f.variance.T                 # (N, M)
            g = f_mean + f_var.clamp_min(1e-12).sqrt() * eps[i]    # (S, N, M) reparameterised draws
            alpha = torch.softmax(g, dim=-1)
            s2 = torch.exp(raw_s2) if self.learn_mismatch else 0.0
            ll = mixture_log_likelihood(alpha, mu, cov, target, s2)
            if w > 0:
                ll = torch.logaddexp(math.log1p(-w) + ll, math.log(w) + log_out)
            ell = ll.mean(0).sum()
            kl = model.variational_strategy.kl_divergence().sum()
            loss = -(ell - kl) / N
            if self.entropy_weight > 0:
                a_mean = torch.softmax(f_mean, dim=-1)
                loss = loss - self.entropy_weight * (a_mean * torch.log(a_mean.clamp_min(1e-12))).sum(-1).mean()
            loss.backward()
            opt.step()
            self.losses.append(float(loss.detach()))
        model.eval()
        self.model = model
        self.mismatch = float(torch.exp(raw_s2.detach())) if self.learn_mismatch else 0.0
        self._export = self._make_export()
        return self

    @torch.no_grad()
    def _initialise_from_evidence(self, model, phase, mu, cov, target):
        """Start q(g) where the data point: per inducing point, each frame's log-likelihood of
        the nearby transitions on its own (eq. 12 with one-hot weights, Gaussian window of width
        `min_lengthscale` in phi), turned into log-responsibilities (clipped at -6, centred over
        the frames) and written into the whitened variational mean. From the flat start the
        optimiser can keep a frame that wins early (e.g. the robot base at the end of a grasp)
        for a whole phase in which another frame explains every step better, since leaving it
        costs the entropy term and the smoothness first."""
        M = self.n_frames
        eye = torch.eye(M, dtype=DTYPE)
        ll = torch.stack([mixture_log_likelihood(eye[j].expand(len(phase), M), mu, cov, target)
                          for j in range(M)], dim=1)                                  # (N, M)
        base = model.variational_strategy
        Z = base.inducing_points.detach()                                           # (M, U, 1)
        width = max(self.min_lengthscale, 1.0 / self.n_inducing)
        w = torch.exp(-0.5 * ((phase[:, None] - Z[0, :, 0][None]) / width) ** 2)    # (N, U)
        S = w.T @ ll                                                                 # (U, M)
        g = (S - torch.logsumexp(S, dim=1, keepdim=True)).clamp_min(-6.0)
        g = g - g.mean(dim=1, keepdim=True)
        Kzz = model.covar_module(Z).to_dense() + JITTER * torch.eye(Z.shape[1], dtype=DTYPE)
        L = torch.linalg.cholesky(Kzz)                                               # (M, U, U)
        v = torch.linalg.solve_triangular(L, g.T.unsqueeze(-1), upper=False).squeeze(-1)
        base._variational_distribution.variational_mean.copy_(v)
        base.variational_params_initialized.fill_(1)  # else gpytorch resets q(u) at the first call

    @torch.no_grad()
    def _make_export(self) -> dict[str, torch.Tensor]:
        base = self.model.variational_strategy
        Z = base.inducing_points.detach().clone()                   # (M, U, 1)
        kern = self.model.covar_module
        Kzz = kern(Z).to_dense() + JITTER * torch.eye(Z.shape[1], dtype=DTYPE)
        L = torch.linalg.cholesky(Kzz)
        m = base._variational_distribution.variational_mean.detach()
        a = torch.linalg.solve_triangular(L.transpose(-1, -2), m.unsqueeze(-1), upper=True).squeeze(-1)
        return {"Z": Z, "lengthscale": kern.base_kernel.lengthscale.detach().reshape(-1, 1).clone(),
                "outputscale": kern.outputscale.detach().clone(), "a": a}

    def export(self) -> dict[str, torch.Tensor]:
        """Plain-tensor posterior mean of the latent functions: Z (M, U, 1),
        lengthscale (M, 1), outputscale (M,), a (M, U) = L^-T m."""
        if self.model is None:
            raise SkillError("the frame relevance is not trained; call fit() first")
        return self._export


def relevance_weights(export: dict[str, torch.Tensor], phase) -> torch.Tensor:
    """alpha(phi) = softmax_m(E[g_m(phi)]) from an exported posterior: phase (N,) -> (N, M)."""
    phase = torch.as_tensor(phase, dtype=DTYPE).reshape(1, -1, 1)
    k = matern52(phase, export["Z"], export["lengthscale"].unsqueeze(1), export["outputscale"][:, None, None])
    g = (k * export["a"][:, None, :]).sum(-1)                  # (M, N)
    return torch.softmax(g.T, dim=-1)
