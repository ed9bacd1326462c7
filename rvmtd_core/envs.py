"""The paper's benchmark tasks (Sec. 4.1) behind the Gymnasium API."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class MountainCarEnv(gym.Env):
    """Mountain car as in the paper's Sec. 4.1 (the ucm.es simulator family).

    ============  ===============  ==========================
    observation   range            meaning
    ============  ===============  ==========================
    0 position    [-1.5, 0.5]      along the road (unitless)
    1 velocity    [-0.07, 0.07]    per step
    ============  ===============  ==========================

    **Actions** ``Discrete(3)``: index 0, 1, 2 is throttle -1, 0, +1.

    **Dynamics**: ``v' = f (v + 0.001 a - 0.0025 cos(3 p))`` clipped to [-0.07, 0.07], then
    ``p' = p + v'``; at the left wall (``p' < -1.5``) ``p' = -1.5, v' = 0``. ``f`` is
    ``velocity_factor``: 0.999 by default, as in the paper's source simulator; 1.0 gives
    Sutton & Barto's version.

    **Reward** -1 per step. **Start** ``(-0.5, 0)``. **Termination**: position >= 0.5.
    **Truncation**: after ``max_steps`` (1000) steps.

    The minimum number of steps from the start is 104 with the 0.999 factor and 102
    without (found by search).
    """

    metadata = {'render_modes': []}
    MIN_POSITION, MAX_POSITION, GOAL = -1.5, 0.5, 0.5
    MAX_SPEED = 0.07
    OPTIMAL_STEPS = {0.999: 104, 1.0: 102}

    def __init__(self, velocity_factor=0.999, max_steps=1000, start=(-0.5, 0.0)):
        self.velocity_factor = float(velocity_factor)
        self.max_steps = int(max_steps)
        self.start = np.asarray(start, dtype=float)
        self.observation_space = spaces.Box(
            np.array([self.MIN_POSITION, -self.MAX_SPEED], dtype=np.float64),
            np.array([self.MAX_POSITION, self.MAX_SPEED], dtype=np.float64),
            dtype=np.float64,
        )
        self.action_space = spaces.Discrete(3)
        self.state = self.start.copy()
        self._t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.start.copy()
        self._t = 0
        return self.state.copy(), {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f'action must be 0, 1 or 2, got {action!r}')
        p, v = self.state
        throttle = int(action) - 1
        v = self.velocity_factor * (v + 0.001 * throttle - 0.0025 * math.cos(3 * p))
        v = min(max(v, -self.MAX_SPEED), self.MAX_SPEED)
        p = p + v
        if p < self.MIN_POSITION:
            p, v = self.MIN_POSITION, 0.0
        p = min(p, self.MAX_POSITION)
        self.state = np.array([p, v])
        self._t += 1
        terminated = bool(p >= self.GOAL)
        truncated = bool(not terminated and self._t >= self.max_steps)
        return self.state.copy(), -1.0, terminated, truncated, {}


class CartPoleEnv(gym.Env):
    """Cart pole as in the paper's Sec. 4.1 (the ucm.es simulator family).

    ============  =========================  ====================
    observation   range                      meaning
    ============  =========================  ====================
    0 x           [-4, 4] m                  cart position
    1 x_dot       unbounded, m/s             cart velocity
    2 theta       [-pi/4, pi/4] rad          pole angle
    3 theta_dot   unbounded, rad/s           pole angular velocity
    ============  =========================  ====================

    **Actions** ``Discrete(21)``: index ``i`` applies force ``i - 10`` N (-10 .. 10).

    **Dynamics**: g = 9.8, cart 1.0 kg, pole 0.1 kg, half-length 0.5 m, Euler steps of
    0.02 s with positions updated from the old velocities:
    ``temp = (F + 0.05 theta_dot^2 sin theta) / 1.1``,
    ``theta_acc = (g sin theta - cos theta temp) / (0.5 (4/3 - 0.1 cos^2 theta / 1.1))``,
    ``x_acc = temp - 0.05 theta_acc cos theta / 1.1``.

    **Reward** ``10 - 10 |10 theta|^2 - 5 |x| - 10 theta_dot`` (signed ``theta_dot``, as
    printed in the paper); on failure ``-10000 - 50 |x| - 100 |theta|`` instead, as in the
    source simulator. **Start** ``(0, 0, 0, 0.01)``. **Termination**: ``|x| > 4`` or
    ``|theta| > 45`` degrees. **Truncation**: after ``max_steps`` (1000) steps.
    """

    metadata = {'render_modes': []}
    GRAVITY, MASS_CART, MASS_POLE, HALF_LENGTH, DT = 9.8, 1.0, 0.1, 0.5, 0.02
    X_LIMIT, THETA_LIMIT = 4.0, math.radians(45.0)
    FORCES = np.arange(-10, 11, dtype=float)

    def __init__(self, max_steps=1000, start=(0.0, 0.0, 0.0, 0.01), failure_reward=True):
        self.max_steps = int(max_steps)
        self.start = np.asarray(start, dtype=float)
        self.failure_reward = bool(failure_reward)
        high = np.array([self.X_LIMIT * 2, np.inf, self.THETA_LIMIT * 2, np.inf])
        self.observation_space = spaces.Box(-high, high, dtype=np.float64)
        self.action_space = spaces.Discrete(self.FORCES.size)
        self.state = self.start.copy()
        self._t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.start.copy()
        self._t = 0
        return self.state.copy(), {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f'action must be an integer in 0..20, got {action!r}')
        x, x_dot, theta, theta_dot = self.state
        force = self.FORCES[int(action)]
        total = self.MASS_CART + self.MASS_POLE
        pml = self.MASS_POLE * self.HALF_LENGTH  # 0.05
        sin, cos = math.sin(theta), math.cos(theta)
        temp = (force + pml * theta_dot**2 * sin) / total
        theta_acc = (self.GRAVITY * sin - cos * temp) / (
            self.HALF_LENGTH * (4.0 / 3.0 - self.MASS_POLE * cos**2 / total))
        x_acc = temp - pml * theta_acc * cos / total
        x = x + self.DT * x_dot
        x_dot = x_dot + self.DT * x_acc
        theta = theta + self.DT * theta_dot
        theta_dot = theta_dot + self.DT * theta_acc
        self.state = np.array([x, x_dot, theta, theta_dot])
        self._t += 1
        failed = abs(x) > self.X_LIMIT or abs(theta) > self.THETA_LIMIT
        if failed and self.failure_reward:
            reward = -10000.0 - 50.0 * abs(x) - 100.0 * abs(theta)
        else:
            reward = 10.0 - 10.0 * (10.0 * theta) ** 2 - 5.0 * abs(x) - 10.0 * theta_dot
        truncated = bool(not failed and self._t >= self.max_steps)
        return self.state.copy(), float(reward), bool(failed), truncated, {}
