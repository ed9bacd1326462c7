"""One headless navigation run per (world, method, seed, target option), printed as a JSON
line: last-50 and last-100 mean return, goals in training, greedy reach from the 30
evaluation starts and compass steps per second. For comparing learner options
(``--targets``) on the same seeds.

    .venv/bin/python bench/bench_targets.py --worlds s1 s2 --methods rvmtd gptd --seeds 0 1 2
    .venv/bin/python bench/bench_targets.py --worlds s1 --methods rvmtd --targets kbrl
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from bench_nav import ALL_WORLDS, parse_set, save_trained, train_headless, world_path
from rvmtd_core.control import EpsilonSchedule
from rvmtd_core.kbrl import KBRLPolicy
from rvmtd_core.sparse_bayes import FastRVM
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.evaluate import evaluate_greedy
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.task import NavigationTask


def collisions(row, task=NavigationTask):
    """The collisions of one episode's result row: each costs ``collision_reward`` in
    place of ``step_reward``, so they are what the return lacks beyond the steps."""
    lost = task.step_reward * int(row['steps']) - float(row['return'])
    return round(lost / (task.step_reward - task.collision_reward))


def greedy_row(ev):
    """The greedy figures of one evaluation as this bench prints them."""
    return {'greedy_reach': ev.reached_fraction, 'within_10pct': ev.within_10pct,
            'steps_over_optimal': ev.figures()['greedy_steps_over_optimal']}


def refit_variants(learner, world, starts, variants):
    """Greedy reach of other regressions on ``learner``'s own committed rows (RVMTD row
    targets): the same data, another fit. ``variants``: ``'rvm'`` (a cold fast-RVM fit,
    noise re-estimated), ``'rvm:V'`` (noise variance fixed at V), ``'gp:V'`` (no
    sparsity: the GP posterior mean over the dictionary with noise variance V, weights
    ``(Phi^T Phi + V K)^{-1} Phi^T y``, as GPTD's model). Returns ``{variant: figures}``."""
    st = learner.strategy.stats_
    K = learner.dictionary.K_
    out = {}
    for v in variants:
        kind, _, val = v.partition(':')
        model = copy.deepcopy(learner)
        if kind == 'rvm':
            rvm = FastRVM(max_iter=1000, fit_noise=not val,
                          noise_var=float(val) if val else None)
            rvm.fit_gram(st.G, st.b, st.yy, st.n, st.ysum)
            model.rvm = rvm
        elif kind == 'gp':
            w = np.linalg.solve(st.G + float(val) * K, st.b)
            model.rvm.relevant_ = np.arange(K.shape[0])
            model.rvm.weights_ = w
        else:
            raise ValueError(f'refit variant {v!r}: rvm, rvm:V or gp:V')
        model._publish_model(model.offset)
        model._keep_greedy([])  # greedy on this fit, not on the mean of the kept models
        ev = evaluate_greedy(model, world_path(world), starts)
        out[v] = {**greedy_row(ev), 'relevance_vectors': model.relevance_vectors}
    return out


def run(world, method, seed, episodes, targets=None, starts=30, options=None, epsilon=None,
        variants=(), kernel=None, eval_last=1, eval_every=0, loop_cells=(), save_dir=None,
        env_options=None):
    """Train and evaluate one seed (``options``: more learner options; ``epsilon``: the
    initial exploration rate, default the method's; ``variants``: see
    :func:`refit_variants`; ``kernel``: the action kernel's settings, see
    :func:`~rvmtd_ros.experiment.nav_kernel_parts`; ``eval_last``: also the mean greedy
    reach of the models after each of the last ``eval_last`` episodes; ``eval_every``: also
    the greedy reach after every ``eval_every``-th episode, ``greedy_reach_every``
    ``{episode: reach}``; ``env_options``: navigation options of the training
    environment, those but ``train_loop_guard`` of the evaluation's too); return a dict of
    the figures."""
    eval_opts = {k: v for k, v in (env_options or {}).items() if k != 'train_loop_guard'}
    eval_env = NavigationEnv(world_path(world), **eval_opts) if eval_opts else None

    def evaluate(model, **kw):
        return evaluate_greedy(model, world_path(world), starts, env=eval_env, **kw)

    overrides = {**({'targets': targets} if targets else {}), **(options or {})} or None
    schedule = None if epsilon is None else EpsilonSchedule(epsilon)
    reaches, every, eval_s = [], {}, [0.0]

    def on_episode(episode, learner, result):
        last = episodes - eval_last < episode < episodes
        periodic = eval_every and episode % eval_every == 0 and episode < episodes
        if last or periodic:
            t0 = time.perf_counter()
            reach = evaluate(learner).reached_fraction
            eval_s[0] += time.perf_counter() - t0
            if last:
                reaches.append(reach)
            if periodic:
                every[episode] = reach

    rows, learner, wall = train_headless(world, method, seed, episodes, overrides=overrides,
                                         schedule=schedule, kernel=kernel,
                                         env_options=env_options, on_episode=on_episode
                                         if eval_last > 1 or eval_every else None)
    wall -= eval_s[0]
    if save_dir:
        save_trained(save_dir, world, method, seed, learner)
    ev = evaluate(learner)
    extra = {}
    if loop_cells:
        extra['loop_guard'] = {
            str(cell): greedy_row(evaluate(learner, loop_cell=cell))
            for cell in loop_cells}
    if eval_every:
        extra['greedy_reach_every'] = {**every, episodes: ev.reached_fraction}
    if eval_last > 1:
        reaches.append(ev.reached_fraction)
        extra['greedy_reach_last'] = reaches
        extra['greedy_reach_mean_last'] = float(np.mean(reaches))
    if hasattr(getattr(learner, 'strategy', None), 'values_'):
        # the ceiling of the compression: greedy on the KBRL Q of the same transitions
        # (the RVM's values where that is unknown)
        learner.strategy._refit(learner)
        kb = evaluate(KBRLPolicy(learner.strategy.values_, learner))
        extra.update({'kbrl_q_greedy_reach': kb.reached_fraction,
                      'kbrl_q_within_10pct': kb.within_10pct})
    if variants:
        extra['refits'] = refit_variants(learner, world, starts, variants)
        extra['noise_var'] = (1.0 / learner.rvm.beta_) if learner.rvm.beta_ else None
    returns = [float(r['return']) for r in rows]
    steps = sum(int(r['steps']) for r in rows)
    last = rows[-100:]
    return {'world': world, 'method': method, 'targets': targets or 'default',
            'options': options or {}, 'kernel': kernel or {}, 'env_options': env_options or {},
            'epsilon': epsilon, 'seed': seed,
            'episodes': episodes, 'last50_return': float(np.mean(returns[-50:])),
            'last100_return': float(np.mean(returns[-100:])),
            'goals': int(sum(r['outcome'] == 'goal' for r in rows)),
            'last100_goals': int(sum(r['outcome'] == 'goal' for r in last)),
            'last100_collisions': float(np.mean([collisions(r) for r in last])),
            **greedy_row(ev), 'steps_per_s': steps / wall, 'wall_s': wall,
            'relevance_vectors': learner.relevance_vectors,
            **extra}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--worlds', nargs='+', default=list(ALL_WORLDS),
                    help='s1, s2, gen1..gen3 or task files')
    ap.add_argument('--methods', nargs='+', default=['rvmtd'])
    ap.add_argument('--targets', default=None, help="RVMTD target kind (e.g. 'kbrl')")
    ap.add_argument('--set', nargs='*', default=[], metavar='NAME=VALUE',
                    help='more learner options, VALUE as JSON or a plain string')
    ap.add_argument('--seeds', nargs='+', type=int, default=[0, 1])
    ap.add_argument('--episodes', type=int, default=100)
    ap.add_argument('--epsilon', type=float, default=None,
                    help="initial exploration rate (default the method's)")
    ap.add_argument('--jobs', type=int, default=1, help='runs at a time')
    ap.add_argument('--refits', nargs='*', default=[], metavar='VARIANT',
                    help="after training, greedy reach of other fits of RVMTD's own rows: "
                    "'rvm', 'rvm:NOISE_VAR', 'gp:NOISE_VAR'")
    ap.add_argument('--action-shift', type=float, default=None, metavar='METRES',
                    help="afterstate shift of the state kernel (default the preset's)")
    ap.add_argument('--shift-weight', type=float, default=None, metavar='W',
                    help='with --action-shift, the afterstate kernel weight W in (0, 1] '
                    'beside the product kernel (default 1: the afterstate kernel alone)')
    ap.add_argument('--action-kernel', type=float, nargs=5, default=None, metavar='K',
                    help='similarities of headings 0, 45, 90, 135, 180 degrees apart')
    ap.add_argument('--eval-last', type=int, default=1, metavar='K',
                    help='also the mean greedy reach of the models after each of the last K '
                    'episodes (a single model swings by 5-11 points from one to the next)')
    ap.add_argument('--eval-every', type=int, default=0, metavar='N',
                    help='also the greedy reach after every N-th episode (the reach of one '
                    'model plateaus and swings over training)')
    ap.add_argument('--loop-cells', type=float, nargs='*', default=[], metavar='M',
                    help='also the final greedy figures with the navigation option '
                    'loop_cell at each of these (0: none)')
    ap.add_argument('--train-loop-guard', action='store_true',
                    help='training episodes act through the loop guard as well (the '
                    'navigation option train_loop_guard)')
    ap.add_argument('--env', nargs='*', default=[], metavar='NAME=VALUE',
                    help='navigation environment options of training and evaluation, e.g. '
                    'reset_ring=false, VALUE as JSON or a plain string')
    ap.add_argument('--save-models', default=None, metavar='DIR',
                    help='save each trained model in DIR as WORLD_METHOD_sSEED.npz')
    ap.add_argument('--state-variance', type=float, default=None, metavar='M2',
                    help="the Gaussian state kernel's variance (default the preset's 1 m^2)")
    a = ap.parse_args()
    options = parse_set(a.set)
    env_options = {**parse_set(a.env), **({'train_loop_guard': True} if a.train_loop_guard
                                          else {})}
    kernel = {k: v for k, v in (('action_shift', a.action_shift),
                                ('action_similarities', a.action_kernel),
                                ('state_variance', a.state_variance),
                                ('shift_weight', a.shift_weight)) if v is not None}
    jobs = [(w, m, s, a.episodes, a.targets, 30, options, a.epsilon,
             tuple(a.refits) if m.startswith('rvmtd') else (), kernel or None,
             max(1, a.eval_last), max(0, a.eval_every), tuple(a.loop_cells), a.save_models,
             env_options or None)
            for w in a.worlds for m in a.methods for s in a.seeds]
    with ProcessPoolExecutor(max(1, min(a.jobs, len(jobs), os.cpu_count() or 1))) as pool:
        for out in pool.map(run, *zip(*jobs)):
            print(json.dumps(out), flush=True)


if __name__ == '__main__':
    limit_blas_threads()
    main()
