"""RVMTD: value-function approximation through sparse Bayesian modelling (paper Sec. 3).

One model, :class:`RVMTD`: the ALD dictionary (Eq. 9), the product state-action kernel
(Sec. 3.2), the fast RVM (Sec. 3.1) and ``Q(x) = sum_j w_j k(x, x_j)`` over the dictionary.
What the RVM is fitted to is the option ``targets`` of :class:`RVMTDConfig`, one strategy
class each: ``'paper'`` (:class:`PaperTargets`, the method ``rvmtd-paper``), ``'lambda'``
(:class:`LambdaTargets`) and ``'joint'`` (:class:`JointTargets`), the last two the method
``rvmtd``.

``paper`` is the paper as written. Each dictionary entry ``i`` gets one equation
``R_i = V_i - gamma^{k_i} V_{i+1}`` (Eq. 12) from the partial discounted return between it
and the next entry (Eq. 10). At the end of an episode that reached a terminal state its
last row is ``(0 ... 0 1)`` (Eq. 30), so the episode's block of ``H`` is square upper
bidiagonal and ``y = (H^T H)^{-1} H^T R = H^{-1} R`` is obtained by a banded solve: the
observed discounted return from each entry to the end of the episode. An episode cut by
the step limit did not reach a terminal state; the last entry's row is then closed by
bootstrapping, ``R_n + gamma^{k_n} max_a Q(s_T, a)`` with the model from before the
episode (never a minimum-norm least-squares solution, which invents positive values).
The RVM then fits ``y = Phi w`` with ``Phi = K`` over the dictionary (Eq. 17).

``lambda`` (the default) keeps the same model with the same sparse Bayesian prior, but
observes every visited pair rather than only the pairs that enter the dictionary. Each
visited pair ``x_t`` becomes one regression row with the target the lambda-return
``G_t = r_t + gamma ((1 - lambda) max_a Q(s_{t+1}, a) + lambda G_{t+1})``, computed at
the end of the episode with the model from before it; a cut-off episode bootstraps its
last step the same way. Rows are kept as sufficient statistics in the dictionary's ALD
coordinates: a pair with ALD coefficients ``c_t = K^{-1} k_t`` has features
``phi_t = K c_t`` (exact for pairs in the dictionary and to within the ALD residual
``nu`` for the rest), so ``Phi^T Phi = K C K`` with ``C = sum_t c_t c_t^T``; memory and
refit cost depend on the dictionary size, never on the number of steps. Old episodes are
down-weighted by a forgetting factor, since their targets came from older policies. A
pair that the dictionary cannot represent (ALD residual above ``nu``) is valued at the
optimistic bound, when one is given (0 for tasks whose rewards are never positive); that
optimism is what drives exploration before the goal has ever been reached, since returns
carry no gradient until then. The RVM refit warm-starts from the previous relevance
vectors and noise level.

``joint`` keeps every visited pair as a row but bootstraps from nothing: each row equates
the observed partial discounted return from pair ``x_t`` to the episode's last pair
``x_L``, ``sum_{j<L-t} gamma^j r_{t+j}``, with ``Q(x_t) - gamma^{L-t} Q(x_L)``, so
``x_L``'s value is a parameter of the same fit (the paper's ``R = H V + N`` of Eq. 14 with
``V = Phi w`` solved jointly, the noise on the values rather than on the rewards). In an
episode that reached a terminal state the rows are ``Q(x_t) = G_t``, its observed
discounted returns: the paper's ``y = H^{-1} R`` for every visited pair rather than for the
dictionary entries only. The model's own fit errors never come back as targets; within an
episode the rows so far, anchored at the latest pair, are refitted every ``refit_every``
steps without being committed, and committed at its end. The episode's rows are kept as
running sums (:class:`EpisodeSums`), so that a refit costs ``O(M^2)`` for ``M`` dictionary
entries besides the RVM's iterations, whatever the episode's length.

``kbrl`` keeps every transition and bootstraps through a non-expansive operator: the
targets of the visited pairs are the fixed point of kernel-based RL (Ormoneit & Sen 2002,
:mod:`rvmtd_core.kbrl`), a normalised kernel average over the stored transitions of the
same action with a narrow state kernel, recomputed from all of them at every refit, and the
RVM compresses them over the dictionary's features (:class:`KBRLTargets`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from rvmtd_core.cellmodel import CellModel, compass_step
from rvmtd_core.config import (
    as_dict,
    count,
    non_negative,
    non_negative_int,
    open_unit_interval,
    option,
    optional,
    positive,
    unit_interval,
    validate,
)
from rvmtd_core.control import allowed_actions
from rvmtd_core.dictionary import ALDDictionary
from rvmtd_core.kbrl import GreedyKBRL, KBRLValues, TransitionStore, relative_variance
from rvmtd_core.learner import Learner, build_config, coerce_floats, finite
from rvmtd_core.sparse_bayes import FastRVM, WhitenedRVM
from scipy.linalg import solve_banded
from scipy.linalg.blas import dger

TARGETS = ('paper', 'lambda', 'joint', 'kbrl')


def _goal_region(v):
    """Configuration check of ``explore_goal``: a point and a radius >= 0."""
    ok = (isinstance(v, (list, tuple)) and len(v) >= 2
          and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                  for x in v) and v[-1] >= 0)
    return None if ok else ('must be [x, y, ..., radius]: finite numbers, the radius >= 0 '
                            '(or None)')


@dataclass(frozen=True)
class RVMTDConfig:
    """The options of :class:`RVMTD`; see the module docstring for the target kinds.

    Why ``prior_mean='mean'``: with rewards that are never positive, the zero prior makes
    every region the sparse model leaves uncovered look like the goal; where the dictionary
    is large and the model sparse, the greedy policy then settles on such regions instead
    of exploring (optimism is the ALD rule's job). Options that the chosen ``targets`` does
    not use are kept but have no effect; ``prior_mean='mean'`` with other targets than
    ``'lambda'`` is refused.
    """

    targets: str = option(
        'lambda', "what the RVM is fitted to: 'lambda' (bootstrapped lambda-returns of every "
        "visited pair), 'joint' (partial returns to the episode's last pair, its value fitted "
        "jointly), 'kbrl' (kernel-based RL values of every visited pair, bootstrapped through "
        "a kernel average over the stored transitions) or 'paper' (the paper's equations per "
        'dictionary entry: rvmtd-paper)', choices=TARGETS)
    nu: float = option(0.1, 'ALD threshold of the dictionary (Eq. 9)', positive)
    gamma: float = option(0.99, 'discount factor', unit_interval)
    lam: float = option(0.9, "lambda of the lambda-return targets ('lambda' only)",
                        unit_interval)
    forget: float = option(
        0.999, 'weight kept by older rows per step observed since (not for paper); 0.999 '
        'keeps about 0.9 after 100 steps, whatever the refit schedule', open_unit_interval)
    optimistic_value: float | None = option(
        None, 'an upper bound on the return (0 where rewards are never positive): pairs the '
        'dictionary cannot represent are valued at it (not for paper), and bootstrapped '
        'values are capped at it; None for neither', optional(finite))
    refit_every: int = option(
        100, 'steps between refits within an episode (not for paper), so that a greedy '
        'policy cannot circle for a whole episode on a frozen model; 0: at episode ends only',
        non_negative_int)
    max_dictionary: int | None = option(None, 'cap on the dictionary size; None for none',
                                        optional(count))
    noise_var: float | None = option(
        None, 'fixed RVM noise variance 1 / beta; None re-estimates it (Eq. 25)',
        optional(positive))
    rvm_max_iter: int | None = option(
        None, 'cap on fast-RVM iterations per refit; None: 50 for lambda and joint, whose '
        'frequent warm-started refits carry the optimisation on from one to the next, 1000 '
        'for paper, which refits once per episode', optional(count))
    novelty: str = option(
        'ald', "which pairs are valued at the optimistic bound: 'ald', those the dictionary "
        "cannot represent (ALD residual above nu); 'visits', those not yet tried: no "
        'visited pair with the same action in the same cell of side novelty_cell state-kernel '
        'standard deviations (the kernel reaches through walls, the cells far less); '
        "'soft', every pair drawn towards the bound by its ALD residual delta (in [0, 1]: "
        'the noise-free GP variance of the pair given the dictionary), Q + delta (bound - Q), '
        "as a GP's mean falls back to its prior away from the data ('ald' for the cuts)",
        choices=('ald', 'visits', 'soft'))
    cut_novelty: str | None = option(
        None, "with optimistic_cut: which pairs make a next state a frontier to cut at, "
        "'ald' or 'visits' (see novelty); None: as novelty ('ald' for 'soft')",
        choices=(None, 'ald', 'visits'))
    novelty_cell: float = option(
        0.35, "'visits': side of the cells, in standard deviations of the state kernel per "
        'dimension (0.35: 0.35 m for the robot kernel of variance 1 m^2)', positive)
    novelty_share: float | None = option(
        None, "'visits': a pair tried in a cell makes tried there as well the actions whose "
        'action-kernel similarity to its action is at least this (0.6 with the compass '
        'kernel: the headings 45 degrees either side), so that fewer pairs are left to try; '
        'None: its own action only', optional(positive))
    optimistic_cut: bool = option(
        False, "'joint': end the return of the rows so far at a next state with a novel "
        'allowed action (see novelty), valued there at the optimistic bound, so that the '
        "frontier's optimism propagates back along the episode (as R-max's does through "
        'bootstrapping); needs optimistic_value')
    cut_forget: float | None = option(
        None, "'joint' with optimistic_cut: weight kept per step by the cut rows, whose "
        'optimistic ends go stale as the frontier moves, apart from the rows of whole '
        'episodes (kept by forget); None (or forget): forget for every row; no effect without '
        'the cuts', optional(open_unit_interval))
    rvm_basis: str = option(
        'kernel', "the RVM's basis functions: 'kernel', the dictionary's kernel columns "
        "(the paper's); 'whitened', the dictionary's whitened coordinates L^-1 k(x) (K = L "
        "L^T), whose relevance determination with every coordinate kept is the dense GP's "
        "prior ('joint' only)", choices=('kernel', 'whitened'))
    goal_forget: float | None = option(
        None, "'joint': weight kept per step by the rows of episodes that reached a terminal "
        'state (the goal), apart from the others (kept by forget, the cut rows by '
        'cut_forget): returns observed to the goal bound Q* from below in a deterministic '
        'task, so they need not go stale as fast; None: forget for them too',
        optional(open_unit_interval))
    reward_floor: float | None = option(
        None, 'the learner takes every reward below this as this (reward clipping): a '
        "rare large penalty (the navigation task's collision, -100) then weighs less on the "
        'values of the pairs the kernel compares with it; None (or any value at or below the '
        'lowest reward): the rewards as given',
        optional(finite))
    floor_cell: float | None = option(
        None, "with reward_floor: what the floor takes off a reward (a collision's -90 "
        'under a floor of -10) is kept in a table of (cell, action) pairs, cells of this '
        'side in standard deviations of the state kernel per dimension, and its mean per '
        'pair is added to the action values the robot acts on; so a pair that collided '
        'costs its full penalty there while the kernel only spreads the floored reward '
        '(pairs not yet tried: nothing added); None: the clipped part is dropped; without a '
        'reward_floor nothing is clipped and nothing kept',
        optional(positive))
    explore_goals: int | None = option(
        None, 'the optimism (novel pairs valued at the optimistic bound, and the cuts) stops '
        'once this many training episodes have reached a terminal state (the goal), so that '
        'the robot then drives the paths it found; None: it never stops',
        optional(count))
    explore_episodes: int | None = option(
        None, 'with explore_goals: the optimism also stops from this training episode on '
        '(counted from 0) once the goal has been reached at all, however few times, so that '
        'a world where the goal is seldom found still ends up driving its paths; None: '
        'explore_goals alone stops it', optional(count))
    explore_share: float = option(
        0.0, 'once the optimism has stopped (explore_goals), this share of the training '
        'episodes still explores with it, spread evenly over them (episode k explores when '
        'floor((k + 1) * share) > floor(k * share)), so that the paths driven keep gaining '
        "the optimism's tries; 0: none explores",
        unit_interval)
    exploit_share: float = option(
        0.0, 'before the optimism has stopped (explore_goals), once the goal has been '
        'reached, this share of the training episodes acts as after the stop '
        '(exploit_values), spread evenly over them (episode k exploits when '
        'floor((k + 1) * share) > floor(k * share)), so that a world where the goal is '
        'seldom found still drives, now and then, the paths it found; 0: none does',
        unit_interval)
    exploit_values: str = option(
        'model', "what training acts on once the optimism has stopped (explore_goals): "
        "'model', the learner's own values; 'greedy', the deployed greedy values "
        "(greedy_values, e.g. the cell model's paths; greedy_values='cells' solved once at "
        "each episode's start), so that the robot drives the paths it would deploy; targets "
        "without optimism (targets='paper') act on their own values throughout",
        choices=('model', 'greedy'))
    guard_training: bool = option(
        False, "every training episode acts through the environment's loop guard (the "
        "deployment's: no heading twice from one cell while another is allowed), not only "
        "those that exploit (exploit_values='greedy'): R-max's tries then do not swing "
        'between two poses either')
    greedy_models: int = option(
        1, 'the greedy values (explore=False: evaluation, the deployed policy) are the mean '
        'of the models fitted at the last this many episode ends, against the swing of one '
        "model's greedy policy from one episode to the next; 1: the latest fit; training "
        'acts on the latest fit whatever this is', count)
    greedy_values: str = option(
        'model', "the greedy values (explore=False: evaluation, the deployed policy): 'model', "
        "the learner's own fit (see greedy_models); 'kbrl', the fixed point of kernel-based "
        'RL (Ormoneit & Sen 2002) over every transition seen, with the rewards as the task '
        'gave them (before reward_floor), a Gaussian state kernel of kbrl_variance times '
        "the learner's state variances, pairs under kbrl_min_mass unknown and left out of "
        "the max over actions, and the learner's own fit where a pair is unknown; 'cells', "
        "the values of the explore_values='cells' cell model (built for this whatever "
        'explore_values is) with untried pairs at a lower bound on the return, the paths '
        "driven alone, and the learner's own (greedy_models) fit in a cell never entered; "
        "training acts on the learner's own fit whatever this is",
        choices=('model', 'kbrl', 'cells'))
    greedy_kernel: float | None = option(
        None, "greedy_values='cells': the width, in standard deviations of the state kernel "
        'per dimension, of a Gaussian over every transition seen that refines the cell '
        "values: Q(s, a) is the kernel average of r + gamma V(s') over the transitions of a "
        "from about s, iterated to its fixed point (kernel-based RL with a narrow kernel), "
        "V(s') the best among the headings allowed there; a pair with kernel mass under 0.5 "
        "keeps its cell's value; None: the cells alone", optional(positive))
    greedy_focus: float = option(
        1.0, "greedy_kernel: the width of the average over the transitions the kernel "
        "reaches, as a share of greedy_kernel's (whose mass still decides whether a pair "
        'has data enough): 1, the kernel average; below, the nearer transitions weigh more '
        '(each weight to the power 1 / focus^2); 0, the nearest transition alone. A heading '
        'that passes a doorway from a strip narrower than the kernel is then valued from '
        'where the robot stands, less mixed with the steps that stopped short beside it',
        unit_interval)
    greedy_step: float | None = option(
        None, "greedy_values='cells': metres of a compass step (actions as compass headings, "
        'action k at k 360 / n_actions degrees from the first state dimension towards the '
        "second, the robot's position): where the deployed values are read (not in "
        "training's, exploit_values='greedy'), a heading never tried from the state's cell "
        'is worth at least a step of this length along it from the state (the highest '
        'reward of a step seen plus gamma times the value of the cell it ends in), not the '
        'lower bound; the fixed point keeps the bound, so the idealised step does not '
        'spread to the cells around; None: untried pairs at the lower bound',
        optional(positive))
    greedy_goal_step: float | None = option(
        None, 'greedy_step: metres; with explore_goal (without it, no effect), where the '
        'deployed values are read (not '
        "in training's), a heading whose step of greedy_step from the state ends at least "
        "this far inside the goal region, and whose value is within one step's reward of "
        'the best, is taken before the others: near the goal the values of the poses under '
        'the kernel mix steps that ended the episode with steps that stopped just outside '
        'it, while the goal and the step are known; None: the values alone',
        optional(non_negative))
    posterior_sample: float = option(
        0.0, 'the robot acts in training on a sample of the RVM posterior drawn per episode '
        '(Thompson sampling): the weights mu + scale L z with Sigma = L L^T and z standard '
        "normal, fixed per episode for each dictionary entry, at every refit's mu and Sigma; "
        'this is the scale (1: the posterior itself); 0: the posterior mean. Sampled values '
        'are capped at the optimistic bound, the untried pairs stay at it, and the greedy '
        'values are the mean',
        non_negative)
    sample_seed: int = option(
        0, 'seed of the posterior samples (with the count of episodes begun, saved with the '
        'model, so that a resumed run draws as an uninterrupted one)', non_negative_int)
    cut_refit: bool = option(
        False, "'joint' with optimistic_cut: refit at every cut as well as every refit_every "
        'steps (a cut commits the rows so far, so the fit changes; refitting at once costs a '
        'refit per cut, which is most steps while much is novel)')
    anchored_noise: str = option(
        'white', "'joint': the noise of the rows of an episode not ended in a terminal "
        "state (anchored at its last pair): 'white', independent per row; 'gptd', GPTD's "
        "model (noise sigma^2 H H^T on the rewards, white on the values, so the rows share "
        "the anchor's noise), and such an episode closed at its next pair as GPTD closes "
        "it: with it, the dense GP fit of the rows is GPTD's posterior mean",
        choices=('white', 'gptd'))
    td_weight: float = option(
        0.0, "'joint': weight of one-step TD rows Q(x_t) - gamma Q(x_t+1) = r_t (as GPTD's "
        'model has) beside the partial-return rows, so that values propagate where paths '
        'cross; 0 for none', non_negative)
    prior_mean: str = option(
        'zero', "'zero': the RVM models Q itself, so a region without relevance vectors is "
        "valued 0; 'mean' ('lambda' only): Q minus the running (forgotten) mean of the "
        'targets, so such a region is valued at the mean return', choices=('zero', 'mean'))
    explore_values: str = option(
        'model', "the values the robot acts on in training while the optimism holds: "
        "'model', the RVM's, novel pairs at the optimistic bound; 'cells', R-max over a "
        'model of (cell, action) transitions on the explore_cell cells (untried pairs at the '
        'bound, a tried one the mean of r + gamma V(next cell) over its transitions, solved '
        'by value iteration), through which the optimism of every frontier reached '
        'propagates back exactly', choices=('model', 'cells'))
    explore_cell: float | None = option(
        None, "explore_values='cells' and greedy_values='cells': the cell model's cell side, "
        "in standard deviations of "
        'the state kernel per dimension; None: novelty_cell', optional(positive))
    explore_untried: float | None = option(
        None, "explore_values='cells': the value of a (cell, action) pair not yet tried; "
        'None: optimistic_value (R-max). Below the bound, a frontier is worth driving to only '
        'when it is nearer than the goal by the way the robot knows by about -explore_untried '
        'steps of reward -1, so the robot stops trying every heading of every cell once it '
        'knows a way to the goal', optional(finite))
    explore_goal_bound: bool = option(
        False, "explore_values='cells': an untried pair's value bounded by the fewest steps "
        'from its cell to the nearest state a terminal step was taken from, at the longest '
        'step seen and the highest reward of a step seen (a bound learned from the data, '
        "like A*'s straight-line distance): R-max explores only where a way shorter than the "
        'known one may pass, not every heading of every cell it can reach before the goal. '
        'Until the first terminal step, the optimistic value')
    explore_goal: tuple | None = option(
        None, "explore_goal_bound: the goal region known beforehand, [x, y, ..., radius] in "
        'state units (a terminal step ends within the radius of the point: a navigation '
        "task's goal): until the first terminal step the bound is the straight-line steps "
        'to that region, so R-max explores towards the goal instead of breadth-first; from '
        'then on the terminal states seen. None: no bound before the first terminal step',
        optional(_goal_region))
    explore_free_space: bool = option(
        False, "explore_goal_bound: the bound's steps are those of the shortest way to the "
        'goal over the cells (explore_cell) through every heading but those the robot found '
        'blocked (masked in every action mask it met in a cell), not the straight line: the '
        'free-space assumption of navigation in unknown terrain (Koenig, Tovey & Smirnov '
        '2003), so that R-max does not try every cell along a wall it has sensed, between '
        'it and the goal; solved again once an episode. Two state dimensions and 4 or 8 '
        'compass actions')
    free_space_after_stop: bool = option(
        True, 'explore_free_space: also once the optimism has stopped (explore_goals), in '
        "the episodes that still explore (explore_share); False: those episodes' bound is "
        'the straight line again, so that they try the headings beside the walls the robot '
        'sensed, where a shorter way may pass')
    explore_reward_radius: float | None = option(
        None, "explore_values='cells': an untried pair's value lowered by how far the mean "
        "reward of its heading's transitions from within this radius of its cell's centre "
        '(state-kernel standard deviations) falls below the highest reward of a step seen, so '
        'that a heading that ran into a wall a step away is not tried, at the same cost, by '
        'every cell beside it; None: no such lowering', optional(positive))
    kbrl_variance: float = option(
        0.075, "variance of the Gaussian state kernel of the 'kbrl' value iteration, as a "
        "multiple of the learner's state kernel's variances per dimension (navigation: "
        '0.075 m^2; truncated at 3 standard deviations)', positive)
    kbrl_min_mass: float = option(
        0.5, "'kbrl': kernel mass of same-action transitions under which a pair is unknown",
        positive)
    kbrl_unknown: str = option(
        'optimistic', "'kbrl': an unknown pair is valued at the optimistic bound "
        "('optimistic', R-max) or left out of the max over actions unless no action is known "
        "('ignore')", choices=('optimistic', 'ignore'))

    def __post_init__(self):
        validate(self)
        if self.targets == 'kbrl' and self.optimistic_value is None:
            raise ValueError("RVMTDConfig: targets='kbrl' needs optimistic_value (the value "
                             'of unknown pairs)')
        if self.explore_values == 'cells' and self.optimistic_value is None:
            raise ValueError("RVMTDConfig: explore_values='cells' needs an optimistic_value "
                             '(the value of the untried pairs)')
        if self.novelty == 'soft' and self.optimistic_value is None:
            raise ValueError("RVMTDConfig: novelty='soft' needs an optimistic_value (the "
                             'value the unknown pairs are drawn towards)')
        if self.explore_goal is not None:
            if not self.explore_goal_bound:
                raise ValueError('RVMTDConfig: explore_goal needs explore_goal_bound (it is '
                                 "that bound's goal region)")
            object.__setattr__(self, 'explore_goal',
                               tuple(float(v) for v in self.explore_goal))
        if self.greedy_goal_step is not None and self.greedy_step is None:
            raise ValueError('RVMTDConfig: greedy_goal_step needs greedy_step (the step it '
                             'takes)')
        if self.explore_free_space and not self.explore_goal_bound:
            raise ValueError('RVMTDConfig: explore_free_space needs explore_goal_bound (it '
                             "is that bound's way to the goal)")
        for name in ('explore_goal_bound', 'explore_reward_radius'):
            if getattr(self, name) not in (None, False) and self.explore_values != 'cells':
                raise ValueError(f"RVMTDConfig: {name} needs explore_values='cells' (it "
                                 "sets the cell model's untried pairs), not "
                                 f'{self.explore_values!r}')
        if self.optimistic_cut and self.optimistic_value is None:
            raise ValueError('RVMTDConfig: optimistic_cut needs an optimistic_value (the '
                             'value the cut rows end at)')
        if self.prior_mean == 'mean' and self.targets != 'lambda':
            raise ValueError(f"RVMTDConfig: prior_mean='mean' needs targets='lambda', not "
                             f'{self.targets!r}')
        if self.cut_novelty is not None and not self.optimistic_cut:
            raise ValueError('RVMTDConfig: cut_novelty needs optimistic_cut (it is the '
                             "cuts' novelty test)")
        if self.rvm_basis == 'whitened' and self.targets != 'joint':
            raise ValueError("RVMTDConfig: rvm_basis='whitened' needs targets='joint'")
        if self.posterior_sample and self.rvm_basis != 'kernel':
            raise ValueError("RVMTDConfig: posterior_sample needs rvm_basis='kernel' (the "
                             "weights' posterior is over the kernel columns)")
        if self.explore_episodes is not None and self.explore_goals is None:
            raise ValueError('RVMTDConfig: explore_episodes needs explore_goals (it is an '
                             'earlier end of the optimism that explore_goals stops)')
        if self.exploit_share > 0 and self.explore_goals is None:
            raise ValueError('RVMTDConfig: exploit_share needs explore_goals (it is a share '
                             'of the episodes before the optimism stops)')
        if self.exploit_values == 'greedy' and self.explore_goals is None:
            raise ValueError("RVMTDConfig: exploit_values='greedy' needs explore_goals (it is "
                             'what training acts on once the optimism has stopped)')
        if self.goal_forget is not None and self.targets != 'joint':
            raise ValueError("RVMTDConfig: goal_forget needs targets='joint'")
        coerce_floats(self, ('nu', 'gamma', 'lam', 'forget', 'cut_forget', 'goal_forget',
                             'optimistic_value', 'noise_var', 'kbrl_variance', 'kbrl_min_mass',
                             'novelty_cell', 'explore_cell', 'explore_untried',
                             'explore_reward_radius',
                             'greedy_kernel', 'greedy_focus', 'greedy_step',
                             'greedy_goal_step', 'explore_share',
                             'novelty_share', 'td_weight',
                             'floor_cell', 'posterior_sample'))

    @property
    def method(self):
        """The method's name for users: ``'rvmtd-paper'`` or ``'rvmtd'``."""
        return 'rvmtd-paper' if self.targets == 'paper' else 'rvmtd'


@dataclass
class RowStatistics:
    """Sufficient statistics of regression rows kept in the dictionary's ALD coordinates.

    A row with ALD coefficients ``c`` (``K^{-1} k`` over the dictionary) has the features
    ``phi = K c``; for rows ``A`` (one ``c`` a row) with targets ``y``:

    :ivar C: ``A^T A``. :ivar d: ``A^T y``.
    :ivar G: ``Phi^T Phi = K C K``. :ivar b: ``Phi^T y = K d``.
    :ivar yy: ``y^T y``. :ivar n: the number (total weight) of rows. :ivar ysum: ``sum y``.
    :ivar e: ``A^T 1``, so that ``Phi^T 1 = K e``.
    """

    C: np.ndarray
    d: np.ndarray
    G: np.ndarray
    b: np.ndarray
    yy: float
    n: float
    ysum: float
    e: np.ndarray

    @classmethod
    def empty(cls):
        """No rows, over an empty dictionary."""
        return cls(np.zeros((0, 0)), np.zeros(0), np.zeros((0, 0)), np.zeros(0), 0.0, 0.0, 0.0,
                   np.zeros(0))

    @classmethod
    def from_rows(cls, A, y, K, weights=None):
        """The statistics of rows ``A`` ``(T, M)`` with targets ``y`` over the Gram matrix
        ``K`` ``(M, M)`` of the dictionary; ``weights`` ``(T,)``: each row's weight (``None``:
        1 each)."""
        P = A @ K
        if weights is None:
            return cls(A.T @ A, A.T @ y, P.T @ P, P.T @ y, float(y @ y), float(y.size),
                       float(y.sum()), A.sum(axis=0))
        w = np.asarray(weights, dtype=float)
        root = np.sqrt(w)[:, None]
        Aw, Pw, yw = A * root, P * root, y * root[:, 0]
        return cls(Aw.T @ Aw, Aw.T @ yw, Pw.T @ Pw, Pw.T @ yw, float(yw @ yw),
                   float(w.sum()), float(w @ y), w @ A)

    @property
    def size(self):
        """The number of dictionary entries the statistics cover."""
        return self.b.size

    def grow(self, K):
        """Extend to the entries of the dictionary of Gram matrix ``K`` beyond :attr:`size`.

        Old rows have no component along a new entry in ALD coordinates (``C`` is
        zero-padded); their features along it are ``k_new^T c_r``, so the new columns of
        ``G`` are ``K C_old K[:m, new]``.
        """
        M = K.shape[0]
        m = self.b.size
        if M <= m:
            return
        C = np.zeros((M, M))
        C[:m, :m] = self.C
        X = self.C @ K[:m, m:]  # (m, M - m)
        G = np.zeros((M, M))
        G[:m, :m] = self.G
        G[:, m:] = K[:, :m] @ X
        G[m:, :m] = G[:m, m:].T
        b = np.zeros(M)
        b[:m] = self.b
        b[m:] = K[m:, :m] @ self.d[:m] if self.d.size else 0.0
        self.C, self.G, self.b = C, G, b
        self.d = np.append(self.d, np.zeros(M - self.d.size))
        self.e = np.append(self.e, np.zeros(M - self.e.size))

    def commit(self, rows, steps, forget):
        """Add the statistics ``rows``, the old ones down-weighted by ``forget`` per step
        observed (``steps``: per step, so the refit schedule does not change it)."""
        self.scaled_add(forget ** steps, rows, 1.0)

    def add_row(self, a, y, K, weight=1.0):
        """Add one row ``a`` (ALD coordinates over ``K``'s entries, grown to them) with
        target ``y`` and ``weight``, in place."""
        self.grow(K)
        a = np.pad(np.asarray(a, dtype=float), (0, K.shape[0] - len(a)))
        phi = K @ a
        self.C = _add_outer(self.C, weight, a, a)
        self.G = _add_outer(self.G, weight, phi, phi)
        self.d = self.d + (weight * y) * a
        self.b = self.b + (weight * y) * phi
        self.e = self.e + weight * a
        self.yy += weight * y * y
        self.n += weight
        self.ysum += weight * y

    def scaled_add(self, scale, other, weight):
        """``scale`` times these statistics plus ``weight`` times ``other``'s (over the same
        entries), in place: the ``M x M`` arrays are rescaled where they lie, and a weight
        of 0 (a share that only ages) or 1 costs no temporary."""
        for name in ('C', 'd', 'G', 'b', 'e'):
            mine = getattr(self, name)
            if scale != 1.0:
                mine *= scale
            if weight == 1.0:
                mine += getattr(other, name)
            elif weight != 0.0:
                mine += weight * getattr(other, name)
        self.yy = scale * self.yy + weight * other.yy
        self.n = scale * self.n + weight * other.n
        self.ysum = scale * self.ysum + weight * other.ysum

    def plus(self, other):
        """The statistics of both sets of rows (over the same entries)."""
        return RowStatistics(self.C + other.C, self.d + other.d, self.G + other.G,
                             self.b + other.b, self.yy + other.yy, self.n + other.n,
                             self.ysum + other.ysum, self.e + other.e)

    def to_arrays(self, prefix):
        """The statistics as named arrays, for a model file."""
        return {prefix + 'C': self.C, prefix + 'd': self.d, prefix + 'G': self.G,
                prefix + 'b': self.b, prefix + 'e': self.e,
                prefix + 'moments': np.array([self.yy, self.n, self.ysum])}

    @classmethod
    def from_arrays(cls, arrays, prefix, max_size):
        """The statistics :meth:`to_arrays` wrote, over at most ``max_size`` entries."""
        # copies: the statistics are updated in place, never the caller's arrays
        C, d, G, b, e = (np.array(arrays[prefix + k], dtype=float) for k in 'CdGbe')
        yy, n, ysum = (float(v) for v in np.asarray(arrays[prefix + 'moments']).reshape(-1))
        M = d.size
        if (M > max_size or C.shape != (M, M) or G.shape != (M, M) or b.shape != (M,)
                or e.shape != (M,)):
            raise ValueError(f'model file: row statistics of inconsistent shapes (C {C.shape},'
                             f' d {d.shape}, G {G.shape}, b {b.shape}, e {e.shape}) for a '
                             f'dictionary of {max_size}')
        return cls(C, d, G, b, yy, n, ysum, e)

    def fit(self, rvm, extra=None):
        """Fit ``rvm`` (warm-started) to these rows, plus the rows ``extra`` if given
        (without keeping them)."""
        if extra is None:
            rvm.fit_gram(self.G, self.b, self.yy, self.n, self.ysum, warm_start=True)
        else:
            rvm.fit_gram(self.G + extra.G, self.b + extra.b, self.yy + extra.yy,
                         self.n + extra.n, self.ysum + extra.ysum, warm_start=True)


class EpisodeSums:
    """Running sums that give an episode's :class:`JointTargets` rows' statistics in
    ``O(M^2)`` per step instead of rebuilding ``T`` rows of ``M`` entries.

    Steps ``t = 0 .. L`` have ALD coefficients ``c_t``, features ``phi_t = K c_t`` and
    rewards ``r_t``; with ``g_t = gamma^{L-t}`` and the partial returns
    ``P_t = sum_{t<=j<L} gamma^{j-t} r_j``, sums over the steps before the latest, ``t < L``:
    ``S0 = sum c_t c_t^T``, ``F0 = sum phi_t phi_t^T``, ``s1 = sum g_t c_t``,
    ``f1 = sum g_t phi_t``, ``h = sum c_t``, ``u = sum P_t c_t``, ``v = sum P_t phi_t``,
    ``s2 = sum g_t^2``, ``q = sum g_t``, ``w = sum g_t P_t``, ``yy = sum P_t^2``,
    ``ysum = sum P_t``. The anchored rows ``c_t - g_t c_L`` with targets ``P_t`` then have
    ``C = S0 - s1 c_L^T - c_L s1^T + s2 c_L c_L^T`` (and ``G`` alike in ``phi``),
    ``d = u - w c_L``, ``e = h - q c_L``; a terminal episode's rows ``c_t`` with targets
    ``P_t + g_t r_L`` (its discounted returns ``G_t``) are the sums with the latest step
    folded in. Folding step ``L`` in when ``L + 1`` arrives: every ``g_t`` gains a factor
    ``gamma`` and every ``P_t`` the term ``g_t r_L``.

    When the dictionary grows, the old steps have no component along a new entry in ALD
    coordinates (the ``c``-sums are zero-padded) and features ``K[new, :m] c_t`` along it,
    so the new rows of the ``phi``-sums follow from the ``c``-sums, as in
    :meth:`RowStatistics.grow`.

    :param gamma: discount factor.
    """

    def __init__(self, gamma):
        self.gamma = gamma
        self.S0, self.F0 = np.zeros((0, 0)), np.zeros((0, 0))
        self.s1 = self.f1 = self.h = self.fh = self.u = self.v = np.zeros(0)
        self.s2 = self.q = self.w = self.yy = self.ysum = self.n = 0.0
        self.c = self.phi = None  # the latest step's c_L and phi_L
        self.r = 0.0  # its reward

    @property
    def size(self):
        """The number of dictionary entries the sums cover."""
        return self.s1.size

    def push(self, c, r, K):
        """Take the next step: ALD coefficients ``c`` over the dictionary of Gram matrix
        ``K`` (``c.size`` entries, at least :attr:`size`), reward ``r``."""
        if self.c is not None:
            self._fold()
        self._grow(K)
        self.c = np.asarray(c, dtype=float)
        self.phi = K @ self.c
        self.r = float(r)

    def follow(self, K):
        """Grow to the dictionary of Gram matrix ``K`` without a new step (entries another
        episode added): the latest step, too, has no component along them in ALD
        coordinates, and its features along them are ``K[new, :m] c_L``."""
        self._grow(K)
        if self.c is not None and self.c.size < K.shape[0]:
            self.c = np.concatenate([self.c, np.zeros(K.shape[0] - self.c.size)])
            self.phi = K @ self.c

    def _fold(self):
        """Fold the latest step into the sums over the steps before it."""
        g, c, phi, r = self.gamma, self.c, self.phi, self.r
        self.yy += r * (2.0 * self.w + r * (self.s2 + 1.0))
        self.ysum += r * (self.q + 1.0)
        self.u = self.u + r * (self.s1 + c)
        self.v = self.v + r * (self.f1 + phi)
        self.w = g * (self.w + r * (self.s2 + 1.0))
        self.S0 = _add_outer(self.S0, 1.0, c, c)
        self.F0 = _add_outer(self.F0, 1.0, phi, phi)
        self.h = self.h + c
        self.fh = self.fh + phi
        self.s1 = g * (self.s1 + c)
        self.f1 = g * (self.f1 + phi)
        self.s2 = g * g * (self.s2 + 1.0)
        self.q = g * (self.q + 1.0)
        self.n += 1.0

    def _grow(self, K):
        M, m = K.shape[0], self.size
        if M <= m:
            return
        Kn = K[m:, :m]  # (M - m, m): the new entries against the old
        S0 = np.zeros((M, M))
        S0[:m, :m] = self.S0
        F0 = np.zeros((M, M))
        F0[:m, :m] = self.F0
        F0[:, m:] = K[:, :m] @ (self.S0 @ K[:m, m:])
        F0[m:, :m] = F0[:m, m:].T
        self.S0, self.F0 = S0, F0
        for c_name, f_name in (('s1', 'f1'), ('h', 'fh'), ('u', 'v')):
            cs = getattr(self, c_name)
            setattr(self, f_name, np.concatenate([getattr(self, f_name), Kn @ cs]))
            setattr(self, c_name, np.concatenate([cs, np.zeros(M - m)]))

    def _gram(self, S, s, x, terminal):
        """``sum_rows a a^T`` from ``S = sum x_t x_t^T`` and ``s = sum g_t x_t`` (``x`` the
        latest step's), added to ``S`` in place (pass a copy): rows ``x_t`` (terminal) or
        ``x_t - g_t x`` for ``t < L``, i.e. ``S - z x^T - x z^T`` with
        ``z = s - s2 x / 2``."""
        if terminal:
            return _add_outer(S, 1.0, x, x)
        z = s - (0.5 * self.s2) * x
        return _add_outer(_add_outer(S, -1.0, z, x), -1.0, x, z)

    def _moments(self, terminal):
        """``(yy, n, ysum)`` of the rows' targets."""
        if terminal:
            r = self.r
            return (self.yy + r * (2.0 * self.w + r * (self.s2 + 1.0)), self.n + 1.0,
                    self.ysum + r * (self.q + 1.0))
        return self.yy, self.n, self.ysum

    def statistics(self, terminal, gptd_noise=False):
        """The :class:`RowStatistics` of the episode's rows: ``c_t`` with the discounted
        returns when ``terminal``, else anchored at the latest step (whitened for GPTD's
        noise with ``gptd_noise``, see :func:`whiten`)."""
        c, phi, r = self.c, self.phi, self.r
        if c is None:
            return RowStatistics.empty()
        C = self._gram(self.S0.copy(), self.s1, c, terminal)
        G = self._gram(self.F0.copy(), self.f1, phi, terminal)
        if terminal:
            d, b, e = self.u + r * (self.s1 + c), self.v + r * (self.f1 + phi), self.h + c
        else:
            d, b, e = self.u - self.w * c, self.v - self.w * phi, self.h - self.q * c
        yy, n, ysum = self._moments(terminal)
        if gptd_noise and not terminal and self.s2 > 0:
            # rows A with A^T g = s1 - s2 c_L, targets with g^T y = w (see whiten)
            zc, zf = self.s1 - self.s2 * c, self.f1 - self.s2 * phi
            rho, kappa = 1.0 / (1.0 + self.s2), _whitening_kappa(self.s2)
            C = _add_outer(C, -rho, zc, zc)
            G = _add_outer(G, -rho, zf, zf)
            d, b = d - (rho * self.w) * zc, b - (rho * self.w) * zf
            e = e - (kappa * self.q) * zc
            yy, ysum = yy - rho * self.w ** 2, ysum - kappa * self.q * self.w
        return RowStatistics(C, d, G, b, yy, n, ysum, e)

    def fit_terms(self, terminal, base, gptd_noise=False):
        """What :meth:`FastRVM.fit_gram` takes, ``(G, b, yy, n, ysum)``, for the rows of
        ``base`` (:class:`RowStatistics` over the same entries) plus the episode's rows;
        ``O(M^2)``, without the ALD-coordinate statistics a commit needs."""
        c, phi, r = self.c, self.phi, self.r
        if c is None:
            return base.G, base.b, base.yy, base.n, base.ysum
        G = self._gram(base.G + self.F0, self.f1, phi, terminal)
        if terminal:
            b = base.b + self.v + r * (self.f1 + phi)
        else:
            b = base.b + self.v - self.w * phi
        yy, n, ysum = self._moments(terminal)
        if gptd_noise and not terminal and self.s2 > 0:
            zf = self.f1 - self.s2 * phi
            rho = 1.0 / (1.0 + self.s2)
            G = _add_outer(G, -rho, zf, zf)
            b = b - (rho * self.w) * zf
            yy, ysum = yy - rho * self.w ** 2, ysum - _whitening_kappa(self.s2) * self.q * self.w
        return G, b, base.yy + yy, base.n + n, base.ysum + ysum


def _whitening_kappa(s2):
    """``kappa`` with ``(I - kappa g g^T)^2 = (I + g g^T)^{-1}`` for ``|g|^2 = s2 > 0``."""
    return (1.0 - 1.0 / np.sqrt(1.0 + s2)) / s2


def whiten(A, y, g):
    """Rows ``A`` and targets ``y`` of an episode anchored at its last pair, whitened for
    GPTD's noise model: the values carry white noise ``eps_t``, so row ``t``'s residual is
    ``eps_t - g_t eps_L`` with ``g_t = gamma^{L-t}``, of covariance ``I + g g^T`` (times
    the noise variance). Returns ``(W A, W y)`` with ``W = I - kappa g g^T``,
    ``W^T W = (I + g g^T)^{-1}`` (Sherman-Morrison), so that white noise on the whitened
    rows is that model."""
    s2 = float(g @ g)
    if s2 == 0.0:
        return A, y
    kappa = _whitening_kappa(s2)
    return A - kappa * np.outer(g, g @ A), y - kappa * g * (g @ y)


def _add_outer(A, alpha, x, y):
    """``A + alpha x y^T``, in place when ``A`` is C-contiguous (BLAS ``dger``)."""
    return dger(alpha, y, x, a=A.T, overwrite_a=True).T


@dataclass
class Segment:
    """One dictionary entry's equation (Eq. 12): the partial discounted return from it to
    the next entry (Eq. 10) over ``steps`` steps."""

    entry: int
    partial_return: float = 0.0
    steps: int = 0


@dataclass
class Episode:
    """What every target kind keeps of the episode in progress.

    :ivar last_state: the latest transition's next state (``None`` before the first).
    :ivar last_allowed: its action mask (1 = allowed).
    :ivar terminal: the latest transition ended in a terminal state.
    :ivar last_action: the latest transition's action.
    :ivar next_action: the action chosen at ``last_state`` (``None``: none, the episode
        was cut off there).
    """

    last_state: np.ndarray | None = None
    last_action: int | None = None
    next_action: int | None = None
    last_allowed: np.ndarray | None = None
    terminal: bool = False
    #: the episode's standard normal draws, one per dictionary entry (``posterior_sample``)
    sample_z: np.ndarray | None = None
    sample_rng: np.random.Generator | None = None
    #: its start order among the training episodes (``explore_share``'s turns)
    index: int = 0


@dataclass
class RowEpisode(Episode):
    """The episode's visited pairs not yet committed as rows (``lambda`` and ``joint``).

    :ivar states: the visited states, one per step.
    :ivar rewards: the rewards, one per step.
    :ivar coefs: each step's ALD coefficients over the dictionary of its time.
    :ivar allowed: each step's action mask of its next state.
    """

    states: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    coefs: list = field(default_factory=list)
    allowed: list = field(default_factory=list)

    @property
    def steps(self):
        """Steps held as rows."""
        return len(self.rewards)

    def coef_matrix(self, size):
        """The ALD coefficients as rows ``(steps, size)``, zero-padded to ``size`` entries."""
        coef = np.zeros((len(self.coefs), size))
        for t, c in enumerate(self.coefs):
            coef[t, :c.size] = c
        return coef

    def clear_rows(self):
        """Forget the rows held (committed elsewhere); the latest state stays."""
        self.states, self.rewards, self.coefs, self.allowed = [], [], [], []


@dataclass
class JointEpisode(RowEpisode):
    """:class:`RowEpisode` with the running sums of its rows (``joint``).

    :ivar sums: the :class:`EpisodeSums` of the steps so far (``None``: rows rebuilt).
    """

    sums: EpisodeSums | None = None
    td: RowStatistics | None = None
    td_prev: np.ndarray | None = None
    #: steps since the last refit within the episode (a cut does not reset it)
    since_refit: int = 0
    #: the latest step cut the rows
    cut_now: bool = False


@dataclass
class PaperEpisode(Episode):
    """The equations of the dictionary entries this episode added (``paper``)."""

    segments: list = field(default_factory=list)


class Targets:
    """What the RVM of an :class:`RVMTD` is fitted to: one subclass per target kind.

    A target kind turns the episode's transitions into regression data, keeps what it has
    learned from past episodes and refits the model's RVM on it; the model holds the
    dictionary, the RVM and the values.

    :cvar name: the kind, as ``RVMTD``'s ``targets`` option spells it.
    :cvar optimistic: pairs the dictionary cannot represent are valued at the optimistic
        bound (when the model has one).
    :cvar rvm_max_iter: the default cap on fast-RVM iterations per refit.
    """

    name = ''
    optimistic = True
    rvm_max_iter = 50

    def begin(self):
        """A fresh record of an episode."""
        raise NotImplementedError

    def step(self, model, ep, s, r, added, idx, coef):
        """Take one transition from ``s`` with reward ``r`` (``ep.last_*`` and
        ``ep.terminal`` already describe where it went); ``added``, ``idx``, ``coef``: the
        dictionary's answer for the pair (was it added, where, its ALD coefficients)."""
        raise NotImplementedError

    def end(self, model, ep):
        """Close the episode's equations and refit."""
        raise NotImplementedError

    def get_arrays(self):
        """What the strategy has learned, as named arrays (none before it has)."""
        raise NotImplementedError

    def set_arrays(self, arrays, size):
        """Take back what :meth:`get_arrays` gave, for a dictionary of ``size`` entries."""
        raise NotImplementedError


class RowTargets(Targets):
    """Every visited pair becomes a regression row, kept as :class:`RowStatistics`.

    :param gamma: discount factor. :param forget: weight kept by older rows per step.
    :param refit_every: steps between refits within an episode, 0 for none.
    :ivar stats_: the committed rows' statistics, from the first refit on.
    """

    def __init__(self, gamma, forget, refit_every):
        self.gamma = gamma
        self.forget = forget
        self.refit_every = refit_every

    def begin(self):
        return RowEpisode()

    def statistics(self, K):
        """The committed statistics (none yet: empty), grown to the dictionary ``K``."""
        self._flush(K)
        if not hasattr(self, 'stats_'):
            self.stats_ = RowStatistics.empty()
        self.stats_.grow(K)
        return self.stats_

    def _flush(self, K):
        """Commit what waits to be committed (over the dictionary ``K``); nothing here."""

    def get_arrays(self):
        return self.stats_.to_arrays('rows_') if hasattr(self, 'stats_') else {}

    def set_arrays(self, arrays, size):
        if 'rows_d' in arrays:
            self.stats_ = RowStatistics.from_arrays(arrays, 'rows_', size)

    def step(self, model, ep, s, r, added, idx, coef):
        if added:
            coef = np.zeros(len(model.dictionary))
            coef[idx] = 1.0
        ep.states.append(s)
        ep.rewards.append(r)
        ep.coefs.append(coef)
        ep.allowed.append(ep.last_allowed)
        self._observe(model, ep, coef, r)
        if self.refit_every and not ep.terminal and self._refit_due(ep):
            self._refit_within(model, ep)

    def _observe(self, model, ep, coef, r):
        """Take the step just recorded into whatever the target kind keeps incrementally."""

    def end(self, model, ep):
        if ep.rewards:
            self._refit_at_end(model, ep)

    def _discounted_returns(self, R):
        G = np.empty(R.size)
        g = 0.0
        for t in range(R.size - 1, -1, -1):
            g = R[t] + self.gamma * g
            G[t] = g
        return G


class LambdaTargets(RowTargets):
    """Rows of bootstrapped lambda-returns
    ``G_t = r_t + gamma ((1 - lambda) max_a Q(s_{t+1}, a) + lambda G_{t+1})``, computed
    with the model of before; a cut-off episode bootstraps its last step fully. Every
    ``refit_every`` steps the rows so far are committed and the RVM refitted.

    :param lam: lambda. :param prior_mean: ``'zero'`` or ``'mean'`` (fit the targets minus
        their running mean, the model's ``offset_``).
    """

    name = 'lambda'

    def __init__(self, gamma, forget, refit_every, lam, prior_mean):
        super().__init__(gamma, forget, refit_every)
        self.lam = lam
        self.prior_mean = prior_mean

    def _refit_due(self, ep):
        return ep.steps >= self.refit_every

    def _refit_within(self, model, ep):
        self._commit(model, ep)
        self._refit(model)
        ep.clear_rows()

    def _refit_at_end(self, model, ep):
        self._commit(model, ep)
        self._refit(model)

    def lambda_returns(self, model, ep):
        """The targets of the episode's rows, bootstrapped from ``model`` as it is."""
        R = np.asarray(ep.rewards)
        T = R.size
        S = np.asarray(ep.states)
        V_next = np.zeros(T)
        if T > 1:
            allowed = np.asarray(ep.allowed[:-1])  # masks of S[1:]
            V_next[:-1] = np.where(allowed, model.values_batch(S[1:]), -np.inf).max(1)
        V_next = model.cap(V_next)
        V_next[-1] = model.bootstrap(ep)
        # lambda-return, backwards; the last step bootstraps fully.
        targets = np.empty(T)
        g = V_next[-1]
        for t in range(T - 1, -1, -1):
            boot = V_next[t] if t == T - 1 else (1 - self.lam) * V_next[t] + self.lam * g
            g = R[t] + self.gamma * boot
            targets[t] = g
        return targets

    def _commit(self, model, ep):
        targets = self.lambda_returns(model, ep)
        K = model.dictionary.K_
        stats = self.statistics(K)
        stats.commit(RowStatistics.from_rows(ep.coef_matrix(len(model.dictionary)), targets,
                                             K), ep.steps, self.forget)

    def _refit(self, model):
        st = self.stats_
        if self.prior_mean == 'mean' and st.n > 0:
            # fit t - m: Phi^T (t - m 1) = b - m K e; (t - m)^T (t - m) = tt - 2 m sum t + m^2 n
            m = st.ysum / st.n
            K = model.dictionary.K_
            model.rvm.fit_gram(st.G, st.b - m * (K @ st.e), st.yy - 2 * m * st.ysum + m * m * st.n,
                               st.n, 0.0, warm_start=True)
            model._publish_model(float(m))
        else:
            st.fit(model.rvm)
            model._publish_model(model.offset)


class JointTargets(RowTargets):
    """Rows of partial returns to the episode's last pair, whose value is fitted jointly.

    Terminal: row ``c_t``, target ``G_t`` (the observed discounted return). Otherwise,
    anchored at the last pair ``L``: row ``c_t - gamma^{L-t} c_L``, target
    ``G_t - gamma^{L-t} G_L`` (the partial return from ``t`` to ``L``), for ``t < L``.
    Within an episode the rows so far are fitted every ``refit_every`` steps without being
    committed; they are committed at its end.

    :param cut_value: ``None``, or the optimistic bound at which the rows so far end when
        a step leads to a state with an allowed action the dictionary cannot represent
        (``optimistic_cut``): they are committed then as a terminal episode whose last
        reward is followed by ``cut_value``, and the episode's rows start anew.
    """

    name = 'joint'
    #: keep the episode's rows as :class:`EpisodeSums` (``O(M^2)`` a step) when it is
    #: refitted within (``refit_every`` > 0); ``False`` rebuilds them at every refit
    #: (``O(T M^2)``), the reference the sums are tested against
    incremental = True
    #: keep a cut's rows as they are until the statistics are next read (a fit, a commit,
    #: a save) and commit every cut since in one product then, instead of an ``O(M^2)``
    #: update of the statistics at each cut; ``False`` commits each cut at once (the
    #: reference the deferred commit is tested against)
    defer_cuts = True

    def __init__(self, gamma, forget, refit_every, cut_value=None, td_weight=0.0,
                 cut_refit=False, anchored_noise='white', cut_forget=None, goal_forget=None):
        super().__init__(gamma, forget, refit_every)
        #: the cuts not yet committed, in order: (rows in ALD coordinates, targets, steps),
        #: and the dictionary they are over
        self._pending, self._pending_dictionary = [], None
        self.cut_value = cut_value
        self.cut_forget = cut_forget
        self.goal_forget = goal_forget
        self.td_weight = td_weight
        self.cut_refit = cut_refit
        #: the anchored rows with GPTD's correlated noise (whitened), see :func:`whiten`
        self.gptd_noise = anchored_noise == 'gptd'

    def begin(self):
        return JointEpisode(sums=self._new_sums(),
                            td=RowStatistics.empty() if self.td_weight else None)

    def _observe_td(self, model, ep, coef, r):
        """The TD row of the previous step, ``c_{t-1} - gamma c_t`` with its reward, and,
        at a terminal step, ``c_t`` with ``r_t``."""
        K = model.dictionary.K_
        ep.td.grow(K)
        if ep.td_prev is not None:
            prev_c, prev_r = ep.td_prev
            a = np.pad(prev_c, (0, K.shape[0] - prev_c.size)) - self.gamma * np.pad(
                coef, (0, K.shape[0] - coef.size))
            ep.td.add_row(a, prev_r, K, self.td_weight)
        ep.td_prev = (np.asarray(coef, dtype=float), float(r))
        if ep.terminal:
            ep.td.add_row(coef, r, K, self.td_weight)

    def _new_sums(self):
        # the sums serve the fits within an episode; without those (refit_every=0) the
        # rows are built once, where the episode or a cut is committed
        return EpisodeSums(self.gamma) if self.incremental and self.refit_every else None

    def _observe(self, model, ep, coef, r):
        ep.since_refit += 1
        if ep.sums is not None:
            ep.sums.push(coef, r, model.dictionary.K_)
        if ep.td is not None:
            self._observe_td(model, ep, coef, r)
        ep.cut_now = (self.cut_value is not None and not ep.terminal and model.exploring
                      and bool(model.novel(ep.last_state[None], model.cut_novelty)[0]
                               [ep.last_allowed].any()))
        if ep.cut_now:
            self._cut(model, ep)

    def _cut(self, model, ep):
        """Commit the rows so far as ending at the optimistic bound, and start anew."""
        tail = self.gamma * self.cut_value
        K = model.dictionary.K_
        if self.defer_cuts and ep.td is None:
            A, y = self.rows(ep, K.shape[0], tail=tail)
            self._pending.append((A, y, ep.steps))
            self._pending_dictionary = model.dictionary
        else:
            if self._has_sums(model, ep):
                ep.sums.r += tail
                rows = ep.sums.statistics(terminal=True)
            else:
                rows = RowStatistics.from_rows(*self.rows(ep, K.shape[0], tail=tail), K)
            self._commit(K, self._with_td(model, ep, rows), ep.steps, cut=True)
        ep.clear_rows()
        ep.sums = self._new_sums()

    def _with_td(self, model, ep, rows, keep=False):
        """``rows`` plus the episode's TD rows not yet committed (forgotten unless
        ``keep``)."""
        if ep.td is None:
            return rows
        ep.td.grow(model.dictionary.K_)
        rows.grow(model.dictionary.K_)
        out = rows.plus(ep.td)
        if not keep:
            ep.td = RowStatistics.empty()
        return out

    def end(self, model, ep):
        if self.gptd_noise and not ep.terminal and ep.rewards and ep.last_state is not None:
            self._close_at_next_pair(model, ep)
        # since_refit: rows a cut committed since the last fit
        if ep.rewards or ep.since_refit or (ep.td is not None and ep.td.n):
            self._refit_at_end(model, ep)

    def _refit_due(self, ep):
        return ep.since_refit >= self.refit_every or (self.cut_refit and ep.cut_now)

    def _commit(self, K, rows, steps, cut=False, goal=False):
        """Commit ``rows`` after ``steps`` steps (a cut's when ``cut``, a terminal
        episode's when ``goal``): the committed rows age by ``forget`` per step, the cut
        rows among them by ``cut_forget``, the terminal episodes' by ``goal_forget``."""
        stats = self.statistics(K)
        shares = [(name, factor, kind) for name, factor, kind in (
            ('cut', self.cut_forget, cut), ('goal', self.goal_forget, goal))
            if factor is not None]
        if not shares:
            stats.commit(rows, steps, self.forget)
            return
        rows.grow(K)
        f_all = self.forget ** steps
        stats.scaled_add(f_all, rows, 1.0)
        for name, factor, _ in shares:  # each share's old rows age by its own factor
            stats.scaled_add(1.0, self.share_statistics(name, K), factor ** steps - f_all)
        for name, factor, kind in shares:
            self.share_statistics(name, K).scaled_add(factor ** steps, rows,
                                                      1.0 if kind else 0.0)

    @property
    def stats_(self):
        """The committed rows' statistics (the cuts waiting committed first)."""
        if self._pending:
            self._flush(self._pending_dictionary.K_)
        try:
            return self.__dict__['_stats']
        except KeyError:
            raise AttributeError('stats_') from None

    @stats_.setter
    def stats_(self, value):
        self.__dict__['_stats'] = value

    def _flush(self, K):
        """Commit the cuts that wait as one: a commit of rows over ``N`` steps ages what was
        committed before by ``forget^N`` (each share by its own factor), so the cuts in
        order, of ``T_i`` steps each, are the commit of all their rows over ``N = sum T_i``
        steps with cut ``i``'s rows weighted by the cut rows' factor (``cut_forget``, else
        ``forget``) to the power of the steps after it, ``sum_{j > i} T_j``."""
        if not self._pending:
            return
        pending, self._pending = self._pending, []
        factor = self.forget if self.cut_forget is None else self.cut_forget
        M = K.shape[0]
        A = np.zeros((sum(len(y) for _, y, _ in pending), M))
        y, w = np.empty(len(A)), np.empty(len(A))
        at, later = len(A), 0
        for rows, targets, steps in reversed(pending):
            at -= len(targets)
            A[at:at + len(targets), :rows.shape[1]] = rows
            y[at:at + len(targets)] = targets
            w[at:at + len(targets)] = factor ** later
            later += steps
        self._commit(K, RowStatistics.from_rows(A, y, K, w), later, cut=True)

    def share_statistics(self, name, K):
        """The share of the committed statistics of the cut rows (``'cut'``, with
        ``cut_forget``) or of the terminal episodes' rows (``'goal'``, with
        ``goal_forget``), grown to the dictionary ``K``."""
        self._flush(K)
        attr = f'{name}_stats_'
        if not hasattr(self, attr):
            setattr(self, attr, RowStatistics.empty())
        share = getattr(self, attr)
        share.grow(K)
        return share

    _SHARES = (('cut_stats_', 'cutrows_'), ('goal_stats_', 'goalrows_'))

    def get_arrays(self):
        out = super().get_arrays()  # the cuts waiting committed (stats_)
        for attr, prefix in self._SHARES:
            if hasattr(self, attr):
                out.update(getattr(self, attr).to_arrays(prefix))
        return out

    def set_arrays(self, arrays, size):
        self._pending = []  # the file's statistics replace whatever was learned here
        super().set_arrays(arrays, size)
        for attr, prefix in self._SHARES:
            if prefix + 'd' in arrays:
                setattr(self, attr, RowStatistics.from_arrays(arrays, prefix, size))

    def _close_at_next_pair(self, model, ep):
        """Anchor a cut-off episode's rows at its next pair, as GPTD closes its last reward:
        the state it was cut off in with the action chosen there, or the greedy allowed one,
        a step whose own reward no row uses."""
        a = ep.next_action
        if a is None:
            q = np.where(ep.last_allowed, model.latest_values(ep.last_state[None])[0], -np.inf)
            a = int(np.argmax(q))
        added, idx, _, coef, _ = model.dictionary.observe(ep.last_state, a)
        if added:
            coef = np.zeros(len(model.dictionary))
            coef[idx] = 1.0
        ep.states.append(ep.last_state)
        ep.rewards.append(0.0)
        ep.coefs.append(coef)
        ep.allowed.append(ep.last_allowed)
        if ep.sums is not None:
            ep.sums.push(coef, 0.0, model.dictionary.K_)

    def _refit_within(self, model, ep):
        ep.since_refit = 0
        self._fit(model, ep, commit=False)

    def _refit_at_end(self, model, ep):
        self._fit(model, ep, commit=True)

    def rows(self, ep, size, tail=None):
        """The episode's rows in ALD coordinates ``(T', size)`` and their targets; with
        ``tail``, the rows of a terminal episode whose last reward is followed by ``tail``
        (a cut)."""
        R = np.asarray(ep.rewards, dtype=float)
        T = R.size
        coef = ep.coef_matrix(size)
        if tail is not None:
            R = R.copy()
            R[-1] += tail
        G = self._discounted_returns(R)
        if ep.terminal or tail is not None:
            return coef, G
        disc = self.gamma ** np.arange(T - 1, 0, -1)  # gamma^{L-t}, t = 0 .. L-1
        A, y = coef[:-1] - disc[:, None] * coef[-1], G[:-1] - disc * G[-1]
        return whiten(A, y, disc) if self.gptd_noise else (A, y)

    def episode_statistics(self, model, ep):
        """The statistics of the episode's rows over the model's dictionary: from the
        episode's running sums, or rebuilt from its rows when it has none over the
        dictionary (:attr:`incremental` off)."""
        if self._has_sums(model, ep):
            return ep.sums.statistics(ep.terminal, self.gptd_noise)
        K = model.dictionary.K_
        return RowStatistics.from_rows(*self.rows(ep, K.shape[0]), K)

    @staticmethod
    def _has_sums(model, ep):
        return ep.sums is not None and ep.sums.size == len(model.dictionary)

    def _fit(self, model, ep, commit):
        """Fit the committed statistics plus this episode's rows (and those of the other
        episodes in progress, other robots' on the same learner); keep this episode's when
        ``commit``."""
        stats = self.statistics(model.dictionary.K_)
        others = self._open_statistics(model, model.other_episodes(ep))
        if not ep.steps:  # none since a cut committed them, but TD rows may be pending
            extra = None
            if ep.td is not None and ep.td.n:
                extra = self._with_td(model, ep, RowStatistics.empty(), keep=not commit)
                if commit:
                    self._commit(model.dictionary.K_, extra, 0)
                    extra = None
            if others is not None:
                if extra is None:
                    extra = others
                else:
                    extra.commit(others, 0, 1.0)
            stats.fit(model.rvm, extra=extra)
        elif commit:
            self._commit(model.dictionary.K_, self._with_td(
                model, ep, self.episode_statistics(model, ep)), ep.steps, goal=ep.terminal)
            stats.fit(model.rvm, extra=others)
        elif others is not None:
            extra = self._with_td(model, ep, self.episode_statistics(model, ep), keep=True)
            extra.commit(others, 0, 1.0)
            stats.fit(model.rvm, extra=extra)
        elif self._has_sums(model, ep) and ep.td is None:
            model.rvm.fit_gram(*ep.sums.fit_terms(ep.terminal, stats, self.gptd_noise),
                               warm_start=True)
        else:
            stats.fit(model.rvm, extra=self._with_td(model, ep, self.episode_statistics(
                model, ep), keep=True))
        model._publish_model()

    def _open_statistics(self, model, episodes):
        """The rows of the episodes in progress ``episodes`` (anchored at each one's latest
        pair, as within an episode), summed over the dictionary; ``None`` for none with
        rows."""
        total = None
        K = model.dictionary.K_
        for e in episodes:
            if not e.rewards:
                continue
            if e.sums is not None:
                e.sums.follow(K)  # entries added since its last step
            st = self.episode_statistics(model, e)
            if total is None:
                total = st
            else:
                total.commit(st, 0, 1.0)
        return total


class PaperTargets(Targets):
    """The paper's equations: one row per dictionary entry (Eq. 12), solved per episode.

    At the end of an episode the entries it added get the targets ``y = H^{-1} R`` of the
    banded system of Eq. 14 and 30 (``H`` upper bidiagonal, ``R`` the partial returns);
    a cut-off episode closes its last row by bootstrapping. The RVM is refitted on every
    entry with a target, ``y = K w`` (Eq. 17).

    :param gamma: discount factor.
    :ivar y_: one target per dictionary entry (NaN for those of no closed episode), from
        the first episode's end on.
    """

    name = 'paper'
    optimistic = False
    rvm_max_iter = 1000

    def __init__(self, gamma):
        self.gamma = gamma

    def begin(self):
        return PaperEpisode()

    def step(self, model, ep, s, r, added, idx, coef):
        if added:
            ep.segments.append(Segment(idx))
        if ep.segments:
            seg = ep.segments[-1]
            seg.partial_return += self.gamma ** seg.steps * r  # Eq. 10
            seg.steps += 1

    def end(self, model, ep):
        if not ep.segments:
            return
        self._close(model, ep)
        have = np.isfinite(self.y_)
        model.rvm.fit(model.dictionary.K_[have], self.y_[have], warm_start=True)
        model._publish_model()

    def solve(self, model, ep):
        """The targets of the episode's segments: ``H^{-1} R``."""
        segs = ep.segments
        n = len(segs)
        R = np.array([sg.partial_return for sg in segs])
        disc = np.array([self.gamma ** sg.steps for sg in segs])
        # The last row: terminal -> (0 ... 0 1) (Eq. 30); cut off -> bootstrapped tail.
        R[-1] += disc[-1] * model.bootstrap(ep)
        # Upper bidiagonal H: diagonal 1, superdiagonal -gamma^{k_i} (Eq. 14, 30).
        ab = np.zeros((2, n))
        ab[0, 1:] = -disc[:-1]
        ab[1, :] = 1.0
        return solve_banded((0, 1), ab, R)

    def get_arrays(self):
        return {'paper_y': self.y_} if hasattr(self, 'y_') else {}

    def set_arrays(self, arrays, size):
        if 'paper_y' in arrays:
            y = np.asarray(arrays['paper_y'], dtype=float)
            if y.ndim != 1 or y.size > size:
                raise ValueError(f'model file: {y.size} paper targets for a dictionary of '
                                 f'{size}')
            self.y_ = y

    def _close(self, model, ep):
        y = self.solve(model, ep)
        old = getattr(self, 'y_', np.zeros(0))
        self.y_ = np.full(len(model.dictionary), np.nan)
        self.y_[:old.size] = old
        for sg, yi in zip(ep.segments, y):
            self.y_[sg.entry] = yi


class KBRLTargets(Targets):
    """Rows of kernel-based RL values: every visited pair ``(s_j, a_j)`` with the target
    ``Q_KBRL(s_j, a_j)``, the fixed point of a kernel-averaging Bellman operator over all the
    stored transitions (:class:`~rvmtd_core.kbrl.KBRLValues`), recomputed from every
    transition at each refit (warm-started), so no target carries the RVM's own fit errors
    and none need forgetting (the max over actions makes them off-policy). The RVM is
    fitted to them over the dictionary's features; unknown pairs of the value iteration
    take the optimistic bound (R-max) or are left out of the max (``kbrl_unknown``).
    Refits at episode ends and every ``max(refit_every, MIN_REFIT_STEPS)`` steps within.

    :ivar store_: the transitions (from the first step on). :ivar values_: the last
        :class:`~rvmtd_core.kbrl.KBRLValues`.
    """

    name = 'kbrl'
    #: fewest steps between refits within an episode (a value iteration over every
    #: transition is too dear for every step)
    MIN_REFIT_STEPS = 25
    #: cap on value-iteration sweeps per refit: warm-started, the iteration carries on
    #: from one refit to the next
    MAX_SWEEPS = 300

    def __init__(self, config):
        self.config = config

    def begin(self):
        return RowEpisode()

    def _store(self, model):
        if not hasattr(self, 'store_'):
            self.store_ = TransitionStore(model.n_dims, model.n_actions)
        return self.store_

    def step(self, model, ep, s, r, added, idx, coef):
        self._store(model).add(s, ep.last_action, r, ep.last_state, ep.terminal,
                               ep.last_allowed)
        ep.rewards.append(r)
        every = max(self.config.refit_every, self.MIN_REFIT_STEPS)
        if self.config.refit_every and not ep.terminal and ep.steps % every == 0:
            self._refit(model)

    def end(self, model, ep):
        if ep.rewards:
            self._refit(model)

    def _refit(self, model):
        c = self.config
        old = getattr(self, 'values_', None)
        self.values_ = KBRLValues(self.store_, c.gamma,
                                  relative_variance(model.kernel, c.kbrl_variance),
                                  c.kbrl_min_mass, optimistic=c.optimistic_value,
                                  unknown=c.kbrl_unknown,
                                  V0=None if old is None else old.V_, tol=1e-3,
                                  max_iter=self.MAX_SWEEPS)
        y = self.values_.q_stored()
        D = model.dictionary
        Phi = model.kernel(self.values_.S, self.values_.A, D.states_, D.actions_)
        model.rvm.fit_gram(Phi.T @ Phi, Phi.T @ y, float(y @ y), float(y.size),
                           float(y.sum()), warm_start=True)
        model._publish_model()

    def get_arrays(self):
        return self.store_.to_arrays('kbrl_') if hasattr(self, 'store_') else {}

    def set_arrays(self, arrays, size):
        if 'kbrl_A' in arrays:
            self.store_ = TransitionStore(np.asarray(arrays['kbrl_S']).shape[1],
                                          np.asarray(arrays['kbrl_M']).shape[1])
            self.store_.set_arrays(arrays, 'kbrl_')


def make_targets(config):
    """The strategy of ``config``'s target kind."""
    if config.targets == 'kbrl':
        return KBRLTargets(config)
    if config.targets == 'paper':
        return PaperTargets(config.gamma)
    if config.targets == 'joint':
        return JointTargets(config.gamma, config.forget, config.refit_every,
                            config.optimistic_value if config.optimistic_cut else None,
                            config.td_weight, config.cut_refit, config.anchored_noise,
                            config.cut_forget, config.goal_forget)
    return LambdaTargets(config.gamma, config.forget, config.refit_every, config.lam,
                         config.prior_mean)


def _share_turn(k, share):
    """Whether episode ``k`` is one of a ``share`` of the episodes spread evenly over
    them (``floor((k + 1) * share) > floor(k * share)``; never for a share of 0)."""
    return share > 0 and np.floor((k + 1) * share) > np.floor(k * share)


class RVMTD(Learner):
    """Sparse Bayesian TD learner of ``Q(s, a)``.

    :param kernel: a :class:`~rvmtd_core.kernels.StateActionKernel`.
    :param config: an :class:`RVMTDConfig`; default its defaults.
    :param options: fields of the configuration to change, by name:
        ``RVMTD(kernel, nu=0.01, targets='joint')``.
    :ivar strategy: the :class:`Targets` of the configuration's target kind.
    :ivar rv_states_, rv_actions_, rv_weights_, offset_: the fitted model (its relevance
        vectors and prior mean), from the first fit on.
    """

    def __init__(self, kernel, config=None, **options):
        config = build_config(RVMTDConfig, config, options)
        super().__init__(kernel, config.gamma)
        self.config = config
        self.method = config.method
        self.dictionary = ALDDictionary(kernel, config.nu, config.max_dictionary)
        self.strategy = make_targets(config)
        self.rvm_max_iter = (self.strategy.rvm_max_iter if config.rvm_max_iter is None
                             else config.rvm_max_iter)
        rvm_options = {'max_iter': self.rvm_max_iter, 'fit_noise': config.noise_var is None,
                       'noise_var': config.noise_var}
        self.rvm = (WhitenedRVM(lambda: self.dictionary.K_, **rvm_options)
                    if config.rvm_basis == 'whitened' else FastRVM(**rvm_options))
        self._episode = None
        #: training episodes ended in a terminal state (``explore_goals``)
        self.goals_ = 0
        #: the (cell, action) pairs tried (``novelty='visits'``)
        self.visited_ = set()
        #: ``explore_values='cells'``: the cell model the robot explores on
        #: (and ``greedy_values='cells'``: the cell model it deploys)
        self.cell_model_ = (
            CellModel(self.n_actions, config.gamma,
                      self._cell_side(config.explore_cell),
                      (config.optimistic_value or 0.0) if config.explore_untried is None
                      else config.explore_untried,
                      kernel=(None if config.greedy_kernel is None
                                 else self._cell_side(config.greedy_kernel)),
                      kernel_focus=config.greedy_focus,
                      nominal_step=(None if config.greedy_step is None else compass_step(
                          config.greedy_step, self.n_actions, self.n_dims)),
                      goal_bound=config.explore_goal_bound,
                      free_space=config.explore_free_space,
                      goal_step=(None if config.explore_goal is None
                                 else config.greedy_goal_step),
                      goal=self._goal_region(config.explore_goal),
                      reward_radius=(None if config.explore_reward_radius is None
                                     else self._cell_side(config.explore_reward_radius)))
            if 'cells' in (config.explore_values, config.greedy_values) else None)
        #: ``greedy_values='kbrl'``: every transition, with its reward before the floor
        self.greedy_kbrl_ = None if config.greedy_values != 'kbrl' else GreedyKBRL(
            self.n_dims, self.n_actions, config.gamma,
            relative_variance(kernel, config.kbrl_variance), config.kbrl_min_mass,
            0.0 if config.optimistic_value is None else config.optimistic_value)
        #: ``floor_cell``: per (cell, action), [what the floor took off, tries]
        self.floor_table_ = {}
        #: every episode in progress (several robots share the learner: see
        #: :meth:`~rvmtd_core.learner.Learner.swap_episode`), in the order they began
        self.open_episodes_ = []
        #: episodes begun with a posterior sample (``posterior_sample``: the seed of each)
        self.sample_draws_ = 0
        #: the models fitted at the last ``greedy_models`` episode ends, oldest first
        self._keep_greedy([])

    # ------------------------------------------------------------------ values
    def _model_values(self, S, states, actions, weights, offset):
        """``Q`` ``(m, n_actions)`` of the states ``S`` under a model: relevance vectors
        ``(states, actions)``, their ``weights`` and the prior mean ``offset``."""
        if not weights.size:
            return np.full((S.shape[0], self.n_actions), float(offset))
        if self.kernel.action_shifts is not None:
            Q = self.kernel.columns(S, states, actions) @ weights
        else:
            ks = self.kernel.state_kernel(S, states)  # (m, r)
            Q = (ks * weights) @ self.kernel.action_kernel.table[actions, :]
        return Q + offset

    def latest_values(self, S):
        """The latest fit's posterior mean ``Q`` ``(m, n_actions)`` of the states ``S``
        (0 before the first fit)."""
        S = np.atleast_2d(np.asarray(S, dtype=float))
        if not self.fitted:
            return np.zeros((S.shape[0], self.n_actions))
        return self._model_values(S, self.rv_states_, self.rv_actions_, self.rv_weights_,
                                  self.offset_)

    def _sampled_values(self, S):
        """``Q`` of the episode's posterior sample (``posterior_sample``), or the latest
        fit's mean without one (no scale, no episode in progress, no fit yet)."""
        ep, scale = self._episode, self.config.posterior_sample
        if not scale or ep is None or not self.fitted or not self.rv_weights_.size:
            return self.latest_values(S)
        n = len(self.dictionary)
        if ep.sample_z is None or ep.sample_z.size < n:
            have = 0 if ep.sample_z is None else ep.sample_z.size
            extra = ep.sample_rng.standard_normal(n - have)
            ep.sample_z = extra if ep.sample_z is None else np.concatenate([ep.sample_z, extra])
        z = ep.sample_z[self.rvm.relevant_]
        weights = self.rv_weights_ + scale * (self._posterior_root() @ z)
        # no sample above the bound on every return, where it would outrank the untried
        # pairs valued at the bound (R-max's order)
        return self.cap(self._model_values(S, self.rv_states_, self.rv_actions_, weights,
                                           self.offset_))

    def _posterior_root(self):
        """``L`` with ``L L^T = Sigma``, the latest fit's posterior covariance of its
        weights (cached per fit; a symmetric square root where rounding leaves Sigma
        not quite positive definite)."""
        cache = getattr(self, '_root_cache', None)
        if cache is not None and cache[0] is self.rv_weights_:
            return cache[1]
        Sigma = self.rvm.Sigma_
        try:
            root = np.linalg.cholesky(Sigma)
        except np.linalg.LinAlgError:
            vals, vecs = np.linalg.eigh(0.5 * (Sigma + Sigma.T))
            root = vecs * np.sqrt(np.clip(vals, 0.0, None))
        self._root_cache = (self.rv_weights_, root)
        return root

    def greedy_model(self):
        """The model of the greedy values with ``greedy_models`` > 1: the models of the
        last episode ends as one, relevance vectors side by side with their weights over the
        number of models (``(states, actions, weights, offset)``); ``None`` before the first
        episode end, or with ``greedy_models=1`` (the latest fit)."""
        return self._greedy_model

    def _keep_greedy(self, snapshots):
        """Keep the last ``greedy_models`` of ``snapshots`` (none with 1) and their mean as
        one model."""
        K = self.config.greedy_models
        snaps = self.greedy_snapshots_ = snapshots[-K:] if K > 1 else []
        self._greedy_model = None if not snaps else (
            np.concatenate([m[0] for m in snaps]).reshape(-1, self.n_dims),
            np.concatenate([m[1] for m in snaps]).astype(int),
            np.concatenate([m[2] for m in snaps]) / len(snaps),
            float(np.mean([m[3] for m in snaps])))

    def _snapshot_greedy(self):
        if self.config.greedy_models > 1 and self.fitted:
            self._keep_greedy(self.greedy_snapshots_ + [(
                self.rv_states_.copy(), self.rv_actions_.copy(), self.rv_weights_.copy(),
                self.offset_)])

    @property
    def fitted(self):
        """Whether the model has been fitted (or loaded) at least once."""
        return hasattr(self, 'rv_weights_')

    @property
    def offset(self):
        """The prior mean of ``Q`` (0 until fitted, and for ``prior_mean='zero'``)."""
        return self.offset_ if self.fitted else 0.0

    @property
    def relevance_vectors(self):
        return int(self.rv_weights_.size) if self.fitted else 0

    def q_values(self, s, explore=True):
        s = np.asarray(s, dtype=float).reshape(1, -1)
        return self.q_values_batch(s, explore)[0]

    def q_values_batch(self, S, explore=True):
        """Action values of many states: :meth:`values_batch`, plus (``floor_cell``) the
        mean of what the reward floor took off each tried (cell, action) pair."""
        cells = self.cell_model_
        if cells is not None and (explore and self.config.explore_values == 'cells'
                                  and self.exploring):
            if self.config.explore_free_space:
                cells.free_space = self.config.free_space_after_stop or not self._stopped
            return cells.explore_values(S)
        if explore and self.acts_greedily:  # the deployed values themselves
            if self.config.greedy_values == 'cells':  # held for the episode
                return cells.greedy_values(S, lambda X: self._own_values(X, False), held=True)
            explore = False
        if cells is not None and not explore and self.config.greedy_values == 'cells':
            # the cell model's rewards are the task's, so no floor penalty on top; the
            # learner's own values only where the robot has never been
            return cells.greedy_values(S, lambda X: self._own_values(X, explore))
        return self._own_values(S, explore)

    def _own_values(self, S, explore):
        """:meth:`values_batch` plus the ``floor_cell`` penalties."""
        Q = self.values_batch(S, explore)
        if self.floor_table_:
            Q = Q + self.floor_penalties(np.atleast_2d(np.asarray(S, dtype=float)))
        return Q

    def floor_penalties(self, S):
        """``(m, n_actions)``: per state of ``S`` and action, the mean of what the reward
        floor took off that pair's rewards in its ``floor_cell`` cell (0 untried)."""
        out = np.zeros((S.shape[0], self.n_actions))
        table = self.floor_table_
        for i, key in enumerate(map(tuple, self._cells(S, self.config.floor_cell).tolist())):
            for a in range(self.n_actions):
                entry = table.get((key, a))
                if entry is not None:
                    out[i, a] = entry[0] / entry[1]
        return out

    def values_batch(self, S, explore=True):
        """Action values of many states, as the model gives them (what the targets
        bootstrap from).

        :param S: states ``(m, d)``.
        :param explore: value pairs the dictionary cannot represent at the optimistic bound
            (when one is set); ``False`` gives the RVM's posterior mean alone (with
            ``greedy_models`` > 1, the mean of the models of the last episode ends, see
            :meth:`greedy_model`).
        :return: ``Q`` of shape ``(m, n_actions)``.
        """
        S = np.atleast_2d(np.asarray(S, dtype=float))
        greedy = None if explore else self.greedy_model()
        model = (self._model_values(S, *greedy) if greedy is not None
                 else self.latest_values(S) if not explore else None)
        if not explore and self.greedy_kbrl_ is not None and len(self.greedy_kbrl_):
            return self.greedy_kbrl_.values(S, model)
        if model is not None:
            return model
        Q = self._sampled_values(S)
        bound = self.config.optimistic_value
        if explore and self.exploring:
            if self.config.novelty == 'soft':
                return Q + self.residuals(S) * (bound - Q)
            Q = np.where(self.novel(S), bound, Q)
        return Q

    @property
    def acts_greedily(self):
        """Whether training acts on the deployed greedy values now (``exploit_values=
        'greedy'`` once the optimism has stopped), so that a loop guard belongs in its
        episodes as in the deployment's. Targets without optimism (``'paper'``) have none
        to stop: they act on their own values throughout."""
        return (self.config.exploit_values == 'greedy' and self._optimistic
                and not self.exploring)

    @property
    def guards_training(self):
        """Whether training episodes act through the loop guard now (``guard_training``, or
        :attr:`acts_greedily`)."""
        return self.config.guard_training or self.acts_greedily

    @property
    def exploring(self):
        """Whether the optimism holds: an optimistic bound, targets that use it, and fewer
        terminal episodes so far than ``explore_goals`` (after them, in the episodes of
        ``explore_share``; before them, once a goal was reached, but in the episodes of
        ``exploit_share``)."""
        c = self.config
        if not self._optimistic:
            return False
        k = self._turn
        if not self._stopped:
            return not (self.goals_ > 0 and _share_turn(k, c.exploit_share))
        return _share_turn(k, c.explore_share)

    @property
    def _turn(self):
        """The index of the episode in progress (of the next one between episodes): an
        episode's turn is that of its start, whichever robot's episodes end meanwhile."""
        return self.episodes_ if self._episode is None else self._episode.index

    @property
    def _stopped(self):
        """Whether the optimism has stopped for good (``explore_goals``, or
        ``explore_episodes`` once a goal was reached), whatever ``explore_share`` says of
        the episode."""
        c = self.config
        if c.explore_goals is None:
            return False
        late = (c.explore_episodes is not None and self.goals_ > 0
                and self._turn >= c.explore_episodes)
        return self.goals_ >= c.explore_goals or late

    @property
    def _optimistic(self):
        """Whether there is an optimism at all: a bound, and targets that use it."""
        return self.config.optimistic_value is not None and self.strategy.optimistic

    def _cells(self, S, cell=None):
        """The cells of side ``cell`` (state-kernel standard deviations; default
        ``novelty_cell``) of states ``S`` ``(m, d)``, as integer rows ``(m, d)``."""
        return np.floor(np.atleast_2d(S) / self._cell_side(cell)).astype(np.int64)

    def _goal_region(self, goal):
        """``explore_goal`` as ``(point (d,), radius)``, checked against the state's
        dimension; ``None`` for none."""
        if goal is None:
            return None
        if len(goal) != self.n_dims + 1:
            raise ValueError(f'RVMTDConfig: explore_goal must hold {self.n_dims + 1} numbers '
                             f'(a point of the {self.n_dims}-dimensional state and a radius), '
                             f'got {len(goal)}')
        return np.asarray(goal[:-1], dtype=float), float(goal[-1])

    def _cell_side(self, cell=None):
        """Cells of side ``cell`` state-kernel standard deviations (default
        ``novelty_cell``) in the state's units, per dimension."""
        cell = self.config.novelty_cell if cell is None else cell
        return cell * np.sqrt(self.kernel.state_kernel.variances)

    @property
    def cut_novelty(self):
        """The novelty test of the cuts: ``cut_novelty``, else ``novelty`` (``'ald'`` for
        ``'soft'``)."""
        c = self.config
        return c.cut_novelty or ('ald' if c.novelty == 'soft' else c.novelty)

    def novel(self, S, kind=None):
        """For every (state, action), shape ``(m, n_actions)``: not tried yet in the
        state's cell (``kind='visits'``), or an ALD residual above ``nu``; ``kind``
        ``None``: the configuration's ``novelty``."""
        if (kind or self.config.novelty) == 'visits':
            tried = np.array([[(key, a) in self.visited_ for a in range(self.n_actions)]
                              for key in map(tuple, self._cells(S).tolist())], dtype=bool)
            share = self.config.novelty_share
            if share is not None:
                covers = self.kernel.action_kernel.table >= share  # (tried, covered)
                tried = (tried.astype(float) @ covers) > 0
            return ~tried
        diag = self.kernel.action_kernel.table.diagonal()
        return self.residuals(S) * diag > self.config.nu

    def residuals(self, S):
        """ALD residual of every (state, action), shape ``(m, n_actions)``, relative to the
        pair's own kernel value: 0 for a pair the dictionary spans, 1 for one unlike every
        entry (with ``k(x, x) = 1``, the noise-free GP posterior variance given the
        dictionary)."""
        m, na = S.shape[0], self.n_actions
        D = self.dictionary
        if len(D) == 0:
            return np.ones((m, na))
        table = self.kernel.action_kernel.table
        F = self.kernel.columns(S, D.states_, D.actions_).reshape(m * na, -1)
        diag = np.tile(table.diagonal(), m)
        resid = diag - np.einsum('ij,ij->i', F @ D.K_inv_, F)
        return np.clip(resid / diag, 0.0, 1.0).reshape(m, na)

    def predict(self, S, A, return_std=False):
        """Predictive mean (and std, Eq. 23: ``1/beta + phi^T Sigma phi``) of ``Q(s, a)``.

        :param S: states ``(m, d)``; :param A: actions ``(m,)``.
        """
        S, A = np.atleast_2d(S), np.atleast_1d(A)
        if not self.fitted:
            zero = np.zeros(S.shape[0])
            return (zero, zero.copy()) if return_std else zero
        F = self.kernel(S, A, self.rv_states_, self.rv_actions_)
        out = self.rvm.predict_relevant(F, return_std)
        if return_std:
            return out[0] + self.offset_, out[1]
        return out + self.offset_

    def bootstrap(self, ep):
        """The value the episode's last transition leads to: 0 at a terminal state, else
        ``max_a Q(s', a)`` over the allowed actions, capped at the optimistic bound."""
        if ep.terminal or ep.last_state is None:
            return 0.0
        values = self.values_batch(ep.last_state[None])[0]
        return float(self.cap(values[ep.last_allowed].max()))

    def cap(self, v):
        """Bootstrapped values held at or under the optimistic bound, when one is given.

        The bound is an upper bound on any return; a regression can overshoot it between
        relevance vectors, and a max over actions bootstrapping from such an overshoot feeds
        it back into the targets, where it grows from refit to refit."""
        bound = self.config.optimistic_value
        return v if bound is None else np.minimum(v, bound)

    # ------------------------------------------------------------------ learning
    def begin_episode(self):
        self._close(self._episode)
        self._episode = self.strategy.begin()
        # the episodes ended and those other robots are driving came before it
        self._episode.index = self.episodes_ + len(self.open_episodes_)
        if self.config.posterior_sample:
            self._episode.sample_rng = np.random.default_rng(
                [self.config.sample_seed, self.sample_draws_])
            self.sample_draws_ += 1
        self.open_episodes_.append(self._episode)

    def _close(self, ep):
        if ep is not None:
            self.open_episodes_ = [e for e in self.open_episodes_ if e is not ep]

    def other_episodes(self, ep):
        """The episodes in progress besides ``ep`` (other robots')."""
        return [e for e in self.open_episodes_ if e is not ep]

    def update(self, s, a, r, s_next, a_next, terminal, allowed_next=None):
        """Observe one transition.

        :param allowed_next: action mask of ``s_next`` (1 = allowed), or ``None`` for all:
            the bootstrap maximises over the allowed actions only."""
        if self._episode is None:
            raise RuntimeError('update() called outside an episode: call begin_episode()')
        s, a, r, s_next, a_next = self._check_transition(s, a, r, s_next, a_next)
        if self.greedy_kbrl_ is not None:
            self.greedy_kbrl_.add(s, a, r, s_next, terminal, allowed_next)
        if self.cell_model_ is not None:
            self.cell_model_.add(s, a, r, s_next, terminal, allowed_next)
        floor = self.config.reward_floor
        if floor is not None:
            if self.config.floor_cell is not None:
                key = (tuple(self._cells(s, self.config.floor_cell)[0].tolist()), a)
                entry = self.floor_table_.setdefault(key, [0.0, 0])
                entry[0] += min(r - floor, 0.0)
                entry[1] += 1
            r = max(r, floor)
        ep = self._episode
        ep.last_allowed = allowed_actions(allowed_next, self.n_actions)
        added, idx, _, coef, _ = self.dictionary.observe(s, a)
        if 'visits' in (self.config.novelty, self.cut_novelty):
            self.visited_.add((tuple(self._cells(s)[0].tolist()), a))
        ep.last_state = s_next
        ep.last_action = a
        ep.next_action = None if a_next is None else int(a_next)
        ep.terminal = bool(terminal)
        self.strategy.step(self, ep, s, r, added, idx, coef)

    def end_episode(self):
        """Close the episode's equations and refit the RVM (warm-started)."""
        ep = self._episode
        if ep is None:
            raise RuntimeError('end_episode() called outside an episode')
        self._close(ep)  # its rows are committed now, not another robot's open ones
        self.strategy.end(self, ep)
        self._episode = None
        self.episodes_ += 1
        self.goals_ += int(ep.terminal)
        self._snapshot_greedy()
        if self.cell_model_ is not None:
            self.cell_model_.release()  # the next episode's values are solved afresh

    def abort_episode(self):
        """Drop the episode in progress without learning from it."""
        self._close(self._episode)
        self._episode = None

    def _publish_model(self, offset=0.0):
        """Take the RVM's relevance vectors (and the prior mean ``offset``) as the model."""
        r = self.rvm.relevant_
        self.rv_states_ = self.dictionary.states_[r]
        self.rv_actions_ = self.dictionary.actions_[r]
        self.rv_weights_ = self.rvm.weights_.copy()
        self.offset_ = float(offset)

    # ------------------------------------------------------------------ persistence
    def _greedy_snapshots_from(self, arrays):
        """The ``greedy_models`` snapshots of a model file's arrays (none in older
        files), checked for shapes that fit together."""
        if 'greedy_counts' not in arrays:
            return []
        counts = np.asarray(arrays['greedy_counts']).reshape(-1).astype(int)
        states = np.asarray(arrays['greedy_states'], dtype=float)
        actions = np.asarray(arrays['greedy_actions']).reshape(-1).astype(int)
        weights = np.asarray(arrays['greedy_weights'], dtype=float).reshape(-1)
        offsets = np.asarray(arrays['greedy_offsets'], dtype=float).reshape(-1)
        n = int(counts.sum())
        if (counts.min(initial=0) < 0 or states.shape != (n, self.n_dims)
                or actions.shape != (n,) or weights.shape != (n,)
                or offsets.shape != counts.shape):
            raise ValueError(
                f'model file: greedy-model snapshots of inconsistent shapes (counts '
                f'{counts.tolist()}, states {states.shape}, actions {actions.shape}, weights '
                f'{weights.shape}, offsets {offsets.shape})')
        if actions.size and (actions.min() < 0 or actions.max() >= self.n_actions):
            raise ValueError('model file: a greedy-model snapshot has an action outside '
                             f'0..{self.n_actions - 1}')
        cuts = np.cumsum(counts)[:-1]
        return list(zip(np.split(states, cuts), np.split(actions, cuts),
                        np.split(weights, cuts), offsets.tolist()))

    def _floor_table_from(self, arrays):
        pairs = np.asarray(arrays.get('floor_pairs', np.zeros((0, self.n_dims + 1))))
        sums = np.asarray(arrays.get('floor_sums', np.zeros(0)), dtype=float).reshape(-1)
        tries = np.asarray(arrays.get('floor_tries', np.zeros(0)), dtype=np.int64).reshape(-1)
        n = len(pairs)
        if (pairs.ndim != 2 or pairs.shape[1] != self.n_dims + 1 or sums.shape != (n,)
                or tries.shape != (n,)):
            raise ValueError(f'model file: floor table of inconsistent shapes (pairs '
                             f'{pairs.shape}, sums {sums.shape}, tries {tries.shape}; expected '
                             f'(n, {self.n_dims + 1}), (n,), (n,))')
        if n and (tries.min() < 1 or not np.all(np.isfinite(sums)) or sums.max() > 0
                  or pairs[:, -1].min() < 0 or pairs[:, -1].max() >= self.n_actions):
            raise ValueError('model file: floor table with tries under 1, sums that are not '
                             'finite or above 0, or an action outside '
                             f'0..{self.n_actions - 1}')
        return {(tuple(int(v) for v in row[:-1]), int(row[-1])): [float(t), int(c)]
                for row, t, c in zip(pairs, sums, tries)}

    def get_config(self):
        return {'kernel': self.kernel.to_config(), **as_dict(self.config)}

    def get_arrays(self):
        arrays = dict(self.dictionary.get_state())
        arrays.update(self.rvm.get_state())
        arrays['episodes'] = np.array([self.episodes_])
        arrays['goals'] = np.array([self.goals_])
        arrays['sample_draws'] = np.array([self.sample_draws_])
        if self.fitted:
            arrays['offset'] = np.array([self.offset_])
        arrays.update(self.strategy.get_arrays())
        if self.greedy_snapshots_:
            states, actions, weights, offsets = zip(*self.greedy_snapshots_)
            arrays['greedy_states'] = np.concatenate(states).reshape(-1, self.n_dims)
            arrays['greedy_actions'] = np.concatenate(actions).astype(np.int64)
            arrays['greedy_weights'] = np.concatenate(weights)
            arrays['greedy_offsets'] = np.asarray(offsets, dtype=float)
            arrays['greedy_counts'] = np.array([w.size for w in weights], dtype=np.int64)
        if self.greedy_kbrl_ is not None:
            arrays.update(self.greedy_kbrl_.to_arrays())
        if self.floor_table_:
            keys = sorted(self.floor_table_)
            arrays['floor_pairs'] = np.array([(*cell, a) for cell, a in keys], dtype=np.int64)
            arrays['floor_sums'] = np.array([self.floor_table_[k][0] for k in keys])
            arrays['floor_tries'] = np.array([self.floor_table_[k][1] for k in keys],
                                             dtype=np.int64)
        if self.cell_model_ is not None:
            arrays.update(self.cell_model_.to_arrays())
        if self.visited_:
            arrays['visited'] = np.array([(*cell, a) for cell, a in sorted(self.visited_)],
                                         dtype=np.int64)
        return arrays

    def set_arrays(self, arrays):
        self.dictionary.set_state(arrays)
        self.rvm.set_state(arrays)
        self.strategy.set_arrays(arrays, len(self.dictionary))
        self.episodes_ = int(np.asarray(arrays['episodes']).reshape(-1)[0])
        self.goals_ = int(np.asarray(arrays.get('goals', [0])).reshape(-1)[0])
        self.sample_draws_ = int(np.asarray(arrays.get('sample_draws', [0])).reshape(-1)[0])
        visited = np.asarray(arrays.get('visited', np.zeros((0, self.n_dims + 1))))
        if visited.ndim != 2 or visited.shape[1] != self.n_dims + 1:
            raise ValueError(f'model file: visited pairs of shape {visited.shape}, expected '
                             f'(n, {self.n_dims + 1})')
        self.visited_ = {(tuple(int(v) for v in row[:-1]), int(row[-1])) for row in visited}
        self.floor_table_ = self._floor_table_from(arrays)
        if self.greedy_kbrl_ is not None:
            self.greedy_kbrl_.set_arrays(arrays)
        if self.cell_model_ is not None:
            self.cell_model_.set_arrays(arrays)
        self._keep_greedy(self._greedy_snapshots_from(arrays))
        if self.rvm.relevant_.size and self.rvm.relevant_.max() >= len(self.dictionary):
            raise ValueError('model file: relevance vectors index outside the dictionary')
        if 'offset' in arrays:
            self._publish_model(float(np.asarray(arrays['offset']).reshape(-1)[0]))
