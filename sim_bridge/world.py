"""The simulated world: a PeopleBot-like differential-drive robot among the map's walls.

Physics is pymunk. Walls are the map's blocking cells merged into rectangles, and the
grid's edge is a wall too (the robot cannot leave the map). The robot's command becomes its
velocity inside each physics step, before contacts are resolved, so they are resolved against
it and the robot cannot push into walls or tunnel at top speed. Sensors are computed only
when asked for (:meth:`World.laser`, :meth:`World.sonar`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
from pymunk._chipmunk import lib as _cp  # the C calls Body's properties wrap (pymunk 7)
from sim_bridge.sensors import LaserSpec, RayCaster, SonarSpec

ROBOT, WALL = 1, 2
_PI, _TWO_PI = math.pi, 2 * math.pi


@dataclass(frozen=True)
class RobotSpec:
    """PeopleBot reference values (docs/DESIGN.md, "PeopleBot reference values").

    :param length, width: footprint, metres (513 x 425 mm).
    :param max_speed: m/s. :param max_turn: rad/s.
    :param max_accel: m/s^2. :param max_turn_accel: rad/s^2.
    :param mass: kg.
    """

    length: float = 0.513
    width: float = 0.425
    max_speed: float = 0.75
    max_turn: float = 1.74
    max_accel: float = 1.0
    max_turn_accel: float = 4.0
    mass: float = 25.0

    @property
    def radius(self):
        """Circumscribed radius of the footprint."""
        return math.hypot(self.length, self.width) / 2


# Least distance from the robot's centre to an obstacle at a random start: room to turn and
# drive off. Closer than the robot's front plus a navigation controller's safety distance
# (0.26 + 0.25 m in rvmtd_ros), every heading is a collision and the robot cannot leave.
START_CLEARANCE = 0.6


@dataclass(frozen=True)
class OdometryNoise:
    """Odometry drift: relative Gaussian errors on travelled distance and turned angle."""

    distance_std: float = 0.0
    angle_std: float = 0.0


def merged_rectangles(blocked):
    """Cover a boolean grid with axis-aligned rectangles ``(row0, col0, row1, col1)``.

    Runs of blocked cells per row, then identical runs on consecutive rows merged.
    """
    rects, open_runs = [], {}
    h = blocked.shape[0]
    for r in range(h + 1):
        runs = set()
        if r < h:
            row = np.concatenate([[False], blocked[r], [False]])
            diff = np.diff(row.astype(np.int8))
            runs = set(zip(np.flatnonzero(diff == 1), np.flatnonzero(diff == -1)))
        for run in list(open_runs):
            if run not in runs:
                rects.append((open_runs.pop(run), run[0], r, run[1]))
        for run in runs:
            open_runs.setdefault(run, r)
    return rects


class World:
    """A robot in an occupancy map, stepped at a fixed physics rate.

    :param occ_map: a :class:`~sim_bridge.maps.OccupancyMap`.
    :param robot: :class:`RobotSpec` (default PeopleBot).
    :param laser: :class:`~sim_bridge.sensors.LaserSpec` (default LMS200-like).
    :param sonar: :class:`~sim_bridge.sensors.SonarSpec` (default the 16-sonar ring).
    :param physics_dt: seconds per physics step.
    :param odometry_noise: :class:`OdometryNoise` (default none).
    :param seed: seeds resets and sensor / odometry noise.
    :param caster: a :class:`~sim_bridge.sensors.RayCaster` of ``occ_map`` to share with other
        worlds of the same map (it keeps no state of a robot); default a new one.
    """

    def __init__(self, occ_map, robot=None, laser=None, sonar=None, physics_dt=0.01,
                 odometry_noise=None, seed=None, caster=None):
        if not physics_dt > 0:
            raise ValueError(f'physics_dt must be > 0, got {physics_dt!r}')
        self.map = occ_map
        self.robot = robot = robot or RobotSpec()
        self.laser_spec = laser = laser or LaserSpec()
        self.sonar_spec = sonar = sonar or SonarSpec()
        self._sonar_next = 0  # the transducer the ring fires next (fire_sonar)
        odometry_noise = odometry_noise or OdometryNoise()
        self.physics_dt = float(physics_dt)
        self.odometry_noise = odometry_noise
        self.rng = np.random.default_rng(seed)
        reach = max(laser.range_max, sonar.range_max)
        if caster is None or caster.map is not occ_map or caster.max_range < reach:
            caster = RayCaster(occ_map, reach)
        self.caster = caster
        self.clear = self.caster.clear
        self.time = 0.0
        self.cmd = (0.0, 0.0)
        self.vel = (0.0, 0.0)
        self.collided = False
        self._contact = False  # a contact in the physics step under way (_touch)
        self._build_space()
        self._odom = (0.0, 0.0, 0.0)
        self.reset(pose=self._any_free_pose())

    # ------------------------------------------------------------------ construction
    def _build_space(self):
        space = pymunk.Space()
        space.collision_slop = 0.001
        space.iterations = 20
        res = self.map.resolution
        ox, oy = self.map.origin[0], self.map.origin[1]
        body = space.static_body
        self.wall_shapes = []
        for r0, c0, r1, c1 in merged_rectangles(self.map.occupied):
            x0, y0 = ox + c0 * res, oy + r0 * res
            x1, y1 = ox + c1 * res, oy + r1 * res
            shape = pymunk.Poly(body, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
            shape.collision_type = WALL
            shape.friction = 0.0
            self.wall_shapes.append(shape)
        # the grid's edge: four slabs 1 m thick just outside the map
        x0, y0, x1, y1 = self.map.extent
        for bx0, by0, bx1, by1 in ((x0 - 1, y0 - 1, x0, y1 + 1), (x1, y0 - 1, x1 + 1, y1 + 1),
                                   (x0, y0 - 1, x1, y0), (x0, y1, x1, y1 + 1)):
            shape = pymunk.Poly(body, [(bx0, by0), (bx1, by0), (bx1, by1), (bx0, by1)])
            shape.collision_type = WALL
            shape.friction = 0.0
            self.wall_shapes.append(shape)
        space.add(*self.wall_shapes)
        spec = self.robot
        moment = pymunk.moment_for_box(spec.mass, (spec.length, spec.width))
        self.body = pymunk.Body(spec.mass, moment)
        self.shape = pymunk.Poly.create_box(self.body, (spec.length, spec.width), radius=0.0)
        self.shape.collision_type = ROBOT
        self.shape.friction = 0.0
        space.add(self.body, self.shape)
        self._cpbody = self.body._body
        space.on_collision(ROBOT, WALL, begin=self._touch, pre_solve=self._touch)
        self.space = space

    # The robot's command becomes its velocity in every physics step, after the positions
    # move and before the contact impulses act on it, as a velocity_func would set it. A
    # velocity_func is a Python call from C in every step, so instead: the contact
    # callbacks, which run in that same phase of a step with contacts, set it
    # (_touch), and a step without contacts, which has no impulses, sets it after the step
    # (World.step). Chipmunk's own velocity update in between leaves a velocity unchanged
    # (no gravity, no damping, no forces), so the motion is the same as a velocity_func's.
    def _touch(self, arbiter, space, data):
        self.collided = True
        self._contact = True
        self._command_velocity()

    def _command_velocity(self):
        v, w = self.vel
        b = self._cpbody
        th = _cp.cpBodyGetAngle(b)
        _cp.cpBodySetVelocity(b, (v * math.cos(th), v * math.sin(th)))
        _cp.cpBodySetAngularVelocity(b, w)

    # ------------------------------------------------------------------ state
    def _pose_tuple(self):
        p = _cp.cpBodyGetPosition(self._cpbody)
        return p.x, p.y, (_cp.cpBodyGetAngle(self._cpbody) + _PI) % _TWO_PI - _PI

    @property
    def pose(self):
        """Ground-truth ``(x, y, theta)`` with theta in (-pi, pi]."""
        return np.array(self._pose_tuple())

    @property
    def odom_pose(self):
        """Dead-reckoned ``(x, y, theta)`` in the odometry frame (see :meth:`step`)."""
        return np.array(self._odom)

    @odom_pose.setter
    def odom_pose(self, pose):
        x, y, th = (float(v) for v in pose)
        self._odom = (x, y, th)

    def pose_is_free(self, x, y, margin=0.0):
        row, col = self.map.world_to_cell(x, y)
        if not (0 <= row < self.map.height and 0 <= col < self.map.width):
            return False
        return bool(self.clear[row, col] > self.robot.radius + self.map.resolution + margin)

    def _any_free_pose(self):
        free = np.argwhere(self.clear > self.robot.radius + self.map.resolution)
        if free.size == 0:
            raise ValueError(f'map {self.map.source or ""!s}: no free space fits the robot')
        r, c = free[len(free) // 2]
        x, y = self.map.cell_to_world(r, c)
        return (float(x), float(y), 0.0)

    def random_free_pose(self, region=None, rng=None, attempts=10000, clearance=0.0,
                         within=None):
        """A uniformly drawn pose whose footprint is clear, inside ``region`` if given.

        :param region: ``(x_min, y_min, x_max, y_max)`` or ``None`` for the whole map.
        :param clearance: least distance (m) from the robot's centre to any obstacle; the
            footprint's own (its circumscribed radius) applies when it is larger.
        :param within: boolean grid of the map's cells the pose may lie on (a task's
            ``start_mask``: where the goal can be reached from), or ``None`` for any.
        """
        rng = self.rng if rng is None else rng
        x0, y0, x1, y1 = region if region is not None else self.map.extent
        margin = max(0.0, float(clearance) - self.robot.radius - self.map.resolution)
        for _ in range(attempts):
            x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            if self.pose_is_free(x, y, margin) and (
                    within is None or within[self.map.world_to_cell(x, y)]):
                return (float(x), float(y), float(rng.uniform(-math.pi, math.pi)))
        where = '' if within is None else ' from which the goal can be reached'
        raise ValueError(f'no free pose with {clearance} m of clearance{where} found in '
                         f'region {region} after {attempts} draws')

    def reset(self, pose=None, region=None, clearance=0.0, within=None):
        """Place the robot at ``pose`` (checked free) or at a random free pose (with
        ``clearance`` and ``within``, see :meth:`random_free_pose`); stop it.

        Sim time is not reset: it only moves forward.
        """
        if pose is None:
            pose = self.random_free_pose(region, clearance=clearance, within=within)
        x, y, th = (float(v) for v in pose)
        if not all(math.isfinite(v) for v in (x, y, th)):
            raise ValueError(f'pose must be finite, got {pose!r}')
        if not self.pose_is_free(x, y):
            raise ValueError(f'pose ({x:.3f}, {y:.3f}) is off the map or too close to an '
                             f'obstacle for the robot')
        self.body.position = (x, y)
        self.body.angle = th
        self.body.velocity = (0.0, 0.0)
        self.body.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(self.body)
        self.cmd = (0.0, 0.0)
        self.vel = (0.0, 0.0)
        self._odom = (x, y, th)
        self.collided = False
        return self.pose

    def command(self, v, w):
        """Set the commanded forward speed (m/s) and turn rate (rad/s), clipped to limits."""
        v, w = float(v), float(w)
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f'velocity command must be finite, got ({v}, {w})')
        spec = self.robot
        self.cmd = (min(max(v, -spec.max_speed), spec.max_speed),
                    min(max(w, -spec.max_turn), spec.max_turn))

    def step(self, duration=None):
        """Advance the physics by ``duration`` seconds (one physics step by default).

        Odometry integrates each physics step's true displacement.

        :return: True if the robot touched a wall during it.
        """
        n = 1 if duration is None else max(1, int(round(duration / self.physics_dt)))
        spec = self.robot
        dt = self.physics_dt
        dv, dw = spec.max_accel * dt, spec.max_turn_accel * dt
        cv, cw = self.cmd
        v, w = self.vel
        space = self.space
        noise = self.odometry_noise
        rng = self.rng if (noise.distance_std or noise.angle_std) else None
        ox, oy, oth = self._odom
        x0, y0, th0 = self._pose_tuple()
        cos, sin = math.cos, math.sin
        cp, b = _cp, self._cpbody
        t = self.time
        self.collided = False
        for i in range(n):
            v += min(max(cv - v, -dv), dv)
            w += min(max(cw - w, -dw), dw)
            self.vel = (v, w)
            self._contact = False
            if i == 0:
                space.step(dt)  # also what was added or queued since the last step
            else:
                # what Space.step does around the C step when nothing is queued: nothing
                # here adds, removes or queues anything during a step
                space._locked = True
                try:
                    cp.cpSpaceStep(space._space, dt)
                finally:
                    space._locked = False
            p, a = cp.cpBodyGetPosition(b), cp.cpBodyGetAngle(b)
            if not self._contact:  # no impulses: the command is the velocity (see _touch)
                cp.cpBodySetVelocity(b, (v * cos(a), v * sin(a)))
                cp.cpBodySetAngularVelocity(b, w)
            x1, y1, th1 = p.x, p.y, (a + _PI) % _TWO_PI - _PI
            # dead reckoning: the true displacement in the robot frame, with optional
            # relative errors on distance and angle, accumulated in the odometry frame
            dx, dy = x1 - x0, y1 - y0
            c, s = cos(th0), sin(th0)
            fwd, side = c * dx + s * dy, -s * dx + c * dy
            dth = (th1 - th0 + _PI) % _TWO_PI - _PI
            if rng is not None:
                if noise.distance_std:
                    k = 1.0 + rng.normal(0.0, noise.distance_std)
                    fwd, side = fwd * k, side * k
                if noise.angle_std:
                    dth *= 1.0 + rng.normal(0.0, noise.angle_std)
            c, s = cos(oth), sin(oth)
            ox, oy, oth = (ox + c * fwd - s * side, oy + s * fwd + c * side,
                           (oth + dth + _PI) % _TWO_PI - _PI)
            x0, y0, th0 = x1, y1, th1
            t += dt
        self.time = t
        self._odom = (ox, oy, oth)
        return self.collided

    # ------------------------------------------------------------------ sensors
    def laser(self, max_range=None, beams=None):
        """The laser scan; ``max_range`` and ``beams``: a part of it (see
        :meth:`~sim_bridge.sensors.RayCaster.laser`)."""
        return self.caster.laser(self.pose, self.laser_spec, self.rng, max_range, beams)

    def sonar(self, only=None, max_range=None):
        """The 16 sonar ranges, or those of the transducer indices ``only``; ``max_range``:
        cast only so far (see :meth:`~sim_bridge.sensors.RayCaster.sonar`)."""
        return self.caster.sonar(self.pose, self.sonar_spec, self.rng, only, max_range)

    @property
    def sonar_next(self):
        """The index of the transducer the ring fires next (:meth:`fire_sonar`)."""
        return self._sonar_next

    def fire_sonar(self, k, max_range=None):
        """Fire the next ``k`` transducers of the ring in ring order, as a real ring fires in
        sequence; the order runs on across resets.

        :return: ``(indices, ranges)`` of those fired.
        """
        n = len(self.sonar_spec.bearings_deg)
        fire = [(self._sonar_next + j) % n for j in range(min(k, n))]
        self._sonar_next = (self._sonar_next + k) % n
        return fire, self.sonar(only=fire, max_range=max_range)


def wrap_angle(a):
    """An angle, or an array of them, in radians wrapped to [-pi, pi)."""
    if isinstance(a, (float, int)):
        return (a + math.pi) % (2 * math.pi) - math.pi
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
