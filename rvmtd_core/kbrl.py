"""Kernel-based reinforcement learning (Ormoneit & Sen 2002) over stored transitions.

The transitions ``(s_j, a_j, r_j, s'_j, terminal_j)`` of every episode are kept. The action
value of any state ``s`` is a kernel average over the stored transitions of the same action,

    ``Q(s, a) = sum_{j: a_j = a} w_j(s) [r_j + gamma (1 - terminal_j) V(s'_j)]``,
    ``w_j(s) = k(s, s_j) / sum_{i: a_i = a} k(s, s_i)``,

with ``V(s') = max_a Q(s', a)`` over the actions allowed at ``s'``. The weights are
normalised, so the backup is a non-expansion and the Bellman operator on the values of the
stored next states a ``gamma``-contraction: iterating it converges to its one fixed point
whatever the start (Gordon 1995: averagers are stable, least-squares regressors are not).

A pair ``(s, a)`` whose kernel mass ``sum_{j: a_j = a} k(s, s_j)`` is under ``min_mass`` is
*unknown* and valued at the optimistic bound (R-max style): with rewards that are never
positive that is 0, so the untried side of a doorway stays attractive until it is tried.

The state kernel is a Gaussian ``exp(-|s - s'|^2 / (2 variance))`` (one variance, or one per
dimension) truncated at ``radius`` standard deviations, so the weight matrices are sparse
(``scipy.sparse``) and a narrow kernel does not reach through walls as a wide one does.
Transitions that repeat one another (the same action, terminal flag and mask, state and
next state within one cell of ``merge`` standard deviations) are one transition weighted
by their number, so an agent at rest for thousands of steps costs one.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree


def kernel_matrix(X, Y, variance, radius=3.0, tree=None):
    """Truncated Gaussian kernel ``exp(-|x - y|^2 / (2 variance))`` between the rows of
    ``X`` ``(m, d)`` and ``Y`` ``(n, d)``, zero beyond ``radius`` standard deviations.

    :param tree: a ``cKDTree`` of ``Y``, when one is kept (it is built otherwise).
    :return: a CSR matrix ``(m, n)``.
    """
    X, Y = np.atleast_2d(np.asarray(X, float)), np.atleast_2d(np.asarray(Y, float))
    if variance <= 0:
        raise ValueError(f'kernel variance must be > 0, got {variance!r}')
    if len(X) == 0 or len(Y) == 0:
        return sparse.csr_matrix((len(X), len(Y)))
    pairs = cKDTree(X).sparse_distance_matrix(cKDTree(Y) if tree is None else tree,
                                              radius * np.sqrt(variance),
                                              output_type='ndarray')
    k = np.exp(-pairs['v'] ** 2 / (2.0 * variance))
    return sparse.csr_matrix((k, (pairs['i'], pairs['j'])), shape=(len(X), len(Y)))


def relative_variance(kernel, factor):
    """The KBRL state kernel's variance as ``factor`` times ``kernel``'s state variances
    (a :class:`~rvmtd_core.kernels.StateActionKernel` over a Gaussian state kernel): one
    number when they are all equal, one per state dimension when not; ``factor`` itself for
    a kernel without state variances."""
    v = getattr(getattr(kernel, 'state_kernel', None), 'variances', None)
    if v is None:
        return float(factor)
    v = float(factor) * np.asarray(v, float)
    return float(v[0]) if np.all(v == v[0]) else v


class TransitionStore:
    """The transitions observed so far, as growing arrays.

    :param n_dims: state dimensions. :param n_actions: number of actions.
    """

    FIELDS = ('S', 'A', 'R', 'S2', 'T', 'M')

    def __init__(self, n_dims, n_actions):
        self.n_dims, self.n_actions = int(n_dims), int(n_actions)
        self._rows = []
        self._arrays = None

    def __len__(self):
        return len(self._rows) + (0 if self._arrays is None else self._arrays[1].size)

    def add(self, s, a, r, s_next, terminal, allowed_next=None):
        """Store one transition; ``allowed_next``: the action mask of ``s_next`` (``None``
        for all actions)."""
        if not 0 <= int(a) < self.n_actions:
            raise ValueError(f'action {a!r} outside 0 .. {self.n_actions - 1}')
        mask = (np.ones(self.n_actions, bool) if allowed_next is None
                else np.asarray(allowed_next, bool).reshape(self.n_actions))
        self._rows.append((np.asarray(s, float).reshape(self.n_dims), int(a), float(r),
                           np.asarray(s_next, float).reshape(self.n_dims), bool(terminal),
                           mask))

    def arrays(self):
        """``(S (n, d), A (n,), R (n,), S2 (n, d), T (n,), M (n, n_actions))``."""
        if self._rows:
            new = [np.array([row[k] for row in self._rows]) for k in range(6)]
            new[0] = new[0].reshape(-1, self.n_dims)
            new[3] = new[3].reshape(-1, self.n_dims)
            new[5] = new[5].reshape(-1, self.n_actions)
            if self._arrays is None:
                self._arrays = tuple(new)
            else:
                self._arrays = tuple(np.concatenate([o, n]) for o, n in zip(self._arrays, new))
            self._rows = []
        if self._arrays is None:
            return (np.zeros((0, self.n_dims)), np.zeros(0, int), np.zeros(0),
                    np.zeros((0, self.n_dims)), np.zeros(0, bool),
                    np.zeros((0, self.n_actions), bool))
        return self._arrays

    def to_arrays(self, prefix):
        """The transitions as named arrays, for a model file."""
        return {prefix + k: v for k, v in zip(self.FIELDS, self.arrays())}

    def set_arrays(self, arrays, prefix):
        """Take back what :meth:`to_arrays` wrote (checked for consistent shapes)."""
        S, A, R, S2, T, M = (np.asarray(arrays[prefix + k]) for k in self.FIELDS)
        n = A.size
        if (S.shape != (n, self.n_dims) or S2.shape != (n, self.n_dims) or R.shape != (n,)
                or T.shape != (n,) or M.shape != (n, self.n_actions)
                or (n and (A.min() < 0 or A.max() >= self.n_actions))):
            raise ValueError(f'model file: stored transitions of inconsistent shapes (S '
                             f'{S.shape}, A {A.shape}, R {R.shape}, S2 {S2.shape}, T '
                             f'{T.shape}, M {M.shape}) for {self.n_dims} state dimensions '
                             f'and {self.n_actions} actions')
        self._rows = []
        self._arrays = (S.astype(float), A.astype(int), R.astype(float), S2.astype(float),
                        T.astype(bool), M.astype(bool))


class KBRLValues:
    """The KBRL fixed point over a :class:`TransitionStore`'s transitions.

    :param store: the transitions. :param gamma: discount factor.
    :param variance: the Gaussian state kernel's variance, or one variance per state
        dimension. :param radius: its truncation, in standard deviations.
    :param min_mass: kernel mass of same-action transitions under which a pair is unknown.
    :param optimistic: the value of unknown pairs (an upper bound on the return).
    :param unknown: ``'optimistic'``: unknown pairs take part in ``V``'s max at the
        optimistic value (R-max); ``'ignore'``: ``V`` maximises over the known allowed
        actions only, and is optimistic only where no allowed action is known.
    :param tol: stop when no value changes by more than this. :param max_iter: cap on
        sweeps. :param V0: values of the next states to start from (e.g. an earlier
        solution's, for the transitions it had); default ``optimistic``.
    :param fallback: ``(n,)``, with ``unknown='ignore'``: the value of each transition's
        next state where none of its allowed actions is known (e.g. another model's),
        in place of the optimistic bound.
    :param merge: the cell, in kernel standard deviations, within which repeated
        transitions merge (0: none).
    :ivar V_: ``V(s'_j)`` at the fixed point. :ivar iterations_: sweeps taken.
    :ivar residual_: the last sweep's largest change.
    """

    def __init__(self, store, gamma, variance, min_mass, optimistic=0.0, radius=3.0,
                 tol=1e-4, max_iter=5000, V0=None, unknown='optimistic', fallback=None,
                 merge=0.05):
        if unknown not in ('optimistic', 'ignore'):
            raise ValueError(f"unknown must be 'optimistic' or 'ignore', got {unknown!r}")
        self.unknown = unknown
        self.gamma, self.radius = float(gamma), float(radius)
        self.variance = float(variance) if np.ndim(variance) == 0 else None
        self.min_mass, self.optimistic = float(min_mass), float(optimistic)
        self.n_actions = store.n_actions
        S, A, R, S2, T, M = store.arrays()
        self.S, self.A, self.R, self.S2, self.T = S, A, R, S2, T
        #: per-dimension variances: the kernel works on the states divided by their
        #: standard deviations, isotropic of variance 1 over them
        self._scale, Z, Z2 = None, S, S2
        if self.variance is None:
            v = np.asarray(variance, float)
            if v.shape != (store.n_dims,) or not np.all(v > 0):
                raise ValueError(f'kernel variances must be {store.n_dims} values > 0, got '
                                 f'{variance!r}')
            self._scale, self.variance = np.sqrt(v), 1.0
            Z, Z2 = S / self._scale, S2 / self._scale
        M = M.copy()
        M[~M.any(1)] = True
        self.M = M
        #: the value of a next state with no known allowed action (``unknown='ignore'``):
        #: ``fallback`` per transition, else the optimistic bound
        none_known = (np.full(A.size, self.optimistic) if fallback is None
                      else np.asarray(fallback, float).reshape(A.size))
        V = np.full(A.size, self.optimistic)
        if V0 is not None:
            V0 = np.asarray(V0, float)
            V[:min(V0.size, V.size)] = V0[:V.size]
        # transitions of one action and terminal flag whose state and next state share a
        # cell of ``merge`` kernel standard deviations are one transition of their
        # count's weight, at their mean (a robot at rest repeats one transition)
        g = np.arange(A.size)
        if merge and A.size:
            cell = float(merge) * np.sqrt(self.variance)
            key = np.column_stack([np.floor(Z / cell), np.floor(Z2 / cell), A, T, M])
            g = np.unique(key, axis=0, return_inverse=True)[1].ravel()
        n_groups = int(g.max()) + 1 if A.size else 0
        self._w = np.bincount(g, minlength=n_groups).astype(float)

        def mean(x):
            x = np.asarray(x, float)
            out = np.zeros((n_groups,) + x.shape[1:])
            np.add.at(out, g, x)
            return out / self._w.reshape((-1,) + (1,) * (x.ndim - 1))

        first = np.zeros(n_groups, int)
        first[g[::-1]] = np.arange(A.size)[::-1]
        self._Z, Z2, self._R = mean(Z), mean(Z2), mean(R)
        self._A, self._T, self._M = A[first], T[first], M[first]
        self._none_known, V = mean(none_known), mean(V)
        self.by_action = [np.flatnonzero(self._A == a) for a in range(self.n_actions)]
        self._trees = [cKDTree(self._Z[J]) if J.size else None for J in self.by_action]
        # weights from the next states to each action's transitions, computed once
        self._W = [self._weights(Z2, a) for a in range(self.n_actions)]
        if unknown == 'ignore':
            self._ok = self._M & np.stack([k for _, k in self._W], 1).reshape(self._M.shape)
        else:
            self._ok = self._M
        self.iterations_, self.residual_ = 0, 0.0
        for _ in range(max_iter):
            V_new = self._greedy(self._q_from(self._W, V))
            self.residual_ = float(np.abs(V_new - V).max()) if V.size else 0.0
            V = V_new
            self.iterations_ += 1
            if self.residual_ <= tol:
                break
        self._V = V
        #: ``V(s'_j)`` per stored transition (its merged group's)
        self.V_ = V[g]

    @property
    def groups_(self):
        """The number of transitions after merging."""
        return self._w.size

    def _weights(self, X, a):
        """Normalised weights ``(m, n_a)`` of action ``a``'s transitions at ``X`` and the
        rows that are known (mass at least ``min_mass``)."""
        J = self.by_action[a]
        K = kernel_matrix(X, self._Z[J], self.variance, self.radius, self._trees[a])
        K = K @ sparse.diags(self._w[J])
        mass = np.asarray(K.sum(1)).ravel()
        known = mass >= self.min_mass
        inv = np.where(known, 1.0 / np.where(mass > 0, mass, 1.0), 0.0)
        return sparse.diags(inv) @ K, known

    def _q_from(self, weights, V, unknown_value=None):
        fill = self.optimistic if unknown_value is None else unknown_value
        m = weights[0][0].shape[0]
        Q = np.full((m, self.n_actions), fill)
        for a, (W, known) in enumerate(weights):
            J = self.by_action[a]
            if J.size:
                y = self._R[J] + self.gamma * np.where(self._T[J], 0.0, V[J])
                Q[:, a] = np.where(known, W @ y, fill)
        return Q

    def _greedy(self, Q):
        ok = self._ok
        V = np.where(ok, Q, -np.inf).max(1, initial=-np.inf)
        return np.where(ok.any(1), V, self._none_known)

    def q_values(self, X, unknown_value=None):
        """``Q(x, a)`` at states ``X`` ``(m, d)`` for every action: one backup of the fixed
        point, shape ``(m, n_actions)``; unknown pairs at ``unknown_value`` (default the
        optimistic bound)."""
        X = np.atleast_2d(np.asarray(X, float))
        if self._scale is not None:
            X = X / self._scale
        if len(X) <= self.FEW:
            return self._q_few(X, unknown_value)
        return self._q_from([self._weights(X, a) for a in range(self.n_actions)], self._V,
                            unknown_value)

    #: at most this many states, :meth:`q_values` takes dense neighbour lists rather than
    #: sparse matrices (a greedy step asks for one state, and the sparse matrices' own
    #: overhead is most of its time)
    FEW = 16

    def _q_few(self, X, unknown_value):
        fill = self.optimistic if unknown_value is None else unknown_value
        Q = np.full((len(X), self.n_actions), fill)
        cut = self.radius * np.sqrt(self.variance)
        for a, J in enumerate(self.by_action):
            if not J.size:
                continue
            y = self._R[J] + self.gamma * np.where(self._T[J], 0.0, self._V[J])
            for i, near in enumerate(self._trees[a].query_ball_point(X, cut)):
                if not near:
                    continue
                near = np.asarray(near)
                k = self._w[J[near]] * np.exp(-((self._Z[J[near]] - X[i]) ** 2).sum(1)
                                              / (2.0 * self.variance))
                mass = k.sum()
                if mass >= self.min_mass:
                    Q[i, a] = k @ y[near] / mass
        return Q

    def q_stored(self):
        """``Q(s_j, a_j)`` of every stored transition's own pair, shape ``(n,)``."""
        Q = self.q_values(self.S)
        return Q[np.arange(self.A.size), self.A]


class GreedyKBRL:
    """A learner's greedy values as the KBRL fixed point of every transition it saw
    (the learners' ``greedy_values='kbrl'``): unknown pairs left out of the max over
    actions (``unknown='ignore'``), and valued by the learner's own model where asked for.
    The fixed point is solved when first asked for after new transitions, from the last
    solution's values.

    :param gamma: discount factor. :param variance: the state kernel's variance.
    :param min_mass: kernel mass under which a pair is unknown.
    :param optimistic: the value of a next state with no known action (an upper bound on
        the return: 0 for rewards that are never positive).
    """

    PREFIX = 'greedy_kbrl_'

    def __init__(self, n_dims, n_actions, gamma, variance, min_mass, optimistic=0.0):
        self.store = TransitionStore(n_dims, n_actions)
        self.gamma, self.variance, self.min_mass = gamma, variance, min_mass
        self.optimistic = optimistic
        self._solved = None  # (transitions, KBRLValues)

    def __len__(self):
        return len(self.store)

    def add(self, s, a, r, s_next, terminal, allowed_next=None):
        self.store.add(s, a, r, s_next, terminal, allowed_next)

    def solution(self, model=None):
        """The :class:`KBRLValues` of the transitions so far; ``model(S)``, when given,
        values ``(m, n_actions)`` the next states where no allowed action is known (their
        max over the allowed actions), in place of the optimistic bound."""
        n = len(self.store)
        if self._solved is None or self._solved[0] != n:
            old = None if self._solved is None else self._solved[1].V_
            fallback = None
            if model is not None and n:
                _, _, _, S2, _, M = self.store.arrays()
                M = np.where(M.any(1, keepdims=True), M, True)
                fallback = np.where(M, model(S2), -np.inf).max(1)
            self._solved = (n, KBRLValues(self.store, self.gamma, self.variance,
                                          self.min_mass, optimistic=self.optimistic,
                                          unknown='ignore', V0=old, tol=1e-4,
                                          fallback=fallback))
        return self._solved[1]

    def values(self, S, fallback, model=None):
        """``Q`` ``(m, n_actions)`` at states ``S``: the fixed point's where a pair is known,
        ``fallback``'s (same shape) where not (``model``: see :meth:`solution`)."""
        Q = self.solution(model).q_values(S, np.nan)
        return np.where(np.isnan(Q), fallback, Q)

    def to_arrays(self):
        return self.store.to_arrays(self.PREFIX) if len(self.store) else {}

    def set_arrays(self, arrays):
        self.store = TransitionStore(self.store.n_dims, self.store.n_actions)
        if self.PREFIX + 'A' in arrays:
            self.store.set_arrays(arrays, self.PREFIX)
        self._solved = None


class KBRLPolicy:
    """A learner-like view of a :class:`KBRLValues` for greedy rollouts
    (:func:`rvmtd_core.control.select_action`): acting on the KBRL ``Q`` itself where it
    is known, and on ``fallback``'s values (a learner's posterior mean) where not.

    :param values: the fixed point. :param fallback: a learner, or ``None`` for the
        optimistic bound.
    """

    def __init__(self, values, fallback=None):
        self.values, self.fallback = values, fallback
        self.n_actions = values.n_actions

    def q_values(self, s, explore=True):
        s = np.reshape(np.asarray(s, float), (1, -1))
        q = self.values.q_values(s, np.nan)[0]
        if self.fallback is None:
            return np.where(np.isnan(q), self.values.optimistic, q)
        return np.where(np.isnan(q), self.fallback.q_values(s[0], explore=False), q)
