"""The task-parameterised GMM/HMM baseline (Calinon 2016, "A tutorial on
task-parameterized movement learning and retrieval", and pbdlib's "multiple
coordinate systems" pipeline), with the same interface as TPGP.

Pipeline (equation numbers of Calinon's 2016 tutorial):

1. Every demonstration is observed from every frame m, position and velocity,
   ``x_m = R_m^T (x - o_m)``, ``v_m = R_m^T v`` (eq. 1 read backwards).
2. A task-parameterised HMM: K states, each with one Gaussian per frame
   (block-diagonal across frames, eq. 5-6 with an HMM instead of a GMM), trained
   by EM (Baum-Welch, eq. 44-48 with the frame-wise M-step of eq. 7-8),
   initialised by equal time bins, with left-to-right transitions and
   covariances regularised by ``reg`` times the data's variance in each
   dimension.
3. For new frames each frame's Gaussian goes to the global frame,
   ``mu -> R mu + o``, ``Sigma -> R Sigma R^T`` (eq. 3), and the frames'
   Gaussians of a state are multiplied (product of Gaussians, eq. 4).
4. A state sequence picks one product Gaussian per time step:
   ``sequence="viterbi"`` runs Viterbi on a training demonstration's
   observations (the variant the TPGP paper compares with), by default the
   demonstration whose frame configuration is nearest to the new one;
   ``sequence="forward"`` uses the observation-free HSMM forward variable with
   state-duration distributions learnt from the training demonstrations'
   posterior state occupancy (Sec. 5.2 of the tutorial), which needs nothing but the new frames.
5. A batch linear-quadratic tracker on a double integrator (eq. 49-53, the
   LQR of pbdlib's PoGLQR) follows the sequence of product Gaussians from the
   start position; ``control_cost`` is the weight of ``u^T u``.

Time is measured in samples (velocities are differences per sample), so
``control_cost`` is in the squared units of the positions.
"""

from __future__ import annotations

import numpy as np

from .checks import finite_number, flag, whole_number
from .demos import Demonstration, validate_demonstrations
from .errors import DemonstrationError, SkillError
from .frames import Frame, check_frame_list
from .result import RolloutResult

SEQUENCES = ("viterbi", "forward")
_LOG_FLOOR = -1e300


class TPGMM:
    """Task-parameterised HMM with product-of-Gaussians retrieval and LQT tracking.

    Args:
        n_states: number of HMM states K.
        seed: seed of the small jitter that breaks ties in the equal-time-bin
            initialisation (EM itself is deterministic).
        sequence: "viterbi" (state sequence from a training demonstration's
            observations) or "forward" (observation-free HSMM forward variable).
        control_cost: weight r of ``r * u^T u`` in the tracker (accelerations
            per sample squared, in position units).
        reg: covariance regularisation, as a fraction of the data's variance in
            each dimension of each frame, added to every state covariance.
        n_iter: maximum EM iterations; stops earlier when the log-likelihood
            gains less than ``tol`` (relative).
        tol: relative log-likelihood tolerance of EM.
        min_duration_std: lower bound, in samples, of the state-duration
            standard deviation of the HSMM (for ``sequence="forward"``).
        duration_model: state-duration distribution of the HSMM, "lognormal"
            (default: positive support, so the expected durations are those of
            the demonstrations) or "gaussian" (pbdlib's, truncated to d >= 1,
            which lengthens broad states).
        state_choice: how the forward variable picks a state per step:
            "median" (default; the state at which the cumulative occupancy
            passes 1/2, monotone) or "argmax" (the tutorial's; can skip states
            whose duration is short against the spread of the others).
        start_frame: add a frame at the start position (identity rotation) to
            the task parameters, as pbdlib's demos record one; the reported
            relevance keeps only the given frames (renormalised).
    """

    def __init__(self, n_states: int = 6, seed: int = 0, sequence: str = "viterbi",
                 control_cost: float = 1e-2, reg: float = 1e-3, n_iter: int = 50, tol: float = 1e-5,
                 min_duration_std: float = 1.0, start_frame: bool = False,
                 duration_model: str = "lognormal", state_choice: str = "median"):
        n_states = whole_number(n_states, "n_states", SkillError, 1, 10**6, hint="pass a positive integer")
        seed = whole_number(seed, "seed", SkillError, 0, 2**62, hint="pass a whole number in [0, 2**62]")
        if not isinstance(sequence, str) or sequence not in SEQUENCES:
            raise SkillError(f"sequence = {sequence!r}; choose one of {SEQUENCES}")
        control_cost, reg = (finite_number(value, name, SkillError, 0.0, low_open=True, hint="pass a positive number")
                             for name, value in (("control_cost", control_cost), ("reg", reg)))
        n_iter = whole_number(n_iter, "n_iter", SkillError, 1, 10**9, hint="pass a positive integer")
        tol = finite_number(tol, "tol", SkillError, 0.0, hint="pass a finite tolerance >= 0")
        min_duration_std = finite_number(min_duration_std, "min_duration_std", SkillError, 0.0, low_open=True,
                                         hint="pass a positive number of samples")
        start_frame = flag(start_frame, "start_frame", SkillError)
        if not isinstance(duration_model, str) or duration_model not in ("gaussian", "lognormal"):
            raise SkillError(f"duration_model = {duration_model!r}; choose 'gaussian' or 'lognormal'")
        if not isinstance(state_choice, str) or state_choice not in ("argmax", "median"):
            raise SkillError(f"state_choice = {state_choice!r}; choose 'argmax' or 'median'")
        self.n_states = n_states
        self.seed = seed
        self.sequence = sequence
        self.control_cost = control_cost
        self.reg = reg
        self.n_iter = n_iter
        self.tol = tol
        self.min_duration_std = min_duration_std
        self.start_frame = start_frame
        self.duration_model = duration_model
        self.state_choice = state_choice
        self._fitted = False

    # ------------------------------------------------------------------ data
    def _task_frames(self, start, frames) -> list[Frame]:
        frames = list(frames)
        if self.start_frame:
            frames.append(Frame(np.asarray(start, float), np.eye(len(start))))
        return frames

    def _observations(self, demo: Demonstration) -> np.ndarray:
        """(T, M, 2d): position and velocity of the demo seen from every frame (eq. 1)."""
        x = demo.positions
        v = np.gradient(x, axis=0)  # per-sample central differences
        return np.stack([np.concatenate([f.to_local(x), f.vector_to_local(v)], axis=1)
                         for f in self._task_frames(x[0], demo.frames)], axis=1)

    # ------------------------------------------------------------ likelihood
    def _log_emission(self, obs: np.ndarray) -> np.ndarray:
        """log p(xi_t | state k) = sum_m log N(xi_{t,m} | mu_km, S_km), (T, K) (eq. 6)."""
        T, M, D = obs.shape
        out = np.zeros((T, self.n_states))
        for m in range(M):
            diff = obs[:, None, m, :] - self.mu_[None, :, m, :]  # (T, K, D)
            sol = np.einsum("kij,tkj->tki", self._prec[:, m], diff)
            maha = np.einsum("tki,tki->tk", diff, sol)
            out += -0.5 * (maha + self._logdet[None, :, m] + D * np.log(2 * np.pi))
        return out

    def _update_precisions(self):
        self._prec = np.linalg.inv(self.sigma_)
        self._logdet = np.linalg.slogdet(self.sigma_)[1]

    @staticmethod
    def _forward_backward(logB: np.ndarray, log_pi: np.ndarray, A: np.ndarray):
        """Scaled forward-backward (eq. 44-46): gamma (T, K), summed xi (K, K), log-likelihood."""
        T, K = logB.shape
        shift = logB.max(axis=1, keepdims=True)
        B = np.exp(logB - shift)
        pi = np.exp(log_pi)
        alpha = np.zeros((T, K))
        c = np.zeros(T)
        a = pi * B[0]
        c[0] = a.sum()
        alpha[0] = a / c[0]
        for t in range(1, T):
            a = (alpha[t - 1] @ A) * B[t]
            c[t] = a.sum()
            if c[t] <= 0:
                raise SkillError("TPGMM EM: an observation has zero probability under every state; "
                                 "increase reg or lower n_states")
            alpha[t] = a / c[t]
        beta = np.ones((T, K))
        for t in range(T - 2, -1, -1):
            beta[t] = A @ (B[t + 1] * beta[t + 1]) / c[t + 1]
        gamma = alpha * beta
        gamma /= gamma.sum(axis=1, keepdims=True)
        xi_sum = np.zeros((K, K))
        for t in range(T - 1):
            xi = alpha[t][:, None] * A * (B[t + 1] * beta[t + 1])[None, :] / c[t + 1]
            xi_sum += xi
        loglik = float(np.log(c).sum() + shift.sum())
        return gamma, xi_sum, loglik

    def _viterbi(self, logB: np.ndarray) -> np.ndarray:
        """Most likely state sequence (Viterbi) for the observations' log-emissions (T, K)."""
        T, K = logB.shape
        with np.errstate(divide="ignore"):
            logA = np.log(self.trans_)
            log_pi = np.log(self.priors_)
        delta = log_pi + logB[0]
        back = np.zeros((T, K), dtype=int)
        for t in range(1, T):
            scores = delta[:, None] + logA  # (from, to)
            back[t] = np.argmax(scores, axis=0)
            delta = scores[back[t], np.arange(K)] + logB[t]
        seq = np.zeros(T, dtype=int)
        seq[-1] = int(np.argmax(delta))
        for t in range(T - 1, 0, -1):
            seq[t - 1] = back[t, seq[t]]
        return seq

    # ------------------------------------------------------------------- fit
    def fit(self, demos) -> "TPGMM":
        """Learn the task-parameterised HMM from demonstrations (global positions
        and the frames recorded with each)."""
        demos = validate_demonstrations(demos, what="TPGMM demonstration set", min_count=1)
        K = self.n_states
        shortest = min(d.n_samples for d in demos)
        if K > shortest:
            raise DemonstrationError(
                f"n_states = {K} but the shortest demonstration has {shortest} samples; "
                "use at most one state per sample")
        self.dim_ = demos[0].dim
        self.n_frames_ = demos[0].n_frames
        self._n_model_frames = self.n_frames_ + int(self.start_frame)
        obs = [self._observations(d) for d in demos]
        M, D = obs[0].shape[1], obs[0].shape[2]
        allobs = np.concatenate(obs, axis=0)  # (sum T, M, D)
        var = allobs.var(axis=0)  # (M, D)
        # relative regularisation, with an absolute floor for dimensions without spread
        floor = 1e-9 * max(float(var.max()), 1e-12)
        self._reg_cov = np.stack([np.diag(self.reg * var[m] + floor) for m in range(M)])  # (M, D, D)

        # Equal time bins (the tutorial's k-bins initialisation).
        rng = np.random.default_rng(self.seed)
        labels = []
        for o in obs:
            T = o.shape[0]
            edges = np.linspace(0, K, T, endpoint=False) + rng.uniform(0, 1e-6, T)
            labels.append(np.minimum(edges.astype(int), K - 1))
        lab = np.concatenate(labels)
        self.mu_ = np.zeros((K, M, D))
        self.sigma_ = np.zeros((K, M, D, D))
        for k in range(K):
            sel = allobs[lab == k]
            self.mu_[k] = sel.mean(axis=0)
            for m in range(M):
                diff = sel[:, m] - self.mu_[k, m]
                self.sigma_[k, m] = diff.T @ diff / max(len(sel), 1) + self._reg_cov[m]
        # Left-to-right transitions, expected stay = bin length.
        mean_T = float(np.mean([o.shape[0] for o in obs]))
        stay = max(1.0 - K / mean_T, 0.0)
        self.trans_ = np.eye(K) * stay + np.eye(K, k=1) * (1.0 - stay)
        self.trans_[-1, -1] = 1.0
        self.priors_ = np.zeros(K)
        self.priors_[0] = 1.0
        self._update_precisions()

        # EM (Baum-Welch with the frame-wise M-step).
        prev = -np.inf
        self.loglik_ = []
        for _ in range(self.n_iter):
            gammas, xi_tot, ll = [], np.zeros((K, K)), 0.0
            with np.errstate(divide="ignore"):
                log_pi = np.log(self.priors_)
            for o in obs:
                g, x, l = self._forward_backward(self._log_emission(o), log_pi, self.trans_)
                gammas.append(g)
                xi_tot += x
                ll += l
            self.loglik_.append(ll)
            G = np.concatenate(gammas, axis=0)  # (sum T, K)
            w = G.sum(axis=0)
            self.priors_ = np.mean([g[0] for g in gammas], axis=0)
            self.trans_ = xi_tot / np.maximum(xi_tot.sum(axis=1, keepdims=True), 1e-300)
            empty = xi_tot.sum(axis=1) <= 1e-300
            self.trans_[empty] = np.eye(K)[empty]
            for k in range(K):
                wk = G[:, k] / max(w[k], 1e-300)
                self.mu_[k] = np.einsum("t,tmd->md", wk, allobs)
                diff = allobs - self.mu_[k]
                self.sigma_[k] = np.einsum("t,tmi,tmj->mij", wk, diff, diff) + self._reg_cov
            self._update_precisions()
            if np.isfinite(prev) and abs(ll - prev) <= self.tol * abs(prev):
                break
            prev = ll

        # Viterbi segmentation of every training demo (the "viterbi" sequences).
        self._train_frames = [self._task_frames(d.positions[0], d.frames) for d in demos]
        self._train_seqs = [self._viterbi(self._log_emission(o)) for o in obs]
        # State durations of the HSMM: per demonstration, the expected time
        # spent in each state (sum of the posterior state probabilities under
        # the final parameters; with left-to-right transitions every state is
        # visited once per demonstration), then their mean and spread.
        with np.errstate(divide="ignore"):
            log_pi = np.log(self.priors_)
        occupancy = np.stack([self._forward_backward(self._log_emission(o), log_pi, self.trans_)[0].sum(axis=0)
                              for o in obs])  # (N, K)
        self.duration_mean_ = np.maximum(occupancy.mean(axis=0), 1.0)
        self.duration_std_ = np.maximum(occupancy.std(axis=0), self.min_duration_std)
        self.n_steps_ = int(round(mean_T))
        self._scale = float(np.sqrt(allobs[:, 0, : self.dim_].var(axis=0).sum()))
        self._fitted = True
        return self

    # ------------------------------------------------------------- retrieval
    def product_gaussians(self, frames: list[Frame]):
        """Per state, the product of the frames' Gaussians in the global frame
        (eq. 3-4): means (K, 2d), precisions (K, 2d, 2d) and each frame's share
        of the position precision (K, M). `frames` are the model's frames (with
        the start frame last when ``start_frame`` is set)."""
        if len(frames) != self._n_model_frames:
            raise SkillError(f"{len(frames)} frames given; the model has {self._n_model_frames}")
        d = self.dim_
        K = self.n_states
        lam_tot = np.zeros((K, 2 * d, 2 * d))
        eta_tot = np.zeros((K, 2 * d))
        shares = np.zeros((K, len(frames)))
        for m, f in enumerate(frames):
            R2 = np.kron(np.eye(2), f.rotation)
            b = np.concatenate([f.origin, np.zeros(d)])
            mu_g = self.mu_[:, m] @ R2.T + b
            lam_g = R2 @ self._prec[:, m] @ R2.T  # (R S R^T)^-1 = R S^-1 R^T
            lam_tot += lam_g
            eta_tot += np.einsum("kij,kj->ki", lam_g, mu_g)
            shares[:, m] = np.trace(lam_g[:, :d, :d], axis1=1, axis2=2)
        mu = np.linalg.solve(lam_tot, eta_tot[..., None])[..., 0]
        shares /= shares.sum(axis=1, keepdims=True)
        return mu, lam_tot, shares

    def forward_sequence(self, n_steps: int) -> np.ndarray:
        """Observation-free state sequence of length n_steps from the HSMM forward
        variable (tutorial Sec. 5.2): the probability of being in each state at
        each step given only the transitions and the state-duration
        distributions; the sequence is its argmax."""
        K, T = self.n_states, int(n_steps)
        dur = np.arange(1, T + 1, dtype=float)
        if self.duration_model == "gaussian":
            p = np.exp(-0.5 * ((dur[None, :] - self.duration_mean_[:, None]) / self.duration_std_[:, None]) ** 2)
        else:  # log-normal with the same mean and spread: no mass lost below d = 1
            s2 = np.log1p((self.duration_std_ / self.duration_mean_) ** 2)
            mlog = np.log(self.duration_mean_) - 0.5 * s2
            p = np.exp(-0.5 * (np.log(dur[None, :]) - mlog[:, None]) ** 2 / s2[:, None]) / dur[None, :]
        p /= p.sum(axis=1, keepdims=True)  # p_k(d), d = 1..T
        surv = np.concatenate([np.ones((K, 1)), 1.0 - np.cumsum(p, axis=1)[:, :-1]], axis=1)  # P(D_k >= d)
        surv = np.clip(surv, 0.0, 1.0)
        # Semi-Markov transitions: the HMM's without self-transitions; the last
        # reachable state of a left-to-right chain is absorbing.
        A = self.trans_ * (1.0 - np.eye(K))
        out = A.sum(axis=1)
        absorbing = out <= 1e-12
        A[~absorbing] /= out[~absorbing, None]
        surv[absorbing] = 1.0
        start = np.zeros((T, K))  # probability that state k begins at step t
        end = np.zeros((T, K))  # probability that state k ends at step t
        start[0] = self.priors_
        for t in range(T):
            if t > 0:
                start[t] = end[t - 1] @ A
            # a state that starts at s and lasts d steps ends at s + d - 1
            s = np.arange(t + 1)
            end[t] = np.einsum("sk,ks->k", start[s], p[:, t - s])
        occ = np.zeros((T, K))
        for t in range(T):
            s = np.arange(t + 1)
            occ[t] = np.einsum("sk,ks->k", start[s], surv[:, t - s])
        if self.state_choice == "median":
            # the state where the cumulative occupancy passes 1/2: monotone, visits states in order
            return np.argmax(np.cumsum(occ, axis=1) >= 0.5 * occ.sum(axis=1, keepdims=True), axis=1)
        return np.argmax(occ, axis=1)

    def nearest_demo(self, frames: list[Frame]) -> int:
        """Index of the training demonstration whose frames are nearest to `frames`
        (sum over frames of origin distance plus rotation difference times the
        data's spatial scale); `frames` as in `product_gaussians`."""
        if len(frames) != self._n_model_frames:
            raise SkillError(f"{len(frames)} frames given; the model has {self._n_model_frames}")
        best, best_i = np.inf, 0
        for i, tf in enumerate(self._train_frames):
            dist = sum(np.linalg.norm(f.origin - g.origin) + self._scale * np.linalg.norm(f.rotation - g.rotation)
                       for f, g in zip(frames, tf))
            if dist < best:
                best, best_i = dist, i
        return best_i

    def _lqt(self, start: np.ndarray, mu: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Batch LQT on a double integrator (tutorial eq. 49-53): minimise
        ``sum_t (z_t - mu_t)^T Lam_t (z_t - mu_t) + r sum_t u_t^T u_t`` with
        ``z = Sx z_0 + Su u``; returns the positions (T, d)."""
        T, n = mu.shape
        d = n // 2
        Ad = np.block([[np.eye(d), np.eye(d)], [np.zeros((d, d)), np.eye(d)]])
        Bd = np.vstack([0.5 * np.eye(d), np.eye(d)])
        powers = [np.eye(n)]
        for _ in range(T - 1):
            powers.append(Ad @ powers[-1])
        Sx = np.concatenate(powers, axis=0)  # (T n, n)
        Su = np.zeros((T * n, (T - 1) * d))
        AB = [P @ Bd for P in powers]
        for t in range(1, T):
            for k in range(t):
                Su[t * n:(t + 1) * n, k * d:(k + 1) * d] = AB[t - 1 - k]
        z0 = np.concatenate([start, np.zeros(d)])
        Q = np.zeros((T * n, T * n))
        for t in range(T):
            Q[t * n:(t + 1) * n, t * n:(t + 1) * n] = lam[t]
        H = Su.T @ Q @ Su + self.control_cost * np.eye((T - 1) * d)
        g = Su.T @ Q @ (mu.reshape(-1) - Sx @ z0)
        u = np.linalg.solve(H, g)
        z = (Sx @ z0 + Su @ u).reshape(T, n)
        return z[:, :d]

    def rollout(self, start, frames, sequence_demo: int | None = None, n_steps: int | None = None):
        """Generate a trajectory from `start` (d,) for new `frames` (list of M Frame).

        Batched: `start` (B, d) with a list of B frame lists returns a list of B
        results.

        Args:
            sequence_demo: for ``sequence="viterbi"``, the training demonstration
                whose Viterbi state sequence (and length) is used; default the
                one with the nearest frame configuration.
            n_steps: for ``sequence="forward"``, the number of samples; default
                the mean training length.
        """
        if not self._fitted:
            raise SkillError("TPGMM.rollout called before fit; call fit(demos) first")
        start = np.asarray(start, dtype=float)
        if start.ndim == 2:
            frames = list(frames)
            if len(frames) != start.shape[0]:
                raise SkillError(f"{start.shape[0]} starts but {len(frames)} frame lists; pass one frame list per start")
            return [self.rollout(s, f, sequence_demo=sequence_demo, n_steps=n_steps) for s, f in zip(start, frames)]
        if start.shape != (self.dim_,) or not np.all(np.isfinite(start)):
            raise SkillError(f"start has shape {start.shape}; pass a finite ({self.dim_},) position or (B, {self.dim_})")
        frames = list(frames)
        self._check_frames(frames)
        frames = self._task_frames(start, frames)
        mu, lam, shares = self.product_gaussians(frames)
        shares = shares[:, : self.n_frames_]
        shares /= shares.sum(axis=1, keepdims=True)
        if self.sequence == "viterbi":
            i = self.nearest_demo(frames) if sequence_demo is None else int(sequence_demo)
            if not 0 <= i < len(self._train_seqs):
                raise SkillError(f"sequence_demo = {sequence_demo}; there are {len(self._train_seqs)} training demos")
            seq = self._train_seqs[i]
        else:
            T = self.n_steps_ if n_steps is None else int(n_steps)
            if T < 2:
                raise SkillError(f"n_steps = {n_steps}; a rollout needs at least 2 samples")
            seq = self.forward_sequence(T)
        positions = self._lqt(start, mu[seq], lam[seq])
        T = len(seq)
        return RolloutResult(positions=positions, phase=np.linspace(0.0, 1.0, T), relevance=shares[seq],
                             std=np.zeros((T, self.dim_)), reached_end=True)

    def _check_frames(self, frames):
        if not self._fitted:
            raise SkillError("TPGMM used before fit; call fit(demos) first")
        check_frame_list(frames, self.n_frames_, self.dim_, "frames", model="TPGMM")
