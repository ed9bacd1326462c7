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


def select_action(learner, s, epsilon, rng, explore=True, mask=None):
    """Epsilon-greedy action of ``learner`` in state ``s``, among the actions ``mask``
    allows (see :func:`allowed_actions`)."""
    ok = allowed_actions(mask, learner.n_actions)
    if epsilon > 0 and rng.random() < epsilon:
        return int(rng.choice(np.flatnonzero(ok)))
    q = np.where(ok, learner.q_values(s, explore=explore), -np.inf)
    return argmax_random(q, rng)


@dataclass
class EpisodeResult:
    steps: int
    ret: float
    discounted_return: float
    terminated: bool
    truncated: bool
    wall_s: float


def run_episode(env, learner, rng, epsilon=0.0, learn=True, seed=None):
    """Run one episode.

    :param env: Gymnasium environment with a Box observation space and Discrete actions.
    :param learner: a :class:`~rvmtd_core.learner.Learner`.
    :param rng: ``numpy.random.Generator`` for exploration and tie-breaking.
    :param epsilon: exploration rate for this episode.
    :param learn: update the learner (``False`` evaluates without changing it).
    :param seed: passed to ``env.reset``.

    An environment that puts an ``action_mask`` in its info dicts (as Gymnasium's do)
    restricts the actions chosen to the allowed ones, and the learner's bootstrap with them.
    """
    t0 = time.perf_counter()
    s, info = env.reset(seed=seed)
    s = np.asarray(s, dtype=float)
    a = select_action(learner, s, epsilon, rng, explore=learn, mask=info.get('action_mask'))
    if learn:
        learner.begin_episode()
    steps, ret, disc, g = 0, 0.0, 0.0, 1.0
    terminated = truncated = False
    while True:
        s_next, r, terminated, truncated, info = env.step(a)
        mask = info.get('action_mask')
        s_next = np.asarray(s_next, dtype=float)
        steps += 1
        ret += r
        disc += g * r
        g *= learner.gamma
        done = terminated or truncated
        a_next = None if done else select_action(learner, s_next, epsilon, rng, explore=learn,
                                                 mask=mask)
        if learn:
            learner.update(s, a, r, s_next, a_next, terminated, allowed_next=mask)
        if done:
            break
        s, a = s_next, a_next
    if learn:
        learner.end_episode()
    return EpisodeResult(steps, ret, disc, bool(terminated), bool(truncated),
                         time.perf_counter() - t0)
