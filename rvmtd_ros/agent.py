"""The navigation agent, ROS-free: what the robot senses in, commands and learning out.

Two layers, shared by the headless environment and the learner node so that both run the
same task by construction:

- :class:`CompassStepper` turns compass actions into velocity commands one control period
  at a time, from the pose, the laser scan and the sonar readings: the heading controller,
  the obstacle check while driving (the laser and the transducers fired since the previous
  observation) and the action mask at a step's end. :class:`~rvmtd_ros.nav_env.NavigationEnv`
  runs it against the simulator core.
- :class:`NavigationAgent` adds the learner: it chooses each step's heading, scores the
  step with the task's rewards and feeds the learner through
  :class:`~rvmtd_core.control.Episode`, the episode loop that headless training
  (:func:`~rvmtd_core.control.run_episode`) runs too. The learner node only wires it to
  topics: each scan calls :meth:`NavigationAgent.observe`, whose command it publishes, then
  :meth:`NavigationAgent.learn`, so the next step's first command goes out before the model
  update (in lockstep the simulator computes the next observation while the learner refits).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from rvmtd_core.control import Episode, LoopGuard
from rvmtd_ros.task import (
    MASK_SONAR_WINDOW,
    HeadingController,
    NavigationConfig,
    SonarReadings,
    action_mask,
    mask_range,
    sensor_points,
    to_robot,
    to_world,
)
from sim_bridge.sensors import SONAR_BEARINGS_DEG


class CompassStepper:
    """Executes compass steps from sensor readings, one control period per observation.

    :param task: the :class:`~rvmtd_ros.task.NavigationTask` (its goal is left out of the
        action mask: the landmark is what the robot looks for).
    :param controller: a :class:`~rvmtd_ros.task.ControllerConfig`, or ``None`` for the
        default.
    :param action_mask: give an action mask at each step's end (``None`` without).
    :param mask_sonar_window: sim seconds of sonar readings before a step's end that the
        mask reads (after a reset: those stamped with the observation only).
    :param sonar_bearings_deg: bearings of the sonar ring's transducers.
    :param mask_memory: earlier step ends whose obstacle points the mask also reads (the
        navigation option of the same name), carried by the pose into the robot's frame;
        forgotten at a reset and when the clock goes back.
    """

    def __init__(self, task, controller=None, action_mask=True,
                 mask_sonar_window=MASK_SONAR_WINDOW, sonar_bearings_deg=SONAR_BEARINGS_DEG,
                 mask_memory=0):
        self.task = task
        self.controller = HeadingController(controller)
        self.action_mask = bool(action_mask)
        self.mask_sonar_window = float(mask_sonar_window)
        self.sonar = SonarReadings(sonar_bearings_deg)
        if isinstance(mask_memory, bool) or int(mask_memory) != mask_memory or mask_memory < 0:
            raise ValueError(f'mask_memory must be an integer >= 0, got {mask_memory!r}')
        self.mask_memory = int(mask_memory)
        self._memory = []  # (time, obstacle points in the pose's frame) of earlier masks
        self._last_t = None

    def clear_sonar(self):
        """Forget every sonar reading, and the mask's memory (a teleport: they were taken
        somewhere else)."""
        self.sonar = SonarReadings(np.degrees(self.sonar.bearings))
        self._memory = []

    def record_sonar(self, index, stamp, value):
        self.sonar.record(index, stamp, value)

    def fresh_sonar(self, t):
        """Call once per observation: ranges and bearings of the transducers fired since the
        previous observation (the ring fires in sequence; an older reading was taken facing
        another way, before a turn). For a repeated observation or a restarted simulator's
        clock: those stamped ``t``."""
        prev, self._last_t = self._last_t, t
        if prev is not None and prev < t:
            return self.sonar.between(prev, t)
        return self.sonar.at(t)

    def start(self, action, pose, t):
        """Begin compass step ``action`` at ``pose``; return its first command ``(v, w)``."""
        self.controller.start(action, pose, t)
        v, w, _ = self.controller.update(pose, t)
        return v, w

    def tick(self, pose, t, laser, laser_angles, fresh):
        """One control period of the step in progress.

        :param laser: the laser ranges, or a function returning them (called only while
            driving, when the obstacle check reads them).
        :param fresh: :meth:`fresh_sonar` of this observation.
        :return: ``(v, w, outcome)``: outcome ``None`` while the step runs, else ``'done'``
            or ``'collision'`` (an obstacle ahead stopped it, or it timed out).
        """
        blocked = False
        if self.controller.phase == 'drive':
            ranges = laser() if callable(laser) else laser
            blocked = self.controller.obstacle_ahead(ranges, laser_angles, *fresh)
        return self.controller.update(pose, t, blocked)

    def mask(self, pose, t, laser, laser_angles, recent=True):
        """Action mask (int8, 1 = allowed) of the headings the laser and the sonar show
        clear for a whole step, or ``None`` without ``action_mask``. ``recent``: the sonar of
        the last ``mask_sonar_window`` seconds (the robot ends a step braking straight, so
        their bearings still hold); otherwise only those stamped ``t`` (after a reset)."""
        if not self.action_mask:
            return None
        window = self.mask_sonar_window if recent else 0.0
        pts = sensor_points(laser, laser_angles, *self.sonar.within(t, window))
        if self.mask_memory:
            pts = np.vstack([pts, self._remember(pts, pose, t, recent)])
        return action_mask(pts, pose, self.task, self.controller.cfg)

    def _remember(self, pts, pose, t, recent):
        """The points of up to ``mask_memory`` earlier masks in the robot's frame at
        ``pose`` (those within reach of a heading's step), this mask's ``pts`` kept in
        their place. A mask asked for twice at one time is remembered once; after a reset
        (``recent`` false) or a clock that went back, nothing earlier is."""
        earlier = [m for m in self._memory if m[0] < t] if recent else []
        earlier = earlier[-self.mask_memory:]
        self._memory = earlier + [(t, to_world(pts, pose))]
        if not earlier:
            return np.zeros((0, 2))
        old = to_robot(np.vstack([p for _, p in earlier]), pose)
        return old[np.hypot(old[:, 0], old[:, 1]) <= mask_range(self.controller.cfg)]


class EpisodeCount:
    """Episodes done, counted over the robots that share one learner: numbers are given in
    the order episodes end (1, 2, 3, ... over all robots, each once), and each robot's own
    count is kept too.

    :param done: episodes done before (a resumed run counts on from there).
    :param per_robot: ``{robot: episodes done}`` before, if known.
    """

    def __init__(self, done=0, per_robot=None):
        self.done = int(done)
        self.per_robot = {int(k): int(v) for k, v in (per_robot or {}).items()}

    def finish(self, robot):
        """Robot ``robot`` ended an episode: return its number."""
        self.done += 1
        self.per_robot[robot] = self.per_robot.get(robot, 0) + 1
        return self.done

    def state(self):
        """The counts as JSON-able data (a checkpoint's)."""
        return {'done': self.done, 'per_robot': {str(k): v for k, v in self.per_robot.items()}}


@dataclass(frozen=True)
class EpisodeEnd:
    """What :meth:`NavigationAgent.learn` reports when an episode has ended.

    :param episode: its number, from 1 (over every robot sharing the learner).
    :param outcome: ``'goal'`` or ``'timeout'``. :param robot: the robot that ran it.
    """

    episode: int
    steps: int
    ret: float
    outcome: str
    wall_s: float
    robot: int = 0


def loop_guard(cell):
    """The greedy deployment's :class:`~rvmtd_core.control.LoopGuard` over the robot's
    ``(x, y)`` in square cells of side ``cell`` metres, or ``None`` for ``cell`` 0 (the
    navigation option ``loop_cell``)."""
    return LoopGuard(float(cell)) if cell else None


class NavigationAgent:
    """Learns the navigation task from observations, one control period at a time.

    :param learner: a :class:`~rvmtd_core.learner.Learner` over ``(x, y)`` states and the
        8 compass headings.
    :param stepper: a :class:`CompassStepper` (its task gives the rewards and episode ends).
    :param schedule: exploration rate per episode, e.g. an
        :class:`~rvmtd_core.control.EpsilonSchedule`.
    :param rng: ``numpy.random.Generator`` for exploration and tie-breaking.
    :param learn: update the learner; ``False`` acts greedily on it without exploring.
    :param episode: episodes already done (a resumed run counts on from there), or an
        :class:`EpisodeCount` shared with the other robots of one learner (each robot's
        agent then drives an :class:`~rvmtd_core.learner.EpisodeView` of it).
    :param robot: this robot's index (in :class:`EpisodeEnd` and the count).
    :param loop_cell: with ``learn=False``, the navigation option ``loop_cell`` (see
        :func:`loop_guard`); training ignores it unless ``train_loop_guard``.
    :param train_loop_guard: the navigation option of that name: training episodes act
        through the guard as well.
    """

    def __init__(self, learner, stepper, schedule, rng, learn=True, episode=0, robot=0,
                 loop_cell=NavigationConfig.loop_cell,
                 train_loop_guard=NavigationConfig.train_loop_guard):
        self.learner = learner
        self.stepper = stepper
        self.task = stepper.task
        self.schedule = schedule
        self.rng = rng
        self.learn_enabled = bool(learn)
        self.count = episode if isinstance(episode, EpisodeCount) else EpisodeCount(episode)
        self.robot = int(robot)
        self.loop_cell = float(loop_cell)
        self.train_loop_guard = bool(train_loop_guard)
        self.current = None  # the Episode in progress
        self._wall0 = None
        self._finished_step = False

    @property
    def episode(self):
        """Episodes done (over every robot of a shared count)."""
        return self.count.done

    @property
    def in_episode(self):
        return self.current is not None

    def record_sonar(self, index, stamp, value):
        self.stepper.record_sonar(index, stamp, value)

    def observe(self, pose, t, laser, laser_angles):
        """Take one observation (the pose, the laser ranges and their angles, at sim time
        ``t``); return the command ``(v, w)`` to send now, or ``None`` when the episode has
        just ended (the robot is to stop). Call :meth:`learn` after sending it."""
        fresh = self.stepper.fresh_sonar(t)
        if self.current is None:
            return self._begin(pose, t, self.stepper.mask(pose, t, laser, laser_angles,
                                                          recent=False))
        v, w, outcome = self.stepper.tick(pose, t, laser, laser_angles, fresh)
        if outcome is None:
            return v, w
        ep = self.current
        s_next = np.array(pose[:2], dtype=float)
        r, terminated, truncated, _ = self.task.outcome(s_next, outcome == 'collision',
                                                        ep.steps + 1)
        mask = self.stepper.mask(pose, t, laser, laser_angles)
        a_next = ep.step(r, s_next, terminated, truncated, mask)
        self._finished_step = True
        if a_next is None:
            return None
        return self.stepper.start(a_next, pose, t)

    def learn(self):
        """Apply the learning the last observation made due (the update of a finished step,
        and the episode's end); return an :class:`EpisodeEnd` when the episode ended."""
        if not self._finished_step:
            return None
        self._finished_step = False
        ep = self.current
        ep.learn()
        if not ep.done:
            return None
        self.current = None
        return EpisodeEnd(self.count.finish(self.robot), ep.steps, ep.ret,
                          'goal' if ep.terminated else 'timeout',
                          round(time.monotonic() - self._wall0, 6), self.robot)

    def abort(self):
        """Drop the episode in progress without learning from it."""
        if self.current is not None and self.learn_enabled:
            abort = getattr(self.learner, 'abort_episode', None)
            if abort is not None:
                abort()
        self.current = None
        self._finished_step = False

    def _begin(self, pose, t, mask):
        eps = self.schedule(self.episode) if self.learn_enabled else 0.0
        guard = (loop_guard(self.loop_cell)
                 if self.train_loop_guard or not self.learn_enabled else None)
        self.current = Episode(self.learner, self.rng, eps, learn=self.learn_enabled,
                               loop_guard=guard, greedy_guard=loop_guard(self.loop_cell))
        self._wall0 = time.monotonic()
        a = self.current.begin(np.array(pose[:2], dtype=float), mask)
        return self.stepper.start(a, pose, t)
