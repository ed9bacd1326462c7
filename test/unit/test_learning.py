import numpy as np
from rvmtd_core.control import run_episode
from rvmtd_core.envs import MountainCarEnv
from rvmtd_core.experiment import PRESETS, make_learner
from rvmtd_core.kernels import GaussianKernel, StateActionKernel


def _learn(method, episodes, seed, epsilon):
    preset = PRESETS['mountain-car']
    env = MountainCarEnv()
    kernel = StateActionKernel(GaussianKernel(preset.state_variances), preset.action_kernel(env))
    L = make_learner(method, kernel, preset.nu, optimistic_value=preset.optimistic_value)
    rng = np.random.default_rng(seed)
    return [run_episode(env, L, rng, epsilon * 0.9 ** e).steps for e in range(episodes)], L


def test_rvmtd_improves_on_mountain_car():
    steps, L = _learn('rvmtd', 14, seed=0, epsilon=0.0)
    assert np.mean(steps[-4:]) < 0.6 * steps[0]
    assert L.relevance_vectors < L.dictionary_size


def test_gptd_improves_on_mountain_car():
    steps, _ = _learn('gptd', 12, seed=0, epsilon=0.0)
    assert np.mean(steps[-4:]) < 0.6 * steps[0]
