"""Navigation training speed and learning, headless against over ROS in lockstep.

Runs the same task (world, method, seeds, episodes) headless (``rvmtd-experiment --env
nav-<world>``) and over ROS (``rvmtd-train``: simulator, learner and recorder processes),
in this one command, and prints compass steps per second of each, their ratio, and the
mean return of the last episodes. Run from the repo root:

    .venv/bin/python bench/bench_train.py --world s1 --episodes 10 --seeds 1
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np
from rvmtd_core.results import read_results


def _rate(rows):
    steps = sum(int(r['steps']) for r in rows)
    wall = sum(float(r['wall_s']) for r in rows)
    return steps / wall if wall else float('nan'), steps


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--world', default='s1')
    ap.add_argument('--method', default='rvmtd')
    ap.add_argument('--episodes', type=int, default=10)
    ap.add_argument('--seeds', type=int, default=1)
    ap.add_argument('--out', default=None)
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix='bench_train_')
    bindir = os.path.dirname(sys.executable)
    head = os.path.join(out, 'headless')
    subprocess.run([os.path.join(bindir, 'rvmtd-experiment'), '--env', f'nav-{a.world}',
                    '--method', a.method, '--episodes', str(a.episodes), '--seeds',
                    str(a.seeds), '--out', head, '--eval-every', '0', '--no-plots',
                    '--no-progress'], check=True, stdout=subprocess.DEVNULL)
    ros_rows = []
    for seed in range(a.seeds):
        d = os.path.join(out, f'ros_seed{seed}')
        subprocess.run([os.path.join(bindir, 'rvmtd-train'), '--world', a.world, '--method',
                        a.method, '--episodes', str(a.episodes), '--seed', str(seed),
                        '--out', d], check=True, stdout=subprocess.DEVNULL)
        ros_rows += read_results(os.path.join(d, 'results.csv'))
    head_rows = read_results(os.path.join(head, 'results.csv'))
    h_rate, h_steps = _rate(head_rows)
    r_rate, r_steps = _rate(ros_rows)
    last = max(1, a.episodes // 3)
    for name, rows, rate, steps in (('headless', head_rows, h_rate, h_steps),
                                    ('ROS lockstep', ros_rows, r_rate, r_steps)):
        by_seed = {}
        for r in rows:
            by_seed.setdefault(r['seed'], []).append(float(r['return']))
        tail = np.mean([np.mean(v[-last:]) for v in by_seed.values()])
        print(f'{name:13s} {rate:7.1f} compass steps/s over {steps} steps; mean return of '
              f'the last {last} episodes {tail:.0f}')
    print(f'ROS / headless speed ratio: {r_rate / h_rate:.2f}   (files in {out})')


if __name__ == '__main__':
    main()
