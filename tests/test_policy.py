import numpy as np
import pytest
import torch

from skills import LocalPolicy
from skills.errors import DemonstrationError, NumericalTrainingWarning, SkillError
from skills.augmentation import corrective_augmentation
from skills.policy import transitions


def _field(X):
    """A rotation field in position plus a constant progress rate."""
    return np.stack([-0.1 * X[:, 1], 0.1 * X[:, 0], np.full(len(X), 0.005)], axis=1)


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(0)
    X = np.concatenate([rng.uniform(-2, 2, (600, 2)), rng.uniform(0, 1, (600, 1))], axis=1)
    Y = _field(X) + rng.normal(0, 0.002, (600, 3))
    return LocalPolicy(n_inducing=32, iterations=80, lr=0.05, seed=0, batch_size=256).fit(X, Y)


def test_fits_known_vector_field(fitted):
    rng = np.random.default_rng(1)
    Xt = np.concatenate([rng.uniform(-1.5, 1.5, (200, 2)), rng.uniform(0, 1, (200, 1))], axis=1)
    mean, var = fitted.posterior().predict(Xt)
    err = np.abs(mean.numpy() - _field(Xt))
    assert err[:, :2].max() < 0.02  # field magnitude up to 0.2
    assert err[:, 2].max() < 1e-3  # label noise 2e-3
    assert np.all(var.numpy() > 0)


def test_exported_posterior_matches_gpytorch(fitted):
    rng = np.random.default_rng(2)
    Xt = np.concatenate([rng.uniform(-3, 3, (50, 2)), rng.uniform(0, 1, (50, 1))], axis=1)
    mean, var = fitted.posterior().predict(Xt)
    mg, vg = fitted.predict_gpytorch(Xt)
    np.testing.assert_allclose(mean.numpy(), mg, atol=1e-9)
    # gpytorch adds a 1e-6 jitter (normalised units) to the predictive variance
    prior = (fitted.posterior().y_scale**2).numpy()
    np.testing.assert_allclose(var.numpy(), vg, rtol=0, atol=2e-6 * prior.max())


def test_prior_far_from_data(fitted):
    post = fitted.posterior()
    mean, var = post.predict(np.array([[50.0, -40.0, 0.5]]))
    # zero motion, mean progress rate, prior variance
    np.testing.assert_allclose(mean.numpy()[0, :2], 0.0, atol=1e-8)
    np.testing.assert_allclose(mean.numpy()[0, 2], 0.005, rtol=0.02)
    np.testing.assert_allclose(var.numpy()[0], (post.outputscale * post.y_scale**2).numpy(), rtol=1e-6)
    # and the variance grows away from the data
    _, var_near = post.predict(np.array([[0.0, 0.0, 0.5]]))
    assert np.all(var_near.numpy()[0, :2] < 0.2 * var.numpy()[0, :2])


def test_posterior_is_differentiable(fitted):
    X = torch.tensor([[0.5, 0.2, 0.3]], dtype=torch.float64, requires_grad=True)
    _, var = fitted.posterior().predict(X)
    (g,) = torch.autograd.grad(var[:, :2].sum(), X)
    assert torch.isfinite(g).all() and g.abs().sum() > 0


def test_transitions_and_augmentation():
    pos = np.stack([np.linspace(0, 1, 21), np.zeros(21)], axis=1)
    phase = np.linspace(0, 1, 21)
    X, Y = transitions(pos, phase)
    assert X.shape == (20, 3) and np.allclose(Y[:, 0], 0.05) and np.allclose(Y[:, 2], 0.05)
    rng = np.random.default_rng(0)
    Xa, Ya = corrective_augmentation(pos, phase, rng, copies=3, std=0.2, horizon=5)
    assert Xa.shape == (60, 3)
    # labels point back towards the demo (y -> 0) and forward along it
    assert np.all(np.sign(Ya[:, 1]) == -np.sign(Xa[:, 1]))
    np.testing.assert_allclose(Ya[:, 2], 0.05)
    Xz, Yz = corrective_augmentation(pos, phase, rng, copies=1, std=0.0, horizon=5)
    np.testing.assert_allclose(Yz[:15, :2], Y[:15, :2], atol=1e-12)  # zero displacement: the demo's velocity


def test_augmentation_keeps_sharp_turns():
    # down and straight back up: each label is the demo's own step plus the pull back
    z = np.concatenate([np.linspace(1, 0, 11), np.linspace(0, 1, 11)[1:]])
    pos = np.stack([np.zeros_like(z), z], axis=1)
    phase = np.linspace(0, 1, len(z))
    _, Y = transitions(pos, phase)
    _, Yv = corrective_augmentation(pos, phase, np.random.default_rng(0), copies=1, std=0.0, horizon=6)
    np.testing.assert_allclose(Yv, Y, atol=1e-12)
    # displaced states: the demo's step plus the pull back, delta / h
    Xd, Yd = corrective_augmentation(pos, phase, np.random.default_rng(1), copies=1, std=0.1, horizon=4)
    n = len(Y) - 3  # the last three transitions have fewer than 4 steps left: shorter h
    np.testing.assert_allclose(Yd[:n, :2], Y[:n, :2] - (Xd[:n, :2] - pos[:n]) / 4, atol=1e-12)


def test_policy_config_is_the_one_place_of_the_defaults():
    from skills.policy import PolicyConfig

    assert LocalPolicy().config == PolicyConfig()
    assert LocalPolicy(PolicyConfig(n_inducing=8), iterations=3).config == PolicyConfig(n_inducing=8, iterations=3)
    with pytest.raises(SkillError, match="unknown PolicyConfig field"):
        LocalPolicy(inducing=8)


def test_policy_errors():
    with pytest.raises(SkillError, match="inducing"):
        LocalPolicy(n_inducing=1)
    X, Y = np.zeros((10, 3)), np.zeros((10, 3))
    with pytest.raises(DemonstrationError, match="inducing points"):
        LocalPolicy(n_inducing=32).fit(X, Y)
    X[0, 0] = np.nan
    with pytest.raises(DemonstrationError, match="NaN"):
        LocalPolicy(n_inducing=4).fit(X, Y)
    with pytest.raises(DemonstrationError, match="shapes"):
        LocalPolicy(n_inducing=4).fit(np.zeros((10, 3)), np.zeros((9, 3)))
    with pytest.raises(SkillError, match="not trained"):
        LocalPolicy().posterior()


def test_closed_form_q_u_is_the_elbo_optimum(monkeypatch):
    """Each closed-form q(u) written during training lowers the full-data -ELBO (it is the
    optimum of the very ELBO being trained, with the likelihood's own noise)."""
    import gpytorch

    import skills.policy as SP

    orig = SP.LocalPolicy._set_optimal_variational
    changes = []

    def full_loss(model, likelihood, X, Y):
        dt = next(model.parameters()).dtype
        with torch.no_grad():
            mll = gpytorch.mlls.VariationalELBO(likelihood, model, num_data=X.shape[1])
            return -mll(model(X.to(dt)), Y.to(dt)).sum().item()

    def spy(model, likelihood, X, Y):
        before = full_loss(model, likelihood, X, Y)
        orig(model, likelihood, X, Y)
        changes.append(full_loss(model, likelihood, X, Y) - before)

    monkeypatch.setattr(SP.LocalPolicy, "_set_optimal_variational", staticmethod(spy))
    rng = np.random.default_rng(1)
    X = np.concatenate([rng.uniform(-2, 2, (400, 2)), rng.uniform(0, 1, (400, 1))], axis=1)
    Y = _field(X) + rng.normal(0, 0.002, (400, 3))
    LocalPolicy(n_inducing=24, iterations=60, lr=0.05, seed=0, batch_size=128).fit(X, Y)
    assert len(changes) >= 3
    assert max(changes) <= 1e-3 * (1 + abs(min(changes))), changes


def _fallback_data():
    rng = np.random.default_rng(2)
    X = np.concatenate([rng.uniform(-2, 2, (300, 2)), rng.uniform(0, 1, (300, 1))], axis=1)
    return X, _field(X) + rng.normal(0, 0.002, (300, 3))


def test_training_falls_back_to_float64_when_float32_is_not_psd(monkeypatch):
    """A float32 ELBO training whose inducing covariance fails its Cholesky (NotPSDError) is
    redone in float64 from the same start, with a warning, and gives the float64 training."""
    from linear_operator.utils.errors import NotPSDError

    import skills.policy as SP

    X, Y = _fallback_data()
    settings = dict(n_inducing=20, iterations=30, lr=0.05, seed=0, batch_size=128)
    monkeypatch.setattr(SP, "TRAIN_DTYPE", torch.float64)
    reference = LocalPolicy(**settings).fit(X, Y)
    monkeypatch.setattr(SP, "TRAIN_DTYPE", torch.float32)
    orig, tried = SP.LocalPolicy._train_elbo, []

    def failing_in_float32(P0, Xb, Yb, Z0, n, dtype, progress):
        tried.append(dtype)
        if dtype == torch.float32:
            raise NotPSDError("Matrix not positive definite after repeatedly adding jitter up to 1.0e-06.")
        return orig(P0, Xb, Yb, Z0, n, dtype, progress)

    monkeypatch.setattr(SP.LocalPolicy, "_train_elbo", staticmethod(failing_in_float32))
    with pytest.warns(NumericalTrainingWarning, match="again in float64"):
        policy = LocalPolicy(**settings).fit(X, Y)
    assert tried == [torch.float32, torch.float64]
    assert policy.train_dtype == "float64" and reference.train_dtype == "float64"
    assert policy.losses == reference.losses
    Xt = X[:50] * 0.9
    np.testing.assert_array_equal(policy.posterior().predict(Xt)[0].numpy(), reference.posterior().predict(Xt)[0].numpy())


def test_training_not_psd_in_float64_is_a_typed_error(monkeypatch):
    from linear_operator.utils.errors import NotPSDError

    import skills.policy as SP

    def always_failing(*args):
        raise NotPSDError("Matrix not positive definite after repeatedly adding jitter up to 1.0e-06.")

    monkeypatch.setattr(SP.LocalPolicy, "_train_elbo", staticmethod(always_failing))
    X, Y = _fallback_data()
    with pytest.warns(NumericalTrainingWarning), pytest.raises(SkillError, match="n_inducing.*min_lengthscale"):
        LocalPolicy(n_inducing=20, iterations=5, seed=0).fit(X, Y)


def test_float32_training_is_the_default():
    X, Y = _fallback_data()
    assert LocalPolicy(n_inducing=20, iterations=5, seed=0).fit(X, Y).train_dtype == "float32"


def test_conditioning_on_the_training_data_gives_the_trained_posterior_and_on_less_data_less_certainty():
    """`condition_many` keeps the trained kernels and recomputes q(u) in closed form: on the data the
    policy was trained on it is the trained posterior; without half the data the field there
    reverts towards the prior."""
    rng = np.random.default_rng(1)
    X = np.concatenate([rng.uniform(-2, 2, (400, 2)), rng.uniform(0, 1, (400, 1))], axis=1)
    Y = _field(X) + rng.normal(0, 0.002, (400, 3))
    policy = LocalPolicy(n_inducing=24, iterations=40, lr=0.05, seed=0, batch_size=200).fit(X, Y)
    same = LocalPolicy.condition_many([policy], [(X, Y)])[0]
    for name in same.FIELDS:
        np.testing.assert_allclose(getattr(same, name), getattr(policy.posterior(), name), rtol=1e-7, atol=1e-9,
                                   err_msg=name)
    left = X[:, 0] < 0
    half = LocalPolicy.condition_many([policy], [(X[left], Y[left])])[0]
    probe = np.array([[1.5, 0.0, 0.5], [-1.5, 0.0, 0.5]])
    _, var_full = policy.posterior().predict(probe)
    _, var_half = half.predict(probe)
    assert var_half[0, 0] > 3 * var_full[0, 0]                  # right half: its data are gone
    assert var_half[1, 0] == pytest.approx(float(var_full[1, 0]), rel=0.5)   # left half: still there
