import numpy as np
import pytest
from reference_rvm import fit_batch_rvm
from rvmtd_core.sparse_bayes import FastRVM, log_marginal_likelihood


def _sinc(n, seed=0, noise=0.1):
    rng = np.random.default_rng(seed)
    x = np.linspace(-10, 10, n)
    t = np.sinc(x / np.pi) + rng.normal(0, noise, n)
    Phi = np.exp(-((x[:, None] - x[None, :]) ** 2) / 2.0)
    return x, Phi, t


def test_fast_rvm_reaches_the_batch_fixed_point_marginal_likelihood():
    _, Phi, t = _sinc(80, seed=1)
    fast = FastRVM().fit(Phi, t)
    batch = fit_batch_rvm(Phi, t)
    assert fast.log_marginal_likelihood_ >= batch.log_marginal_likelihood - 1.0
    assert fast.relevant_.size < 20  # sparse
    assert batch.relevant.size < 40


def test_reported_marginal_likelihood_equals_direct_formula():
    _, Phi, t = _sinc(100, seed=2)
    m = FastRVM().fit(Phi, t)
    direct = log_marginal_likelihood(Phi[:, m.relevant_], t, m.alpha_, m.beta_)
    assert m.log_marginal_likelihood_ == pytest.approx(direct, rel=1e-6)


def test_posterior_equals_eq_23_for_the_final_alpha():
    _, Phi, t = _sinc(100, seed=3)
    m = FastRVM().fit(Phi, t)
    P = Phi[:, m.relevant_]
    Sigma = np.linalg.inv(m.beta_ * P.T @ P + np.diag(m.alpha_))  # Eq. 23
    mu = m.beta_ * Sigma @ P.T @ t
    assert np.allclose(m.Sigma_, Sigma, rtol=1e-6, atol=1e-10)
    assert np.allclose(m.weights_, mu, rtol=1e-6, atol=1e-8)


def test_same_relevant_set_as_fastrvm_on_noisy_sinc():
    from fastrvm import _sparsebayes_bindings as sb

    for n, seed in ((150, 0), (300, 5)):
        _, Phi, t = _sinc(n, seed=seed)
        ours = FastRVM(max_iter=10000).fit(Phi, t)
        engine = sb.SparseBayes(sb.Likelihood.Gaussian, 10000, False, False, False, True,
                                False, None)
        ref = engine.inference(Phi, t)
        assert np.array_equal(ours.relevant_, np.sort(np.asarray(ref['relevant_idx']).ravel()))
        assert ours.beta_ == pytest.approx(ref['beta'], rel=1e-4)


def test_fit_gram_equals_fit_on_the_design_matrix():
    _, Phi, t = _sinc(120, seed=4)
    a = FastRVM().fit(Phi, t)
    b = FastRVM().fit_gram(Phi.T @ Phi, Phi.T @ t, t @ t, t.size, t.sum())
    assert np.array_equal(a.relevant_, b.relevant_)
    assert np.allclose(a.weights_, b.weights_, rtol=1e-6)


def test_warm_start_keeps_the_optimum():
    _, Phi, t = _sinc(120, seed=6)
    cold = FastRVM().fit(Phi, t)
    warm = FastRVM().fit(Phi, t)
    warm.fit(Phi, t, warm_start=True)
    assert warm.n_iter_ < cold.n_iter_
    assert warm.log_marginal_likelihood_ >= cold.log_marginal_likelihood_ - 1e-3


def test_predictive_std_matches_its_definition():
    x, Phi, t = _sinc(60, seed=7)
    m = FastRVM().fit(Phi, t)
    mean, std = m.predict(Phi[:5], return_std=True)
    P = Phi[:5, m.relevant_]
    assert np.allclose(std ** 2, 1 / m.beta_ + np.einsum('ij,jk,ik->i', P, m.Sigma_, P))
    assert np.sqrt(np.mean((m.predict(Phi) - np.sinc(x / np.pi)) ** 2)) < 0.1


def test_bad_inputs_name_what_is_wrong():
    with pytest.raises(ValueError, match='targets'):
        FastRVM().fit(np.eye(3), [1.0, np.nan, 0.0])
    with pytest.raises(ValueError, match='Phi'):
        FastRVM().fit(np.eye(3), [1.0, 2.0])


def test_spd_inverse_is_the_symmetric_inverse_and_falls_back_when_singular():
    from rvmtd_core.sparse_bayes import _spd_inverse

    rng = np.random.default_rng(3)
    X = rng.standard_normal((40, 60))
    H = X @ X.T + 0.1 * np.eye(40)
    inv = _spd_inverse(H)
    assert np.array_equal(inv, inv.T)
    np.testing.assert_allclose(inv @ H, np.eye(40), atol=1e-8)
    # Rank 2 of 5: no Cholesky factor; the pseudo-inverse instead of garbage or an error.
    Y = rng.standard_normal((5, 2))
    P = Y @ Y.T
    np.testing.assert_allclose(_spd_inverse(P), np.linalg.pinv(P), atol=1e-10)
