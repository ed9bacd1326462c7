"""Headless navigation training speed of this tree against another commit, in one command.

Extracts ``--base`` (a commit, default the first parent of HEAD) with ``git archive`` and
trains GPTD and RVMTD on ``--world`` headless in both trees alternately, ``--rounds`` times,
each run ``run_seed`` over ``--seeds`` x ``--episodes`` with the task's settings; prints
compass steps/s per tree and run, the steps each took (equal steps: the same learning), and
the medians' ratios. Run from the repository root:

    .venv/bin/python bench/bench_headless_ab.py --base f46e41a --world s1

``--set NAME=VALUE ...`` trains both trees with those learner options over the task's.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from bench_nav import parse_set

# One run in a child interpreter whose PYTHONPATH is the tree; written for both the
# presets of today and those of trees from before rvmtd_core.presets existed.
CHILD = r"""
import json, sys, time
from rvmtd_core import experiment as core
from rvmtd_core.control import EpsilonSchedule
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros import experiment as nav
limit_blas_threads()
if hasattr(nav, 'register'):
    nav.register()
    get = core.get_preset
else:
    get = nav.get_preset
method, world, episodes = sys.argv[1], sys.argv[2], int(sys.argv[3])
options = json.loads(sys.argv[4])
seeds = [int(s) for s in sys.argv[5:]]
env_name = f'nav-{world}'
preset = get(env_name)
steps = wall = 0
for seed in seeds:
    t0 = time.perf_counter()
    rows, _ = core.run_seed(preset, env_name, method, seed, episodes, gamma=0.99,
                            nu=preset.nu, state_variances=preset.state_variances,
                            schedule=EpsilonSchedule(core.default_epsilon(method), 0.9, 0.0),
                            eval_every=0,
                            learner_opts={**core.preset_learner_opts(preset), **options})
    wall += time.perf_counter() - t0
    steps += sum(int(r['steps']) for r in rows)
import rvmtd_core
print(steps, steps / wall, rvmtd_core.__file__)
"""


def _run(tree, method, world, episodes, seeds, options):
    env = dict(os.environ, PYTHONPATH=tree)
    # cwd = the tree too: ``python -c`` puts the working directory first on sys.path
    out = subprocess.run([sys.executable, '-c', CHILD, method, world, str(episodes),
                          json.dumps(options), *map(str, seeds)], env=env, cwd=tree,
                         capture_output=True, text=True, check=True).stdout.split()
    if not out[2].startswith(tree):
        raise RuntimeError(f'the run meant for {tree} imported {out[2]}')
    return int(out[0]), float(out[1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--base', default='HEAD~1')
    ap.add_argument('--world', default='s1', choices=('s1', 's2'))
    ap.add_argument('--methods', nargs='+', default=['gptd', 'rvmtd'])
    ap.add_argument('--episodes', type=int, default=10)
    ap.add_argument('--seeds', type=int, nargs='+', default=[1, 2])
    ap.add_argument('--rounds', type=int, default=2)
    ap.add_argument('--set', nargs='*', default=[], metavar='NAME=VALUE',
                    help="learner options over the task's, in both trees (e.g. "
                    'explore_values=cells explore_cell=0.25)')
    a = ap.parse_args()
    options = parse_set(a.set)
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    base = tempfile.mkdtemp(prefix='bench_ab_base_')
    archive = subprocess.run(['git', '-C', here, 'archive', a.base], capture_output=True,
                             check=True).stdout
    subprocess.run(['tar', '-x', '-C', base], input=archive, check=True)
    rates = {}
    for r in range(a.rounds):
        for name, tree in (('base', base), ('this', here)):
            for method in a.methods:
                steps, rate = _run(tree, method, a.world, a.episodes, a.seeds, options)
                rates.setdefault((name, method), []).append(rate)
                print(f'round {r} {name:4s} ({a.base if name == "base" else "this tree"}) '
                      f'{method}: {steps} compass steps, {rate:.1f} per second', flush=True)
    for method in a.methods:
        b, t = np.median(rates[('base', method)]), np.median(rates[('this', method)])
        print(f'{method}: median {b:.1f} -> {t:.1f} compass steps/s, ratio {t / b:.2f}')
    if {'gptd', 'rvmtd'} <= set(a.methods):
        print(f'rvmtd / gptd in this tree: '
              f'{np.median(rates[("this", "rvmtd")]) / np.median(rates[("this", "gptd")]):.2f}')


if __name__ == '__main__':
    main()
