import numpy as np
from rvmtd_core.gptd import GPTD
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, discrete_action_kernel


def test_recursive_gptd_equals_the_batch_gp_posterior():
    rng = np.random.default_rng(1)
    k = StateActionKernel(GaussianKernel([0.5]), discrete_action_kernel(2))
    T, g, sig = 7, 0.9, 0.7
    S = rng.normal(size=(T, 1)) * 3
    A = rng.integers(0, 2, T)
    R = rng.normal(size=T)
    L = GPTD(k, nu=1e-8, gamma=g, sigma=sig)
    L.begin_episode()
    for t in range(T):
        term = t == T - 1
        L.update(S[t], A[t], R[t], S[t] if term else S[t + 1], None if term else A[t + 1], term)
    L.end_episode()
    assert len(L.dictionary) == T
    # Sec. 2: alpha = H^T (H K H^T + Sigma)^-1 R, C = H^T (...)^-1 H, Sigma = sigma^2 H H^T
    K = k(S, A)
    H = np.eye(T) - g * np.eye(T, k=1)
    H[T - 1, :] = 0
    H[T - 1, T - 1] = 1
    M = H @ K @ H.T + sig ** 2 * H @ H.T
    assert np.allclose(L.alpha_, H.T @ np.linalg.solve(M, R), atol=1e-10)
    assert np.allclose(L.C_, H.T @ np.linalg.solve(M, H), atol=1e-10)
    mean = L.predict(S, A)
    assert np.allclose(mean, K @ L.alpha_)
