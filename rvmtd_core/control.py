"""On-policy control: epsilon-greedy episodes over any Gymnasium-style environment."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from rvmtd_core._validation import check_unit_interval


@dataclass(frozen=True)
class EpsilonSchedule:
    """Exploration rate per episode: ``max(minimum, start * decay ** episode)``.

    :param start: epsilon of the first episode, in [0, 1].
    :param decay: multiplicative decay per episode, in [0, 1].
    :param minimum: floor, in [0, 1].
    """

    start: float = 0.1
    decay: float = 0.9
    minimum: float = 0.0

    def __post_init__(self):
        check_unit_interval('epsilon start', self.start)
        check_unit_interval('epsilon decay', self.decay)
        check_unit_interval('epsilon minimum', self.minimum)

    def __call__(self, episode):
        return max(self.minimum, self.start * self.decay**episode)


def argmax_random(values, rng):
    """Index of the largest value, ties broken uniformly at random."""
    values = np.asarray(values)
    best = np.flatnonzero(values >= values.max() - 1e-12 * max(1.0, abs(values.max())))
    return int(best[0]) if best.size == 1 else int(rng.choice(best))


def allowed_actions(mask, n_actions):
    """Boolean array of the actions an action mask allows (Gymnasium's
    ``info['action_mask']``: 1 = allowed); all of them for ``None`` or a mask allowing
    none, so that a robot boxed in on every side still acts.

    :raises ValueError: for a mask of the wrong length.
    """
    if mask is None:
        return np.ones(n_actions, dtype=bool)
    m = np.asarray(mask).astype(bool).reshape(-1)
    if m.size != n_actions:
        raise ValueError(f'action_mask must have {n_actions} entries, got {m.size}')
    return m if m.any() else np.ones(n_actions, dtype=bool)


class LoopGuard:
    """Keeps a greedy policy out of loops within one episode: from a cell of the state
    space, an action already taken from that cell is not taken again while the mask
    allows another one never taken from it.

    A deterministic greedy policy on approximate values can cycle for ever where two or
    three actions' values lie within the approximation's error of one another (a robot
    swinging between two poses until the episode times out). The guard makes the policy
    depend on the episode's history, so it is a deployment rule: the values, and
    training, are unchanged.

    :param cell: the cell's side in state units, > 0: one number for every dimension of
        the state, or one per dimension (a state with more dimensions is cut to as many).
    """

    def __init__(self, cell):
        self.cell = np.asarray(cell, dtype=float)
        if (self.cell.ndim > 1 or self.cell.size == 0 or not np.all(np.isfinite(self.cell))
                or np.any(self.cell <= 0)):
            raise ValueError(f'loop guard cell must be positive and finite, got {cell!r}')
        self.taken = {}

    def reset(self):
        """Forget the episode's history (call at each episode's start)."""
        self.taken.clear()

    def _key(self, s):
        s = np.asarray(s, dtype=float).reshape(-1)
        if self.cell.ndim:
            if s.size < self.cell.size:
                raise ValueError(f'loop guard cell has {self.cell.size} entries, the state '
                                 f'only {s.size}')
            s = s[:self.cell.size]
        return tuple(np.floor(s / self.cell).astype(np.int64).tolist())

    def allowed(self, s, ok):
        """The actions of ``ok`` (a boolean array) not yet taken from ``s``'s cell; ``ok``
        itself when every one of them was."""
        taken = self.taken.get(self._key(s))
        if not taken:
            return ok
        left = ok.copy()
        left[list(taken)] = False
        return left if left.any() else ok

    def record(self, s, a):
        """Action ``a`` was taken from state ``s``."""
        self.taken.setdefault(self._key(s), set()).add(int(a))


def select_action(learner, s, epsilon, rng, explore=True, mask=None, guard=None):
    """Epsilon-greedy action of ``learner`` in state ``s``, among the actions ``mask``
    allows (see :func:`allowed_actions`) and, with a :class:`LoopGuard` ``guard``, not
    yet taken from ``s``'s cell (the choice is recorded in it)."""
    ok = allowed_actions(mask, learner.n_actions)
    if guard is not None:
        ok = guard.allowed(s, ok)
    if epsilon > 0 and rng.random() < epsilon:
        a = int(rng.choice(np.flatnonzero(ok)))
    else:
        a = argmax_random(np.where(ok, learner.q_values(s, explore=explore), -np.inf), rng)
    if guard is not None:
        guard.record(s, a)
    return a


@dataclass
class EpisodeResult:
    steps: int
    ret: float
    discounted_return: float
    terminated: bool
    truncated: bool
    wall_s: float


class Episode:
    """One on-policy episode, driven by events: the loop that :func:`run_episode` and the
    navigation agent (``rvmtd_ros.agent``) both run.

    :meth:`begin` takes the first state and returns the first action; :meth:`step` takes
    each action's reward and next state and returns the next action (``None`` once the
    episode has ended); :meth:`learn` then feeds the transition to the learner (and ends
    its episode after the last). The split lets a robot act on the next action before the
    learner's update, which does not change it.

    :param learner: a :class:`~rvmtd_core.learner.Learner`.
    :param rng: ``numpy.random.Generator`` for exploration and tie-breaking.
    :param epsilon: exploration rate of this episode.
    :param learn: update the learner (``False`` evaluates without changing it, acting on
        its values without exploration bonuses).
    :param loop_guard: a :class:`LoopGuard` the actions go through (reset at
        :meth:`begin`); ``None`` for none.
    :param greedy_guard: a :class:`LoopGuard` the actions go through instead when the
        learner asks for one in training (its ``guards_training``, e.g. RVMTD's
        ``exploit_values='greedy'`` once the optimism has stopped, or ``guard_training``),
        as a deployed greedy policy does; ``None`` for none.

    Action masks (Gymnasium's ``info['action_mask']``, 1 = allowed) restrict the actions
    chosen, and the learner's bootstrap with them.
    """

    def __init__(self, learner, rng, epsilon=0.0, learn=True, loop_guard=None,
                 greedy_guard=None):
        self.learner = learner
        self.loop_guard = loop_guard
        if (loop_guard is None and greedy_guard is not None and learn
                and getattr(learner, 'guards_training', False)):
            self.loop_guard = greedy_guard
        self.rng = rng
        self.epsilon = epsilon
        self.learn_enabled = learn
        self.steps = 0
        self.ret = 0.0
        self.discounted_return = 0.0
        self.terminated = self.truncated = False
        self._discount = 1.0
        self._pending = None
        self._t0 = time.perf_counter()

    @property
    def done(self):
        return self.terminated or self.truncated

    def _select(self, s, mask):
        return select_action(self.learner, s, self.epsilon, self.rng,
                             explore=self.learn_enabled, mask=mask, guard=self.loop_guard)

    def begin(self, s, mask=None):
        """Start at state ``s`` (with its action mask); return the first action."""
        self.s = np.asarray(s, dtype=float)
        if self.loop_guard is not None:
            self.loop_guard.reset()
        self.a = self._select(self.s, mask)
        if self.learn_enabled:
            self.learner.begin_episode()
        return self.a

    def step(self, r, s_next, terminated, truncated, mask=None):
        """The last action gave reward ``r`` and led to ``s_next`` (with its action mask);
        return the next action, or ``None`` when the episode ended there."""
        s_next = np.asarray(s_next, dtype=float)
        self.steps += 1
        self.ret += r
        self.discounted_return += self._discount * r
        self._discount *= self.learner.gamma
        self.terminated, self.truncated = bool(terminated), bool(truncated)
        a_next = None if self.done else self._select(s_next, mask)
        self._pending = (self.s, self.a, r, s_next, a_next, terminated, mask)
        self.s, self.a = s_next, a_next
        return a_next

    def learn(self):
        """Feed the last transition to the learner, and end its episode after the last."""
        if self._pending is None:
            return
        s, a, r, s_next, a_next, terminated, mask = self._pending
        self._pending = None
        if self.learn_enabled:
            self.learner.update(s, a, r, s_next, a_next, terminated, allowed_next=mask)
            if self.done:
                self.learner.end_episode()

    def result(self):
        return EpisodeResult(self.steps, self.ret, self.discounted_return, self.terminated,
                             self.truncated, time.perf_counter() - self._t0)


def run_episode(env, learner, rng, epsilon=0.0, learn=True, seed=None, loop_guard=None,
                greedy_guard=None):
    """Run one episode (see :class:`Episode`).

    :param env: Gymnasium environment with a Box observation space and Discrete actions;
        one that puts an ``action_mask`` in its info dicts restricts the actions chosen.
    :param learner: a :class:`~rvmtd_core.learner.Learner`.
    :param rng: ``numpy.random.Generator`` for exploration and tie-breaking.
    :param epsilon: exploration rate for this episode.
    :param learn: update the learner (``False`` evaluates without changing it).
    :param seed: passed to ``env.reset``.
    :param loop_guard: a :class:`LoopGuard` the actions go through, or ``None``.
    :param greedy_guard: see :class:`Episode`.
    """
    episode = Episode(learner, rng, epsilon, learn, loop_guard, greedy_guard)
    s, info = env.reset(seed=seed)
    a = episode.begin(s, info.get('action_mask'))
    while a is not None:
        s, r, terminated, truncated, info = env.step(a)
        a = episode.step(r, s, terminated, truncated, info.get('action_mask'))
        episode.learn()
    return episode.result()
