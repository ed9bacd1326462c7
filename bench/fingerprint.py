"""Learning fingerprints: what a refactor must leave unchanged, bit for bit.

Trains a few short fixed-seed runs (mountain car, cart pole, S1 headless with every method,
and optionally S1 over ROS in lockstep) and prints, per run, each episode's steps and
return, the final dictionary and relevance-vector counts, and two digests of the learned
``Q`` on a fixed grid of states: ``exact`` (the float64 bytes) and ``1e-6`` (rounded).
Run it before and after a change and compare the outputs (``diff``):

    .venv/bin/python bench/fingerprint.py > before.txt
    # change the code
    .venv/bin/python bench/fingerprint.py > after.txt && diff before.txt after.txt

``--only PATTERN`` keeps the cases whose name contains it; ``--ros`` adds the over-ROS run.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile

import numpy as np
from rvmtd_core import experiment as core
from rvmtd_core import presets, results
from rvmtd_core.persistence import load_model
from rvmtd_core.threads import limit_blas_threads

# name, env, method, episodes, learner option overrides
CASES = (
    ('mc-rvmtd', 'mountain-car', 'rvmtd', 4, {}),
    ('mc-rvmtd-paper', 'mountain-car', 'rvmtd-paper', 3, {}),
    ('mc-gptd', 'mountain-car', 'gptd', 3, {}),
    ('cp-rvmtd', 'cart-pole', 'rvmtd', 4, {}),
    ('cp-gptd', 'cart-pole', 'gptd', 4, {}),
    ('s1-rvmtd-joint', 'nav-s1', 'rvmtd', 6, {}),
    ('s1-rvmtd-lambda', 'nav-s1', 'rvmtd', 4, {'targets': 'lambda'}),
    ('s1-rvmtd-paper', 'nav-s1', 'rvmtd-paper', 4, {}),
    ('s1-gptd', 'nav-s1', 'gptd', 6, {}),
)


def _digest(Q):
    exact = hashlib.sha256(np.ascontiguousarray(Q, dtype=np.float64).tobytes()).hexdigest()
    rounded = hashlib.sha256(np.round(Q, 6).tobytes()).hexdigest()
    return exact[:16], rounded[:16]


def _grid(learner, env):
    low = np.asarray(env.observation_space.low, dtype=float)
    high = np.asarray(env.observation_space.high, dtype=float)
    low = np.where(np.isfinite(low), low, -1.0)
    high = np.where(np.isfinite(high), high, 1.0)
    rng = np.random.default_rng(12345)
    return low + (high - low) * rng.random((64, low.size))


def _print(name, rows, learner, states):
    eps = ' '.join(f'{r["steps"]}:{float(r["return"]):g}' for r in rows)
    exact, rounded = _digest(learner.q_values_batch(states, explore=False))
    print(f'{name}: episodes {eps}')
    print(f'{name}: dictionary {learner.dictionary_size} relevance_vectors '
          f'{learner.relevance_vectors} Q exact {exact} Q 1e-6 {rounded}', flush=True)


def run_case(name, env_name, method, episodes, overrides, seed=3):
    from rvmtd_ros import experiment as nav

    preset = nav.get_preset(env_name)
    opts = {**presets.preset_learner_opts(preset), **overrides}
    rows, learner = core.run_seed(preset, env_name, method, seed, episodes, learner_opts=opts)
    _print(name, rows, learner, _grid(learner, preset.make_env()))


def run_ros(episodes=3, seed=3):
    out = tempfile.mkdtemp(prefix='fingerprint_ros_')
    bindir = os.path.dirname(sys.executable)
    subprocess.run([os.path.join(bindir, 'rvmtd-train'), '--world', 's1', '--method', 'rvmtd',
                    '--episodes', str(episodes), '--seed', str(seed), '--out', out,
                    '--no-bag'], check=True, stdout=subprocess.DEVNULL)
    rows = results.read_results(os.path.join(out, 'results.csv'))
    learner, _ = load_model(os.path.join(out, 'model.npz'))
    from rvmtd_ros.nav_env import NavigationEnv

    _print('s1-ros-rvmtd', rows, learner, _grid(learner, NavigationEnv('s1')))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--only', default='', help='run the cases whose name contains this')
    ap.add_argument('--ros', action='store_true', help='also a short S1 run over ROS')
    a = ap.parse_args()
    for case in CASES:
        if a.only in case[0]:
            run_case(*case)
    if a.ros:
        run_ros()


if __name__ == '__main__':
    limit_blas_threads()
    main()
