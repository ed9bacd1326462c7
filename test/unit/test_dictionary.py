import numpy as np
import pytest
from rvmtd_core.dictionary import ALDDictionary
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, discrete_action_kernel


def _kernel():
    return StateActionKernel(GaussianKernel([0.2, 0.5]), discrete_action_kernel(3))


def test_ald_residual_equals_direct_least_squares_residual():
    rng = np.random.default_rng(3)
    k = _kernel()
    D = ALDDictionary(k, nu=1e-3)
    for _ in range(300):
        D.observe(rng.uniform(-1, 1, size=2), int(rng.integers(3)))
    assert 5 < len(D) < 300
    for _ in range(20):
        s, a = rng.normal(size=2), int(rng.integers(3))
        delta, coef, kv = D.residual(s, a)
        # min_c ||sum_j c_j phi(x_j) - phi(x)||^2 = c^T K c - 2 c^T k + k(x, x), solved afresh
        K = k(D.states_, D.actions_)
        c, *_ = np.linalg.lstsq(K, kv, rcond=None)
        direct = c @ K @ c - 2 * c @ kv + 1.0
        assert delta == pytest.approx(direct, abs=1e-8)


def test_incremental_inverse_matches_direct_inverse():
    rng = np.random.default_rng(4)
    D = ALDDictionary(_kernel(), nu=0.05)
    for _ in range(200):
        D.observe(rng.uniform(-2, 2, size=2), int(rng.integers(3)))
    K = D.kernel(D.states_, D.actions_)
    assert np.allclose(D.K_, K)
    assert np.allclose(D.K_inv_ @ K, np.eye(len(D)), atol=1e-6)


def test_only_novel_pairs_enter_and_the_cap_holds():
    D = ALDDictionary(_kernel(), nu=0.1, max_size=3)
    assert D.observe([0, 0], 0)[0]
    assert not D.observe([0, 0], 0)[0]  # the same pair again: residual 0
    D.observe([5, 5], 1)
    D.observe([-5, 5], 2)
    assert not D.observe([9, -9], 0)[0]
    assert len(D) == 3


@pytest.mark.parametrize('nu', [0, -1, float('nan')])
def test_bad_nu_is_refused(nu):
    with pytest.raises(ValueError, match='nu'):
        ALDDictionary(_kernel(), nu=nu)
