"""Where a compass step's time goes, headless: sensing, physics, controller, ALD,
statistics, RVM fit, action choice.

Trains one seed headless (``rvmtd-experiment --env nav-<world>``'s settings) under cProfile
and prints, per part, the cumulative seconds of the functions that make it up, as a share
of the run and per compass step. Parts overlap where one calls another (the mask reads
the sensors), so shares need not add to 100%.

    .venv/bin/python bench/profile_step.py --world s1 --method rvmtd --episodes 10
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

from rvmtd_core import experiment as core
from rvmtd_core.threads import limit_blas_threads

# part -> (file suffix, function name) of the functions whose cumulative time it is
PARTS = {
    'sensing (ray casts)': [('sensors.py', 'laser'), ('sensors.py', 'sonar')],
    'physics': [('world.py', 'step')],
    'controller + obstacle check': [('task.py', 'update'), ('task.py', 'obstacle_ahead')],
    'action mask': [('agent.py', 'mask'), ('nav_env.py', 'allowed_headings')],
    'ALD dictionary': [('dictionary.py', 'observe')],
    'learner update (all)': [('rvmtd.py', 'update'), ('gptd.py', 'update')],
    'learner episode end (all)': [('rvmtd.py', 'end_episode'), ('gptd.py', 'end_episode')],
    'RVM fit': [('sparse_bayes.py', 'fit_gram'), ('sparse_bayes.py', 'fit')],
    # the O(k^2 M) matrix products after each noise re-estimate: BLAS-bound, so what a
    # compiled iteration loop could not shorten
    'of which refactors (BLAS)': [('sparse_bayes.py', 'refactor')],
    'of which selections': [('sparse_bayes.py', 'select'), ('sparse_bayes.py', 'select_direct')],
    'action choice (Q values)': [('control.py', 'select_action')],
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--world', default='s1')
    ap.add_argument('--method', default='rvmtd')
    ap.add_argument('--episodes', type=int, default=10)
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--top', type=int, default=0, help='also print the N costliest functions')
    a = ap.parse_args()
    from rvmtd_ros import experiment as nav

    env_name = f'nav-{a.world}'
    preset = nav.get_preset(env_name)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    rows, _ = core.run_seed(preset, env_name, a.method, a.seed, a.episodes)
    prof.disable()
    wall = time.perf_counter() - t0
    steps = sum(int(r['steps']) for r in rows)
    stats = pstats.Stats(prof)
    print(f'{a.method} on {a.world}, seed {a.seed}, {a.episodes} episodes: {steps} compass '
          f'steps in {wall:.1f} s under the profiler ({steps / wall:.1f} steps/s)')
    for part, keys in PARTS.items():
        cum = 0.0
        for (file, _, name), (_, _, _, ct, _) in stats.stats.items():
            if any(file.endswith(f) and name == n for f, n in keys):
                cum += ct
        print(f'  {part:30s} {cum:7.2f} s  {cum / wall:6.1%}  {1000 * cum / steps:7.2f} ms/step')
    if a.top:
        stats.sort_stats('tottime').print_stats(a.top)


if __name__ == '__main__':
    limit_blas_threads()
    main()
