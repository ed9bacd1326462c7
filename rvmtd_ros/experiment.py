"""``rvmtd-experiment`` with the robot tasks too: ``--env nav-s1``, ``nav-s2`` or
``nav:PATH`` (any task file).

The navigation task runs headless on the simulator core (no ROS), with the paper's
settings for it (Sec. 4.2) but one: Gaussian state kernel of variance 1 over ``(x, y)``,
compared at the place each compass step leads (``NAV_ACTION_SHIFT``; 0 is the paper's),
the compass action kernel, gamma 0.99; the environment's action mask (headings the sensors
show blocked) is on, as in the learner node.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Mapping

import numpy as np
from rvmtd_core import experiment as core
from rvmtd_core.gptd import GPTDConfig
from rvmtd_core.kernels import COMPASS_SIMILARITIES, compass_action_kernel, compass_shifts
from rvmtd_core.presets import PRESETS as CORE_PRESETS
from rvmtd_core.presets import TaskPreset
from rvmtd_core.presets import get_preset as _get_preset
from rvmtd_core.rvmtd import RVMTDConfig
from rvmtd_ros.evaluate import evaluate_greedy
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.task import ControllerConfig
from sim_bridge.worlds import load_world

#: The navigation learner's settings, headless and in the learner node: the paper's
#: Gaussian state kernel of variance 1 m^2 over (x, y) (Sec. 4.2), its ALD threshold, and
#: 0 as the optimistic value (no reward is positive).
NAV_STATE_VARIANCE = 1.0
NAV_NU = 0.1
NAV_OPTIMISTIC_VALUE = 0.0
#: The compass action kernel's similarities of two headings 0, 45, 90, 135 and 180
#: degrees apart (the paper's, Sec. 4.2), and the afterstate shift of the state kernel:
#: metres along its heading each pair's state is moved before the state kernel compares
#: it (0: the paper's product kernel; :class:`~rvmtd_core.kernels.StateActionKernel`).
#: 0.5 m, one compass step, for every method (the paper uses one state kernel for both):
#: the headings' values are read off where each step leads (docs/RESULTS.md section 43).
NAV_ACTION_SIMILARITIES = (*COMPASS_SIMILARITIES, 0.0, 0.0)
NAV_ACTION_SHIFT = 0.5
#: Learner options of the navigation task over the learners' defaults. Joint targets:
#: bootstrapped lambda-returns left the values shapeless here (docs/DESIGN.md, "Target
#: kinds"; docs/RESULTS.md section 9). Exploration by tried pairs in 0.7 m cells, the
#: rows cut at the frontier: the 1 m kernel's ALD test calls pairs behind a wall known, and
#: without the cut the optimism does not reach back to the doorway (docs/RESULTS.md
#: section 17). A refit every 5 steps and at every cut (without the refit at a cut, 2-5x
#: faster but lower greedy reach on S1 and gen2: docs/NOTES.md, 2026-12-17). Whole
#: episodes' rows remembered about 3x longer than the cut rows (0.9997 against 0.999 a
#: step): the cut rows' optimism must wash out as the frontier moves, the paths driven
#: need not (docs/RESULTS.md section 36). RVMTD takes rewards below -10 as -10: with the
#: afterstate kernel a collision's -100 in a doorway reaches every step through it and
#: closes the doorway (docs/NOTES.md, 2026-12-21; docs/RESULTS.md section 43). In
#: training RVMTD acts on R-max over a model of 0.25 m cell-to-cell transitions, whose
#: optimism reaches back from every frontier exactly (on the worlds where the goal is
#: behind doorways the RVM's own values never got the robot there); both learners deploy
#: that cell model's values of what was driven, their own fit in cells never entered
#: (docs/RESULTS.md section 65). R-max's untried pairs are bounded by the straight-line
#: steps to where the goal was reached from, so it tries headings only where a shorter way
#: may pass (docs/RESULTS.md section 71). The deployed kernel average is narrowed to 0.35
#: of its reach (``greedy_focus``): at a doorway a heading passes from a strip a few
#: centimetres wide and stops short beside it (docs/RESULTS.md section 78). Once training
#: has reached the goal 100 times the optimism stops and the robot drives what it would
#: deploy, through the deployment's loop guard (``explore_goals``, ``exploit_values``;
#: docs/RESULTS.md section 84); every training episode goes through that guard
#: (``guard_training``), which lets gen1's exploration through its doorways. After the
#: 100th goal one episode in four still explores (``explore_share``): the deployed paths
#: keep gaining R-max's tries, 5 points within 10% of the optimum on S1 and 4 on S2 over
#: 10 seeds, for 10-25 of the return; 0.125 and 0.5 gained nothing, so part of it may
#: be chance (docs/RESULTS.md section 87). Where the policy is deployed, a heading never
#: tried from the robot's cell is worth at least a compass step along it from where the
#: robot stands (``greedy_step``; training's exploitation keeps the data's values): S1's
#: wide rooms leave headings untried that lead straight on (docs/RESULTS.md section 91).
#: There too, a heading whose step ends 5 cm inside the goal region, and whose value is
#: within a step of the best, is taken first (``greedy_goal_step``): beside the goal the
#: kernel average mixes goal steps with steps that stopped just outside it, and most
#: starts beyond 10% of the optimum were one step over on short paths (docs/RESULTS.md
#: section 104).
NAV_LEARNER_OPTS = {'refit_every': 5, 'targets': 'joint', 'novelty': 'visits',
                    'novelty_cell': 0.7, 'optimistic_cut': True, 'cut_refit': True,
                    'greedy_models': 10, 'forget': 0.9997, 'cut_forget': 0.999,
                    'reward_floor': -10.0, 'floor_cell': 0.35, 'explore_values': 'cells',
                    'explore_cell': 0.25, 'explore_goal_bound': True, 'greedy_values': 'cells',
                    'greedy_kernel': 0.07, 'greedy_focus': 0.35,
                    'greedy_step': ControllerConfig.step_length, 'greedy_goal_step': 0.05,
                    'explore_goals': 100,
                    'explore_share': 0.25, 'exploit_values': 'greedy',
                    'guard_training': True}


#: until the goal is first reached, R-max's untried pairs are bounded by the straight-line
#: steps to the task's goal region (the learner knows it: its reward is computed from it),
#: so it explores towards the goal instead of breadth-first (``explore_goal``;
#: docs/RESULTS.md section 74)
NAV_EXPLORE_GOAL = True


@functools.lru_cache(maxsize=64)
def nav_goal_region(world):
    """``(x, y, radius)`` of ``world``'s goal (its task), RVMTD's ``explore_goal``."""
    _, task = load_world(world, need_task=True)
    return (float(task.goal[0]), float(task.goal[1]), float(task.goal_radius))


def nav_learner_opts(world):
    """The navigation learner options in ``world``: ``NAV_LEARNER_OPTS`` and, with
    ``NAV_EXPLORE_GOAL``, the world's goal region as ``explore_goal``."""
    return dict(NAV_LEARNER_OPTS,
                **({'explore_goal': nav_goal_region(world)} if NAV_EXPLORE_GOAL else {}))


def nav_learner_configs():
    """``(RVMTDConfig, GPTDConfig)`` the navigation task trains with by default."""
    return (RVMTDConfig(nu=NAV_NU, optimistic_value=NAV_OPTIMISTIC_VALUE, **NAV_LEARNER_OPTS),
            GPTDConfig(nu=NAV_NU))


def nav_kernel_parts(action_similarities=None, action_shift=None):
    """The compass action kernel and the afterstate shifts (``None`` for none) of the
    navigation task, from the similarities of headings 0-180 degrees apart and the shift
    in metres (defaults: ``NAV_ACTION_SIMILARITIES``, ``NAV_ACTION_SHIFT``)."""
    sims = NAV_ACTION_SIMILARITIES if action_similarities is None else action_similarities
    shift = NAV_ACTION_SHIFT if action_shift is None else float(action_shift)
    if not math.isfinite(shift) or shift < 0:
        raise ValueError(f'action_shift must be a finite number of metres >= 0, got {shift!r}')
    return (compass_action_kernel(values=list(sims)),
            compass_shifts(shift) if shift > 0 else None)


def nav_preset(world, action_similarities=None, action_shift=None):
    """The navigation task in ``world`` (``'s1'``, ``'s2'`` or a task file) with the
    paper's settings (the action kernel's: :func:`nav_kernel_parts`)."""
    headings, shifts = nav_kernel_parts(action_similarities, action_shift)
    return TaskPreset(
        make_env=lambda: NavigationEnv(world),
        state_variances=(NAV_STATE_VARIANCE, NAV_STATE_VARIANCE),
        action_kernel=lambda env: headings,
        action_shifts=None if shifts is None else (lambda env: shifts),
        nu=NAV_NU,
        optimistic_value=NAV_OPTIMISTIC_VALUE,
        note=f'robot navigation in world {world}',
        learner_opts=nav_learner_opts(world),
        evaluate=lambda learner: greedy_figures(evaluate_greedy(learner, world)),
    )


def greedy_figures(ev):
    """The summary figures of a :class:`~rvmtd_ros.evaluate.GreedyEvaluation` as JSON
    values: its :meth:`~rvmtd_ros.evaluate.GreedyEvaluation.figures` (``greedy_reach``,
    ``greedy_steps_over_optimal`` over the starts reached, ``greedy_within_10pct``, as
    fractions; ``None`` for a figure without starts to average), ``greedy_starts`` and
    ``greedy_loop_cell`` (the deployment's loop guard, metres; 0 for none)."""
    out = {k: (None if v is None or not np.isfinite(v) else float(v))
           for k, v in ev.figures().items()}
    out['greedy_starts'] = int(np.asarray(ev.reached).size)
    out['greedy_loop_cell'] = float(ev.loop_cell)
    return out


class _Presets(Mapping):
    """The core's tasks, ``nav-s1``, ``nav-s2``, and ``nav:PATH`` for any task file."""

    _named = {'nav-s1': 's1', 'nav-s2': 's2'}

    def __getitem__(self, name):
        if name in CORE_PRESETS:
            return CORE_PRESETS[name]
        if name in self._named:
            return nav_preset(self._named[name])
        if isinstance(name, str) and name.startswith('nav:') and len(name) > 4:
            return nav_preset(name[4:])
        raise KeyError(name)

    def __contains__(self, name):
        return (name in CORE_PRESETS or name in self._named
                or (isinstance(name, str) and name.startswith('nav:') and len(name) > 4))

    def __iter__(self):
        yield from CORE_PRESETS
        yield from self._named

    def __len__(self):
        return len(CORE_PRESETS) + len(self._named)


#: Every task ``rvmtd-experiment`` knows (``nav:PATH`` included).
PRESETS = _Presets()


def get_preset(env_name):
    return _get_preset(env_name, PRESETS)


def main(argv=None):
    return core.main(argv, PRESETS)


if __name__ == '__main__':
    sys.exit(main())
