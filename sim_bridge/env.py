"""A headless Gymnasium environment over the simulator core, for tests and ROS-free runs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from sim_bridge.world import World
from sim_bridge.worlds import load_world


class SimulatorEnv(gym.Env):
    """The PeopleBot-like robot in a world, one control period per step.

    ==================  =================  ==========================================
    observation key     shape              meaning
    ==================  =================  ==========================================
    ``laser``           (181,) float32     ranges in metres; +inf no return (REP 117)
    ``sonar``           (16,) float32      ranges in metres; +inf no return
    ``odom``            (3,) float64       x, y, yaw from odometry (odom frame)
    ``pose``            (3,) float64       ground truth x, y, yaw (map frame)
    ==================  =================  ==========================================

    **Actions** ``Box(2)``: forward speed (m/s) and turn rate (rad/s), clipped to the
    robot's limits. **Reward** 0: a task (e.g. the navigation task) adds its own.
    **Termination** never; ``info['collided']`` reports contact with a wall during the step,
    ``info['episode_time']`` the sim seconds since the reset.
    **Reset** onto a random free pose in the task's start region, or ``options['pose']``.

    :param world: ``'s1'``, ``'s2'`` or a map / task path (see :func:`load_world`).
    :param control_period: seconds of sim time per step.
    :param world_kwargs: passed to :class:`~sim_bridge.world.World`.
    """

    metadata = {'render_modes': []}

    def __init__(self, world='s1', control_period=0.1, **world_kwargs):
        self.occ_map, self.task = load_world(world)
        self.control_period = float(control_period)
        self._kwargs = world_kwargs
        self.world = World(self.occ_map, **world_kwargs)
        r = self.world.robot
        self.action_space = spaces.Box(np.array([-r.max_speed, -r.max_turn], dtype=np.float32),
                                       np.array([r.max_speed, r.max_turn], dtype=np.float32))
        n = self.world.laser_spec.beams
        self.observation_space = spaces.Dict({
            'laser': spaces.Box(-np.inf, np.inf, (n,), np.float32),
            'sonar': spaces.Box(-np.inf, np.inf, (16,), np.float32),
            'odom': spaces.Box(-np.inf, np.inf, (3,), np.float64),
            'pose': spaces.Box(-np.inf, np.inf, (3,), np.float64),
        })

    def _obs(self):
        w = self.world
        return {'laser': w.laser().astype(np.float32), 'sonar': w.sonar().astype(np.float32),
                'odom': w.odom_pose.copy(), 'pose': w.pose}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self.world.rng = np.random.default_rng(seed)
        pose = (options or {}).get('pose')
        region = self.task.start_region if self.task else None
        within = self.task.start_mask if self.task else None
        self.world.reset(pose=pose, region=region, within=within)
        self._t0 = self.world.time  # the world's clock runs on across resets
        return self._obs(), {'episode_time': 0.0}

    def step(self, action):
        v, w = np.asarray(action, dtype=float).reshape(2)
        self.world.command(v, w)
        collided = self.world.step(self.control_period)
        info = {'collided': collided, 'episode_time': round(self.world.time - self._t0, 9)}
        return self._obs(), 0.0, False, False, info
