"""Write the format-1 model files under ``test/data/v1/`` and what they must give once loaded.

The files in that folder were written by this script at commit a2bc55d, the last version
whose model files have format version 1: ``test_persistence`` checks that every later version
still loads them to the same values. Run again with a later version, it writes that
version's files instead, so it is kept for the record of how they were made, not to be rerun:

    .venv/bin/python test/data/make_v1_models.py

Per model ``NAME.npz`` it writes ``NAME.expected.npz``: a grid of states, ``Q`` on them with
and without optimism, the predictive mean and std of a few pairs, and ``Q`` again after one
more hand-made (cut-off) episode fed to the loaded learner, so that loading must restore the
learning state too, not only what predicts.
"""

from __future__ import annotations

import os

import numpy as np
from rvmtd_core.control import run_episode
from rvmtd_core.envs import MountainCarEnv
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, compass_action_kernel
from rvmtd_core.persistence import load_model, save_model
from rvmtd_core.presets import PRESETS, make_learner
from rvmtd_core.rvmtd import RVMTD

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'v1')


def continue_episode(learner, low, high, steps=12, seed=7):
    """Feed ``learner`` one hand-made cut-off episode (test_persistence has a copy)."""
    rng = np.random.default_rng(seed)
    S = low + (high - low) * rng.random((steps + 1, low.size))
    A = rng.integers(0, learner.n_actions, steps + 1)
    R = -rng.random(steps)
    learner.begin_episode()
    for t in range(steps):
        learner.update(S[t], A[t], R[t], S[t + 1], A[t + 1], False)
    learner.end_episode()


def record(name, learner, low, high):
    path = os.path.join(HERE, name + '.npz')
    save_model(path, learner, extra={'episode': learner.episodes_, 'note': name})
    loaded, _ = load_model(path)
    rng = np.random.default_rng(1)
    states = low + (high - low) * rng.random((40, low.size))
    actions = rng.integers(0, learner.n_actions, 40)
    mean, std = loaded.predict(states, actions, return_std=True)
    q_explore = loaded.q_values_batch(states, explore=True)
    q_greedy = loaded.q_values_batch(states, explore=False)
    continue_episode(loaded, low, high)
    np.savez(os.path.join(HERE, name + '.expected.npz'), states=states, actions=actions,
             q_explore=q_explore, q_greedy=q_greedy, mean=mean, std=std,
             q_after=loaded.q_values_batch(states, explore=False),
             dictionary_size=learner.dictionary_size, episodes=learner.episodes_,
             low=low, high=high)
    print(f'{name}: dictionary {learner.dictionary_size}, '
          f'{os.path.getsize(path)} bytes')


def s1_joint():
    from rvmtd_ros.nav_env import NavigationEnv

    env = NavigationEnv('s1', max_steps=25)
    kernel = StateActionKernel(GaussianKernel((1.0, 1.0)), compass_action_kernel())
    learner = make_learner('rvmtd', kernel, 0.1, 0.99, optimistic_value=0.0, refit_every=1,
                           targets='joint')
    rng = np.random.default_rng(3)
    for ep in range(2):
        run_episode(env, learner, rng, 0.0, seed=300 + ep)
    x0, y0, x1, y1 = env.occ_map.extent
    return learner, np.array([x0, y0]), np.array([x1, y1])


def _mountain_car(learner, episodes=2, max_steps=120):
    env = MountainCarEnv(max_steps=max_steps)
    rng = np.random.default_rng(5)
    for ep in range(episodes):
        run_episode(env, learner, rng, 0.1, seed=ep)
    return learner, np.array([-1.2, -0.07]), np.array([0.6, 0.07])


def _mc_kernel():
    preset = PRESETS['mountain-car']
    return StateActionKernel(GaussianKernel(preset.state_variances),
                             preset.action_kernel(MountainCarEnv()))


def main():
    os.makedirs(HERE, exist_ok=True)
    record('s1-rvmtd-joint', *s1_joint())
    record('mc-rvmtd-paper', *_mountain_car(
        make_learner('rvmtd-paper', _mc_kernel(), 0.01, optimistic_value=0.0)))
    record('mc-rvmtd-lambda-mean', *_mountain_car(
        RVMTD(_mc_kernel(), 0.01, 0.99, optimistic_value=0.0, refit_every=30,
              prior_mean='mean')))
    record('mc-gptd', *_mountain_car(make_learner('gptd', _mc_kernel(), 0.01)))


if __name__ == '__main__':
    main()
