"""Kernels over states, actions and state-action pairs (paper Sec. 3.2).

Every kernel follows one convention: ``k(X, Y=None)`` returns the ``(n, m)`` Gram matrix
and ``k.diag(X)`` its diagonal. Actions are integer indices ``0 .. n_actions - 1``; an
action kernel is a fixed ``(n_actions, n_actions)`` table, so the discrete kernels of the
paper and a Gaussian kernel over action values share one implementation.
"""

from __future__ import annotations

import math

import numpy as np
from rvmtd_core._validation import check_finite, check_positive


class GaussianKernel:
    """Gaussian state kernel with one variance per dimension (paper Sec. 4.1).

    ``k(s, s') = exp(-sum_i (s_i - s'_i)^2 / (2 sigma_i^2))``.

    :param variances: the per-dimension variances ``sigma_i^2``, shape ``(d,)``, all > 0.
    """

    def __init__(self, variances):
        variances = np.atleast_1d(np.asarray(variances, dtype=float))
        if variances.ndim != 1 or variances.size == 0:
            raise ValueError(f'variances must be a non-empty 1-D sequence, got {variances!r}')
        check_positive('variances', variances)
        self.variances = variances
        self._scale = 1.0 / np.sqrt(2.0 * variances)

    @property
    def n_dims(self) -> int:
        return self.variances.size

    def _check(self, name, X):
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self.n_dims:
            raise ValueError(
                f'{name} must have shape (n, {self.n_dims}) to match the kernel variances, '
                f'got {X.shape}'
            )
        return X

    def __call__(self, X, Y=None):
        """:param X: states of shape ``(n, d)``. :param Y: ``(m, d)``, default ``X``.

        :return: Gram matrix of shape ``(n, m)``.
        """
        X = self._check('X', X) * self._scale
        Y = X if Y is None else self._check('Y', Y) * self._scale
        sq = (X * X).sum(1)[:, None] + (Y * Y).sum(1)[None, :] - 2.0 * X @ Y.T
        np.maximum(sq, 0.0, out=sq)
        return np.exp(-sq)

    def diag(self, X):
        """:return: ones of shape ``(n,)``: a Gaussian kernel has unit diagonal."""
        return np.ones(self._check('X', X).shape[0])

    def to_config(self):
        return {'type': 'gaussian', 'variances': self.variances.tolist()}


class TableActionKernel:
    """An action kernel given by its table ``K[a, a']`` over action indices.

    :param table: symmetric positive semi-definite matrix of shape ``(n_actions, n_actions)``.
    :param name: a short name used in saved models and messages.
    """

    def __init__(self, table, name='table'):
        table = np.asarray(table, dtype=float)
        if table.ndim != 2 or table.shape[0] != table.shape[1] or table.shape[0] == 0:
            raise ValueError(f'action kernel table must be square, got shape {table.shape}')
        check_finite('action kernel table', table)
        if not np.allclose(table, table.T):
            raise ValueError('action kernel table must be symmetric')
        if np.linalg.eigvalsh(table).min() < -1e-9:
            raise ValueError(f'action kernel table {name!r} is not positive semi-definite')
        self.table = table
        self.name = name

    @property
    def n_actions(self) -> int:
        return self.table.shape[0]

    def _check(self, name, A):
        A = np.atleast_1d(np.asarray(A))
        if A.ndim != 1 or not np.issubdtype(A.dtype, np.integer):
            if A.ndim == 1 and np.all(np.mod(A, 1) == 0):
                A = A.astype(int)
            else:
                raise ValueError(f'{name} must be a 1-D array of integer action indices')
        if A.size and (A.min() < 0 or A.max() >= self.n_actions):
            raise ValueError(f'{name} holds an action outside 0..{self.n_actions - 1}')
        return A

    def __call__(self, A, B=None):
        A = self._check('A', A)
        B = A if B is None else self._check('B', B)
        return self.table[np.ix_(A, B)]

    def diag(self, A):
        return self.table.diagonal()[self._check('A', A)]

    def to_config(self):
        return {'type': 'table', 'name': self.name, 'table': self.table.tolist()}


def discrete_action_kernel(n_actions=3, values=(1.0, 0.5)):
    """The paper's mountain-car action kernel: 1 same, 0.5 differ by one, 0 otherwise.

    :param values: kernel value at index distance 0, 1, ...; further distances give 0.
    """
    idx = np.arange(n_actions)
    dist = np.abs(idx[:, None] - idx[None, :])
    table = np.zeros((n_actions, n_actions))
    for d, v in enumerate(values):
        table[dist == d] = v
    return TableActionKernel(table, name='discrete')


#: The paper's compass similarities (Sec. 4.2) of two headings 0, 45, 90 degrees apart;
#: 0 further apart.
COMPASS_SIMILARITIES = (1.0, 0.6, 0.3)


def compass_action_kernel(n_headings=8, values=COMPASS_SIMILARITIES):
    """The paper's robot action kernel over compass headings (Sec. 4.2).

    1 for the same heading, 0.6 at 45 degrees, 0.3 at 90 degrees, 0 otherwise.
    """
    idx = np.arange(n_headings)
    d = np.abs(idx[:, None] - idx[None, :])
    dist = np.minimum(d, n_headings - d)
    table = np.zeros((n_headings, n_headings))
    for k, v in enumerate(values):
        table[dist == k] = v
    return TableActionKernel(table, name='compass')


def compass_shifts(length, n_headings=8):
    """``(n_headings, 2)`` offsets ``length (cos h_k, sin h_k)`` of compass heading ``k``
    at ``h_k = 2 pi k / n_headings``: where a step of ``length`` metres along each heading
    leads, for :class:`StateActionKernel`'s ``action_shifts``."""
    check_finite('length', length)
    h = 2.0 * np.pi * np.arange(n_headings) / n_headings
    return float(length) * np.stack([np.cos(h), np.sin(h)], axis=1)


def gaussian_action_kernel(action_values, variance=1.0):
    """Gaussian kernel over the numeric value of each action (cart pole: the force).

    :param action_values: value of each action index, shape ``(n_actions,)``.
    :param variance: kernel variance, > 0.
    """
    check_positive('action kernel variance', variance)
    u = np.asarray(action_values, dtype=float)
    table = np.exp(-((u[:, None] - u[None, :]) ** 2) / (2.0 * variance))
    return TableActionKernel(table, name='gaussian')


class StateActionKernel:
    """Product kernel ``k((s, a), (s', a')) = k_s(s, s') k_a(a, a')`` (paper Sec. 3.2).

    With ``action_shifts`` the state kernel compares where the actions lead rather than
    where they start: ``k((s, a), (s', a')) = k_s(s + d_a, s' + d_a') k_a(a, a')``, with
    ``d_a`` row ``a`` of ``action_shifts``. For a robot whose action ``a`` moves it about
    ``d_a``, that is a kernel over afterstates (Sutton and Barto, Sec. 6.8): pairs that
    lead to the same place share their value, so the action values at one state differ
    by the values of the places each heading reaches, a difference a smooth fit keeps even
    where its absolute error is large.

    :param state_kernel: a :class:`GaussianKernel`.
    :param action_kernel: a :class:`TableActionKernel`.
    :param action_shifts: optional ``(n_actions, d)`` state offsets, one per action;
        ``None`` (or all zeros): the paper's product kernel.
    :param shift_weight: with ``action_shifts``, the weight ``w`` in (0, 1] of the
        afterstate kernel in the sum ``(1 - w) k_s(s, s') k_a + w k_s(s + d_a, s' + d_a')
        k_a`` (a sum of two kernels, so a kernel): 1, the afterstate kernel alone.
    """

    def __init__(self, state_kernel, action_kernel, action_shifts=None, shift_weight=1.0):
        self.state_kernel = state_kernel
        self.action_kernel = action_kernel
        w = float(shift_weight)
        if not (math.isfinite(w) and 0.0 < w <= 1.0):
            raise ValueError(f'shift_weight must be in (0, 1], got {shift_weight!r}')
        self.shift_weight = w
        self.action_shifts = None
        if action_shifts is not None:
            shifts = np.asarray(action_shifts, dtype=float)
            want = (action_kernel.n_actions, state_kernel.n_dims)
            if shifts.shape != want:
                raise ValueError(f'action_shifts must have shape {want} (one state offset '
                                 f'per action), got {shifts.shape}')
            check_finite('action_shifts', shifts)
            if np.any(shifts):
                self.action_shifts = shifts

    @property
    def n_dims(self):
        return self.state_kernel.n_dims

    @property
    def n_actions(self):
        return self.action_kernel.n_actions

    def _moved(self, S, A):
        """The states the state kernel compares: ``S`` itself, or ``S`` shifted by each
        action's offset."""
        if self.action_shifts is None:
            return S
        S = np.atleast_2d(np.asarray(S, dtype=float))
        return S + self.action_shifts[np.asarray(A, dtype=np.int64).reshape(-1)]

    def __call__(self, S, A, S2=None, A2=None):
        """:param S: states ``(n, d)``; :param A: actions ``(n,)``; likewise ``S2, A2``.

        :return: Gram matrix of shape ``(n, m)``.
        """
        if S2 is None:
            ks = self.state_kernel(self._moved(S, A))
            if self._mixed:
                ks = self.shift_weight * ks + (1.0 - self.shift_weight) * self.state_kernel(S)
            return ks * self.action_kernel(A)
        ks = self.state_kernel(self._moved(S, A), self._moved(S2, A2))
        if self._mixed:
            ks = self.shift_weight * ks + (1.0 - self.shift_weight) * self.state_kernel(S, S2)
        return ks * self.action_kernel(A, A2)

    @property
    def _mixed(self):
        """Whether the kernel sums the afterstate kernel and the product kernel."""
        return self.action_shifts is not None and self.shift_weight < 1.0

    def diag(self, S, A):
        return self.state_kernel.diag(S) * self.action_kernel.diag(A)

    def columns(self, S, S2, A2):
        """``k((s, a), (s2_j, a2_j))`` of every state of ``S`` ``(m, d)`` and every action
        ``a``, against the pairs ``(S2, A2)`` ``(n, d), (n,)``: shape ``(m, n_actions, n)``."""
        S = np.atleast_2d(np.asarray(S, dtype=float))
        A2 = np.asarray(A2, dtype=np.int64).reshape(-1)
        table = self.action_kernel.table[:, A2]  # (n_actions, n)
        if self.action_shifts is None:
            ks = self.state_kernel(S, S2)
            return ks[:, None, :] * table[None, :, :]
        moved = self._moved(S2, A2)
        ks = np.stack([self.state_kernel(S + d, moved) for d in self.action_shifts], axis=1)
        if self._mixed:
            ks = (self.shift_weight * ks
                  + (1.0 - self.shift_weight) * self.state_kernel(S, S2)[:, None, :])
        return ks * table[None, :, :]

    def to_config(self):
        out = {'state': self.state_kernel.to_config(), 'action': self.action_kernel.to_config()}
        if self.action_shifts is not None:
            out['action_shifts'] = self.action_shifts.tolist()
            if self._mixed:
                out['shift_weight'] = self.shift_weight
        return out

    @classmethod
    def from_config(cls, config):
        state = config['state']
        if state.get('type') != 'gaussian':
            raise ValueError(f'unknown state kernel type {state.get("type")!r}')
        action = config['action']
        if action.get('type') != 'table':
            raise ValueError(f'unknown action kernel type {action.get("type")!r}')
        return cls(
            GaussianKernel(state['variances']),
            TableActionKernel(action['table'], name=action.get('name', 'table')),
            config.get('action_shifts'),
            config.get('shift_weight', 1.0),
        )
