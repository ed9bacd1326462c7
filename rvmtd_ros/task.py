"""The navigation task of the paper's Sec. 4.2, ROS-free: compass steps to a landmark.

The state is the robot's ``(x, y)`` in the map frame. An action is one of 8 compass
headings (0 = east, counter-clockwise in 45 degree steps). A step turns the robot in place
to the heading, then drives until 0.5 m is covered; it stops short when the laser or the
sonar shows an obstacle within a safety distance ahead, and that step is a collision
(reward -100; otherwise -1). Reaching the goal radius ends the episode as terminal; 100
steps truncate it. The same :class:`HeadingController` and :class:`NavigationTask` serve
the headless environment and the learner node, so both train on the same task.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rvmtd_core.config import count, non_negative, non_negative_int, option, validate
from sim_bridge.sensors import SONAR_BEARINGS_DEG, LaserSpec, SonarSpec
from sim_bridge.world import RobotSpec, wrap_angle

N_HEADINGS = 8
#: Seconds of sonar readings before a step's end that the action mask uses: a ring's worth
#: at 4 transducers per 0.1 s (the robot ends a step braking straight, so their bearings
#: still hold).
MASK_SONAR_WINDOW = 0.45


@dataclass(frozen=True)
class NavigationConfig:
    """The navigation task as the learner senses and scores it: the learner node's
    parameters and the headless environment's options of the same names."""

    max_steps: int = option(100, 'compass steps per episode (paper: 100)', count)
    action_mask: bool = option(
        True, 'choose only among the headings whose next step the laser and sonar show '
        'clear (all of them when none is)')
    mask_sonar_window: float = option(
        MASK_SONAR_WINDOW, 'sim seconds of sonar readings before a step ends that the '
        'action mask uses (the simulator fires the 16-transducer ring 4 per 0.1 s)',
        non_negative)
    mask_memory: int = option(
        0, 'earlier step ends whose laser and sonar points the action mask also reads, '
        'carried into the robot frame by the pose (the laser looks ahead, so a heading '
        'turned away from the facing is seen only by the sonar ring otherwise); 0 for none',
        non_negative_int)
    state_source: str = option('ground_truth', 'pose for the state: ground_truth or odom',
                               choices=('ground_truth', 'odom'))
    loop_cell: float = option(
        0.1, 'greedy deployment (evaluation, no learning): never take a heading twice from '
        'the same square cell of this side (metres) in one episode while another allowed '
        'heading was not taken from it, so that near-tied values cannot hold the robot in '
        'a loop; 0 for none', non_negative)
    train_loop_guard: bool = option(
        False, 'training episodes act through the same loop guard (loop_cell) as the '
        'deployment, so that the exploring policy does not spend its steps swinging between '
        'two poses either')

    def __post_init__(self):
        validate(self)


def heading_angle(action):
    """World heading in radians of compass action ``0..7``."""
    return (int(action) % N_HEADINGS) * math.pi / 4


@dataclass(frozen=True)
class ControllerConfig:
    """Limits of the heading controller.

    Turning and driving follow a time-optimal profile: as fast as the limits allow, braking
    at ``decel`` / ``turn_decel`` so as to stop on the target. Keep the decelerations at
    or under the robot's (PeopleBot in the simulator: 1 m/s^2, 4 rad/s^2), or the robot
    overshoots and corrects.

    :param step_length: metres per compass step (paper: 0.5).
    :param safety_distance: an obstacle closer than this ahead (metres, from the robot's
        front) stops the step as a collision.
    :param turn_tolerance: heading error (rad) at which turning gives way to driving.
    :param max_speed: m/s. :param max_turn: rad/s.
    :param decel: m/s^2. :param turn_decel: rad/s^2.
    :param step_timeout: sim seconds after which a step that has not finished is stopped
        and counted as a collision (the robot is stuck).
    """

    step_length: float = 0.5
    safety_distance: float = 0.25
    turn_tolerance: float = 0.05
    # the simulated PeopleBot's limits; braking at 90% of its acceleration leaves a margin
    max_speed: float = RobotSpec.max_speed
    max_turn: float = RobotSpec.max_turn
    decel: float = 0.9 * RobotSpec.max_accel
    turn_decel: float = 0.9 * RobotSpec.max_turn_accel
    ahead_half_angle: float = math.radians(30.0)
    robot_front: float = 0.26
    step_timeout: float = 15.0
    #: the action mask's enlargement of the stop rule's region (:func:`blocked_headings`):
    #: metres added to the stopping distance, radians to the half angle (the sonar ring's
    #: radius and half a sonar cone: a mask that foresees all but a few collisions, and
    #: leaves a heading through a 1.15 m doorway open from a 0.2 m wide strip only)
    mask_margin: float = SonarSpec.ring_radius
    mask_extra_angle: float = SonarSpec.cone / 2


def _profile(remaining, vmax, decel, dt):
    """Speed towards a target ``remaining`` away (signed): the largest that, held for one
    control period ``dt``, still lets the robot brake at ``decel`` to stop on the target."""
    if dt is None or dt <= 0:
        dt = 0.1
    mag = min(vmax, decel * (math.sqrt(dt * dt + 2.0 * abs(remaining) / decel) - dt))
    return math.copysign(mag, remaining)


class HeadingController:
    """Turns one compass action into velocity commands, one control period at a time.

    Call :meth:`start` with the action and the pose, then :meth:`update` every control
    period with the pose, the laser ranges (and angles) and the sonar ranges (and bearings)
    until it reports the step done.
    """

    def __init__(self, config=None):
        self.cfg = config or ControllerConfig()
        self.phase = 'idle'
        self._ahead_cache = {}

    def start(self, action, pose, t):
        self.target = heading_angle(action)
        self.origin = np.asarray(pose[:2], dtype=float)
        self.t0 = t
        self._t_last = None
        self.phase = 'turn'

    def obstacle_ahead(self, laser=None, laser_angles=None, sonar=None, sonar_bearings=None):
        """True if a reading within ``ahead_half_angle`` of forward is under the safety
        distance from the robot's front. NaN readings are ignored; -inf (too close to
        measure) counts as an obstacle; +inf as none (REP 117)."""
        cfg = self.cfg
        limit = cfg.robot_front + cfg.safety_distance
        for r, a in ((laser, laser_angles), (sonar, sonar_bearings)):
            if r is None:
                continue
            # NaN < limit and +inf < limit are False, -inf < limit is True
            if (np.asarray(r, dtype=float)[self._ahead(a)] < limit).any():
                return True
        return False

    def _ahead(self, angles):
        """Which of ``angles`` (radians, robot frame) lie within ``ahead_half_angle`` of
        forward; remembered per set of angles (a scan's, a few sonar bearings')."""
        a = np.asarray(angles, dtype=float)
        key = (self.cfg.ahead_half_angle, a.shape, a.tobytes())
        ahead = self._ahead_cache.get(key)
        if ahead is None:
            if len(self._ahead_cache) >= 256:
                self._ahead_cache.clear()
            ahead = self._ahead_cache[key] = np.abs(wrap_angle(a)) <= self.cfg.ahead_half_angle
        return ahead

    def update(self, pose, t, blocked=False):
        """:return: ``(v, w, outcome)``, outcome ``None`` while the step runs, else
        ``'done'`` or ``'collision'``. Call it once per control period; the period is
        taken from the times of successive calls."""
        cfg = self.cfg
        x, y, th = pose
        err = wrap_angle(self.target - th)
        # the period to the microsecond: the same motion at any sim time (a difference
        # of two large stamps carries their rounding)
        dt = round(t - self._t_last, 6) if self._t_last is not None else None
        self._t_last = t
        if round(t - self.t0, 6) > cfg.step_timeout:
            self.phase = 'idle'
            return 0.0, 0.0, 'collision'
        if self.phase == 'turn':
            if abs(err) > cfg.turn_tolerance:
                return 0.0, _profile(err, cfg.max_turn, cfg.turn_decel, dt), None
            self.phase = 'drive'
            return 0.0, 0.0, None  # look ahead before driving off
        covered = math.hypot(x - self.origin[0], y - self.origin[1])
        remaining = cfg.step_length - covered
        if remaining <= 0.01:
            self.phase = 'idle'
            return 0.0, 0.0, 'done'
        if blocked:
            self.phase = 'idle'
            return 0.0, 0.0, 'collision'
        v = _profile(remaining, cfg.max_speed, cfg.decel, dt)
        w = _profile(err, cfg.max_turn, cfg.turn_decel, dt)
        return v, w, None


def obstacle_points(ranges, angles, radial_offset=0.0, forward_offset=0.0):
    """Obstacle points ``(n, 2)`` in the robot frame from one sensor's readings.

    A reading ``r`` at bearing ``a`` from a sensor ``radial_offset`` out along that bearing
    (a sonar ring) or ``forward_offset`` ahead of the centre (a laser) is a point at
    ``offset + r (cos a, sin a)``. NaN readings and +inf (nothing in range) give no point;
    -inf (too close to measure) a point at the sensor (REP 117).
    """
    r = np.asarray(ranges, dtype=float).reshape(-1)
    a = np.asarray(angles, dtype=float).reshape(-1)
    if r.size != a.size:
        raise ValueError(f'{r.size} ranges but {a.size} angles')
    keep = ~(np.isnan(r) | np.isposinf(r))
    d = radial_offset + np.where(np.isneginf(r), 0.0, r)[keep]
    a = a[keep]
    return np.column_stack([forward_offset + d * np.cos(a), d * np.sin(a)])


def blocked_headings(points, yaw, config=None, samples=6):
    """Compass headings whose next step the sensors already show blocked.

    A step along heading ``k`` counts as blocked when, at some point of its 0.5 m, one of
    ``points`` (robot frame, see :func:`obstacle_points`) would lie ahead within
    ``config.ahead_half_angle`` plus ``config.mask_extra_angle`` (default half a sonar cone)
    and within the stopping distance (``robot_front + safety_distance``) plus
    ``config.mask_margin`` (default the sonar ring's radius) of the robot centre: the region
    where the controller's laser or sonar rule stops a step, slightly enlarged.
    Readings are taken as they are: a heading the sensors cannot see (nothing in range, or
    NaN) is clear.

    :param points: ``(n, 2)`` obstacle points in the robot frame.
    :param yaw: the robot's heading in the frame the compass headings are given in.
    :return: boolean array of shape ``(8,)``, True where blocked.
    """
    cfg = config or ControllerConfig()
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    blocked = np.zeros(N_HEADINGS, dtype=bool)
    if P.size == 0:
        return blocked
    reach, half = mask_region(cfg)
    beta = wrap_angle(np.arange(N_HEADINGS) * np.pi / 4 - yaw)  # headings, robot frame
    u = np.linspace(0.0, cfg.step_length, samples)
    d = np.stack([np.cos(beta), np.sin(beta)], axis=1)  # (8, 2)
    Q = P[None, None, :, :] - u[None, :, None, None] * d[:, None, None, :]  # (8, u, n, 2)
    dist = np.hypot(Q[..., 0], Q[..., 1])
    rel = wrap_angle(np.arctan2(Q[..., 1], Q[..., 0]) - beta[:, None, None])
    hit = (dist < reach) & (np.abs(rel) <= half)
    return hit.any(axis=(1, 2))


def mask_region(cfg):
    """The region :func:`blocked_headings` tests at each point of a step: ``(reach,
    half angle)``, the stop rule's distance and cone enlarged by the mask's margins."""
    return (cfg.robot_front + cfg.safety_distance + cfg.mask_margin,
            cfg.ahead_half_angle + cfg.mask_extra_angle)


def obstacle_range(config=None):
    """The farthest reading (metres) that :meth:`HeadingController.obstacle_ahead` counts
    as an obstacle: a sensor cast only this far, reading +inf beyond, stops the same steps."""
    cfg = config or ControllerConfig()
    return cfg.robot_front + cfg.safety_distance


def mask_range(config=None):
    """Distance (metres) from the robot's centre beyond which an obstacle point blocks no
    heading in :func:`blocked_headings`: a step's length plus the reach it tests."""
    cfg = config or ControllerConfig()
    return cfg.step_length + mask_region(cfg)[0]


def drop_goal_points(points, pose, task):
    """The robot-frame ``points`` that are not within ``task``'s goal radius of the goal:
    the landmark is what the robot looks for, not an obstacle to steer around."""
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    W = to_world(P, pose)
    far = np.hypot(W[:, 0] - task.goal[0], W[:, 1] - task.goal[1]) > task.goal_radius
    return P[far]


def to_world(points, pose):
    """Robot-frame ``points`` ``(n, 2)`` of a robot at ``pose`` ``(x, y, yaw)``, in the
    frame of the pose."""
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    return np.column_stack([x + c * P[:, 0] - s * P[:, 1], y + s * P[:, 0] + c * P[:, 1]])


def to_robot(points, pose):
    """The inverse of :func:`to_world`: ``points`` of the pose's frame in the robot's."""
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    dx, dy = P[:, 0] - x, P[:, 1] - y
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy])


def action_mask(points, pose, task, config=None):
    """Gymnasium-style action mask (int8, 1 = allowed) of the compass headings for a robot
    at ``pose`` seeing ``points`` (robot frame): :func:`blocked_headings` once the
    landmark's own readings are left out (:func:`drop_goal_points`)."""
    pts = drop_goal_points(points, pose, task)
    return (~blocked_headings(pts, pose[2], config)).astype(np.int8)


def sensor_points(laser=None, laser_angles=None, sonar=None, sonar_bearings=None):
    """Obstacle points of a laser scan and sonar readings together, robot frame, with the
    simulated PeopleBot's sensor mounts."""
    parts = [np.zeros((0, 2))]
    if laser is not None:
        parts.append(obstacle_points(laser, laser_angles, forward_offset=LaserSpec.offset))
    if sonar is not None:
        parts.append(obstacle_points(sonar, sonar_bearings,
                                     radial_offset=SonarSpec.ring_radius))
    return np.vstack(parts)


class SonarReadings:
    """The latest reading of each transducer of the sonar ring, with its time stamp.

    A real ring fires its transducers in sequence (the simulator: ``sonar_per_period`` of
    them per control period), so the readings at hand were taken at different times, most
    of them before the robot last turned. The learner node and the headless environment
    keep them here and use the same ones: for the obstacle check while driving, those fired
    since the previous scan; for the action mask at a step's end, those of the last
    ``mask_sonar_window`` seconds.
    """

    def __init__(self, bearings_deg=SONAR_BEARINGS_DEG):
        self.bearings = np.radians(np.asarray(bearings_deg, dtype=float))
        self._last = {}  # transducer index -> (stamp, range)
        self._stamps = np.full(self.bearings.size, np.nan)  # NaN: no reading yet
        self._ranges = np.full(self.bearings.size, np.nan)

    def record(self, index, stamp, value):
        """Keep transducer ``index``'s reading ``value`` taken at ``stamp`` (seconds);
        an index outside the ring is ignored."""
        if 0 <= index < self.bearings.size:
            i, st, r = int(index), float(stamp), float(value)
            self._last[i] = (st, r)
            self._stamps[i], self._ranges[i] = st, r

    def stamped(self, keep):
        """Ranges and bearings (radians) of the transducers, in ring order, whose latest
        reading's stamp ``keep(stamp)`` accepts."""
        idx = [i for i in sorted(self._last) if keep(self._last[i][0])]
        return (np.array([self._last[i][1] for i in idx], dtype=float), self.bearings[idx])

    def _select(self, keep):
        return self._ranges[keep], self.bearings[keep]

    def between(self, t0, t1):
        """Those stamped after ``t0`` and up to ``t1``: ``stamped(lambda st: t0 < st <= t1)``."""
        st = self._stamps
        return self._select((st > t0) & (st <= t1))  # NaN (no reading) compares False

    def at(self, t):
        """Those stamped ``t``: ``stamped(lambda st: st == t)``."""
        return self._select(self._stamps == t)

    def within(self, t, window, tol=1e-9):
        """Those taken in the ``window`` seconds up to ``t`` (0: those stamped ``t``)."""
        st = self._stamps
        return self._select((st >= t - window - tol) & (st <= t + tol))


@dataclass(frozen=True)
class NavigationTask:
    """Rewards and episode ends of the navigation task.

    :param goal: ``(x, y)`` of the landmark. :param goal_radius: metres.
    :param max_steps: steps per episode (paper: 100).
    """

    goal: tuple
    goal_radius: float = 1.0
    max_steps: int = 100
    step_reward: float = -1.0
    collision_reward: float = -100.0

    def __post_init__(self):
        if not self.goal_radius > 0:
            raise ValueError(f'goal_radius must be > 0, got {self.goal_radius!r}')
        if int(self.max_steps) < 1:
            raise ValueError(f'max_steps must be >= 1, got {self.max_steps!r}')
        if not all(math.isfinite(float(g)) for g in self.goal) or len(self.goal) != 2:
            raise ValueError(f'goal must be two finite numbers, got {self.goal!r}')

    def at_goal(self, xy):
        return math.hypot(xy[0] - self.goal[0], xy[1] - self.goal[1]) <= self.goal_radius

    def outcome(self, xy, collided, steps):
        """:return: ``(reward, terminated, truncated, label)`` after step number ``steps``.

        A step that ends within the goal radius reaches the goal and costs one step, even
        when the landmark itself stopped it short: the robot was looking for it."""
        if self.at_goal(xy):
            return self.step_reward, True, False, 'goal'
        reward = self.collision_reward if collided else self.step_reward
        if steps >= self.max_steps:
            return reward, False, True, 'timeout'
        return reward, False, False, 'collision' if collided else 'step'
