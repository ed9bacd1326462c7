"""Sparse Bayesian regression: the Relevance Vector Machine (paper Eq. 17-29).

:class:`FastRVM` is the fast marginal-likelihood algorithm of Tipping & Faul (2003), as
organised in SparseBayes v2: bases are added, deleted or re-estimated one at a time, and
``Sigma``, ``mu``, ``S`` and ``Q`` are updated incrementally after each action (rank-one for
a re-estimate, block growth for an addition, block shrink for a deletion); they are
refactorised (Cholesky) only after the noise precision changes.

The algorithm only ever needs inner products ``phi_m^T phi_j``, ``phi_m^T t`` and ``t^T t``,
so it runs either on a design matrix (:meth:`FastRVM.fit`) or on sufficient statistics
``Phi^T Phi, Phi^T t`` accumulated elsewhere (:meth:`FastRVM.fit_gram`), which is how RVMTD
uses one observation per visited pair without storing them.

RVMTD refits often on small models, so the cost per iteration is mostly Python and numpy
call overhead: one vector ``R = Q^2 / S`` ranks every re-estimate and addition (both gain
``(R - 1 - log R) / 2``), the model's arrays live in preallocated buffers, and the rank-one
updates go through BLAS in place. The straightforward implementation of the same
algorithm, and the original RVM fixed point (Eq. 23-25), are kept with the tests
(``test/unit/reference_rvm.py``) as oracles: fits equal the former's within floating-point
tolerance.
"""

from __future__ import annotations

import math

import numpy as np
from rvmtd_core._validation import check_finite
from scipy.linalg import blas, cholesky, lapack, solve_triangular

_ALIGN_TOL = 1e-3  # skip adding a basis with |cos| > 1 - tol to one in the model
_MIN_DELTA_LOG_ALPHA = 1e-3
_MIN_DELTA_LOG_BETA = 1e-6
_BETA_MAX_FACTOR = 1e6  # beta <= 1e6 / var(t)


class _DesignColumns:
    """Normalised Gram columns computed on demand from a design matrix."""

    def __init__(self, Phi, t):
        self.Phi = Phi
        self.scale = np.sqrt(np.einsum('ij,ij->j', Phi, Phi))
        self._safe = np.where(self.scale > 0, self.scale, 1.0)
        self.b = (Phi.T @ t) / self._safe

    def column_into(self, j, out):
        np.dot(self.Phi[:, j], self.Phi, out=out)
        out /= self._safe
        out /= self.scale[j]

    def rows(self, idx):
        """Columns ``idx`` as rows, ``(len(idx), M)``."""
        idx = np.asarray(idx, dtype=np.intp)
        return (self.Phi[:, idx].T @ self.Phi) / (self.scale[idx, None] * self._safe)


class _GramColumns:
    """Normalised Gram columns sliced from a precomputed ``Phi^T Phi``."""

    def __init__(self, G, b):
        self.G = G
        self.scale = np.sqrt(np.maximum(np.diag(G), 0.0))
        safe = np.where(self.scale > 0, self.scale, 1.0)
        self._safe = safe
        self.b = b / safe

    def column_into(self, j, out):
        np.divide(self.G[:, j], self._safe * self._safe[j], out=out)

    def rows(self, idx):
        """Columns ``idx`` as rows, ``(len(idx), M)``."""
        idx = np.asarray(idx, dtype=np.intp)
        return self.G[:, idx].T / (self._safe[idx, None] * self._safe)


def _spd_inverse(H):
    """Inverse of the symmetric positive definite ``H`` from its Cholesky factor (LAPACK
    potrf + potri: a third of the work of inverting the factor and multiplying it out);
    the pseudo-inverse when ``H`` is not numerically positive definite."""
    c, info = lapack.dpotrf(H, lower=True, clean=True)
    if info == 0:
        inv, info = lapack.dpotri(c, lower=True)  # the lower triangle; the upper stays zero
    if info != 0:
        inv = np.linalg.pinv(H)
        return 0.5 * (inv + inv.T)
    inv += inv.T
    inv.flat[::inv.shape[0] + 1] *= 0.5
    return inv


def _rank_one_update(A, c, x):
    """``A += c x x^T`` in place (BLAS dger) for a symmetric contiguous ``A``."""
    view = A if A.flags.f_contiguous else A.T  # dger works in place on Fortran order only
    if blas.dger(c, x, x, a=view, overwrite_a=True) is not view:  # it worked on a copy
        A += c * np.multiply.outer(x, x)


class _Model:
    """One fit's working state: the bases in the model and buffers reused every iteration.

    The first ``k`` entries of ``act`` (basis indices), ``alpha``, ``mu`` and ``bA`` (the
    bases' ``Phi^T t``), and the first ``k`` rows of ``GA`` (their normalised Gram rows),
    belong to the bases in the model, in the order they entered; ``*_k`` are views of those
    entries, and capacity grows by doubling. ``Sigma`` and ``GAA`` (the model's Gram block)
    are contiguous ``(k, k)`` arrays; ``S`` and ``Q`` hold every basis' sparsity and quality.
    """

    def __init__(self, cols, active, alpha, beta, usable):
        M = cols.b.size
        k = len(active)
        cap = min(M, max(2 * k, 16))
        self.cols, self.b, self.M, self.k, self.beta = cols, cols.b, M, k, float(beta)
        self.usable = usable
        self.GA = np.empty((cap, M))
        self.GA[:k] = cols.rows(active)
        self.act = np.zeros(cap, dtype=np.intp)
        self.act[:k] = active
        self.alpha = np.zeros(cap)
        self.alpha[:k] = alpha
        self.mu = np.zeros(cap)
        self.bA = np.zeros(cap)  # b of the bases in the model
        self.bA[:k] = self.b.take(self.act[:k])
        self.GAA = self.GA[:k].take(self.act[:k], axis=1)
        self.S = np.empty(M)
        self.Q = np.empty(M)
        self.addable = np.empty(M)  # 1.0 where a basis may be added, else 0.0
        self._R = np.empty(M)
        self._t1 = np.empty(M)
        self.pending = None  # a deferred update of S and Q, for flush()
        self._set_k(k)
        self.refresh_excluded()
        self.refactor()

    def _set_k(self, k):
        """Set the model's size and the views of its first ``k`` entries."""
        self.k = k
        self.act_k, self.alpha_k, self.mu_k = self.act[:k], self.alpha[:k], self.mu[:k]
        self.bA_k, self.GA_k = self.bA[:k], self.GA[:k]

    def _grow(self):
        cap = min(self.M, 2 * self.act.size)
        for name in ('act', 'alpha', 'mu', 'bA'):
            old = getattr(self, name)
            new = np.zeros(cap, dtype=old.dtype)
            new[:old.size] = old
            setattr(self, name, new)
        GA = np.empty((cap, self.M))
        GA[:self.k] = self.GA[:self.k]
        self.GA = GA
        self._set_k(self.k)

    def refresh_excluded(self):
        """Bases that may not be added: in the model, nearly parallel to one in it, or null."""
        excluded = (np.abs(self.GA_k) > 1.0 - _ALIGN_TOL).any(0)
        excluded[self.act_k] = True
        np.logical_and(self.usable, ~excluded, out=excluded)
        self.addable[:] = excluded

    def refactor(self):
        """Sigma, mu, S, Q from scratch (Eq. 23 and the definitions of S and Q)."""
        k, beta = self.k, self.beta
        GA = self.GA_k
        H = beta * self.GAA
        H.flat[::k + 1] += self.alpha_k
        self.Sigma = Sigma = _spd_inverse(H)
        np.einsum('im,im->m', np.dot(Sigma, GA), GA, out=self.S)
        self.S *= -beta * beta
        self.S += beta
        mu = self.mu_k
        np.dot(Sigma, self.bA_k, out=mu)
        mu *= beta
        np.dot(mu, GA, out=self.Q)
        self.Q -= self.b
        self.Q *= -beta

    # -------------------------------------------------------------- action selection
    def select(self):
        """The action with the largest increase of the log marginal likelihood.

        The increase of re-estimating a basis in the model, and of adding one out of it,
        are both ``(R - 1 - log R) / 2`` with ``R = Q^2 / S`` (S and Q as the model stands),
        so one vector of ``R`` ranks them all; a basis in the model needs ``theta = q^2 - s
        > 0``, that is ``R > 1 - S / alpha``; one out of it ``R > 1`` with ``S > 0``. Any
        value these shortcuts cannot rank goes through :meth:`select_direct`. Deletions (a
        basis in the model with ``theta <= 0``) take priority, as in SparseBayes.

        :return: ``(kind, index, new_alpha)`` with ``index`` a position in the model for
            'reestimate' and 'delete', a basis for 'add'; ``None`` when nothing improves.
        """
        k = self.k
        S, Q, R = self.S, self.Q, self._R
        np.multiply(Q, Q, out=R)
        np.divide(R, S, out=R)
        act = self.act_k
        a = self.alpha_k
        SA = S.take(act)
        RA = R.take(act)
        v = SA / a
        v += RA  # > 1 where theta > 0; S <= 0 (no meaningful R) makes it < 1 or nan
        v_min = v[v.argmin()]  # nan if any is (argmin is cheaper than min)
        if not v_min > 1.0:
            if k > 1 and v_min <= 1.0:
                return self._select_deletion(v <= 1.0)
            return self.select_direct()
        g = np.log(RA)
        np.subtract(RA, g, out=g)
        i = int(g.argmax())
        best = 0.5 * (float(g[i]) - 1.0)
        if not math.isfinite(best):
            return self.select_direct()
        choice = None
        if best > 0.0:
            Si, Qi, ai = float(SA[i]), float(Q[act[i]]), float(a[i])
            denom = ai - Si
            if denom == 0.0:
                return self.select_direct()  # numpy's inf and nan handle what floats cannot
            s, q = ai * Si / denom, ai * Qi / denom
            theta = q * q - s
            if not theta > 0.0:
                return self.select_direct()
            choice = ('reestimate', i, s * s / theta)
        else:
            best = 0.0
        R *= self.addable
        j = int(R.argmax())
        r = float(R[j])
        if not math.isfinite(r):
            return self.select_direct()
        if r > 1.0:
            Sj = float(S[j])
            if not Sj > 0.0:
                return self.select_direct()
            dL = 0.5 * (r - 1.0 - math.log(r))
            if dL > best:
                Qj = float(Q[j])
                choice = ('add', j, Sj * Sj / (Qj * Qj - Sj))
        return choice

    def _select_deletion(self, de):
        """The deletion (of those at positions ``de``) that most increases the likelihood."""
        de = np.flatnonzero(de)
        if de.size == 1:
            return 'delete', int(de[0]), np.inf
        a = self.alpha.take(de)
        SA = self.S.take(self.act.take(de))
        QA = self.Q.take(self.act.take(de))
        denom = a - SA
        sA = a * SA / denom
        qA = a * QA / denom
        dL = -0.5 * (qA * qA / (sA + a) - np.log1p(sA / a))
        return 'delete', int(de[np.argmax(dL)]), np.inf

    def select_direct(self):
        """:meth:`select` by the direct formulas (SparseBayes' deltaML), deletions first."""
        k = self.k
        act = self.act_k
        a = self.alpha_k
        SA, QA = self.S[act], self.Q[act]
        denom = a - SA
        sA = a * SA / denom  # Eq. 27 for the bases in the model
        qA = a * QA / denom
        thetaA = qA * qA - sA
        if k > 1 and (thetaA <= 0).any():
            # Deletions take priority (SparseBayes' PriorityDeletion).
            de = np.flatnonzero(thetaA <= 0)
            dL = -0.5 * (qA[de] ** 2 / (sA[de] + a[de]) - np.log1p(sA[de] / a[de]))
            return 'delete', int(de[np.argmax(dL)]), np.inf
        best, choice = 0.0, None
        re = np.flatnonzero(thetaA > 0)
        if re.size:
            na = sA[re] ** 2 / thetaA[re]
            d = 1.0 / na - 1.0 / a[re]
            dL = 0.5 * (QA[re] ** 2 * d / (SA[re] * d + 1.0) - np.log1p(SA[re] * d))
            dL[~np.isfinite(dL)] = -np.inf
            i = int(np.argmax(dL))
            if dL[i] > best:
                best, choice = dL[i], ('reestimate', int(re[i]), float(na[i]))
        # Add: out of the model (s = S, q = Q there), theta > 0, not nearly parallel to
        # a basis in the model, with S > 0 (numerically meaningful).
        S, Q = self.S, self.Q
        Q2 = Q * Q
        cand = np.flatnonzero((self.addable > 0) & (S > 0) & (Q2 > S))
        if cand.size:
            ratio = Q2[cand] / S[cand]
            dL = 0.5 * (ratio - 1.0 - np.log(ratio))
            i = int(np.argmax(dL))
            if dL[i] > best:
                j = int(cand[i])
                choice = ('add', j, float(S[j] ** 2 / (Q2[j] - S[j])))
        return choice

    # -------------------------------------------------------------- actions
    def _update_sq(self, x, k, row, cq, cs):
        """``Q += cq v``, ``S += cs v^2`` for ``v = x^T GA[:k]`` (minus ``GA[row]``)."""
        v = np.dot(x, self.GA[:k], out=self._t1)
        if row is not None:
            v -= self.GA[row]
        blas.daxpy(v, self.Q, a=cq)
        np.multiply(v, v, out=v)
        blas.daxpy(v, self.S, a=cs)

    def flush(self):
        """Apply the S, Q update an action deferred (see ``defer``)."""
        if self.pending is not None:
            self._update_sq(*self.pending)
            self.pending = None

    def reestimate(self, pos, new_alpha, defer=False):
        """Rank-one update of Sigma, mu, S, Q for a new ``alpha`` of the basis at ``pos``.

        :param defer: keep the O(M) update of S and Q in ``pending`` (for :meth:`flush`):
            a change of beta next would recompute them anyway.
        """
        change = new_alpha - float(self.alpha[pos])
        if change == 0.0:
            return  # nothing moves (a tiny alpha's re-estimate can round to itself)
        k, beta = self.k, self.beta
        Sigma = self.Sigma
        Sigma_j = Sigma[pos].copy()  # a row is the column: Sigma is symmetric
        denom = float(Sigma_j[pos]) + 1.0 / change
        if denom == 0.0 or not math.isfinite(denom):
            # Sigma_jj = 1 / alpha_j: the data say nothing of this basis (a warm start from
            # a fit to other rows, several robots' episodes): no finite alpha is better
            if k > 1:
                self.delete(pos)
            return
        kappa = 1.0 / denom
        mu_j = float(self.mu[pos])
        _rank_one_update(Sigma, -kappa, Sigma_j)
        blas.daxpy(Sigma_j, self.mu_k, a=-kappa * mu_j)
        self.alpha[pos] = new_alpha
        # v = Sigma_j^T Phi_A^T Phi / beta, for every basis
        self.pending = (Sigma_j, k, None, kappa * mu_j * beta, kappa * beta * beta)
        if not defer:
            self.flush()

    def add(self, j, new_alpha, defer=False):
        """Block growth of Sigma and mu, rank-one update of S and Q, for basis ``j``.

        :param defer: as for :meth:`reestimate`.
        """
        if self.k == self.act.size:
            self._grow()
        k, beta = self.k, self.beta
        col = self.GA[k]
        self.cols.column_into(j, col)
        colA = col.take(self.act_k)
        tmp = np.dot(self.Sigma, colA)
        tmp *= beta
        s_ii = 1.0 / (new_alpha + float(self.S[j]))
        _rank_one_update(self.Sigma, s_ii, tmp)
        Sigma = np.empty((k + 1, k + 1))
        Sigma[:k, :k] = self.Sigma
        Sigma[:k, k] = Sigma[k, :k] = -s_ii * tmp
        Sigma[k, k] = s_ii
        mu_i = s_ii * float(self.Q[j])
        blas.daxpy(tmp, self.mu_k, a=-mu_i)
        self.mu[k] = mu_i
        # v = tmp^T Phi_A^T Phi - phi_j^T Phi, that is -mCi / beta in SparseBayes' terms
        self.pending = (tmp, k, k, mu_i * beta, -s_ii * beta * beta)
        if not defer:
            self.flush()
        GAA = np.empty((k + 1, k + 1))
        GAA[:k, :k] = self.GAA
        GAA[:k, k] = GAA[k, :k] = colA
        GAA[k, k] = col[j]
        self.Sigma, self.GAA = Sigma, GAA
        self.act[k] = j
        self.alpha[k] = new_alpha
        self.bA[k] = self.b[j]
        self._set_k(k + 1)
        self.addable[np.abs(col) > 1.0 - _ALIGN_TOL] = 0.0
        self.addable[j] = 0.0

    def delete(self, pos):
        """Rank-one downdate of Sigma, mu, S, Q removing the basis at ``pos``."""
        k, beta = self.k, self.beta
        Sigma_jj = float(self.Sigma[pos, pos])
        Sigma_j = self.Sigma[pos].copy()
        mu_j = float(self.mu[pos])
        jPm = np.dot(Sigma_j, self.GA_k, out=self._t1)
        jPm *= beta
        blas.daxpy(jPm, self.Q, a=mu_j / Sigma_jj)
        np.multiply(jPm, jPm, out=jPm)
        blas.daxpy(jPm, self.S, a=1.0 / Sigma_jj)
        Sigma = self.Sigma
        _rank_one_update(Sigma, -1.0 / Sigma_jj, Sigma_j)
        mu = self.mu[:k]
        blas.daxpy(Sigma_j, mu, a=-mu_j / Sigma_jj)
        keep = np.arange(k - 1)
        keep[pos:] += 1
        self.Sigma = Sigma.take(keep, 0).take(keep, 1)
        self.GAA = self.GAA.take(keep, 0).take(keep, 1)
        for arr in (self.act, self.alpha, self.bA, self.mu):
            arr[pos:k - 1] = arr[pos + 1:k].copy()
        self.GA[pos:k - 1] = self.GA[pos + 1:k].copy()
        self._set_k(k - 1)
        self.refresh_excluded()

    def noise_estimate(self, tt, n, beta_max):
        """Eq. 25: ``(N - sum gamma) / ||t - Phi mu||^2``, capped to ``[1e-300, beta_max]``."""
        k = self.k
        mu = self.mu_k
        gamma_sum = k - float(np.dot(self.alpha_k, self.Sigma.diagonal()))
        err = tt - 2.0 * float(np.dot(mu, self.bA_k)) + float(np.dot(np.dot(mu, self.GAA), mu))
        err = max(err, 1e-300)
        return min(max((n - gamma_sum) / err, 1e-300), beta_max)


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
        with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
            m = _Model(cols, *self._initial_state(cols, var_t, warm_start, usable), usable)
            it = self._iterate(m, tt, n, beta_max)
        m.flush()
        self.n_iter_ = it
        self._finish(m, cols, tt, n)
        return self

    def _iterate(self, m, tt, n, beta_max):
        """Add / delete / re-estimate until converged or ``max_iter``; return the count.

        The noise precision is re-estimated (Eq. 25) after each of the first 10 actions and
        every ``beta_every``-th, and before stopping; the search goes on if it moved.
        """
        fit_noise, every = self.fit_noise, self.beta_every
        it = 0
        for it in range(1, self.max_iter + 1):
            action = m.select()
            if action is None:
                if fit_noise and self._update_beta(m, tt, n, beta_max):
                    continue
                break
            kind, j, new_alpha = action
            # beta is re-estimated after this action: S and Q may wait to see if it moves
            scheduled = fit_noise and (it <= 10 or it % every == 0)
            if kind == 'reestimate':
                converged = abs(np.log(new_alpha) - np.log(m.alpha[j])) \
                    < _MIN_DELTA_LOG_ALPHA
                m.reestimate(j, new_alpha, defer=fit_noise and (scheduled or converged))
                if converged:
                    if fit_noise and self._update_beta(m, tt, n, beta_max):
                        continue
                    break
            elif kind == 'add':
                m.add(j, new_alpha, defer=scheduled)
            else:
                m.delete(j)
            if scheduled:
                self._update_beta(m, tt, n, beta_max)
        return it

    def _clear(self):
        self.relevant_ = np.zeros(0, dtype=int)
        self.weights_ = np.zeros(0)
        self.alpha_ = np.zeros(0)
        self.Sigma_ = np.zeros((0, 0))
        self.log_marginal_likelihood_ = -np.inf
        self.n_iter_ = 0

    def _initial_state(self, cols, var_t, warm_start, usable):
        """``(active, alpha, beta)`` to start from: the previous fit's relevance vectors, or
        the single basis best aligned with the targets."""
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
                beta = self.beta_ if self.fit_noise else beta
                return active, alpha, beta
        # Eq. 28 for the single basis best aligned with the targets.
        bj = np.where(usable, np.abs(cols.b), -np.inf)
        j = int(np.argmax(bj))
        p = beta  # normalised column: beta ||phi||^2 = beta
        q = beta * cols.b[j]
        alpha = p * p / (q * q - p) if q * q > p else 1e3
        return [j], np.array([alpha]), beta

    @staticmethod
    def _update_beta(m, tt, n, beta_max):
        """Eq. 25; refactorise and return True if beta moved."""
        new_beta = m.noise_estimate(tt, n, beta_max)
        changed = abs(np.log(new_beta) - np.log(m.beta)) > _MIN_DELTA_LOG_BETA
        if changed:
            m.beta = new_beta
            m.pending = None
            m.refactor()
        else:
            m.flush()  # with the beta the deferred update was computed for
            m.beta = new_beta
        return changed

    def _finish(self, m, cols, tt, n):
        k = m.k
        order = np.argsort(m.act[:k])
        A = m.act.take(order)
        scale = cols.scale.take(A)
        mu = m.mu.take(order)
        alpha = m.alpha.take(order)
        self.relevant_ = A
        self.weights_ = mu / scale
        self.alpha_ = alpha * scale**2
        self.Sigma_ = m.Sigma.take(order, 0).take(order, 1)
        self.Sigma_ /= scale
        self.Sigma_ /= scale[:, None]
        self.beta_ = beta = float(m.beta)
        H = beta * m.GAA.take(order, 0).take(order, 1)
        H.flat[::k + 1] += alpha
        c, info = lapack.dpotrf(H, lower=True)
        logdet = 2.0 * np.log(c.diagonal()).sum() if info == 0 else np.linalg.slogdet(H)[1]
        fit = beta * tt - beta * float(mu @ m.bA.take(order))
        self.log_marginal_likelihood_ = float(
            -0.5 * (n * math.log(2 * math.pi) - n * math.log(beta) - np.log(alpha).sum()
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


def log_marginal_likelihood(Phi, t, alpha, beta):
    """Eq. 21 directly: ``log N(t | 0, Phi A^-1 Phi^T + beta^-1 I)`` over the given bases."""
    Phi = np.atleast_2d(Phi)
    C = Phi @ np.diag(1.0 / np.asarray(alpha)) @ Phi.T + np.eye(t.size) / beta
    _, logdet = np.linalg.slogdet(C)
    return float(-0.5 * (t.size * np.log(2 * np.pi) + logdet + t @ np.linalg.solve(C, t)))


class WhitenedRVM:
    """The fast RVM on a dictionary's whitened basis: its relevance determination acts on
    the coordinates ``psi(x) = L^{-1} k(x)`` (``K = L L^T``, the dictionary's Gram matrix,
    Cholesky), not on the kernel columns ``k(x)`` themselves.

    With every coordinate kept and unit precisions the prior ``u ~ N(0, I)`` is
    ``w = L^{-T} u ~ N(0, K^{-1})``, the dense GP's (subset of regressors) over the same
    dictionary; pruning a coordinate drops what its entry adds to the span of the entries
    before it. The Cholesky factor's leading block does not change when entries are
    appended, so a warm start carries over as the dictionary grows. The model it gives is
    dense over the dictionary: :attr:`relevant_` is every entry, :attr:`weights_` the
    kernel weights ``L^{-T} u``; :attr:`kept_` is the number of coordinates kept.

    :param gram: ``gram()`` returns the dictionary's current Gram matrix.
    :param options: :class:`FastRVM`'s.
    """

    def __init__(self, gram, **options):
        self.inner = FastRVM(**options)
        self._gram = gram
        self._L = None
        self.relevant_ = np.zeros(0, dtype=int)
        self.weights_ = np.zeros(0)

    @property
    def beta_(self):
        return self.inner.beta_

    @property
    def kept_(self):
        return int(self.inner.relevant_.size)

    def _factor(self):
        K = np.asarray(self._gram(), dtype=float)
        return cholesky(K + 1e-10 * np.eye(K.shape[0]), lower=True)

    def fit_gram(self, G, b, tt, n, t_sum, warm_start=False):
        """:meth:`FastRVM.fit_gram` of the statistics over the kernel columns ``G = Phi^T W
        Phi``, ``b = Phi^T W t``, taken to the whitened coordinates."""
        L = self._factor()
        G = check_finite('Phi^T Phi', G)
        A = solve_triangular(L, G, lower=True, check_finite=False)  # L^-1 G
        Gw = solve_triangular(L, A.T, lower=True, check_finite=False)  # L^-1 G L^-T
        bw = solve_triangular(L, np.asarray(b, dtype=float).reshape(-1), lower=True,
                              check_finite=False)
        self.inner.fit_gram(0.5 * (Gw + Gw.T), bw, tt, n, t_sum, warm_start)
        self._publish(L)
        return self

    def _publish(self, L):
        M = L.shape[0]
        u = np.zeros(M)
        u[self.inner.relevant_] = self.inner.weights_
        self._L = L
        self.weights_ = solve_triangular(L.T, u, lower=False, check_finite=False)
        self.relevant_ = np.arange(M)

    def predict_relevant(self, Phi_r, return_std=False):
        """As :meth:`FastRVM.predict_relevant`, from the kernel columns of every entry."""
        Phi_r = np.atleast_2d(Phi_r)
        mean = Phi_r @ self.weights_
        if not return_std:
            return mean
        Psi = solve_triangular(self._L, Phi_r.T, lower=True, check_finite=False).T
        return mean, self.inner.predict_relevant(Psi[:, self.inner.relevant_], True)[1]

    def get_state(self, prefix='rvm_'):
        return self.inner.get_state(prefix)

    def set_state(self, arrays, prefix='rvm_'):
        self.inner.set_state(arrays, prefix)
        if self.inner.relevant_.size:
            self._publish(self._factor())
