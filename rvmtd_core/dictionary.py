"""Online dictionary of state-action pairs by approximate linear dependence (paper Eq. 9)."""

from __future__ import annotations

import numpy as np
from rvmtd_core._validation import check_positive


class ALDDictionary:
    """Dictionary grown by the approximate-linear-dependence test (Engel et al.; Eq. 9).

    A pair ``x`` enters when ``delta = k(x, x) - k^T K^{-1} k > nu`` with ``k`` its kernel
    vector against the dictionary. ``K^{-1}`` is grown by the block inverse, so a test
    costs ``O(n^2)`` and an insertion ``O(n^2)``.

    :param kernel: a :class:`~rvmtd_core.kernels.StateActionKernel`.
    :param nu: ALD threshold, > 0.
    :param max_size: optional cap on the number of entries; ``None`` for no cap.
    """

    def __init__(self, kernel, nu, max_size=None):
        check_positive('nu', nu)
        if max_size is not None and int(max_size) < 1:
            raise ValueError(f'max_size must be a positive integer or None, got {max_size!r}')
        self.kernel = kernel
        self.nu = float(nu)
        self.max_size = None if max_size is None else int(max_size)
        d = kernel.n_dims
        self.states_ = np.zeros((0, d))
        self.actions_ = np.zeros(0, dtype=int)
        self.K_ = np.zeros((0, 0))
        self.K_inv_ = np.zeros((0, 0))

    def __len__(self):
        return self.actions_.size

    @property
    def full(self):
        return self.max_size is not None and len(self) >= self.max_size

    def features(self, S, A):
        """Kernel vectors against the dictionary.

        :param S: states ``(m, d)``; :param A: actions ``(m,)``.
        :return: array of shape ``(m, n)``.
        """
        if len(self) == 0:
            return np.zeros((np.atleast_2d(S).shape[0], 0))
        return self.kernel(S, A, self.states_, self.actions_)

    def residual(self, s, a, k=None):
        """ALD test of one pair.

        :return: ``(delta, coef, k)``: the residual, ``coef = K^{-1} k`` of shape ``(n,)``
            and the kernel vector ``k`` of shape ``(n,)``.
        """
        s = np.asarray(s, dtype=float).reshape(1, -1)
        a = np.atleast_1d(a)
        ktt = float(self.kernel.diag(s, a)[0])
        if k is None:
            k = self.features(s, a)[0]
        coef = self.K_inv_ @ k
        delta = ktt - float(k @ coef)
        return delta, coef, k

    def add(self, s, a, k=None, coef=None, delta=None):
        """Append a pair unconditionally, growing ``K`` and ``K^{-1}`` by blocks.

        New ``K^{-1} = [[K^{-1} + c c^T / delta, -c / delta], [-c^T / delta, 1 / delta]]``
        with ``c = K^{-1} k``.
        :return: the index of the new entry.
        """
        s = np.asarray(s, dtype=float).reshape(1, -1)
        if delta is None or coef is None or k is None:
            delta, coef, k = self.residual(s, a)
        n = len(self)
        ktt = float(self.kernel.diag(s, np.atleast_1d(a))[0])
        delta = max(delta, 1e-12)
        K = np.empty((n + 1, n + 1))
        K[:n, :n] = self.K_
        K[:n, n] = K[n, :n] = k
        K[n, n] = ktt
        Ki = np.empty((n + 1, n + 1))
        Ki[:n, :n] = self.K_inv_ + np.outer(coef, coef) / delta
        Ki[:n, n] = Ki[n, :n] = -coef / delta
        Ki[n, n] = 1.0 / delta
        states = np.vstack([self.states_, s])
        actions = np.append(self.actions_, int(a))
        # one statement, after all the work, so an interrupt leaves the old or the new state
        self.K_, self.K_inv_, self.states_, self.actions_ = K, Ki, states, actions
        return n

    def observe(self, s, a):
        """Test a pair and insert it when its residual exceeds ``nu`` (and there is room).

        :return: ``(added, index_or_None, delta, coef, k)``; ``coef`` and ``k`` are against the
            dictionary before any insertion.
        """
        delta, coef, k = self.residual(s, a)
        if delta > self.nu and not self.full:
            return True, self.add(s, a, k, coef, delta), delta, coef, k
        return False, None, delta, coef, k

    def get_state(self):
        return {
            'dict_states': self.states_,
            'dict_actions': self.actions_,
            'dict_K': self.K_,
            'dict_K_inv': self.K_inv_,
        }

    def set_state(self, arrays):
        self.states_ = np.asarray(arrays['dict_states'], dtype=float).reshape(
            -1, self.kernel.n_dims
        )
        self.actions_ = np.asarray(arrays['dict_actions'], dtype=int)
        self.K_ = np.asarray(arrays['dict_K'], dtype=float)
        self.K_inv_ = np.asarray(arrays['dict_K_inv'], dtype=float)
        n = self.actions_.size
        if self.states_.shape[0] != n or self.K_.shape != (n, n) or self.K_inv_.shape != (n, n):
            raise ValueError('dictionary arrays in the model file have inconsistent shapes')
