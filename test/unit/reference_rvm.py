"""Test oracle: ``FastRVM`` and the batch fixed point as they were before ``FastRVM``'s
per-iteration overhead was cut (rvmtd_core/sparse_bayes.py at a2bc55d), kept unchanged.

:class:`FastRVM` here is the straightforward incremental algorithm (Tipping & Faul 2003, as
organised in SparseBayes v2): the production class must give the same relevant set and the
same weights, precisions and noise within floating-point tolerance on fixed seeds.
:func:`fit_batch_rvm` is the original fixed point (Eq. 23-25), slow but simple.
Do not optimise this module: it is the "before" that tests and bench/bench_rvm.py compare
against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rvmtd_core._validation import check_finite
from scipy.linalg import lapack

_ALIGN_TOL = 1e-3  # skip adding a basis with |cos| > 1 - tol to one in the model
_MIN_DELTA_LOG_ALPHA = 1e-3
_MIN_DELTA_LOG_BETA = 1e-6
_BETA_MAX_FACTOR = 1e6  # beta <= 1e6 / var(t)


class _DesignColumns:
    """Normalised Gram columns computed on demand from a design matrix."""

    def __init__(self, Phi, t):
        self.Phi = Phi
        self.scale = np.sqrt((Phi * Phi).sum(0))
        self.b = (Phi.T @ t) / np.where(self.scale > 0, self.scale, 1.0)

    def column(self, j):
        return (self.Phi.T @ self.Phi[:, j]) / (self._safe_scale() * self.scale[j])

    def _safe_scale(self):
        return np.where(self.scale > 0, self.scale, 1.0)


class _GramColumns:
    """Normalised Gram columns sliced from a precomputed ``Phi^T Phi``."""

    def __init__(self, G, b):
        self.G = G
        self.scale = np.sqrt(np.maximum(np.diag(G), 0.0))
        safe = np.where(self.scale > 0, self.scale, 1.0)
        self._safe = safe
        self.b = b / safe

    def column(self, j):
        return self.G[:, j] / (self._safe * self._safe[j])


def _spd_inverse(H):
    """Inverse of the symmetric positive definite ``H`` from its Cholesky factor (LAPACK
    potrf + potri: a third of the work of inverting the factor and multiplying it out);
    the pseudo-inverse when ``H`` is not numerically positive definite."""
    c, info = lapack.dpotrf(H, lower=True, clean=False)
    if info == 0:
        inv, info = lapack.dpotri(c, lower=True)
    if info != 0:
        inv = np.linalg.pinv(H)
        return 0.5 * (inv + inv.T)
    low = np.tril(inv)
    return low + np.tril(low, -1).T


@dataclass
class _State:
    active: list  # indices of bases in the model
    alpha: np.ndarray  # their precisions (normalised scale)
    GA: np.ndarray  # (|A|, M) normalised Gram rows of the model's bases
    beta: float
    excluded: np.ndarray = None  # in the model, or nearly parallel to a basis in it
    Sigma: np.ndarray = None
    mu: np.ndarray = None
    S: np.ndarray = None
    Q: np.ndarray = None


class FastRVM:
    """Relevance Vector Machine fitted by fast marginal-likelihood maximisation.

    :param max_iter: cap on add / delete / re-estimate iterations per fit.
    :param fit_noise: re-estimate the noise precision ``beta`` (Eq. 25); otherwise keep
        ``beta = 1 / noise_var``.
    :param noise_var: initial noise variance; default ``(0.1 std(t))^2``.
    :param beta_every: after the first 10 iterations, re-estimate ``beta`` every this many.

    Learned state (trailing underscore): ``relevant_`` (indices of the relevance vectors
    among the columns), ``weights_`` (their posterior mean weights), ``alpha_`` (their
    precisions), ``Sigma_`` (posterior covariance of those weights), ``beta_``,
    ``log_marginal_likelihood_``, ``n_iter_``.
    """

    def __init__(self, max_iter=1000, fit_noise=True, noise_var=None, beta_every=5):
        if int(max_iter) < 1:
            raise ValueError(f'max_iter must be >= 1, got {max_iter!r}')
        if noise_var is not None and not float(noise_var) > 0:
            raise ValueError(f'noise_var must be > 0, got {noise_var!r}')
        self.max_iter = int(max_iter)
        self.fit_noise = bool(fit_noise)
        self.noise_var = noise_var
        self.beta_every = int(beta_every)
        self.relevant_ = np.zeros(0, dtype=int)
        self.weights_ = np.zeros(0)
        self.alpha_ = np.zeros(0)
        self.Sigma_ = np.zeros((0, 0))
        self.beta_ = None
        self.log_marginal_likelihood_ = -np.inf
        self.n_iter_ = 0
        self.n_basis_ = 0

    # ------------------------------------------------------------------ public API
    def fit(self, Phi, t, warm_start=False):
        """Fit on a design matrix.

        :param Phi: design matrix of shape ``(N, M)``, one column per basis function.
        :param t: targets of shape ``(N,)``.
        :param warm_start: start from the previous fit's relevance vectors and noise.
        """
        Phi = check_finite('Phi', Phi)
        t = check_finite('targets', t).reshape(-1)
        if Phi.ndim != 2 or Phi.shape[0] != t.size:
            raise ValueError(f'Phi must have shape (N, M) with N = len(t) = {t.size}')
        cols = _DesignColumns(Phi, t)
        return self._fit(cols, float(t @ t), t.size, float(t.sum()), warm_start)

    def fit_gram(self, G, b, tt, n, t_sum, warm_start=False):
        """Fit from sufficient statistics of a (possibly weighted) design matrix.

        :param G: ``Phi^T W Phi``, shape ``(M, M)``.
        :param b: ``Phi^T W t``, shape ``(M,)``.
        :param tt: ``t^T W t``. :param n: total weight ``sum W``. :param t_sum: ``sum W t``.
        """
        G = check_finite('Phi^T Phi', G)
        b = check_finite('Phi^T t', b).reshape(-1)
        if G.shape != (b.size, b.size):
            raise ValueError(f'Phi^T Phi must have shape ({b.size}, {b.size}), got {G.shape}')
        return self._fit(_GramColumns(G, b), float(tt), float(n), float(t_sum), warm_start)

    def predict(self, Phi, return_std=False):
        """Predictive mean (and standard deviation) of the fitted model.

        :param Phi: features of shape ``(m, M)`` over all the columns fitted on.
        """
        Phi = np.atleast_2d(Phi)
        return self.predict_relevant(Phi[:, self.relevant_], return_std)

    def predict_relevant(self, Phi_r, return_std=False):
        """As :meth:`predict`, from the features of the relevance vectors only, ``(m, r)``."""
        mean = Phi_r @ self.weights_
        if not return_std:
            return mean
        beta = self.beta_ if self.beta_ else np.inf
        var = 1.0 / beta + np.einsum('ij,jk,ik->i', Phi_r, self.Sigma_, Phi_r)
        return mean, np.sqrt(np.maximum(var, 0.0))

    # ------------------------------------------------------------------ the algorithm
    def _fit(self, cols, tt, n, t_sum, warm_start):
        M = cols.b.size
        self.n_basis_ = M
        if M == 0 or n <= 0:
            self._clear()
            return self
        var_t = max(tt / n - (t_sum / n) ** 2, 0.0)
        if var_t <= 1e-300 and tt <= 1e-300:
            # All targets zero: the empty model is the maximum-likelihood answer.
            self._clear()
            self.beta_ = 1.0 / self.noise_var if self.noise_var else 1e6
            return self
        var_t = max(var_t, 1e-12 * max(tt / n, 1e-300))
        beta_max = _BETA_MAX_FACTOR / var_t
        usable = cols.scale > 0
        st = self._initial_state(cols, var_t, warm_start, usable)
        self._refresh_excluded(st)
        self._full_stats(st, cols)
        it = 0
        for it in range(1, self.max_iter + 1):
            action = self._select(st, cols, usable)
            if action is None:
                if self._update_beta(st, cols, tt, n, beta_max, it, force=True):
                    continue
                break
            kind, j, new_alpha = action
            if kind == 'reestimate':
                pos = st.active.index(j)
                converged = abs(np.log(new_alpha) - np.log(st.alpha[pos])) < _MIN_DELTA_LOG_ALPHA
                self._reestimate(st, pos, new_alpha)
                if converged:
                    if self._update_beta(st, cols, tt, n, beta_max, it, force=True):
                        continue
                    break
            elif kind == 'add':
                self._add(st, cols, j, new_alpha)
            else:
                self._delete(st, st.active.index(j))
            self._update_beta(st, cols, tt, n, beta_max, it)
        self.n_iter_ = it
        self._finish(st, cols, tt, n)
        return self

    def _clear(self):
        self.relevant_ = np.zeros(0, dtype=int)
        self.weights_ = np.zeros(0)
        self.alpha_ = np.zeros(0)
        self.Sigma_ = np.zeros((0, 0))
        self.log_marginal_likelihood_ = -np.inf
        self.n_iter_ = 0

    def _initial_state(self, cols, var_t, warm_start, usable):
        beta = 1.0 / self.noise_var if self.noise_var else 1.0 / (0.01 * var_t)
        if warm_start and self.relevant_.size and self.beta_:
            keep = [
                (int(j), a)
                for j, a in zip(self.relevant_, self.alpha_)
                if j < cols.b.size and usable[j]
            ]
            if keep:
                active = [j for j, _ in keep]
                # alpha_ holds weight precisions; the normalised basis has alpha / scale^2.
                alpha = np.array([a / cols.scale[j] ** 2 for j, a in keep])
                GA = np.vstack([cols.column(j) for j in active])
                beta = self.beta_ if self.fit_noise else beta
                return _State(active, alpha, GA, beta)
        # Eq. 28 for the single basis best aligned with the targets.
        bj = np.where(usable, np.abs(cols.b), -np.inf)
        j = int(np.argmax(bj))
        p = beta  # normalised column: beta ||phi||^2 = beta
        q = beta * cols.b[j]
        alpha = p * p / (q * q - p) if q * q > p else 1e3
        return _State([j], np.array([alpha]), cols.column(j)[None, :], beta)

    @staticmethod
    def _refresh_excluded(st):
        st.excluded = (np.abs(st.GA) > 1.0 - _ALIGN_TOL).any(0)
        st.excluded[st.active] = True

    def _full_stats(self, st, cols):
        """Recompute Sigma, mu, S, Q from scratch (Eq. 23 and the S, Q definitions)."""
        A = st.active
        G_AA = st.GA[:, A]
        H = st.beta * G_AA + np.diag(st.alpha)
        st.Sigma = _spd_inverse(H)
        st.mu = st.beta * st.Sigma @ cols.b[A]
        BPhi = st.beta * st.GA
        st.S = st.beta - np.einsum('im,im->m', BPhi, st.Sigma @ BPhi)
        st.Q = st.beta * cols.b - BPhi.T @ st.mu

    def _select(self, st, cols, usable):
        """Pick the action with the largest increase of the log marginal likelihood.

        :return: ``(kind, index, new_alpha)`` or ``None`` when nothing improves it.
        """
        with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
            A = st.active
            a = st.alpha
            SA, QA = st.S[A], st.Q[A]
            denom = a - SA
            sA = a * SA / denom  # Eq. 27 for the bases in the model
            qA = a * QA / denom
            thetaA = qA * qA - sA
            if len(A) > 1 and (thetaA <= 0).any():
                # Deletions take priority (SparseBayes' PriorityDeletion).
                de = np.flatnonzero(thetaA <= 0)
                dL = -0.5 * (qA[de] ** 2 / (sA[de] + a[de]) - np.log1p(sA[de] / a[de]))
                return 'delete', A[int(de[np.argmax(dL)])], np.inf
            best, choice = 0.0, None
            re = np.flatnonzero(thetaA > 0)
            if re.size:
                na = sA[re] ** 2 / thetaA[re]
                d = 1.0 / na - 1.0 / a[re]
                dL = 0.5 * (QA[re] ** 2 * d / (SA[re] * d + 1.0) - np.log1p(SA[re] * d))
                dL[~np.isfinite(dL)] = -np.inf
                k = int(np.argmax(dL))
                if dL[k] > best:
                    best, choice = dL[k], ('reestimate', A[int(re[k])], float(na[k]))
            # Add: out of the model (s = S, q = Q there), theta > 0, not nearly parallel to
            # a basis in the model, with S > 0 (numerically meaningful).
            S, Q = st.S, st.Q
            Q2 = Q * Q
            cand = np.flatnonzero(usable & ~st.excluded & (S > 0) & (Q2 > S))
            if cand.size:
                ratio = Q2[cand] / S[cand]
                dL = 0.5 * (ratio - 1.0 - np.log(ratio))
                k = int(np.argmax(dL))
                if dL[k] > best:
                    j = int(cand[k])
                    best, choice = dL[k], ('add', j, float(S[j] ** 2 / (Q2[j] - S[j])))
            return choice

    def _reestimate(self, st, pos, new_alpha):
        Sigma_j = st.Sigma[:, pos].copy()
        kappa = 1.0 / (Sigma_j[pos] + 1.0 / (new_alpha - st.alpha[pos]))
        mu_j = st.mu[pos]
        st.Sigma -= kappa * np.outer(Sigma_j, Sigma_j)
        st.mu -= kappa * mu_j * Sigma_j
        tmp = st.beta * (Sigma_j @ st.GA)
        st.S += kappa * tmp * tmp
        st.Q += kappa * mu_j * tmp
        st.alpha[pos] = new_alpha

    def _add(self, st, cols, j, new_alpha):
        col = cols.column(j)
        A = st.active
        BPhi_j = st.beta * col
        tmp = st.Sigma @ BPhi_j[A]
        s_ii = 1.0 / (new_alpha + st.S[j])
        s_i = -s_ii * tmp
        n = len(A)
        Sigma = np.empty((n + 1, n + 1))
        Sigma[:n, :n] = st.Sigma + s_ii * np.outer(tmp, tmp)
        Sigma[:n, n] = Sigma[n, :n] = s_i
        Sigma[n, n] = s_ii
        mu_i = s_ii * st.Q[j]
        mCi = BPhi_j - st.beta * (tmp @ st.GA)
        st.mu = np.append(st.mu - mu_i * tmp, mu_i)
        st.S -= s_ii * mCi * mCi
        st.Q -= mu_i * mCi
        st.Sigma = Sigma
        st.GA = np.vstack([st.GA, col[None, :]])
        st.alpha = np.append(st.alpha, new_alpha)
        st.active = A + [j]
        st.excluded |= np.abs(col) > 1.0 - _ALIGN_TOL
        st.excluded[j] = True

    def _delete(self, st, pos):
        Sigma_jj = st.Sigma[pos, pos]
        Sigma_j = st.Sigma[:, pos].copy()
        mu_j = st.mu[pos]
        jPm = st.beta * (Sigma_j @ st.GA)
        st.S += jPm * jPm / Sigma_jj
        st.Q += jPm * mu_j / Sigma_jj
        Sigma = st.Sigma - np.outer(Sigma_j, Sigma_j) / Sigma_jj
        mu = st.mu - mu_j / Sigma_jj * Sigma_j
        keep = np.arange(len(st.active)) != pos
        st.Sigma = Sigma[np.ix_(keep, keep)]
        st.mu = mu[keep]
        st.GA = st.GA[keep]
        st.alpha = st.alpha[keep]
        st.active = [a for i, a in enumerate(st.active) if i != pos]
        self._refresh_excluded(st)

    def _update_beta(self, st, cols, tt, n, beta_max, it, force=False):
        """Eq. 25: beta = (N - sum gamma) / ||t - Phi mu||^2; return True if it moved."""
        if not self.fit_noise:
            return False
        if not force and not (it <= 10 or it % self.beta_every == 0):
            return False
        A = st.active
        gamma = 1.0 - st.alpha * np.diag(st.Sigma)
        err = tt - 2.0 * st.mu @ cols.b[A] + st.mu @ st.GA[:, A] @ st.mu
        err = max(err, 1e-300)
        new_beta = min(max((n - gamma.sum()) / err, 1e-300), beta_max)
        changed = abs(np.log(new_beta) - np.log(st.beta)) > _MIN_DELTA_LOG_BETA
        st.beta = new_beta
        if changed:
            self._full_stats(st, cols)
        return changed

    def _finish(self, st, cols, tt, n):
        A = np.asarray(st.active)
        order = np.argsort(A)
        A = A[order]
        scale = cols.scale[A]
        Sigma = st.Sigma[np.ix_(order, order)]
        mu = st.mu[order]
        alpha = st.alpha[order]
        self.relevant_ = A
        self.weights_ = mu / scale
        self.alpha_ = alpha * scale**2
        self.Sigma_ = Sigma / np.outer(scale, scale)
        self.beta_ = float(st.beta)
        G_AA = st.GA[order][:, A]
        H = st.beta * G_AA + np.diag(alpha)
        _, logdet = np.linalg.slogdet(H)
        fit = st.beta * tt - st.beta * mu @ cols.b[A]
        self.log_marginal_likelihood_ = float(
            -0.5 * (n * np.log(2 * np.pi) - n * np.log(st.beta) - np.log(alpha).sum()
                    + logdet + fit)
        )

    # ------------------------------------------------------------------ persistence
    def get_state(self, prefix='rvm_'):
        return {
            prefix + 'relevant': self.relevant_,
            prefix + 'weights': self.weights_,
            prefix + 'alpha': self.alpha_,
            prefix + 'Sigma': self.Sigma_,
            prefix + 'beta': np.array([np.nan if self.beta_ is None else self.beta_]),
        }

    def set_state(self, arrays, prefix='rvm_'):
        self.relevant_ = np.asarray(arrays[prefix + 'relevant'], dtype=int)
        self.weights_ = np.asarray(arrays[prefix + 'weights'], dtype=float)
        self.alpha_ = np.asarray(arrays[prefix + 'alpha'], dtype=float)
        self.Sigma_ = np.asarray(arrays[prefix + 'Sigma'], dtype=float)
        beta = float(np.asarray(arrays[prefix + 'beta']).reshape(-1)[0])
        self.beta_ = None if np.isnan(beta) else beta
        r = self.relevant_.size
        if self.weights_.size != r or self.alpha_.size != r or self.Sigma_.shape != (r, r):
            raise ValueError('RVM arrays in the model file have inconsistent shapes')


@dataclass
class BatchRVMResult:
    """Outcome of :func:`fit_batch_rvm`."""

    relevant: np.ndarray
    weights: np.ndarray
    alpha: np.ndarray
    beta: float
    log_marginal_likelihood: float
    n_iter: int


def log_marginal_likelihood(Phi, t, alpha, beta):
    """Eq. 21 directly: ``log N(t | 0, Phi A^-1 Phi^T + beta^-1 I)`` over the given bases."""
    Phi = np.atleast_2d(Phi)
    C = Phi @ np.diag(1.0 / np.asarray(alpha)) @ Phi.T + np.eye(t.size) / beta
    _, logdet = np.linalg.slogdet(C)
    return float(-0.5 * (t.size * np.log(2 * np.pi) + logdet + t @ np.linalg.solve(C, t)))


def fit_batch_rvm(Phi, t, max_iter=5000, tol=1e-6, alpha_max=1e12, fit_noise=True):
    """The original RVM fixed point (Tipping 2001; paper Eq. 23-25), as a reference.

    ``alpha_i = gamma_i / mu_i^2``, ``beta^-1 = ||t - Phi mu||^2 / (N - sum gamma)`` with
    ``gamma_i = 1 - alpha_i Sigma_ii``; bases whose ``alpha`` passes ``alpha_max`` are pruned.
    """
    Phi = check_finite('Phi', Phi)
    t = check_finite('targets', t).reshape(-1)
    N, M = Phi.shape
    beta = 1.0 / (0.01 * max(np.var(t), 1e-12))
    alpha = np.full(M, 1.0 / M)
    keep = np.arange(M)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (it is the reported iteration count)
        P = Phi[:, keep]
        Sigma = np.linalg.inv(beta * P.T @ P + np.diag(alpha))  # Eq. 23
        mu = beta * Sigma @ P.T @ t
        gamma = 1.0 - alpha * np.diag(Sigma)
        new_alpha = gamma / np.maximum(mu * mu, 1e-300)  # Eq. 24
        if fit_noise:
            resid = t - P @ mu
            beta = (N - gamma.sum()) / max(resid @ resid, 1e-300)  # Eq. 25
        delta = np.max(np.abs(np.log(new_alpha) - np.log(alpha)))
        alive = new_alpha < alpha_max
        alpha = new_alpha[alive]
        keep = keep[alive]
        if delta < tol and alive.all():
            break
    P = Phi[:, keep]
    Sigma = np.linalg.inv(beta * P.T @ P + np.diag(alpha))
    mu = beta * Sigma @ P.T @ t
    return BatchRVMResult(
        keep, mu, alpha, float(beta), log_marginal_likelihood(P, t, alpha, beta), it
    )


def gram_chain(M, seed, batches, rows, width, bumps):
    """RVMTD-like statistics ``(G, b, tt, n, t_sum)`` after each batch of ``rows`` rows:
    Gaussian features of width ``width`` against ``M`` dictionary points in the unit square,
    targets a sum of ``bumps`` random bumps plus noise (many relevance vectors). Shared by the
    tests against the previous FastRVM and by ``bench/bench_rvm.py``."""
    rng = np.random.default_rng(seed)
    D = rng.uniform(0, 1, (M, 2))
    centres = rng.uniform(0, 1, (bumps, 2))
    amp = rng.normal(0, 1, bumps)
    G, b = np.zeros((M, M)), np.zeros(M)
    tt = n = t_sum = 0.0
    for _ in range(batches):
        X = rng.uniform(0, 1, (rows, 2))
        P = np.exp(-((X[:, None] - D[None]) ** 2).sum(-1) / (2 * width ** 2))
        near = np.exp(-((X[:, None] - centres[None]) ** 2).sum(-1) / (2 * 0.1 ** 2))
        y = near @ amp + rng.normal(0, 0.3, rows)
        G += P.T @ P
        b += P.T @ y
        tt, n, t_sum = tt + y @ y, n + rows, t_sum + y.sum()
        yield G.copy(), b.copy(), tt, n, t_sum
