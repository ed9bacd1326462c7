import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from rvmtd_core.envs import CartPoleEnv, MountainCarEnv


@pytest.mark.parametrize('make', [MountainCarEnv, CartPoleEnv])
def test_gymnasium_env_checker(make):
    check_env(make(), skip_render_check=True)


def test_mountain_car_step_by_hand():
    env = MountainCarEnv()
    env.reset()
    s, r, term, trunc, _ = env.step(2)
    v = 0.999 * (0.0 + 0.001 - 0.0025 * math.cos(3 * -0.5))
    assert s == pytest.approx([-0.5 + v, v], abs=1e-15)
    assert (r, term, trunc) == (-1.0, False, False)
    env_sb = MountainCarEnv(velocity_factor=1.0)
    env_sb.reset()
    assert env_sb.step(2)[0][1] == pytest.approx(v / 0.999)


def test_mountain_car_left_wall_and_goal():
    env = MountainCarEnv(start=(-1.49, -0.07))
    env.reset()
    s = env.step(0)[0]
    assert s.tolist() == [-1.5, 0.0]
    env = MountainCarEnv(start=(0.49, 0.07))
    env.reset()
    assert env.step(2)[2] is True


def test_mountain_car_bang_bang_reaches_the_goal_and_truncates_otherwise():
    env = MountainCarEnv()
    env.reset()
    steps, done = 0, False
    while not done:
        s = env.state
        _, _, term, trunc, _ = env.step(2 if s[1] >= 0 else 0)
        steps += 1
        done = term or trunc
    assert term and steps >= 104
    env.reset()
    for _ in range(999):
        assert not env.step(1)[3]
    assert env.step(1)[3]


def test_cart_pole_step_by_hand():
    env = CartPoleEnv()
    env.reset()
    s, r, term, trunc, _ = env.step(20)  # +10 N
    theta, theta_dot, F = 0.0, 0.01, 10.0
    temp = (F + 0.05 * theta_dot ** 2 * math.sin(theta)) / 1.1
    th_acc = (9.8 * math.sin(theta) - math.cos(theta) * temp) / (
        0.5 * (4 / 3 - 0.1 * math.cos(theta) ** 2 / 1.1))
    x_acc = temp - 0.05 * th_acc * math.cos(theta) / 1.1
    expected = [0.0, 0.02 * x_acc, 0.02 * theta_dot, theta_dot + 0.02 * th_acc]
    assert s == pytest.approx(expected, abs=1e-15)
    assert r == pytest.approx(10 - 10 * (10 * s[2]) ** 2 - 5 * abs(s[0]) - 10 * s[3])
    assert not term and not trunc


def test_cart_pole_failure_reward():
    env = CartPoleEnv(start=(0.0, 0.0, 0.78, 1.0))
    env.reset()
    s, r, term, _, _ = env.step(10)
    assert term
    assert r == pytest.approx(-10000 - 50 * abs(s[0]) - 100 * abs(s[2]))


@pytest.mark.parametrize('make', [MountainCarEnv, CartPoleEnv])
def test_rollouts_repeat_under_a_seed(make):
    def rollout(seed):
        env = make()
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        return np.array([env.step(int(rng.integers(env.action_space.n)))[0]
                         for _ in range(50)])

    assert np.array_equal(rollout(7), rollout(7))
    assert not np.array_equal(rollout(7), rollout(8))
