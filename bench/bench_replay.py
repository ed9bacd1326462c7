"""The data or the learner? Train one learner headless, record every transition it saw, and
replay them in order into other RVMTD learners, which learn from that data without
choosing it; then each one's greedy reach from the 30 evaluation starts. One JSON line per
(world, seed). Where RVMTD fitted to GPTD's episodes reaches as many starts as GPTD, the
difference between the two was the data their exploration collected, not the fit.

    .venv/bin/python bench/bench_replay.py --worlds s1 gen3 --seeds 0 1 --episodes 100
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import rvmtd_core.experiment as core_experiment
from bench_nav import parse_set, train_headless, world_path
from bench_targets import refit_variants
from rvmtd_core.kernels import StateActionKernel
from rvmtd_core.presets import make_learner
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.evaluate import evaluate_greedy
from rvmtd_ros.experiment import (
    NAV_LEARNER_OPTS,
    NAV_NU,
    NAV_OPTIMISTIC_VALUE,
    nav_kernel_parts,
)


class Recording:
    """A learner that passes every call on and keeps the episodes' transitions."""

    def __init__(self, learner):
        self._learner = learner
        self.episodes = []

    def begin_episode(self):
        self.episodes.append([])
        return self._learner.begin_episode()

    def update(self, *transition, **kw):
        self.episodes[-1].append((transition, kw))
        return self._learner.update(*transition, **kw)

    def abort_episode(self):
        self.episodes.pop()
        return self._learner.abort_episode()

    def __getattr__(self, name):
        return getattr(self._learner, name)


def replay(episodes, kernel, options):
    """An RVMTD learner (navigation settings, ``options`` over them) fed ``episodes``."""
    learner = make_learner('rvmtd', kernel, NAV_NU, None,
                           **{'optimistic_value': NAV_OPTIMISTIC_VALUE, **options})
    for ep in episodes:
        learner.begin_episode()
        for transition, kw in ep:
            learner.update(*transition, **kw)
        learner.end_episode()
    return learner


def variant_kernel(kernel, options):
    """``kernel``, or with ``options['action_shift']`` (metres, popped from ``options``)
    the same state and action kernels with the navigation task's shifts of that length
    (:func:`~rvmtd_ros.experiment.nav_kernel_parts`; 0: the product kernel)."""
    if 'action_shift' not in options:
        return kernel
    _, shifts = nav_kernel_parts(action_shift=options.pop('action_shift'))
    return StateActionKernel(kernel.state_kernel, kernel.action_kernel, shifts)


def run(world, source, seed, episodes, extra=(), defaults=True, starts=30, base='joint',
        dense=True):
    made = []
    original = core_experiment.make_learner

    def recording(*args, **kw):
        made.append(Recording(original(*args, **kw)))
        return made[-1]

    core_experiment.make_learner = recording
    try:
        rows, learner, wall = train_headless(world, source, seed, episodes)
    finally:
        core_experiment.make_learner = original
    data = made[-1].episodes
    out = {'world': world, 'source': source, 'seed': seed, 'episodes': episodes,
           'goals': int(sum(r['outcome'] == 'goal' for r in rows)),
           'source_greedy_reach': evaluate_greedy(learner, world_path(world),
                                                  starts).reached_fraction}
    joint = {**NAV_LEARNER_OPTS, 'optimistic_cut': False, 'cut_refit': False,
             'novelty': 'ald'}
    variants = {'rvmtd joint': joint, 'rvmtd preset': dict(NAV_LEARNER_OPTS)} if defaults else {}
    over = joint if base == 'joint' else dict(NAV_LEARNER_OPTS)
    for spec in extra:
        changes = {} if spec == 'none' else parse_set(spec.split(','))
        variants[f'rvmtd {base} {spec}'] = {**over, **changes}
    for name, options in variants.items():
        options = dict(options)
        kernel = variant_kernel(learner.kernel, options)
        t0 = time.perf_counter()
        fitted = replay(data, kernel, options)
        replay_seconds = time.perf_counter() - t0
        ev = evaluate_greedy(fitted, world_path(world), starts)
        out[name] = {'greedy_reach': ev.reached_fraction,
                     'steps_over_optimal': ev.figures()['greedy_steps_over_optimal'],
                     'relevance_vectors': fitted.relevance_vectors,
                     'replay_seconds': replay_seconds}
        if dense:
            out[name]['dense fit'] = refit_variants(fitted, world, starts, ['gp:1'])['gp:1']
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--worlds', nargs='+', default=['s1', 'gen3'])
    ap.add_argument('--source', default='gptd', help='the learner whose data is replayed')
    ap.add_argument('--seeds', nargs='+', type=int, default=[0, 1])
    ap.add_argument('--episodes', type=int, default=100)
    ap.add_argument('--jobs', type=int, default=1)
    ap.add_argument('--variants', nargs='*', default=[], metavar='NAME=VALUE,...',
                    help="more variants of --base, each a comma-separated list of "
                         "options over it, e.g. forget=1.0; 'none' for no change; "
                         "action_shift=METRES replays into the afterstate kernel")
    ap.add_argument('--base', choices=['joint', 'preset'], default='joint',
                    help='what the --variants change: the joint rows without the cuts, '
                         'or the navigation default')
    ap.add_argument('--no-dense', action='store_true',
                    help='skip the dense refit of each replayed model')
    ap.add_argument('--no-defaults', action='store_true',
                    help="replay into the --variants only, not 'rvmtd joint' and the preset")
    a = ap.parse_args()
    jobs = [(w, a.source, s, a.episodes, tuple(a.variants), not a.no_defaults, 30, a.base,
             not a.no_dense)
            for w in a.worlds for s in a.seeds]
    with ProcessPoolExecutor(max(1, min(a.jobs, len(jobs), os.cpu_count() or 1))) as pool:
        for out in pool.map(run, *zip(*jobs)):
            print(json.dumps(out, default=float), flush=True)


if __name__ == '__main__':
    limit_blas_threads()
    np.seterr(all='ignore')
    main()
