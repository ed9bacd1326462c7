"""Greedy navigation against the optimum: how many compass steps a learned policy takes from
a set of starts, next to the fewest the task's own step model allows
(:mod:`rvmtd_ros.optimum`), with the disc-lattice count of :mod:`sim_bridge.planning`
beside it (a lower bound the real step cannot reach near walls and doorways).

Used by ``bench/bench_nav.py`` and usable on any saved model::

    from rvmtd_core.persistence import load_model
    from rvmtd_ros.evaluate import evaluate_greedy
    learner, _ = load_model('runs/main/model.npz')
    print(evaluate_greedy(learner, 's1').summary())
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from rvmtd_core.control import select_action
from rvmtd_ros.agent import loop_guard
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.optimum import optimum_for
from sim_bridge.planning import clearance, compass_steps_to_goal, start_cells

#: evaluation starts per world: the benches', the main job's and the issue's figures
EVALUATION_STARTS = 30


class EvaluationStarts:
    """Starts with their optimum: iterable as ``(points, optimal)``.

    :param points: ``(n, 2)`` start positions (the robot faces east, yaw 0).
    :param optimal: ``(n,)`` fewest compass steps to the goal in the task's step model
        (:class:`rvmtd_ros.optimum.Optimum`, the best over the sonar ring's phases).
    :param lattice: ``(n,)`` the disc-lattice count of
        :func:`sim_bridge.planning.compass_steps_to_goal` (``-1`` where it finds none).
    """

    def __init__(self, points, optimal, lattice=None):
        self.points = np.asarray(points, dtype=float).reshape(-1, 2)
        self.optimal = np.asarray(optimal, dtype=int)
        self.lattice = (np.full(len(self.optimal), -1) if lattice is None
                        else np.asarray(lattice, dtype=int))

    def __iter__(self):
        return iter((self.points, self.optimal))

    def __len__(self):
        return len(self.optimal)


def evaluation_starts(env, n=EVALUATION_STARTS, seed=123, optimum=None):
    """``n`` starts drawn from a 0.5 m grid over the start region, each one as clear of
    obstacles as a training start (``env.start_clearance``) and the goal reachable from it
    within the step limit in the task's step model, with its optimal number of compass
    steps.

    :param optimum: the world's :class:`~rvmtd_ros.optimum.Optimum` (default
        :func:`~rvmtd_ros.optimum.optimum_for` ``env``, cached).
    :return: :class:`EvaluationStarts`.
    """
    occ, task = env.occ_map, env.world_task
    optimum = optimum or optimum_for(env)
    clear = clearance(occ)
    cells = start_cells(occ, task, radius=env.world.robot.radius, clear=clear,
                        clearance=env.start_clearance)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(cells))
    starts, optimal, lattice = [], [], []
    for i in order:
        if len(starts) == n:
            break
        p = cells[i]
        opt = optimum.steps((p[0], p[1], 0.0))
        if opt is not None and opt > 0:
            lat = compass_steps_to_goal(occ, p, env.task.goal, env.task.goal_radius,
                                        radius=env.world.robot.radius,
                                        max_steps=env.task.max_steps, clear=clear)
            starts.append(p)
            optimal.append(opt)
            lattice.append(-1 if lat is None else lat)
    if len(starts) < n:
        why = ('' if len(starts) == len(cells) else
               ' (the others: a doorway too narrow for the compass steps, or too far)')
        warnings.warn(
            f'world {task.name or "(unnamed)"}: {len(starts)} evaluation starts, not the {n} '
            f'asked for: {len(starts)} of its {len(cells)} start cells reach the goal within '
            f"{env.task.max_steps} compass steps in the task's step model{why}; the greedy "
            'figures are over those', RuntimeWarning, stacklevel=2)
    return EvaluationStarts(np.array(starts).reshape(-1, 2), optimal, lattice)


@dataclass
class GreedyEvaluation:
    """Per start: the optimal steps, the greedy policy's steps and whether it reached the
    goal; ``lattice`` the disc-lattice count beside the optimum (``-1``: none);
    ``loop_cell`` the loop guard's cell the rollouts took (0: none)."""

    optimal: np.ndarray
    steps: np.ndarray
    reached: np.ndarray
    paths: list = field(default_factory=list, repr=False)
    lattice: np.ndarray = None
    loop_cell: float = 0.0

    def __post_init__(self):
        if self.lattice is None:
            self.lattice = np.full(len(self.optimal), -1)

    @property
    def within_10pct(self):
        """Fraction of starts reached in at most 1.1 x the optimal steps."""
        ok = self.reached & (self.steps <= 1.1 * self.optimal)
        return float(ok.mean()) if ok.size else math.nan

    @property
    def reached_fraction(self):
        return float(self.reached.mean()) if self.reached.size else math.nan

    @property
    def steps_over_optimal(self):
        """Mean of steps / optimal over the starts from which the goal was reached (NaN if
        none was)."""
        r = self.steps[self.reached] / np.maximum(self.optimal[self.reached], 1)
        return float(r.mean()) if r.size else math.nan

    @property
    def steps_over_lattice(self):
        """Mean of steps / the disc-lattice count over the starts reached that have one."""
        ok = self.reached & (self.lattice > 0)
        r = self.steps[ok] / self.lattice[ok]
        return float(r.mean()) if r.size else math.nan

    @property
    def median_ratio(self):
        """Median of steps / optimal over all starts (infinite where the goal was missed)."""
        r = np.where(self.reached, self.steps / np.maximum(self.optimal, 1), np.inf)
        return float(np.median(r)) if r.size else math.nan

    def figures(self):
        """The figures as fractions, under the names the experiment summaries use."""
        return {'greedy_reach': self.reached_fraction,
                'greedy_steps_over_optimal': self.steps_over_optimal,
                'greedy_within_10pct': self.within_10pct,
                'greedy_steps_over_lattice': self.steps_over_lattice}

    def summary(self):
        return (f'{self.reached.size} starts: goal reached from {self.reached_fraction:.0%}, '
                f'mean steps/optimal {self.steps_over_optimal:.2f} over those (steps/lattice '
                f'count {self.steps_over_lattice:.2f}), within 10% of the optimal steps from '
                f'{self.within_10pct:.0%}')


def greedy_rollout(learner, env, rng, pose=None, seed=None, loop_cell=None, sonar_next=0):
    """One episode of ``learner``'s greedy policy (posterior mean, no exploration) in the
    headless ``env``, from ``pose`` or from a seeded random start, among the headings the
    environment's action mask allows.

    The sonar ring starts each rollout at transducer ``sonar_next`` (0), so a rollout
    depends on the learner and the start only, not on the episodes the environment ran
    before.

    :param loop_cell: see the navigation option ``loop_cell``; default the environment's.
    :return: ``(path (n + 1, 2), outcome)``, outcome ``'goal'`` or ``'timeout'`` (or the
        last step's label).
    """
    if loop_cell is None:
        loop_cell = env.config.loop_cell
    guard = loop_guard(loop_cell)
    options = {'sonar_next': sonar_next}
    if pose is not None:
        options['pose'] = tuple(float(v) for v in pose)
    s, info = env.reset(seed=seed, options=options)
    path, term, trunc = [s], False, False
    while not (term or trunc):
        a = select_action(learner, s, 0.0, rng, explore=False, mask=info.get('action_mask'),
                          guard=guard)
        s, _, term, trunc, info = env.step(a)
        path.append(s)
    return np.array(path), info.get('outcome', 'timeout')


def evaluate_greedy(learner, world='s1', starts=EVALUATION_STARTS, seed=123, env=None,
                    keep_paths=False, optimum=None, loop_cell=None, sonar_next=0):
    """Roll out ``learner``'s greedy policy (posterior mean, no exploration) headless.

    Where the sonar ring stands when a rollout starts (``sonar_next``, the transducer it
    fires next; see :func:`greedy_rollout`) moves one model's share within 10% by about
    5 points: evaluating at several (0, 4, 8, 12 with 4 transducers a period) and
    averaging takes that noise out of a comparison of deployments.

    :param starts: a number of starts (see :func:`evaluation_starts`), an
        :class:`EvaluationStarts`, or ``(starts, optimal)`` arrays.
    :param optimum: passed to :func:`evaluation_starts` when ``starts`` is a number.
    :param loop_cell, sonar_next: see :func:`greedy_rollout`.
    """
    env = env or NavigationEnv(world)
    if loop_cell is None:
        loop_cell = env.config.loop_cell
    if isinstance(starts, int):
        starts = evaluation_starts(env, starts, seed, optimum)
    lattice = starts.lattice if isinstance(starts, EvaluationStarts) else None
    pts, optimal = starts
    rng = np.random.default_rng(seed)
    steps = np.zeros(len(pts), dtype=int)
    reached = np.zeros(len(pts), dtype=bool)
    paths = []
    for k, p in enumerate(pts):
        path, outcome = greedy_rollout(learner, env, rng, pose=(p[0], p[1], 0.0),
                                       loop_cell=loop_cell, sonar_next=sonar_next)
        steps[k], reached[k] = len(path) - 1, outcome == 'goal'
        if keep_paths:
            paths.append(path)
    return GreedyEvaluation(np.asarray(optimal), steps, reached, paths, lattice,
                            float(loop_cell))
