import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

from skills import FrameRelevance
from skills.errors import DemonstrationError, SkillError
from skills.relevance import mixture_log_likelihood, relevance_weights


def test_mixture_log_likelihood_matches_gaussian():
    rng = np.random.default_rng(0)
    mu = rng.normal(size=(4, 2, 2))
    A = rng.normal(size=(4, 2, 2, 2))
    cov = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(2)
    alpha = rng.dirichlet([1, 1], size=4)
    y = rng.normal(size=(4, 2))
    ll = mixture_log_likelihood(torch.tensor(alpha), torch.tensor(mu), torch.tensor(cov), torch.tensor(y), 0.05)
    for i in range(4):
        m = (alpha[i, :, None] * mu[i]).sum(0)
        S = (alpha[i, :, None, None] * cov[i]).sum(0) + 0.05 * np.eye(2)
        assert abs(float(ll[i]) - multivariate_normal(m, S).logpdf(y[i])) < 1e-9


def _synthetic(n=400, seed=0):
    """Frame 0 predicts the transitions for phi < 0.5, frame 1 after."""
    rng = np.random.default_rng(seed)
    phase = np.sort(rng.uniform(0, 1, n))
    target = rng.normal(0, 0.1, (n, 2))
    good = target + rng.normal(0, 0.01, (n, 2))
    bad = rng.normal(0, 0.1, (n, 2))
    first = (phase < 0.5)[:, None]
    mu = np.stack([np.where(first, good, bad), np.where(first, bad, good)], axis=1)
    cov = np.broadcast_to(0.01**2 * np.eye(2), (n, 2, 2, 2)).copy()
    return phase, mu, cov, target


@pytest.mark.parametrize("d", [2, 3])
def test_unrolled_cholesky_matches_lapack(d):
    from skills.relevance import _small_cholesky_quadratic
    g = torch.Generator().manual_seed(d)
    A = torch.randn(5, 7, d, d, generator=g, dtype=torch.float64)
    S = A @ A.transpose(-1, -2) + 0.1 * torch.eye(d, dtype=torch.float64)
    r = torch.randn(5, 7, d, generator=g, dtype=torch.float64)
    z2, logdet = _small_cholesky_quadratic(S, r)
    L = torch.linalg.cholesky(S)
    z = torch.linalg.solve_triangular(L, r.unsqueeze(-1), upper=False).squeeze(-1)
    torch.testing.assert_close(z2, (z * z).sum(-1))
    torch.testing.assert_close(logdet, torch.logdet(S))


def test_relevance_selects_the_frame_that_explains_the_data():
    rel = FrameRelevance(2, n_inducing=16, iterations=120, lr=0.08, samples=4, seed=0).fit(*_synthetic())
    w = relevance_weights(rel.export(), np.array([0.1, 0.3, 0.7, 0.9])).numpy()
    assert np.all(w[:2, 0] > 0.9) and np.all(w[2:, 1] > 0.9)
    np.testing.assert_allclose(w.sum(1), 1.0)
    dense = relevance_weights(rel.export(), np.linspace(0, 1, 500)).numpy()
    assert np.count_nonzero(np.diff(np.argmax(dense, axis=1))) == 1  # one switch, no flicker


def test_outlier_weight_keeps_the_frame_where_a_demo_ends_off_its_prediction():
    """The last steps of a demo (phi > 0.92) go where the confident frame-1 policy says they
    should not (a demo that stops off the goal) and a vague frame 0 explains them better: with
    the plain likelihood the weights flip to frame 0 at the end, with the outlier density
    they stay with frame 1."""
    phase, mu, cov, target = _synthetic()
    end = phase > 0.92
    target[end] += 0.5
    mu[end, 0] = 0.0
    cov[end, 0] = 0.3**2 * np.eye(2)
    at = np.array([0.6, 0.8, 0.95, 1.0])
    plain = FrameRelevance(2, n_inducing=16, iterations=120, lr=0.08, seed=0, outlier_weight=0.0).fit(
        phase, mu, cov, target)
    robust = FrameRelevance(2, n_inducing=16, iterations=120, lr=0.08, seed=0, outlier_weight=0.2).fit(
        phase, mu, cov, target)
    w_plain = relevance_weights(plain.export(), at).numpy()[:, 1]
    w_robust = relevance_weights(robust.export(), at).numpy()[:, 1]
    assert np.all(w_plain[:2] > 0.9) and np.all(w_plain[2:] < 0.1), w_plain
    assert np.all(w_robust > 0.9), w_robust


def test_relevance_starts_from_the_evidence():
    """After a single step the weights already follow each frame's evidence per phase (the
    evidence start survives gpytorch's first call); from the flat start they are near uniform."""
    data = _synthetic()
    phi = np.array([0.1, 0.3, 0.7, 0.9])
    w = relevance_weights(FrameRelevance(2, n_inducing=16, iterations=1, seed=0).fit(*data).export(), phi).numpy()
    assert np.all(w[:2, 0] > 0.9) and np.all(w[2:, 1] > 0.9)
    flat = FrameRelevance(2, n_inducing=16, iterations=1, evidence_init=False, seed=0).fit(*data).export()
    assert np.all(np.abs(relevance_weights(flat, phi).numpy() - 0.5) < 0.2)


def test_relevance_is_seeded():
    a = FrameRelevance(2, n_inducing=8, iterations=20, samples=2, seed=3).fit(*_synthetic(100))
    b = FrameRelevance(2, n_inducing=8, iterations=20, samples=2, seed=3).fit(*_synthetic(100))
    torch.testing.assert_close(a.export()["a"], b.export()["a"])


def test_relevance_errors():
    with pytest.raises(SkillError, match="at least one frame"):
        FrameRelevance(0)
    with pytest.raises(SkillError, match="outlier_weight"):
        FrameRelevance(2, outlier_weight=1.0)
    phase, mu, cov, target = _synthetic(50)
    with pytest.raises(DemonstrationError, match="shapes disagree"):
        FrameRelevance(3, iterations=1).fit(phase, mu, cov, target)
    with pytest.raises(SkillError, match="not trained"):
        FrameRelevance(2).export()
