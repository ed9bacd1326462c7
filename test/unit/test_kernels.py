import numpy as np
import pytest
from rvmtd_core.kernels import (
    GaussianKernel,
    StateActionKernel,
    TableActionKernel,
    compass_action_kernel,
    compass_shifts,
    discrete_action_kernel,
    gaussian_action_kernel,
)


def _psd(K):
    return np.linalg.eigvalsh(0.5 * (K + K.T)).min() > -1e-10


def test_gaussian_kernel_closed_form():
    k = GaussianKernel([0.5, 2.0])
    x, y = np.array([0.3, -1.0]), np.array([1.0, 0.5])
    expected = np.exp(-((0.3 - 1.0) ** 2 / (2 * 0.5) + (-1.0 - 0.5) ** 2 / (2 * 2.0)))
    assert k(x, y)[0, 0] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize('action_kernel', [
    discrete_action_kernel(3), compass_action_kernel(8), gaussian_action_kernel(np.arange(-10, 11))
])
def test_state_action_gram_is_symmetric_psd_and_diag_consistent(action_kernel):
    rng = np.random.default_rng(0)
    k = StateActionKernel(GaussianKernel([0.3, 0.7]), action_kernel)
    S = rng.normal(size=(40, 2))
    A = rng.integers(0, action_kernel.n_actions, 40)
    K = k(S, A)
    assert np.allclose(K, K.T)
    assert _psd(K)
    assert np.allclose(np.diag(K), k.diag(S, A))
    assert np.allclose(k(S[:5], A[:5], S, A), K[:5])


def test_paper_action_kernel_values():
    d = discrete_action_kernel(3).table
    assert d[0, 0] == 1 and d[0, 1] == 0.5 and d[0, 2] == 0
    c = compass_action_kernel().table
    assert [c[0, j] for j in range(8)] == [1, 0.6, 0.3, 0, 0, 0, 0.3, 0.6]


@pytest.mark.parametrize('bad', [[0.0, 1.0], [-1.0], [np.nan], []])
def test_bad_variances_are_refused(bad):
    with pytest.raises(ValueError, match='variances'):
        GaussianKernel(bad)


def test_dimension_mismatch_is_refused():
    with pytest.raises(ValueError, match=r'shape \(n, 2\)'):
        GaussianKernel([1.0, 1.0])(np.zeros((3, 3)))


def test_non_psd_action_table_is_refused():
    with pytest.raises(ValueError, match='positive semi-definite'):
        TableActionKernel([[1.0, 2.0], [2.0, 1.0]])


def test_afterstate_kernel_compares_where_the_actions_lead():
    k = StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel(values=[1] * 5),
                          compass_shifts(0.5))
    # heading 0 (east) from (0, 0) and heading 4 (west) from (1, 0) both lead to (0.5, 0)
    assert k(np.array([[0.0, 0.0]]), [0], np.array([[1.0, 0.0]]), [4])[0, 0] == pytest.approx(1.0)
    # heading 2 (north) from (0, 0) leads to (0, 0.5), east to (0.5, 0): squared distance 0.5
    same = k(np.array([[0.0, 0.0]]), [0], np.array([[0.0, 0.0]]), [2])[0, 0]
    assert same == pytest.approx(np.exp(-0.5 / 2.0))
    rng = np.random.default_rng(1)
    S, A = rng.normal(size=(30, 2)), rng.integers(8, size=30)
    assert _psd(k(S, A))


@pytest.mark.parametrize('shift, weight', [(0.0, 1.0), (0.7, 1.0), (0.7, 0.3)])
def test_columns_match_the_gram_matrix(shift, weight):
    k = StateActionKernel(GaussianKernel([0.4, 0.9]), compass_action_kernel(),
                          compass_shifts(shift), shift_weight=weight)
    assert (k.action_shifts is None) == (shift == 0.0)
    rng = np.random.default_rng(2)
    S, S2, A2 = rng.normal(size=(5, 2)), rng.normal(size=(7, 2)), rng.integers(8, size=7)
    cols = k.columns(S, S2, A2)
    assert cols.shape == (5, 8, 7)
    for a in range(8):
        np.testing.assert_allclose(cols[:, a, :], k(S, np.full(5, a), S2, A2), atol=1e-12)


def test_action_shifts_are_checked():
    with pytest.raises(ValueError, match='action_shifts must have shape'):
        StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel(), np.zeros((3, 2)))
    with pytest.raises(ValueError, match='action_shifts'):
        StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel(),
                          np.full((8, 2), np.nan))


def test_afterstate_kernel_config_round_trips():
    k = StateActionKernel(GaussianKernel([1.0, 2.0]), compass_action_kernel(), compass_shifts(0.5))
    k2 = StateActionKernel.from_config(k.to_config())
    np.testing.assert_allclose(k2.action_shifts, k.action_shifts)
    assert 'action_shifts' not in StateActionKernel(GaussianKernel([1.0, 2.0]),
                                                    compass_action_kernel()).to_config()


def test_a_shift_weight_sums_the_afterstate_and_the_product_kernels():
    state, action = GaussianKernel([0.5, 0.8]), compass_action_kernel()
    plain = StateActionKernel(state, action)
    after = StateActionKernel(state, action, compass_shifts(0.5))
    mixed = StateActionKernel(state, action, compass_shifts(0.5), shift_weight=0.25)
    rng = np.random.default_rng(3)
    S, A = rng.normal(size=(12, 2)), rng.integers(8, size=12)
    S2, A2 = rng.normal(size=(5, 2)), rng.integers(8, size=5)
    np.testing.assert_allclose(mixed(S, A, S2, A2),
                               0.25 * after(S, A, S2, A2) + 0.75 * plain(S, A, S2, A2))
    np.testing.assert_allclose(mixed(S, A), 0.25 * after(S, A) + 0.75 * plain(S, A))
    assert _psd(mixed(S, A))
    back = StateActionKernel.from_config(mixed.to_config())
    np.testing.assert_allclose(back(S, A, S2, A2), mixed(S, A, S2, A2))
    assert 'shift_weight' not in after.to_config()


@pytest.mark.parametrize('weight', [0.0, 1.5, float('nan')])
def test_a_shift_weight_outside_0_1_is_refused(weight):
    with pytest.raises(ValueError, match='shift_weight'):
        StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel(),
                          compass_shifts(0.5), shift_weight=weight)
