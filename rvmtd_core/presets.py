"""Tasks and methods by name: the paper's settings for each task (Sec. 4.1) and the
learners ``--method`` names.

The core's presets are read-only; a package with tasks of its own (``rvmtd_ros`` for the
robot worlds) passes a mapping of its own to :func:`get_preset` and to the experiment
command instead of adding to a global registry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
from rvmtd_core.config import as_dict
from rvmtd_core.envs import CartPoleEnv, MountainCarEnv
from rvmtd_core.gptd import GPTD, GPTDConfig
from rvmtd_core.kernels import (
    GaussianKernel,
    StateActionKernel,
    discrete_action_kernel,
    gaussian_action_kernel,
)
from rvmtd_core.rvmtd import RVMTD, RVMTDConfig

METHODS = ('rvmtd', 'rvmtd-paper', 'gptd')


@dataclass(frozen=True)
class TaskPreset:
    """A task with the paper's settings for it (Sec. 4.1).

    :param make_env: builds a fresh environment.
    :param state_variances: Gaussian state-kernel variances.
    :param action_kernel: builds the action kernel for the environment.
    :param nu: ALD threshold.
    :param optimistic_value: bound on the return, for RVMTD's optimism; ``None`` for none.
    :param solved: ``solved(greedy_steps, greedy_return)`` says whether a greedy episode is
        within the benchmark's reach of the optimum.
    :param learner_opts: learner options this task needs other than the defaults.
    :param method_opts: options for one method only, by method name, over
        ``learner_opts``.
    :param action_shifts: optional ``action_shifts(env)``, the state offset of each action
        for an afterstate kernel (:class:`~rvmtd_core.kernels.StateActionKernel`).
    :param evaluate: optional ``evaluate(learner)`` giving a dict of figures of the trained
        learner (the robot tasks: its greedy policy against the optimum), which
        ``rvmtd-experiment`` writes into ``summary.json`` per seed and as means per method.
    """

    make_env: object
    state_variances: tuple
    action_kernel: object
    nu: float
    optimistic_value: float | None
    solved: object = field(default=None)
    note: str = ''
    learner_opts: dict = field(default_factory=dict)  # e.g. refit_every, forget
    method_opts: dict = field(default_factory=dict)
    evaluate: object = field(default=None)
    action_shifts: object = field(default=None)
    #: the afterstate kernel's weight beside the product kernel (see StateActionKernel)
    shift_weight: float = 1.0

    def kernel(self, env, state_variances=None):
        """The task's state-action kernel for ``env``: the Gaussian state kernel (of
        ``state_variances``, default the preset's) times the action kernel, over the
        states the actions lead to when the preset has ``action_shifts``."""
        variances = self.state_variances if state_variances is None else state_variances
        shifts = None if self.action_shifts is None else self.action_shifts(env)
        return StateActionKernel(GaussianKernel(variances), self.action_kernel(env), shifts,
                                 self.shift_weight)


def _mountain_car_solved(steps, ret):
    return steps <= 1.1 * MountainCarEnv.OPTIMAL_STEPS[0.999]


def _cart_pole_solved(steps, ret):
    return steps >= 1000


_CORE_PRESETS = {
    'mountain-car': TaskPreset(
        make_env=MountainCarEnv,
        state_variances=(5e-2, 5e-4),
        action_kernel=lambda env: discrete_action_kernel(env.action_space.n),
        nu=0.001,
        optimistic_value=0.0,
        solved=_mountain_car_solved,
        note='optimum 104 steps from (-0.5, 0) with the 0.999 velocity factor',
        # RVMTD's deployed greedy policy: kernel-based RL over every transition, with a
        # state kernel of 0.001 x the learner's variances (sigma 0.007 in position, 0.0007
        # in velocity), a nearest-neighbour average along the driven trajectories. GPTD
        # keeps its posterior mean: it parks the car at the rest point for most of its
        # episodes, where the solve costs 15-60 s per evaluation and gained nothing
        method_opts={m: {'greedy_values': 'kbrl', 'kbrl_variance': 0.001,
                         'kbrl_min_mass': 1.0} for m in ('rvmtd', 'rvmtd-paper')},
    ),
    'cart-pole': TaskPreset(
        make_env=CartPoleEnv,
        state_variances=(2.0, 0.5, 0.008, 0.1),
        action_kernel=lambda env: gaussian_action_kernel(env.FORCES, 1.0),
        nu=0.1,
        optimistic_value=None,
        solved=_cart_pole_solved,
        note='solved = 1000 steps balanced',
        # no forgetting: once the pole balances for 1000 steps, 0.999 per step leaves the
        # falls of the first episodes about a third of their weight, and the greedy policy
        # that balanced drifts off the track again (20 seeds: 42% of the last 10
        # evaluations balanced against 9%). Mountain car keeps 0.999: without forgetting
        # it never settled within reach (one seed, 18 minutes)
        learner_opts={'forget': 1.0},
    ),
}


def gym_preset(env_id):
    """Preset for any Gymnasium environment with a Box observation and Discrete actions.

    State variances default to ``((high - low) / 10)^2`` per bounded dimension (1 where
    unbounded); the action kernel is the discrete 1 / 0.5 / 0 kernel over action indices.
    """
    import gymnasium as gym

    probe = gym.make(env_id)
    space = probe.observation_space
    if not isinstance(space, gym.spaces.Box) or not isinstance(probe.action_space,
                                                               gym.spaces.Discrete):
        raise ValueError(f'environment {env_id!r} needs a Box observation space and Discrete '
                         f'actions, it has {space} and {probe.action_space}')
    span = np.where(np.isfinite(space.high - space.low), space.high - space.low, 10.0)
    span = np.where(span > 1e6, 10.0, span)
    probe.close()
    return TaskPreset(
        make_env=lambda: gym.make(env_id),
        state_variances=tuple(float(v) for v in (span / 10.0) ** 2),
        action_kernel=lambda env: discrete_action_kernel(env.action_space.n),
        nu=0.01,
        optimistic_value=None,
        note=f'Gymnasium {env_id}',
    )


#: The core's tasks by name (read-only): the paper's Sec. 4.1 benchmarks.
PRESETS = MappingProxyType(_CORE_PRESETS)


def get_preset(env_name, presets=PRESETS):
    """The preset named ``env_name`` in ``presets`` (default: the core's), or a Gymnasium
    environment's for ``gym:<id>``."""
    if env_name in presets:
        return presets[env_name]
    if env_name.startswith('gym:'):
        return gym_preset(env_name[4:])
    raise ValueError(f'unknown env {env_name!r}: use one of {sorted(presets)} or gym:<id>')


def default_epsilon(method):
    """Initial exploration rate when none is given: 0 for ``rvmtd``, whose optimism
    explores, 0.1 for the others."""
    return 0.0 if method == 'rvmtd' else 0.1


def make_learner(method, kernel, nu, gamma=None, **options):
    """Build a learner by name: ``rvmtd``, ``rvmtd-paper`` or ``gptd``.

    :param gamma: the discount factor; ``None``: the learner's default.
    :param options: fields of :class:`~rvmtd_core.rvmtd.RVMTDConfig` or
        :class:`~rvmtd_core.gptd.GPTDConfig`; those of the other learner are ignored, so one
        set serves every method. ``rvmtd-paper`` is RVMTD with ``targets='paper'``.
    """
    options = dict(options, nu=nu, **({} if gamma is None else {'gamma': gamma}))
    rvmtd_names, gptd_names = set(as_dict(RVMTDConfig())), set(as_dict(GPTDConfig()))
    unknown = sorted(set(options) - rvmtd_names - gptd_names)
    if unknown:
        raise ValueError(f'unknown learner options {", ".join(unknown)}')
    if method == 'gptd':
        return GPTD(kernel, **{k: v for k, v in options.items() if k in gptd_names})
    if method not in METHODS:
        raise ValueError(f'method must be one of {METHODS}, got {method!r}')
    options = {k: v for k, v in options.items() if k in rvmtd_names}
    if method == 'rvmtd-paper':
        options['targets'] = 'paper'
    elif options.get('targets') == 'paper':
        raise ValueError("method 'rvmtd' has targets 'lambda' or 'joint'; 'paper' is the "
                         "method 'rvmtd-paper'")
    return RVMTD(kernel, **options)


def preset_learner_opts(preset, method=None):
    """The learner options ``rvmtd-experiment`` gives ``preset``'s task when none is given
    on the command line: its optimistic value and its options over RVMTD's defaults, and
    ``method``'s own (``method_opts``) over those."""
    d = RVMTDConfig()
    return {'optimistic_value': preset.optimistic_value, 'forget': d.forget,
            'refit_every': d.refit_every, 'targets': d.targets, **preset.learner_opts,
            **preset.method_opts.get(method, {})}
