"""The navigation task over the simulator core, headless, as a Gymnasium environment."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from rvmtd_core.config import names, replace
from rvmtd_ros.agent import CompassStepper, loop_guard
from rvmtd_ros.task import (
    N_HEADINGS,
    NavigationConfig,
    NavigationTask,
    mask_range,
    obstacle_range,
)
from sim_bridge.sensors import SONAR_PER_PERIOD
from sim_bridge.world import START_CLEARANCE, World, wrap_angle
from sim_bridge.worlds import load_world

#: Metres the laser and sonar are cast beyond the farthest reading that the obstacle check
#: or the action mask reads.
_LASER_MARGIN = 0.1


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
    ring order across steps and episodes, and the same
    :class:`~rvmtd_ros.agent.CompassStepper` as the node's turns each action into commands:
    while driving, the obstacle check reads the laser and the transducers just fired; the
    action mask at a step's end reads the laser and the transducers fired in the last
    ``mask_sonar_window`` seconds (after a reset, those fired at the reset: the whole ring,
    as a robot placed at rest has read it before it moves, or with ``reset_ring=False``
    only the next ``sonar_per_period``).

    :param world: ``'s1'``, ``'s2'`` or a task file path.
    :param control_period: sim seconds per controller update.
    :param start_clearance: metres from the robot's centre to the nearest obstacle at a
        random start.
    :param sonar_per_period: sonar transducers fired per control period, 1..16 (the
        simulator node's parameter of the same name; 16: the whole ring every period).
    :param reset_ring: a reset fires the whole sonar ring (the simulator node's parameter
        of the same name), so the first step's action mask sees behind the robot too;
        ``False``: only the next ``sonar_per_period`` transducers.
    :param config: a :class:`~rvmtd_ros.task.NavigationConfig` (the task as the learner
        senses and scores it: ``max_steps``, ``action_mask``, ``mask_sonar_window``,
        ``state_source``, the learner node's parameters of the same names); its fields may
        also be given as keywords, which override it.
    :param world_kwargs: options of the :class:`~sim_bridge.world.World`.
    """

    metadata = {'render_modes': []}

    def __init__(self, world='s1', config=None, control_period=0.1, controller=None,
                 start_clearance=START_CLEARANCE, sonar_per_period=SONAR_PER_PERIOD,
                 reset_ring=True, **kwargs):
        config = replace(config or NavigationConfig(),
                         **{k: kwargs.pop(k) for k in names(NavigationConfig) if k in kwargs})
        world_kwargs = kwargs
        self.config = config
        state_source = config.state_source
        self.occ_map, task = load_world(world, need_task=True)
        self.world_task = task  # the world's goal, landmark and start region
        self.task = NavigationTask(task.goal, task.goal_radius, config.max_steps)
        if not isinstance(reset_ring, (bool, np.bool_)):
            raise ValueError(f'reset_ring must be true or false, got {reset_ring!r}')
        self.world = World(self.occ_map, reset_ring=bool(reset_ring), **world_kwargs)
        self.control_period = float(control_period)
        self.state_source = state_source
        self.action_mask = config.action_mask
        self.start_clearance = float(start_clearance)
        n_sonar = len(self.world.sonar_spec.bearings_deg)
        if not (isinstance(sonar_per_period, (int, np.integer))
                and 1 <= sonar_per_period <= n_sonar):
            raise ValueError(f'sonar_per_period must be an integer in 1..{n_sonar}, got '
                             f'{sonar_per_period!r}')
        self.sonar_per_period = int(sonar_per_period)
        self.mask_sonar_window = config.mask_sonar_window
        self.stepper = CompassStepper(self.task, controller, self.action_mask,
                                      self.mask_sonar_window,
                                      self.world.sonar_spec.bearings_deg,
                                      config.mask_memory)
        self._laser_now = None
        self._laser_parts = (None,)
        self._sonar_parts = (None,)
        x0, y0, x1, y1 = self.occ_map.extent
        self.observation_space = spaces.Box(np.array([x0, y0]), np.array([x1, y1]),
                                            dtype=np.float64)
        self.action_space = spaces.Discrete(N_HEADINGS)
        self.steps = 0

    def _state(self):
        pose = self.world.pose if self.state_source == 'ground_truth' else self.world.odom_pose
        return np.asarray(pose[:2], dtype=np.float64)

    #: what :meth:`reset` takes in ``options``
    RESET_OPTIONS = ('pose', 'sonar_next')

    def reset(self, *, seed=None, options=None):
        """Start an episode. ``options``: ``pose`` ``(x, y, theta)`` (default a random
        start), ``sonar_next`` (the transducer the ring fires next after the reset's
        readings; default where the ring's order has come to: it runs on across episodes,
        so an episode's sonar readings depend on the steps before it)."""
        options = dict(options or {})
        unknown = sorted(set(options) - set(self.RESET_OPTIONS))
        if unknown:
            raise ValueError(f'reset options {unknown} unknown: expected some of '
                             f'{list(self.RESET_OPTIONS)}')
        super().reset(seed=seed)
        if seed is not None:
            self.world.rng = np.random.default_rng(seed)
        self.world.reset(pose=options.get('pose'),
                         region=self.world_task.start_region, clearance=self.start_clearance,
                         within=self.world_task.start_mask,
                         sonar_next=options.get('sonar_next'))
        self.steps = 0
        self.stepper.clear_sonar()  # taken elsewhere
        self._observe()  # the whole ring with reset_ring (World.fire_sonar)
        return self._state(), self._info()

    @property
    def controller(self):
        return self.stepper.controller

    def _observe(self):
        """What the simulator node publishes after each control period: the next
        ``sonar_per_period`` transducers fire, stamped with the sim time; the laser scan is
        cast when first read."""
        w = self.world
        for i, r in zip(*w.fire_sonar(self.sonar_per_period, self._sonar_reach())):
            self.stepper.record_sonar(i, w.time, r)
        self._laser_now = None
        return self.stepper.fresh_sonar(w.time)

    def _laser(self):
        if self._laser_now is None:
            self._laser_now = self.world.laser()
        return self._laser_now

    def _parts(self):
        """What the obstacle check and the action mask read of the laser, for the
        controller's configuration: ``(beams ahead, their angles, how far the check reads,
        how far the mask reads)``, or ``None`` with laser noise (which part scans would
        draw differently)."""
        cfg = self.stepper.controller.cfg
        if self._laser_parts[0] is not cfg:
            spec = self.world.laser_spec
            parts = None
            if not spec.noise_std:
                angles = spec.angles
                ahead = np.flatnonzero(np.abs(wrap_angle(angles)) <= cfg.ahead_half_angle)
                parts = (ahead, angles[ahead], obstacle_range(cfg) + _LASER_MARGIN,
                         mask_range(cfg) + spec.offset + _LASER_MARGIN)
            self._laser_parts = (cfg, parts)
        return self._laser_parts[1]

    def _sonar_reach(self):
        """How far the sonar is cast: without noise, as far as the obstacle check or the
        action mask reads a reading (the only readers of the sonar here), farther ones
        reading +inf; with noise, the full range, to draw the same noise."""
        cfg = self.stepper.controller.cfg
        if self._sonar_parts[0] is not cfg:
            reach = None
            if not self.world.sonar_spec.noise_std:
                reach = max(obstacle_range(cfg), mask_range(cfg)) + _LASER_MARGIN
            self._sonar_parts = (cfg, reach)
        return self._sonar_parts[1]

    def _laser_ahead(self):
        """The laser as the obstacle check reads it: without noise, only the beams ahead
        and only as far as the check looks (a ray's reading does not depend on the others
        or on how far it is cast), so the check decides as on the full scan."""
        parts = self._parts()
        if parts is None or self._laser_now is not None:
            return self._laser()
        return self.world.laser(max_range=parts[2], beams=parts[0])

    def _laser_for_mask(self):
        """The laser as the action mask reads it: without noise, cast only as far as a
        reading can block a heading (farther ones read +inf and give no point)."""
        parts = self._parts()
        if parts is None or self._laser_now is not None:
            return self._laser()
        return self.world.laser(max_range=parts[3])

    def _info(self, **info):
        if self.action_mask:
            info['action_mask'] = self.allowed_headings()
        return info

    def training_loop_guard(self):
        """The :class:`~rvmtd_core.control.LoopGuard` training episodes act through (the
        options ``train_loop_guard`` and ``loop_cell``), or ``None``."""
        c = self.config
        return loop_guard(c.loop_cell) if c.train_loop_guard else None

    def greedy_loop_guard(self):
        """The :class:`~rvmtd_core.control.LoopGuard` of training episodes in which the
        learner acts greedily (``loop_cell``, as the deployment's), or ``None``."""
        return loop_guard(self.config.loop_cell)

    def allowed_headings(self):
        """int8 mask of the 8 headings, 0 where the laser and the sonar of the last
        ``mask_sonar_window`` seconds show the step blocked."""
        w = self.world
        pose = w.pose if self.state_source == 'ground_truth' else w.odom_pose
        return self.stepper.mask(pose, w.time, self._laser_for_mask(), w.laser_spec.angles)

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f'action must be an integer in 0..7, got {action!r}')
        w = self.world
        v, om = self.stepper.start(action, w.pose, w.time)
        parts = self._parts()
        laser, angles = ((self._laser, w.laser_spec.angles) if parts is None
                         else (self._laser_ahead, parts[1]))
        touched = False
        while True:
            w.command(v, om)
            touched |= w.step(self.control_period)
            fresh = self._observe()
            v, om, outcome = self.stepper.tick(w.pose, w.time, laser, angles, fresh)
            if outcome is not None:
                break
        w.command(0.0, 0.0)
        w.vel = (0.0, 0.0)  # a step ends at rest, as a stopped robot would
        self.steps += 1
        collided = outcome == 'collision' or touched
        reward, terminated, truncated, label = self.task.outcome(w.pose[:2], collided,
                                                                 self.steps)
        info = {'outcome': label} if terminated or truncated else self._info(outcome=label)
        return self._state(), reward, terminated, truncated, info
