"""Local policies: one sparse variational GP per frame (Sec. III-C, eq. 6-10).

The state is ``x = [xi_local, phi]`` (eq. 6) and the target the transition
``Delta x = [Delta xi_local, Delta phi]``. Each output has its own Matern-5/2
kernel with ARD over the inputs (eq. 7), a variational distribution over
inducing variables placed at inducing points initialised from the data
(eq. 8), fitted on the ELBO; the predictive distribution is eq. (9)-(10).

Inputs and outputs are normalised per frame. The prior means are chosen on
purpose: the position outputs are scaled but not centred, so the zero prior
mean means *no motion* far from the data, and the progress output is centred
on the mean progress rate, so far from the data phi keeps advancing at the
demos' average pace (the rollout always ends).

Training uses `gpytorch` (`ApproximateGP`); rollouts use `PolicyPosterior`,
an export of the posterior to plain tensors, which evaluates eq. (10) for many
states in one call without gpytorch's per-call overhead and is differentiable
with respect to the state (for the variance minimisation term).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, fields, replace

import numpy as np
import torch

from .errors import DemonstrationError, NumericalTrainingWarning, SkillError

DTYPE = torch.float64
TRAIN_DTYPE = torch.float32
JITTER = 1e-6


@dataclass(frozen=True)
class PolicyConfig:
    """The local policies' sparse variational GPs (eq. 6-10)."""

    n_inducing: int = 192          # inducing points per frame, initialised by k-means of the inputs
    iterations: int = 200          # Adam steps on the ELBO
    lr: float = 0.03               # Adam's learning rate
    batch_size: int = 512          # states per ELBO step (the final q(u) uses all of them)
    min_lengthscale: float = 0.05  # lower bound of the normalised lengthscales: a smooth field between demos


def _config(cls, config, options):
    """`config` (default `cls()`) with the `options` given by name, checked against `cls`'s fields."""
    unknown = set(options) - {f.name for f in fields(cls)}
    if unknown:
        raise SkillError(f"unknown {cls.__name__} field(s) {sorted(unknown)}; known: {[f.name for f in fields(cls)]}")
    return replace(config or cls(), **options)


# ----------------------------------------------------------------------------------------
# Training data (with corrective augmentation for input coverage)
# ----------------------------------------------------------------------------------------

def transitions(local_positions: np.ndarray, phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States ``[xi, phi]`` (T-1, d+1) and transitions ``[Delta xi, Delta phi]`` (T-1, d+1)
    of one demo in one frame's coordinates (eq. 6)."""
    X = np.concatenate([local_positions, phase[:, None]], axis=1)
    return X[:-1], np.diff(X, axis=0)


# ----------------------------------------------------------------------------------------
# Exported posterior: plain tensors, batched, differentiable
# ----------------------------------------------------------------------------------------

def matern52(x: torch.Tensor, z: torch.Tensor, lengthscale: torch.Tensor, outputscale: torch.Tensor) -> torch.Tensor:
    """Matern-5/2 ARD kernel, batched over leading dims: x (..., n, D), z (..., m, D),
    lengthscale (..., 1, D), outputscale (..., 1, 1) -> (..., n, m)."""
    xs, zs = x / lengthscale, z / lengthscale
    d2 = (xs * xs).sum(-1, keepdim=True) - 2 * xs @ zs.transpose(-1, -2) + (zs * zs).sum(-1).unsqueeze(-2)
    r = torch.sqrt(d2.clamp_min(1e-12))
    s5r = math.sqrt(5.0) * r
    return outputscale * (1.0 + s5r + (5.0 / 3.0) * r * r) * torch.exp(-s5r)


def matern52_from_sq_dist_(d2: torch.Tensor, e_out: torch.Tensor | None = None,
                           k_out: torch.Tensor | None = None):
    """Matern-5/2 correlation from squared scaled distances, in place and without autograd
    (for the large blocks of the q(u) optimum and of the rollout predictor).

    ``d2`` is overwritten with ``sqrt(5) r``; r is capped at sqrt(500) (k < 1e-18 there), so
    exp never reaches the slow subnormal range. ``e_out``/``k_out`` are optional buffers.
    Returns (k, s5r, e) with k = (1 + s5r + s5r^2 / 3) exp(-s5r), s5r = sqrt(5) r, e = exp(-s5r)."""
    s5r = d2.clamp_(1e-24, 500.0).sqrt_().mul_(math.sqrt(5.0))
    e = torch.neg(s5r, out=e_out).exp_() if e_out is not None else s5r.neg().exp_()
    k = torch.mul(s5r, 1.0 / 3.0, out=k_out) if k_out is not None else s5r.mul(1.0 / 3.0)
    k.add_(1.0).mul_(s5r).add_(1.0).mul_(e)
    return k, s5r, e


@dataclass
class PolicyPosterior:
    """Posterior of one local policy as plain tensors (eq. 10), K = d+1 outputs.

    Shapes (D = d+1 inputs, U inducing points); normalised space is
    ``(x - x_mean) / x_scale`` and ``(y - y_mean) / y_scale``:
        x_mean, x_scale (D,); y_mean, y_scale (K,)
        Z (K, U, D) inducing points; lengthscale (K, D); outputscale (K,)
        a (K, U) = L^-T m; B (K, U, U) = L^-T (S - I) L^-1 (whitened q(u) = N(m, S), K_ZZ = L L^T)
        noise (K,) likelihood noise variance (normalised)
    """

    x_mean: torch.Tensor
    x_scale: torch.Tensor
    y_mean: torch.Tensor
    y_scale: torch.Tensor
    Z: torch.Tensor
    lengthscale: torch.Tensor
    outputscale: torch.Tensor
    a: torch.Tensor
    B: torch.Tensor
    noise: torch.Tensor

    FIELDS = ("x_mean", "x_scale", "y_mean", "y_scale", "Z", "lengthscale", "outputscale", "a", "B", "noise")

    def tensors(self) -> dict[str, torch.Tensor]:
        return {k: getattr(self, k) for k in self.FIELDS}

    @classmethod
    def from_tensors(cls, t: dict) -> "PolicyPosterior":
        return cls(**{k: torch.as_tensor(t[k], dtype=DTYPE) for k in cls.FIELDS})

    @property
    def n_outputs(self) -> int:
        return self.Z.shape[0]

    def kernel(self, X: torch.Tensor, normalised: bool = False) -> torch.Tensor:
        """Correlation k(X, Z)/outputscale per output, X (n, D) -> (K, n, U)."""
        Xn = X if normalised else (X - self.x_mean) / self.x_scale
        k = matern52(Xn.unsqueeze(0), self.Z, self.lengthscale.unsqueeze(1), torch.ones_like(self.outputscale)[:, None, None])
        return k

    def predict(self, X) -> tuple[torch.Tensor, torch.Tensor]:
        """Eq. (10) for states X (n, D) in physical units -> mean (n, K) and latent
        variance (n, K), both in physical units. Differentiable in X."""
        X = torch.as_tensor(X, dtype=DTYPE)
        k = self.kernel(X) * self.outputscale[:, None, None]                 # (K, n, U)
        mean = (k * self.a[:, None, :]).sum(-1)                                # (K, n)
        var = self.outputscale[:, None] + ((k @ self.B) * k).sum(-1)
        var = var.clamp_min(1e-12)
        return (mean.T * self.y_scale + self.y_mean, var.T * self.y_scale**2)

    def noise_variance(self) -> torch.Tensor:
        """Likelihood noise variance per output in physical units (K,)."""
        return self.noise * self.y_scale**2


def stack_posteriors(posteriors: list[PolicyPosterior]) -> dict[str, torch.Tensor]:
    """Stack M posteriors with equal shapes along a new leading frame axis."""
    return {k: torch.stack([getattr(p, k) for p in posteriors]) for k in PolicyPosterior.FIELDS}


# ----------------------------------------------------------------------------------------
# The gpytorch model
# ----------------------------------------------------------------------------------------

def _kmeans(X: np.ndarray, k: int, rng: np.random.Generator, iters: int = 15) -> np.ndarray:
    """Seeded k-means (k-means++ start) for inducing point initialisation."""
    centres = [X[rng.integers(len(X))]]
    d2 = ((X - centres[0]) ** 2).sum(1)
    for _ in range(1, k):
        centres.append(X[rng.choice(len(X), p=d2 / d2.sum())])
        d2 = np.minimum(d2, ((X - centres[-1]) ** 2).sum(1))
    C = np.stack(centres)
    for _ in range(iters):
        lab = np.argmin(((X[:, None] - C[None]) ** 2).sum(-1), axis=1)
        for j in range(k):
            sel = X[lab == j]
            if len(sel):
                C[j] = sel.mean(0)
    return C


def _make_model(Z0: torch.Tensor):
    """Batch-independent SVGPs: one latent GP per batch entry (frame x output), each with
    its own inducing points Z0 (G, U, D), Matern-5/2 ARD kernel and q(u). The inputs are
    batched too, (G, N, D): every frame's outputs see that frame's states, so several
    frames train in one ELBO step (gpytorch's per-step overhead is paid once, not per frame)."""
    import gpytorch

    class _SVGP(gpytorch.models.ApproximateGP):
        def __init__(self):
            G, U, D = Z0.shape
            batch = torch.Size([G])
            dist = gpytorch.variational.CholeskyVariationalDistribution(U, batch_shape=batch)
            strategy = gpytorch.variational.VariationalStrategy(self, Z0.clone(), dist, learn_inducing_locations=True,
                                                                jitter_val=JITTER)
            super().__init__(strategy)
            self.mean_module = gpytorch.means.ZeroMean(batch_shape=batch)
            self.covar_module = gpytorch.kernels.ScaleKernel(
                gpytorch.kernels.MaternKernel(nu=2.5, ard_num_dims=D, batch_shape=batch), batch_shape=batch)

        def forward(self, x):
            return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))

    return _SVGP()


def _make_likelihood(n_entries: int):
    """The Gaussian likelihood of `_make_model`'s batch: one independent noise variance per
    batch entry (frame m's output k at entry m K + k), gpytorch's ``GaussianLikelihood`` with
    batch shape (G,). The ELBO, the closed-form q(u) (`_set_optimal_variational`) and the
    exported posterior all use this one noise."""
    import gpytorch

    return gpytorch.likelihoods.GaussianLikelihood(batch_shape=torch.Size([n_entries]),
                                                   noise_constraint=gpytorch.constraints.GreaterThan(1e-4))


class LocalPolicy:
    """Sparse variational GP policy of one frame (eq. 6-10).

    ``LocalPolicy(config, seed)`` or ``LocalPolicy(n_inducing=64, ...)``: a `PolicyConfig` and/or
    its fields by name; `seed` seeds the inducing point initialisation (and torch).
    """

    def __init__(self, config: PolicyConfig | None = None, seed: int = 0, **options):
        c = self.config = _config(PolicyConfig, config, options)
        n_inducing, iterations, lr, min_lengthscale, batch_size = (c.n_inducing, c.iterations, c.lr, c.min_lengthscale,
                                                                    c.batch_size)
        if n_inducing < 2:
            raise SkillError(f"n_inducing = {n_inducing}; use at least 2 inducing points")
        if iterations < 0:
            raise SkillError(f"iterations = {iterations}; pass a non-negative number")
        self.n_inducing, self.iterations, self.lr, self.seed = int(n_inducing), int(iterations), float(lr), int(seed)
        self.min_lengthscale = float(min_lengthscale)
        self.batch_size = int(batch_size)
        self.model = self.likelihood = None
        self.losses: list[float] = []

    def fit(self, X, Y, x_mean=None, x_scale=None, y_mean=None, y_scale=None, progress=None) -> "LocalPolicy":
        """Fit on states X (N, D) and transitions Y (N, K), in physical units.
        Normalisation defaults: inputs by their mean and std; position outputs by
        their std only (zero mean = no motion); the last output (Delta phi)
        centred on its mean (the mean progress rate)."""
        self._prepare(X, Y, x_mean, x_scale, y_mean, y_scale)
        LocalPolicy.fit_many([self], progress=progress)
        return self

    def _prepare(self, X, Y, x_mean=None, x_scale=None, y_mean=None, y_scale=None):
        """Check and normalise one frame's data; the initial inducing points (k-means)."""
        X, Y = np.asarray(X, float), np.asarray(Y, float)
        if X.ndim != 2 or Y.ndim != 2 or len(X) != len(Y):
            raise DemonstrationError(f"policy data have shapes {X.shape}, {Y.shape}; pass (N, D) states and (N, K) targets")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
            raise DemonstrationError("policy training data contain NaN or inf")
        if len(X) < self.n_inducing:
            raise DemonstrationError(f"{len(X)} training states for {self.n_inducing} inducing points; "
                                     "record more samples or use fewer inducing points")
        K = Y.shape[1]
        self.x_mean = np.asarray(X.mean(0) if x_mean is None else x_mean, float)
        self.x_scale = np.asarray(np.maximum(X.std(0), 1e-6) if x_scale is None else x_scale, float)
        if y_mean is None:
            y_mean = np.zeros(K)
            y_mean[-1] = Y[:, -1].mean()
        if y_scale is None:
            y_scale = np.sqrt((Y**2).mean(0))
            y_scale[-1] = max(Y[:, -1].std(), 0.05 * abs(Y[:, -1].mean()), 1e-9)
            y_scale = np.maximum(y_scale, 1e-9)
        self.y_mean, self.y_scale = np.asarray(y_mean, float), np.asarray(y_scale, float)
        self._Xn = torch.as_tensor((X - self.x_mean) / self.x_scale, dtype=DTYPE)
        self._Yn = torch.as_tensor((Y - self.y_mean) / self.y_scale, dtype=DTYPE)
        rng = np.random.default_rng(self.seed)
        sub = rng.choice(len(X), size=min(len(X), 2000), replace=False)
        self._Z0 = torch.as_tensor(_kmeans(self._Xn.numpy()[sub], self.n_inducing, rng), dtype=DTYPE)

    @staticmethod
    def fit_many(policies: list["LocalPolicy"], progress=None) -> list["LocalPolicy"]:
        """Train several local policies (one per frame, data already given to `_prepare`)
        together: one batched gpytorch model whose batch holds every frame's K outputs,
        so one ELBO step serves all frames. The frames' ELBOs are independent sums, so this
        is the same optimisation as training them one by one (with shared minibatch indices).
        The policies must agree in data size, dimensions and training settings; the first
        policy's seed drives the minibatches. The ELBO steps run in float32; a training whose
        inducing covariance fails its Cholesky there is redone in float64 with a
        `NumericalTrainingWarning`, and each policy's ``train_dtype`` says which one it got.
        Only the ELBO steps are covered: the float64 q(u) optimum and export after training
        raise torch's own errors (not seen with the 1e-6 jitter)."""
        from linear_operator.utils.errors import NotPSDError

        P0 = policies[0]
        K = P0._Yn.shape[1]
        for p in policies[1:]:
            if (p._Xn.shape, p._Yn.shape, p.n_inducing, p.iterations, p.lr, p.batch_size, p.min_lengthscale) != (
                    P0._Xn.shape, P0._Yn.shape, P0.n_inducing, P0.iterations, P0.lr, P0.batch_size, P0.min_lengthscale):
                raise SkillError("policies trained together need equal data shapes and training settings")
        # batch entry g = m * K + k: frame m's output k, on frame m's states
        Xb = torch.stack([p._Xn for p in policies]).repeat_interleave(K, dim=0)        # (G, N, D)
        Yb = torch.cat([p._Yn.T for p in policies])                                    # (G, N)
        Z0 = torch.stack([p._Z0 for p in policies]).repeat_interleave(K, dim=0)        # (G, U, D)
        # The ELBO steps run in float32 (twice as fast on CPU); q(u) and the export in float64.
        # In float32 the Cholesky of the inducing points' covariance can fail when two inducing
        # points move close together (seen on 5 hand-drawn demos with `TPGP(end_rest=20)`); the
        # training then starts again in float64, from the same start and minibatches.
        for train_dtype in dict.fromkeys([TRAIN_DTYPE, DTYPE]):   # float32, then float64 if that fails
            try:
                model, likelihood, losses = LocalPolicy._train_elbo(P0, Xb, Yb, Z0, len(policies), train_dtype,
                                                                    progress)
                break
            except NotPSDError as e:
                if train_dtype == DTYPE:
                    raise LocalPolicy._not_psd(e) from None
                warnings.warn(f"the local policies' training failed in {str(train_dtype).split('.')[-1]} ({e}); "
                              "training them again in float64 (about twice as slow)", NumericalTrainingWarning,
                              stacklevel=2)
        model, likelihood = model.to(DTYPE), likelihood.to(DTYPE)
        LocalPolicy._set_optimal_variational(model, likelihood, Xb, Yb)
        model.eval(), likelihood.eval()
        exported = LocalPolicy._export_batch(model, likelihood)
        for m, p in enumerate(policies):
            p.model, p.likelihood, p._slice = model, likelihood, slice(m * K, (m + 1) * K)
            p.losses = [float(v[m]) for v in losses]
            p.train_dtype = str(train_dtype).split(".")[-1]
            t = lambda v: torch.as_tensor(v, dtype=DTYPE)  # noqa: E731
            p._posterior = PolicyPosterior(x_mean=t(p.x_mean), x_scale=t(p.x_scale), y_mean=t(p.y_mean),
                                           y_scale=t(p.y_scale), **{k: v[p._slice].clone() for k, v in exported.items()})
            del p._Xn, p._Yn, p._Z0
        return policies

    @staticmethod
    def condition_many(policies: list["LocalPolicy"], data: list) -> list[PolicyPosterior]:
        """The posteriors of `policies` (trained together by `fit_many`) conditioned on other data
        instead: their kernels, noise, inducing points and normalisation kept, q(u) the ELBO's
        closed-form optimum on `data` ([(X, Y)] per policy, physical units, equal sizes)."""
        import copy

        P0 = policies[0]
        model, likelihood = copy.deepcopy(P0.model), copy.deepcopy(P0.likelihood)
        K = len(P0.y_mean)
        Xb = torch.stack([torch.as_tensor((np.asarray(X, float) - p.x_mean) / p.x_scale, dtype=DTYPE)
                          for p, (X, _) in zip(policies, data)]).repeat_interleave(K, dim=0)
        Yb = torch.cat([torch.as_tensor((np.asarray(Y, float) - p.y_mean) / p.y_scale, dtype=DTYPE).T
                        for p, (_, Y) in zip(policies, data)])
        LocalPolicy._set_optimal_variational(model, likelihood, Xb, Yb)
        exported = LocalPolicy._export_batch(model, likelihood)
        t = lambda v: torch.as_tensor(v, dtype=DTYPE)  # noqa: E731
        return [PolicyPosterior(x_mean=t(p.x_mean), x_scale=t(p.x_scale), y_mean=t(p.y_mean), y_scale=t(p.y_scale),
                                **{k: v[m * K:(m + 1) * K].clone() for k, v in exported.items()})
                for m, p in enumerate(policies)]

    @staticmethod
    def _train_elbo(P0, Xb, Yb, Z0, n_policies, dtype, progress):
        """Adam on the batched ELBO in `dtype`, from `fit_many`'s start (inducing points Z0,
        unit lengthscales and outputscales, noise 0.05), with minibatches drawn from P0's seed.
        Returns the model and likelihood (in `dtype`) and each step's losses (n_policies, K)."""
        import gpytorch

        G, N = Yb.shape
        D = Xb.shape[-1]
        torch.manual_seed(P0.seed)
        model = _make_model(Z0).to(dtype)
        likelihood = _make_likelihood(G).to(dtype)
        model.covar_module.base_kernel.register_constraint(
            "raw_lengthscale", gpytorch.constraints.GreaterThan(P0.min_lengthscale))
        model.covar_module.base_kernel.lengthscale = torch.full((G, 1, D), 1.0, dtype=dtype)
        model.covar_module.outputscale = torch.ones(G, dtype=dtype)
        likelihood.noise = torch.full((G, 1), 0.05, dtype=dtype)
        model.train(), likelihood.train()
        opt = torch.optim.Adam([*model.parameters(), *likelihood.parameters()], lr=P0.lr)
        mll = gpytorch.mlls.VariationalELBO(likelihood, model, num_data=N)
        losses = []
        it = range(P0.iterations) if progress is None else progress(range(P0.iterations))
        gen = torch.Generator().manual_seed(P0.seed)
        batch = min(P0.batch_size, N)
        Xt, Yt = Xb.to(dtype), Yb.to(dtype)
        for i in it:
            if i % 25 == 0:  # the optimal q(u) for the current hyperparameters speeds convergence
                LocalPolicy._set_optimal_variational(model, likelihood, Xb, Yb)
            sel = torch.randperm(N, generator=gen)[:batch]
            opt.zero_grad()
            loss = -mll(model(Xt[:, sel]), Yt[:, sel])                                 # (G,)
            loss.sum().backward()
            opt.step()
            losses.append(loss.detach().reshape(n_policies, G // n_policies).sum(1))
        return model, likelihood, losses

    @staticmethod
    def _not_psd(error) -> "SkillError":
        """The typed error for a training whose inducing covariance is singular even in float64."""
        return SkillError(f"the local policies' training failed even in float64 ({error}): usually two inducing "
                          "points have become indistinguishable. Use fewer inducing points (n_inducing), a "
                          "larger min_lengthscale, or data with fewer repeated states (such as TPGP's "
                          "end_rest samples)")

    @staticmethod
    @torch.no_grad()
    def _kernel64(model, A, B):
        """The model's kernel in float64 (outputscale * Matern-5/2 ARD), batched, without
        autograd (fused, in place: these are the large (G, U, N) blocks of the q(u) optimum)."""
        kern = model.covar_module
        ell = kern.base_kernel.lengthscale.detach().to(DTYPE)                    # (G, 1, D)
        a, b = A / ell, B / ell
        d2 = torch.baddbmm((b * b).sum(-1).unsqueeze(-2), a, b.transpose(-1, -2), alpha=-2.0)
        k, _, _ = matern52_from_sq_dist_(d2.add_((a * a).sum(-1, keepdim=True)))
        return k.mul_(kern.outputscale.detach().to(DTYPE)[:, None, None])

    @staticmethod
    @torch.no_grad()
    def _set_optimal_variational(model, likelihood, Xb, Yb):
        """Closed-form optimum of the ELBO over q(u) for the Gaussian likelihood
        (Titsias' bound), computed in float64 and written into the whitened
        variational distribution. Xb (G, N, D), Yb (G, N)."""
        base = model.variational_strategy
        Z = base.inducing_points.detach().to(DTYPE)                                # (G, U, D)
        U = Z.shape[1]
        noise = likelihood.noise.detach().to(DTYPE).reshape(-1)                     # (G,)
        Kzz = LocalPolicy._kernel64(model, Z, Z) + JITTER * torch.eye(U, dtype=DTYPE)
        Kzx = LocalPolicy._kernel64(model, Z, Xb)                                  # (G, U, N)
        L = torch.linalg.cholesky(Kzz)
        # whitened, with A = L^-1 Kzx: Sigma_v = (I + A A^T / s2)^-1, m_v = Sigma_v A y / s2;
        # A A^T = L^-1 (Kzx Kxz) L^-T is formed from the small (G, U, U) product
        KK = Kzx @ Kzx.transpose(-1, -2)
        Ky = Kzx @ Yb.unsqueeze(-1)                                                # (G, U, 1)
        W = torch.linalg.solve_triangular(L, KK, upper=False)
        AAt = torch.linalg.solve_triangular(L, W.transpose(-1, -2), upper=False)
        Ay = torch.linalg.solve_triangular(L, Ky, upper=False)
        s2 = noise[:, None, None]
        P = torch.eye(U, dtype=DTYPE) + 0.5 * (AAt + AAt.transpose(-1, -2)) / s2
        Lp = torch.linalg.cholesky(P)
        m = torch.cholesky_solve(Ay / s2, Lp).squeeze(-1)
        S = torch.cholesky_inverse(Lp)
        chol_S = torch.linalg.cholesky(S + 1e-10 * torch.eye(U, dtype=DTYPE))
        dist = base._variational_distribution
        dist.variational_mean.copy_(m.to(dist.variational_mean.dtype))
        dist.chol_variational_covar.copy_(chol_S.to(dist.chol_variational_covar.dtype))

    @staticmethod
    @torch.no_grad()
    def _export_batch(model, likelihood) -> dict[str, torch.Tensor]:
        """Plain-tensor posterior of every batch entry (the fields of `PolicyPosterior`
        that do not depend on the normalisation), leading dimension G."""
        base = model.variational_strategy
        Z = base.inducing_points.detach().clone()
        U = Z.shape[1]
        kern = model.covar_module
        Kzz = kern(Z).to_dense() + JITTER * torch.eye(U, dtype=DTYPE)
        L = torch.linalg.cholesky(Kzz)
        dist = base._variational_distribution
        m = dist.variational_mean.detach()
        cs = dist.chol_variational_covar.detach().tril()
        S = cs @ cs.transpose(-1, -2)
        Linv = torch.linalg.solve_triangular(L, torch.eye(U, dtype=DTYPE).expand_as(L), upper=False)
        a = (Linv.transpose(-1, -2) @ m.unsqueeze(-1)).squeeze(-1)
        B = Linv.transpose(-1, -2) @ (S - torch.eye(U, dtype=DTYPE)) @ Linv
        return {"Z": Z, "lengthscale": kern.base_kernel.lengthscale.detach().reshape(Z.shape[0], -1).clone(),
                "outputscale": kern.outputscale.detach().clone(), "a": a, "B": 0.5 * (B + B.transpose(-1, -2)),
                "noise": likelihood.noise.detach().reshape(-1).clone()}

    def posterior(self) -> PolicyPosterior:
        if self.model is None:
            raise SkillError("the local policy is not trained; call fit() first")
        return self._posterior

    @torch.no_grad()
    def predict_gpytorch(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Reference prediction through gpytorch (slow path, for tests): mean and
        latent variance (N, K) in physical units."""
        Xn = torch.as_tensor((np.asarray(X, float) - self.x_mean) / self.x_scale, dtype=DTYPE)
        G = self.model.variational_strategy.inducing_points.shape[0]
        f = self.model(Xn.unsqueeze(0).expand(G, -1, -1))
        mean, var = f.mean[self._slice].T, f.variance[self._slice].T
        return (mean.numpy() * self.y_scale + self.y_mean, var.numpy() * self.y_scale**2)


# ----------------------------------------------------------------------------------------
# All frames' posteriors at once, for rollouts
# ----------------------------------------------------------------------------------------

class StackedPolicies:
    """The M local policies' posteriors stacked along a frame axis: eq. (10) of every frame for
    a batch of states in one call, with the closed-form gradient of the position outputs'
    summed latent variance (the variance minimisation term's direction).

    One object runs one prediction at a time (it reuses its buffers; use one per thread)."""

    def __init__(self, posteriors: list[PolicyPosterior], dim: int):
        self.posteriors, self.dim = list(posteriors), int(dim)
        P, d = self.posteriors, self.dim
        self.S = S = {k: torch.stack([getattr(p, k) for p in P]) for k in PolicyPosterior.FIELDS}
        # each frame's prior variance of the position outputs and its typical gradient scale of sigma^2
        self.prior = torch.stack([p.outputscale[:d] * p.y_scale[:d] ** 2 for p in P])       # (M, d)
        length = torch.stack([(p.lengthscale[:d, :d] * p.x_scale[:d]).min() for p in P])
        self.grad_scale = self.prior.sum(-1) / length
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
        self._ws = None

    def _workspace(self, M: int, K: int, n: int, U: int) -> dict[str, torch.Tensor]:
        ws = self._ws
        if ws is None or ws["kc"].shape != (M, K, n, U):
            d = self.dim
            # ordinary tensors even inside a rollout's inference mode: later calls outside it write into them
            with torch.inference_mode(False):
                ws = {name: torch.empty(shape, dtype=DTYPE) for name, shape in (
                    ("s5r", (M, K, n, U)), ("e", (M, K, n, U)), ("kc", (M, K, n, U)),
                    ("kcp", (M, d, n, U)), ("kB", (M, d, n, U)))}
            self._ws = ws
        return ws

    def predict(self, states: torch.Tensor, grad: bool = False):
        """States (M, B, D) -> mean (M, B, K), latent variance of the position outputs (M, B, d) in
        physical units and, with `grad`, the gradient of their sum w.r.t. the local position
        (M, B, d)."""
        S, P, d = self.S, self._P, self.dim
        Xn = (states - S["x_mean"][:, None, :]) / S["x_scale"][:, None, :]            # (M, B, D)
        xs = Xn[:, None] / P["ell"]                                                    # (M, K, B, D)
        M, K, n, D = xs.shape
        U = P["zz"].shape[-1]
        ws = self._workspace(M, K, n, U)
        # the large (M, K, B, U) blocks live in reused buffers: a fresh allocation of each per
        # step costs more than the arithmetic on it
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

    def variance_gradient_autograd(self, states: torch.Tensor) -> torch.Tensor:
        """The gradient `predict` gives in closed form, by autograd through each frame's
        `PolicyPosterior.predict` (M, B, d): the reference its tests compare with."""
        d = self.dim
        pos = states[..., :d].detach().clone().requires_grad_(True)
        with torch.enable_grad():
            full = torch.cat([pos, states[..., d:]], dim=-1)
            total = sum(post.predict(full[m])[1][:, :d].sum() for m, post in enumerate(self.posteriors))
            (g,) = torch.autograd.grad(total, pos)
        return g
