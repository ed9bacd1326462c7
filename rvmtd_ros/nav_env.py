"""The navigation task over the simulator core, headless, as a Gymnasium environment."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from rvmtd_ros.task import (
    N_HEADINGS,
    HeadingController,
    NavigationTask,
    action_mask,
    sensor_points,
)
from sim_bridge.world import START_CLEARANCE, World
from sim_bridge.worlds import load_world


class NavigationEnv(gym.Env):
    """Find the landmark in world S1 or S2 with compass steps (paper Sec. 4.2).

    **Observation** ``Box(2)``: the robot's ``(x, y)`` in metres in the map frame (ground
    truth, or odometry with ``state_source='odom'``). **Actions** ``Discrete(8)``: compass
    headings, 0 = east, counter-clockwise. **Reward** -1 per step, -100 for a step stopped
    by an obstacle ahead. **Termination** within the goal radius of the landmark.
    **Truncation** after 100 steps. **Start** a random pose in the task's start region at
    least ``start_clearance`` from any obstacle (the simulator's ``reset_clearance``).

    :param world: ``'s1'``, ``'s2'`` or a task file path.
    :param control_period: sim seconds per controller update.
    :param start_clearance: metres from the robot's centre to the nearest obstacle at a
        random start.
    """

    metadata = {'render_modes': []}

    def __init__(self, world='s1', control_period=0.1, state_source='ground_truth',
                 controller=None, max_steps=100, action_mask=True,
                 start_clearance=START_CLEARANCE, **world_kwargs):
        if state_source not in ('ground_truth', 'odom'):
            raise ValueError(f"state_source must be 'ground_truth' or 'odom', got "
                             f'{state_source!r}')
        self.occ_map, task = load_world(world)
        if task is None:
            raise ValueError(f'world {world!r} has no task (landmark); use a task file')
        self.task_spec = task
        self.task = NavigationTask(task.landmark, task.goal_radius, max_steps)
        self.world = World(self.occ_map, **world_kwargs)
        self.controller = HeadingController(controller)
        self.control_period = float(control_period)
        self.state_source = state_source
        self.action_mask = bool(action_mask)
        self.start_clearance = float(start_clearance)
        x0, y0, x1, y1 = self.occ_map.extent
        self.observation_space = spaces.Box(np.array([x0, y0]), np.array([x1, y1]),
                                            dtype=np.float64)
        self.action_space = spaces.Discrete(N_HEADINGS)
        self.steps = 0

    def _state(self):
        pose = self.world.pose if self.state_source == 'ground_truth' else self.world.odom_pose
        return np.asarray(pose[:2], dtype=np.float64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self.world.rng = np.random.default_rng(seed)
        self.world.reset(pose=(options or {}).get('pose'), region=self.task_spec.start_region,
                         clearance=self.start_clearance)
        self.steps = 0
        return self._state(), self._info()

    def _info(self, **info):
        if self.action_mask:
            info['action_mask'] = self.allowed_headings()
        return info

    def allowed_headings(self):
        """int8 mask of the 8 headings, 0 where the current sensors show the step blocked."""
        w = self.world
        pose = w.pose if self.state_source == 'ground_truth' else w.odom_pose
        pts = sensor_points(w.laser(), w.laser_spec.angles, w.sonar(),
                            np.radians(np.asarray(w.sonar_spec.bearings_deg, dtype=float)))
        return action_mask(pts, pose, self.task, self.controller.cfg)

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f'action must be an integer in 0..7, got {action!r}')
        w = self.world
        self.controller.start(action, w.pose, w.time)
        angles_l = w.laser_spec.angles
        angles_s = np.radians(np.asarray(w.sonar_spec.bearings_deg, dtype=float))
        touched = False
        while True:
            blocked = False
            if self.controller.phase == 'drive':
                blocked = self.controller.obstacle_ahead(w.laser(), angles_l, w.sonar(),
                                                         angles_s)
            v, om, outcome = self.controller.update(w.pose, w.time, blocked)
            if outcome is not None:
                break
            w.command(v, om)
            touched |= w.step(self.control_period)
        w.command(0.0, 0.0)
        w.vel = (0.0, 0.0)  # a step ends at rest, as a stopped robot would
        self.steps += 1
        collided = outcome == 'collision' or touched
        reward, terminated, truncated, label = self.task.outcome(w.pose[:2], collided,
                                                                 self.steps)
        info = {'outcome': label} if terminated or truncated else self._info(outcome=label)
        return self._state(), reward, terminated, truncated, info
