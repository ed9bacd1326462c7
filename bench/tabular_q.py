"""The tabular baseline of the navigation benches: Q-learning with experience replay on a
grid of square cells over the robot's ``(x, y)``, one value per (cell, compass heading).

Each step makes a one-step Q-learning update, ``Q(c, a) += alpha (r + gamma max_a' Q(c',
a') - Q(c, a))`` (the max over the headings allowed at the next state, 0 after a terminal
one); at each episode's end every stored transition is replayed ``sweeps`` times, each
sweep setting ``Q(c, a)`` to the mean one-step target over the transitions stored from
``(c, a)``, i.e. value iteration on the empirical model of all the experience so far.
Unvisited pairs are worth ``initial`` (0: optimistic, no reward of the task is positive).
It implements the interface of :class:`rvmtd_core.learner.Learner` that the control loop
and :func:`rvmtd_ros.evaluate.evaluate_greedy` use.
"""

from __future__ import annotations

import numpy as np
from rvmtd_core.control import allowed_actions


class TabularQ:
    """Q-learning with replay on cells of side ``cell`` metres.

    :param n_actions: headings. :param gamma: discount. :param alpha: online step size.
    :param sweeps: replay sweeps at each episode's end. :param initial: value of unvisited
        pairs.
    """

    method = 'tabular-q'
    relevance_vectors = None

    def __init__(self, n_actions=8, gamma=0.99, cell=0.25, alpha=0.5, sweeps=30,
                 initial=0.0):
        self.n_actions, self.gamma, self.cell = n_actions, gamma, cell
        self.alpha, self.sweeps, self.initial = alpha, sweeps, initial
        self.ids = {}
        self.Q = np.zeros((0, n_actions))
        self.episodes_ = 0
        self._c, self._a, self._r, self._c2, self._term, self._mask = [], [], [], [], [], []

    @property
    def dictionary_size(self):
        return len(self.ids)

    def _id(self, s):
        key = tuple(np.floor(np.asarray(s, dtype=float)[:2] / self.cell).astype(int))
        i = self.ids.get(key)
        if i is None:
            i = self.ids[key] = len(self.ids)
            self.Q = np.vstack([self.Q, np.full((1, self.n_actions), self.initial)])
        return i

    def q_values(self, s, explore=True):
        i = self._id(s)  # first: it may grow the table
        return self.Q[i].copy()

    def begin_episode(self):
        pass

    def update(self, s, a, r, s_next, a_next, terminal, allowed_next=None):
        c, c2 = self._id(s), self._id(s_next)
        mask = allowed_actions(allowed_next, self.n_actions)
        boot = 0.0 if terminal else float(self.Q[c2][mask].max())
        self.Q[c, a] += self.alpha * (r + self.gamma * boot - self.Q[c, a])
        for lst, v in zip((self._c, self._a, self._r, self._c2, self._term, self._mask),
                          (c, a, r, c2, bool(terminal), mask)):
            lst.append(v)

    def end_episode(self):
        self.episodes_ += 1
        if not self._c:
            return
        c, a, r = np.array(self._c), np.array(self._a), np.array(self._r, dtype=float)
        c2, term, mask = np.array(self._c2), np.array(self._term), np.array(self._mask)
        flat = c * self.n_actions + a
        counts = np.bincount(flat, minlength=self.Q.size)
        seen = counts > 0
        for _ in range(self.sweeps):
            boot = np.where(mask, self.Q[c2], -np.inf).max(axis=1)
            target = r + self.gamma * np.where(term, 0.0, boot)
            sums = np.bincount(flat, weights=target, minlength=self.Q.size)
            q = self.Q.reshape(-1)
            q[seen] = sums[seen] / counts[seen]

    def abort_episode(self):
        pass
