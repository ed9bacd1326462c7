import numpy as np
import pytest
import reference_rvm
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


# ---------------------------------------------------------------- against the previous FastRVM
def _rvmtd_like_chain(M, seed, batches=6, rows=200, width=0.08):
    return reference_rvm.gram_chain(M, seed, batches, rows, width, bumps=30)


def _rel(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def _assert_same_fit(new, old, rtol=1e-8, sigma_rtol=1e-6):
    np.testing.assert_array_equal(new.relevant_, old.relevant_)
    assert new.n_iter_ == old.n_iter_
    assert _rel(new.weights_, old.weights_) < rtol
    assert _rel(new.alpha_, old.alpha_) < rtol
    assert new.beta_ == pytest.approx(old.beta_, rel=rtol)
    assert _rel(new.Sigma_, old.Sigma_) < sigma_rtol
    assert new.log_marginal_likelihood_ == pytest.approx(old.log_marginal_likelihood_,
                                                         rel=rtol)


@pytest.mark.parametrize('n', [50, 150, 400])
@pytest.mark.parametrize('seed', [0, 1, 2])
def test_fit_equals_the_previous_implementation_on_noisy_sinc(n, seed):
    _, Phi, t = _sinc(n, seed=seed)
    new = FastRVM(max_iter=10000).fit(Phi, t)
    old = reference_rvm.FastRVM(max_iter=10000).fit(Phi, t)
    _assert_same_fit(new, old, rtol=1e-10, sigma_rtol=1e-10)


@pytest.mark.parametrize('noise_var', [None, 0.09])
def test_fit_gram_equals_the_previous_implementation(noise_var):
    _, Phi, t = _sinc(200, seed=8, noise=0.3)
    args = (Phi.T @ Phi, Phi.T @ t, t @ t, t.size, t.sum())
    new = FastRVM(fit_noise=noise_var is None, noise_var=noise_var).fit_gram(*args)
    old = reference_rvm.FastRVM(fit_noise=noise_var is None, noise_var=noise_var)
    _assert_same_fit(new, old.fit_gram(*args), rtol=1e-10, sigma_rtol=1e-10)
    if noise_var:
        assert new.beta_ == 1 / noise_var


@pytest.mark.parametrize('M, noise_var', [(60, None), (150, None), (150, 0.09)])
def test_warm_started_chain_equals_the_previous_implementation(M, noise_var):
    """fit_gram warm-started on growing statistics, 50 iterations at most, as RVMTD refits;
    many relevance vectors make these fits ill-conditioned, hence the looser tolerances."""
    opts = dict(max_iter=50, fit_noise=noise_var is None, noise_var=noise_var)
    new, old = FastRVM(**opts), reference_rvm.FastRVM(**opts)
    sizes = []
    for stats in _rvmtd_like_chain(M, seed=M):
        new.fit_gram(*stats, warm_start=True)
        old.fit_gram(*stats, warm_start=True)
        _assert_same_fit(new, old, rtol=1e-7, sigma_rtol=1e-5)
        sizes.append(new.relevant_.size)
    assert max(sizes) > M // 5  # the case of interest: many relevance vectors


def test_warm_start_after_set_state_equals_the_previous_implementation():
    stats = list(_rvmtd_like_chain(80, seed=3, batches=3))
    first = reference_rvm.FastRVM(max_iter=50).fit_gram(*stats[0], warm_start=True)
    new, old = FastRVM(max_iter=50), reference_rvm.FastRVM(max_iter=50)
    new.set_state(first.get_state())
    old.set_state(first.get_state())
    for stats_i in stats[1:]:
        _assert_same_fit(new.fit_gram(*stats_i, warm_start=True),
                         old.fit_gram(*stats_i, warm_start=True), rtol=1e-7, sigma_rtol=1e-5)


def test_shortcut_selection_agrees_with_the_direct_formulas(monkeypatch):
    """Every action picked from R = Q^2 / S is the one SparseBayes' deltaML picks."""
    from rvmtd_core import sparse_bayes

    seen = []
    fast = sparse_bayes._Model.select

    def checked(self):
        got, want = fast(self), self.select_direct()
        seen.append(got[0] if got else None)
        assert (got is None) == (want is None)
        if got is not None:
            assert got[:2] == want[:2]
            assert got[2] == pytest.approx(want[2], rel=1e-9)
        return got

    monkeypatch.setattr(sparse_bayes._Model, 'select', checked)
    _, Phi, t = _sinc(150, seed=1)
    FastRVM(max_iter=10000).fit(Phi, t)
    for stats in _rvmtd_like_chain(100, seed=4, batches=3):
        FastRVM(max_iter=50).fit_gram(*stats)
    assert {'add', 'reestimate', 'delete'} <= set(seen)


def test_degenerate_columns_give_the_previous_fit():
    """Null columns (never usable), duplicates (excluded once their twin is in) and more
    bases than rows, where the model's Gram block is near singular."""
    x, Phi, t = _sinc(60, seed=9)
    wide = np.hstack([Phi, np.zeros((60, 3)), Phi[:, ::7], np.exp(-(x[:, None] - x[::3]) ** 2)])
    new = FastRVM(max_iter=2000).fit(wide, t)
    old = reference_rvm.FastRVM(max_iter=2000).fit(wide, t)
    _assert_same_fit(new, old, rtol=1e-9, sigma_rtol=1e-8)
    assert not set(new.relevant_) & set(range(60, 63))


def test_a_reestimate_that_leaves_alpha_unchanged_changes_nothing(monkeypatch):
    """An alpha of 7e-30 re-estimated to itself (the difference rounds to 0) once raised
    ZeroDivisionError mid-training; the previous implementation's numpy division gave a
    no-op."""
    rng = np.random.default_rng(0)
    x = np.linspace(-10, 10, 60)
    Phi = np.exp(-(x[:, None] - x[None, :]) ** 2 / 8.0)
    t = np.sinc(x / np.pi) + 0.05 * rng.standard_normal(x.size)
    captured = {}
    iterate = FastRVM._iterate

    def spy(self, m, *args):
        captured['m'] = m
        return iterate(self, m, *args)

    monkeypatch.setattr(FastRVM, '_iterate', spy)
    FastRVM().fit(Phi, t)
    m = captured['m']
    Sigma, mu, S = m.Sigma.copy(), m.mu.copy(), m.S.copy()
    m.reestimate(0, float(m.alpha[0]))
    m.flush()
    assert np.array_equal(m.Sigma, Sigma) and np.array_equal(m.mu, mu)
    assert np.array_equal(m.S, S)


def test_degenerate_refits_of_a_random_walk_do_not_raise():
    """RVMTD's joint refits of compass random walks (every reward -1) drove an alpha to 0,
    whose log the convergence test took: a math domain error in the middle of training.
    The previous implementation's numpy logs gave -inf, and the fit went on."""
    from rvmtd_core.kernels import GaussianKernel, StateActionKernel, compass_action_kernel
    from rvmtd_core.presets import make_learner

    kernel = StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel())
    learner = make_learner('rvmtd', kernel, 0.1, optimistic_value=0.0, refit_every=1,
                           targets='joint')
    rng = np.random.default_rng(0)
    side = 2.2 * np.sqrt(300)
    for _ in range(3):
        s = rng.uniform(0, side, 2)
        learner.begin_episode()
        for t in range(100):
            a = int(rng.integers(8))
            th = a * np.pi / 4
            s_next = np.clip(s + 0.5 * np.array([np.cos(th), np.sin(th)]), 0, side)
            learner.update(s, a, -1.0, s_next, None if t == 99 else int(rng.integers(8)),
                           False)
            s = s_next
        learner.end_episode()
    assert np.isfinite(learner.q_values_batch(rng.uniform(0, side, (5, 2)))).all()


def test_a_reestimate_that_would_divide_by_zero_drops_the_basis_instead():
    """kappa = 1 / (Sigma_jj + 1 / (alpha_new - alpha_j)) has no finite value when
    Sigma_jj = 1 / (alpha_j - alpha_new): seen on a warm start from another robot's rows.
    The basis is dropped (no finite alpha of it is better) rather than the fit failing."""
    from rvmtd_core import sparse_bayes

    _, Phi, t = _sinc(80, seed=3)
    rvm = FastRVM(max_iter=200).fit(Phi, t)
    cols = sparse_bayes._GramColumns(Phi.T @ Phi, Phi.T @ t)
    active = rvm.relevant_
    m = sparse_bayes._Model(cols, active, np.ones(active.size), rvm.beta_, cols.scale > 0)
    k = m.k
    assert k > 1
    sjj, a = float(m.Sigma[0, 0]), float(m.alpha[0])
    new_alpha = a - 1.0 / sjj
    for _ in range(100):  # the float next to it that makes the denominator exactly 0
        if sjj + 1.0 / (new_alpha - a) == 0.0:
            break
        new_alpha = np.nextafter(new_alpha, np.inf if sjj + 1.0 / (new_alpha - a) > 0
                                 else -np.inf)
    assert sjj + 1.0 / (new_alpha - a) == 0.0
    m.reestimate(0, new_alpha)
    assert m.k == k - 1
    assert np.isfinite(m.Sigma).all()


def test_whitened_rvm_is_the_fast_rvm_on_the_whitened_columns():
    from rvmtd_core.sparse_bayes import WhitenedRVM
    from scipy.linalg import cholesky, solve_triangular

    rng = np.random.default_rng(8)
    centres = np.linspace(-8, 8, 25)
    x = rng.uniform(-10, 10, 150)
    Phi = np.exp(-(x[:, None] - centres[None, :]) ** 2 / 4.0)
    K = np.exp(-(centres[:, None] - centres[None, :]) ** 2 / 4.0)
    t = np.sinc(x / np.pi) + 0.1 * rng.normal(size=x.size)
    L = cholesky(K + 1e-10 * np.eye(K.shape[0]), lower=True)
    Psi = solve_triangular(L, Phi.T, lower=True).T
    direct = FastRVM().fit(Psi, t)
    m = WhitenedRVM(lambda: K).fit_gram(Phi.T @ Phi, Phi.T @ t, t @ t, t.size, t.sum())
    assert m.kept_ == direct.relevant_.size < K.shape[0]
    np.testing.assert_allclose(Phi @ m.weights_, direct.predict(Psi), atol=1e-6)
    np.testing.assert_array_equal(m.relevant_, np.arange(K.shape[0]))
    mean, std = m.predict_relevant(Phi[:5], return_std=True)
    np.testing.assert_allclose(std, direct.predict(Psi[:5], return_std=True)[1], rtol=1e-6)
    again = WhitenedRVM(lambda: K)
    again.set_state(m.get_state())
    np.testing.assert_allclose(again.weights_, m.weights_)
