"""One headless navigation run per (world, method, seed, target option), printed as a JSON
line: last-50 mean return, goals in training, greedy reach from the 30 evaluation starts and
compass steps per second. For comparing learner options (``--targets``) on the same seeds.

    .venv/bin/python bench/bench_targets.py --worlds s1 s2 --methods rvmtd gptd --seeds 0 1 2
    .venv/bin/python bench/bench_targets.py --worlds s1 --methods rvmtd --targets kbrl
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from bench_nav import train_headless
from rvmtd_core.kbrl import KBRLPolicy
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.evaluate import evaluate_greedy


def run(world, method, seed, episodes, targets=None, starts=30, options=None):
    """Train and evaluate one seed (``options``: more learner options); return a dict of
    the figures."""
    overrides = {**({'targets': targets} if targets else {}), **(options or {})} or None
    rows, learner, wall = train_headless(world, method, seed, episodes, overrides=overrides)
    ev = evaluate_greedy(learner, world, starts)
    extra = {}
    if hasattr(getattr(learner, 'strategy', None), 'values_'):
        # the ceiling of the compression: greedy on the KBRL Q of the same transitions
        # (the RVM's values where that is unknown)
        learner.strategy._refit(learner)
        kb = evaluate_greedy(KBRLPolicy(learner.strategy.values_, learner), world,
                             starts)
        extra = {'kbrl_q_greedy_reach': kb.reached_fraction,
                 'kbrl_q_within_10pct': kb.within_10pct}
    returns = [float(r['return']) for r in rows]
    steps = sum(int(r['steps']) for r in rows)
    return {'world': world, 'method': method, 'targets': targets or 'default',
            'options': options or {}, 'seed': seed,
            'episodes': episodes, 'last50_return': float(np.mean(returns[-50:])),
            'goals': int(sum(r['outcome'] == 'goal' for r in rows)),
            'greedy_reach': ev.reached_fraction, 'within_10pct': ev.within_10pct,
            'steps_per_s': steps / wall, 'wall_s': wall,
            'relevance_vectors': learner.relevance_vectors,
            **extra}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--worlds', nargs='+', default=['s1', 's2'])
    ap.add_argument('--methods', nargs='+', default=['rvmtd'])
    ap.add_argument('--targets', default=None, help="RVMTD target kind (e.g. 'kbrl')")
    ap.add_argument('--set', nargs='*', default=[], metavar='NAME=VALUE',
                    help='more learner options, VALUE as JSON or a plain string')
    ap.add_argument('--seeds', nargs='+', type=int, default=[0, 1])
    ap.add_argument('--episodes', type=int, default=100)
    a = ap.parse_args()
    options = {}
    for item in a.set:
        name, _, value = item.partition('=')
        try:
            options[name] = json.loads(value)
        except json.JSONDecodeError:
            options[name] = value
    for world in a.worlds:
        for method in a.methods:
            for seed in a.seeds:
                print(json.dumps(run(world, method, seed, a.episodes, a.targets,
                                     options=options)), flush=True)


if __name__ == '__main__':
    limit_blas_threads()
    main()
