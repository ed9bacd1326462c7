import numpy as np
import pytest
from rvmtd_core.control import run_episode
from rvmtd_core.envs import MountainCarEnv
from rvmtd_core.kernels import GaussianKernel, StateActionKernel
from rvmtd_core.presets import PRESETS, make_learner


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


def test_masked_actions_are_never_chosen():
    from rvmtd_core.control import allowed_actions, select_action

    class Flat:
        n_actions = 4

        def q_values(self, s, explore=True):
            return np.array([0.0, 5.0, 1.0, 0.0])

    rng = np.random.default_rng(0)
    mask = np.array([1, 0, 1, 0], dtype=np.int8)
    assert select_action(Flat(), [0.0], 0.0, rng, mask=mask) == 2  # best allowed
    picks = {select_action(Flat(), [0.0], 1.0, rng, mask=mask) for _ in range(200)}
    assert picks == {0, 2}  # exploration too
    assert select_action(Flat(), [0.0], 0.0, rng) == 1
    # a mask allowing nothing allows everything: a boxed-in robot still acts
    assert allowed_actions(np.zeros(4), 4).all()
    with pytest.raises(ValueError, match='action_mask'):
        allowed_actions(np.ones(3), 4)
