"""Greedy navigation against the optimum: how many compass steps a learned policy takes from
a set of starts, next to the fewest possible (``sim_bridge.planning``).

Used by ``bench/bench_nav.py`` and usable on any saved model::

    from rvmtd_core.persistence import load_model
    from rvmtd_ros.evaluate import evaluate_greedy
    learner, _ = load_model('runs/main/model.npz')
    print(evaluate_greedy(learner, 's1').summary())
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from rvmtd_core.control import select_action
from rvmtd_ros.nav_env import NavigationEnv
from sim_bridge.planning import clearance, compass_steps_to_goal, start_cells


def evaluation_starts(env, n=30, seed=123):
    """``n`` starts drawn from a 0.5 m grid over the start region, each one as clear of
    obstacles as a training start (``env.start_clearance``) and the goal reachable from it
    within the step limit, with its optimal number of compass steps.

    :return: ``(starts (n, 2), optimal steps (n,))``.
    """
    occ, task = env.occ_map, env.world_task
    clear = clearance(occ)
    cells = start_cells(occ, task, radius=env.world.robot.radius, clear=clear,
                        clearance=env.start_clearance)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(cells))
    starts, optimal = [], []
    for i in order:
        if len(starts) == n:
            break
        opt = compass_steps_to_goal(occ, cells[i], env.task.goal, env.task.goal_radius,
                                    radius=env.world.robot.radius, max_steps=env.task.max_steps,
                                    clear=clear)
        if opt is not None and opt > 0:
            starts.append(cells[i])
            optimal.append(opt)
    return np.array(starts), np.array(optimal, dtype=int)


@dataclass
class GreedyEvaluation:
    """Per start: the optimal steps, the greedy policy's steps and whether it reached the
    goal."""

    optimal: np.ndarray
    steps: np.ndarray
    reached: np.ndarray
    paths: list = field(default_factory=list, repr=False)

    @property
    def within_10pct(self):
        """Fraction of starts reached in at most 1.1 x the optimal steps."""
        ok = self.reached & (self.steps <= 1.1 * self.optimal)
        return float(ok.mean()) if ok.size else math.nan

    @property
    def reached_fraction(self):
        return float(self.reached.mean()) if self.reached.size else math.nan

    @property
    def median_ratio(self):
        """Median of steps / optimal over all starts (infinite where the goal was missed)."""
        r = np.where(self.reached, self.steps / np.maximum(self.optimal, 1), np.inf)
        return float(np.median(r)) if r.size else math.nan

    def summary(self):
        return (f'{self.reached.size} starts: goal reached from {self.reached_fraction:.0%}, '
                f'within 10% of the optimal steps from {self.within_10pct:.0%}, median '
                f'steps/optimal {self.median_ratio:.2f}')


def greedy_rollout(learner, env, rng, pose=None, seed=None):
    """One episode of ``learner``'s greedy policy (posterior mean, no exploration) in the
    headless ``env``, from ``pose`` or from a seeded random start, among the headings the
    environment's action mask allows.

    :return: ``(path (n + 1, 2), outcome)``, outcome ``'goal'`` or ``'timeout'`` (or the
        last step's label).
    """
    options = None if pose is None else {'pose': tuple(float(v) for v in pose)}
    s, info = env.reset(seed=seed, options=options)
    path, term, trunc = [s], False, False
    while not (term or trunc):
        a = select_action(learner, s, 0.0, rng, explore=False, mask=info.get('action_mask'))
        s, _, term, trunc, info = env.step(a)
        path.append(s)
    return np.array(path), info.get('outcome', 'timeout')


def evaluate_greedy(learner, world='s1', starts=30, seed=123, env=None, keep_paths=False):
    """Roll out ``learner``'s greedy policy (posterior mean, no exploration) headless.

    :param starts: a number of starts (see :func:`evaluation_starts`) or ``(starts,
        optimal)`` arrays from it.
    """
    env = env or NavigationEnv(world)
    if isinstance(starts, int):
        starts = evaluation_starts(env, starts, seed)
    pts, optimal = starts
    rng = np.random.default_rng(seed)
    steps = np.zeros(len(pts), dtype=int)
    reached = np.zeros(len(pts), dtype=bool)
    paths = []
    for k, p in enumerate(pts):
        path, outcome = greedy_rollout(learner, env, rng, pose=(p[0], p[1], 0.0))
        steps[k], reached[k] = len(path) - 1, outcome == 'goal'
        if keep_paths:
            paths.append(path)
    return GreedyEvaluation(np.asarray(optimal), steps, reached, paths)
