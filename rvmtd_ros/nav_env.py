"""The navigation task over the simulator core, headless, as a Gymnasium environment."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from rvmtd_ros.task import (
    MASK_SONAR_WINDOW,
    N_HEADINGS,
    HeadingController,
    NavigationTask,
    SonarReadings,
    action_mask,
    sensor_points,
)
from sim_bridge.sensors import SONAR_PER_PERIOD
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

    It senses as the learner node does over the simulator node: each control period the
    laser scans and the next ``sonar_per_period`` transducers of the sonar ring fire, in
    ring order across steps and episodes. While driving, the obstacle check reads the laser
    and the transducers just fired; the action mask at a step's end reads the laser and the
    transducers fired in the last ``mask_sonar_window`` seconds (after a reset, those fired
    at the reset).

    :param world: ``'s1'``, ``'s2'`` or a task file path.
    :param control_period: sim seconds per controller update.
    :param start_clearance: metres from the robot's centre to the nearest obstacle at a
        random start.
    :param sonar_per_period: sonar transducers fired per control period, 1..16 (the
        simulator node's parameter of the same name; 16: the whole ring every period).
    :param mask_sonar_window: the learner node's parameter of the same name, seconds.
    """

    metadata = {'render_modes': []}

    def __init__(self, world='s1', control_period=0.1, state_source='ground_truth',
                 controller=None, max_steps=100, action_mask=True,
                 start_clearance=START_CLEARANCE, sonar_per_period=SONAR_PER_PERIOD,
                 mask_sonar_window=MASK_SONAR_WINDOW, **world_kwargs):
        if state_source not in ('ground_truth', 'odom'):
            raise ValueError(f"state_source must be 'ground_truth' or 'odom', got "
                             f'{state_source!r}')
        self.occ_map, task = load_world(world, need_task=True)
        self.task_spec = task
        self.task = NavigationTask(task.goal, task.goal_radius, max_steps)
        self.world = World(self.occ_map, **world_kwargs)
        self.controller = HeadingController(controller)
        self.control_period = float(control_period)
        self.state_source = state_source
        self.action_mask = bool(action_mask)
        self.start_clearance = float(start_clearance)
        n_sonar = len(self.world.sonar_spec.bearings_deg)
        if not (isinstance(sonar_per_period, (int, np.integer))
                and 1 <= sonar_per_period <= n_sonar):
            raise ValueError(f'sonar_per_period must be an integer in 1..{n_sonar}, got '
                             f'{sonar_per_period!r}')
        self.sonar_per_period = int(sonar_per_period)
        if not (np.isfinite(mask_sonar_window) and mask_sonar_window >= 0):
            raise ValueError(f'mask_sonar_window must be a finite number >= 0, got '
                             f'{mask_sonar_window!r}')
        self.mask_sonar_window = float(mask_sonar_window)
        self.sonar = SonarReadings(self.world.sonar_spec.bearings_deg)
        self._laser_now = None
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
                         clearance=self.start_clearance, within=self.task_spec.start_mask)
        self.steps = 0
        self.sonar = SonarReadings(self.world.sonar_spec.bearings_deg)  # taken elsewhere
        self._observe()
        return self._state(), self._info()

    def _observe(self):
        """What the simulator node publishes after each control period: the next
        ``sonar_per_period`` transducers fire, stamped with the sim time; the laser scan is
        cast when first read."""
        w = self.world
        for i, r in zip(*w.fire_sonar(self.sonar_per_period)):
            self.sonar.record(i, w.time, r)
        self._laser_now = None

    def _laser(self):
        if self._laser_now is None:
            self._laser_now = self.world.laser()
        return self._laser_now

    def _info(self, **info):
        if self.action_mask:
            info['action_mask'] = self.allowed_headings()
        return info

    def allowed_headings(self):
        """int8 mask of the 8 headings, 0 where the laser and the sonar of the last
        ``mask_sonar_window`` seconds show the step blocked."""
        w = self.world
        pose = w.pose if self.state_source == 'ground_truth' else w.odom_pose
        pts = sensor_points(self._laser(), w.laser_spec.angles,
                            *self.sonar.within(w.time, self.mask_sonar_window))
        return action_mask(pts, pose, self.task, self.controller.cfg)

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f'action must be an integer in 0..7, got {action!r}')
        w = self.world
        self.controller.start(action, w.pose, w.time)
        angles_l = w.laser_spec.angles
        touched = False
        while True:
            blocked = False
            if self.controller.phase == 'drive':
                blocked = self.controller.obstacle_ahead(self._laser(), angles_l,
                                                         *self.sonar.within(w.time, 0.0))
            v, om, outcome = self.controller.update(w.pose, w.time, blocked)
            if outcome is not None:
                break
            w.command(v, om)
            touched |= w.step(self.control_period)
            self._observe()
        w.command(0.0, 0.0)
        w.vel = (0.0, 0.0)  # a step ends at rest, as a stopped robot would
        self.steps += 1
        collided = outcome == 'collision' or touched
        reward, terminated, truncated, label = self.task.outcome(w.pose[:2], collided,
                                                                 self.steps)
        info = {'outcome': label} if terminated or truncated else self._info(outcome=label)
        return self._state(), reward, terminated, truncated, info
