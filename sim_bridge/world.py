"""The simulated world: a PeopleBot-like differential-drive robot among the map's walls.

Physics is pymunk. Walls are the map's blocking cells merged into rectangles, and the
grid's edge is a wall too (the robot cannot leave the map). The robot's command becomes its
velocity inside each physics step, before contacts are resolved, so they are resolved against
it and the robot cannot push into walls or tunnel at top speed. Sensors are computed only
when asked for (:meth:`World.laser`, :meth:`World.sonar`).

:class:`SharedWorld` puts several robots in one map and one physics space, where they are
obstacles to each other: each a disc of its circumscribed radius to the others (in contact,
laser and sonar), its footprint box to the walls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
from pymunk._chipmunk import lib as _cp  # the C calls Body's properties wrap (pymunk 7)
from sim_bridge.sensors import LaserSpec, RayCaster, SonarSpec

ROBOT, WALL, ROBOT_DISC = 1, 2, 3  # collision types
# Shape filter categories in a shared world: a robot's box meets the walls, its disc the
# other robots' discs, and nothing else meets anything.
_BOX_BIT, _WALL_BIT, _DISC_BIT = 1, 2, 4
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


def wall_space(occ_map):
    """A pymunk space holding the map's walls (its blocking cells as merged rectangles, and
    the grid's edge as four slabs 1 m thick just outside it): ``(space, wall shapes)``."""
    space = pymunk.Space()
    space.collision_slop = 0.001
    space.iterations = 20
    res = occ_map.resolution
    ox, oy = occ_map.origin[0], occ_map.origin[1]
    body = space.static_body
    shapes = []
    for r0, c0, r1, c1 in merged_rectangles(occ_map.occupied):
        x0, y0 = ox + c0 * res, oy + r0 * res
        x1, y1 = ox + c1 * res, oy + r1 * res
        shape = pymunk.Poly(body, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
        shape.collision_type = WALL
        shape.friction = 0.0
        shapes.append(shape)
    x0, y0, x1, y1 = occ_map.extent
    for bx0, by0, bx1, by1 in ((x0 - 1, y0 - 1, x0, y1 + 1), (x1, y0 - 1, x1 + 1, y1 + 1),
                               (x0, y0 - 1, x1, y0), (x0, y1, x1, y1 + 1)):
        shape = pymunk.Poly(body, [(bx0, by0), (bx1, by0), (bx1, by1), (bx0, by1)])
        shape.collision_type = WALL
        shape.friction = 0.0
        shapes.append(shape)
    space.add(*shapes)
    return space, shapes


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
    :param reset_ring: the first :meth:`fire_sonar` after a :meth:`reset` fires the whole
        ring, as a robot placed at rest has read it before it moves; ``False``: the ``k``
        asked for, as always.

    A robot of a :class:`SharedWorld` is a ``World`` too (``SharedWorld.worlds``): its pose,
    commands, resets and sensors are its own, the space and the time its shared world's.
    """

    def __init__(self, occ_map, robot=None, laser=None, sonar=None, physics_dt=0.01,
                 odometry_noise=None, seed=None, caster=None, reset_ring=True, _shared=None):
        if not physics_dt > 0:
            raise ValueError(f'physics_dt must be > 0, got {physics_dt!r}')
        self.map = occ_map
        self.robot = robot = robot or RobotSpec()
        self.laser_spec = laser = laser or LaserSpec()
        self.sonar_spec = sonar = sonar or SonarSpec()
        self._sonar_next = 0  # the transducer the ring fires next (fire_sonar)
        self.reset_ring = bool(reset_ring)
        self._ring_due = False  # placed anew: the next fire_sonar fires the whole ring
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
        self._shared = _shared  # the SharedWorld this robot is one of, or None
        if _shared is None:
            self._build_space()
        else:
            self._join(_shared)
        self._odom = (0.0, 0.0, 0.0)
        self.reset(pose=self._any_free_pose())

    # ------------------------------------------------------------------ construction
    def _build_space(self):
        space, self.wall_shapes = wall_space(self.map)
        self._add_body(space)
        space.on_collision(ROBOT, WALL, begin=self._touch, pre_solve=self._touch)
        self.space = space

    def _add_body(self, space):
        spec = self.robot
        moment = pymunk.moment_for_box(spec.mass, (spec.length, spec.width))
        self.body = pymunk.Body(spec.mass, moment)
        self.shape = pymunk.Poly.create_box(self.body, (spec.length, spec.width), radius=0.0)
        self.shape.collision_type = ROBOT
        self.shape.friction = 0.0
        space.add(self.body, self.shape)
        self._cpbody = self.body._body

    def _join(self, shared):
        """Add this robot to ``shared``'s space: its box meets the walls, its disc (of the
        circumscribed radius) the other robots' discs."""
        self.space, self.wall_shapes = shared.space, shared.wall_shapes
        self._add_body(self.space)
        self.shape.filter = pymunk.ShapeFilter(categories=_BOX_BIT, mask=_WALL_BIT)
        self.disc = pymunk.Circle(self.body, self.robot.radius)
        self.disc.collision_type = ROBOT_DISC
        self.disc.friction = 0.0
        self.disc.filter = pymunk.ShapeFilter(categories=_DISC_BIT, mask=_DISC_BIT)
        self.space.add(self.disc)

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

    def other_robots(self):
        """The other robots of a shared world as discs, ``(centres (m, 2), radii (m,))``;
        ``None`` for a world of its own robot (or a shared world of one)."""
        if self._shared is None:
            return None
        others = [w for w in self._shared.worlds if w is not self]
        if not others:
            return None
        centres = np.array([w._pose_tuple()[:2] for w in others])
        return centres, np.array([w.robot.radius for w in others])

    def _robot_gap(self, x, y, others):
        """Least distance from ``(x, y)`` to another robot's disc (``others``, as
        :meth:`other_robots` gives them); ``inf`` without others."""
        if others is None:
            return math.inf
        centres, radii = others
        return float(np.min(np.hypot(centres[:, 0] - x, centres[:, 1] - y) - radii))

    def _any_free_pose(self):
        free = np.argwhere(self.clear > self.robot.radius + self.map.resolution)
        if free.size == 0:
            raise ValueError(f'map {self.map.source or ""!s}: no free space fits the robot')
        others = self.other_robots()
        if others is None:
            r, c = free[len(free) // 2]
        else:  # the free cell nearest the middle of the list whose pose clears the others
            xy = np.column_stack(self.map.cell_to_world(free[:, 0], free[:, 1]))
            centres, radii = others
            d = np.hypot(xy[:, None, 0] - centres[None, :, 0],
                         xy[:, None, 1] - centres[None, :, 1])
            ok = np.flatnonzero(((d - radii[None, :]) > self.robot.radius).all(axis=1))
            if ok.size == 0:
                raise ValueError(f'map {self.map.source or ""!s}: no free space fits another '
                                 f'robot beside the {len(centres)} placed')
            r, c = free[ok[np.argmin(np.abs(ok - len(free) // 2))]]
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

        In a shared world the other robots' discs are obstacles too: the pose keeps the
        same clearance from each.
        """
        rng = self.rng if rng is None else rng
        x0, y0, x1, y1 = region if region is not None else self.map.extent
        margin = max(0.0, float(clearance) - self.robot.radius - self.map.resolution)
        others = self.other_robots()
        gap = max(float(clearance), self.robot.radius)
        for _ in range(attempts):
            x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            if self.pose_is_free(x, y, margin) and (
                    within is None or within[self.map.world_to_cell(x, y)]) and (
                    others is None or self._robot_gap(x, y, others) >= gap):
                return (float(x), float(y), float(rng.uniform(-math.pi, math.pi)))
        where = '' if within is None else ' from which the goal can be reached'
        if others is not None:
            where += f' and clear of the other {len(others[0])} robots'
        raise ValueError(f'no free pose with {clearance} m of clearance{where} found in '
                         f'region {region} after {attempts} draws')

    def reset(self, pose=None, region=None, clearance=0.0, within=None, sonar_next=None):
        """Place the robot at ``pose`` (checked free) or at a random free pose (with
        ``clearance`` and ``within``, see :meth:`random_free_pose`); stop it. In a shared
        world a pose is free where the robot's disc clears every other robot's.
        ``sonar_next``: the transducer the ring fires next after the reset's readings
        (default: where its order has come to, see :attr:`sonar_next`).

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
        others = self.other_robots()
        if others is not None and not self._robot_gap(x, y, others) > self.robot.radius:
            k = int(np.argmin(np.hypot(others[0][:, 0] - x, others[0][:, 1] - y)))
            cx, cy = others[0][k]
            raise ValueError(f'pose ({x:.3f}, {y:.3f}) overlaps the robot at ({cx:.3f}, '
                             f'{cy:.3f}): their centres must be more than '
                             f'{self.robot.radius + others[1][k]:.3f} m apart')
        if sonar_next is not None:
            self.sonar_next = sonar_next
        self.body.position = (x, y)
        self.body.angle = th
        self.body.velocity = (0.0, 0.0)
        self.body.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(self.body)
        self.cmd = (0.0, 0.0)
        self.vel = (0.0, 0.0)
        self._odom = (x, y, th)
        self.collided = False
        self._ring_due = self.reset_ring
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

        A robot of a :class:`SharedWorld` steps its shared world, every robot of it
        (:meth:`SharedWorld.step`), and returns whether it touched a wall or a robot.
        """
        if self._shared is not None:
            self._shared.step(duration)
            return self.collided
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

    # One physics step of a shared world in this robot's parts (SharedWorld.step), as
    # World.step's loop takes them: the speeds move towards the command, the space steps,
    # the command becomes the velocity unless a contact set it, odometry integrates.
    def _before_physics(self):
        spec, dt = self.robot, self.physics_dt
        dv, dw = spec.max_accel * dt, spec.max_turn_accel * dt
        (cv, cw), (v, w) = self.cmd, self.vel
        v += min(max(cv - v, -dv), dv)
        w += min(max(cw - w, -dw), dw)
        self.vel = (v, w)
        self._contact = False
        self._pose0 = self._pose_tuple()

    def _after_physics(self):
        cos, sin = math.cos, math.sin
        b = self._cpbody
        p, a = _cp.cpBodyGetPosition(b), _cp.cpBodyGetAngle(b)
        v, w = self.vel
        if not self._contact:
            _cp.cpBodySetVelocity(b, (v * cos(a), v * sin(a)))
            _cp.cpBodySetAngularVelocity(b, w)
        x0, y0, th0 = self._pose0
        x1, y1, th1 = p.x, p.y, (a + _PI) % _TWO_PI - _PI
        dx, dy = x1 - x0, y1 - y0
        c, s = cos(th0), sin(th0)
        fwd, side = c * dx + s * dy, -s * dx + c * dy
        dth = (th1 - th0 + _PI) % _TWO_PI - _PI
        noise = self.odometry_noise
        if noise.distance_std or noise.angle_std:
            if noise.distance_std:
                k = 1.0 + self.rng.normal(0.0, noise.distance_std)
                fwd, side = fwd * k, side * k
            if noise.angle_std:
                dth *= 1.0 + self.rng.normal(0.0, noise.angle_std)
        ox, oy, oth = self._odom
        c, s = cos(oth), sin(oth)
        self._odom = (ox + c * fwd - s * side, oy + s * fwd + c * side,
                      (oth + dth + _PI) % _TWO_PI - _PI)

    # ------------------------------------------------------------------ sensors
    def laser(self, max_range=None, beams=None):
        """The laser scan; ``max_range`` and ``beams``: a part of it (see
        :meth:`~sim_bridge.sensors.RayCaster.laser`)."""
        return self.caster.laser(self.pose, self.laser_spec, self.rng, max_range, beams,
                                 self.other_robots())

    def sonar(self, only=None, max_range=None):
        """The 16 sonar ranges, or those of the transducer indices ``only``; ``max_range``:
        cast only so far (see :meth:`~sim_bridge.sensors.RayCaster.sonar`)."""
        return self.caster.sonar(self.pose, self.sonar_spec, self.rng, only, max_range,
                                 self.other_robots())

    @property
    def sonar_next(self):
        """The index of the transducer the ring fires next (:meth:`fire_sonar`); settable,
        to start an episode from a given point of the ring's order."""
        return self._sonar_next

    @sonar_next.setter
    def sonar_next(self, index):
        n = len(self.sonar_spec.bearings_deg)
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) \
                or not 0 <= index < n:
            raise ValueError(f'sonar_next must be a transducer index in 0..{n - 1}, '
                             f'got {index!r}')
        self._sonar_next = int(index)

    def fire_sonar(self, k, max_range=None):
        """Fire the next ``k`` transducers of the ring in ring order, as a real ring fires in
        sequence; the order runs on across resets. The first after a reset fires the whole
        ring with ``reset_ring`` (16 transducers bring the order back where it was).

        :return: ``(indices, ranges)`` of those fired.
        """
        n = len(self.sonar_spec.bearings_deg)
        if self._ring_due:
            k, self._ring_due = n, False
        fire = [(self._sonar_next + j) % n for j in range(min(k, n))]
        self._sonar_next = (self._sonar_next + k) % n
        return fire, self.sonar(only=fire, max_range=max_range)


class SharedWorld:
    """Several robots in one map and one physics space, where they are obstacles to each
    other.

    Each robot is a :class:`World` of its own (:attr:`worlds`: pose, odometry, commands,
    resets, sensors, seed), all in the one space and at the one time. To the others a robot
    is a disc of its circumscribed radius (:attr:`RobotSpec.radius`): discs meet discs in
    the physics, the laser and sonar see the other robots' discs (exact ray-disc
    intersections, :func:`~sim_bridge.sensors.ray_disc_distances`), and a reset keeps a
    robot's disc clear of the others'. To the walls a robot is its footprint box, as alone.
    A contact with another robot counts as a collision for both, as a wall touch does.

    :param occ_map: a :class:`~sim_bridge.maps.OccupancyMap`.
    :param robots: the number of robots, >= 1.
    :param seeds: one seed per robot (each :class:`World`'s ``seed``), or ``None`` for none.
    :param robot, laser, sonar, physics_dt, odometry_noise, caster, reset_ring: as
        :class:`World`'s, the same for every robot.

    At construction the robots stand on free cells clear of each other (robot 0 where a
    lone :class:`World` stands); :meth:`World.reset` places them as wanted.
    """

    def __init__(self, occ_map, robots, robot=None, laser=None, sonar=None, physics_dt=0.01,
                 odometry_noise=None, seeds=None, caster=None, reset_ring=True):
        if isinstance(robots, bool) or int(robots) != robots or robots < 1:
            raise ValueError(f'robots must be an integer >= 1, got {robots!r}')
        robots = int(robots)
        seeds = [None] * robots if seeds is None else list(seeds)
        if len(seeds) != robots:
            raise ValueError(f'seeds: one per robot ({robots}), got {len(seeds)}')
        if not physics_dt > 0:
            raise ValueError(f'physics_dt must be > 0, got {physics_dt!r}')
        self.map = occ_map
        self.physics_dt = float(physics_dt)
        self.space, self.wall_shapes = wall_space(occ_map)
        for shape in self.wall_shapes:
            shape.filter = pymunk.ShapeFilter(categories=_WALL_BIT, mask=_BOX_BIT)
        self.worlds = []
        self._owner = {}  # shape -> the World whose robot it is
        for seed in seeds:
            w = World(occ_map, robot, laser, sonar, physics_dt, odometry_noise, seed, caster,
                      reset_ring, _shared=self)
            caster = w.caster
            self._owner[w.shape] = self._owner[w.disc] = w
            self.worlds.append(w)
        self.space.on_collision(ROBOT, WALL, begin=self._touch, pre_solve=self._touch)
        self.space.on_collision(ROBOT_DISC, ROBOT_DISC, begin=self._touch,
                                pre_solve=self._touch)

    def _touch(self, arbiter, space, data):
        """A contact of a robot with a wall, or of two robots: each robot in it touched."""
        for shape in arbiter.shapes:
            w = self._owner.get(shape)
            if w is not None:
                w._touch(arbiter, space, data)

    @property
    def time(self):
        """Sim time, seconds: every robot's."""
        return self.worlds[0].time

    def step(self, duration=None):
        """Advance every robot by ``duration`` seconds (one physics step by default), each
        under its own command, in one space.

        :return: per robot, True if it touched a wall or another robot during it.
        """
        worlds, space = self.worlds, self.space
        n = 1 if duration is None else max(1, int(round(duration / self.physics_dt)))
        t = worlds[0].time
        for w in worlds:
            w.collided = False
        for _ in range(n):
            for w in worlds:
                w._before_physics()
            space.step(self.physics_dt)
            for w in worlds:
                w._after_physics()
            t += self.physics_dt
        for w in worlds:
            w.time = t
        return [w.collided for w in worlds]


def wrap_angle(a):
    """An angle, or an array of them, in radians wrapped to [-pi, pi)."""
    if isinstance(a, (float, int)):
        return (a + math.pi) % (2 * math.pi) - math.pi
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
