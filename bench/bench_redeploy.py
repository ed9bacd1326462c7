"""Greedy figures of saved models (``bench_targets.py --save-models DIR``) deployed as they
were trained and with other ``greedy_values``, the same transitions behind each.

Prints one JSON line per model file: per deployment, greedy reach, the share of starts
within 10% of the optimum and the mean steps / optimum, from the bench's 30 evaluation
starts through the task's loop guard (``--ring-starts``: averaged over where the sonar
ring starts each rollout, which alone moves a model's share within 10% by about 5
points). A deployment needs its store in the file:
``'cells'`` the cell model (``explore_values`` or ``greedy_values='cells'``), ``'kbrl'``
the transitions (``greedy_values='kbrl'``); one the file lacks is left out.
``'cells:W'`` is the cell model refined by ``greedy_kernel=W`` over the file's transitions
(its own, or those of its ``'kbrl'`` store), ``'cells:W:K'`` with at most ``K`` sweeps of
the fixed point (0: one step on the cell values), ``'cells:W:fF'`` (or ``'cells:W:K:fF'``)
with ``greedy_focus=F`` (``f0``: the nearest transition's value in place of the kernel
average); a further ``:sL`` values untried headings as a compass step of ``L`` metres
(``greedy_step=L``, with the model's ``greedy_goal_step``; without it neither).
``'as-trained'`` deploys each model as it was trained and saved. Deployments are evaluated
in the order given, each changing the model the next starts from.

    cd bench && python bench_redeploy.py DIR --greedy-values kbrl cells cells:0.07
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import os

import numpy as np
from bench_nav import world_path
from bench_targets import greedy_row
from rvmtd_core.cellmodel import CellModel, compass_step
from rvmtd_core.persistence import load_model
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.evaluate import evaluate_greedy


def parse(greedy_values):
    """``(greedy values, [W[, K]], focus, step)`` of a deployment (see the module)."""
    gv, *kernel = greedy_values.split(':')
    focus = [float(k[1:]) for k in kernel if k.startswith('f')]
    step = [float(k[1:]) for k in kernel if k.startswith('s')]
    return (gv, [k for k in kernel if k[:1] not in ('f', 's')], focus[-1] if focus else 1.0,
            step[-1] if step else None)


def deployable(learner, greedy_values):
    """Whether ``learner`` holds what ``greedy_values`` deploys."""
    gv, kernel, _, _ = parse(greedy_values)
    need = {'cells': 'cell_model_', 'kbrl': 'greedy_kbrl_'}.get(gv)
    if need is not None and getattr(learner, need, None) is None:
        return False
    return not kernel or transitions(learner) is not None


def transitions(learner):
    """The :class:`~rvmtd_core.kbrl.TransitionStore` of every transition ``learner`` saw:
    its cell model's, else its KBRL store's; ``None`` without either."""
    store = getattr(learner.cell_model_, 'store', None)
    if store is not None and len(store):
        return store
    kbrl = getattr(learner, 'greedy_kbrl_', None)
    return kbrl.store if kbrl is not None and len(kbrl.store) else None


def deploy(learner, greedy_values):
    """Set ``learner`` to deploy ``greedy_values`` (see the module)."""
    gv, kernel, focus, step = parse(greedy_values)
    # a goal step needs the compass step: without ``:sL`` neither is deployed
    goal_step = learner.config.greedy_goal_step if step is not None else None
    config = dataclasses.replace(learner.config, greedy_values=gv,
                                 greedy_kernel=float(kernel[0]) if kernel else None,
                                 greedy_focus=focus, greedy_step=step,
                                 greedy_goal_step=goal_step)
    if gv == 'cells':
        old = learner.cell_model_
        sd = np.sqrt(learner.kernel.state_kernel.variances)
        n_actions = old.rmax.n_actions
        cells = CellModel(n_actions, old.rmax.gamma, old.side, old.rmax.optimistic,
                          kernel=None if not kernel else config.greedy_kernel * sd,
                          kernel_focus=focus,
                          nominal_step=(None if step is None else
                                        compass_step(step, n_actions, old.side.size)),
                          **({'max_sweeps': int(kernel[1])} if len(kernel) > 1 else {}))
        # what the cell model learned beside the counts: the goal steps and step bounds
        for name in ('_goal_from', '_goal_to', '_goal_reward', '_step'):
            setattr(cells, name, getattr(old, name))
        cells.rmax = old.rmax
        if kernel:
            cells.store = transitions(learner)
        learner.cell_model_ = cells
    learner.config = config


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('folder', help='model files WORLD_METHOD_sSEED.npz')
    ap.add_argument('--greedy-values', nargs='+', default=['kbrl', 'cells'])
    ap.add_argument('--starts', type=int, default=30)
    ap.add_argument('--ring-starts', type=int, nargs='+', default=[0], metavar='K',
                    help='transducers the sonar ring starts each rollout at (default 0); '
                    'with several, each figure is the mean over them, and the figures per '
                    'ring start are printed under "per_ring"')
    a = ap.parse_args()
    limit_blas_threads()
    for path in sorted(glob.glob(os.path.join(a.folder, '*.npz'))):
        learner, _ = load_model(path)
        world = os.path.basename(path).split('_')[0]
        out = {'model': os.path.basename(path), 'trained': learner.config.greedy_values}
        for gv in a.greedy_values:
            if gv != 'as-trained':  # else as the model was trained and saved
                if not deployable(learner, gv):
                    continue
                deploy(learner, gv)
            rows = [greedy_row(evaluate_greedy(learner, world_path(world), a.starts,
                                               sonar_next=k)) for k in a.ring_starts]
            out[gv] = {key: float(np.mean([r[key] for r in rows])) for key in rows[0]}
            if len(rows) > 1:
                out[gv]['per_ring'] = dict(zip(map(str, a.ring_starts), rows))
        print(json.dumps(out), flush=True)


if __name__ == '__main__':
    main()
