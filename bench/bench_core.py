"""Learners on the paper's tasks: RVMTD (both variants) against GPTD, over many seeds.

Prints, per task and method: episodes until the greedy policy is within reach of the
optimum (mountain car: at most 1.1 x 104 steps from the start, 104 being the minimum found
by search with the 0.999 velocity factor; cart pole: 1000 steps balanced), seeds that got
there, final dictionary size, relevance vectors, wall seconds per episode, and the ratio
RVMTD / GPTD of each figure. Run from the repo root:

    .venv/bin/python bench/bench_core.py --seeds 10 --episodes 100 --out runs/bench_core
"""

from __future__ import annotations

import argparse
import os
import time
from multiprocessing import Pool

from bench_nav import parse_set
from rvmtd_core.control import EpsilonSchedule
from rvmtd_core.experiment import run_seed
from rvmtd_core.presets import METHODS, PRESETS, preset_learner_opts
from rvmtd_core.results import merge_rows, read_results, summarise, write_results
from rvmtd_core.threads import limit_blas_threads


def _job(args):
    env, method, seed, episodes, options, epsilon, nu = args
    preset = PRESETS[env]
    eps0 = (0.0 if method == 'rvmtd' else 0.1) if epsilon is None else epsilon
    opts = dict(preset_learner_opts(preset, method),
                **(options if method.startswith('rvmtd') else {}))
    gamma = opts.pop('gamma', 0.99)  # --set gamma=G as well
    t0 = time.perf_counter()
    rows, _ = run_seed(preset, env, method, seed, episodes, gamma=gamma,
                       nu=preset.nu if nu is None else nu,
                       state_variances=preset.state_variances,
                       schedule=EpsilonSchedule(eps0, 0.9, 0.0), eval_every=1,
                       learner_opts=opts)
    return rows, time.perf_counter() - t0


def main():
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--seeds', type=int, default=10)
    p.add_argument('--episodes', type=int, default=100, help='mountain-car episodes')
    p.add_argument('--cart-episodes', type=int, default=30, help='cart-pole episodes')
    p.add_argument('--envs', nargs='+', default=['mountain-car', 'cart-pole'])
    p.add_argument('--methods', nargs='+', default=list(METHODS))
    p.add_argument('--workers', type=int, default=os.cpu_count() or 1)
    p.add_argument('--out', default='runs/bench_core')
    p.add_argument('--epsilon', type=float, default=None,
                   help="the first episode's epsilon, decaying 0.9 per episode (default: 0 "
                        'for rvmtd, which explores by optimism where the task has a bound, '
                        '0.1 for the others)')
    p.add_argument('--nu', type=float, default=None,
                   help="the ALD threshold (default: the task's, as the paper's)")
    p.add_argument('--set', nargs='*', default=[], metavar='NAME=VALUE',
                   help='RVMTD options to change, VALUE as JSON or a plain string')
    p.add_argument('--from-csv', default=None,
                   help="only print the tables for an earlier run's results.csv")
    a = p.parse_args()
    if a.from_csv:
        report(summarise(read_results(a.from_csv)), a.envs)
        return
    options = parse_set(a.set)
    jobs = [(env, m, s, a.episodes if env == 'mountain-car' else a.cart_episodes, options,
             a.epsilon, a.nu)
            for env in a.envs for m in a.methods for s in range(a.seeds)]
    os.makedirs(a.out, exist_ok=True)
    rows = []
    with Pool(a.workers) as pool:
        for r, wall in pool.imap_unordered(_job, jobs):
            rows = merge_rows(rows, r)
            write_results(os.path.join(a.out, 'results.csv'), rows)
            print(f'  done {r[0]["env"]} {r[0]["method"]} seed {r[0]["seed"]}: {wall:.1f} s',
                  flush=True)
    report(summarise(rows), a.envs)


def report(summary, envs):
    print()
    hdr = (f'{"task/method":28s} {"solved":>7s} {"med ep":>7s} {"dict":>6s} {"RVs":>6s} '
           f'{"s/ep":>7s} {"last10 steps":>13s} {"greedy ok last10":>17s}')
    print(hdr)
    for key, s in summary.items():
        if key.startswith('_'):
            continue
        med = s['median_episodes_to_solved']
        ok = s['greedy_solved_last10']
        ok = '-' if ok is None else f'{ok:.2f}'
        rv = s['relevance_vectors']
        print(f'{key:28s} {s["seeds_solved"]:>3d}/{s["seeds"]:<3d} '
              f'{"-" if med is None else f"{med:.0f}":>7s} {s["dictionary_size"]:6.0f} '
              f'{"-" if rv is None else f"{rv:.0f}":>6s} {s["wall_s_per_episode"]:7.3f} '
              f'{s["mean_steps_last10"]:13.1f} '
              f'{ok:>17s}')
    print('\nratios against gptd (same task):')
    for env in envs:
        g = summary.get(f'{env}/gptd')
        if not g:
            continue
        for m in ('rvmtd', 'rvmtd-paper'):
            s = summary.get(f'{env}/{m}')
            if not s:
                continue
            ratio = {
                'dictionary': s['dictionary_size'] / g['dictionary_size'],
                'wall_s_per_episode': s['wall_s_per_episode'] / g['wall_s_per_episode'],
                'seeds_solved': (s['seeds_solved'], g['seeds_solved']),
            }
            if s['median_episodes_to_solved'] and g['median_episodes_to_solved']:
                ratio['episodes_to_solved'] = (s['median_episodes_to_solved']
                                               / g['median_episodes_to_solved'])
            print(f'  {env} {m}/gptd: ' + ', '.join(
                f'{k} {v:.2f}' if isinstance(v, float) else f'{k} {v[0]} vs {v[1]}'
                for k, v in ratio.items()))


if __name__ == '__main__':
    limit_blas_threads()
    main()
