"""The simulator core as it was before its speed-up (commit 726dccc): the baseline that
``bench_sim.py`` times the current core against and that ``test/unit/test_sim_speed.py``
checks it against bit for bit. Kept verbatim apart from the imports; do not optimise it.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
from sim_bridge.planning import clearance
from sim_bridge.sensors import LaserSpec, SonarSpec
from sim_bridge.world import ROBOT, WALL, OdometryNoise, RobotSpec, merged_rectangles

__all__ = ['World', 'RayCaster', 'OdometryNoise', 'RobotSpec']


class RayCaster:
    """Casts many rays at once on one occupancy map by a vectorised grid march.

    Each ray is sampled every cell width up to its range (clipped to the map's diagonal);
    the first sample in a blocking cell is the hit, reported half a cell back, so ranges are
    within about half a cell of the true distance. The map's edge is a wall: outside the
    map counts as blocked, as it does for the robot (:class:`~sim_bridge.world.World`).

    :param occ_map: a :class:`~sim_bridge.maps.OccupancyMap`.
    """

    def __init__(self, occ_map, max_range=32.767):
        self.map = occ_map
        self.clear = clearance(occ_map)
        self.res = occ_map.resolution
        h, w = occ_map.height, occ_map.width
        x0, y0, x1, y1 = occ_map.extent
        self._diag = float(np.hypot(x1 - x0, y1 - y0))
        # Blocked cells inside a border of blocked 'outside' cells as wide as the longest
        # ray, so sample indices never need bounds checks.
        self._pad = pad = int(np.ceil(min(max_range, self._diag) / self.res)) + 2
        grid = np.full((h + 2 * pad, w + 2 * pad), 1, dtype=np.uint8)
        grid[pad:pad + h, pad:pad + w] = occ_map.occupied.astype(np.uint8)
        self._grid = grid.ravel()
        self._stride = w + 2 * pad

    def cast(self, origins, angles, max_range, chunk=64):
        """Distance along each ray to the first blocking cell, ``inf`` if none within range.

        Many rays are sampled in runs, the first ``chunk`` samples long and each next one
        twice as long, and a ray stops being sampled after the run that ends it: indoors
        most rays end within a few metres. The result does not depend on ``chunk``.

        :param origins: ``(n, 2)`` ray origins; :param angles: ``(n,)`` world headings.
        :return: ``(n,)`` distances.
        """
        origins = np.asarray(origins, dtype=float)
        res = self.res
        reach = min(float(max_range), self._diag, (self._pad - 2) * res)
        steps = np.arange(0.0, reach / res + 1.0, dtype=np.float32)  # in cells
        inv = 1.0 / res
        ox = ((origins[:, 0] - self.map.origin[0]) * inv + self._pad).astype(np.float32)
        oy = ((origins[:, 1] - self.map.origin[1]) * inv + self._pad).astype(np.float32)
        cos = np.cos(angles).astype(np.float32)
        sin = np.sin(angles).astype(np.float32)
        dist = np.full(len(ox), np.inf)
        if len(ox) * steps.size <= 4096:
            chunk = steps.size  # few rays: one run costs less than the bookkeeping
        live = np.arange(len(ox))  # rays without a hit so far
        start = 0
        while live.size and start < steps.size:
            run = steps[start:start + chunk]
            col = (ox[live, None] + cos[live, None] * run).astype(np.int32)
            row = (oy[live, None] + sin[live, None] * run).astype(np.int32)
            row *= self._stride
            row += col
            ended = self._grid[row] > 0  # (live, run): free 0, blocked or outside 1
            done = ended.any(axis=1)
            first = ended[done].argmax(axis=1)
            dist[live[done]] = np.maximum((start + first - 0.5) * res, 0.0)
            live = live[~done]
            start += run.size
            chunk *= 2
        dist[dist > max_range] = np.inf
        return dist

    def laser(self, pose, spec, rng=None):
        """An LMS200-like scan from ``pose = (x, y, theta)``: ``(beams,)`` ranges, REP 117."""
        x, y, th = pose
        origin = np.array([x + spec.offset * np.cos(th), y + spec.offset * np.sin(th)])
        angles = th + spec.angles
        r = self.cast(np.repeat(origin[None, :], spec.beams, axis=0), angles, spec.range_max)
        return _finish(r, spec.range_min, spec.range_max, spec.noise_std, rng)

    def sonar(self, pose, spec, rng=None, only=None):
        """Ranges of the 16 sonar cones, ``(16,)``: the nearest return across each cone;
        with ``only`` (transducer indices), those cones' alone, in that order."""
        x, y, th = pose
        bearings = np.radians(np.asarray(spec.bearings_deg, dtype=float))
        if only is not None:
            bearings = bearings[np.asarray(only, dtype=int)]
        n = spec.rays_per_cone
        spread = np.linspace(-spec.cone / 2, spec.cone / 2, n) if n > 1 else np.zeros(1)
        mounts = th + bearings
        origins = np.stack([x + spec.ring_radius * np.cos(mounts),
                            y + spec.ring_radius * np.sin(mounts)], axis=1)
        angles = (mounts[:, None] + spread[None, :]).ravel()
        r = self.cast(np.repeat(origins, spec.rays_per_cone, axis=0), angles, spec.range_max)
        r = r.reshape(len(bearings), spec.rays_per_cone).min(axis=1)
        return _finish(r, spec.range_min, spec.range_max, spec.noise_std, rng)


def _finish(r, range_min, range_max, noise_std, rng):
    r = r.copy()
    if noise_std and rng is not None:
        finite = np.isfinite(r)
        r[finite] += rng.normal(0.0, noise_std, finite.sum())
    r[r > range_max] = np.inf
    r[r < range_min] = -np.inf
    return r


class World:
    """A robot in an occupancy map, stepped at a fixed physics rate.

    :param occ_map: a :class:`~sim_bridge.maps.OccupancyMap`.
    :param robot: :class:`RobotSpec` (default PeopleBot).
    :param laser: :class:`~sim_bridge.sensors.LaserSpec` (default LMS200-like).
    :param sonar: :class:`~sim_bridge.sensors.SonarSpec` (default the 16-sonar ring).
    :param physics_dt: seconds per physics step.
    :param odometry_noise: :class:`OdometryNoise` (default none).
    :param seed: seeds resets and sensor / odometry noise.
    """

    def __init__(self, occ_map, robot=None, laser=None, sonar=None, physics_dt=0.01,
                 odometry_noise=None, seed=None):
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
        self.caster = RayCaster(occ_map, max(laser.range_max, sonar.range_max))
        self.clear = self.caster.clear
        self.time = 0.0
        self.cmd = (0.0, 0.0)
        self.vel = (0.0, 0.0)
        self.collided = False
        self._build_space()
        self.odom_pose = np.zeros(3)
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
        self.body.velocity_func = self._velocity_func
        space.add(self.body, self.shape)
        space.on_collision(ROBOT, WALL, begin=self._touch, pre_solve=self._touch)
        self.space = space

    def _touch(self, arbiter, space, data):
        self.collided = True

    def _velocity_func(self, body, gravity, damping, dt):
        v, w = self.vel
        th = body.angle
        body.velocity = (v * math.cos(th), v * math.sin(th))
        body.angular_velocity = w

    # ------------------------------------------------------------------ state
    @property
    def pose(self):
        """Ground-truth ``(x, y, theta)`` with theta in (-pi, pi]."""
        p = self.body.position
        return np.array([p.x, p.y, wrap_angle(self.body.angle)])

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
        self.odom_pose = np.array([x, y, th])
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

        :return: True if the robot touched a wall during it.
        """
        n = 1 if duration is None else max(1, int(round(duration / self.physics_dt)))
        spec = self.robot
        dt = self.physics_dt
        self.collided = False
        for _ in range(n):
            v, w = self.vel
            cv, cw = self.cmd
            v += min(max(cv - v, -spec.max_accel * dt), spec.max_accel * dt)
            w += min(max(cw - w, -spec.max_turn_accel * dt), spec.max_turn_accel * dt)
            self.vel = (v, w)
            before = self.pose
            self.space.step(dt)
            self._integrate_odometry(before, self.pose)
            self.time += dt
        return self.collided

    def _integrate_odometry(self, before, after):
        """Dead reckoning: the true displacement in the robot frame, with optional relative
        errors on distance and angle, accumulated in the odometry frame."""
        dx, dy = after[0] - before[0], after[1] - before[1]
        c, s = math.cos(before[2]), math.sin(before[2])
        fwd, side = c * dx + s * dy, -s * dx + c * dy
        dth = wrap_angle(after[2] - before[2])
        noise = self.odometry_noise
        if noise.distance_std:
            k = 1.0 + self.rng.normal(0.0, noise.distance_std)
            fwd, side = fwd * k, side * k
        if noise.angle_std:
            dth *= 1.0 + self.rng.normal(0.0, noise.angle_std)
        c, s = math.cos(self.odom_pose[2]), math.sin(self.odom_pose[2])
        self.odom_pose = np.array([self.odom_pose[0] + c * fwd - s * side,
                                   self.odom_pose[1] + s * fwd + c * side,
                                   wrap_angle(self.odom_pose[2] + dth)])

    # ------------------------------------------------------------------ sensors
    def laser(self):
        return self.caster.laser(self.pose, self.laser_spec, self.rng)

    def sonar(self, only=None):
        """The 16 sonar ranges, or those of the transducer indices ``only``."""
        return self.caster.sonar(self.pose, self.sonar_spec, self.rng, only)

    def fire_sonar(self, k):
        """Fire the next ``k`` transducers of the ring in ring order, as a real ring fires in
        sequence; the order runs on across resets.

        :return: ``(indices, ranges)`` of those fired.
        """
        n = len(self.sonar_spec.bearings_deg)
        fire = [(self._sonar_next + j) % n for j in range(min(k, n))]
        self._sonar_next = (self._sonar_next + k) % n
        return fire, self.sonar(only=fire)


def wrap_angle(a):
    """An angle, or an array of them, in radians wrapped to [-pi, pi)."""
    if isinstance(a, (float, int)):
        return (a + math.pi) % (2 * math.pi) - math.pi
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
