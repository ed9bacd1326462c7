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


def select_action(learner, s, epsilon, rng, explore=True):
    """Epsilon-greedy action of ``learner`` in state ``s``."""
    if epsilon > 0 and rng.random() < epsilon:
        return int(rng.integers(learner.n_actions))
    return argmax_random(learner.q_values(s, explore=explore), rng)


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
    """
    t0 = time.perf_counter()
    s, _ = env.reset(seed=seed)
    s = np.asarray(s, dtype=float)
    a = select_action(learner, s, epsilon, rng, explore=learn)
    if learn:
        learner.begin_episode()
    steps, ret, disc, g = 0, 0.0, 0.0, 1.0
    terminated = truncated = False
    while True:
        s_next, r, terminated, truncated, _ = env.step(a)
        s_next = np.asarray(s_next, dtype=float)
        steps += 1
        ret += r
        disc += g * r
        g *= learner.gamma
        done = terminated or truncated
        a_next = None if done else select_action(learner, s_next, epsilon, rng, explore=learn)
        if learn:
            learner.update(s, a, r, s_next, a_next, terminated)
        if done:
            break
        s, a = s_next, a_next
    if learn:
        learner.end_episode()
    return EpisodeResult(steps, ret, disc, bool(terminated), bool(truncated),
                         time.perf_counter() - t0)
