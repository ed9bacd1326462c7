"""Sparse online GPTD / GP-SARSA (Engel, Mannor & Meir 2003, 2005): the paper's baseline.

Monte-Carlo GPTD with the ALD dictionary, over state-action pairs (GP-SARSA). The value is
a Gaussian process with prior covariance the state-action kernel; rewards are linked to
values by ``r_{t-1} = Q(x_{t-1}) - gamma Q(x_t) + N`` with the noise covariance
``sigma^2 H H^T`` (paper Sec. 2). The posterior mean is ``Q(x) = k(x)^T alpha`` and its
variance ``k(x, x) - k(x)^T C k(x)``, both over the dictionary; the recursions below keep
``alpha`` and ``C`` up to date one transition at a time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rvmtd_core.cellmodel import CellModel, compass_step
from rvmtd_core.config import (
    as_dict,
    count,
    option,
    optional,
    positive,
    unit_interval,
    validate,
)
from rvmtd_core.control import argmax_random
from rvmtd_core.dictionary import ALDDictionary
from rvmtd_core.kbrl import GreedyKBRL, relative_variance
from rvmtd_core.learner import Learner, build_config, coerce_floats


@dataclass(frozen=True)
class GPTDConfig:
    """The options of :class:`GPTD`."""

    nu: float = option(0.1, 'ALD threshold of the dictionary (Eq. 9)', positive)
    gamma: float = option(0.99, 'discount factor', unit_interval)
    sigma: float = option(1.0, 'observation noise standard deviation', positive)
    max_dictionary: int | None = option(None, 'cap on the dictionary size; None for none',
                                        optional(count))
    greedy_values: str = option(
        'model', "the greedy values (explore=False): 'model', the GP's posterior mean; "
        "'kbrl', the fixed point of kernel-based RL over every transition seen, the GP's "
        "where a pair is unknown (as RVMTD's option of the name); 'cells', the values of a "
        'model of cell-to-cell transitions with untried pairs at a lower bound on the return, '
        "the GP's in a cell never entered (as RVMTD's); training acts on the GP",
        choices=('model', 'kbrl', 'cells'))
    explore_cell: float = option(
        0.25, "greedy_values='cells': the cell side, in standard deviations of the state "
        "kernel per dimension (named as RVMTD's option, whose cell model explores as well)",
        positive)
    greedy_kernel: float | None = option(
        None, "greedy_values='cells': the width of the Gaussian over every transition seen "
        "that refines the cell values, in standard deviations of the state kernel (as "
        "RVMTD's option of the name); None: the cells alone", optional(positive))
    greedy_focus: float = option(
        1.0, "greedy_kernel: the width of the average over the transitions the kernel "
        "reaches, as a share of its own (as RVMTD's option of the name)", unit_interval)
    greedy_step: float | None = option(
        None, "greedy_values='cells': metres of a compass step, along which a heading "
        "never tried from the state's cell is valued where the deployed values are read "
        "(as RVMTD's option of the name); None: untried pairs at the lower bound",
        optional(positive))
    kbrl_variance: float = option(
        0.075, "'kbrl' greedy values: variance of the Gaussian state kernel, as a multiple "
        "of the GP's state kernel's variances per dimension", positive)
    kbrl_min_mass: float = option(
        0.5, "'kbrl' greedy values: kernel mass under which a pair is unknown", positive)

    def __post_init__(self):
        validate(self)
        coerce_floats(self, ('nu', 'gamma', 'sigma', 'kbrl_variance', 'kbrl_min_mass',
                             'explore_cell', 'greedy_kernel', 'greedy_focus', 'greedy_step'))


class _PrivateEpisode:
    """An episode of :meth:`GPTD.concurrent_episodes`: its model, recursion and steps."""

    def __init__(self, alpha, C):
        self.alpha, self.C, self.ep, self.log = alpha, C, None, []


class GPTD(Learner):
    """Sparse online GP-SARSA.

    :param kernel: a :class:`~rvmtd_core.kernels.StateActionKernel`.
    :param config: a :class:`GPTDConfig`; default its defaults.
    :param options: fields of the configuration to change, by name:
        ``GPTD(kernel, nu=0.01, sigma=0.5)``.
    """

    method = 'gptd'
    _episode_attr = '_ep'

    def __init__(self, kernel, config=None, **options):
        config = build_config(GPTDConfig, config, options)
        super().__init__(kernel, config.gamma)
        self.config = config
        self.dictionary = ALDDictionary(kernel, config.nu, config.max_dictionary)
        self.alpha_ = np.zeros(0)
        self.C_ = np.zeros((0, 0))
        self._ep = None
        self._concurrent = False  # several robots' episodes at once (concurrent_episodes)
        self._private = None  # the episode in, in that mode
        self._shared_model = None  # (alpha, C) of the shared model while a private one is in
        #: ``greedy_values='kbrl'``: every transition and their fixed point
        self.greedy_kbrl_ = None if config.greedy_values != 'kbrl' else GreedyKBRL(
            self.n_dims, self.n_actions, config.gamma,
            relative_variance(kernel, config.kbrl_variance), config.kbrl_min_mass)
        #: ``greedy_values='cells'``: the cell model deployed
        self.cell_model_ = None if config.greedy_values != 'cells' else CellModel(
            self.n_actions, config.gamma,
            config.explore_cell * np.sqrt(kernel.state_kernel.variances),
            kernel=(None if config.greedy_kernel is None else
                       config.greedy_kernel * np.sqrt(kernel.state_kernel.variances)),
            kernel_focus=config.greedy_focus,
            nominal_step=(None if config.greedy_step is None else compass_step(
                config.greedy_step, self.n_actions, self.n_dims)))

    def q_values(self, s, explore=True):
        return self.q_values_batch(np.asarray(s, dtype=float).reshape(1, -1), explore)[0]

    def q_values_batch(self, S, explore=True):
        S = np.atleast_2d(np.asarray(S, dtype=float))
        if not explore and self.cell_model_ is not None:
            return self.cell_model_.greedy_values(S, self._posterior_mean)
        Q = self._posterior_mean(S)
        if not explore and self.greedy_kbrl_ is not None and len(self.greedy_kbrl_):
            return self.greedy_kbrl_.values(S, Q)
        return Q

    def _posterior_mean(self, S):
        self._pad()  # entries another robot's episode added: no data on them yet
        D = self.dictionary
        if len(D) == 0:
            return np.zeros((S.shape[0], self.n_actions))
        if self.kernel.action_shifts is not None:
            return self.kernel.columns(S, D.states_, D.actions_) @ self.alpha_
        ks = self.kernel.state_kernel(S, D.states_)
        return (ks * self.alpha_) @ self.kernel.action_kernel.table[D.actions_, :]

    def predict(self, S, A, return_std=False):
        """Posterior mean (and std) of ``Q(s, a)``; :param S: ``(m, d)``, :param A: ``(m,)``."""
        self._pad()
        F = self.dictionary.features(np.atleast_2d(S), np.atleast_1d(A))
        mean = F @ self.alpha_
        if not return_std:
            return mean
        var = self.kernel.diag(np.atleast_2d(S), np.atleast_1d(A)) - np.einsum(
            'ij,jk,ik->i', F, self.C_, F)
        return mean, np.sqrt(np.maximum(var, 0.0))

    # ------------------------------------------------------------------ learning
    def begin_episode(self):
        self._ep = None  # filled by the first update, which knows x_0
        if self._concurrent:
            if self._private is None:  # a new episode on the shared model as it is now
                self._shared_model = (self.alpha_, self.C_)
                self._private = _PrivateEpisode(self.alpha_, self.C_)
            self._private.log = []

    def concurrent_episodes(self):
        """Take several robots' episodes at once (:class:`~rvmtd_core.learner.SharedLearner`
        turns it on for a second robot). The recursion of an episode carries terms of its
        previous step (``c``, ``d``, ``s``) that other episodes' updates in between would
        leave stale, and a posterior updated so loses its positive definiteness within tens
        of episodes. So each episode runs on a private copy of the model as it was at the
        episode's start (the robot acts on it, learning online from its own steps), and at
        its end the episode's transitions go through the recursion again on the shared
        model: the shared model takes each episode as one robot alone would have given it
        (up to the ALD approximation: an entry the episode added is met as an existing one),
        in the order episodes end. Other episodes that ended meanwhile are in the shared
        model only, not in the episodes in progress."""
        self._concurrent = True

    def swap_episode(self, state):
        if not self._concurrent:
            return super().swap_episode(state)
        old = self._private
        if old is not None:  # the private model out, the shared one back in
            old.alpha, old.C, old.ep = self.alpha_, self.C_, self._ep
            self.alpha_, self.C_ = self._shared_model
            self._ep = None
        if state is not None:
            self._shared_model = (self.alpha_, self.C_)
            self.alpha_, self.C_, self._ep = state.alpha, state.C, state.ep
        self._private = state
        return old

    def _pad(self):
        n = len(self.dictionary)
        m = self.alpha_.size
        if n > m:
            self.alpha_ = np.append(self.alpha_, np.zeros(n - m))
            C = np.zeros((n, n))
            C[:m, :m] = self.C_
            self.C_ = C

    def _start(self, s, a):
        added, idx, _, coef, k = self.dictionary.observe(s, a)
        self._pad()
        n = len(self.dictionary)
        if added:
            coef = np.zeros(n)
            coef[idx] = 1.0
            k = np.append(k, self.kernel.diag(s[None, :], np.array([a]))[0])
        self._ep = {'a_prev': coef, 'k_prev': k, 'c': np.zeros(n), 'd': 0.0, 's_inv': 0.0,
                    'x_prev': (s, a)}

    def _follow_dictionary(self, ep):
        """Extend the episode's vectors to entries another episode added since its last
        update (several robots on one model, :meth:`swap_episode`): the previous pair's
        ALD coefficients and ``c`` take 0 on them (the old approximation still holds), its
        kernel vector their kernel values."""
        n, m = len(self.dictionary), ep['k_prev'].size
        if n == m:
            return
        s, a = ep['x_prev']
        D = self.dictionary
        k_new = self.kernel(s[None, :], np.array([a]), D.states_[m:], D.actions_[m:])[0]
        ep['k_prev'] = np.append(ep['k_prev'], k_new)
        ep['a_prev'] = np.append(ep['a_prev'], np.zeros(n - m))
        ep['c'] = np.append(ep['c'], np.zeros(n - m))

    def update(self, s, a, r, s_next, a_next, terminal, allowed_next=None):
        s, a, r, s_next, a_next = self._check_transition(s, a, r, s_next, a_next)
        if self.greedy_kbrl_ is not None:
            self.greedy_kbrl_.add(s, a, r, s_next, terminal, allowed_next)
        if self.cell_model_ is not None:
            self.cell_model_.add(s, a, r, s_next, terminal, allowed_next)
        if self._private is not None:
            self._pad()
            if a_next is None and not terminal:  # resolved once, for the replay too
                a_next = argmax_random(self.q_values(s_next), np.random.default_rng(0))
            self._private.log.append((s, a, r, s_next, a_next, terminal))
        self._update(s, a, r, s_next, a_next, terminal)

    def _update(self, s, a, r, s_next, a_next, terminal):
        if self._ep is None:
            self._start(s, a)
        ep = self._ep
        self._follow_dictionary(ep)
        g, sig2 = self.gamma, self.config.sigma**2
        lam = g * sig2 * ep['s_inv']
        c_prev, a_prev, k_prev = ep['c'], ep['a_prev'], ep['k_prev']
        if terminal:
            dk = k_prev
            d = lam * ep['d'] + r - dk @ self.alpha_
            c = lam * c_prev + a_prev - self.C_ @ dk
            s_t = sig2 + dk @ (c + lam * c_prev) - lam * g * sig2
            self._apply(c, d, s_t)
            self._ep = None
            return
        if a_next is None:
            # Cut off by the step limit: close the last reward against the greedy action.
            a_next = argmax_random(self.q_values(s_next), np.random.default_rng(0))
        D = self.dictionary
        delta, a_t, k_t = D.residual(s_next, a_next)
        dk = k_prev - g * k_t
        d = lam * ep['d'] + r - dk @ self.alpha_
        if delta > self.config.nu and not D.full:
            k_tt = float(self.kernel.diag(s_next[None, :], np.array([a_next]))[0])
            D.add(s_next, a_next, k_t, a_t, delta)
            dk_tt = a_prev @ (k_prev - 2.0 * g * k_t) + g * g * k_tt
            c_old = lam * c_prev + a_prev - self.C_ @ dk
            s_t = ((1 + g * g) * sig2 + dk_tt - dk @ self.C_ @ dk + 2.0 * lam * c_prev @ dk
                   - lam * g * sig2)
            self._pad()
            c = np.append(c_old, -g)
            n = len(D)
            a_t = np.zeros(n)
            a_t[-1] = 1.0
            k_t = np.append(k_t, k_tt)
        else:
            h = a_prev - g * a_t
            c = lam * c_prev + h - self.C_ @ dk
            s_t = (1 + g * g) * sig2 + dk @ (c + lam * c_prev) - lam * g * sig2
        self._apply(c, d, s_t)
        ep.update({'a_prev': a_t, 'k_prev': k_t, 'c': c, 'd': d, 's_inv': 1.0 / s_t,
                   'x_prev': (s_next, a_next)})

    def _apply(self, c, d, s_t):
        self.alpha_ = self.alpha_ + c * (d / s_t)
        self.C_ = self.C_ + np.outer(c, c) / s_t

    def end_episode(self):
        self._ep = None
        if self._private is not None:
            # the shared model takes the episode's transitions, as one robot would give them
            log, self._private = self._private.log, None
            self.alpha_, self.C_ = self._shared_model
            self._pad()
            for tr in log:
                self._update(*tr)
            self._ep = None
        self.episodes_ += 1

    def abort_episode(self):
        self._ep = None
        if self._private is not None:
            self._private = None
            self.alpha_, self.C_ = self._shared_model

    # ------------------------------------------------------------------ persistence
    def get_config(self):
        return {'kernel': self.kernel.to_config(), **as_dict(self.config)}

    def get_arrays(self):
        self._pad()
        arrays = dict(self.dictionary.get_state())
        arrays.update({'alpha': self.alpha_, 'C': self.C_,
                       'episodes': np.array([self.episodes_])})
        if self.greedy_kbrl_ is not None:
            arrays.update(self.greedy_kbrl_.to_arrays())
        if self.cell_model_ is not None:
            arrays.update(self.cell_model_.to_arrays())
        return arrays

    def set_arrays(self, arrays):
        self.dictionary.set_state(arrays)
        self.alpha_ = np.asarray(arrays['alpha'], dtype=float)
        self.C_ = np.asarray(arrays['C'], dtype=float)
        self.episodes_ = int(np.asarray(arrays['episodes']).reshape(-1)[0])
        if self.greedy_kbrl_ is not None:
            self.greedy_kbrl_.set_arrays(arrays)
        if self.cell_model_ is not None:
            self.cell_model_.set_arrays(arrays)
        n = len(self.dictionary)
        if self.alpha_.shape != (n,) or self.C_.shape != (n, n):
            raise ValueError('GPTD arrays in the model file have inconsistent shapes')
